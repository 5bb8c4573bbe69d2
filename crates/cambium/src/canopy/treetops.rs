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

/// Treetops on the points (lidR's `locate_trees(las, lmf(ws, hmin))`): a point is a top when no
/// point within the window (diameter from its own height) is higher; among equal heights in a
/// window the first point in input order is the top. `h` is the height above ground.
pub fn local_maxima_points(x: &[f64], y: &[f64], h: &[f64], w: &Window, hmin: f64) -> Vec<Top> {
    use rayon::prelude::*;
    let pts: Vec<[f64; 2]> = x.iter().zip(y).map(|(&a, &b)| [a, b]).collect();
    let tree = crate::index::KdTree::build(&pts);
    (0..x.len())
        .into_par_iter()
        .filter(|&i| h[i].is_finite() && h[i] >= hmin)
        .filter(|&i| {
            let mut top = true;
            tree.for_each_within(&pts[i], 0.5 * w.diameter(h[i]), |j, _| {
                if h[j] > h[i] || (h[j] == h[i] && j < i) {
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
