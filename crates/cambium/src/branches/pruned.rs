//! The wood volume removed by pruning, from the points of the branches that went.
//!
//! A point of the cloud before is removed when no point of the cloud after lies within `gap_m`
//! of it. Each removed point stands for a piece of branch: a disc of the local diameter d (see
//! [`local_width`]) times the length of branch the point samples. That length is the branch's
//! axial length inside a ball of radius R about the point, shared among the removed points in
//! the ball: 2·√(R² − d²/4) / N, with R at least 1.5 d so that the ball spans the branch. The
//! volume is the sum of π d²/4 × length. A point too isolated to measure a width (fewer than 5
//! points in its width ball and none measured in its smoothing neighbourhood) takes the median
//! diameter of the nearest measured points. Wood that no scan saw is not counted: this is the
//! volume of the wood seen, which is why the estimate runs low on occluded trees. Range noise
//! comparable to the twigs (backpack LiDAR, 1–2 cm) swamps their widths: callers can measure it
//! with [`super::surface_noise`] and compare it with [`NOISY_M`].

use super::{local_width, upper_median};

/// Range noise ([`super::surface_noise`]) above which thin branches cannot be measured (m),
/// nor the removed wood be trusted: the widths of 1 cm twigs
/// come out 3–6 times too large on a simulated backpack (MLS) orchard whose flat patches are
/// 6 mm thick, and right on TLS with 1.2 mm.
pub const NOISY_M: f64 = 0.004;
use crate::index::KdTree;
use rayon::prelude::*;
use serde::Serialize;

/// Settings of [`removed_wood`].
#[derive(Clone, Debug)]
pub struct WoodVolume {
    /// A point before is removed when no point after lies within this distance (m). It must
    /// exceed the after cloud's point spacing and range noise on the branches; default 0.025.
    pub gap_m: f64,
    /// Radius of the ball the local diameter is measured in (m); default 0.03, the smallest
    /// diameter the peach-orchard study called thick.
    pub width_radius_m: f64,
    /// Smallest radius of the ball a point's share of branch length is counted in (m);
    /// default 0.05.
    pub share_radius_m: f64,
    /// How many measured neighbours lend their median diameter to an unmeasured point
    /// (default 8), and how far they may be (m, default 0.3).
    pub fill_neighbours: usize,
    pub fill_radius_m: f64,
}

impl Default for WoodVolume {
    fn default() -> Self {
        WoodVolume {
            gap_m: 0.025,
            width_radius_m: 0.03,
            share_radius_m: 0.05,
            fill_neighbours: 8,
            fill_radius_m: 0.3,
        }
    }
}

/// The removed wood: totals, and each removed point's index in the cloud before and its share
/// of the volume (for totals per block).
#[derive(Clone, Debug, Default, Serialize)]
pub struct RemovedWood {
    pub removed_points: usize,
    /// Removed points whose diameter came from their measured neighbours.
    pub filled_points: usize,
    /// Removed points with no measured neighbour within reach: not counted.
    pub unmeasured_points: usize,
    pub length_m: f64,
    pub volume_m3: f64,
    #[serde(skip)]
    pub points: Vec<(u32, f64)>,
}

impl RemovedWood {
    /// The volume of the removed points for which `inside(point before)` holds.
    pub fn volume_where(&self, before: &[[f64; 3]], inside: impl Fn(&[f64; 3]) -> bool) -> f64 {
        self.points
            .iter()
            .filter(|(i, _)| inside(&before[*i as usize]))
            .map(|(_, v)| v)
            .sum()
    }
}

/// The wood removed between `before` and `after` (same frame, metres). Non-finite points are
/// ignored; with nothing after, everything before is removed.
pub fn removed_wood(before: &[[f64; 3]], after: &[[f64; 3]], p: &WoodVolume) -> RemovedWood {
    let finite = |q: &[f64; 3]| q.iter().all(|v| v.is_finite());
    // Copy the cloud after only when it has points to leave out (it may hold millions).
    let after: std::borrow::Cow<[[f64; 3]]> = if after.iter().all(finite) {
        after.into()
    } else {
        after.iter().copied().filter(finite).collect::<Vec<_>>().into()
    };
    let after_tree = KdTree::build(&after);
    let removed: Vec<u32> = (0..before.len())
        .into_par_iter()
        .filter(|&i| finite(&before[i]) && after_tree.nearest(&before[i]).is_none_or(|(_, d)| d > p.gap_m))
        .map(|i| i as u32)
        .collect();
    if removed.is_empty() {
        return RemovedWood::default();
    }
    let q: Vec<[f64; 3]> = removed.iter().map(|&i| before[i as usize]).collect();
    let mut d = local_width(&q, p.width_radius_m);
    let tree = KdTree::build(&q);
    // Unmeasured points borrow the median diameter of the nearest measured ones.
    let unmeasured: Vec<usize> = (0..q.len()).filter(|&i| !d[i].is_finite()).collect();
    let fill: Vec<(usize, f64)> = if unmeasured.is_empty() {
        Vec::new()
    } else {
        let measured: Vec<usize> = (0..q.len()).filter(|&i| d[i].is_finite()).collect();
        let measured_pts: Vec<[f64; 3]> = measured.iter().map(|&i| q[i]).collect();
        let measured_tree = KdTree::build(&measured_pts);
        unmeasured
            .par_iter()
            .map(|&i| {
                let mut near: Vec<f64> = measured_tree
                    .knn(&q[i], p.fill_neighbours.max(1))
                    .into_iter()
                    .filter(|&(_, dist)| dist <= p.fill_radius_m)
                    .map(|(k, _)| d[measured[k]])
                    .collect();
                (i, upper_median(&mut near))
            })
            .collect()
    };
    let filled_points = fill.iter().filter(|(_, v)| v.is_finite()).count();
    for (i, v) in fill {
        d[i] = v;
    }
    let shares: Vec<(f64, f64)> = (0..q.len())
        .into_par_iter()
        .map(|i| {
            if !d[i].is_finite() {
                return (0.0, 0.0);
            }
            let r = 0.5 * d[i];
            let ball = p.share_radius_m.max(3.0 * r);
            let n = tree.count_within(&q[i], ball).max(1) as f64;
            let length = 2.0 * (ball * ball - r * r).max(0.0).sqrt() / n;
            (length, std::f64::consts::PI * r * r * length)
        })
        .collect();
    RemovedWood {
        removed_points: q.len(),
        filled_points,
        unmeasured_points: d.iter().filter(|v| !v.is_finite()).count(),
        length_m: shares.iter().map(|s| s.0).sum(),
        volume_m3: shares.iter().map(|s| s.1).sum(),
        points: removed.iter().zip(&shares).map(|(&i, s)| (i, s.1)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the surface of a cylinder along x from x0 to x1, diameter `d`, rings every
    /// `step` m with `per_ring` points around the whole circumference.
    fn cylinder(y: f64, z: f64, x0: f64, x1: f64, d: f64, step: f64, per_ring: usize) -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        let rings = ((x1 - x0) / step).round() as usize;
        for k in 0..rings {
            let x = x0 + (k as f64 + 0.5) * step;
            for j in 0..per_ring {
                // A golden-angle twist so rings do not line up.
                let a = (j as f64 / per_ring as f64 + k as f64 * 0.618) * std::f64::consts::TAU;
                v.push([x, y + 0.5 * d * a.cos(), z + 0.5 * d * a.sin()]);
            }
        }
        v
    }

    #[test]
    fn a_removed_branch_gives_its_volume() {
        // A trunk-like 12 cm cylinder stays; a 4 cm and a 1.5 cm branch are cut off.
        let stay = cylinder(0.0, 0.0, 0.0, 1.0, 0.12, 0.004, 90);
        let thick = cylinder(0.5, 0.3, 0.0, 1.0, 0.04, 0.004, 30);
        let thin = cylinder(0.8, 0.6, 0.0, 0.8, 0.015, 0.004, 12);
        let before: Vec<[f64; 3]> = stay.iter().chain(&thick).chain(&thin).copied().collect();
        let w = removed_wood(&before, &stay, &WoodVolume::default());
        assert_eq!(w.removed_points, thick.len() + thin.len());
        let truth = std::f64::consts::PI / 4.0 * (0.04f64.powi(2) * 1.0 + 0.015f64.powi(2) * 0.8);
        let rel = w.volume_m3 / truth - 1.0;
        // The widths of a 3 cm ball read the 4 cm branch, seen all round, about 15 % wide (its
        // far side is out of the ball): the volume runs about a third high here.
        assert!(
            rel > 0.0 && rel < 0.4,
            "volume {} vs {truth} ({rel:+.3})",
            w.volume_m3
        );
        assert!((w.length_m - 1.8).abs() < 0.2, "length {}", w.length_m);
        // Per block: the thin branch alone (y > 0.7).
        let thin_v = w.volume_where(&before, |q| q[1] > 0.7);
        let thin_truth = std::f64::consts::PI / 4.0 * 0.015f64.powi(2) * 0.8;
        assert!(
            (thin_v / thin_truth - 1.0).abs() < 0.25,
            "{thin_v} vs {thin_truth}"
        );
    }

    #[test]
    fn nothing_removed_empty_and_non_finite_inputs() {
        let stay = cylinder(0.0, 0.0, 0.0, 1.0, 0.1, 0.01, 40);
        let w = removed_wood(&stay, &stay, &WoodVolume::default());
        assert_eq!((w.removed_points, w.volume_m3), (0, 0.0));
        let w = removed_wood(&[], &stay, &WoodVolume::default());
        assert_eq!(w.removed_points, 0);
        // Nothing after: everything before is removed.
        let w = removed_wood(&stay, &[], &WoodVolume::default());
        assert_eq!(w.removed_points, stay.len());
        assert!(w.volume_m3 > 0.0);
        // A lone point has no diameter and no neighbour to borrow one from: not counted.
        let w = removed_wood(
            &[[5.0, 5.0, 5.0], [f64::NAN, 0.0, 0.0]],
            &stay,
            &WoodVolume::default(),
        );
        assert_eq!((w.removed_points, w.unmeasured_points, w.volume_m3), (1, 1, 0.0));
    }
}
