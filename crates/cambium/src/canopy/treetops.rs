//! Treetops as local maxima of a canopy height model: a cell is a top when no cell within the
//! window is higher, and of equal cells in a window (a plateau) only the first in row order is.

use super::apex::{apex_rise, foliage_extinction};
use crate::raster::Raster;

/// The search window's radius as a function of the cell's height.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Window {
    /// A fixed circular window of this diameter (m), as lidR's `lmf(ws)`.
    Fixed(f64),
    /// Diameter a + b·h (m), clamped to [min, max].
    Linear { a: f64, b: f64, min: f64, max: f64 },
}

impl Window {
    pub fn diameter(&self, h: f64) -> f64 {
        match *self {
            Window::Fixed(d) => d,
            Window::Linear { a, b, min, max } => (a + b * h).clamp(min, max),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Top {
    pub x: f64,
    pub y: f64,
    pub h: f64,
}

/// Tops as a tree table (no DBH), e.g. to score them with [`crate::eval::evaluate`].
pub fn tops_as_rows<'a>(tops: impl IntoIterator<Item = &'a Top>) -> Vec<crate::io::table::TreeRow> {
    tops.into_iter()
        .map(|t| crate::io::table::TreeRow {
            id: None,
            x: t.x,
            y: t.y,
            dbh_m: None,
            height_m: Some(t.h),
        })
        .collect()
}

/// Local maxima higher than `hmin`.
pub fn local_maxima(r: &Raster, w: &Window, hmin: f64) -> Vec<Top> {
    local_maxima_with(r, r, w, hmin)
}

/// Local maxima of `surface` whose `height` (above ground, same grid) is at least `hmin`, the
/// window sized by that height. On a DSM with a CHM as `height`, crowns on a slope keep their
/// shape (lidaRtRee's `tree_segmentation(dem, dtm)`). A plateau (equal cells, each within
/// another's window) is one top, at its cell nearest the plateau's centre: a closing at a
/// coarse resolution leaves plateaus wider than the window, and each of their cells would
/// otherwise be a top.
pub fn local_maxima_with(surface: &Raster, height: &Raster, w: &Window, hmin: f64) -> Vec<Top> {
    let r = surface;
    // The window's cells within `rad` metres of (col, row), inside the raster.
    let window = |col: usize, row: usize, rad: f64| {
        let k = (rad / r.res).floor() as isize;
        (-k..=k)
            .flat_map(move |dr| (-k..=k).map(move |dc| (dr, dc)))
            .filter(move |&(dr, dc)| {
                (dr, dc) != (0, 0) && ((dr * dr + dc * dc) as f64).sqrt() * r.res <= rad + 1e-9
            })
            .map(move |(dr, dc)| (col as isize + dc, row as isize + dr))
            .filter(|&(cc, rr)| rr >= 0 && cc >= 0 && rr < r.ny as isize && cc < r.nx as isize)
            .map(|(cc, rr)| (cc as usize, rr as usize))
    };
    // At least the 8 neighbours: a window narrower than the cells would make every cell a top.
    let reach = |hv: f32| (0.5 * w.diameter(hv as f64)).max(r.res * std::f64::consts::SQRT_2);
    let radius = |col: usize, row: usize| height.get(col, row).map(reach);
    // Cells with no higher cell in their window.
    let mut candidate = vec![false; r.nx * r.ny];
    let mut order = Vec::new();
    for row in 0..r.ny {
        for col in 0..r.nx {
            let Some(v) = r.get(col, row) else { continue };
            let Some(hv) = height.get(col, row) else { continue };
            if (hv as f64) < hmin {
                continue;
            }
            if window(col, row, reach(hv)).all(|(cc, rr)| r.get(cc, rr).is_none_or(|u| u <= v)) {
                candidate[row * r.nx + col] = true;
                order.push((col, row));
            }
        }
    }
    // Plateaus: candidates of equal value reached window by window.
    let mut seen = vec![false; r.nx * r.ny];
    let mut tops = Vec::new();
    for &(col, row) in &order {
        if seen[row * r.nx + col] {
            continue;
        }
        let v = r.get(col, row);
        seen[row * r.nx + col] = true;
        let mut plateau = vec![(col, row)];
        let mut next = 0;
        while next < plateau.len() {
            let (c, rw) = plateau[next];
            next += 1;
            let rad = radius(c, rw).unwrap_or(0.0);
            for (cc, rr) in window(c, rw, rad) {
                let i = rr * r.nx + cc;
                if candidate[i] && !seen[i] && r.get(cc, rr) == v {
                    seen[i] = true;
                    plateau.push((cc, rr));
                }
            }
        }
        let n = plateau.len() as f64;
        let mc = plateau.iter().map(|p| p.0 as f64).sum::<f64>() / n;
        let mr = plateau.iter().map(|p| p.1 as f64).sum::<f64>() / n;
        let &(c, rw) = plateau
            .iter()
            .min_by(|a, b| {
                let d = |p: &&(usize, usize)| (p.0 as f64 - mc).powi(2) + (p.1 as f64 - mr).powi(2);
                d(a).total_cmp(&d(b)).then((a.1, a.0).cmp(&(b.1, b.0)))
            })
            .expect("a plateau has its first cell");
        let (x, y) = r.center(c, rw);
        tops.push(Top {
            x,
            y,
            h: height.get(c, rw).unwrap_or(0.0) as f64,
        });
    }
    tops
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_peaks_and_a_plateau() {
        let mut r = Raster::from_fn(0.0, 0.0, 9.9, 9.9, 1.0, |x, y| {
            let a = 20.0 - (x - 2.5).hypot(y - 2.5) * 3.0;
            let b = 15.0 - (x - 7.5).hypot(y - 7.5) * 3.0;
            a.max(b).max(0.0)
        });
        let t = local_maxima(&r, &Window::Fixed(3.0), 2.0);
        assert_eq!(t.len(), 2, "{t:?}");
        r.data.iter_mut().for_each(|v| *v = 5.0);
        assert_eq!(local_maxima(&r, &Window::Fixed(30.0), 2.0).len(), 1);
    }

    #[test]
    fn a_plateau_wider_than_the_window_is_one_top_at_its_centre() {
        // A flat 4 m disc at 20 m (what a closing leaves on a coarse grid), a 2 m window.
        let r = Raster::from_fn(0.0, 0.0, 19.9, 19.9, 0.5, |x, y| {
            let d = (x - 10.0).hypot(y - 10.0);
            if d <= 2.0 {
                20.0
            } else {
                (20.0 - 2.0 * (d - 2.0)).max(0.0)
            }
        });
        let t = local_maxima(&r, &Window::Fixed(2.0), 2.0);
        assert_eq!(t.len(), 1, "{t:?}");
        assert!((t[0].x - 10.0).hypot(t[0].y - 10.0) < 0.5, "{t:?}");
    }

    #[test]
    fn a_window_narrower_than_a_cell_still_spans_the_neighbours() {
        // One cone on 1 m cells; a 0.5 m window holds no other cell's centre.
        let r = Raster::from_fn(0.0, 0.0, 9.9, 9.9, 1.0, |x, y| 15.0 - (x - 5.0).hypot(y - 5.0));
        assert_eq!(local_maxima(&r, &Window::Fixed(0.5), 2.0).len(), 1);
    }

    #[test]
    fn the_detector_on_a_chm_finds_each_cone_at_its_apex() {
        // Two cones 6 m apart on 0.5 m cells, a flat 2 m understorey the detector's hmin drops.
        let chm = Raster::from_fn(0.0, 0.0, 19.9, 11.9, 0.5, |x, y| {
            let a = 24.0 - 3.0 * (x - 6.75).hypot(y - 6.25);
            let b = 18.0 - 3.0 * (x - 12.75).hypot(y - 6.25);
            a.max(b).max(2.0)
        });
        let (tops, _) = detect_treetops_on_chm(&chm, &Treetops::default());
        assert_eq!(tops.len(), 2, "{tops:?}");
        let mut tops = tops;
        tops.sort_by(|a, b| b.h.total_cmp(&a.h));
        for (t, (x, h)) in tops.iter().zip([(6.75, 24.0), (12.75, 18.0)]) {
            assert!((t.x - x).abs() < 0.3 && (t.y - 6.25).abs() < 0.3, "{t:?}");
            assert!((t.h - h).abs() < 0.01, "{t:?}");
        }
    }

    #[test]
    fn the_closing_disc_is_in_metres() {
        assert_eq!(closing_cells(2.5, 0.5), 5);
        assert_eq!(closing_cells(2.5, 1.0), 3);
        assert_eq!(closing_cells(2.5, 2.0), 1);
        assert_eq!(closing_cells(0.0, 0.5), 1);
        assert_eq!(closing_cells(f64::NAN, 0.5), 1);
    }
}

/// Treetops on the points (lidR's `locate_trees(las, lmf(ws, hmin))`): a point is a top when no
/// point within the window (diameter from its own height) is higher; among equal heights in a
/// window the first point in input order is the top. `h` is the height above ground.
pub fn local_maxima_points(x: &[f64], y: &[f64], h: &[f64], w: &Window, hmin: f64) -> Vec<Top> {
    use rayon::prelude::*;
    let n = x.len();
    let ok = |i: usize| h[i].is_finite() && x[i].is_finite() && y[i].is_finite();
    // Only the highest point of a cell whose diagonal is the smallest window radius can be a
    // top (any other point of the cell has a higher one within its window): a few queries
    // instead of one a point, with the same answer.
    let r_min = 0.5
        * match *w {
            Window::Fixed(d) => d,
            Window::Linear { a, b, min, max } if b >= 0.0 => (a + b * hmin).clamp(min, max),
            Window::Linear { min, .. } => min,
        };
    let cell = (r_min / std::f64::consts::SQRT_2).max(1e-3);
    let mut best: crate::index::FxHashMap<(i64, i64), usize> = Default::default();
    for i in (0..n).filter(|&i| ok(i) && h[i] >= hmin) {
        let k = ((x[i] / cell).floor() as i64, (y[i] / cell).floor() as i64);
        let e = best.entry(k).or_insert(i);
        if h[i] > h[*e] {
            *e = i;
        }
    }
    let mut cand: Vec<usize> = best.into_values().collect();
    cand.sort_unstable();
    let pts: Vec<[f64; 2]> = (0..n)
        .map(|i| if ok(i) { [x[i], y[i]] } else { [f64::MAX, f64::MAX] })
        .collect();
    let tree = crate::index::KdTree::build(&pts);
    cand.into_par_iter()
        .filter(|&i| {
            let mut top = true;
            tree.for_each_within(&pts[i], 0.5 * w.diameter(h[i]), |j, _| {
                if ok(j) && (h[j] > h[i] || (h[j] == h[i] && j < i)) {
                    top = false;
                }
            });
            top
        })
        .map(|i| Top {
            x: x[i],
            y: y[i],
            h: h[i],
        })
        .collect()
}

impl std::str::FromStr for Window {
    type Err = String;
    /// `5` (a fixed 5 m window) or `a + b*h` (e.g. `2 + 0.15*h`), clamped to 0.5–30 m.
    fn from_str(s: &str) -> Result<Window, String> {
        let t: String = s.chars().filter(|c| !c.is_whitespace()).collect();
        if let Ok(d) = t.parse::<f64>() {
            return if d > 0.0 {
                Ok(Window::Fixed(d))
            } else {
                Err(format!("window {d} m must be positive"))
            };
        }
        let bad = || format!("expected a window in metres or 'a + b*h', got '{s}'");
        let (mut a, mut b) = (0.0, 0.0);
        for term in t.replace('-', "+-").split('+').filter(|p| !p.is_empty()) {
            if let Some(c) = term.strip_suffix("*h") {
                b += c.parse::<f64>().map_err(|_| bad())?;
            } else if term == "h" {
                b += 1.0;
            } else {
                a += term.parse::<f64>().map_err(|_| bad())?;
            }
        }
        Ok(Window::Linear {
            a,
            b,
            min: 0.5,
            max: 30.0,
        })
    }
}

/// cambium's treetop detector (the default of `cambium treetops`), after Monnet (2011, PhD
/// thesis, Univ. Grenoble, §6.2; lidaRtRee `tree_segmentation`): a highest-point surface,
/// pits closed by a grey closing (5 cells) and smoothed by a Gaussian (σ 0.3 m), then local
/// maxima in a window that grows with height (1 m + 0.1 h across) at least `hmin` (5 m,
/// lidaRtRee's `maxima_selection`) above ground. With elevations given, maxima are sought on
/// the surface model and only selected by height above ground, so that crowns on steep slopes
/// are not tilted by the normalisation. An optional crown-aware test keeps a maximum only if it
/// rises by `prominence` (m, and share of its height) above the saddle joining it to a higher
/// top: a bump on a broad crown has a shallow saddle, two touching conifers a deep one.
/// Measured: `cargo run --release -p cambium-sim --example treetops_eval` (simulated ALS) and
/// `cargo run --release -p cambium --example treetops_file MixedConifer.laz`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Treetops {
    /// Surface cell size (m).
    pub res: f64,
    /// Closing disc across (m; the nearest odd number of cells, none below 2) and Gaussian σ
    /// (m). lidaRtRee closes with 5 cells of 0.5 m; in metres, a coarser grid closes the same
    /// gaps instead of a wider disc's.
    pub closing_m: f64,
    pub sigma: f64,
    /// Window of the local-maximum test, diameter as a function of height above ground.
    pub window: Window,
    /// Lowest top (m above ground).
    pub hmin: f64,
    /// A top must rise above its saddle to a higher top by max(prominence.0, prominence.1 × h);
    /// (0, 0) switches the test off.
    pub prominence: (f64, f64),
    /// Report each top's height as its apex, estimated from its highest return, how sparsely
    /// and steeply its crown was sampled and how deep first returns enter the foliage
    /// ([`apex_rise`]), rather than the highest return itself.
    #[serde(default = "yes")]
    pub apex: bool,
    /// The foliage's extinction (per metre of path) for the apex estimate: `None` estimates it
    /// from the cloud ([`foliage_extinction`]; geometry alone when the cloud cannot tell),
    /// `Some(0.0)` leaves the penetration out (opaque crowns).
    #[serde(default)]
    pub crown_extinction: Option<f64>,
}

fn yes() -> bool {
    true
}

impl Default for Treetops {
    fn default() -> Self {
        Treetops {
            res: 0.5,
            closing_m: 2.5,
            sigma: 0.3,
            window: Window::Linear {
                a: 1.0,
                b: 0.1,
                min: 1.0,
                max: 6.0,
            },
            hmin: 5.0,
            prominence: (0.0, 0.0),
            apex: true,
            crown_extinction: None,
        }
    }
}

/// Treetops from the points by the default detector, with the filtered surface it used.
/// `pts.h` is the height above ground; `z`, when given, the points' elevations: maxima are
/// then found on the surface model (crowns on a slope are not tilted by the normalisation) and
/// only their selection uses heights above ground.
pub fn detect_treetops(
    pts: &super::chm::CanopyPoints,
    z: Option<&[f64]>,
    p: &Treetops,
) -> Result<(Vec<Top>, Raster), super::chm::ChmError> {
    let grid = super::highest::HighestPoints::of_points(pts, z, p.res)?;
    Ok(detect_treetops_in(&grid, p))
}

/// The default detector on a grid of each cell's highest point, e.g. gathered from a file as
/// it streams past (the grid's cell size stands for `p.res`); with the filtered surface it
/// used. The grid's key
/// is the surface (heights above ground, or elevations for maxima on the surface model); tops
/// are selected by height above ground.
pub fn detect_treetops_in(grid: &super::highest::HighestPoints, p: &Treetops) -> (Vec<Top>, Raster) {
    let (mut tops, surface) = filtered_maxima(&grid.key, &grid.heights(), p);
    // Each top at its highest point: the highest of the cells' highest returns within a cell
    // and a half of the filtered maximum.
    let reach = 1.5 * grid.key.res;
    let k = match p.crown_extinction {
        _ if !p.apex => 0.0,
        Some(k) => k,
        None => match foliage_extinction(grid, p.hmin) {
            Some(k) => {
                tracing::info!("apex heights: foliage extinction {k:.2} per m, read from the first returns");
                k
            }
            None => {
                tracing::info!("apex heights: too few level canopy cells to read the foliage's extinction; the sampling geometry alone");
                0.0
            }
        },
    };
    for t in &mut tops {
        if let Some((x, y, key, h)) = grid.highest_within(t.x, t.y, reach) {
            let rise = if p.apex {
                apex_rise(grid, x, y, key as f64, k)
            } else {
                0.0
            };
            *t = Top { x, y, h: h + rise };
        }
    }
    (tops, surface)
}

/// A disc `d` metres across in cells of `res`: the nearest odd count (1 for none).
fn closing_cells(d: f64, res: f64) -> usize {
    if !(d > 0.0 && res > 0.0) {
        return 1;
    }
    (((d / res - 1.0) / 2.0).round().max(0.0) as usize) * 2 + 1
}

/// The default detector on a canopy height model (a raster read from a GeoTIFF, as lidR's
/// `locate_trees(chm, ..)`), with the filtered surface it used: the same filters, window and
/// selection as on the points, each top then at the CHM's highest cell within a cell and a
/// half of the filtered maximum, and its height that cell's. No apex estimate: a raster does
/// not tell how densely the crown was sampled. `p.res` is the raster's own.
pub fn detect_treetops_on_chm(chm: &Raster, p: &Treetops) -> (Vec<Top>, Raster) {
    let (mut tops, surface) = filtered_maxima(chm, chm, p);
    for t in &mut tops {
        let Some((c, r)) = chm.cell_of(t.x, t.y) else {
            continue;
        };
        let best = chm
            .cells_around(c, r, 1)
            .filter(|&(_, _, dc, dr)| ((dc * dc + dr * dr) as f64).sqrt() <= 1.5)
            .filter_map(|(cc, rr, _, _)| chm.get(cc, rr).map(|v| (v, cc, rr)))
            .max_by(|a, b| a.0.total_cmp(&b.0).then((b.2, b.1).cmp(&(a.2, a.1))));
        if let Some((v, cc, rr)) = best {
            let (x, y) = chm.center(cc, rr);
            *t = Top { x, y, h: v as f64 };
        }
    }
    (tops, surface)
}

/// The detector's maxima: `key` (the surface, heights or elevations) with holes filled, closed
/// and smoothed, its local maxima selected by `height` (above ground, same grid) and by
/// prominence; with the filtered surface.
fn filtered_maxima(key: &Raster, height: &Raster, p: &Treetops) -> (Vec<Top>, Raster) {
    use super::smooth::{smooth, Smooth};
    let mut surface = fill_holes(key, 2);
    let closing = closing_cells(p.closing_m, key.res);
    if closing > 1 {
        surface = smooth(&surface, &Smooth::Closing { size: closing });
    }
    if p.sigma > 0.0 {
        surface = smooth(&surface, &Smooth::Gaussian { sigma: p.sigma });
    }
    let height = fill_holes(height, 2);
    let candidates = local_maxima_with(&surface, &height, &p.window, p.hmin);
    let prom = prominences(&surface);
    let mut tops: Vec<Top> = Vec::new();
    for t in candidates {
        let Some((c, row)) = surface.cell_of(t.x, t.y) else {
            continue;
        };
        let pr = prom[row * surface.nx + c];
        if pr < p.prominence.0.max(p.prominence.1 * t.h) as f32 {
            continue;
        }
        tops.push(t);
    }
    (tops, surface)
}

/// Empty cells take the mean of their filled neighbours, `passes` times (density gaps inside
/// a crown would otherwise cut it in two).
fn fill_holes(r: &Raster, passes: usize) -> Raster {
    let mut out = r.clone();
    for _ in 0..passes {
        let prev = out.clone();
        for row in 0..r.ny {
            for col in 0..r.nx {
                if prev.get(col, row).is_some() {
                    continue;
                }
                let (mut s, mut n) = (0.0f32, 0);
                for (dr, dc) in [
                    (-1, 0),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (-1, 1),
                    (1, -1),
                    (1, 1),
                ] {
                    let (rr, cc) = (row as isize + dr, col as isize + dc);
                    if rr < 0 || cc < 0 || rr >= r.ny as isize || cc >= r.nx as isize {
                        continue;
                    }
                    if let Some(v) = prev.get(cc as usize, rr as usize) {
                        s += v;
                        n += 1;
                    }
                }
                if n >= 3 {
                    out.data[row * r.nx + col] = s / n as f32;
                }
            }
        }
    }
    out
}

/// Per cell: for a peak, its height above the highest saddle joining it to a higher peak
/// (infinite for the highest of its patch); 0 for any other cell. Cells are merged in order of
/// decreasing height with a union–find (the topographic prominence of each peak).
pub fn prominences(r: &Raster) -> Vec<f32> {
    let n = r.nx * r.ny;
    let mut order: Vec<u32> = (0..n as u32)
        .filter(|&i| r.get(i as usize % r.nx, i as usize / r.nx).is_some())
        .collect();
    order.sort_unstable_by(|&a, &b| r.data[b as usize].total_cmp(&r.data[a as usize]).then(a.cmp(&b)));
    let mut parent: Vec<u32> = vec![u32::MAX; n];
    let mut peak: Vec<u32> = vec![u32::MAX; n];
    let mut prom = vec![0.0f32; n];
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let g = parent[parent[i as usize] as usize];
            parent[i as usize] = g;
            i = g;
        }
        i
    }
    let (nx, ny) = (r.nx as isize, r.ny as isize);
    for &i in &order {
        let (row, col) = ((i as usize / r.nx) as isize, (i as usize % r.nx) as isize);
        parent[i as usize] = i;
        peak[i as usize] = i;
        let h = r.data[i as usize];
        for dr in -1..=1isize {
            for dc in -1..=1isize {
                let (rr, cc) = (row + dr, col + dc);
                if (dr == 0 && dc == 0) || rr < 0 || cc < 0 || rr >= ny || cc >= nx {
                    continue;
                }
                let j = (rr * nx + cc) as u32;
                if parent[j as usize] == u32::MAX {
                    continue;
                }
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a == b {
                    continue;
                }
                let (pa, pb) = (peak[a as usize], peak[b as usize]);
                let a_higher = (r.data[pa as usize], std::cmp::Reverse(pa))
                    > (r.data[pb as usize], std::cmp::Reverse(pb));
                let (win, lose) = if a_higher { (a, b) } else { (b, a) };
                let lp = peak[lose as usize];
                if lp != i {
                    prom[lp as usize] = r.data[lp as usize] - h;
                }
                parent[lose as usize] = win;
            }
        }
    }
    for &i in &order {
        if find(&mut parent, i) == i && peak[i as usize] != u32::MAX {
            prom[peak[i as usize] as usize] = f32::INFINITY;
        }
    }
    prom
}

#[cfg(test)]
mod point_tests {
    use super::*;

    #[test]
    fn tops_on_points_and_window_parsing() {
        let x = [0.0, 1.0, 2.0, 10.0, 10.5];
        let y = [0.0; 5];
        let h = [10.0, 12.0, 11.0, 8.0, 8.0];
        let t = local_maxima_points(&x, &y, &h, &Window::Fixed(5.0), 2.0);
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].x, t[1].x), (1.0, 10.0));
        assert_eq!("5".parse::<Window>().unwrap(), Window::Fixed(5.0));
        assert_eq!("2 + 0.15*h".parse::<Window>().unwrap().diameter(20.0), 5.0);
        assert!("2 + x".parse::<Window>().is_err());
    }
}
