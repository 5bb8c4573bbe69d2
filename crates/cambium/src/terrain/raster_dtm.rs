//! A terrain model read from a DTM raster (a national terrain model, or one `cambium dtm`
//! wrote): the ground's elevation by bilinear interpolation between cell centres. Holes
//! (nodata cells) take the value of the nearest cell with one, and a position beyond the
//! raster that of its nearest edge — as lidR's `normalize_height` with a raster falls back to
//! the nearest cell (and warns), so that every point gets a height; [`RasterDtm::covers`] says
//! which points that was.

use super::TerrainModel;
use crate::raster::Raster;
use std::collections::VecDeque;

#[derive(Clone, Debug)]
pub struct RasterDtm {
    /// Every cell filled (holes by their nearest valued cell).
    grid: Raster,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RasterDtmError {
    #[error("the DTM has no cell with a value")]
    Empty,
}

impl RasterDtm {
    pub fn new(mut grid: Raster) -> Result<RasterDtm, RasterDtmError> {
        fill_holes(&mut grid)?;
        Ok(RasterDtm { grid })
    }

    /// The raster, holes filled.
    pub fn raster(&self) -> &Raster {
        &self.grid
    }

    /// Whether (x, y) lies on the raster (not beyond its edges).
    pub fn covers(&self, x: f64, y: f64) -> bool {
        self.grid.cell_of(x, y).is_some()
    }

    /// The raster's extent: [xmin, ymin, xmax, ymax].
    pub fn extent(&self) -> [f64; 4] {
        self.grid.extent()
    }
}

impl TerrainModel for RasterDtm {
    fn height(&self, x: f64, y: f64) -> f64 {
        if !(x.is_finite() && y.is_finite()) {
            return f64::NAN;
        }
        let g = &self.grid;
        // Fractional cell-centre coordinates, held on the raster: beyond it, the edge's value.
        let fx = ((x - g.x0) / g.res - 0.5).clamp(0.0, (g.nx - 1) as f64);
        let fy = ((g.y0 - y) / g.res - 0.5).clamp(0.0, (g.ny - 1) as f64);
        let (c0, r0) = (fx.floor() as usize, fy.floor() as usize);
        let (c1, r1) = ((c0 + 1).min(g.nx - 1), (r0 + 1).min(g.ny - 1));
        let (tx, ty) = (fx - c0 as f64, fy - r0 as f64);
        let v = |c: usize, r: usize| g.data[r * g.nx + c] as f64;
        v(c0, r0) * (1.0 - tx) * (1.0 - ty)
            + v(c1, r0) * tx * (1.0 - ty)
            + v(c0, r1) * (1.0 - tx) * ty
            + v(c1, r1) * tx * ty
    }
}

/// Gives each empty cell the value of its nearest valued one (breadth-first over the 8
/// neighbours from all valued cells at once: nearest in steps, which a hole a few cells wide
/// cannot tell from nearest in metres).
fn fill_holes(g: &mut Raster) -> Result<(), RasterDtmError> {
    let (nx, ny) = (g.nx, g.ny);
    let mut queue: VecDeque<usize> = VecDeque::new();
    let mut done = vec![false; nx * ny];
    for k in 0..nx * ny {
        if g.get(k % nx, k / nx).is_some() {
            done[k] = true;
            queue.push_back(k);
        }
    }
    if queue.is_empty() {
        return Err(RasterDtmError::Empty);
    }
    while let Some(k) = queue.pop_front() {
        let (c, r) = (k % nx, k / nx);
        let around: Vec<(usize, usize, isize, isize)> = g.cells_around(c, r, 1).collect();
        for (cc, rr, _, _) in around {
            let n = rr * nx + cc;
            if !done[n] {
                done[n] = true;
                g.data[n] = g.data[k];
                queue.push_back(n);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_is_read_back_exactly_between_cells_and_beyond_the_edges_is_held() {
        // z = 100 + 0.2 x − 0.1 y on 1 m cells over [0, 10]².
        let plane = |x: f64, y: f64| 100.0 + 0.2 * x - 0.1 * y;
        let r = Raster::from_fn(0.0, 0.01, 9.99, 9.99, 1.0, plane);
        let dtm = RasterDtm::new(r).unwrap();
        for (x, y) in [(0.5, 0.5), (3.3, 7.9), (9.5, 9.5), (5.0, 5.0)] {
            assert!((dtm.height(x, y) - plane(x, y)).abs() < 1e-4, "({x}, {y})");
            assert!(dtm.covers(x, y));
        }
        // Beyond the last cell centre: the edge's value, and not covered when off the raster.
        assert!((dtm.height(12.0, 5.5) - plane(9.5, 5.5)).abs() < 1e-4);
        assert!(!dtm.covers(12.0, 5.5));
        assert!(dtm.height(f64::NAN, 1.0).is_nan());
        assert_eq!(dtm.extent(), [0.0, 0.0, 10.0, 10.0]);
    }

    #[test]
    fn a_hole_takes_its_nearest_cell_and_an_empty_raster_is_refused() {
        let mut r = Raster::from_fn(0.0, 0.5, 4.99, 0.9, 1.0, |x, _| x);
        // Cells are row-major from the top; this one-row raster's cells 1..=3 are holes.
        for k in 1..=3 {
            r.data[k] = r.nodata;
        }
        let dtm = RasterDtm::new(r.clone()).unwrap();
        let filled: Vec<f32> = dtm.raster().data.clone();
        assert_eq!(filled, vec![0.5, 0.5, 0.5, 4.5, 4.5]);
        r.data.iter_mut().for_each(|v| *v = f32::NAN);
        assert_eq!(RasterDtm::new(r).unwrap_err(), RasterDtmError::Empty);
    }

    #[test]
    fn one_cell_is_a_flat_terrain() {
        let r = Raster::from_fn(0.0, 0.0, 0.5, 0.5, 1.0, |_, _| 7.0);
        let dtm = RasterDtm::new(r).unwrap();
        assert_eq!(dtm.height(-50.0, 80.0), 7.0);
    }
}
