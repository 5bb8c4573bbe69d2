//! Terrain: which points are ground, the terrain model, and heights above it.
//!
//! `classify_ground(&cloud, &Ground::Csf(Csf::default()))` (or `Ground::Smrf(Smrf::default())`)
//! sets class 2 on ground points (and 1 on the rest); `Tin::from_ground(&cloud)` triangulates them; `normalize(&cloud, &tin)` gives
//! heights above ground; `dtm(&tin, res)` rasterises the terrain. A DTM raster from elsewhere
//! serves as well: `normalize(&cloud, &RasterDtm::new(raster)?)`.

pub mod attributes;
pub mod csf;
pub mod dtm;
pub mod raster_dtm;
pub mod smrf;

pub use attributes::{terrain_at, TerrainAt};
pub use csf::{Collision, Csf};
pub use dtm::{dtm_raster, normalize, Tin};
pub use raster_dtm::{RasterDtm, RasterDtmError};
pub use smrf::Smrf;

/// A terrain model: the ground's elevation anywhere (beyond the data, the model's own
/// extrapolation). The TIN of a cloud's ground points, or a DTM raster.
pub trait TerrainModel: Sync {
    fn height(&self, x: f64, y: f64) -> f64;

    /// Elevations at many positions, in parallel.
    fn heights(&self, x: &[f64], y: &[f64]) -> Vec<f64> {
        use rayon::prelude::*;
        x.par_iter()
            .zip(y.par_iter())
            .map(|(&x, &y)| self.height(x, y))
            .collect()
    }
}

impl TerrainModel for Tin {
    fn height(&self, x: f64, y: f64) -> f64 {
        Tin::height(self, x, y)
    }

    fn heights(&self, x: &[f64], y: &[f64]) -> Vec<f64> {
        Tin::heights(self, x, y)
    }
}

use crate::cloud::{class, PointCloud};

/// How closely a cloud's ground-class returns sit at z = 0 (m): a cloud already normalised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundAtZero {
    pub median_abs_m: f64,
    pub p95_abs_m: f64,
}

/// Whether ground returns (their z) say the cloud is already normalised, as lidR's example
/// clouds and any `normalize_height` output are: at least 20 of them, half within 0.2 m of
/// zero and 95 % within 0.5 m. Normalising such a cloud again subtracts a triangulation of its
/// ground's noise (lidR's MixedConifer: ground median 0.07 m, 95 % within 0.18 m, the highest
/// 0.42 m; normalised again, 69 % of its 0.5 m canopy cells moved by over 5 cm, up to 0.42 m,
/// and 3 % of its lmf tops). A raw cloud passes only when its terrain is level at elevation
/// 0 to within half a metre over the whole file (a levelled local frame), whose heights then
/// differ from its normalisation's by no more.
pub fn ground_at_zero(ground_z: impl Iterator<Item = f64>) -> Option<GroundAtZero> {
    let mut a: Vec<f64> = ground_z.filter(|z| z.is_finite()).map(f64::abs).collect();
    if a.len() < 20 {
        return None;
    }
    let median_abs_m = crate::stems::curve::quantile(&mut a, 0.5);
    let p95_abs_m = crate::stems::curve::quantile(&mut a, 0.95);
    (median_abs_m <= 0.2 && p95_abs_m <= 0.5).then_some(GroundAtZero {
        median_abs_m,
        p95_abs_m,
    })
}

/// Ground filters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum Ground {
    /// Cloth Simulation Filter: the default, for forest plots of any platform.
    Csf(Csf),
    /// Simple Morphological Filter: for steep or sparse (ALS) terrain.
    Smrf(Smrf),
}

/// Why ground cannot be classified.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GroundError {
    #[error("the cloud spans {} m × {} m: a {res} m grid would need {} cells (at most {max}); use a coarser {option} or crop the cloud", round(*.width), round(*.height), round(*.cells as f64))]
    TooLarge {
        width: f64,
        height: f64,
        res: f64,
        cells: u128,
        max: usize,
        /// The option that sets the grid's resolution.
        option: &'static str,
    },
    #[error("{0}")]
    Parameter(String),
}

/// A whole number as people write it, in powers of ten when it is absurdly large.
fn round(v: f64) -> String {
    if v.abs() < 1e12 {
        format!("{v:.0}")
    } else {
        format!("{v:.2e}")
    }
}

impl Default for Ground {
    fn default() -> Self {
        Ground::Csf(Csf::default())
    }
}

/// Per-point ground mask.
pub fn ground_mask(cloud: &PointCloud, how: &Ground) -> Result<Vec<bool>, GroundError> {
    match how {
        Ground::Csf(p) => csf::csf_ground(cloud, p),
        Ground::Smrf(p) => smrf::smrf_ground(cloud, p),
    }
}

/// Sets the classification: 2 for ground, 1 (unclassified) for the rest. Returns the number
/// of ground points.
pub fn classify_ground(cloud: &mut PointCloud, how: &Ground) -> Result<usize, GroundError> {
    let g = ground_mask(cloud, how)?;
    let c = cloud.classification_mut();
    let mut n = 0;
    for (v, &is) in c.iter_mut().zip(&g) {
        *v = if is {
            n += 1;
            class::GROUND
        } else {
            class::UNCLASSIFIED
        };
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_at_zero_tells_a_normalised_cloud_from_a_raw_one() {
        // lidR's MixedConifer: ground returns at 0–0.42 m, median 0.07.
        let noisy = (0..500).map(|i| 0.42 * ((i * 37 % 500) as f64 / 500.0).powi(3));
        let at = ground_at_zero(noisy).unwrap();
        assert!(at.median_abs_m < 0.1 && at.p95_abs_m < 0.4, "{at:?}");
        // A raw cloud's elevations, a slope through zero, too few points, or NaN alone: no.
        assert!(ground_at_zero((0..500).map(|i| 1000.0 + i as f64 * 0.01)).is_none());
        assert!(ground_at_zero((0..500).map(|i| (i as f64 - 250.0) * 0.01)).is_none());
        assert!(ground_at_zero((0..10).map(|_| 0.0)).is_none());
        assert!(ground_at_zero((0..100).map(|_| f64::NAN)).is_none());
        assert_eq!(
            ground_at_zero((0..100).map(|_| 0.0)),
            Some(GroundAtZero {
                median_abs_m: 0.0,
                p95_abs_m: 0.0
            })
        );
    }
}
