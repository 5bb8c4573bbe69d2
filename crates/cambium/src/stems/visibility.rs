//! Could a scanner standing still (TLS) have seen the space above a tree's highest point?
//!
//! A terrestrial scanner records, in each direction, the first surface its beam meets. So the
//! cloud itself tells, direction by direction, how far the scanner saw: a return nearer than a
//! place means the place was hidden; a return beyond it, or none at all (the beam went to the
//! sky), means the place was seen — and, holding no point, was empty. A crown top with open,
//! seen space above it is the tree's top; one with hidden space above may be a lower bound
//! (the upper crown behind nearer foliage).
//!
//! The scan positions come from the user, or from the stems: each shows the scanner its lit
//! side ([`scan_positions`]: one scan, or several merged, whose positions `tripods` reads
//! better from the ground returns).
//!
//! An airborne scanner (UAV LiDAR) looks down instead: a crown top was in its sight when the
//! first surface its pulses met there was that top, that is when nothing stands well above it
//! ([`FromAbove`]).

use crate::cloud::PointCloud;
use crate::raster::Raster;

/// Angular cell of the range maps (degrees): a few beam steps of a TLS scan (0.02–0.1°), so that
/// a cell holds returns even at the plot's edge.
const CELL_DEG: f64 = 0.2;
/// Memory of one scan position's range map (MB): 1800 × 901 cells of f32.
pub const MAP_MB: usize = 7;
/// A return counts as nearer than a place when it is this much nearer (m): the foliage around
/// the place itself does not hide it.
const MARGIN_M: f64 = 0.5;

/// Per scan position, the nearest return in each direction (azimuth × elevation cells).
pub struct Viewpoints {
    maps: Vec<RangeMap>,
}

struct RangeMap {
    origin: [f64; 3],
    n_az: usize,
    n_el: usize,
    near: Vec<f32>,
}

impl RangeMap {
    fn cell(&self, d: [f64; 3]) -> Option<(usize, usize, f64)> {
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if !(r > 1e-6) {
            return None;
        }
        let az = d[1].atan2(d[0]).to_degrees().rem_euclid(360.0);
        let el = (d[2] / r).clamp(-1.0, 1.0).asin().to_degrees() + 90.0;
        let a = ((az / CELL_DEG) as usize).min(self.n_az - 1);
        let e = ((el / CELL_DEG) as usize).min(self.n_el - 1);
        Some((a, e, r))
    }
}

impl Viewpoints {
    /// Range maps of `cloud` (all its points: ground, stems and crowns block beams alike) seen
    /// from each scan position (same CRS as the cloud).
    pub fn build(cloud: &PointCloud, scanners: &[[f64; 3]]) -> Viewpoints {
        let n_az = (360.0 / CELL_DEG).round() as usize;
        let n_el = (180.0 / CELL_DEG).round() as usize + 1;
        let maps = scanners
            .iter()
            .map(|&o| {
                let mut m = RangeMap {
                    origin: o,
                    n_az,
                    n_el,
                    near: vec![f32::INFINITY; n_az * n_el],
                };
                for i in 0..cloud.len() {
                    let d = [cloud.x[i] - o[0], cloud.y[i] - o[1], cloud.z[i] - o[2]];
                    if let Some((a, e, r)) = m.cell(d) {
                        let k = e * n_az + a;
                        m.near[k] = m.near[k].min(r as f32);
                    }
                }
                m
            })
            .collect();
        Viewpoints { maps }
    }

    /// Was `p` (same CRS) in sight of some scanner: in most of the cells around its direction,
    /// no return nearer than it?
    pub fn sees(&self, p: [f64; 3]) -> bool {
        self.maps.iter().any(|m| {
            let d = [p[0] - m.origin[0], p[1] - m.origin[1], p[2] - m.origin[2]];
            let Some((a, e, r)) = m.cell(d) else {
                return false;
            };
            let (mut open, mut all) = (0, 0);
            for de in -1i64..=1 {
                let ee = e as i64 + de;
                if ee < 0 || ee >= m.n_el as i64 {
                    continue;
                }
                for da in -1i64..=1 {
                    let aa = (a as i64 + da).rem_euclid(m.n_az as i64) as usize;
                    all += 1;
                    if f64::from(m.near[ee as usize * m.n_az + aa]) >= r - MARGIN_M {
                        open += 1;
                    }
                }
            }
            2 * open > all
        })
    }

    /// Was the space above a crown top at `top` (x, y, elevation) seen: at least two of the
    /// places 1, 2 and 3 m above it in sight?
    pub fn sees_above(&self, top: [f64; 3]) -> bool {
        [1.0, 2.0, 3.0]
            .iter()
            .filter(|dz| self.sees([top[0], top[1], top[2] + *dz]))
            .count()
            >= 2
    }
}

/// A stem as one scan position sees it: its centre and the unit direction from the centre to
/// the mean of its hits (the lit side faces the scanner).
#[derive(Clone, Copy, Debug)]
pub struct LitSide {
    pub centre: [f64; 2],
    pub toward: [f64; 2],
}

/// The position (x, y) of a single terrestrial scan: the point the stems' lit sides face, by
/// least squares over the lines from each stem's centre along its `toward` direction (weights
/// re-set from the distances to the lines, so a stem seen around its whole girth does not drag
/// the answer). `None` unless at least five stems face it: their directions within 15° of it
/// (median) and nine in ten with the scanner on their lit side — a cloud merged from several
/// scans, or a mobile scanner's, has stems lit from every side.
pub fn single_scan_position(stems: &[LitSide]) -> Option<[f64; 2]> {
    if stems.len() < 5 {
        return None;
    }
    let mut w = vec![1.0; stems.len()];
    let mut s = [0.0; 2];
    for _ in 0..10 {
        s = nearest_to_lines(stems, &w)?;
        for (l, wi) in stems.iter().zip(w.iter_mut()) {
            let d = [s[0] - l.centre[0], s[1] - l.centre[1]];
            let off = (d[0] * l.toward[1] - d[1] * l.toward[0]).abs();
            *wi = 1.0 / (1.0 + off * off);
        }
    }
    let mut angles: Vec<f64> = Vec::new();
    let mut in_front = 0;
    for l in stems {
        let d = [s[0] - l.centre[0], s[1] - l.centre[1]];
        let n = d[0].hypot(d[1]);
        if n < 1e-6 {
            continue;
        }
        let cos = (d[0] * l.toward[0] + d[1] * l.toward[1]) / n;
        in_front += usize::from(cos > 0.0);
        angles.push(cos.clamp(-1.0, 1.0).acos().to_degrees());
    }
    let k = angles.len() / 2;
    let median = *angles.select_nth_unstable_by(k, f64::total_cmp).1;
    (median <= 15.0 && 10 * in_front >= 9 * stems.len()).then_some(s)
}

/// Most scan positions [`scan_positions`] looks for.
const MAX_FOUND_SCANS: usize = 12;
/// A stem faces a position when its lit side points within this of it (degrees).
const FACING_DEG: f64 = 15.0;
/// Least share of the stems facing a single scan's position (%).
const SINGLE_SCAN_FACING_PCT: usize = 85;
/// Least share of the stems facing one of several positions found (%).
const MERGED_SCANS_FACING_PCT: usize = 75;

/// The positions (x, y) of the scans a terrestrial cloud was merged from, found from the
/// stems' lit sides: a single scan's by [`single_scan_position`] when 85 % of the stems face it
/// within 15°; else, one after another, the point most stems face (the crossing of two stems'
/// lines, over all pairs, that the most lines pass within 15° of, refined by least squares over
/// those), each taking its stems out, while at least five stems face the next; several count when
/// three in four stems face one of them, else none. Stems lit by two scans point between them, so a found position may stand where
/// no scanner did; it only widens what counts as seen.
pub fn scan_positions(stems: &[LitSide]) -> Vec<[f64; 2]> {
    let facing = |l: &LitSide, s: [f64; 2]| {
        let d = [s[0] - l.centre[0], s[1] - l.centre[1]];
        let n = d[0].hypot(d[1]);
        n > 1e-6 && (d[0] * l.toward[0] + d[1] * l.toward[1]) / n >= FACING_DEG.to_radians().cos()
    };
    if let Some(s) = single_scan_position(stems) {
        // One scan: its stems face it, nearly all (on single simulated scans 87–100 % within
        // 15°; merged scans 60–70 % face their best single point).
        let n = stems.iter().filter(|l| facing(l, s)).count();
        if 100 * n >= SINGLE_SCAN_FACING_PCT * stems.len() {
            return vec![s];
        }
    }
    let mut left: Vec<LitSide> = stems.to_vec();
    let mut found = Vec::new();
    while found.len() < MAX_FOUND_SCANS && left.len() >= 5 {
        let mut best: Option<(usize, [f64; 2])> = None;
        // Every pair up to 60 stems, about 60 partners a stem beyond: the cost stays ~n².
        let stride = (left.len() / 60).max(1);
        for i in 0..left.len() {
            for j in (i + 1..left.len()).step_by(stride) {
                let Some(x) = crossing(&left[i], &left[j]) else {
                    continue;
                };
                let n = left.iter().filter(|l| facing(l, x)).count();
                if best.is_none_or(|(b, _)| n > b) {
                    best = Some((n, x));
                }
            }
        }
        let Some((_, x)) = best.filter(|(n, _)| *n >= 5) else {
            break;
        };
        let inliers: Vec<LitSide> = left.iter().copied().filter(|l| facing(l, x)).collect();
        let s = nearest_to_lines(&inliers, &vec![1.0; inliers.len()]).unwrap_or(x);
        found.push(s);
        left.retain(|l| !facing(l, s) && !facing(l, x));
    }
    // Lines at random cross everywhere: several positions count only when they explain most
    // stems (merged simulated scans: 80–95 %; directions at random: under half).
    let explained = stems
        .iter()
        .filter(|l| found.iter().any(|&s| facing(l, s)))
        .count();
    if found.len() >= 2 && 100 * explained >= MERGED_SCANS_FACING_PCT * stems.len() {
        found
    } else {
        Vec::new()
    }
}

/// Where two stems' lines (each from its centre along its lit side) cross ahead of both.
fn crossing(a: &LitSide, b: &LitSide) -> Option<[f64; 2]> {
    let (u, v) = (a.toward, b.toward);
    let det = u[0] * -v[1] - u[1] * -v[0];
    if det.abs() < 0.05 {
        return None;
    }
    let d = [b.centre[0] - a.centre[0], b.centre[1] - a.centre[1]];
    let t = (d[0] * -v[1] - d[1] * -v[0]) / det;
    let w = (u[0] * d[1] - u[1] * d[0]) / det;
    (t > 0.0 && w > 0.0).then(|| [a.centre[0] + t * u[0], a.centre[1] + t * u[1]])
}

/// The point nearest to the stems' lines (each from its centre along its lit side) in weighted
/// least squares: Σ w (I − u uᵀ) s = Σ w (I − u uᵀ) c. `None` when the lines are parallel.
fn nearest_to_lines(stems: &[LitSide], w: &[f64]) -> Option<[f64; 2]> {
    let (mut a, mut b) = ([0.0; 3], [0.0; 2]);
    for (l, wi) in stems.iter().zip(w) {
        let u = l.toward;
        let m = [1.0 - u[0] * u[0], -u[0] * u[1], 1.0 - u[1] * u[1]];
        a[0] += wi * m[0];
        a[1] += wi * m[1];
        a[2] += wi * m[2];
        b[0] += wi * (m[0] * l.centre[0] + m[1] * l.centre[1]);
        b[1] += wi * (m[1] * l.centre[0] + m[2] * l.centre[1]);
    }
    let det = a[0] * a[2] - a[1] * a[1];
    (det.abs() > 1e-9 * (a[0] + a[2]).powi(2)).then(|| {
        [
            (a[2] * b[0] - a[1] * b[1]) / det,
            (a[0] * b[1] - a[1] * b[0]) / det,
        ]
    })
}

/// The canopy as an airborne scanner saw it: each cell's highest return (height above ground).
pub struct FromAbove {
    surface: Raster,
}

/// How far around a top (m) a higher return hides it: a cell and a half, for the top's
/// position (a stem axis carried up to the crown, or the crown's highest voxel).
const ABOVE_RADIUS_M: f64 = 0.75;
/// How much higher (m) a return must stand to hide a top: more than the voxel of the crown's
/// top and the spread of the highest returns over a crown's apex.
const ABOVE_MARGIN_M: f64 = 1.0;

impl FromAbove {
    /// From a highest-return surface (heights above ground), e.g. the CHM of
    /// `height::heights_from_treetops`.
    pub fn new(surface: Raster) -> FromAbove {
        FromAbove { surface }
    }

    /// Was a top at (x, y) and height `h` above ground the first surface seen from above: no
    /// return within [`ABOVE_RADIUS_M`] more than [`ABOVE_MARGIN_M`] higher?
    pub fn sees_top(&self, x: f64, y: f64, h: f64) -> bool {
        let r = &self.surface;
        let k = (ABOVE_RADIUS_M / r.res).ceil() as usize;
        let Some((c0, r0)) = r.cell_of(x, y) else {
            return true;
        };
        !r.cells_around(c0, r0, k).any(|(c, row, _, _)| {
            let (cx, cy) = r.center(c, row);
            (cx - x).hypot(cy - y) <= ABOVE_RADIUS_M + 0.5 * r.res
                && r.get(c, row).is_some_and(|v| v as f64 > h + ABOVE_MARGIN_M)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(pts: &[[f64; 3]]) -> PointCloud {
        let mut c = PointCloud::default();
        for p in pts {
            c.x.push(p[0]);
            c.y.push(p[1]);
            c.z.push(p[2]);
        }
        c
    }

    #[test]
    fn a_wall_hides_what_stands_behind_it_and_the_sky_is_open() {
        // A wall of returns 5 m east of a scanner at the origin, from 0 to 4 m up, sampled every
        // 0.1° or so as a scan would.
        let mut pts = Vec::new();
        for j in 0..1000 {
            for k in 0..400 {
                pts.push([5.0, -5.0 + 0.01 * j as f64, 0.01 * k as f64]);
            }
        }
        let v = Viewpoints::build(&cloud(&pts), &[[0.0, 0.0, 1.5]]);
        assert!(!v.sees([10.0, 0.0, 2.0]), "behind the wall");
        assert!(v.sees([4.0, 0.0, 2.0]), "in front of the wall");
        assert!(
            v.sees([10.0, 0.0, 12.0]),
            "above the wall: no return there, open sky"
        );
        assert!(
            v.sees([-10.0, 0.0, 2.0]),
            "behind the scanner: nothing in the way"
        );
        assert!(!v.sees_above([10.0, 0.0, 0.0]));
        assert!(v.sees_above([10.0, 0.0, 10.0]));
        // A second scanner west of the wall sees behind it.
        let v2 = Viewpoints::build(&cloud(&pts), &[[0.0, 0.0, 1.5], [20.0, 0.0, 1.5]]);
        assert!(v2.sees([10.0, 0.0, 2.0]));
    }

    #[test]
    fn one_scan_is_where_the_stems_lit_sides_face_and_two_are_not() {
        // Stems on a ring around a scanner at (3, -2), their lit sides facing it give or take a
        // few degrees; one stem seen from the wrong side.
        let scan = [3.0, -2.0];
        let mut stems: Vec<LitSide> = (0..20)
            .map(|k| {
                let a = k as f64 * 0.9;
                let r = 4.0 + (k % 5) as f64 * 3.0;
                let c = [scan[0] + r * a.cos(), scan[1] + r * a.sin()];
                let err = ((k * 7) % 11) as f64 - 5.0;
                let t = (a + std::f64::consts::PI + err.to_radians()).sin_cos();
                LitSide {
                    centre: c,
                    toward: [t.1, t.0],
                }
            })
            .collect();
        stems[3].toward = [-stems[3].toward[0], -stems[3].toward[1]];
        let s = single_scan_position(&stems).unwrap();
        assert!((s[0] - scan[0]).hypot(s[1] - scan[1]) < 0.3, "{s:?}");
        // A second scan at (-20, 10) lights half the stems from its side.
        for (k, l) in stems.iter_mut().enumerate().filter(|(k, _)| k % 2 == 0) {
            let _ = k;
            let d = [-20.0 - l.centre[0], 10.0 - l.centre[1]];
            let n = d[0].hypot(d[1]);
            l.toward = [d[0] / n, d[1] / n];
        }
        assert!(single_scan_position(&stems).is_none());
        assert!(single_scan_position(&stems[..4]).is_none());
    }

    #[test]
    fn merged_scans_give_several_positions_and_one_scan_one() {
        let scans = [[0.0, 0.0], [12.0, 9.0], [-10.0, 11.0]];
        let lit = |n: usize| -> Vec<LitSide> {
            (0..40)
                .map(|k| {
                    let a = k as f64 * 2.4;
                    let r = 3.0 + (k % 4) as f64 * 2.0;
                    let s = scans[k % n];
                    let c = [s[0] + r * a.cos(), s[1] + r * a.sin()];
                    let err = (((k * 7) % 11) as f64 - 5.0).to_radians();
                    let t = (a + std::f64::consts::PI + err).sin_cos();
                    LitSide {
                        centre: c,
                        toward: [t.1, t.0],
                    }
                })
                .collect()
        };
        let one = scan_positions(&lit(1));
        assert_eq!(one.len(), 1, "{one:?}");
        assert!(one[0][0].hypot(one[0][1]) < 0.3, "{one:?}");
        let three = scan_positions(&lit(3));
        assert!(three.len() >= 3, "{three:?}");
        for s in scans {
            assert!(
                three.iter().any(|f| (f[0] - s[0]).hypot(f[1] - s[1]) < 1.0),
                "{s:?} not among {three:?}"
            );
        }
        // Stems lit from everywhere (a mobile scanner): no position.
        let scattered: Vec<LitSide> = (0..40)
            .map(|k| {
                let a = k as f64 * 2.4;
                let t = (k as f64 * 1.7).sin_cos();
                LitSide {
                    centre: [10.0 * a.cos(), 10.0 * a.sin()],
                    toward: [t.1, t.0],
                }
            })
            .collect();
        let none = scan_positions(&scattered);
        assert!(none.is_empty(), "{none:?}");
    }

    #[test]
    fn from_above_a_top_under_a_canopy_was_not_seen() {
        // A cone crown 20 m high at the origin, its returns on a 0.25 m grid; and a trunk's
        // stray return at 6 m under it.
        let mut pts: Vec<[f64; 3]> = Vec::new();
        for i in -16..=16 {
            for j in -16..=16 {
                let (x, y) = (0.25 * i as f64, 0.25 * j as f64);
                let h = 20.0 - 3.0 * x.hypot(y);
                if h > 10.0 {
                    pts.push([x, y, h]);
                }
            }
        }
        pts.push([0.1, 0.1, 6.0]);
        let a = FromAbove::new(crate::canopy::chm_p2r(pts.len(), |i| Some(pts[i]), 0.5).unwrap());
        assert!(a.sees_top(0.0, 0.0, 20.0), "the apex");
        assert!(a.sees_top(0.3, -0.2, 19.5), "the apex, placed a little off");
        assert!(!a.sees_top(0.1, 0.1, 6.0), "the trunk's return under the crown");
        assert!(!a.sees_top(0.0, 0.0, 17.0), "three metres under the apex");
        assert!(a.sees_top(50.0, 50.0, 5.0), "off the surface: nothing above");
    }
}
