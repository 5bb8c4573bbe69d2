//! The height stage of the inventory: each stem's own treetop in the canopy height model
//! seeds its crown in the voxel graph ([`super::height`]); whether a scanner saw over each top
//! (scan positions, a mobile scanner's view ceiling along its walk, or from above for a UAV)
//! says which heights are measured and which are lower bounds; the stand's height–diameter
//! curve then settles each tree's answers ([`super::stand_curve`]).

use super::{axis_of, curve, height, stand_curve, visibility, walk, Inventory, Platform};
use crate::cloud::PointCloud;
use crate::terrain;
use rayon::prelude::*;

/// Every stem's height (`stem_of`: per point, its stem's number from 1, 0 none; `scanners`
/// in the input's CRS).
#[allow(clippy::too_many_arguments)]
pub(super) fn tree_heights(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    stem_of: &[u32],
    origin: [f64; 2],
    stems: &[curve::Stem],
    scanners: &[[f64; 3]],
    tin: Option<&dyn terrain::TerrainModel>,
    p: &Inventory,
) -> height::Heights {
    let axes: Vec<height::Axis> = stems.iter().map(axis_of).collect();
    let treetops = height::StemTreetops::find(cloud, hag, ground, &axes, origin);
    let top_seeds = treetops.as_ref().map(|t| t.seeds()).unwrap_or_default();
    let mut heights = height::segment(
        cloud,
        hag,
        ground,
        stem_of,
        &axes,
        origin,
        p.height_voxel,
        p.crown_outward_cost,
        &top_seeds,
    );
    if let Some(t) = &treetops {
        height::heights_from_treetops(t, &mut heights);
    }
    let chm = treetops.map(|t| t.chm);
    let dbhs: Vec<Option<f64>> = stems.iter().map(|s| s.dbh).collect();
    let views = (!scanners.is_empty()).then(|| visibility::Viewpoints::build(cloud, scanners));
    let estimated = (p.trajectory.is_none() && p.estimate_trajectory && p.platform == Platform::Mls)
        .then(|| walk::estimate(cloud))
        .flatten();
    let ceiling = p
        .trajectory
        .as_ref()
        .or(estimated.as_ref())
        .filter(|_| p.platform != Platform::Uls)
        .and_then(|t| visibility::ViewCeiling::new(cloud, t));
    // Each tree's highest points (from a metre below the lower of its two answers), for the
    // view ceiling to tell whether the scanner looked over them.
    let mut top_points: Vec<Vec<usize>> = vec![Vec::new(); heights.trees.len()];
    let mut axis_points: Vec<Vec<usize>> = vec![Vec::new(); heights.trees.len()];
    if ceiling.is_some() {
        let answers = |t: &height::TreeHeight| [t.from_top, t.from_crown].into_iter().flatten();
        let lows: Vec<f64> = heights
            .trees
            .iter()
            .map(|t| answers(t).fold(f64::INFINITY, f64::min) - 1.0)
            .collect();
        for (i, &t) in heights.point_tree.iter().enumerate() {
            if t > 0 && hag[i] >= lows[t as usize - 1] {
                top_points[t as usize - 1].push(i);
            }
        }
        let highs: Vec<f64> = heights
            .trees
            .iter()
            .map(|t| answers(t).fold(f64::NEG_INFINITY, f64::max) + 0.1)
            .collect();
        axis_points = points_near_axes(cloud, hag, ground, origin, &axes, &lows, &highs);
    }
    if !scanners.is_empty() {
        tracing::info!(?scanners, "scan positions for the treetops' visibility");
    }
    // A UAV scanner looks down: a top it saw has nothing well above it (a crown cut off from
    // its stem in the voxel graph leaves a 'top' on the trunk, under the tree's own canopy).
    let above = chm
        .filter(|_| p.platform == Platform::Uls)
        .map(visibility::FromAbove::new);
    let in_sight = |k: usize, h: f64| {
        let (ax, ay) = axes[k].at(h);
        if let Some(a) = &above {
            return Some(a.sees_top(ax, ay, h));
        }
        let (x, y) = (origin[0] + ax, origin[1] + ay);
        let z = h + tin.map_or(0.0, |t| t.height(x, y));
        if let Some(c) = &ceiling {
            let near = |pts: &[usize]| -> Vec<usize> {
                pts.iter()
                    .copied()
                    .filter(|&i| hag[i] >= h - 1.0 && hag[i] <= h + 0.1)
                    .collect()
            };
            // A treetop of the canopy model may stand over points the voxel graph gave a
            // neighbour: then the points over the tree's axis tell.
            let mut near_top = near(&top_points[k]);
            if near_top.is_empty() {
                near_top = near(&axis_points[k]);
            }
            if c.top_seen(cloud, &near_top) == Some(false) {
                return Some(false);
            }
        }
        let v = views.as_ref()?;
        Some(v.sees_above([x, y, z]))
    };
    stand_curve::settle_with_stand_curve(&mut heights, &dbhs, &in_sight);
    if p.min_curve.1 == 0.0 {
        // A slice has no crowns: no heights.
        for h in &mut heights.trees {
            *h = height::TreeHeight {
                note: Some("the input is a thin slice: no height"),
                ..Default::default()
            };
        }
    }
    heights
}

/// How far (m) from a stem's axis a point counts as over it, for the view ceiling's question
/// about a top no point of the tree's own segment reaches.
const AXIS_REACH_M: f64 = 1.0;

/// Per tree, the non-ground points within [`AXIS_REACH_M`] of its axis (carried up with its
/// lean) whose heights lie in `lows[k]..=highs[k]`, whichever tree's segment took them.
fn points_near_axes(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    origin: [f64; 2],
    axes: &[height::Axis],
    lows: &[f64],
    highs: &[f64],
) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); axes.len()];
    let lowest = lows.iter().copied().fold(f64::INFINITY, f64::min);
    // Cells as wide as the farthest an axis leans away from its foot, and the reach: each
    // point then asks the trees of its own and the eight cells round it.
    let cell = axes
        .iter()
        .zip(highs)
        .filter(|(_, h)| h.is_finite())
        .map(|(a, h)| a.slope_x.hypot(a.slope_y) * (h - 1.3).max(0.0) + AXIS_REACH_M)
        .fold(2.0, f64::max);
    if !(lowest.is_finite() && cell.is_finite()) {
        return out;
    }
    let key = |x: f64, y: f64| ((x / cell).floor() as i64, (y / cell).floor() as i64);
    let mut grid: crate::index::FxHashMap<(i64, i64), Vec<usize>> = Default::default();
    for (k, a) in axes.iter().enumerate() {
        if lows[k] <= highs[k] {
            grid.entry(key(a.x, a.y)).or_default().push(k);
        }
    }
    let found: Vec<(usize, usize)> = (0..cloud.len())
        .into_par_iter()
        .filter(|&i| !ground[i] && hag[i] >= lowest)
        .flat_map_iter(|i| {
            let (x, y) = (cloud.x[i] - origin[0], cloud.y[i] - origin[1]);
            let (cx, cy) = key(x, y);
            let mut hits = Vec::new();
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for &k in grid.get(&(cx + dx, cy + dy)).into_iter().flatten() {
                        if hag[i] < lows[k] || hag[i] > highs[k] {
                            continue;
                        }
                        let (ax, ay) = axes[k].at(hag[i]);
                        if (x - ax).hypot(y - ay) <= AXIS_REACH_M {
                            hits.push((k, i));
                        }
                    }
                }
            }
            hits
        })
        .collect();
    for (k, i) in found {
        out[k].push(i);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_over_a_leaning_axis_are_found_whatever_segment_took_them() {
        // Two stems 3 m apart, one leaning 0.2 m per metre towards +x; the points 18-21 m up.
        let axes = [
            height::Axis {
                x: 0.0,
                y: 0.0,
                slope_x: 0.0,
                slope_y: 0.0,
                r: 0.15,
            },
            height::Axis {
                x: 3.0,
                y: 0.0,
                slope_x: 0.2,
                slope_y: 0.0,
                r: 0.15,
            },
        ];
        let origin = [500_000.0, 6_000_000.0];
        let mut pts = Vec::new();
        for (h, x) in [
            (18.5, 0.3),
            (20.0, 0.9),
            (20.5, 1.4),
            (19.0, 3.0 + 0.2 * 17.7),
            (19.0, 3.0),
            (25.0, 0.0),
        ] {
            pts.push([origin[0] + x, origin[1], h]);
        }
        let cloud = PointCloud::from_xyz(&pts);
        let hag: Vec<f64> = pts.iter().map(|p| p[2]).collect();
        let mut ground = vec![false; pts.len()];
        let lows = [18.0, 18.0];
        let highs = [21.0, 21.0];
        let near = points_near_axes(&cloud, &hag, &ground, origin, &axes, &lows, &highs);
        // Within a metre of the upright axis: 0.3 and 0.9 m off; 1.4 m is too far, 25 m too high.
        assert_eq!(near[0], vec![0, 1]);
        // The leaning stem stands 3.5 m further at 19 m: its own point there, not the one
        // over its foot.
        assert_eq!(near[1], vec![3]);
        ground[0] = true;
        let near = points_near_axes(&cloud, &hag, &ground, origin, &axes, &lows, &highs);
        assert_eq!(near[0], vec![1]);
        // No answers at all: nothing, no panic.
        let none = points_near_axes(
            &cloud,
            &hag,
            &ground,
            origin,
            &axes,
            &[f64::INFINITY; 2],
            &[f64::NEG_INFINITY; 2],
        );
        assert!(none.iter().all(Vec::is_empty));
    }
}
