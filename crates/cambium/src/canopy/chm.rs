//! Canopy (or surface) height rasters from the points: `rasterize_canopy(&pts, 0.5, &ChmMethod::..)`.
//!
//! Three strategies, as lidR's `rasterize_canopy` names them:
//! - [`ChmMethod::P2r`]: the highest point of each cell, each point optionally widened to a disc
//!   (lidR's `p2r(subcircle)`), empty cells stay `nodata`;
//! - [`ChmMethod::Tin`]: a Delaunay triangulation of the first returns, linear inside each
//!   triangle, triangles with an edge over `max_edge` dropped (lidR's `dsmtin(max_edge)`);
//! - [`ChmMethod::PitFree`]: Khosravipour et al. (2014), "Generating pit-free canopy height
//!   models from airborne lidar", PE&RS 80(9): TINs of the first returns above each height
//!   threshold, long triangles dropped so that a layer covers only the crowns above its
//!   threshold, and the highest layer wins in each cell (lidR's `pitfree()` defaults).

use crate::raster::Raster;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

/// Raster cells allowed in one canopy model (about 0.8 GB of f32).
pub const MAX_CELLS: f64 = 2e8;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum ChmMethod {
    /// Highest point per cell; with `subcircle` > 0 each point also stands for eight points on
    /// a circle of that radius around it (lidR `p2r(subcircle = 0)`).
    P2r { subcircle: f64 },
    /// Triangulated first returns; `max_edge` 0 keeps every triangle (lidR `dsmtin(max_edge = 0)`).
    Tin { max_edge: f64 },
    /// Pit-free layers (lidR `pitfree(thresholds = c(0, 2, 5, 10, 15), max_edge = c(0, 1))`):
    /// `max_edge.0` for the lowest layer, `max_edge.1` for the others.
    PitFree {
        thresholds: Vec<f64>,
        max_edge: (f64, f64),
        subcircle: f64,
    },
}

impl ChmMethod {
    pub fn p2r() -> ChmMethod {
        ChmMethod::P2r { subcircle: 0.0 }
    }
    pub fn tin() -> ChmMethod {
        ChmMethod::Tin { max_edge: 0.0 }
    }
    pub fn pitfree() -> ChmMethod {
        ChmMethod::PitFree {
            thresholds: vec![0.0, 2.0, 5.0, 10.0, 15.0],
            max_edge: (0.0, 1.0),
            subcircle: 0.0,
        }
    }
}

/// The points a canopy model is made of: positions, heights (above ground for a CHM, z for a
/// DSM) and, when known, which are first returns (the triangulations use only those).
#[derive(Clone, Copy, Debug)]
pub struct CanopyPoints<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub h: &'a [f64],
    pub first: Option<&'a [u8]>,
}

impl<'a> CanopyPoints<'a> {
    pub fn new(x: &'a [f64], y: &'a [f64], h: &'a [f64]) -> CanopyPoints<'a> {
        CanopyPoints { x, y, h, first: None }
    }

    /// A cloud's positions and first-return flags, with heights `h` (one per point).
    pub fn of_cloud(cloud: &'a crate::PointCloud, h: &'a [f64]) -> CanopyPoints<'a> {
        CanopyPoints {
            first: cloud.return_number.as_deref(),
            ..CanopyPoints::new(&cloud.x, &cloud.y, h)
        }
    }

    fn usable(&self, i: usize) -> bool {
        self.h[i].is_finite() && self.x[i].is_finite() && self.y[i].is_finite()
    }

    pub(crate) fn is_first(&self, i: usize) -> bool {
        self.first.is_none_or(|r| r[i] <= 1)
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChmError {
    #[error("no points with finite coordinates and heights")]
    Empty,
    #[error("{cells:.0} cells of {res} m would be needed (at most {MAX_CELLS:.0}): use a coarser --res")]
    TooLarge { cells: f64, res: f64 },
    #[error("cell size must be positive and finite, got {0}")]
    BadResolution(f64),
}

/// `[xmin, ymin, xmax, ymax]` of the points `usable` keeps; `None` when it keeps none.
pub(super) fn extent(pts: &CanopyPoints, usable: impl Fn(usize) -> bool) -> Option<[f64; 4]> {
    extent_of(
        (0..pts.x.len())
            .filter(|&i| usable(i))
            .map(|i| [pts.x[i], pts.y[i]]),
    )
}

fn extent_of(xy: impl Iterator<Item = [f64; 2]>) -> Option<[f64; 4]> {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for [x, y] in xy {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    (x0 <= x1).then_some([x0, y0, x1, y1])
}

/// Cells a raster of `res` over the extent needs (with a cell's margin each side).
fn cells_over([x0, y0, x1, y1]: [f64; 4], res: f64) -> f64 {
    ((x1 - x0) / res + 2.0) * ((y1 - y0) / res + 2.0)
}

/// Raises the cell under (x, y) to h (p2r's rule: the highest point).
fn raise_highest(r: &mut Raster, x: f64, y: f64, h: f32) {
    if let Some((c, row)) = r.cell_of(x, y) {
        let v = &mut r.data[row * r.nx + c];
        if *v == r.nodata || h > *v {
            *v = h;
        }
    }
}

/// The canopy model of `pts` at `res` by `how`, over the points' extent (cells aligned on
/// multiples of `res`).
pub fn rasterize_canopy(pts: &CanopyPoints, res: f64, how: &ChmMethod) -> Result<Raster, ChmError> {
    if !(res > 0.0 && res.is_finite()) {
        return Err(ChmError::BadResolution(res));
    }
    let n = pts.x.len();
    let ext = extent(pts, |i| pts.usable(i)).ok_or(ChmError::Empty)?;
    let [x0, y0, x1, y1] = ext;
    let cells = cells_over(ext, res);
    if cells > MAX_CELLS {
        return Err(ChmError::TooLarge { cells, res });
    }
    // A subcircle widens every point: the raster too.
    let pad = match how {
        ChmMethod::P2r { subcircle } | ChmMethod::PitFree { subcircle, .. } => subcircle.max(0.0),
        ChmMethod::Tin { .. } => 0.0,
    };
    let mut r = Raster::covering(x0 - pad, y0 - pad, x1 + pad, y1 + pad, res);
    match how {
        ChmMethod::P2r { subcircle } => p2r(&mut r, pts, *subcircle, |_| true),
        ChmMethod::Tin { max_edge } => {
            let idx: Vec<usize> = (0..n).filter(|&i| pts.usable(i) && pts.is_first(i)).collect();
            tin_layer(&mut r, pts, &idx, *max_edge);
        }
        ChmMethod::PitFree {
            thresholds,
            max_edge,
            subcircle,
        } => {
            let mut ts = thresholds.clone();
            ts.sort_by(f64::total_cmp);
            for (k, t) in ts.iter().enumerate() {
                let idx: Vec<usize> = (0..n)
                    .filter(|&i| pts.usable(i) && pts.is_first(i) && pts.h[i] >= *t)
                    .collect();
                let edge = if k == 0 { max_edge.0 } else { max_edge.1 };
                tin_layer(&mut r, pts, &idx, edge);
            }
            if *subcircle > 0.0 {
                p2r(&mut r, pts, *subcircle, |i| pts.is_first(i));
            }
        }
    }
    Ok(r)
}

/// Raises each cell to the highest point in it (and, with a subcircle, of the discs around the
/// points).
fn p2r(r: &mut Raster, pts: &CanopyPoints, subcircle: f64, keep: impl Fn(usize) -> bool) {
    let ring: Vec<(f64, f64)> = if subcircle > 0.0 {
        (0..8)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_4;
                (subcircle * a.cos(), subcircle * a.sin())
            })
            .collect()
    } else {
        Vec::new()
    };
    for i in 0..pts.x.len() {
        if !pts.usable(i) || !keep(i) {
            continue;
        }
        let h = pts.h[i] as f32;
        raise_highest(r, pts.x[i], pts.y[i], h);
        for (dx, dy) in &ring {
            raise_highest(r, pts.x[i] + dx, pts.y[i] + dy, h);
        }
    }
}

struct V {
    p: Point2<f64>,
    h: f64,
}

impl HasPosition for V {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

/// Raises cells to a TIN of the points `idx` (thinned first to the highest point of each
/// half-cell, as LAStools' `lasthin -highest` before a pit-free model), skipping triangles with
/// an edge longer than `max_edge` (0: none skipped).
fn tin_layer(r: &mut Raster, pts: &CanopyPoints, idx: &[usize], max_edge: f64) {
    if idx.len() < 3 {
        return;
    }
    let half = 0.5 * r.res;
    let (ox, oy) = (r.x0, r.y0);
    let mut keyed: Vec<((i64, i64), usize)> = idx
        .iter()
        .map(|&i| {
            (
                (
                    ((pts.x[i] - ox) / half).floor() as i64,
                    ((oy - pts.y[i]) / half).floor() as i64,
                ),
                i,
            )
        })
        .collect();
    keyed.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(pts.h[b.1].total_cmp(&pts.h[a.1])));
    keyed.dedup_by_key(|e| e.0);
    let verts: Vec<V> = keyed
        .iter()
        .map(|&(_, i)| V {
            p: Point2::new(pts.x[i] - ox, pts.y[i] - oy),
            h: pts.h[i],
        })
        .collect();
    let Ok(tri) = DelaunayTriangulation::<V>::bulk_load(verts) else {
        return;
    };
    let max2 = if max_edge > 0.0 {
        max_edge * max_edge
    } else {
        f64::INFINITY
    };
    let res = r.res;
    let nodata = r.nodata;
    for f in tri.inner_faces() {
        let v = f.vertices();
        let p = v.map(|v| v.position());
        let h = v.map(|v| v.data().h);
        let long = (0..3).any(|k| {
            let (a, b) = (p[k], p[(k + 1) % 3]);
            (a.x - b.x).powi(2) + (a.y - b.y).powi(2) > max2
        });
        if long {
            continue;
        }
        let det = (p[1].y - p[2].y) * (p[0].x - p[2].x) + (p[2].x - p[1].x) * (p[0].y - p[2].y);
        if det.abs() < 1e-12 {
            continue;
        }
        // Cells whose centres fall in the triangle (local x right, y up; rows go down).
        let xmin = p.iter().map(|q| q.x).fold(f64::MAX, f64::min);
        let xmax = p.iter().map(|q| q.x).fold(f64::MIN, f64::max);
        let ymin = p.iter().map(|q| q.y).fold(f64::MAX, f64::min);
        let ymax = p.iter().map(|q| q.y).fold(f64::MIN, f64::max);
        let c0 = ((xmin / res - 0.5).ceil().max(0.0)) as usize;
        let c1 = ((xmax / res - 0.5).floor()).min(r.nx as f64 - 1.0);
        let r0 = ((-ymax / res - 0.5).ceil().max(0.0)) as usize;
        let r1 = ((-ymin / res - 0.5).floor()).min(r.ny as f64 - 1.0);
        if c1 < 0.0 || r1 < 0.0 {
            continue;
        }
        for row in r0..=r1 as usize {
            let y = -(row as f64 + 0.5) * res;
            for col in c0..=c1 as usize {
                let x = (col as f64 + 0.5) * res;
                let l0 = ((p[1].y - p[2].y) * (x - p[2].x) + (p[2].x - p[1].x) * (y - p[2].y)) / det;
                let l1 = ((p[2].y - p[0].y) * (x - p[2].x) + (p[0].x - p[2].x) * (y - p[2].y)) / det;
                let l2 = 1.0 - l0 - l1;
                if l0 < -1e-9 || l1 < -1e-9 || l2 < -1e-9 {
                    continue;
                }
                let z = (l0 * h[0] + l1 * h[1] + l2 * h[2]) as f32;
                let cell = &mut r.data[row * r.nx + col];
                if *cell == nodata || z > *cell {
                    *cell = z;
                }
            }
        }
    }
}

/// The highest h of the points in each cell of `res` (p2r without a subcircle), the points
/// `point(0..n)` as `[x, y, h]` (`None`: left out) — read twice, not copied; `None` when no
/// point is usable or the extent is too large.
pub fn chm_p2r(n: usize, point: impl Fn(usize) -> Option<[f64; 3]>, res: f64) -> Option<Raster> {
    let usable = |i: usize| point(i).filter(|p| p.iter().all(|v| v.is_finite()));
    let ext = extent_of((0..n).filter_map(usable).map(|[x, y, _]| [x, y]))?;
    if !(res > 0.0) || cells_over(ext, res) > MAX_CELLS {
        return None;
    }
    let [x0, y0, x1, y1] = ext;
    let mut r = Raster::covering(x0, y0, x1, y1, res);
    for [x, y, h] in (0..n).filter_map(usable) {
        raise_highest(&mut r, x, y, h as f32);
    }
    Some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cone crown of height 20 m and radius 4 m sampled on a jittered 0.3 m grid, with a
    /// second return below every other first return (those make the pits of a p2r model).
    fn cone() -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<u8>) {
        let (mut x, mut y, mut h, mut rn) = (vec![], vec![], vec![], vec![]);
        let mut k = 0u32;
        for i in 0..40 {
            for j in 0..40 {
                k += 1;
                let jit = |s: u32| ((s.wrapping_mul(2654435761) >> 16) % 100) as f64 / 100.0 * 0.1;
                let (px, py) = (i as f64 * 0.3 + jit(k), j as f64 * 0.3 + jit(k + 7));
                let d = (px - 6.0).hypot(py - 6.0);
                let top = (20.0 - 2.0 * d).max(0.0);
                x.push(px);
                y.push(py);
                h.push(top);
                rn.push(1);
                if k.is_multiple_of(2) {
                    x.push(px + 0.05);
                    y.push(py);
                    h.push(top * 0.3);
                    rn.push(2);
                }
            }
        }
        (x, y, h, rn)
    }

    #[test]
    fn the_three_models_agree_on_a_cone_and_the_triangulations_have_no_pits() {
        let (x, y, h, rn) = cone();
        let pts = CanopyPoints {
            first: Some(&rn),
            ..CanopyPoints::new(&x, &y, &h)
        };
        let p2r = rasterize_canopy(&pts, 0.5, &ChmMethod::p2r()).unwrap();
        let tin = rasterize_canopy(&pts, 0.5, &ChmMethod::tin()).unwrap();
        let pf = rasterize_canopy(&pts, 0.5, &ChmMethod::pitfree()).unwrap();
        let (cx, cy) = (6.0, 6.0);
        for r in [&p2r, &tin, &pf] {
            let top = r.value_at(cx, cy).unwrap();
            assert!((top - 20.0).abs() < 0.8, "top {top}");
        }
        // Inside the crown the triangulated models follow the cone within the thinning error.
        for (px, py) in [(5.0, 6.0), (6.0, 4.2), (7.3, 7.1)] {
            let want = (20.0 - 2.0 * (px - cx).hypot(py - cy)) as f32;
            for r in [&tin, &pf] {
                let (c, row) = r.cell_of(px, py).unwrap();
                let (ccx, ccy) = r.center(c, row);
                let want_c = (20.0 - 2.0 * (ccx - cx).hypot(ccy - cy)) as f32;
                let v = r.get(c, row).unwrap();
                assert!((v - want_c).abs() < 1.0, "{v} vs {want_c} ({want})");
            }
        }
        assert!(pf.filled() >= tin.filled() - 2);
    }

    #[test]
    fn p2r_of_points_read_in_place_is_rasterize_canopys_p2r() {
        // The second returns left out by the closure, as if gone from the slices; a NaN kept
        // out by both.
        let (x, mut y, h, rn) = cone();
        y[5] = f64::NAN;
        let (mut fx, mut fy, mut fh) = (vec![], vec![], vec![]);
        for i in (0..x.len()).filter(|&i| rn[i] == 1) {
            fx.push(x[i]);
            fy.push(y[i]);
            fh.push(h[i]);
        }
        let want = rasterize_canopy(&CanopyPoints::new(&fx, &fy, &fh), 0.5, &ChmMethod::p2r()).unwrap();
        let got = chm_p2r(x.len(), |i| (rn[i] == 1).then(|| [x[i], y[i], h[i]]), 0.5).unwrap();
        assert_eq!(
            (got.x0, got.y0, got.nx, got.ny),
            (want.x0, want.y0, want.nx, want.ny)
        );
        assert_eq!(got.data, want.data);
        assert!(chm_p2r(3, |_| None, 0.5).is_none());
        assert!(chm_p2r(1, |_| Some([0.0, 0.0, 1.0]), 0.0).is_none());
        assert!(chm_p2r(2, |i| Some([i as f64 * 1e9, 0.0, 1.0]), 0.5).is_none());
    }

    #[test]
    fn subcircle_fills_gaps_and_bad_input_is_refused() {
        let x = [0.0, 3.0];
        let y = [0.0, 3.0];
        let h = [10.0, 12.0];
        let pts = CanopyPoints::new(&x, &y, &h);
        let plain = rasterize_canopy(&pts, 0.5, &ChmMethod::p2r()).unwrap();
        let wide = rasterize_canopy(&pts, 0.5, &ChmMethod::P2r { subcircle: 0.5 }).unwrap();
        assert_eq!(plain.filled(), 2);
        assert!(wide.filled() > 8);
        assert_eq!(
            rasterize_canopy(&pts, 0.0, &ChmMethod::p2r()),
            Err(ChmError::BadResolution(0.0))
        );
        let nan = [f64::NAN, f64::NAN];
        let e = rasterize_canopy(&CanopyPoints::new(&x, &y, &nan), 0.5, &ChmMethod::p2r());
        assert_eq!(e, Err(ChmError::Empty));
        let far = [0.0, 1e7];
        let e = rasterize_canopy(&CanopyPoints::new(&far, &far, &h), 0.1, &ChmMethod::p2r());
        assert!(matches!(e, Err(ChmError::TooLarge { .. })));
        // Fewer than three first returns: a triangulated model is empty, not an error.
        let t = rasterize_canopy(&pts, 0.5, &ChmMethod::tin()).unwrap();
        assert_eq!(t.filled(), 0);
    }
}
