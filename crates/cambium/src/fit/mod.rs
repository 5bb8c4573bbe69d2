//! Shape fitting shared by the pipeline stages; no knowledge of trees.

pub mod circle;

pub use circle::{fit_circle, fit_circle_sampled, Circle, CircleFit, Ransac};

/// Why a fit has no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{got} points, a fit needs at least {need}")]
    TooFewPoints { got: usize, need: usize },
    #[error("a coordinate is NaN or infinite")]
    NonFinite,
    #[error("{0}")]
    Degenerate(String),
}
