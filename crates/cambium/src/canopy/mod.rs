//! Canopy: surface and canopy height rasters, treetops, crowns.
//!
//! - [`chm`]: `rasterize_canopy(&pts, res, &ChmMethod::..)` — p2r, TIN, pit-free;
//! - [`highest`]: each cell's highest point, first-return count and two highest first
//!   returns, gathered point by point (from a stream);
//! - [`smooth`](mod@smooth): mean, median, Gaussian, closing and pit-filling filters of a raster;
//! - [`treetops`]: local maxima on points (lidR's `lmf`) or on a raster, and the default
//!   detector `detect_treetops` (smoothed CHM, height-dependent window, prominence test,
//!   heights at the apex);
//! - [`apex`]: a top's apex above its highest return, from the pulse density, the crown's
//!   slope and the foliage's extinction, which the first returns show (`apex_rise`);
//! - [`crowns`]: marker-controlled watershed and Dalponte & Coomes (2016) region growing,
//!   crown areas and outlines.

pub mod apex;
pub mod chm;
pub mod crowns;
pub mod highest;
pub mod smooth;
pub mod treetops;

pub use apex::{apex_rise, expected_apex_depth, foliage_extinction};
pub use chm::{chm_p2r, rasterize_canopy, CanopyPoints, ChmError, ChmMethod};
pub use crowns::{segment_crowns, Crown, CrownMethod, Crowns};
pub use highest::HighestPoints;
pub use smooth::{smooth, Smooth};
pub use treetops::{
    detect_treetops, detect_treetops_in, detect_treetops_on_chm, local_maxima, local_maxima_points,
    tops_as_rows, Top, Treetops, Window,
};
