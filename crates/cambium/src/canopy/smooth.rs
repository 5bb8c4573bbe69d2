//! Raster filters for canopy models: `smooth(&chm, &Smooth::Gaussian { sigma: 0.5 })`.
//!
//! Empty cells stay empty and never feed their neighbours. `Closing` (a grey-level dilation then
//! erosion with a disc) fills pits narrower than the disc without moving crown edges, as the
//! first step of Monnet (2011)'s treetop detection (lidaRtRee `dem_filtering`).

use crate::raster::Raster;
use rayon::prelude::*;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "filter", rename_all = "snake_case")]
pub enum Smooth {
    /// Mean over a square of `size` cells (odd).
    Mean { size: usize },
    /// Median over a square of `size` cells (odd).
    Median { size: usize },
    /// Gaussian of standard deviation `sigma` in metres (truncated at 3 σ).
    Gaussian { sigma: f64 },
    /// Grey closing with a disc of `size` cells across.
    Closing { size: usize },
    /// Closing by reconstruction with a disc of `size` cells across: fills the pits the closing
    /// fills (enclosed and narrower than the disc) but leaves every other shape as it was, so a
    /// small crown beside a taller one keeps its peak instead of becoming the taller one's
    /// shoulder (Soille 2003, *Morphological Image Analysis*, §6.3.7).
    FillPits { size: usize },
}

impl std::str::FromStr for Smooth {
    type Err = String;
    /// `mean:3`, `median:3`, `gaussian:0.5` (σ in m), `closing:5`.
    fn from_str(s: &str) -> Result<Smooth, String> {
        let (name, v) = s.split_once(':').unwrap_or((s, ""));
        let bad =
            || format!("expected mean:N, median:N, gaussian:SIGMA_M, closing:N or fillpits:N, got '{s}'");
        let cells = || -> Result<usize, String> {
            let n: usize = v.parse().map_err(|_| bad())?;
            if n == 0 || n.is_multiple_of(2) || n > 101 {
                return Err(format!(
                    "'{s}': the window must be an odd number of cells, 1 to 101"
                ));
            }
            Ok(n)
        };
        match name {
            "mean" => Ok(Smooth::Mean { size: cells()? }),
            "median" => Ok(Smooth::Median { size: cells()? }),
            "closing" => Ok(Smooth::Closing { size: cells()? }),
            "fillpits" => Ok(Smooth::FillPits { size: cells()? }),
            "gaussian" => {
                let sigma: f64 = v.parse().map_err(|_| bad())?;
                if !(sigma > 0.0 && sigma < 100.0) {
                    return Err(format!("'{s}': sigma must be between 0 and 100 m"));
                }
                Ok(Smooth::Gaussian { sigma })
            }
            _ => Err(bad()),
        }
    }
}

/// The filtered raster.
pub fn smooth(r: &Raster, how: &Smooth) -> Raster {
    match *how {
        Smooth::Mean { size } => {
            let h = (size / 2) as isize;
            let k = square(h);
            weighted(r, &k)
        }
        Smooth::Gaussian { sigma } => {
            let s = sigma / r.res;
            let h = (3.0 * s).ceil().max(1.0) as isize;
            let k: Vec<(isize, isize, f64)> = square(h)
                .into_iter()
                .map(|(dr, dc, _)| (dr, dc, (-((dr * dr + dc * dc) as f64) / (2.0 * s * s)).exp()))
                .collect();
            weighted(r, &k)
        }
        Smooth::Median { size } => {
            let h = (size / 2) as isize;
            rank(r, &square(h), |v| {
                let m = v.len() / 2;
                let (_, x, _) = v.select_nth_unstable_by(m, f32::total_cmp);
                *x
            })
        }
        Smooth::Closing { size } => {
            let k = disc(size as f64 / 2.0);
            let dilated = rank(r, &k, |v| v.iter().copied().fold(f32::MIN, f32::max));
            let mut closed = rank(&dilated, &k, |v| v.iter().copied().fold(f32::MAX, f32::min));
            // Cells empty before stay empty.
            for (c, o) in closed.data.iter_mut().zip(&r.data) {
                if *o == r.nodata || o.is_nan() {
                    *c = r.nodata;
                }
            }
            closed
        }
        Smooth::FillPits { size } => {
            let k = disc(size as f64 / 2.0);
            let dilated = rank(r, &k, |v| v.iter().copied().fold(f32::MIN, f32::max));
            reconstruct_by_erosion(&dilated, r)
        }
    }
}

/// The lowest surface between `mask` and `marker` (≥ mask) that has no regional minimum the
/// marker lacks: each cell takes the lowest, over paths to any cell, of the highest mask value
/// on the path and the marker at its end; computed by a priority flood from the lowest marker
/// values (Vincent 1993). Empty cells are walls.
fn reconstruct_by_erosion(marker: &Raster, mask: &Raster) -> Raster {
    use super::crowns::key;
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    let mut out = marker.clone();
    let (nx, ny) = (mask.nx, mask.ny);
    let mut heap = BinaryHeap::new();
    for i in 0..nx * ny {
        if mask.get(i % nx, i / nx).is_some() {
            heap.push(Reverse((key(out.data[i]), i)));
        } else {
            out.data[i] = mask.nodata;
        }
    }
    while let Some(Reverse((k, i))) = heap.pop() {
        let v = out.data[i];
        if k > key(v) {
            continue;
        }
        let (row, col) = (i / nx, i % nx);
        for (dr, dc) in [
            (-1, -1),
            (-1, 0),
            (-1, 1),
            (0, -1),
            (0, 1),
            (1, -1),
            (1, 0),
            (1, 1),
        ] {
            let (rr, cc) = (row as isize + dr, col as isize + dc);
            if rr < 0 || cc < 0 || rr >= ny as isize || cc >= nx as isize {
                continue;
            }
            let j = rr as usize * nx + cc as usize;
            let Some(m) = mask.get(cc as usize, rr as usize) else {
                continue;
            };
            let cand = v.max(m);
            if cand < out.data[j] {
                out.data[j] = cand;
                heap.push(Reverse((key(cand), j)));
            }
        }
    }
    out
}

fn square(h: isize) -> Vec<(isize, isize, f64)> {
    (-h..=h)
        .flat_map(|a| (-h..=h).map(move |b| (a, b, 1.0)))
        .collect()
}

fn disc(radius: f64) -> Vec<(isize, isize, f64)> {
    let h = radius.floor() as isize;
    square(h)
        .into_iter()
        .filter(|(a, b, _)| ((a * a + b * b) as f64).sqrt() <= radius)
        .collect()
}

fn weighted(r: &Raster, k: &[(isize, isize, f64)]) -> Raster {
    let mut out = r.clone();
    let (nx, ny) = (r.nx as isize, r.ny as isize);
    out.data.par_chunks_mut(r.nx).enumerate().for_each(|(row, line)| {
        for (col, v) in line.iter_mut().enumerate() {
            if r.get(col, row).is_none() {
                continue;
            }
            let (mut sw, mut s) = (0.0, 0.0);
            for &(dr, dc, w) in k {
                let (rr, cc) = (row as isize + dr, col as isize + dc);
                if rr < 0 || cc < 0 || rr >= ny || cc >= nx {
                    continue;
                }
                if let Some(u) = r.get(cc as usize, rr as usize) {
                    sw += w;
                    s += w * u as f64;
                }
            }
            *v = (s / sw) as f32;
        }
    });
    out
}

fn rank(r: &Raster, k: &[(isize, isize, f64)], pick: impl Fn(&mut [f32]) -> f32 + Sync) -> Raster {
    let mut out = r.clone();
    let (nx, ny) = (r.nx as isize, r.ny as isize);
    out.data.par_chunks_mut(r.nx).enumerate().for_each(|(row, line)| {
        let mut buf = Vec::with_capacity(k.len());
        for (col, v) in line.iter_mut().enumerate() {
            buf.clear();
            for &(dr, dc, _) in k {
                let (rr, cc) = (row as isize + dr, col as isize + dc);
                if rr < 0 || cc < 0 || rr >= ny || cc >= nx {
                    continue;
                }
                if let Some(u) = r.get(cc as usize, rr as usize) {
                    buf.push(u);
                }
            }
            if !buf.is_empty() {
                *v = pick(&mut buf);
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(v: f32) -> Raster {
        let mut r = Raster::covering(0.0, 0.0, 9.9, 9.9, 1.0);
        r.data.iter_mut().for_each(|c| *c = v);
        r
    }

    #[test]
    fn filters_keep_a_flat_surface_and_remove_a_pit() {
        for how in ["mean:3", "median:5", "gaussian:1.5", "closing:3", "fillpits:3"] {
            let f: Smooth = how.parse().unwrap();
            let mut r = flat(10.0);
            let out = smooth(&r, &f);
            assert!(out.data.iter().all(|v| (v - 10.0).abs() < 1e-5), "{how}");
            // A one-cell pit: median and closing remove it, the means soften it.
            r.data[5 * r.nx + 5] = 0.0;
            let out = smooth(&r, &f);
            let v = out.get(5, 5).unwrap();
            match f {
                Smooth::Median { .. } | Smooth::Closing { .. } | Smooth::FillPits { .. } => {
                    assert_eq!(v, 10.0, "{how}")
                }
                _ => assert!(v > 5.0, "{how}: {v}"),
            }
        }
        // Empty cells stay empty and do not pull their neighbours down.
        let mut r = flat(10.0);
        r.data[0] = r.nodata;
        let out = smooth(&r, &Smooth::Gaussian { sigma: 1.0 });
        assert_eq!(out.get(0, 0), None);
        assert!((out.get(1, 0).unwrap() - 10.0).abs() < 1e-5);
        assert!("median:4".parse::<Smooth>().is_err());
        assert_eq!("fillpits:5".parse::<Smooth>(), Ok(Smooth::FillPits { size: 5 }));
        assert!("blur:3".parse::<Smooth>().is_err());
        assert!("gaussian:-1".parse::<Smooth>().is_err());
    }

    /// A small cone 3 m from a tall one (1 m cells): the closing raises the notch between them
    /// to the small top's height, so it becomes the tall crown's shoulder; the fill by
    /// reconstruction leaves the notch (it is open to the ground around) and the peak.
    #[test]
    fn filling_pits_keeps_a_small_crown_beside_a_tall_one() {
        let r = Raster::from_fn(0.0, 0.0, 19.9, 9.9, 1.0, |x, y| {
            let tall = 25.0 - 4.0 * (x - 6.5).hypot(y - 4.5);
            let small = 14.0 - 4.0 * (x - 10.5).hypot(y - 4.5);
            tall.max(small).max(0.0)
        });
        let (peak, notch) = ((10, 5), (9, 5));
        let before = (r.get(peak.0, peak.1).unwrap(), r.get(notch.0, notch.1).unwrap());
        assert!(before.0 > before.1, "{before:?}");
        let closed = smooth(&r, &Smooth::Closing { size: 5 });
        assert!(closed.get(notch.0, notch.1).unwrap() >= closed.get(peak.0, peak.1).unwrap());
        let filled = smooth(&r, &Smooth::FillPits { size: 5 });
        assert_eq!(filled.get(peak.0, peak.1).unwrap(), before.0);
        assert_eq!(filled.get(notch.0, notch.1).unwrap(), before.1);
    }
}
