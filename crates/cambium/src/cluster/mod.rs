//! Clustering shared by the stages: DBSCAN, single linkage (Euclidean clustering) with union-find,
//! and Kneedle to pick DBSCAN's ε from the k-distance curve. No knowledge of trees.

pub mod dbscan;
pub mod kneedle;

pub use dbscan::{dbscan, single_linkage, Dbscan};
pub use kneedle::{k_distance_knee, kneedle};
