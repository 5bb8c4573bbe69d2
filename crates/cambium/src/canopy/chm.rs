//! Point-to-raster canopy (or surface) model: each cell holds the highest value of the points
//! that fall in it (lidR's `p2r()` without its sub-circle), empty cells hold `nodata`.

use crate::raster::Raster;

/// The highest `h` of the points in each cell of `res` over their extent.
pub fn chm_p2r(x: &[f64], y: &[f64], h: &[f64], res: f64) -> Option<Raster> {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for i in 0..x.len() {
        if h[i].is_finite() {
            x0 = x0.min(x[i]);
            y0 = y0.min(y[i]);
            x1 = x1.max(x[i]);
            y1 = y1.max(y[i]);
        }
    }
    if x0 > x1 || ((x1 - x0) / res + 1.0) * ((y1 - y0) / res + 1.0) > 2e8 {
        return None;
    }
    let mut r = Raster::covering(x0, y0, x1, y1, res);
    for i in 0..x.len() {
        if !h[i].is_finite() {
            continue;
        }
        if let Some((c, row)) = r.cell_of(x[i], y[i]) {
            let v = &mut r.data[row * r.nx + c];
            if *v == r.nodata || (h[i] as f32) > *v {
                *v = h[i] as f32;
            }
        }
    }
    Some(r)
}
