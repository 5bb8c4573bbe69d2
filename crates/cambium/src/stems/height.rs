//! Tree heights by crown segmentation: vegetation points are voxelised; voxels holding stem
//! points seed their tree; every other voxel joins the tree it is nearest to along the graph of
//! touching voxels (multi-source Dijkstra, 26-neighbourhood). A tree's height is its highest
//! voxel with at least two points (one stray point is not a top); the top counts as seen when
//! three or more of the tree's voxels lie within a metre of it.

use crate::cloud::PointCloud;
use crate::index::FxHashMap;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

#[derive(Clone, Debug, Default)]
pub struct TreeHeight {
    pub height: Option<f64>,
    pub top_seen: bool,
}

#[derive(Clone, Debug)]
pub struct Heights {
    pub trees: Vec<TreeHeight>,
    /// Per point: tree id (0 none).
    pub point_tree: Vec<u32>,
}

pub fn segment(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    stem_of: &[u32],
    n_trees: usize,
    origin: [f64; 2],
    voxel: f64,
) -> Heights {
    let n = cloud.len();
    let mut keyed: Vec<([i32; 3], u32)> = (0..n)
        .filter(|&i| !ground[i] && hag[i] > 0.3 && hag[i].is_finite())
        .map(|i| {
            (
                [
                    ((cloud.x[i] - origin[0]) / voxel).floor() as i32,
                    ((cloud.y[i] - origin[1]) / voxel).floor() as i32,
                    (hag[i] / voxel).floor() as i32,
                ],
                i as u32,
            )
        })
        .collect();
    keyed.sort_unstable();
    // Voxels: key, top height, point count, seed tree.
    let mut keys: Vec<[i32; 3]> = Vec::new();
    let mut top: Vec<f64> = Vec::new();
    let mut count: Vec<u32> = Vec::new();
    let mut seed: Vec<u32> = Vec::new();
    let mut point_voxel: Vec<(u32, u32)> = Vec::with_capacity(keyed.len());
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
        point_voxel.push((*i, v as u32));
    }
    let map: FxHashMap<[i32; 3], u32> = keys.iter().enumerate().map(|(v, k)| (*k, v as u32)).collect();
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
    let offsets: Vec<([i32; 3], f32)> = (-1..=1)
        .flat_map(|a| (-1..=1).flat_map(move |b| (-1..=1).map(move |c| [a, b, c])))
        .filter(|o| *o != [0, 0, 0])
        .map(|o| (o, ((o[0] * o[0] + o[1] * o[1] + o[2] * o[2]) as f32).sqrt()))
        .collect();
    while let Some(Reverse((d_bits, v))) = heap.pop() {
        let d = f32::from_bits(d_bits);
        if d > dist[v as usize] {
            continue;
        }
        let k = keys[v as usize];
        for (o, w) in &offsets {
            let nk = [k[0] + o[0], k[1] + o[1], k[2] + o[2]];
            if let Some(&u) = map.get(&nk) {
                let nd = d + w;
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
    for v in 0..keys.len() {
        let t = label[v] as usize;
        if t == 0 {
            continue;
        }
        best_any[t - 1] = best_any[t - 1].max(top[v]);
        if count[v] >= 2 {
            best[t - 1] = best[t - 1].max(top[v]);
        }
    }
    let mut near_top = vec![0u32; n_trees];
    for t in 0..n_trees {
        if best[t] == f64::MIN && best_any[t] > f64::MIN {
            best[t] = best_any[t];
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
            };
        }
    }
    let mut point_tree = vec![0u32; n];
    for (i, v) in point_voxel {
        point_tree[i as usize] = label[v as usize];
    }
    Heights { trees, point_tree }
}
