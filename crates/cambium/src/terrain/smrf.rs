//! Simple Morphological Filter (Pingel, Clarke & McBride 2013, "An improved simple
//! morphological filter for the terrain classification of airborne LIDAR data", ISPRS Journal
//! of Photogrammetry and Remote Sensing 77:21–30): the second ground filter, for steep or
//! sparse terrain where a cloth has to bend too far.
//!
//! 1. The lowest point of each `cell_m` cell; empty cells are filled from the nearest filled
//!    ones (inverse-distance mean of eight).
//! 2. That surface is opened (eroded, then dilated) by discs of growing radius, one cell at a
//!    time up to `window_m`; a cell is an object (not ground) when one opening lowers it by
//!    more than `slope` × the disc's radius, i.e. it stands out of the terrain more steeply than
//!    terrain can rise over that distance. The discs are the octagons of alternating 4- and
//!    8-neighbour steps, which keeps every opening a few passes over the grid.
//!    Low outliers are found the same way on the surface turned upside down, with discs up to
//!    2 m (the paper's step, with a small window of ours).
//! 3. The cells left are the provisional terrain; object and empty cells are filled again.
//! 4. A point is ground when it lies within `threshold_m` + `scalar` × the terrain's gradient
//!    of that terrain (bilinear), so steep ground keeps a wider band.
//!
//! Defaults are the paper's (and PDAL's `filters.smrf`): 1 m cells, slope 0.15, 18 m window,
//! 0.5 m threshold, scalar 1.25. The openings compare each with the one before (the paper's
//! progressive test), so on terrain nearly as steep as `slope` a wide object that the growing
//! discs eat away a little at a time can pass for ground: measured on a 12 m block 8 m high,
//! slopes up to 0.45 with `slope` 0.5 are clean, 0.6 with 0.65 leaves 3 % of points wrong.

use super::dtm::idw;
use super::GroundError;
use crate::cloud::PointCloud;
use crate::index::KdTree;
use rayon::prelude::*;

/// SMRF parameters (defaults from Pingel et al. 2013 / PDAL).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Smrf {
    /// Cell size of the minimum surface (m). Most cells should hold a ground return: where the
    /// ground is sparse (ALS under a dense canopy, ~1 ground point per m²) 2 m does better
    /// (lidaRtRee's Chablais 3 plot: 98.2 % of the provider's ground kept, 85.7 % with 1 m).
    pub cell_m: f64,
    /// Steepest rise of the terrain (m per m).
    pub slope: f64,
    /// Radius of the largest opening (m): about the half-width of the largest object.
    pub window_m: f64,
    /// Height band about the terrain that is ground (m) ...
    pub threshold_m: f64,
    /// ... widened by this many times the terrain's gradient.
    pub scalar: f64,
}

impl Default for Smrf {
    fn default() -> Self {
        Smrf {
            cell_m: 1.0,
            slope: 0.15,
            window_m: 18.0,
            threshold_m: 0.5,
            scalar: 1.25,
        }
    }
}

/// Largest radius of a low outlier (m).
const LOW_WINDOW_M: f64 = 2.0;

/// The most cells the surface may have (8 bytes each, a few copies).
const MAX_CELLS: usize = 50_000_000;

/// A grid of cells, row-major, `NaN` where empty.
struct Grid {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    z: Vec<f64>,
}

/// Per-point ground mask by SMRF. Points with non-finite coordinates are not ground.
pub fn smrf_ground(cloud: &PointCloud, p: &Smrf) -> Result<Vec<bool>, GroundError> {
    let n = cloud.len();
    if !(p.cell_m > 0.0 && p.cell_m.is_finite()) {
        return Err(GroundError::Parameter(format!(
            "SMRF cell must be positive, got {}",
            p.cell_m
        )));
    }
    if !(p.slope >= 0.0 && p.window_m >= 0.0 && p.threshold_m >= 0.0 && p.scalar >= 0.0) {
        return Err(GroundError::Parameter(
            "SMRF slope, window, threshold and scalar must be zero or more".into(),
        ));
    }
    let finite: Vec<usize> = (0..n)
        .filter(|&i| cloud.x[i].is_finite() && cloud.y[i].is_finite() && cloud.z[i].is_finite())
        .collect();
    if finite.is_empty() {
        return Ok(vec![false; n]);
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &i in &finite {
        x0 = x0.min(cloud.x[i]);
        y0 = y0.min(cloud.y[i]);
        x1 = x1.max(cloud.x[i]);
        y1 = y1.max(cloud.y[i]);
    }
    let c = p.cell_m;
    // Saturating: an absurd extent must be refused, not wrap round to a small grid.
    let span = |d: f64| ((d / c).floor() as u128).saturating_add(1);
    let cells = span(x1 - x0).saturating_mul(span(y1 - y0));
    if cells > MAX_CELLS as u128 {
        return Err(GroundError::TooLarge {
            width: x1 - x0,
            height: y1 - y0,
            res: c,
            cells,
            max: MAX_CELLS,
            option: "--smrf-cell",
        });
    }
    let nx = ((x1 - x0) / c).floor() as usize + 1;
    let ny = ((y1 - y0) / c).floor() as usize + 1;
    let mut zmin = Grid {
        x0,
        y0,
        cell: c,
        nx,
        ny,
        z: vec![f64::NAN; nx * ny],
    };
    for &i in &finite {
        let k = zmin.index(cloud.x[i], cloud.y[i]);
        let v = &mut zmin.z[k];
        // Also when the cell is still empty (NaN).
        if !(cloud.z[i] >= *v) {
            *v = cloud.z[i];
        }
    }
    let surface = fill_empty(&zmin.z, nx);
    // Objects stand out of the surface; low outliers (multipath, noise below the ground) are
    // the small objects of the surface turned upside down. Small: with the full window, the
    // ground about a large object would be a "low" rim of its upside-down pit.
    let mut object = objects(&surface, nx, ny, c, p);
    let upside_down: Vec<f64> = surface.iter().map(|v| -v).collect();
    let lows = Smrf {
        window_m: p.window_m.min(LOW_WINDOW_M),
        ..p.clone()
    };
    for (o, low) in object.iter_mut().zip(objects(&upside_down, nx, ny, c, &lows)) {
        *o |= low;
    }
    let mut kept = zmin.z.clone();
    for (v, &o) in kept.iter_mut().zip(&object) {
        if o {
            *v = f64::NAN;
        }
    }
    if kept.iter().all(|v| v.is_nan()) {
        // Everything stands out (a window larger than the cloud, say): keep the lowest surface.
        kept = zmin.z.clone();
    }
    let dem = Grid {
        z: fill_empty(&kept, nx),
        ..zmin
    };
    let gradient = dem.gradient();
    let mut ground = vec![false; n];
    let decide: Vec<(usize, bool)> = finite
        .par_iter()
        .map(|&i| {
            let (x, y) = (cloud.x[i], cloud.y[i]);
            let band = p.threshold_m + p.scalar * dem.bilinear_of(&gradient, x, y);
            (i, (cloud.z[i] - dem.bilinear_of(&dem.z, x, y)).abs() <= band)
        })
        .collect();
    for (i, g) in decide {
        ground[i] = g;
    }
    Ok(ground)
}

impl Grid {
    fn index(&self, x: f64, y: f64) -> usize {
        let col = (((x - self.x0) / self.cell).floor() as usize).min(self.nx - 1);
        let row = (((y - self.y0) / self.cell).floor() as usize).min(self.ny - 1);
        row * self.nx + col
    }

    /// Bilinear interpolation of `values` (on this grid, cell centres) at `(x, y)`; clamped at
    /// the edges.
    fn bilinear_of(&self, values: &[f64], x: f64, y: f64) -> f64 {
        let u = ((x - self.x0) / self.cell - 0.5).clamp(0.0, (self.nx - 1) as f64);
        let v = ((y - self.y0) / self.cell - 0.5).clamp(0.0, (self.ny - 1) as f64);
        let (c0, r0) = (u.floor() as usize, v.floor() as usize);
        let (c1, r1) = ((c0 + 1).min(self.nx - 1), (r0 + 1).min(self.ny - 1));
        let (fu, fv) = (u - c0 as f64, v - r0 as f64);
        let at = |c: usize, r: usize| values[r * self.nx + c];
        (1.0 - fv) * ((1.0 - fu) * at(c0, r0) + fu * at(c1, r0))
            + fv * ((1.0 - fu) * at(c0, r1) + fu * at(c1, r1))
    }

    /// Magnitude of the surface's gradient per cell (central differences, one-sided at edges).
    fn gradient(&self) -> Vec<f64> {
        let (nx, ny) = (self.nx, self.ny);
        let z = &self.z;
        (0..nx * ny)
            .map(|k| {
                let (col, row) = (k % nx, k / nx);
                let d = |a: usize, b: usize, steps: usize| {
                    if steps == 0 {
                        0.0
                    } else {
                        (z[b] - z[a]) / (steps as f64 * self.cell)
                    }
                };
                let (cl, cr) = (col.saturating_sub(1), (col + 1).min(nx - 1));
                let (rl, rr) = (row.saturating_sub(1), (row + 1).min(ny - 1));
                let gx = d(row * nx + cl, row * nx + cr, cr - cl);
                let gy = d(rl * nx + col, rr * nx + col, rr - rl);
                gx.hypot(gy)
            })
            .collect()
    }
}

/// Empty (NaN) cells take the inverse-distance mean of the 8 nearest filled cells (as the TIN
/// beyond its hull).
fn fill_empty(z: &[f64], nx: usize) -> Vec<f64> {
    let filled: Vec<usize> = (0..z.len()).filter(|&k| z[k].is_finite()).collect();
    if filled.len() == z.len() || filled.is_empty() {
        return z.to_vec();
    }
    let centre = |k: usize| [(k % nx) as f64, (k / nx) as f64];
    let tree = KdTree::build(&filled.iter().map(|&k| centre(k)).collect::<Vec<_>>());
    let values: Vec<f64> = filled.iter().map(|&k| z[k]).collect();
    (0..z.len())
        .into_par_iter()
        .map(|k| {
            if z[k].is_finite() {
                z[k]
            } else {
                idw(&tree, &values, centre(k))
            }
        })
        .collect()
}

/// The progressive opening: cells that one opening lowers by more than slope × radius.
fn objects(surface: &[f64], nx: usize, ny: usize, cell: f64, p: &Smrf) -> Vec<bool> {
    let radius_cells = (p.window_m / cell).ceil() as usize;
    let mut object = vec![false; surface.len()];
    let mut eroded = surface.to_vec();
    let mut last = surface.to_vec();
    for w in 1..=radius_cells {
        eroded = step(&eroded, nx, ny, w, f64::min);
        let mut opened = eroded.clone();
        for s in 1..=w {
            opened = step(&opened, nx, ny, s, f64::max);
        }
        let threshold = p.slope * w as f64 * cell;
        for k in 0..surface.len() {
            if last[k] - opened[k] > threshold {
                object[k] = true;
            }
        }
        last = opened;
    }
    object
}

/// One erosion (`f64::min`) or dilation (`f64::max`) step: over the 4-neighbourhood on odd
/// steps and the 8-neighbourhood on even ones, so that `w` steps reach an octagon of radius `w`.
fn step(z: &[f64], nx: usize, ny: usize, s: usize, f: fn(f64, f64) -> f64) -> Vec<f64> {
    let diagonal = s.is_multiple_of(2);
    let mut out = vec![0.0; z.len()];
    out.par_chunks_mut(nx).enumerate().for_each(|(row, line)| {
        let (r0, r1) = (row.saturating_sub(1), (row + 1).min(ny - 1));
        for (col, o) in line.iter_mut().enumerate() {
            let (c0, c1) = (col.saturating_sub(1), (col + 1).min(nx - 1));
            let mut v = z[row * nx + col];
            for r in r0..=r1 {
                for c in c0..=c1 {
                    if diagonal || r == row || c == col {
                        v = f(v, z[r * nx + c]);
                    }
                }
            }
            *o = v;
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 60 m × 60 m slope rising `rise` m per m towards +x, sampled every 0.5 m, with a 12 m
    /// square block 8 m high and a 2 m-wide, 15 m-high "tree" column on it.
    fn scene(rise: f64) -> (PointCloud, Vec<bool>) {
        let (mut pts, mut truth) = (Vec::new(), Vec::new());
        for i in 0..120 {
            for j in 0..120 {
                let (px, py) = (i as f64 * 0.5, j as f64 * 0.5);
                let g = rise * px + 0.05 * (py * 0.3).sin();
                let in_block = (20.0..32.0).contains(&px) && (20.0..32.0).contains(&py);
                let in_tree = (45.0..47.0).contains(&px) && (10.0..12.0).contains(&py);
                let h = if in_block {
                    8.0
                } else if in_tree {
                    15.0
                } else {
                    0.0
                };
                pts.push([px, py, g + h]);
                truth.push(h == 0.0);
            }
        }
        (PointCloud::from_xyz(&pts), truth)
    }

    fn agreement(got: &[bool], truth: &[bool]) -> f64 {
        got.iter().zip(truth).filter(|(a, b)| a == b).count() as f64 / got.len() as f64
    }

    #[test]
    fn separates_objects_from_flat_and_steep_ground() {
        for (rise, slope) in [(0.0, 0.15), (0.3, 0.4), (0.45, 0.5)] {
            let (cloud, truth) = scene(rise);
            let p = Smrf {
                slope,
                ..Smrf::default()
            };
            let got = smrf_ground(&cloud, &p).unwrap();
            let a = agreement(&got, &truth);
            assert!(a > 0.995, "rise {rise}: agreement {a}");
            // Every block and tree point is off the ground.
            assert!(got.iter().zip(&truth).all(|(g, t)| !g || *t), "rise {rise}");
        }
    }

    #[test]
    fn low_outliers_are_not_ground_and_do_not_pull_the_terrain_down() {
        let (mut cloud, mut truth) = scene(0.1);
        // Multipath returns 3 m below the ground in a few cells.
        for (x, y) in [(5.2, 5.2), (40.3, 50.1), (15.7, 33.3)] {
            cloud.x.push(x);
            cloud.y.push(y);
            cloud.z.push(0.1 * x - 3.0);
            truth.push(false);
        }
        let got = smrf_ground(&cloud, &Smrf::default()).unwrap();
        assert!(got[got.len() - 3..].iter().all(|g| !g));
        assert!(agreement(&got, &truth) > 0.995);
    }

    #[test]
    fn edge_cases() {
        let p = Smrf::default();
        assert!(smrf_ground(&PointCloud::from_xyz(&[]), &p).unwrap().is_empty());
        // One point is its own terrain.
        assert_eq!(
            smrf_ground(&PointCloud::from_xyz(&[[1.0, 2.0, 3.0]]), &p).unwrap(),
            vec![true]
        );
        // NaN points are never ground; collinear points still work.
        let c = PointCloud::from_xyz(&[
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.1],
            [2.0, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0],
        ]);
        assert_eq!(smrf_ground(&c, &p).unwrap(), vec![true, true, true, false]);
        let c = PointCloud::from_xyz(&[[f64::INFINITY, 0.0, 0.0]]);
        assert_eq!(smrf_ground(&c, &p).unwrap(), vec![false]);
        // A huge empty extent is refused before allocating.
        let c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1e7, 1e7, 0.0]]);
        let e = smrf_ground(&c, &p).unwrap_err();
        assert!(e.to_string().contains("--smrf-cell"), "{e}");
        assert!(smrf_ground(&c, &Smrf { cell_m: 0.0, ..p }).is_err());
        let c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1e300, 1e300, 0.0]]);
        assert!(smrf_ground(&c, &p)
            .unwrap_err()
            .to_string()
            .contains("--smrf-cell"));
    }
}
