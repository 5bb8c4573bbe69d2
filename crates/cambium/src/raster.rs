//! A single-band f32 raster georeferenced by its top-left corner and square cells.

use crate::cloud::Crs;

/// Cells are row-major from the top (north) row; `nodata` marks empty cells.
#[derive(Clone, Debug, PartialEq)]
pub struct Raster {
    /// x of the left edge, y of the top edge (CRS units).
    pub x0: f64,
    pub y0: f64,
    pub res: f64,
    pub nx: usize,
    pub ny: usize,
    pub data: Vec<f32>,
    pub nodata: f32,
    pub crs: Option<Crs>,
}

impl Raster {
    /// A raster covering `[xmin, xmax] × [ymin, ymax]` with cells of `res`, aligned on
    /// multiples of `res`, filled with `nodata`.
    pub fn covering(xmin: f64, ymin: f64, xmax: f64, ymax: f64, res: f64) -> Raster {
        let x0 = (xmin / res).floor() * res;
        let y1 = (ymax / res).ceil() * res;
        let nx = (((xmax - x0) / res).floor() as usize + 1).max(1);
        let ny = (((y1 - ymin) / res).floor() as usize + 1).max(1);
        Raster {
            x0,
            y0: y1,
            res,
            nx,
            ny,
            data: vec![-9999.0; nx * ny],
            nodata: -9999.0,
            crs: None,
        }
    }

    /// A raster covering the extent (as [`Raster::covering`]) with `f(x, y)` at each cell
    /// centre: a surface drawn from a formula, as tests and synthetic scenes need.
    pub fn from_fn(
        xmin: f64,
        ymin: f64,
        xmax: f64,
        ymax: f64,
        res: f64,
        f: impl Fn(f64, f64) -> f64,
    ) -> Raster {
        let mut r = Raster::covering(xmin, ymin, xmax, ymax, res);
        for row in 0..r.ny {
            for col in 0..r.nx {
                let (x, y) = r.center(col, row);
                r.data[row * r.nx + col] = f(x, y) as f32;
            }
        }
        r
    }

    /// Centre of cell (col, row).
    pub fn center(&self, col: usize, row: usize) -> (f64, f64) {
        (
            self.x0 + (col as f64 + 0.5) * self.res,
            self.y0 - (row as f64 + 0.5) * self.res,
        )
    }

    /// The cell holding (x, y), if inside (never for NaN).
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let c = ((x - self.x0) / self.res).floor();
        let r = ((self.y0 - y) / self.res).floor();
        // Written so that NaN coordinates fall outside.
        if !(c >= 0.0 && r >= 0.0 && c < self.nx as f64 && r < self.ny as f64) {
            return None;
        }
        Some((c as usize, r as usize))
    }

    /// The cell's value; `None` when it is empty or outside the grid (a column past the last
    /// would otherwise read the next row's first cells, a row past the last panic).
    pub fn get(&self, col: usize, row: usize) -> Option<f32> {
        if col >= self.nx || row >= self.ny {
            return None;
        }
        let v = self.data[row * self.nx + col];
        (v != self.nodata && !v.is_nan()).then_some(v)
    }

    /// The cells of the grid within `k` cells of (col, row) either way, with their offsets
    /// (dc, dr): the square's part that lies inside the grid.
    pub fn cells_around(
        &self,
        col: usize,
        row: usize,
        k: usize,
    ) -> impl Iterator<Item = (usize, usize, isize, isize)> + '_ {
        let (c0, c1) = (col.saturating_sub(k), (col + k).min(self.nx.saturating_sub(1)));
        let (r0, r1) = (row.saturating_sub(k), (row + k).min(self.ny.saturating_sub(1)));
        (r0..=r1).flat_map(move |r| {
            (c0..=c1).map(move |c| (c, r, c as isize - col as isize, r as isize - row as isize))
        })
    }

    /// Value at (x, y) (the cell's value, no interpolation).
    pub fn value_at(&self, x: f64, y: f64) -> Option<f32> {
        let (c, r) = self.cell_of(x, y)?;
        self.get(c, r)
    }

    /// Bilinear value between cell centres; `None` if a needed cell is empty or outside.
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f64> {
        self.cell_of(x, y)?;
        let fx = (x - self.x0) / self.res - 0.5;
        let fy = (self.y0 - y) / self.res - 0.5;
        let (c0, r0) = (fx.floor().max(0.0) as usize, fy.floor().max(0.0) as usize);
        let (c1, r1) = ((c0 + 1).min(self.nx - 1), (r0 + 1).min(self.ny - 1));
        let (tx, ty) = ((fx - c0 as f64).clamp(0.0, 1.0), (fy - r0 as f64).clamp(0.0, 1.0));
        let v = |c, r| self.get(c, r).map(|v| v as f64);
        Some(
            v(c0, r0)? * (1.0 - tx) * (1.0 - ty)
                + v(c1, r0)? * tx * (1.0 - ty)
                + v(c0, r1)? * (1.0 - tx) * ty
                + v(c1, r1)? * tx * ty,
        )
    }

    /// The grid's extent: [xmin, ymin, xmax, ymax] (cell edges, CRS units).
    pub fn extent(&self) -> [f64; 4] {
        [
            self.x0,
            self.y0 - self.ny as f64 * self.res,
            self.x0 + self.nx as f64 * self.res,
            self.y0,
        ]
    }

    /// Number of cells with a value.
    pub fn filled(&self) -> usize {
        self.data
            .iter()
            .filter(|&&v| v != self.nodata && !v.is_nan())
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_outside_the_grid_has_no_value() {
        let mut r = Raster::covering(0.0, 0.0, 4.0, 3.0, 1.0);
        r.data.iter_mut().for_each(|v| *v = 1.0);
        let (nx, ny) = (r.nx, r.ny);
        assert_eq!(r.get(nx - 1, ny - 1), Some(1.0));
        for (c, row) in [(nx, 0), (0, ny), (nx + 1, ny + 1), (usize::MAX, 0)] {
            assert_eq!(r.get(c, row), None, "({c}, {row})");
        }
    }

    #[test]
    fn the_cells_around_a_corner_stay_in_the_grid() {
        let r = Raster::covering(0.0, 0.0, 4.0, 3.0, 1.0);
        let (nx, ny) = (r.nx, r.ny);
        let cells: Vec<_> = r.cells_around(nx - 1, ny - 1, 2).collect();
        assert_eq!(cells.len(), 9);
        assert!(cells.iter().all(|&(c, row, _, _)| c < nx && row < ny));
        assert!(cells.contains(&(nx - 3, ny - 3, -2, -2)));
        assert_eq!(r.cells_around(0, 0, 1).count(), 4);
    }

    #[test]
    fn bilinear_values_inside_and_none_outside() {
        // z = x + 10 y over the 5 × 4 grid of 1 m cells covering x 0-5, y -1-3.
        let mut r = Raster::covering(0.0, 0.0, 4.0, 3.0, 1.0);
        for row in 0..r.ny {
            for col in 0..r.nx {
                let (x, y) = r.center(col, row);
                r.data[row * r.nx + col] = (x + 10.0 * y) as f32;
            }
        }
        assert!((r.bilinear(1.2, 1.7).unwrap() - 18.2).abs() < 1e-5);
        // Between the outer cell centres and the edge the edge cell's value holds.
        assert!((r.bilinear(0.1, 2.9).unwrap() - 25.5).abs() < 1e-5);
        for (x, y) in [
            (5.0, 1.0),
            (5.5, 1.0),
            (1.0, -1.1),
            (-0.1, 1.0),
            (1.0, 3.2),
            (f64::NAN, 1.0),
        ] {
            assert_eq!(r.bilinear(x, y), None, "({x}, {y})");
        }
        r.data[0] = r.nodata;
        assert_eq!(r.bilinear(0.9, 2.6), None);
    }
}
