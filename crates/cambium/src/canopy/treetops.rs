//! Treetops as local maxima of a canopy height model: a cell is a top when no cell within the
//! window is higher, and of equal cells in a window (a plateau) only the first in row order is.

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

/// Local maxima higher than `hmin`.
pub fn local_maxima(r: &Raster, w: &Window, hmin: f64) -> Vec<Top> {
    let mut tops = Vec::new();
    for row in 0..r.ny {
        for col in 0..r.nx {
            let Some(v) = r.get(col, row) else { continue };
            if (v as f64) < hmin {
                continue;
            }
            let rad = 0.5 * w.diameter(v as f64);
            let k = (rad / r.res).floor() as isize;
            let mut is_top = true;
            'win: for dr in -k..=k {
                for dc in -k..=k {
                    if dr == 0 && dc == 0 {
                        continue;
                    }
                    if ((dr * dr + dc * dc) as f64).sqrt() * r.res > rad + 1e-9 {
                        continue;
                    }
                    let (rr, cc) = (row as isize + dr, col as isize + dc);
                    if rr < 0 || cc < 0 || rr >= r.ny as isize || cc >= r.nx as isize {
                        continue;
                    }
                    if let Some(u) = r.get(cc as usize, rr as usize) {
                        let earlier = (rr, cc) < (row as isize, col as isize);
                        if u > v || (u == v && earlier) {
                            is_top = false;
                            break 'win;
                        }
                    }
                }
            }
            if is_top {
                let (x, y) = r.center(col, row);
                tops.push(Top { x, y, h: v as f64 });
            }
        }
    }
    tops
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_peaks_and_a_plateau() {
        let mut r = Raster::covering(0.0, 0.0, 9.9, 9.9, 1.0);
        for row in 0..r.ny {
            for col in 0..r.nx {
                let (x, y) = r.center(col, row);
                let a = 20.0 - ((x - 2.5).powi(2) + (y - 2.5).powi(2)).sqrt() * 3.0;
                let b = 15.0 - ((x - 7.5).powi(2) + (y - 7.5).powi(2)).sqrt() * 3.0;
                r.data[row * r.nx + col] = a.max(b).max(0.0) as f32;
            }
        }
        let t = local_maxima(&r, &Window::Fixed(3.0), 2.0);
        assert_eq!(t.len(), 2, "{t:?}");
        r.data.iter_mut().for_each(|v| *v = 5.0);
        assert_eq!(local_maxima(&r, &Window::Fixed(30.0), 2.0).len(), 1);
    }
}
