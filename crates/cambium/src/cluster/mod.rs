//! Clustering shared by the stages: DBSCAN, single linkage (Euclidean clustering) with union-find,
//! and Kneedle to pick DBSCAN's ε from the k-distance curve. No knowledge of trees.

pub mod dbscan;
pub mod kneedle;

pub use dbscan::{dbscan, single_linkage, Dbscan};
pub use kneedle::{k_distance_knee, kneedle};

/// The members (indices) of each cluster of DBSCAN's labels, in label order; noise (`None`)
/// is in none.
pub fn members(labels: &[Option<u32>]) -> Vec<Vec<usize>> {
    let n = labels
        .iter()
        .flatten()
        .map(|&l| l as usize + 1)
        .max()
        .unwrap_or(0);
    let mut m: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, l) in labels.iter().enumerate() {
        if let Some(l) = l {
            m[*l as usize].push(i);
        }
    }
    m
}
