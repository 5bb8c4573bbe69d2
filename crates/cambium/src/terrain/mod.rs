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
