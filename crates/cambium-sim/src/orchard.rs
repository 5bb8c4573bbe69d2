//! An orchard of open-centre fruit trees (peach-like, ~3 m) in rows, with major (scaffold),
//! sub-major and side branches of known diameters, and a winter pruning that removes known
//! branches. No foliage (pruning happens in winter).

use crate::geom::{at, normalize, Frustum};
use crate::rng::scene_rng;
use crate::scene::{Class, Scene, Solid, SolidShape};
use crate::terrain::{Terrain, TerrainParams};
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct OrchardParams {
    pub rows: usize,
    pub trees_per_row: usize,
    pub row_spacing_m: f64,
    pub tree_spacing_m: f64,
    pub trunk_height_m: f64,
    pub trunk_diameter_m: f64,
    pub scaffolds: usize,
    /// Angle of the scaffolds from the vertical (degrees).
    pub scaffold_angle_deg: f64,
    pub scaffold_length_m: f64,
    pub scaffold_diameter_m: f64,
    pub submajors_per_scaffold: usize,
    pub sides_per_branch: usize,
    /// Fraction of side branches, and of sub-major branches (with their sides), pruned.
    pub prune_side_fraction: f64,
    pub prune_submajor_fraction: f64,
    pub terrain: TerrainParams,
}

impl Default for OrchardParams {
    fn default() -> Self {
        OrchardParams {
            rows: 3,
            trees_per_row: 5,
            row_spacing_m: 5.0,
            tree_spacing_m: 4.0,
            trunk_height_m: 0.6,
            trunk_diameter_m: 0.16,
            scaffolds: 3,
            scaffold_angle_deg: 48.0,
            scaffold_length_m: 2.6,
            scaffold_diameter_m: 0.09,
            submajors_per_scaffold: 2,
            sides_per_branch: 6,
            prune_side_fraction: 0.45,
            prune_submajor_fraction: 0.2,
            terrain: TerrainParams {
                slope: 0.0,
                relief_amplitude: 0.05,
                roughness_amplitude: 0.02,
                ..TerrainParams::default()
            },
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Order {
    Trunk,
    Major,
    Submajor,
    Side,
}

/// One branch (or trunk) and whether the pruning removes it.
#[derive(Clone, Debug, Serialize)]
pub struct BranchTruth {
    pub branch_id: u32,
    pub tree_id: u32,
    pub parent_id: u32,
    pub order: Order,
    pub x0: f64,
    pub y0: f64,
    pub z0: f64,
    pub x1: f64,
    pub y1: f64,
    pub z1: f64,
    pub base_diameter_m: f64,
    pub tip_diameter_m: f64,
    pub length_m: f64,
    pub volume_m3: f64,
    pub pruned: bool,
}

pub struct Orchard {
    pub before: Scene,
    pub after: Scene,
    pub branches: Vec<BranchTruth>,
    /// Tree bases (tree_id, x, y).
    pub trees: Vec<(u32, f64, f64)>,
}

fn frustum_volume(l: f64, r0: f64, r1: f64) -> f64 {
    std::f64::consts::PI * l * (r0 * r0 + r0 * r1 + r1 * r1) / 3.0
}

pub fn generate(p: &OrchardParams, seed: u64) -> Orchard {
    let mut rng = scene_rng(seed, 3);
    let w = (p.trees_per_row as f64 - 1.0) * p.tree_spacing_m;
    let h = (p.rows as f64 - 1.0) * p.row_spacing_m;
    let terrain = Terrain::new(
        &p.terrain,
        [-0.5 * w - 6.0, -0.5 * h - 6.0],
        [0.5 * w + 6.0, 0.5 * h + 6.0],
        &mut rng,
    );
    let mut branches: Vec<BranchTruth> = Vec::new();
    let mut trees = Vec::new();
    let mut next_id = 1u32;
    let mut add =
        |tree: u32, parent: u32, order: Order, a: [f64; 3], b: [f64; 3], d0: f64, d1: f64, pruned: bool| {
            let l = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
            let id = next_id;
            next_id += 1;
            branches.push(BranchTruth {
                branch_id: id,
                tree_id: tree,
                parent_id: parent,
                order,
                x0: a[0],
                y0: a[1],
                z0: a[2],
                x1: b[0],
                y1: b[1],
                z1: b[2],
                base_diameter_m: d0,
                tip_diameter_m: d1,
                length_m: l,
                volume_m3: frustum_volume(l, 0.5 * d0, 0.5 * d1),
                pruned,
            });
            id
        };
    let mut tid = 1u32;
    for r in 0..p.rows {
        for c in 0..p.trees_per_row {
            let x = -0.5 * w + c as f64 * p.tree_spacing_m + rng.random_range(-0.15..0.15);
            let y = -0.5 * h + r as f64 * p.row_spacing_m + rng.random_range(-0.15..0.15);
            let zg = terrain.height(x, y);
            trees.push((tid, x, y));
            let top = [x, y, zg + p.trunk_height_m];
            let trunk = add(
                tid,
                0,
                Order::Trunk,
                [x, y, zg - 0.3],
                top,
                p.trunk_diameter_m * 1.1,
                p.trunk_diameter_m,
                false,
            );
            let az0 = rng.random::<f64>() * std::f64::consts::TAU;
            for s in 0..p.scaffolds {
                let az =
                    az0 + s as f64 * std::f64::consts::TAU / p.scaffolds as f64 + rng.random_range(-0.2..0.2);
                let tilt = (p.scaffold_angle_deg + rng.random_range(-6.0..6.0)).to_radians();
                let dir = [tilt.sin() * az.cos(), tilt.sin() * az.sin(), tilt.cos()];
                let len = p.scaffold_length_m * rng.random_range(0.85..1.15);
                let d0 = p.scaffold_diameter_m * rng.random_range(0.85..1.15);
                let end = at(top, dir, len);
                let major = add(tid, trunk, Order::Major, top, end, d0, 0.25 * d0, false);
                let mut subs = vec![(major, top, dir, len, d0, false)];
                for k in 0..p.submajors_per_scaffold {
                    let f = 0.3 + 0.4 * (k as f64 + rng.random::<f64>()) / p.submajors_per_scaffold as f64;
                    let start = at(top, dir, f * len);
                    let side_az = az + if k % 2 == 0 { 0.7 } else { -0.7 } + rng.random_range(-0.2..0.2);
                    let st = (tilt.to_degrees() - 10.0 + rng.random_range(-8.0..8.0)).to_radians();
                    let sdir = normalize([st.sin() * side_az.cos(), st.sin() * side_az.sin(), st.cos()]);
                    let slen = rng.random_range(0.8..1.4);
                    let sd0 = (0.5 * d0 * (1.0 - 0.6 * f)).clamp(0.025, 0.06);
                    let pruned = rng.random::<f64>() < p.prune_submajor_fraction;
                    let sid = add(
                        tid,
                        major,
                        Order::Submajor,
                        start,
                        at(start, sdir, slen),
                        sd0,
                        0.3 * sd0,
                        pruned,
                    );
                    subs.push((sid, start, sdir, slen, sd0, pruned));
                }
                for (parent, start, pdir, plen, pd0, parent_pruned) in subs {
                    for k in 0..p.sides_per_branch {
                        let f = 0.15 + 0.8 * (k as f64 + rng.random::<f64>()) / p.sides_per_branch as f64;
                        let s0 = at(start, pdir, f * plen);
                        let a = rng.random::<f64>() * std::f64::consts::TAU;
                        let up = rng.random_range(0.3..1.2);
                        let sdir = normalize([a.cos(), a.sin(), up]);
                        let slen = rng.random_range(0.25..0.8);
                        let sd = (0.01 + 0.012 * rng.random::<f64>()).min(0.45 * pd0);
                        let pruned = parent_pruned || rng.random::<f64>() < p.prune_side_fraction;
                        add(
                            tid,
                            parent,
                            Order::Side,
                            s0,
                            at(s0, sdir, slen),
                            sd,
                            0.4 * sd,
                            pruned,
                        );
                    }
                }
            }
            tid += 1;
        }
    }
    let solids_of = |keep: &dyn Fn(&BranchTruth) -> bool| -> Vec<Solid> {
        branches
            .iter()
            .filter(|b| keep(b))
            .map(|b| Solid {
                shape: SolidShape::Frustum(Frustum::new(
                    [b.x0, b.y0, b.z0],
                    [b.x1, b.y1, b.z1],
                    0.5 * b.base_diameter_m,
                    0.5 * b.tip_diameter_m,
                    1.0,
                    0.0,
                )),
                class: if b.order == Order::Trunk {
                    Class::Stem
                } else {
                    Class::Branch
                },
                object: b.tree_id,
                part: b.branch_id,
                reflectance: 0.45,
                motion: None,
            })
            .collect()
    };
    let before = Scene::new(terrain.clone(), solids_of(&|_| true), Vec::new());
    let after = Scene::new(terrain, solids_of(&|b| !b.pruned), Vec::new());
    Orchard {
        before,
        after,
        branches,
        trees,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pruning_removes_known_volume() {
        let o = generate(&OrchardParams::default(), 1);
        let pruned: f64 = o.branches.iter().filter(|b| b.pruned).map(|b| b.volume_m3).sum();
        let total: f64 = o.branches.iter().map(|b| b.volume_m3).sum();
        assert!(pruned > 0.0 && pruned < 0.5 * total);
        assert_eq!(o.trees.len(), 15);
        for b in &o.branches {
            assert!(
                b.base_diameter_m >= 0.005 && b.base_diameter_m <= 0.25,
                "{}",
                b.base_diameter_m
            );
        }
        // A pruned sub-major takes its sides with it.
        for b in o.branches.iter().filter(|b| b.order == Order::Side) {
            let parent = o.branches.iter().find(|p| p.branch_id == b.parent_id).unwrap();
            if parent.pruned {
                assert!(b.pruned);
            }
        }
    }
}
