//! Tree heights by crown segmentation: vegetation points are voxelised; voxels holding stem
//! points seed their tree, and so do the occupied voxels up the stem's axis above the fitted
//! curve (the stem as it enters the crown) and those just under the stem's own treetop of the
//! canopy height model (its crown seen from above); every other voxel joins the tree it is nearest to
//! along the graph of voxels (multi-source Dijkstra over neighbours up to two voxels apart, a
//! jump over an empty voxel costing extra, so occlusion gaps are bridged; optionally a step
//! away from the tree's own axis costs extra, so that a crown reached through touching
//! foliage stays with the stem beneath it). A tree's height is its highest
//! voxel with at least two points (one stray point is not a top); the top counts as seen when
//! three or more of the tree's voxels lie within a metre of it — or, when the scan position is
//! known, when the scanner saw open space above it (`super::visibility`).

use crate::cloud::PointCloud;
use crate::index::FxHashMap;
use crate::raster::Raster;
use rayon::prelude::*;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

#[derive(Clone, Debug, Default)]
pub struct TreeHeight {
    pub height: Option<f64>,
    pub top_seen: bool,
    /// The voxel graph's answer and the matched treetop's, kept for the final choice.
    pub from_crown: Option<f64>,
    pub from_top: Option<f64>,
    pub note: Option<&'static str>,
    /// The height is the stand curve's prediction, not a measurement.
    pub modelled: bool,
    /// Where the voxel graph's top stands (local frame x, y; height above ground).
    pub crown_top: Option<[f64; 3]>,
    /// The graph's top is the highest return within [`APEX_RADIUS`] and no other stem's
    /// treetop: the tree's own apex, though too close to a taller crown for the treetop window.
    pub crown_apex: bool,
}

#[derive(Clone, Debug)]
pub struct Heights {
    pub trees: Vec<TreeHeight>,
    /// Per point: tree id (0 none).
    pub point_tree: Vec<u32>,
}

/// A stem's axis in the local frame: position at 1.3 m, drift per metre, radius.
#[derive(Clone, Copy, Debug)]
pub struct Axis {
    pub x: f64,
    pub y: f64,
    pub slope_x: f64,
    pub slope_y: f64,
    pub r: f64,
}

impl Axis {
    /// Where the axis, extended with its lean, stands at height `h` (local frame).
    pub fn at(&self, h: f64) -> (f64, f64) {
        (
            self.x + self.slope_x * (h - 1.3),
            self.y + self.slope_y * (h - 1.3),
        )
    }
}

/// Where each occupied voxel lies in the sorted key list. The keys are sorted by x, y, z, so
/// each (x, y) column's voxels are contiguous and sorted by z: a dense grid of columns gives
/// the slice and a binary search the voxel — several times faster than hashing the keys in the
/// crown graph's many neighbour lookups. A hash map when the columns would be too many
/// (more than 2²⁵, a 1.4 km square at 0.25 m).
enum VoxelIndex<'a> {
    Columns {
        keys: &'a [[i32; 3]],
        x0: i32,
        y0: i32,
        nx: i32,
        ny: i32,
        /// First voxel of each column, and one past the last.
        start: Vec<u32>,
    },
    Hash(FxHashMap<[i32; 3], u32>),
}

impl<'a> VoxelIndex<'a> {
    fn new(keys: &'a [[i32; 3]]) -> VoxelIndex<'a> {
        let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
        for k in keys {
            for d in 0..2 {
                lo[d] = lo[d].min(k[d]);
                hi[d] = hi[d].max(k[d]);
            }
        }
        let (nx, ny) = (hi[0] as i64 - lo[0] as i64 + 1, hi[1] as i64 - lo[1] as i64 + 1);
        if keys.is_empty() || nx * ny > 1 << 25 {
            return VoxelIndex::Hash(keys.iter().enumerate().map(|(v, k)| (*k, v as u32)).collect());
        }
        let (nx, ny) = (nx as i32, ny as i32);
        let mut start = vec![0u32; (nx * ny) as usize + 1];
        for k in keys {
            start[((k[0] - lo[0]) * ny + k[1] - lo[1]) as usize + 1] += 1;
        }
        for c in 1..start.len() {
            start[c] += start[c - 1];
        }
        VoxelIndex::Columns {
            keys,
            x0: lo[0],
            y0: lo[1],
            nx,
            ny,
            start,
        }
    }

    fn get(&self, k: [i32; 3]) -> Option<u32> {
        match self {
            VoxelIndex::Hash(m) => m.get(&k).copied(),
            VoxelIndex::Columns {
                keys,
                x0,
                y0,
                nx,
                ny,
                start,
            } => {
                let (cx, cy) = (k[0] - x0, k[1] - y0);
                if cx < 0 || cy < 0 || cx >= *nx || cy >= *ny {
                    return None;
                }
                let c = (cx * ny + cy) as usize;
                let (a, b) = (start[c] as usize, start[c + 1] as usize);
                keys[a..b]
                    .binary_search_by(|q| q[2].cmp(&k[2]))
                    .ok()
                    .map(|i| (a + i) as u32)
            }
        }
    }
}

/// Seeds with `label` the occupied voxels of layer `kz` whose centres lie within `radius` of
/// `(x, y)` (voxels already seeded keep their tree); whether any occupied voxel lies there.
fn seed_disc(
    map: &VoxelIndex,
    seed: &mut [u32],
    voxel: f64,
    (x, y): (f64, f64),
    radius: f64,
    kz: i32,
    label: u32,
) -> bool {
    let k = (radius / voxel).ceil() as i32 + 1;
    let (cx, cy) = ((x / voxel).floor() as i32, (y / voxel).floor() as i32);
    let mut found = false;
    for dx in -k..=k {
        for dy in -k..=k {
            let Some(v) = map.get([cx + dx, cy + dy, kz]) else {
                continue;
            };
            let (vx, vy) = (
                (cx + dx) as f64 * voxel + 0.5 * voxel,
                (cy + dy) as f64 * voxel + 0.5 * voxel,
            );
            if (vx - x).hypot(vy - y) <= radius {
                found = true;
                if seed[v as usize] == 0 {
                    seed[v as usize] = label;
                }
            }
        }
    }
    found
}

/// Crown segmentation of the vegetation into the stems' trees (module doc); `outward_cost`
/// is the extra cost, per metre, of a graph step away from the axis of the tree being grown
/// (0: plain geodesic distance).
pub fn segment(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    stem_of: &[u32],
    axes: &[Axis],
    origin: [f64; 2],
    voxel: f64,
    outward_cost: f64,
    top_seeds: &[(usize, [f64; 3])],
) -> Heights {
    let n_trees = axes.len();
    let n = cloud.len();
    let crown = |i: usize| !ground[i] && hag[i] > 0.3 && hag[i].is_finite();
    // Counted first: collected from a filter, the keys would grow by doubling (16 bytes a point).
    let mut keyed: Vec<([i32; 3], u32)> = Vec::with_capacity((0..n).filter(|&i| crown(i)).count());
    keyed.extend((0..n).filter(|&i| crown(i)).map(|i| {
        (
            [
                ((cloud.x[i] - origin[0]) / voxel).floor() as i32,
                ((cloud.y[i] - origin[1]) / voxel).floor() as i32,
                (hag[i] / voxel).floor() as i32,
            ],
            i as u32,
        )
    }));
    keyed.par_sort_unstable();
    // Voxels: key, top height, point count, seed tree.
    let mut keys: Vec<[i32; 3]> = Vec::new();
    let mut top: Vec<f64> = Vec::new();
    let mut count: Vec<u32> = Vec::new();
    let mut seed: Vec<u32> = Vec::new();
    // Per point: its voxel (u32::MAX none); 4 bytes a point where the sorted keys took 16.
    let mut point_voxel = vec![u32::MAX; n];
    for (k, i) in &keyed {
        if keys.last() != Some(k) {
            keys.push(*k);
            top.push(f64::MIN);
            count.push(0);
            seed.push(0);
        }
        let v = keys.len() - 1;
        top[v] = top[v].max(hag[*i as usize]);
        count[v] += 1;
        if stem_of[*i as usize] != 0 && seed[v] == 0 {
            seed[v] = stem_of[*i as usize];
        }
        point_voxel[*i as usize] = v as u32;
    }
    drop(keyed);
    let map = VoxelIndex::new(&keys);
    // Up each stem's axis: occupied voxels within reach of the axis seed the tree, until a gap
    // of more than 3 m. (A 1 m gap, meant to stop a covered tree's seeds short of the crown
    // above it, did not help: simulated MLS plots, seeds 11–15, height RMSE 0.90 → 0.91 m.)
    for (t, a) in axes.iter().enumerate() {
        let mut gap = 0.0;
        let mut last_seed = 0.0;
        let mut kz = (3.0 / voxel).floor() as i32;
        while gap <= 3.0 && kz < 2000 {
            let h = (kz as f64 + 0.5) * voxel;
            let found = seed_disc(
                &map,
                &mut seed,
                voxel,
                a.at(h),
                a.r + 0.75 * voxel,
                kz,
                t as u32 + 1,
            );
            gap = if found { 0.0 } else { gap + voxel };
            if found {
                last_seed = h;
            }
            kz += 1;
        }
        tracing::debug!(tree = t + 1, last_seed, "axis seeds up to");
    }
    // A stem's own treetop seeds its crown from above, so that a neighbour's crown grown up
    // the stem's axis does not take it: the occupied voxels within TOP_SEED_RADIUS of the top
    // and down to TOP_SEED_DEPTH below it.
    for &(t, [x, y, h]) in top_seeds {
        let radius = TOP_SEED_RADIUS + 0.5 * voxel;
        for kz in ((h - TOP_SEED_DEPTH) / voxel).floor() as i32..=(h / voxel).floor() as i32 {
            seed_disc(&map, &mut seed, voxel, (x, y), radius, kz, t as u32 + 1);
        }
    }
    let mut dist = vec![f32::INFINITY; keys.len()];
    let mut label = vec![0u32; keys.len()];
    let mut heap = BinaryHeap::new();
    for v in 0..keys.len() {
        if seed[v] != 0 {
            dist[v] = 0.0;
            label[v] = seed[v];
            heap.push(Reverse((0u32, v as u32)));
        }
    }
    // Neighbours up to two voxels apart; a jump beyond the touching ones costs half again.
    let offsets: Vec<([i32; 3], f32)> = (-2..=2)
        .flat_map(|a| (-2..=2).flat_map(move |b| (-2..=2).map(move |c| [a, b, c])))
        .filter(|o| *o != [0, 0, 0] && o[0] * o[0] + o[1] * o[1] + o[2] * o[2] <= 6)
        .map(|o| {
            let d = ((o[0] * o[0] + o[1] * o[1] + o[2] * o[2]) as f32).sqrt();
            let touching = o.iter().all(|v: &i32| v.abs() <= 1);
            (o, if touching { d } else { 1.5 * d })
        })
        .collect();
    // A voxel's distance (in voxels) from the axis of the tree whose label it carries, at its
    // own height.
    let from_axis = |k: [i32; 3], a: &Axis| -> f32 {
        let h = (k[2] as f64 + 0.5) * voxel;
        let (x, y) = ((k[0] as f64 + 0.5) * voxel, (k[1] as f64 + 0.5) * voxel);
        let (ax, ay) = a.at(h);
        ((x - ax).hypot(y - ay) / voxel) as f32
    };
    let outward = outward_cost as f32;
    while let Some(Reverse((d_bits, v))) = heap.pop() {
        let d = f32::from_bits(d_bits);
        if d > dist[v as usize] {
            continue;
        }
        let k = keys[v as usize];
        let axis = &axes[label[v as usize] as usize - 1];
        let out_v = if outward > 0.0 { from_axis(k, axis) } else { 0.0 };
        for (o, w) in &offsets {
            let nk = [k[0] + o[0], k[1] + o[1], k[2] + o[2]];
            if let Some(u) = map.get(nk) {
                let nd = if outward > 0.0 {
                    d + w + outward * (from_axis(nk, axis) - out_v).max(0.0)
                } else {
                    d + w
                };
                if nd < dist[u as usize] {
                    dist[u as usize] = nd;
                    label[u as usize] = label[v as usize];
                    // Non-negative floats order like their bit patterns.
                    heap.push(Reverse((nd.to_bits(), u)));
                }
            }
        }
    }
    let mut trees = vec![TreeHeight::default(); n_trees];
    let mut best: Vec<f64> = vec![f64::MIN; n_trees];
    let mut best_any: Vec<f64> = vec![f64::MIN; n_trees];
    let mut best_at: Vec<Option<[i32; 3]>> = vec![None; n_trees];
    let mut best_any_at: Vec<Option<[i32; 3]>> = vec![None; n_trees];
    for v in 0..keys.len() {
        let t = label[v] as usize;
        if t == 0 {
            continue;
        }
        // A crown spreads, but its top stands near the stem's axis: voxels far out to the side
        // were most likely taken from a neighbour's crown through touching foliage.
        let a = &axes[t - 1];
        let (ax, ay) = a.at(top[v]);
        let k = keys[v];
        let (vx, vy) = ((k[0] as f64 + 0.5) * voxel, (k[1] as f64 + 0.5) * voxel);
        if (vx - ax).hypot(vy - ay) > 1.0 + 0.12 * top[v] {
            continue;
        }
        if top[v] > best_any[t - 1] {
            best_any[t - 1] = top[v];
            best_any_at[t - 1] = Some(k);
        }
        if count[v] >= 2 && top[v] > best[t - 1] {
            best[t - 1] = top[v];
            best_at[t - 1] = Some(k);
        }
    }
    let mut near_top = vec![0u32; n_trees];
    for t in 0..n_trees {
        if best[t] == f64::MIN && best_any[t] > f64::MIN {
            best[t] = best_any[t];
            best_at[t] = best_any_at[t];
        }
    }
    for v in 0..keys.len() {
        let t = label[v] as usize;
        if t != 0 && top[v] >= best[t - 1] - 1.0 {
            near_top[t - 1] += 1;
        }
    }
    for t in 0..n_trees {
        if best[t] > f64::MIN {
            trees[t] = TreeHeight {
                height: Some(best[t]),
                top_seen: near_top[t] >= 3,
                from_crown: Some(best[t]),
                from_top: None,
                note: None,
                modelled: false,
                crown_top: best_at[t]
                    .map(|k| [(k[0] as f64 + 0.5) * voxel, (k[1] as f64 + 0.5) * voxel, best[t]]),
                crown_apex: false,
            };
        }
    }
    // The voxels' labels written over the points' voxels.
    let mut point_tree = point_voxel;
    for v in &mut point_tree {
        *v = if *v == u32::MAX { 0 } else { label[*v as usize] };
    }
    Heights { trees, point_tree }
}

/// How far around (m) and how deep below (m) a stem's own treetop seeds its crown in the
/// voxel graph. Grown from its stem alone, a crown under a broader, taller one it
/// interpenetrates climbs into that crown's top. Simulated MLS plots (rotating head), seeds
/// 11–15: height RMSE 0.57 / 0.92 / 0.76 / 0.98 / 0.68 m → 0.57 / 0.86 / 0.76 / 0.96 / 0.64
/// (1 m around: 0.85 and 0.76 on seeds 12–13; 1 m around and 2 m deep: 0.85 and 0.87);
/// single-scan TLS seeds 11–22 mean 1.53 → 1.52 m (seed 11 1.16 → 1.40, 12 1.74 → 1.56, 18
/// 1.52 → 1.34: the stand curve's rows change); 800 stems/ha, seeds 11–14, 2.38 / 1.68 /
/// 2.00 / 2.59 → 2.28 / 1.59 / 1.91 / 2.46 m; ULS unchanged.
const TOP_SEED_RADIUS: f64 = 0.5;
const TOP_SEED_DEPTH: f64 = 1.0;

/// The vegetation's canopy height model and its treetops, each given to a stem
/// ([`treetops_of_stems`]).
pub struct StemTreetops {
    /// Highest return over 2 m a 0.5 m cell, local frame.
    pub chm: Raster,
    tops: Vec<crate::canopy::Top>,
    /// Per stem: its own treetop.
    own: Vec<Option<usize>>,
    /// Per treetop: some stem's crown's (its own or a lesser maximum of it).
    taken: Vec<bool>,
}

impl StemTreetops {
    /// `None` when no point stands 2 m above the ground.
    pub fn find(
        cloud: &PointCloud,
        hag: &[f64],
        ground: &[bool],
        axes: &[Axis],
        origin: [f64; 2],
    ) -> Option<StemTreetops> {
        let point = |i: usize| {
            (!ground[i] && hag[i] > 2.0).then(|| [cloud.x[i] - origin[0], cloud.y[i] - origin[1], hag[i]])
        };
        let chm = crate::canopy::chm_p2r(cloud.len(), point, 0.5)?;
        let w = crate::canopy::Window::Linear {
            a: 1.0,
            b: 0.1,
            min: 2.0,
            max: 6.0,
        };
        let tops = crate::canopy::local_maxima(&chm, &w, 2.0);
        let (own, taken) = treetops_of_stems(&tops, axes);
        Some(StemTreetops {
            chm,
            tops,
            own,
            taken,
        })
    }

    /// Each stem's own treetop (stem index; local x, y and height), to seed its crown.
    pub fn seeds(&self) -> Vec<(usize, [f64; 3])> {
        self.own
            .iter()
            .enumerate()
            .filter_map(|(k, ti)| ti.map(|ti| (k, [self.tops[ti].x, self.tops[ti].y, self.tops[ti].h])))
            .collect()
    }
}

/// How far (m) a treetop at height `h` may stand from its stem's axis, extended with the
/// fitted lean: 1 m for the crown's own asymmetry plus 4 % of the height (2.3°) for the
/// lean's error. On simulated MLS plots (seeds 11–15) every stem's own top stood within
/// 1.93 m of its axis and every second maximum of a neighbour's crown taken instead lay
/// 2.2–3.2 m out; the reach of 1 m + 8 % used before took six of them, up to 7 m too high.
fn treetop_reach(h: f64) -> f64 {
    1.0 + 0.04 * h
}

/// Which treetop is each stem's (`None`: none), and which tops are a stem's crown's (its own
/// or a lesser maximum of it): each top belongs to the stem whose axis, extended to the top's
/// height, passes nearest (within [`treetop_reach`]), closest pairs first; a stem with a
/// nearer top already keeps that one, and the farther top is a second maximum of its crown,
/// no other stem's. (Handed on to the next stem, as before, it gave a tree of 22.5 m beside a
/// 28.2 m one that tree's second maximum, 27.2 m, seen: simulated 5-scan TLS, seed 12,
/// height RMSE 1.80 → 1.52 m; single-scan TLS seeds 11–22, 4-scan seeds 11–14, MLS 11–15 and
/// ULS 50 m 11–13 unchanged.)
fn treetops_of_stems(tops: &[crate::canopy::Top], axes: &[Axis]) -> (Vec<Option<usize>>, Vec<bool>) {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (ti, t) in tops.iter().enumerate() {
        for (si, a) in axes.iter().enumerate() {
            let (ax, ay) = a.at(t.h);
            let d = (t.x - ax).hypot(t.y - ay);
            if d <= treetop_reach(t.h) {
                pairs.push((d, si, ti));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut own = vec![None; axes.len()];
    let mut top_done = vec![false; tops.len()];
    for (_, si, ti) in pairs {
        if top_done[ti] {
            continue;
        }
        top_done[ti] = true;
        if own[si].is_none() {
            own[si] = Some(ti);
        }
    }
    (own, top_done)
}

/// Sets heights from treetops of the canopy height model: each local maximum goes to the stem
/// whose axis, extended to the top's height, passes nearest ([`treetops_of_stems`]). Occlusion inside a crown often cuts the voxel graph
/// between a stem and its own top; the CHM still sees the top, and the axis says whose it is.
/// A stem left without a treetop is then asked whether its crown's top is its own apex: the
/// highest return within [`APEX_RADIUS`], and no other stem's treetop. The treetop window (2–6 m
/// wide) misses a tree whose apex stands close to a taller crown's flank.
pub fn heights_from_treetops(found: &StemTreetops, heights: &mut Heights) {
    let (chm, tops) = (&found.chm, &found.tops);
    for (t, ti) in heights.trees.iter_mut().zip(&found.own) {
        if let Some(ti) = *ti {
            t.from_top = Some(tops[ti].h);
            t.height = Some(tops[ti].h);
            t.top_seen = true;
        }
    }
    let taken: Vec<(usize, usize)> = tops
        .iter()
        .zip(&found.taken)
        .filter(|(_, d)| **d)
        .filter_map(|(t, _)| chm.cell_of(t.x, t.y))
        .collect();
    for t in heights.trees.iter_mut().filter(|t| t.from_top.is_none()) {
        let Some([x, y, h]) = t.crown_top else { continue };
        let Some((c0, r0)) = chm.cell_of(x, y) else {
            continue;
        };
        let k = (APEX_RADIUS / chm.res).ceil() as usize;
        let mut highest = (f32::MIN, (c0, r0));
        for (c, r, dc, dr) in chm.cells_around(c0, r0, k) {
            if ((dr * dr + dc * dc) as f64).sqrt() * chm.res > APEX_RADIUS + 1e-9 {
                continue;
            }
            if let Some(v) = chm.get(c, r) {
                if v > highest.0 {
                    highest = (v, (c, r));
                }
            }
        }
        // The CHM holds f32 heights.
        t.crown_apex = (highest.0 as f64) <= h + 0.01 && !taken.contains(&highest.1);
    }
}

/// How far (m) around a crown's top no return may stand higher for it to be the tree's apex.
const APEX_RADIUS: f64 = 1.0;

/// Settles each tree's height between its two answers with the stand's own height–diameter
/// relation. Where the voxel graph and the treetop agree (within 1.5 m) the tree is reliable;
/// a [`StandCurve`] is fitted robustly to the reliable trees, and a tree whose answers disagree,
/// or that has only one, takes the answer nearest the curve. A tree with no treetop of its own
/// (a neighbour's crown covers it) whose crown reaches above the curve takes the curve: the
/// graph climbs into the covering crown (on simulated MLS plots, seeds 11–15, this brought the
/// height RMSE from 1.75 m to 1.20 m on average) — unless the crown's top is its own apex
/// (simulated MLS seed 13: a 23.6 m tree beside a 25 m one, measured 23.6, the curve 20.8). When the answer is off the curve by more
/// than three robust standard deviations — unless it is the tree's own treetop below the
/// curve — or is a lower bound (top not seen) below it, the tree takes the curve's height,
/// marked as modelled — as an inventory predicts the heights of trees it could not measure
/// from its height–diameter model. With fewer than 8 reliable trees, the treetop wins over the
/// graph and only a lower bound under the curve (of at least 5 trees) takes it.
///
/// `in_sight(k, h)` says whether the scanner saw the space above tree k's top at height h
/// (`None` when no scan position is known): then it, not the shape of the crown's top, decides
/// whether the top was seen, and the height of a top not in sight counts as a lower bound in
/// the stand curve. A modelled height has no seen top.
pub fn settle_with_stand_curve(
    heights: &mut Heights,
    dbh: &[Option<f64>],
    in_sight: &dyn Fn(usize, f64) -> Option<bool>,
) {
    for (k, t) in heights.trees.iter_mut().enumerate() {
        if let Some(seen) = t.height.and_then(|h| in_sight(k, h)) {
            t.top_seen = seen;
        }
    }
    // Trees whose two answers agree on a height a tree can have ([`MAX_SLENDERNESS`]), as
    // (DBH, height, top not in sight).
    let reliable: Vec<(f64, f64, bool)> = heights
        .trees
        .iter()
        .enumerate()
        .zip(dbh)
        .filter_map(|((k, t), d)| match (t.from_crown, t.from_top, d) {
            (Some(a), Some(b), Some(d)) if (a - b).abs() <= 1.5 && *d > 0.0 && b / *d <= MAX_SLENDERNESS => {
                let hidden = in_sight(k, b) == Some(false);
                tracing::debug!(
                    tree = k + 1,
                    dbh = d,
                    height = b,
                    hidden,
                    "a reliable height for the stand curve"
                );
                Some((*d, b, hidden))
            }
            _ => None,
        })
        .collect();
    if reliable.len() < MIN_RELIABLE_FOR_BOUNDS {
        return;
    }
    let curve = StandCurve::fit(&reliable);
    let sd = curve.sd;
    let weak = reliable.len() < MIN_RELIABLE;
    tracing::debug!(
        ?curve,
        rows = reliable.len(),
        weak,
        "the stand's height–diameter curve"
    );
    for (k, (t, d)) in heights.trees.iter_mut().zip(dbh).enumerate() {
        let Some(d) = d.filter(|d| *d > 0.0) else { continue };
        let pred = curve.at(d);
        if weak {
            // A curve of a few trees overrules no measurement; it only lifts a lower bound.
            if let Some(h) = t.height.filter(|h| !t.top_seen && *h < pred) {
                tracing::debug!(
                    tree = k + 1,
                    lower_bound = h,
                    curve = pred,
                    "a lower bound under a few trees' curve"
                );
                t.height = Some(pred);
                t.modelled = true;
                t.note = Some("top not seen: height from the height–diameter curve of the few trees whose top was measured");
            }
            continue;
        }
        tracing::debug!(
            tree = k + 1,
            dbh = d,
            curve = pred,
            crown = ?t.from_crown,
            treetop = ?t.from_top,
            apex = t.crown_apex,
            "a tree's height answers"
        );
        let cands: Vec<f64> = [t.from_top, t.from_crown].into_iter().flatten().collect();
        let Some(best) = cands
            .iter()
            .copied()
            .min_by(|u, v| (u - pred).abs().total_cmp(&(v - pred).abs()))
        else {
            continue;
        };
        if cands.len() == 2 && (cands[0] - cands[1]).abs() > 1.5 {
            t.height = Some(best);
            t.top_seen = in_sight(k, best).unwrap_or(t.from_top == Some(best));
        }
        let measured = t.height.unwrap_or(best);
        if t.from_top.is_none() && measured > pred && !(t.crown_apex && t.from_crown == Some(measured)) {
            // No maximum of the canopy model is this tree's: something higher covers its top,
            // and the voxel graph may have climbed into that neighbour's crown. Its crown's
            // top is then an upper bound, and one above the curve gives way to the curve.
            t.height = Some(pred);
            t.modelled = true;
            t.top_seen = false;
            t.note = Some("crown top above the stand's height–diameter curve with no treetop of its own: the curve's used");
        } else if (measured - pred).abs() > 3.0 * sd && (t.from_top != Some(measured) || measured > pred) {
            // Neither answer is credible: a neighbour's crown above, or a gap in the graph.
            // A treetop of the tree's own below the curve stays: a maximum of the canopy
            // model over the axis is the top of whatever stands there, and had this tree been
            // taller, its top would have been that maximum. One far above may be a taller
            // neighbour's top that leans over it.
            t.height = Some(pred);
            t.modelled = true;
            t.top_seen = false;
            t.note = Some("measured height far from the stand's height–diameter curve: the curve's used");
        } else if !t.top_seen && measured < pred {
            // A lower bound under the curve: the curve is the better guess, and above the bound.
            t.height = Some(pred);
            t.modelled = true;
            t.note = Some("top not seen: height from the stand's height–diameter curve");
        } else if !t.top_seen && measured > pred && measured / d > MAX_SLENDERNESS {
            // A lower bound above the curve that would make the tree more slender than trees
            // stand: the top over it is a neighbour's. Simulated single-scan TLS, seeds 11–22:
            // seed 12 1.93 → 1.74 m (an 18.8 cm tree of 16.6 m had kept a bound of 20.5 m), 19
            // 2.26 → 2.12, 20 1.55 → 1.28, the others unchanged; 800 stems/ha seed 14 2.88 →
            // 2.53 m, seeds 11–13 unchanged.
            t.height = Some(pred);
            t.modelled = true;
            t.note = Some("top not seen, and the height it reached would make the tree more slender than 100 × its DBH (a neighbour's top over it): the stand's height–diameter curve's used");
        }
    }
}

/// Trees with two agreeing answers the stand curve needs to settle heights between answers
/// and to replace heights far off it.
const MIN_RELIABLE: usize = 8;

/// With this many (and fewer than [`MIN_RELIABLE`]), the curve only lifts a lower bound (top
/// not seen) that lies under it. Spanner's UAS clip (12 stems, 5 reliable): two stems under
/// their neighbours' crowns read 15.2 and 5.8 m as lower bounds; its MLS clip, seeing the same
/// stems from below, measured one top at 28.5 m and modelled the other at 28.9 m; the weak
/// curve gives 28.0 and 28.6 m, and leaves the other ten trees as they were.
const MIN_RELIABLE_FOR_BOUNDS: usize = 5;

/// The most slender a tree may be (height over DBH, both in metres) for its height to shape
/// the stand curve. Foresters read a slenderness coefficient over 100 as a tree unstable in
/// wind (e.g. Wonn & O'Hara 2001, West. J. Appl. For. 16:87); few stand so, mostly suppressed
/// broadleaves (pytreedb's field trees ≥ 10 cm: 12 of 100, 9 of them beech). Where crown and
/// treetop agree on such a height, both more often took a taller neighbour's top: on simulated
/// single TLS scans a 22.7 cm tree of 19.1 m read 25.1 m, seen, one of its plot's three seen
/// tops, and lifted the curve by 2–3 m (seed 12 height RMSE 2.59 → 1.59 m; seeds 11–22 mean
/// 1.65 → 1.55 m; MLS seeds 11–15 0.780 → 0.782 m, ULS 50 m seeds 11–13 1.27 → 1.28 m). The
/// tree's own height is then judged against the curve like any other's.
const MAX_SLENDERNESS: f64 = 100.0;

/// The least scatter (m) the stand curve is credited with. Its reliable trees, whose two
/// answers agree, are mostly dominant ones and scatter less than the stand: on a simulated ULS
/// plot (heights drawn 1.5 m about the curve) their robust sd was 1.07 m, and a tree's right
/// crown top 3.2 m under the curve gave way to it (seed 11: height RMSE 1.12 → 0.92 m with
/// this floor; simulated TLS and MLS plots and the demo, whose sd exceed it, unchanged).
/// Height–diameter residuals of real stands are rarely under 1.5 m.
const STAND_CURVE_MIN_SD: f64 = 1.5;

/// The stand's height–diameter curve, Schumacher's form (Schumacher 1939; also called
/// Michailoff's): ln(H − 1.3) = a + b / DBH, with DBH in metres and b < 0 for a curve that
/// levels off. It bends as stands do: among the forms compared by Mehtätalo et al. (2015,
/// Forest Ecosystems 2:10) it is one of the two-parameter ones that saturate, where the
/// logarithmic H = a + b ln(DBH) used before kept rising (5.4 m too high for a 70 cm tree of
/// simulated TLS seed 11). On the simulator's Chapman–Richards curve it stays within 0.5 m
/// from 15 to 70 cm (test below). Simulated single-scan TLS heights, seeds 11–22: mean RMSE
/// 1.78 → 1.71 m (seed 11 1.64 → 1.16, 15 1.73 → 1.39; 12 2.50 → 2.59, 18 1.43 → 1.52); MLS
/// seeds 11–15 0.77 → 0.78 m.
#[derive(Clone, Copy, Debug)]
pub struct StandCurve {
    pub a: f64,
    pub b: f64,
    /// Robust sd of the exact heights about the curve (m), at least [`STAND_CURVE_MIN_SD`].
    pub sd: f64,
}

/// Gauss–Newton steps on h = 1.3 + exp(a + b x), x = 1 / DBH, with Tukey's biweight on the
/// residuals in metres, from (a, b); the start itself if the steps run off.
fn refine_in_metres(xs: &[f64], hs: &[f64], start: (f64, f64)) -> StandCurve {
    let above_breast = |a: f64, b: f64, x: f64| (a + b * x).exp();
    let (mut a, mut b) = start;
    for _ in 0..30 {
        let res: Vec<f64> = xs
            .iter()
            .zip(hs)
            .map(|(x, h)| h - BREAST_HEIGHT_M - above_breast(a, b, *x))
            .collect();
        // No height is measured to better than half a metre: a scale below it would weigh out
        // the ends of a stand that the form does not follow exactly.
        let s = (1.4826 * super::curve::median(res.iter().map(|r| r.abs()).collect())).max(0.5);
        let (mut saa, mut sab, mut sbb, mut ga, mut gb) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (x, r) in xs.iter().zip(&res) {
            let w = super::curve::tukey_biweight(*r, s);
            let e = above_breast(a, b, *x);
            let (ja, jb) = (e, e * x);
            saa += w * ja * ja;
            sab += w * ja * jb;
            sbb += w * jb * jb;
            ga += w * ja * r;
            gb += w * jb * r;
        }
        let det = saa * sbb - sab * sab;
        if !(det.abs() > 1e-12) {
            break;
        }
        let da = (sbb * ga - sab * gb) / det;
        let db = (saa * gb - sab * ga) / det;
        if !(da.is_finite() && db.is_finite()) {
            break;
        }
        a += da;
        b += db;
        if da.abs() < 1e-9 && db.abs() < 1e-9 {
            break;
        }
    }
    // Steps that ran off predict heights no row comes near.
    let tallest = hs.iter().copied().fold(0.0, f64::max);
    let sane = xs.iter().all(|x| {
        let h = BREAST_HEIGHT_M + above_breast(a, b, *x);
        h.is_finite() && h <= 3.0 * tallest + 10.0
    });
    let (a, b) = if sane { (a, b) } else { start };
    StandCurve { a, b, sd: 0.0 }
}

/// The slope b of Schumacher's curve (DBH in metres) where the rows cannot tell it: the fit
/// of ln(H − 1.3) on 1 / DBH over the 972 SYSSIFOSS trees of 10 cm or more (Weiser et al.
/// 2022, ESSD 14: 2989; field DBH, LiDAR heights; temperate mixed stands) gives −0.153, its
/// six plots −0.10 to −0.17 and its species −0.12 (Carpinus) to −0.20 (Pseudotsuga); the
/// tropical Nouragues trees of BIOMASS (888 of 10 cm or more) −0.11; the simulator's
/// Chapman–Richards curve −0.17 between 20 and 50 cm.
const GENERIC_SLOPE: f64 = -0.15;

/// Where between the lower bounds the curve of a stand with no top in sight runs (the share
/// of bounds under it): [`StandCurve::through_bounds`].
const BOUNDS_QUANTILE: f64 = 0.75;

/// Breast height (m): where the curve starts.
const BREAST_HEIGHT_M: f64 = 1.3;

impl StandCurve {
    /// The predicted height (m) at `dbh` (m).
    pub fn at(&self, dbh: f64) -> f64 {
        BREAST_HEIGHT_M + (self.a + self.b / dbh).exp()
    }

    /// The curve through (DBH m, height m, censored) rows, with the robust sd of the uncensored
    /// rows' residuals (m). A censored height (top not in sight) is a lower bound: one below
    /// the curve says nothing against it, one above says the curve is too low there. So, with
    /// at least three uncensored rows, the curve is the robust fit through them and the bounds
    /// above it, refitted until that set settles (a censored regression in the limit of exact
    /// heights); else the bounds of hidden tops would pull the curve down. Fewer: the bounds'
    /// upper quartile under the generic slope ([`StandCurve::through_bounds`]); a fit whose
    /// heights fall with DBH takes that slope too. Each fit starts as a robust line in
    /// (1 / DBH, ln(H − 1.3)) and is refined in metres, so that a tall tree's error weighs what a short one's does (on simulated TLS
    /// seeds 11–22 the mean height RMSE is the same either way, 1.71 m; MLS seeds 11–15 0.78
    /// against 0.79 m).
    fn fit(rows: &[(f64, f64, bool)]) -> StandCurve {
        let line = |keep: &dyn Fn(&(f64, f64, bool)) -> bool| {
            let (xs, hs): (Vec<f64>, Vec<f64>) = rows
                .iter()
                .filter(|r| keep(r))
                .map(|r| (1.0 / r.0, above_form_start(r.1)))
                .unzip();
            let ys: Vec<f64> = hs.iter().map(|h| (h - BREAST_HEIGHT_M).ln()).collect();
            let (a, b, _) = super::curve::robust_line(&xs, &ys);
            refine_in_metres(&xs, &hs, (a, b))
        };
        let exact = rows.iter().filter(|r| !r.2).count();
        if exact < 3 {
            return StandCurve::through_bounds(rows);
        }
        let mut fit = line(&|r| !r.2);
        let mut kept: Option<Vec<bool>> = None;
        for _ in 0..20 {
            let c = fit;
            let keep = |r: &(f64, f64, bool)| !r.2 || r.1 > c.at(r.0);
            let next: Vec<bool> = rows.iter().map(keep).collect();
            if kept.as_ref() == Some(&next) {
                break;
            }
            fit = line(&keep);
            kept = Some(next);
        }
        if fit.b > 0.0 {
            // Heights falling with DBH: no stand grows so; the rows are too few or too
            // scattered to tell the slope, so it takes the generic one, over the rows the
            // censored fit settled on.
            let settled: Vec<(f64, f64, bool)> = match &kept {
                Some(k) => rows.iter().zip(k).filter(|(_, &k)| k).map(|(r, _)| *r).collect(),
                None => rows.to_vec(),
            };
            fit = StandCurve::with_slope(&settled, GENERIC_SLOPE, 0.5);
        }
        let res: Vec<f64> = rows.iter().filter(|r| !r.2).map(|r| r.1 - fit.at(r.0)).collect();
        StandCurve {
            sd: robust_sd(res),
            ..fit
        }
    }

    /// The curve of slope `b` whose level leaves the share `q` of the rows under it (each
    /// row's level is ln(H − 1.3) − b / DBH; the curve takes their `q` quantile).
    fn with_slope(rows: &[(f64, f64, bool)], b: f64, q: f64) -> StandCurve {
        let mut levels: Vec<f64> = rows
            .iter()
            .map(|r| (above_form_start(r.1) - BREAST_HEIGHT_M).ln() - b / r.0)
            .filter(|a| a.is_finite())
            .collect();
        levels.sort_by(f64::total_cmp);
        let a = match levels.len() {
            0 => 0.0,
            n => levels[((q * n as f64).ceil() as usize).clamp(1, n) - 1],
        };
        StandCurve { a, b, sd: 0.0 }
    }

    /// The curve when (almost) every row is a lower bound, a top hidden behind other crowns
    /// (a dense stand scanned from below, a scanner that looks up too little): the bounds
    /// fall short of their trees by as much as each was hidden, so their middle would be a
    /// curve metres too low, and they hardly tell how height grows with DBH. The slope is then
    /// the generic one ([`GENERIC_SLOPE`]) and the level the bounds' upper quartile
    /// ([`BOUNDS_QUANTILE`]): the least hidden tops come nearest their trees. Simulated
    /// single-scan TLS plots of 800 stems/ha, with at most a few tops in sight, seeds 11–14:
    /// height RMSE 4.86 / 5.43 / 5.55 / 4.53 m with the bounds' robust fit, 2.38 / 1.68 / 1.76
    /// / 2.88 m with this. Fixed-tilt MLS seeds 12 and 14 (on 12 one reliable top of 33 in
    /// sight): 6.45 → 2.67 and 2.56 → 1.52 m; seeds 11, 13 and 15 unchanged. Single-scan TLS
    /// at 400 stems/ha: seed 12 (two tops in sight) 1.59 → 1.93 m, seeds 11 and 13–22 unchanged.
    fn through_bounds(rows: &[(f64, f64, bool)]) -> StandCurve {
        let fit = StandCurve::with_slope(rows, GENERIC_SLOPE, BOUNDS_QUANTILE);
        // The scatter is that of the least hidden tops, the bounds above the curve; those
        // below it fall short by how much each was hidden.
        let res: Vec<f64> = rows
            .iter()
            .map(|r| r.1 - fit.at(r.0))
            .filter(|r| *r > 0.0)
            .collect();
        StandCurve {
            sd: robust_sd(res),
            ..fit
        }
    }
}

/// Heights at or under breast height count as 10 cm above it, where the curve's form starts.
fn above_form_start(h: f64) -> f64 {
    h.max(BREAST_HEIGHT_M + 0.1)
}

/// The curve's scatter from residuals (m): 1.4826 × their median absolute value, at least
/// [`STAND_CURVE_MIN_SD`].
fn robust_sd(res: Vec<f64>) -> f64 {
    (1.4826 * super::curve::median(res.into_iter().map(f64::abs).collect())).max(STAND_CURVE_MIN_SD)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An upright stem of 30 cm at (x, 0).
    fn axis(x: f64) -> Axis {
        Axis {
            x,
            y: 0.0,
            slope_x: 0.0,
            slope_y: 0.0,
            r: 0.15,
        }
    }

    #[test]
    fn voxel_columns_find_what_a_hash_finds() {
        // Sorted keys with gaps in x, y and z, negative coordinates, one long column.
        let mut keys: Vec<[i32; 3]> = Vec::new();
        for x in -3..4 {
            for y in (-5..6).step_by(2) {
                for z in 0..((x * 7 + y * 3_i32).rem_euclid(9)) {
                    keys.push([x, y, 3 * z - 2]);
                }
            }
        }
        keys.extend((0..50).map(|z| [4, 0, z]));
        keys.sort();
        let columns = VoxelIndex::new(&keys);
        assert!(matches!(columns, VoxelIndex::Columns { .. }));
        let hash: FxHashMap<[i32; 3], u32> = keys.iter().enumerate().map(|(v, k)| (*k, v as u32)).collect();
        for x in -5..7 {
            for y in -7..8 {
                for z in -4..52 {
                    let k = [x, y, z];
                    assert_eq!(columns.get(k), hash.get(&k).copied(), "{k:?}");
                }
            }
        }
        // Too many columns for a dense grid: hashed, same answers.
        let far = vec![[0, 0, 1], [1 << 20, 1 << 20, 2]];
        let sparse = VoxelIndex::new(&far);
        assert!(matches!(sparse, VoxelIndex::Hash(_)));
        assert_eq!(sparse.get([1 << 20, 1 << 20, 2]), Some(1));
        assert_eq!(sparse.get([0, 0, 2]), None);
        assert!(VoxelIndex::new(&[]).get([0, 0, 0]).is_none());
    }

    fn measured(crown: f64, top: Option<f64>, seen: bool) -> TreeHeight {
        TreeHeight {
            height: Some(top.unwrap_or(crown)),
            top_seen: seen,
            from_crown: Some(crown),
            from_top: top,
            note: None,
            modelled: false,
            crown_top: None,
            crown_apex: false,
        }
    }

    /// A stand curve of Schumacher's form: 14.1 m at 15 cm, 21.4 m at 30 cm, 26.5 m at 60 cm.
    fn schumacher(d: f64) -> f64 {
        1.3 + (3.45 - 0.135 / d).exp()
    }

    #[test]
    fn the_stand_curve_levels_off_as_stands_do() {
        // Heights on a Chapman–Richards curve (the simulator's: 1.3 + 30 (1 − e^(−4.5 D))^1.2)
        // from 15 to 45 cm; the thickest tree, 70 cm, is predicted within 0.5 m. The logarithmic
        // curve fitted to the same trees gives 32.0 m there, 2.2 m too high (this one 29.7).
        let cr = |d: f64| 1.3 + 30.0 * (1.0 - (-4.5 * d).exp()).powf(1.2);
        let rows: Vec<(f64, f64, bool)> = (0..16)
            .map(|k| {
                let d = 0.15 + 0.02 * k as f64;
                (d, cr(d), false)
            })
            .collect();
        let fit = StandCurve::fit(&rows);
        for d in [0.15, 0.3, 0.45, 0.7] {
            assert!(
                (fit.at(d) - cr(d)).abs() < 0.5,
                "at {d}: {} vs {}",
                fit.at(d),
                cr(d)
            );
        }
        // Heights below breast height, a single size or one tree do not break it.
        for rows in [
            vec![(0.2, 1.0, false); 3],
            vec![(0.3, 20.0, false); 5],
            vec![(0.3, 20.0, true)],
        ] {
            let f = StandCurve::fit(&rows);
            assert!(f.at(0.3).is_finite() && f.at(0.3) > 1.3, "{rows:?}: {f:?}");
        }
    }

    #[test]
    fn hidden_tops_are_lower_bounds_that_do_not_pull_the_stand_curve_down() {
        // The six thin trees' tops in sight, the six thick ones' hidden 4 m below their tops.
        // An ordinary fit bends down to the hidden ones; the censored fit stays on the curve.
        let curve = schumacher;
        let rows: Vec<(f64, f64, bool)> = (0..12)
            .map(|k| {
                let d = 0.12 + 0.03 * k as f64;
                let hidden = k >= 6;
                (d, curve(d) - if hidden { 4.0 } else { 0.0 }, hidden)
            })
            .collect();
        let fit = StandCurve::fit(&rows);
        for d in [0.15f64, 0.3, 0.45] {
            assert!(
                (fit.at(d) - curve(d)).abs() < 0.3,
                "at {d}: {} vs {}",
                fit.at(d),
                curve(d)
            );
        }
        assert!(fit.sd <= STAND_CURVE_MIN_SD + 1e-9);
        let plain: Vec<(f64, f64, bool)> = rows.iter().map(|r| (r.0, r.1, false)).collect();
        assert!(StandCurve::fit(&plain).at(0.45) < curve(0.45) - 1.5);
        // A tree whose top was not in sight gets no "seen" flag however its crown ends, and
        // its lower bound below the curve gives way to the curve.
        let dbh: Vec<Option<f64>> = (0..12).map(|k| Some(0.12 + 0.03 * k as f64)).collect();
        let trees: Vec<TreeHeight> = rows
            .iter()
            .map(|r| measured(r.1 + 0.2, Some(r.1), true))
            .collect();
        let mut h = Heights {
            trees,
            point_tree: Vec::new(),
        };
        settle_with_stand_curve(&mut h, &dbh, &|k, _| Some(k < 6));
        for (k, t) in h.trees.iter().enumerate() {
            let d = dbh[k].unwrap();
            assert_eq!(t.top_seen, k < 6);
            assert!((t.height.unwrap() - curve(d)).abs() < 0.5, "tree {k}: {t:?}");
            assert_eq!(t.modelled, k >= 6);
        }
    }

    #[test]
    fn a_stand_with_no_top_in_sight_takes_its_curve_from_the_least_hidden_tops() {
        // Twenty trees, every top hidden (a dense stand seen from below), in an order
        // unrelated to DBH: five seen nearly to the top (bounds 0–0.4 m short of the curve),
        // the others 1–8 m short. The bounds' middle runs 3 m under the curve; their upper
        // quartile with the generic slope runs within a metre and a half of it from 15 to 60 cm.
        let curve = schumacher;
        let short = |k: usize| {
            if k < 5 {
                0.1 * k as f64
            } else {
                1.0 + 0.5 * (k - 5) as f64
            }
        };
        let rows: Vec<(f64, f64, bool)> = (0..20)
            .map(|k| {
                let d = 0.15 + 0.45 * ((k * 7) % 20) as f64 / 19.0;
                (d, curve(d) - short(k), true)
            })
            .collect();
        let fit = StandCurve::fit(&rows);
        assert_eq!(fit.b, GENERIC_SLOPE);
        for d in [0.15, 0.3, 0.45, 0.6] {
            assert!(
                (fit.at(d) - curve(d)).abs() < 1.5,
                "at {d}: {} vs {}",
                fit.at(d),
                curve(d)
            );
        }
        let middle = StandCurve::with_slope(&rows, GENERIC_SLOPE, 0.5);
        assert!(middle.at(0.3) < curve(0.3) - 2.5, "{middle:?}");
        // The least hidden quarter lie above it, the rest under.
        let above = rows.iter().filter(|r| r.1 > fit.at(r.0)).count();
        assert!((3..=6).contains(&above), "{above} of 20 above");
        // Heights that fall with DBH (a few scattered rows) take the generic slope as well.
        let falling: Vec<(f64, f64, bool)> = [(0.2, 24.0), (0.3, 22.0), (0.4, 21.0), (0.5, 19.0)]
            .into_iter()
            .map(|(d, h)| (d, h, false))
            .collect();
        let f = StandCurve::fit(&falling);
        assert_eq!(f.b, GENERIC_SLOPE);
        assert!(
            f.at(0.5) > f.at(0.2) && (18.0..26.0).contains(&f.at(0.35)),
            "{f:?}"
        );
    }

    /// `n` trees from 20 cm up by `step` (m), their treetops in sight on [`schumacher`]'s
    /// curve and their crowns `over` (m) above it: reliable rows.
    fn reliable_on_curve(n: usize, step: f64, over: f64) -> (Vec<Option<f64>>, Vec<TreeHeight>) {
        let dbh: Vec<Option<f64>> = (0..n).map(|k| Some(0.2 + step * k as f64)).collect();
        let trees = dbh
            .iter()
            .map(|d| {
                let h = schumacher(d.unwrap());
                measured(h + over, Some(h), true)
            })
            .collect();
        (dbh, trees)
    }

    #[test]
    fn a_lower_bound_more_slender_than_trees_stand_takes_the_curve() {
        // Ten tops in sight on the curve; two hidden ones 1.9 m above it: a 15 cm tree (16.0 m,
        // 107 × its DBH: a neighbour's top over it) and a 30 cm one (78 ×, kept as a bound).
        let curve = schumacher;
        let (mut dbh, mut trees) = reliable_on_curve(10, 0.03, 0.2);
        for d in [0.15, 0.3] {
            let h = curve(d) + 1.9;
            dbh.push(Some(d));
            trees.push(measured(h, Some(h), false));
        }
        let mut h = Heights {
            trees,
            point_tree: Vec::new(),
        };
        settle_with_stand_curve(&mut h, &dbh, &|k, _| Some(k < 10));
        let (thin, thick) = (&h.trees[10], &h.trees[11]);
        assert!(
            thin.modelled && (thin.height.unwrap() - curve(0.15)).abs() < 0.5,
            "{thin:?}"
        );
        assert!(
            !thick.modelled && thick.height == Some(curve(0.3) + 1.9),
            "{thick:?}"
        );
    }

    #[test]
    fn a_slender_trees_height_does_not_shape_the_stand_curve() {
        // Two tops in sight on the curve, seven hidden ones half a metre under it, and a
        // 20 cm tree whose crown and treetop agree on a neighbour's top 6 m above its own
        // (117 times its DBH), in sight; then a hidden lower bound far under the curve.
        let curve = schumacher;
        let mut dbh: Vec<Option<f64>> = Vec::new();
        let mut trees: Vec<TreeHeight> = Vec::new();
        let mut seen: Vec<bool> = Vec::new();
        for (d, dh, s) in [(0.35, 0.0, true), (0.5, 0.0, true)]
            .into_iter()
            .chain((0..7).map(|k| (0.24 + 0.04 * k as f64, -0.5, false)))
            .chain([(0.2, 6.0, true), (0.3, -6.0, false)])
        {
            let h = curve(d) + dh;
            dbh.push(Some(d));
            trees.push(measured(h + 0.2, Some(h), s));
            seen.push(s);
        }
        let mut h = Heights {
            trees,
            point_tree: Vec::new(),
        };
        settle_with_stand_curve(&mut h, &dbh, &|k, _| Some(seen[k]));
        let last = h.trees.last().unwrap();
        assert!(last.modelled, "{last:?}");
        assert!(
            (last.height.unwrap() - curve(0.3)).abs() < 0.7,
            "{last:?} vs {}",
            curve(0.3)
        );
        // The slender tree is then judged like any other: 6 m over the curve, a neighbour's.
        // (With two tops in sight the curve has the generic slope, 0.7 m under this one's at
        // 20 cm.)
        let slender = &h.trees[9];
        assert!(
            slender.modelled && (slender.height.unwrap() - curve(0.2)).abs() < 1.0,
            "{slender:?}"
        );
    }

    #[test]
    fn a_few_trees_curve_lifts_a_lower_bound_and_overrules_nothing_else() {
        // Six reliable trees: too few to judge measurements by, enough to beat a lower bound.
        let curve = schumacher;
        let (mut dbh, mut trees) = reliable_on_curve(6, 0.05, 0.3);
        // Under a neighbour's crown, its own cut off at 6 m: a lower bound, the curve above it.
        dbh.push(Some(0.45));
        trees.push(measured(6.0, None, false));
        // Answers 3 m apart: the treetop stays, whichever is nearer the curve.
        dbh.push(Some(0.3));
        trees.push(measured(curve(0.3), Some(curve(0.3) - 3.0), true));
        // A crown far above the curve with no treetop: kept (a full stand would replace it).
        dbh.push(Some(0.25));
        trees.push(measured(curve(0.25) + 8.0, None, true));
        // A lower bound above the curve: kept.
        dbh.push(Some(0.25));
        trees.push(measured(curve(0.25) + 1.0, None, false));
        let mut h = Heights {
            trees,
            point_tree: Vec::new(),
        };
        settle_with_stand_curve(&mut h, &dbh, &|_, _| None);
        let bound = &h.trees[6];
        assert!(
            bound.modelled && !bound.top_seen && (bound.height.unwrap() - curve(0.45)).abs() < 0.5,
            "{bound:?}"
        );
        assert_eq!(h.trees[7].height, Some(curve(0.3) - 3.0));
        assert_eq!(h.trees[8].height, Some(curve(0.25) + 8.0));
        assert_eq!(h.trees[9].height, Some(curve(0.25) + 1.0));
        assert!(h.trees.iter().enumerate().all(|(k, t)| t.modelled == (k == 6)));
        // Four reliable trees: no curve at all.
        let mut few = Heights {
            trees: h.trees[2..7].to_vec(),
            point_tree: Vec::new(),
        };
        few.trees[4] = measured(6.0, None, false);
        settle_with_stand_curve(&mut few, &dbh[2..7], &|_, _| None);
        assert_eq!(few.trees[4].height, Some(6.0));
    }

    #[test]
    fn heights_far_off_the_stand_curve_or_lower_bounds_below_it_take_the_curve() {
        // Ten reliable trees on the curve ± 0.3 m.
        let curve = schumacher;
        let mut dbh: Vec<Option<f64>> = (0..10).map(|k| Some(0.15 + 0.03 * k as f64)).collect();
        let mut trees: Vec<TreeHeight> = dbh
            .iter()
            .enumerate()
            .map(|(k, d)| {
                let h = curve(d.unwrap()) + if k % 2 == 0 { 0.3 } else { -0.3 };
                measured(h + 0.2, Some(h), true)
            })
            .collect();
        // A neighbour's crown above the top, with no treetop: far off, the curve's used.
        dbh.push(Some(0.3));
        trees.push(measured(curve(0.3) + 9.0, None, true));
        // Top not seen, the measurement a lower bound 6 m below: the curve, which is above it.
        dbh.push(Some(0.25));
        trees.push(measured(curve(0.25) - 6.0, None, false));
        // Top not seen but above the curve, with its own treetop: the lower bound stays.
        dbh.push(Some(0.2));
        trees.push(measured(curve(0.2) + 0.5, Some(curve(0.2) + 0.5), false));
        // A crown above the curve with no treetop of its own, however close: the curve.
        dbh.push(Some(0.22));
        trees.push(measured(curve(0.22) + 1.0, None, true));
        // Its own treetop, 8 m under the curve and the crown's answer further off: the
        // treetop. 8 m over it, a neighbour's top may lean over the axis: the curve.
        dbh.push(Some(0.28));
        trees.push(measured(curve(0.28) + 10.0, Some(curve(0.28) - 8.0), true));
        dbh.push(Some(0.29));
        trees.push(measured(curve(0.29) - 10.0, Some(curve(0.29) + 8.0), true));
        // A crown above the curve with no treetop, but its top is the tree's own apex: kept.
        dbh.push(Some(0.22));
        trees.push(TreeHeight {
            crown_apex: true,
            ..measured(curve(0.22) + 1.0, None, true)
        });
        // A crown top in sight 3.5 m under the curve, no treetop: the reliable trees scatter by
        // 0.3 m, but a stand by more (STAND_CURVE_MIN_SD): kept.
        dbh.push(Some(0.24));
        trees.push(measured(curve(0.24) - 3.5, None, true));
        let mut h = Heights {
            trees,
            point_tree: Vec::new(),
        };
        settle_with_stand_curve(&mut h, &dbh, &|_, _| None);
        for t in &h.trees[..10] {
            assert!(!t.modelled);
        }
        let far = &h.trees[10];
        assert!(
            far.modelled && (far.height.unwrap() - curve(0.3)).abs() < 0.5,
            "{far:?}"
        );
        let low = &h.trees[11];
        assert!(
            low.modelled && (low.height.unwrap() - curve(0.25)).abs() < 0.5,
            "{low:?}"
        );
        let above = &h.trees[12];
        assert!(!above.modelled && (above.height.unwrap() - curve(0.2) - 0.5).abs() < 1e-9);
        let covered = &h.trees[13];
        assert!(
            covered.modelled && !covered.top_seen && (covered.height.unwrap() - curve(0.22)).abs() < 0.5,
            "{covered:?}"
        );
        let own = &h.trees[14];
        assert!(
            !own.modelled && own.top_seen && own.height == Some(curve(0.28) - 8.0),
            "{own:?}"
        );
        let over = &h.trees[15];
        assert!(
            over.modelled && (over.height.unwrap() - curve(0.29)).abs() < 0.5,
            "{over:?}"
        );
        let short = &h.trees[17];
        assert!(
            !short.modelled && short.height == Some(curve(0.24) - 3.5),
            "{short:?}"
        );
        let apex = &h.trees[16];
        assert!(
            !apex.modelled && apex.height == Some(curve(0.22) + 1.0),
            "{apex:?}"
        );
    }

    /// A cone of crown points with its apex at `apex`, 4 m deep and 2 m wide at the base.
    fn cone(apex: [f64; 3]) -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for k in 0..40 {
            let depth = 0.1 * k as f64;
            for j in 0..24 {
                let a = j as f64 * std::f64::consts::TAU / 24.0;
                let r = 0.5 * depth;
                pts.push([apex[0] + r * a.cos(), apex[1] + r * a.sin(), apex[2] - depth]);
            }
        }
        pts
    }

    /// A horizontal ring of points 10 cm apart (at least 8), each with stem label `id`.
    fn ring_of_points(pts: &mut Vec<[f64; 3]>, stem_of: &mut Vec<u32>, c: [f64; 3], r: f64, id: u32) {
        let n = ((std::f64::consts::TAU * r / 0.1).ceil() as usize).max(8);
        for j in 0..n {
            let a = j as f64 * std::f64::consts::TAU / n as f64;
            pts.push([c[0] + r * a.cos(), c[1] + r * a.sin(), c[2]]);
            stem_of.push(id);
        }
    }

    /// A stem of radius 0.15 m at x0 seen from the ground up to `seen`, labelled `id` at
    /// 1.0–1.6 m.
    fn stem_rings(pts: &mut Vec<[f64; 3]>, stem_of: &mut Vec<u32>, x0: f64, seen: f64, id: u32) {
        for k in 0..=(seen * 10.0) as usize {
            let z = 0.1 * k as f64;
            let label = if (1.0..=1.6).contains(&z) { id } else { 0 };
            ring_of_points(pts, stem_of, [x0, 0.0, z], 0.15, label);
        }
    }

    /// Each tree's crown top by the voxel graph (0.25 m voxels), heights above ground = z.
    fn crown_tops(
        pts: &[[f64; 3]],
        stem_of: &[u32],
        axes: &[Axis],
        cost: f64,
        seeds: &[(usize, [f64; 3])],
    ) -> Vec<f64> {
        let cloud = PointCloud::from_xyz(pts);
        let hag: Vec<f64> = pts.iter().map(|p| p[2]).collect();
        let ground = vec![false; pts.len()];
        segment(
            &cloud,
            &hag,
            &ground,
            stem_of,
            axes,
            [0.0, 0.0],
            0.25,
            cost,
            seeds,
        )
        .trees
        .iter()
        .map(|t| t.from_crown.unwrap())
        .collect()
    }

    /// A 10 m crown (a cone shell) whose apex stands 2.6 m from a 14 m tree's axis, where the
    /// taller crown's flank touches it 1.7 m below the apex. The taller stem is seen up to
    /// 12 m, the shorter one only to its crown's base at 5 m (hidden inside its crown above):
    /// along the graph the short crown's apex is nearer the tall stem's top than its own stem,
    /// and the plain geodesic gives it away; a cost for stepping away from the growing tree's
    /// axis keeps it with the stem beneath it.
    #[test]
    fn an_outward_cost_keeps_a_crown_with_the_stem_beneath_it() {
        let axes = [axis(0.0), axis(2.6)];
        let (mut pts, mut stem_of) = (Vec::new(), Vec::new());
        // (stem, axis x, stem seen up to, apex, crown depth)
        for (t, x0, seen, apex, depth) in [(1u32, 0.0, 12.0, 14.0, 6.0), (2, 2.6, 5.0, 10.0, 5.0)] {
            stem_rings(&mut pts, &mut stem_of, x0, seen, t);
            for k in 0..=(depth * 10.0) as usize {
                let d = 0.1 * k as f64;
                ring_of_points(&mut pts, &mut stem_of, [x0, 0.0, apex - d], 0.35 * d, 0);
            }
            // A whorl of branches at the crown's base, as rings out to the shell.
            for k in 2..=(3.5 * depth) as usize {
                ring_of_points(&mut pts, &mut stem_of, [x0, 0.0, apex - depth], 0.1 * k as f64, 0);
            }
        }
        let height = |cost: f64, t: usize| crown_tops(&pts, &stem_of, &axes, cost, &[])[t];
        let plain = height(0.0, 1);
        assert!(plain < 9.6, "the plain graph left the short tree {plain} m");
        for (t, apex) in [(0, 14.0), (1, 10.0)] {
            let h = height(3.0, t);
            assert!((h - apex).abs() < 0.3, "tree {t}: {h} m, not {apex}");
        }
    }

    /// A conifer of 16 m whose top stands inside the broad crown of a 20 m neighbour 4 m away
    /// (nested ellipsoid shells, the outer 10 m across, from 12 to 20 m; its stem seen up to
    /// 12 m). Grown from the stems alone, the conifer's crown climbs through the shells and
    /// takes the neighbour's top 2 m; seeded from the neighbour's own treetop too, the
    /// neighbour keeps its apex.
    #[test]
    fn a_treetop_seeds_its_crown_from_above() {
        let axes = [axis(0.0), axis(4.0)];
        let (mut pts, mut stem_of) = (Vec::new(), Vec::new());
        for (t, x0, seen) in [(1u32, 0.0, 12.0), (2, 4.0, 10.0)] {
            stem_rings(&mut pts, &mut stem_of, x0, seen, t);
        }
        for scale in [1.0, 0.75, 0.5] {
            for k in 0..=(80.0 * scale) as usize {
                let z = 16.0 - 4.0 * scale + 0.1 * k as f64;
                let r = 5.0 * scale * (1.0 - ((z - 16.0) / (4.0 * scale)).powi(2)).max(0.0).sqrt();
                ring_of_points(&mut pts, &mut stem_of, [0.0, 0.0, z], r.max(0.05), 0);
            }
        }
        for k in 0..=60 {
            let z = 10.0 + 0.1 * k as f64;
            ring_of_points(
                &mut pts,
                &mut stem_of,
                [4.0, 0.0, z],
                (0.5 * (16.0 - z)).max(0.05),
                0,
            );
        }
        let crown = |seeds: &[(usize, [f64; 3])]| crown_tops(&pts, &stem_of, &axes, 3.0, seeds);
        let plain = crown(&[]);
        let seeded = crown(&[(0, [0.0, 0.0, 20.0])]);
        assert!(plain[0] < 19.0, "the stems alone: {plain:?}");
        assert!(
            (seeded[0] - 20.0).abs() < 0.1,
            "seeded from its treetop: {seeded:?}"
        );
    }

    #[test]
    fn a_second_maximum_of_a_crown_is_no_neighbours_treetop() {
        // Two upright stems 4 m apart. The first's crown has two maxima, 28 m over its stem and
        // 27 m 1.5 m toward the second (2.5 m from it); the second, shorter, has no top of its
        // own in the canopy model.
        let axes = [axis(0.0), axis(4.0)];
        let top = |x: f64, h: f64| crate::canopy::Top { x, y: 0.0, h };
        let (own, done) = treetops_of_stems(&[top(0.2, 28.0), top(1.5, 27.0)], &axes);
        assert_eq!(own, vec![Some(0), None]);
        assert_eq!(done, vec![true, true], "both maxima are the first crown's");
        // A top nearer the second stem is the second's.
        let (own, _) = treetops_of_stems(&[top(0.2, 28.0), top(2.5, 27.0)], &axes);
        assert_eq!(own, vec![Some(0), Some(1)]);
        // Out of every stem's reach: no one's.
        let (own, done) = treetops_of_stems(&[top(20.0, 20.0)], &axes);
        assert_eq!((own, done), (vec![None, None], vec![false]));
    }

    #[test]
    fn a_treetop_goes_to_the_stem_below_it_but_not_to_one_beside_it() {
        // Two upright stems 6 m apart; one crown, 25 m high, 1.5 m from the first and 4.5 m
        // from the second; the second's own crown, 20 m high, 2.4 m out: beyond 1 m + 4 %.
        let axes = [
            Axis {
                x: 0.0,
                y: 0.0,
                slope_x: 0.0,
                slope_y: 0.0,
                r: 0.15,
            },
            Axis {
                x: 6.0,
                y: 0.0,
                slope_x: 0.0,
                slope_y: 0.0,
                r: 0.15,
            },
        ];
        let mut pts = cone([1.5, 0.0, 25.0]);
        pts.extend(cone([6.0, 2.4, 20.0]));
        let cloud = PointCloud::from_xyz(&pts);
        let hag: Vec<f64> = pts.iter().map(|p| p[2]).collect();
        let mut h = Heights {
            trees: vec![TreeHeight::default(); 2],
            point_tree: Vec::new(),
        };
        let found = StemTreetops::find(&cloud, &hag, &vec![false; pts.len()], &axes, [0.0, 0.0]).unwrap();
        heights_from_treetops(&found, &mut h);
        let first = h.trees[0].from_top.expect("the first stem's top");
        assert!((first - 25.0).abs() < 0.01, "{first}");
        assert_eq!(h.trees[1].from_top, None, "{:?}", h.trees[1]);
        assert!((treetop_reach(20.0) - 1.8).abs() < 1e-12);
    }

    #[test]
    fn a_crown_top_with_nothing_higher_around_is_the_trees_apex() {
        // A 30 m crown over the first stem; a 34 m one over the second, 3.35 m away, whose
        // flank comes within 1.35 m of the first apex at 30 m and rises above it within the
        // treetop window (2 m at 30 m) but not within 1 m; a third stem under that flank,
        // whose graph climbed to 31 m on it. Apexes at cell centres of the 0.5 m CHM.
        let axis = |x: f64| Axis {
            x,
            y: 0.25,
            slope_x: 0.0,
            slope_y: 0.0,
            r: 0.15,
        };
        let axes = [axis(0.25), axis(3.6), axis(5.1)];
        let mut pts = cone([0.25, 0.25, 30.0]);
        pts.extend(cone([3.6, 0.25, 34.0]));
        let cloud = PointCloud::from_xyz(&pts);
        let hag: Vec<f64> = pts.iter().map(|p| p[2]).collect();
        let crown = |top: [f64; 3]| TreeHeight {
            height: Some(top[2]),
            from_crown: Some(top[2]),
            crown_top: Some(top),
            ..TreeHeight::default()
        };
        let mut h = Heights {
            trees: vec![
                crown([0.25, 0.25, 30.0]),
                crown([3.6, 0.25, 34.0]),
                crown([5.1, 0.25, 31.0]),
            ],
            point_tree: Vec::new(),
        };
        let found = StemTreetops::find(&cloud, &hag, &vec![false; pts.len()], &axes, [0.0, 0.0]).unwrap();
        heights_from_treetops(&found, &mut h);
        assert_eq!(h.trees[0].from_top, None, "{:?}", h.trees[0]);
        assert!(h.trees[0].crown_apex, "{:?}", h.trees[0]);
        assert!(
            (h.trees[1].from_top.unwrap() - 34.0).abs() < 0.01,
            "{:?}",
            h.trees[1]
        );
        assert!(!h.trees[2].crown_apex, "{:?}", h.trees[2]);
    }

    /// A crown top in the canopy model's corner cell: the apex test looks a metre round it,
    /// past the grid's last row and column (a simulated 4-scan TLS plot, seed 13, panicked
    /// there).
    #[test]
    fn a_crown_top_in_the_canopy_models_corner_is_judged_without_leaving_the_grid() {
        let axis = |x: f64, y: f64| Axis {
            x,
            y,
            slope_x: 0.0,
            slope_y: 0.0,
            r: 0.15,
        };
        let pts = cone([0.25, 0.25, 30.0]);
        let cloud = PointCloud::from_xyz(&pts);
        let hag: Vec<f64> = pts.iter().map(|p| p[2]).collect();
        // The cone's south-east corner: its highest return there, at the corner cell.
        let (mut xmax, mut ymin) = (f64::MIN, f64::MAX);
        for p in pts.iter().filter(|p| p[2] > 2.0) {
            xmax = xmax.max(p[0]);
            ymin = ymin.min(p[1]);
        }
        let corner = [xmax - 0.01, ymin + 0.01, 5.0];
        let mut h = Heights {
            trees: vec![
                TreeHeight::default(),
                TreeHeight {
                    height: Some(corner[2]),
                    from_crown: Some(corner[2]),
                    crown_top: Some(corner),
                    ..TreeHeight::default()
                },
            ],
            point_tree: Vec::new(),
        };
        let found = StemTreetops::find(
            &cloud,
            &hag,
            &vec![false; pts.len()],
            &[axis(0.25, 0.25), axis(corner[0], corner[1])],
            [0.0, 0.0],
        )
        .expect("a canopy model");
        heights_from_treetops(&found, &mut h);
        let chm = &found.chm;
        assert_eq!(chm.cell_of(corner[0], corner[1]), Some((chm.nx - 1, chm.ny - 1)));
        // Higher returns stand within a metre: not the second tree's apex.
        assert!(!h.trees[1].crown_apex, "{:?}", h.trees[1]);
        assert!(
            (h.trees[0].from_top.unwrap() - 30.0).abs() < 0.01,
            "{:?}",
            h.trees[0]
        );
    }
}
