//! Canopy: surface and canopy height rasters, treetops by local maxima.

pub mod chm;
pub mod treetops;

pub use chm::chm_p2r;
pub use treetops::{local_maxima, Top, Window};
