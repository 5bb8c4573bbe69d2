//! Where terrestrial scanners stood, read from the ground returns alone.
//!
//! A scanner on a tripod samples the ground round it at a density that falls with the cube of
//! the distance (h / r³ for a head h up: a 0.12° scan 1.5 m up gives about 40 000 returns a m²
//! at 2 m, 350 at 10 m). So each scan of a merged cloud leaves its own crowd of ground returns,
//! many times the plot's typical density, densest next to the blind spot under the head.
//! The stems' lit sides find a single scan well (`visibility::single_scan_position`), but in a
//! merged cloud a stem lit by two scans points between them, and the crossings of such lines
//! stand where no scanner did (simulated 4-scan plot, seed 12: two positions found 5–6 m from
//! the nearest scanner, none of the four true ones).

use crate::index::FxHashMap;

/// Cell (m) of the ground-return count map searched for crowds.
const CELL_M: f64 = 0.25;
/// Inner and outer radius (m) of the ring about a position whose ground returns are counted:
/// beyond the blind spot under the scanner head, within its densest returns.
const NEAR_FIELD_M: (f64, f64) = (1.0, 3.0);
/// How many times the plot's typical ground density (its median 1 m cell) a scan position's
/// ring must hold.
const NEAR_FIELD_RATIO: f64 = 4.0;
/// How many times denser (per m²) a tripod's ground returns are 1–3 m from it than 3–5 m: the
/// cube law gives 3–6 for a head 1.5 m up whose blind spot reaches 0.9 m (a 300° field of
/// view) or 1.8 m (100°); the overlap of two scans' fields far less.
const FALLOFF: f64 = 2.0;
/// Outer radius (m) of the ring the falloff is measured against.
const FAR_FIELD_M: f64 = 5.0;
/// Radius (m) of the window a crowd's centre is sought with. A flat window's mean climbs the
/// density smoothed by its shadow (Epanechnikov) kernel; round a blind spot of radius b with
/// returns falling as 1/r³ beyond it, that peaks at the centre only for windows wider than
/// 1.5 b (from the edge of a blind spot of 1.8 m, the mean stays there: [`blind_spot_centre`]
/// takes it on). A window no wider leaves out most of a second scan's crowd 5 m off.
const WINDOW_M: f64 = 3.0;
/// Cells tried as starting points, densest first (each gathers a window of ~300 cells).
const MAX_STARTS: usize = 400;

/// Count and coordinate sums of the ground returns in each cell.
struct Counts {
    cells: FxHashMap<(i64, i64), (u32, f64, f64)>,
}

impl Counts {
    fn new(ground: &[[f64; 2]]) -> Counts {
        let mut cells: FxHashMap<(i64, i64), (u32, f64, f64)> = Default::default();
        for q in ground {
            let e = cells.entry(key(*q)).or_default();
            e.0 += 1;
            e.1 += q[0];
            e.2 += q[1];
        }
        Counts { cells }
    }

    /// The cells whose returns' centre lies within `r` of `s`: (count, centre).
    fn within(&self, s: [f64; 2], r: f64) -> impl Iterator<Item = (u32, [f64; 2])> + '_ {
        let (c0, r0) = key([s[0] - r, s[1] - r]);
        let (c1, r1) = key([s[0] + r, s[1] + r]);
        (c0..=c1)
            .flat_map(move |c| (r0..=r1).map(move |row| (c, row)))
            .filter_map(|k| self.cells.get(&k))
            .map(|&(n, sx, sy)| (n, [sx / n as f64, sy / n as f64]))
            .filter(move |(_, p)| (p[0] - s[0]) * (p[0] - s[0]) + (p[1] - s[1]) * (p[1] - s[1]) <= r * r)
    }

    /// The plot's typical ground density (returns per m²): its median occupied 1 m cell.
    fn median_density(&self) -> f64 {
        let per_metre = (1.0 / CELL_M).round() as i64;
        let mut metre: FxHashMap<(i64, i64), u32> = Default::default();
        for (&(c, r), &(n, _, _)) in &self.cells {
            *metre
                .entry((c.div_euclid(per_metre), r.div_euclid(per_metre)))
                .or_default() += n;
        }
        let mut counts: Vec<u32> = metre.into_values().collect();
        if counts.is_empty() {
            return 0.0;
        }
        let k = counts.len() / 2;
        *counts.select_nth_unstable(k).1 as f64
    }

    /// The centre of the crowd `s` lies in: the mean of the returns within `window` of it,
    /// moved until it settles (mean shift with a flat window: by symmetry the mean of a window
    /// centred on a tripod stays there, blind spot or not).
    fn settle(&self, mut s: [f64; 2], window: f64) -> [f64; 2] {
        for _ in 0..100 {
            let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
            for (k, p) in self.within(s, window) {
                n += k as f64;
                sx += k as f64 * p[0];
                sy += k as f64 * p[1];
            }
            if n == 0.0 {
                break;
            }
            let next = [sx / n, sy / n];
            let moved = (next[0] - s[0]).hypot(next[1] - s[1]);
            s = next;
            if moved < 0.005 {
                break;
            }
        }
        s
    }
}

fn key(q: [f64; 2]) -> (i64, i64) {
    ((q[0] / CELL_M).floor() as i64, (q[1] / CELL_M).floor() as i64)
}

/// Sectors a ring about a position is cut into: a stem next to the tripod shades one or two,
/// a second scan a few metres off crowds one or two.
const SECTORS: usize = 8;

/// Per sector about `s`, the ground returns per m² between radii `a` and `b`.
fn sector_densities(c: &Counts, s: [f64; 2], a: f64, b: f64) -> [f64; SECTORS] {
    let mut n = [0.0; SECTORS];
    for (k, p) in c.within(s, b) {
        let (dx, dy) = (p[0] - s[0], p[1] - s[1]);
        if dx.hypot(dy) >= a {
            let t = dy.atan2(dx).rem_euclid(std::f64::consts::TAU);
            n[((t / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1)] += k as f64;
        }
    }
    let area = std::f64::consts::PI * (b * b - a * a) / SECTORS as f64;
    n.map(|v| v / area)
}

fn median(mut v: [f64; SECTORS]) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    0.5 * (v[SECTORS / 2 - 1] + v[SECTORS / 2])
}

/// Does a tripod stand at `s`: in most directions (the medians over [`SECTORS`] sectors), the
/// ring 1–3 m about it [`NEAR_FIELD_RATIO`] times the plot's typical density, and [`FALLOFF`]
/// times the ring 3–5 m about it, as a scanner's returns fall off?
fn looks_like_a_tripod(c: &Counts, s: [f64; 2], typical: f64) -> bool {
    let (r0, r1) = NEAR_FIELD_M;
    let near = sector_densities(c, s, r0, r1);
    let far = sector_densities(c, s, r1, FAR_FIELD_M);
    let falloff = median(std::array::from_fn(|k| near[k] / far[k].max(1e-9)));
    tracing::trace!(
        "({:.2}, {:.2}): {:.0} ground returns a m² 1–3 m about it (median sector), the plot's median cell {typical:.0}; {falloff:.2} times those 3–5 m",
        s[0],
        s[1],
        median(near)
    );
    median(near) >= NEAR_FIELD_RATIO * typical && falloff >= FALLOFF
}

/// Cell (m) of the occupancy grid a blind spot is read from.
const BLIND_CELL_M: f64 = 0.1;
/// How far (m) from a crowd's settled centre its blind spot is looked for.
const BLIND_SEARCH_M: f64 = 2.5;
/// Directions a blind spot's closure is looked at in.
const CLOSURE_RAYS: usize = 16;
/// Least radius (m) of a blind spot: the empty disc under a scanner head (1.5 m up and blind
/// 30° about the nadir: 0.87 m).
const BLIND_MIN_M: f64 = 0.3;
/// Widest blind spot looked for (m): a scanner 1.5 m up blind below 40° of elevation, 1.8 m.
const BLIND_MAX_M: f64 = 2.0;

/// The centre of the blind spot under the scanner whose crowd settled at `s`: within
/// [`BLIND_SEARCH_M`] of it, the place farthest from any ground return whose empty disc is
/// closed all round (the mean of the cells within a cell of that depth). The mean of a crowd's
/// window is drawn off the tripod by a scan nearby and by the shadows of stems and shrubs; the
/// blind spot's centre is not. `None` when no closed empty disc of [`BLIND_MIN_M`] is there:
/// the scanner stood among shrubs, or the cloud was thinned so much that the near field has
/// gaps.
fn blind_spot_centre(ground: &[[f64; 2]], s: [f64; 2]) -> Option<[f64; 2]> {
    let reach = BLIND_SEARCH_M + BLIND_MAX_M;
    let n = (2.0 * reach / BLIND_CELL_M).ceil() as usize;
    let (x0, y0) = (s[0] - reach, s[1] - reach);
    let mut count = vec![0u32; n * n];
    for q in ground {
        let (c, r) = ((q[0] - x0) / BLIND_CELL_M, (q[1] - y0) / BLIND_CELL_M);
        if c >= 0.0 && r >= 0.0 && (c as usize) < n && (r as usize) < n {
            count[r as usize * n + c as usize] += 1;
        }
    }
    // Other scans strew returns into a blind spot too, at a small fraction of the near field's
    // density (scans 15 m off, 1 % of this one's at 2 m; 8 m off, 3 %): a cell counts as
    // sampled when the 3 × 3 cells about it hold an eighth of what the crowd's densest quarter
    // do (a scan's returns 3.7 m off hold a fifth of those 2 m off).
    let block = |c: usize, r: usize| -> u32 {
        let mut t = 0;
        for rr in r.saturating_sub(1)..(r + 2).min(n) {
            for cc in c.saturating_sub(1)..(c + 2).min(n) {
                t += count[rr * n + cc];
            }
        }
        t
    };
    let sums: Vec<u32> = (0..n * n).map(|k| block(k % n, k / n)).collect();
    let mut near: Vec<u32> = (0..n * n)
        .filter(|&k| {
            let p = [
                x0 + ((k % n) as f64 + 0.5) * BLIND_CELL_M,
                y0 + ((k / n) as f64 + 0.5) * BLIND_CELL_M,
            ];
            (p[0] - s[0]).hypot(p[1] - s[1]) <= NEAR_FIELD_M.1 && sums[k] > 0
        })
        .map(|k| sums[k])
        .collect();
    if near.is_empty() {
        return None;
    }
    let q = near.len() * 3 / 4;
    let dense = *near.select_nth_unstable(q).1;
    let least = (dense / 8).max(1);
    let occupied: Vec<bool> = sums.iter().map(|&t| t >= least).collect();
    let full = occupied.iter().filter(|&&o| o).count();
    if full == 0 {
        return None;
    }
    // Depth of an empty cell: the distance to the nearest occupied one, looked for as far as
    // the widest blind spot.
    let look = (BLIND_MAX_M / BLIND_CELL_M).ceil() as i64;
    let centre = |c: i64, r: i64| {
        [
            x0 + (c as f64 + 0.5) * BLIND_CELL_M,
            y0 + (r as f64 + 0.5) * BLIND_CELL_M,
        ]
    };
    let mut depths: Vec<(f64, [f64; 2])> = Vec::new();
    for r in 0..n as i64 {
        for c in 0..n as i64 {
            let p = centre(c, r);
            if occupied[r as usize * n + c as usize] || (p[0] - s[0]).hypot(p[1] - s[1]) > BLIND_SEARCH_M {
                continue;
            }
            let mut d2 = i64::MAX;
            for dr in -look..=look {
                for dc in -look..=look {
                    let (cc, rr) = (c + dc, r + dr);
                    let inside = cc >= 0 && rr >= 0 && cc < n as i64 && rr < n as i64;
                    if inside && occupied[rr as usize * n + cc as usize] {
                        d2 = d2.min(dc * dc + dr * dr);
                    }
                }
            }
            depths.push(((d2 as f64).sqrt() * BLIND_CELL_M, p));
        }
    }
    // A blind spot is a disc closed all round by returns; a stem's or a shrub's shadow, as deep
    // maybe, is a wedge open outward: a circle a little wider than its depth about one of its
    // cells crosses returns on about a third of its length (a blind spot's: all of it, but
    // where a near stem's shadow leaves it).
    let sampled = |p: [f64; 2]| {
        let (c, r) = ((p[0] - x0) / BLIND_CELL_M, (p[1] - y0) / BLIND_CELL_M);
        c >= 0.0 && r >= 0.0 && (c as usize) < n && (r as usize) < n && occupied[r as usize * n + c as usize]
    };
    let closed = |d: f64, p: [f64; 2]| {
        let ring = d + 1.5 * BLIND_CELL_M;
        let hits = (0..CLOSURE_RAYS)
            .filter(|&k| {
                let a = k as f64 * std::f64::consts::TAU / CLOSURE_RAYS as f64;
                sampled([p[0] + ring * a.cos(), p[1] + ring * a.sin()])
            })
            .count();
        4 * hits >= 3 * CLOSURE_RAYS
    };
    depths.retain(|&(d, p)| d >= BLIND_MIN_M && closed(d, p));
    let deepest = depths.iter().map(|d| d.0).fold(0.0, f64::max);
    if deepest < BLIND_MIN_M {
        return None;
    }
    let core: Vec<[f64; 2]> = depths
        .iter()
        .filter(|d| d.0 >= deepest - BLIND_CELL_M)
        .map(|d| d.1)
        .collect();
    let k = core.len() as f64;
    Some([
        core.iter().map(|p| p[0]).sum::<f64>() / k,
        core.iter().map(|p| p[1]).sum::<f64>() / k,
    ])
}

/// The returns at the ground of a terrestrial cloud (x, y), counted once for both questions
/// asked of them: where did scanners stand, and did one stand at a given place?
pub struct Ground<'a> {
    points: &'a [[f64; 2]],
    counts: Counts,
    /// The plot's typical ground density (returns per m²; 0 with no ground).
    typical: f64,
}

impl<'a> Ground<'a> {
    pub fn new(points: &'a [[f64; 2]]) -> Ground<'a> {
        let counts = Counts::new(points);
        let typical = counts.median_density();
        Ground {
            points,
            counts,
            typical,
        }
    }

    /// The positions (x, y) where scanners stood: the centres of the crowds of ground returns
    /// that look like a tripod's ([`looks_like_a_tripod`]), at most `max` of them, densest first.
    /// Empty when the cloud was thinned evenly (no crowds) or holds no ground.
    pub fn tripods(&self, max: usize) -> Vec<[f64; 2]> {
        let (c, ground, typical) = (&self.counts, self.points, self.typical);
        if typical == 0.0 {
            return Vec::new();
        }
        let least = NEAR_FIELD_RATIO * typical * CELL_M * CELL_M;
        let mut starts: Vec<((i64, i64), u32)> = c
            .cells
            .iter()
            .filter(|(_, v)| v.0 as f64 >= least)
            .map(|(&k, v)| (k, v.0))
            .collect();
        starts.sort_unstable_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut settled: Vec<[f64; 2]> = Vec::new();
        let mut found = Vec::new();
        for &((col, row), _) in starts.iter().take(MAX_STARTS) {
            if found.len() >= max {
                break;
            }
            let start = [(col as f64 + 0.5) * CELL_M, (row as f64 + 0.5) * CELL_M];
            let within =
                |v: &[[f64; 2]], p: [f64; 2], d: f64| v.iter().any(|q| (q[0] - p[0]).hypot(q[1] - p[1]) < d);
            // A cell of a crowd already found, or next to a start already followed, leads to the
            // same centre.
            if within(&found, start, NEAR_FIELD_M.1) || within(&settled, start, NEAR_FIELD_M.0) {
                continue;
            }
            let s = c.settle(start, WINDOW_M);
            if within(&settled, s, 0.5 * NEAR_FIELD_M.0) {
                continue;
            }
            settled.push(s);
            // Too thin a crowd to be a tripod's: not worth the blind spot's pass over the ground.
            if median(sector_densities(c, s, NEAR_FIELD_M.0, NEAR_FIELD_M.1)) < NEAR_FIELD_RATIO * typical {
                continue;
            }
            let refined = blind_spot_centre(ground, s);
            let t = refined.unwrap_or(s);
            let tripod = looks_like_a_tripod(c, t, typical);
            tracing::debug!(
            "a crowd of ground returns settled at ({:.2}, {:.2}), its blind spot's centre {refined:.2?}: {}",
            s[0],
            s[1],
            if tripod { "a tripod" } else { "no tripod" }
        );
            if tripod && !within(&found, t, NEAR_FIELD_M.0) {
                found.push(t);
            }
        }
        found
    }

    /// The positions where a scanner stood ([`looks_like_a_tripod`]). A position found where
    /// some stems' lit sides happen to cross holds no such crowd (simulated single scan, seed 21: a
    /// second position 8.9 m from the scanner, which took 'seen' tops of 21 m for trees of 30 m).
    /// With no ground, every position is kept.
    pub fn confirmed(&self, positions: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
        if self.points.is_empty() {
            return positions;
        }
        let (c, median) = (&self.counts, self.typical);
        positions
        .into_iter()
        .filter(|&s| {
            let kept = looks_like_a_tripod(c, s, median);
            let ring = self::median(sector_densities(c, s, NEAR_FIELD_M.0, NEAR_FIELD_M.1));
            if kept {
                tracing::debug!(
                    "scan position ({:.2}, {:.2}) (local frame): {ring:.0} ground returns a m² 1–3 m (median sector) about it, the plot's median cell {median:.0}",
                    s[0],
                    s[1],
                );
            } else {
                tracing::info!(
                    "a scan position found at ({:.2}, {:.2}) (local frame) dropped: {ring:.0} ground returns a m² 1–3 m (median sector) about it, the plot's median cell {median:.0}",
                    s[0],
                    s[1],
                );
            }
            kept
        })
        .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ground returns over a 40 m square of scans at `scans` (x, y), each a 0.3° scan 1.5 m
    /// up, blind within `blind` m: a density of h / (δ² (r² + h²)^1.5) at range r (3 500
    /// returns a m² at 2 m, 50 at 10 m), at random angles.
    fn ground_of(scans: &[[f64; 2]], blind: f64) -> Vec<[f64; 2]> {
        let mut ground = Vec::new();
        let mut k = 7u64;
        let mut uniform = || {
            k = k
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (k >> 11) as f64 / (1u64 << 53) as f64
        };
        let (h, step) = (1.5f64, 0.3f64.to_radians());
        let dr = 0.01;
        for s in scans {
            let mut r = blind;
            while r < 30.0 {
                let density = h / (step * step * (r * r + h * h).powf(1.5));
                let expected = density * std::f64::consts::TAU * r * dr;
                let n = (expected + uniform()) as usize;
                for _ in 0..n {
                    let (a, rr) = (uniform() * std::f64::consts::TAU, r + dr * uniform());
                    let q = [s[0] + rr * a.cos(), s[1] + rr * a.sin()];
                    if q[0].abs() < 20.0 && q[1].abs() < 20.0 {
                        ground.push(q);
                    }
                }
                r += dr;
            }
        }
        ground
    }

    #[test]
    fn a_found_position_stands_where_the_ground_returns_crowd() {
        let ground = ground_of(&[[2.0, 3.0]], 0.8);
        let kept = Ground::new(&ground).confirmed(vec![[2.1, 2.9], [-8.0, 6.0]]);
        assert_eq!(kept, vec![[2.1, 2.9]]);
        assert_eq!(
            Ground::new(&[]).confirmed(vec![[-8.0, 6.0]]),
            vec![[-8.0, 6.0]],
            "no ground: kept"
        );
        assert!(Ground::new(&ground).confirmed(vec![]).is_empty());
    }

    #[test]
    fn merged_scans_are_found_where_each_crowds_the_ground() {
        // Four scans at the corners of a 15 m square, as a plot is often scanned, by a scanner
        // blind below 30° from the nadir (1.5 m up: 0.9 m about it) or below 40° of elevation
        // (1.8 m).
        let scans = [[-7.5, -7.5], [7.5, -7.5], [7.5, 7.5], [-7.5, 7.5]];
        for blind in [0.9, 1.8] {
            let found = Ground::new(&ground_of(&scans, blind)).tripods(100);
            assert_eq!(found.len(), 4, "blind spot {blind} m: {found:?}");
            for s in scans {
                assert!(
                    found.iter().any(|f| (f[0] - s[0]).hypot(f[1] - s[1]) < 0.2),
                    "blind spot {blind} m: {s:?} not among {found:?}"
                );
            }
        }
        assert_eq!(
            Ground::new(&ground_of(&scans, 0.9)).tripods(2).len(),
            2,
            "at most max"
        );
        // Two scans 5 m apart: two crowds, not one between them.
        let close = [[0.0, 0.0], [5.0, 0.0]];
        let found = Ground::new(&ground_of(&close, 0.9)).tripods(100);
        assert_eq!(found.len(), 2, "{found:?}");
    }

    #[test]
    fn a_stems_shadow_by_the_tripod_is_not_its_blind_spot() {
        // A 1 m stem 1.3 m east of the scanner: no ground returns behind it. Its shadow, 3 m
        // out, is deeper than the blind spot, but open outward.
        let (r, d) = (0.5f64, 1.3f64);
        let half = (r / d).asin();
        let ground: Vec<[f64; 2]> = ground_of(&[[0.0, 0.0]], 0.9)
            .into_iter()
            .filter(|q| !(q[1].atan2(q[0]).abs() < half && q[0].hypot(q[1]) > d - r))
            .collect();
        // Looked for from a metre east, as a crowd's mean drawn off by something near.
        let c = blind_spot_centre(&ground, [1.0, 0.0]).unwrap();
        assert!(c[0].hypot(c[1]) < 0.15, "{c:?}");
        let found = Ground::new(&ground).tripods(100);
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(found[0][0].hypot(found[0][1]) < 0.15, "{found:?}");
    }

    #[test]
    fn evenly_thinned_ground_or_none_holds_no_scanner() {
        let even: Vec<[f64; 2]> = (0..200)
            .flat_map(|i| (0..200).map(move |j| [0.2 * i as f64, 0.2 * j as f64]))
            .collect();
        assert!(Ground::new(&even).tripods(100).is_empty());
        assert!(Ground::new(&[]).tripods(100).is_empty());
        assert!(Ground::new(&[[1.0, 1.0]]).tripods(100).is_empty());
    }
}
