//! Spatial indices that later stages share: a static kd-tree (nearest, kNN, radius search and
//! count) and a voxel hash. Both are built once and read from many threads.

pub mod kdtree;
pub mod voxel;

pub use kdtree::KdTree;
pub use voxel::{FxHashMap, VoxelIndex, VoxelKey};

/// For every point of `points`, the number of points (itself included) within `r`.
pub fn radius_counts(points: &[[f64; 3]], r: f64) -> Vec<u32> {
    KdTree::build(points).count_within_each(r, points.len())
}
