//! A voxel hash: points grouped by the cubic cell they fall in.
//!
//! Cells are addressed by integer keys `(floor((p - origin) / size))`; the index stores the
//! points sorted by cell, so each cell is a contiguous slice, and a hash map finds a cell's slice.
//! Used for voxel subsampling, occupancy and volume (branches), and as a coarse neighbour grid.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A cell key.
pub type VoxelKey = [i32; 3];

/// FxHash (rustc's hasher): fast and good enough for integer keys.
#[derive(Default, Clone, Copy)]
pub struct FxHasher(u64);
impl Hasher for FxHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    #[inline]
    fn write_i32(&mut self, v: i32) {
        self.write_u64(v as u32 as u64);
    }
    #[inline]
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}
pub type FxBuild = BuildHasherDefault<FxHasher>;
pub type FxHashMap<K, V> = HashMap<K, V, FxBuild>;

/// Points grouped by voxel.
#[derive(Clone, Debug)]
pub struct VoxelIndex {
    pub size: f64,
    pub origin: [f64; 3],
    keys: Vec<VoxelKey>,
    /// `starts[c]..starts[c + 1]` are cell `c`'s entries of `order`.
    starts: Vec<u32>,
    order: Vec<u32>,
    map: FxHashMap<VoxelKey, u32>,
}

impl VoxelIndex {
    /// Groups `points` into cubes of edge `size`, the grid anchored at `origin`. Points with a
    /// non-finite coordinate, or too far from the origin for 32-bit keys, are left out.
    pub fn build(points: &[[f64; 3]], size: f64, origin: [f64; 3]) -> VoxelIndex {
        assert!(size > 0.0 && size.is_finite(), "voxel size must be positive");
        let mut keyed: Vec<(VoxelKey, u32)> = points
            .iter()
            .enumerate()
            .filter_map(|(i, p)| key_of(p, size, &origin).map(|k| (k, i as u32)))
            .collect();
        keyed.sort_unstable();
        let mut keys = Vec::new();
        let mut starts = Vec::new();
        let mut order = Vec::with_capacity(keyed.len());
        for (j, (k, i)) in keyed.iter().enumerate() {
            if keys.last() != Some(k) {
                keys.push(*k);
                starts.push(j as u32);
            }
            order.push(*i);
        }
        starts.push(order.len() as u32);
        let map = keys.iter().enumerate().map(|(c, k)| (*k, c as u32)).collect();
        VoxelIndex {
            size,
            origin,
            keys,
            starts,
            order,
            map,
        }
    }

    /// Occupied voxels.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    pub fn key_of(&self, p: &[f64; 3]) -> Option<VoxelKey> {
        key_of(p, self.size, &self.origin)
    }

    /// Centre of a voxel.
    pub fn center(&self, k: &VoxelKey) -> [f64; 3] {
        [0, 1, 2].map(|a| self.origin[a] + (k[a] as f64 + 0.5) * self.size)
    }

    /// Indices of the points in voxel `k` (empty if unoccupied).
    pub fn points_in(&self, k: &VoxelKey) -> &[u32] {
        match self.map.get(k) {
            Some(&c) => self.cell(c as usize),
            None => &[],
        }
    }

    fn cell(&self, c: usize) -> &[u32] {
        &self.order[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    /// Occupied voxels with their point indices, in key order.
    pub fn iter(&self) -> impl Iterator<Item = (&VoxelKey, &[u32])> {
        self.keys.iter().enumerate().map(move |(c, k)| (k, self.cell(c)))
    }

    pub fn contains(&self, k: &VoxelKey) -> bool {
        self.map.contains_key(k)
    }

    /// Total volume of the occupied voxels.
    pub fn volume(&self) -> f64 {
        self.len() as f64 * self.size.powi(3)
    }
}

fn key_of(p: &[f64; 3], size: f64, origin: &[f64; 3]) -> Option<VoxelKey> {
    let mut k = [0i32; 3];
    for a in 0..3 {
        let v = ((p[a] - origin[a]) / size).floor();
        if !v.is_finite() || v < i32::MIN as f64 || v > i32::MAX as f64 {
            return None;
        }
        k[a] = v as i32;
    }
    Some(k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_points_by_cell() {
        let pts = [
            [0.05, 0.05, 0.05],
            [0.09, 0.01, 0.0],
            [0.15, 0.0, 0.0],
            [-0.01, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0],
        ];
        let v = VoxelIndex::build(&pts, 0.1, [0.0; 3]);
        assert_eq!(v.len(), 3);
        let mut a = v.points_in(&[0, 0, 0]).to_vec();
        a.sort();
        assert_eq!(a, vec![0, 1]);
        assert_eq!(v.points_in(&[1, 0, 0]), &[2]);
        assert_eq!(v.points_in(&[-1, 0, 0]), &[3]);
        assert!(v.points_in(&[5, 5, 5]).is_empty());
        assert!((v.volume() - 0.003).abs() < 1e-12);
        let c = v.center(&[1, 0, 0]);
        assert!((c[0] - 0.15).abs() < 1e-12);
    }
}
