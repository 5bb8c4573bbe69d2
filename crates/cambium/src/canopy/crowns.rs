//! Crowns on a canopy height model, grown from treetops: `segment_crowns(&chm, &tops, &CrownMethod::..)`.
//!
//! - [`CrownMethod::Watershed`]: marker-controlled watershed — cells are flooded from the tops
//!   downhill in order of decreasing height, each taking the crown it is first reached from, so
//!   crowns meet in the valleys between them; cells below `th_tree` or below `min_prop` × the
//!   crown's top stay out (lidaRtRee's `seg_adjust(prop = 0.3, min.value = 2)`).
//! - [`CrownMethod::Dalponte2016`]: seeded region growing of Dalponte & Coomes (2016),
//!   "Tree-centric mapping of forest carbon density from airborne laser scanning and
//!   hyperspectral data", Methods Ecol. Evol. 7: a neighbour joins a crown when it is above
//!   `th_tree`, above `th_seed` × the top, above `th_cr` × the crown's mean height, not more
//!   than 5 % above the top, and within `max_cr` / 2 cells of it (lidR's `dalponte2016`
//!   defaults 2, 0.45, 0.55, 10).

use super::treetops::Top;
use crate::raster::Raster;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum CrownMethod {
    Watershed {
        th_tree: f64,
        min_prop: f64,
    },
    Dalponte2016 {
        th_tree: f64,
        th_seed: f64,
        th_cr: f64,
        max_cr: f64,
    },
}

impl CrownMethod {
    pub fn watershed() -> CrownMethod {
        CrownMethod::Watershed {
            th_tree: 2.0,
            min_prop: 0.3,
        }
    }
    pub fn dalponte2016() -> CrownMethod {
        CrownMethod::Dalponte2016 {
            th_tree: 2.0,
            th_seed: 0.45,
            th_cr: 0.55,
            max_cr: 10.0,
        }
    }
}

/// One crown: the treetop it grew from and its size.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Crown {
    /// 1-based, the index of its top in the input plus one.
    pub id: u32,
    pub top: Top,
    pub cells: usize,
    pub area_m2: f64,
    /// Diameter of the circle of the same area.
    pub diameter_m: f64,
}

#[derive(Clone, Debug)]
pub struct Crowns {
    /// Per CHM cell (row-major, as the raster): crown id, 0 outside every crown.
    pub labels: Vec<u32>,
    pub crowns: Vec<Crown>,
    pub nx: usize,
    pub ny: usize,
}

/// Crowns grown from `tops` on `chm`. Tops outside the raster or on empty cells get a crown of
/// no cells; two tops in one cell share it (the first one wins).
pub fn segment_crowns(chm: &Raster, tops: &[Top], how: &CrownMethod) -> Crowns {
    let n = chm.nx * chm.ny;
    let mut labels = vec![0u32; n];
    let mut seed_cell = vec![None; tops.len()];
    for (k, t) in tops.iter().enumerate() {
        if let Some((c, r)) = chm.cell_of(t.x, t.y) {
            let i = r * chm.nx + c;
            if chm.get(c, r).is_some() && labels[i] == 0 {
                labels[i] = k as u32 + 1;
                seed_cell[k] = Some(i);
            }
        }
    }
    match *how {
        CrownMethod::Watershed { th_tree, min_prop } => {
            watershed(chm, tops, &mut labels, &seed_cell, th_tree, min_prop)
        }
        CrownMethod::Dalponte2016 {
            th_tree,
            th_seed,
            th_cr,
            max_cr,
        } => dalponte(chm, &mut labels, &seed_cell, th_tree, th_seed, th_cr, max_cr),
    }
    let mut cells = vec![0usize; tops.len()];
    for &l in &labels {
        if l != 0 {
            cells[l as usize - 1] += 1;
        }
    }
    let cell_area = chm.res * chm.res;
    let crowns = tops
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let area = cells[k] as f64 * cell_area;
            Crown {
                id: k as u32 + 1,
                top: *t,
                cells: cells[k],
                area_m2: area,
                diameter_m: (4.0 * area / std::f64::consts::PI).sqrt(),
            }
        })
        .collect();
    Crowns {
        labels,
        crowns,
        nx: chm.nx,
        ny: chm.ny,
    }
}

/// Crowns grow through edge neighbours only, so each is one piece with a simple outline.
fn neighbours4(i: usize, nx: usize, ny: usize) -> impl Iterator<Item = usize> {
    let (r, c) = ((i / nx) as isize, (i % nx) as isize);
    [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)]
        .into_iter()
        .filter_map(move |(dr, dc)| {
            let (rr, cc) = (r + dr, c + dc);
            (rr >= 0 && cc >= 0 && rr < ny as isize && cc < nx as isize)
                .then(|| rr as usize * nx + cc as usize)
        })
}

/// Orders cells by height, highest first, ties by index; f32 heights map to a sortable key.
pub(crate) fn key(v: f32) -> u32 {
    let b = v.to_bits();
    if b >> 31 == 1 {
        !b
    } else {
        b | (1 << 31)
    }
}

fn watershed(
    chm: &Raster,
    tops: &[Top],
    labels: &mut [u32],
    seeds: &[Option<usize>],
    th_tree: f64,
    min_prop: f64,
) {
    let (nx, ny) = (chm.nx, chm.ny);
    let mut heap = BinaryHeap::new();
    for s in seeds.iter().flatten() {
        heap.push((key(chm.data[*s]), Reverse(*s)));
    }
    while let Some((_, Reverse(i))) = heap.pop() {
        let l = labels[i];
        let floor = th_tree.max(min_prop * tops[l as usize - 1].h) as f32;
        for j in neighbours4(i, nx, ny) {
            if labels[j] != 0 {
                continue;
            }
            let Some(v) = chm.get(j % nx, j / nx) else {
                continue;
            };
            if v < floor {
                continue;
            }
            labels[j] = l;
            heap.push((key(v), Reverse(j)));
        }
    }
}

fn dalponte(
    chm: &Raster,
    labels: &mut [u32],
    seeds: &[Option<usize>],
    th_tree: f64,
    th_seed: f64,
    th_cr: f64,
    max_cr: f64,
) {
    let (nx, ny) = (chm.nx, chm.ny);
    let k = seeds.len();
    let mut sum = vec![0.0f64; k];
    let mut count = vec![0usize; k];
    let mut frontier: Vec<Vec<usize>> = vec![Vec::new(); k];
    let seed_h: Vec<f64> = seeds
        .iter()
        .map(|s| s.map_or(0.0, |i| chm.data[i] as f64))
        .collect();
    for (t, s) in seeds.iter().enumerate() {
        if let Some(i) = *s {
            sum[t] = seed_h[t];
            count[t] = 1;
            frontier[t].push(i);
        }
    }
    let reach2 = (0.5 * max_cr).powi(2);
    // All crowns grow one ring at a time, so none races ahead of its neighbours.
    loop {
        let mut claims: Vec<(usize, u32)> = Vec::new();
        for t in 0..k {
            let Some(s) = seeds[t] else { continue };
            let (sr, sc) = ((s / nx) as f64, (s % nx) as f64);
            let mean = sum[t] / count[t] as f64;
            for &i in &frontier[t] {
                let (r, c) = ((i / nx) as isize, (i % nx) as isize);
                for (dr, dc) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= ny as isize || cc >= nx as isize {
                        continue;
                    }
                    let j = rr as usize * nx + cc as usize;
                    if labels[j] != 0 {
                        continue;
                    }
                    let Some(v) = chm.get(cc as usize, rr as usize) else {
                        continue;
                    };
                    let v = v as f64;
                    let d2 = (rr as f64 - sr).powi(2) + (cc as f64 - sc).powi(2);
                    if v > th_tree
                        && v > th_seed * seed_h[t]
                        && v > th_cr * mean
                        && v <= 1.05 * seed_h[t]
                        && d2 <= reach2
                    {
                        claims.push((j, t as u32 + 1));
                    }
                }
            }
        }
        if claims.is_empty() {
            break;
        }
        // A cell claimed by two crowns in one ring goes to the one with the higher top.
        claims.sort_unstable_by(|a, b| {
            a.0.cmp(&b.0)
                .then(seed_h[b.1 as usize - 1].total_cmp(&seed_h[a.1 as usize - 1]))
        });
        claims.dedup_by_key(|c| c.0);
        for f in &mut frontier {
            f.clear();
        }
        for (j, l) in claims {
            labels[j] = l;
            let t = l as usize - 1;
            sum[t] += chm.data[j] as f64;
            count[t] += 1;
            frontier[t].push(j);
        }
    }
}

/// The outline of each crown as a closed ring of cell corners (x, y in the raster's CRS),
/// following the crown's outer boundary; holes are not traced. Crowns of no cells get none.
pub fn outlines(chm: &Raster, c: &Crowns) -> Vec<Option<Vec<[f64; 2]>>> {
    let (nx, ny) = (c.nx, c.ny);
    // Directed boundary edges with the crown on their left, between corner (col, row) indices.
    let mut edges: Vec<Vec<((usize, usize), (usize, usize))>> = vec![Vec::new(); c.crowns.len()];
    let lab = |col: isize, row: isize| -> u32 {
        if col < 0 || row < 0 || col >= nx as isize || row >= ny as isize {
            0
        } else {
            c.labels[row as usize * nx + col as usize]
        }
    };
    for row in 0..ny {
        for col in 0..nx {
            let l = c.labels[row * nx + col];
            if l == 0 {
                continue;
            }
            let (ci, ri) = (col as isize, row as isize);
            let e = &mut edges[l as usize - 1];
            // Rows grow downwards, so counter-clockwise on the map is: bottom edge west→east,
            // right edge south→north, top edge east→west, left edge north→south.
            if lab(ci, ri + 1) != l {
                e.push(((col, row + 1), (col + 1, row + 1)));
            }
            if lab(ci + 1, ri) != l {
                e.push(((col + 1, row + 1), (col + 1, row)));
            }
            if lab(ci, ri - 1) != l {
                e.push(((col + 1, row), (col, row)));
            }
            if lab(ci - 1, ri) != l {
                e.push(((col, row), (col, row + 1)));
            }
        }
    }
    edges
        .into_iter()
        .map(|e| {
            if e.is_empty() {
                return None;
            }
            let rings = chain(e);
            let corner =
                |(cc, rr): (usize, usize)| [chm.x0 + cc as f64 * chm.res, chm.y0 - rr as f64 * chm.res];
            rings
                .into_iter()
                .map(|r| r.into_iter().map(corner).collect::<Vec<_>>())
                .max_by(|a, b| ring_area(a).abs().total_cmp(&ring_area(b).abs()))
        })
        .collect()
}

/// Links directed edges into closed rings; at a corner with two ways out, the one turning
/// most to the left keeps the ring simple.
fn chain(mut e: Vec<((usize, usize), (usize, usize))>) -> Vec<Vec<(usize, usize)>> {
    e.sort_unstable();
    let mut used = vec![false; e.len()];
    let mut rings = Vec::new();
    for start in 0..e.len() {
        if used[start] {
            continue;
        }
        used[start] = true;
        let mut ring = vec![e[start].0];
        let (mut prev, mut cur) = e[start];
        while cur != e[start].0 {
            ring.push(cur);
            let lo = e.partition_point(|x| x.0 < cur);
            let mut pick: Option<usize> = None;
            let din = (cur.0 as i64 - prev.0 as i64, cur.1 as i64 - prev.1 as i64);
            for (k, x) in e.iter().enumerate().skip(lo) {
                if x.0 != cur {
                    break;
                }
                if used[k] {
                    continue;
                }
                let dout = (x.1 .0 as i64 - cur.0 as i64, x.1 .1 as i64 - cur.1 as i64);
                // In (col, row-down) coordinates a left turn on the map has a negative cross.
                let turn = din.0 * dout.1 - din.1 * dout.0;
                let better = match pick {
                    None => true,
                    Some(p) => {
                        let d = (e[p].1 .0 as i64 - cur.0 as i64, e[p].1 .1 as i64 - cur.1 as i64);
                        turn < din.0 * d.1 - din.1 * d.0
                    }
                };
                if better {
                    pick = Some(k);
                }
            }
            let Some(k) = pick else { break };
            used[k] = true;
            prev = cur;
            cur = e[k].1;
        }
        ring.push(e[start].0);
        rings.push(drop_collinear(ring));
    }
    rings
}

/// Keeps only the corners of a closed ring (first = last) of axis-aligned steps.
fn drop_collinear(ring: Vec<(usize, usize)>) -> Vec<(usize, usize)> {
    let n = ring.len() - 1;
    if n < 4 {
        return ring;
    }
    let turn = |a: (usize, usize), b: (usize, usize), c: (usize, usize)| {
        let (d1, d2) = (
            (b.0 as i64 - a.0 as i64, b.1 as i64 - a.1 as i64),
            (c.0 as i64 - b.0 as i64, c.1 as i64 - b.1 as i64),
        );
        d1.0 * d2.1 - d1.1 * d2.0 != 0
    };
    let mut out: Vec<(usize, usize)> = (0..n)
        .filter(|&i| turn(ring[(i + n - 1) % n], ring[i], ring[(i + 1) % n]))
        .map(|i| ring[i])
        .collect();
    out.push(out[0]);
    out
}

/// Signed area (counter-clockwise positive).
pub fn ring_area(r: &[[f64; 2]]) -> f64 {
    0.5 * r
        .windows(2)
        .map(|w| w[0][0] * w[1][1] - w[1][0] * w[0][1])
        .sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two cone crowns, tops 20 m at (5, 5) and 16 m at (12, 5), on 0.5 m cells.
    fn two_cones() -> (Raster, Vec<Top>) {
        let r = Raster::from_fn(0.0, 0.0, 17.9, 9.9, 0.5, |x, y| {
            let a = 20.0 - 3.0 * (x - 5.0).hypot(y - 5.0);
            let b = 16.0 - 3.0 * (x - 12.0).hypot(y - 5.0);
            a.max(b).max(0.5)
        });
        let tops = vec![
            Top {
                x: 5.2,
                y: 5.2,
                h: 20.0,
            },
            Top {
                x: 12.2,
                y: 5.2,
                h: 16.0,
            },
        ];
        (r, tops)
    }

    #[test]
    fn both_methods_split_two_crowns_at_the_valley() {
        let (r, tops) = two_cones();
        for how in [CrownMethod::watershed(), CrownMethod::dalponte2016()] {
            let c = segment_crowns(&r, &tops, &how);
            assert_eq!(c.crowns.len(), 2);
            for cr in &c.crowns {
                assert!(cr.cells > 20, "{how:?}: {cr:?}");
            }
            // Cells left of the valley (x ≈ 8.9) belong to the first crown.
            let lab = |x: f64, y: f64| {
                let (col, row) = r.cell_of(x, y).unwrap();
                c.labels[row * r.nx + col]
            };
            assert_eq!(lab(6.0, 5.0), 1, "{how:?}");
            assert_eq!(lab(11.0, 5.0), 2, "{how:?}");
            if matches!(how, CrownMethod::Watershed { .. }) {
                assert_eq!(lab(8.4, 5.0), 1);
                assert_eq!(lab(9.6, 5.0), 2);
            }
            // Outlines close, and enclose their crown's area.
            let o = outlines(&r, &c);
            for (cr, ring) in c.crowns.iter().zip(&o) {
                let ring = ring.as_ref().unwrap();
                assert_eq!(ring.first(), ring.last());
                assert!(
                    (ring_area(ring) - cr.area_m2).abs() < 1e-6,
                    "{how:?}: {} vs {}",
                    ring_area(ring),
                    cr.area_m2
                );
            }
        }
        // Dalponte stops at max_cr / 2 cells: a small max_cr gives small crowns.
        let small = segment_crowns(
            &r,
            &tops,
            &CrownMethod::Dalponte2016 {
                th_tree: 2.0,
                th_seed: 0.45,
                th_cr: 0.55,
                max_cr: 4.0,
            },
        );
        assert!(small.crowns[0].cells <= 13, "{}", small.crowns[0].cells);
    }

    #[test]
    fn tops_off_the_raster_and_no_tops() {
        let (r, _) = two_cones();
        let far = [Top {
            x: 100.0,
            y: 100.0,
            h: 20.0,
        }];
        let c = segment_crowns(&r, &far, &CrownMethod::watershed());
        assert_eq!(c.crowns[0].cells, 0);
        assert!(outlines(&r, &c)[0].is_none());
        let c = segment_crowns(&r, &[], &CrownMethod::dalponte2016());
        assert!(c.crowns.is_empty() && c.labels.iter().all(|&l| l == 0));
    }
}
