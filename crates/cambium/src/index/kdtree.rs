//! A static kd-tree over `D`-dimensional f64 points: nearest neighbours, k nearest, radius search
//! and radius counts.
//!
//! Built once by median splits on the widest axis of each node's bounding box (leaves of at most
//! [`LEAF`] points), then read-only and shareable across threads. Points are stored in tree
//! order, so that queries touching one leaf read contiguous memory, and every node keeps its
//! tight bounding box: a node wholly inside a query ball is counted without visiting its points,
//! which is what makes radius *counts* much cheaper than radius *searches* in dense clouds.
//! Points with a non-finite coordinate are not indexed (no query returns them).
//!
//! Unlike an incremental tree, this one has no trouble with many identical or collinear points
//! (LiDAR has both): a split of equal values just makes an unbalanced but correct node.

use rayon::prelude::*;

/// Points a leaf holds at most.
pub const LEAF: usize = 24;

#[derive(Clone, Debug)]
struct Node<const D: usize> {
    lo: [f64; D],
    hi: [f64; D],
    start: u32,
    end: u32,
    /// Index of the left child; the right child follows the left subtree. 0 for a leaf.
    left: u32,
    right: u32,
}

/// A kd-tree over points in `D` dimensions (2 for stem maps, 3 for clouds).
#[derive(Clone, Debug)]
pub struct KdTree<const D: usize> {
    nodes: Vec<Node<D>>,
    pts: Vec<[f64; D]>,
    ids: Vec<u32>,
}

#[inline]
fn d2<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    let mut s = 0.0;
    for k in 0..D {
        let d = a[k] - b[k];
        s += d * d;
    }
    s
}

/// Squared distances from `q` to the nearest and the farthest point of a box.
#[inline]
fn box_d2<const D: usize>(lo: &[f64; D], hi: &[f64; D], q: &[f64; D]) -> (f64, f64) {
    let mut near = 0.0;
    let mut far = 0.0;
    for k in 0..D {
        let a = lo[k] - q[k];
        let b = q[k] - hi[k];
        let n = a.max(b).max(0.0);
        near += n * n;
        let f = a.abs().max(b.abs());
        far += f * f;
    }
    (near, far)
}

/// Squared distances between the nearest and the farthest points of two boxes.
#[inline]
fn box_box_d2<const D: usize>(alo: &[f64; D], ahi: &[f64; D], blo: &[f64; D], bhi: &[f64; D]) -> (f64, f64) {
    let mut near = 0.0;
    let mut far = 0.0;
    for k in 0..D {
        let n = (blo[k] - ahi[k]).max(alo[k] - bhi[k]).max(0.0);
        near += n * n;
        let f = (bhi[k] - alo[k]).max(ahi[k] - blo[k]);
        far += f * f;
    }
    (near, far)
}

#[inline]
fn box_near_d2<const D: usize>(lo: &[f64; D], hi: &[f64; D], q: &[f64; D]) -> f64 {
    let mut near = 0.0;
    for k in 0..D {
        let n = (lo[k] - q[k]).max(q[k] - hi[k]).max(0.0);
        near += n * n;
    }
    near
}

impl<const D: usize> KdTree<D> {
    /// Builds the tree. Panics if there are more than `u32::MAX` points.
    pub fn build(points: &[[f64; D]]) -> KdTree<D> {
        assert!(
            points.len() < u32::MAX as usize,
            "kd-tree holds at most 2^32 - 1 points"
        );
        let mut items: Vec<([f64; D], u32)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
            .map(|(i, p)| (*p, i as u32))
            .collect();
        let mut nodes = Vec::with_capacity(2 * items.len() / LEAF + 1);
        if !items.is_empty() {
            build_node(&mut items, 0, &mut nodes);
        }
        let (pts, ids) = items.into_iter().unzip();
        KdTree { nodes, pts, ids }
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// The indexed points in tree order, with their original indices.
    pub fn points_in_tree_order(&self) -> impl Iterator<Item = (usize, &[f64; D])> {
        self.ids.iter().map(|&i| i as usize).zip(&self.pts)
    }

    /// Calls `f(index, squared_distance)` for every point within `r` of `q` (inclusive).
    pub fn for_each_within(&self, q: &[f64; D], r: f64, mut f: impl FnMut(usize, f64)) {
        if self.nodes.is_empty() || r.is_nan() || r < 0.0 {
            return;
        }
        let r2 = r * r;
        let mut stack = [0u32; 64];
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let n = &self.nodes[stack[top] as usize];
            if box_near_d2(&n.lo, &n.hi, q) > r2 {
                continue;
            }
            if n.left == 0 {
                for j in n.start as usize..n.end as usize {
                    let dd = d2(&self.pts[j], q);
                    if dd <= r2 {
                        f(self.ids[j] as usize, dd);
                    }
                }
            } else {
                stack[top] = n.right;
                stack[top + 1] = n.left;
                top += 2;
            }
        }
    }

    /// Indices of the points within `r` of `q`, in no particular order.
    pub fn within(&self, q: &[f64; D], r: f64) -> Vec<usize> {
        let mut out = Vec::new();
        self.for_each_within(q, r, |i, _| out.push(i));
        out
    }

    /// `(index, distance)` of the points within `r` of `q`, nearest first.
    pub fn within_sorted(&self, q: &[f64; D], r: f64) -> Vec<(usize, f64)> {
        let mut out = Vec::new();
        self.for_each_within(q, r, |i, dd| out.push((i, dd)));
        out.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        out.into_iter().map(|(i, dd)| (i, dd.sqrt())).collect()
    }

    /// How many points lie within `r` of `q` (inclusive).
    pub fn count_within(&self, q: &[f64; D], r: f64) -> usize {
        if self.nodes.is_empty() || r.is_nan() || r < 0.0 {
            return 0;
        }
        let r2 = r * r;
        let mut count = 0usize;
        let mut stack = [0u32; 64];
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let n = &self.nodes[stack[top] as usize];
            let (near, far) = box_d2(&n.lo, &n.hi, q);
            if near > r2 {
                continue;
            }
            if far <= r2 {
                count += (n.end - n.start) as usize;
            } else if n.left == 0 {
                for p in &self.pts[n.start as usize..n.end as usize] {
                    count += (d2(p, q) <= r2) as usize;
                }
            } else {
                stack[top] = n.right;
                stack[top + 1] = n.left;
                top += 2;
            }
        }
        count
    }

    /// For every indexed point, how many indexed points (itself included) lie within `r`.
    /// Indexed by the points' original indices; non-indexed points get 0. Runs in parallel.
    ///
    /// The points of one leaf are counted together (a dual-tree count, after Gray & Moore
    /// 2001): one walk of the tree from the leaf's box settles every node wholly within `r` of
    /// all its points, or wholly beyond; each point then tests only the leaves left straddling
    /// — in dense clouds the walk from the root was most of the time.
    pub fn count_within_each(&self, r: f64, n_original: usize) -> Vec<u32> {
        let mut out = vec![0u32; n_original];
        if self.nodes.is_empty() || r.is_nan() || r < 0.0 {
            return out;
        }
        let r2 = r * r;
        let leaves: Vec<u32> = (0..self.nodes.len() as u32)
            .filter(|&i| self.nodes[i as usize].left == 0)
            .collect();
        let per_leaf: Vec<Vec<u32>> = leaves
            .par_iter()
            .with_min_len(16)
            .map_init(Vec::new, |partial, &li| self.count_leaf(li, r2, partial))
            .collect();
        for (&li, counts) in leaves.iter().zip(&per_leaf) {
            let n = &self.nodes[li as usize];
            for (j, &c) in (n.start as usize..n.end as usize).zip(counts) {
                out[self.ids[j] as usize] = c;
            }
        }
        out
    }

    fn count_leaf(&self, leaf: u32, r2: f64, partial: &mut Vec<([f64; D], [f64; D], u32, u32)>) -> Vec<u32> {
        let ql = &self.nodes[leaf as usize];
        partial.clear();
        let mut full = 0u32;
        let mut stack = [0u32; 64];
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let n = &self.nodes[stack[top] as usize];
            let (near, far) = box_box_d2(&ql.lo, &ql.hi, &n.lo, &n.hi);
            if near > r2 {
                continue;
            }
            if far <= r2 {
                full += n.end - n.start;
            } else if n.left == 0 {
                partial.push((n.lo, n.hi, n.start, n.end));
            } else {
                stack[top] = n.right;
                stack[top + 1] = n.left;
                top += 2;
            }
        }
        self.pts[ql.start as usize..ql.end as usize]
            .iter()
            .map(|q| {
                let mut c = full;
                for (lo, hi, start, end) in partial.iter() {
                    let (near, far) = box_d2(lo, hi, q);
                    if near > r2 {
                        continue;
                    }
                    if far <= r2 {
                        c += end - start;
                    } else {
                        for p in &self.pts[*start as usize..*end as usize] {
                            c += (d2(p, q) <= r2) as u32;
                        }
                    }
                }
                c
            })
            .collect()
    }

    /// The nearest point to `q`: `(index, distance)`.
    pub fn nearest(&self, q: &[f64; D]) -> Option<(usize, f64)> {
        self.knn(q, 1).into_iter().next()
    }

    /// The `k` nearest points to `q`, nearest first: `(index, distance)`. Ties broken by index.
    pub fn knn(&self, q: &[f64; D], k: usize) -> Vec<(usize, f64)> {
        if k == 0 || self.nodes.is_empty() || q.iter().any(|v| !v.is_finite()) {
            return Vec::new();
        }
        let mut best = Best::new(k);
        self.knn_node(0, q, &mut best);
        best.into_sorted()
    }

    fn knn_node(&self, ni: u32, q: &[f64; D], best: &mut Best) {
        let n = &self.nodes[ni as usize];
        if n.left == 0 {
            for j in n.start as usize..n.end as usize {
                best.offer(d2(&self.pts[j], q), self.ids[j]);
            }
            return;
        }
        let (a, b) = (n.left, n.right);
        let da = box_near_d2(&self.nodes[a as usize].lo, &self.nodes[a as usize].hi, q);
        let db = box_near_d2(&self.nodes[b as usize].lo, &self.nodes[b as usize].hi, q);
        let ((first, df), (second, ds)) = if da <= db {
            ((a, da), (b, db))
        } else {
            ((b, db), (a, da))
        };
        if df <= best.worst() {
            self.knn_node(first, q, best);
        }
        if ds <= best.worst() {
            self.knn_node(second, q, best);
        }
    }

    /// Bounding box of the indexed points (`None` when empty).
    pub fn bounds(&self) -> Option<([f64; D], [f64; D])> {
        self.nodes.first().map(|n| (n.lo, n.hi))
    }
}

impl KdTree<3> {
    /// Builds a tree over the x, y, z of a cloud (indices are the cloud's point indices).
    pub fn from_cloud(cloud: &crate::cloud::PointCloud) -> KdTree<3> {
        let pts: Vec<[f64; 3]> = cloud.points().collect();
        KdTree::build(&pts)
    }
}

impl KdTree<2> {
    /// Builds a tree over the x, y of a cloud.
    pub fn from_cloud_xy(cloud: &crate::cloud::PointCloud) -> KdTree<2> {
        let pts: Vec<[f64; 2]> = (0..cloud.len()).map(|i| [cloud.x[i], cloud.y[i]]).collect();
        KdTree::build(&pts)
    }
}

/// The k best candidates so far (a small sorted buffer: k is small in practice).
struct Best {
    k: usize,
    items: Vec<(f64, u32)>,
}

impl Best {
    fn new(k: usize) -> Best {
        Best {
            k,
            items: Vec::with_capacity(k + 1),
        }
    }
    #[inline]
    fn worst(&self) -> f64 {
        if self.items.len() < self.k {
            f64::INFINITY
        } else {
            self.items[self.items.len() - 1].0
        }
    }
    #[inline]
    fn offer(&mut self, dd: f64, id: u32) {
        if self.items.len() == self.k {
            let w = self.items[self.k - 1];
            if dd > w.0 || (dd == w.0 && id >= w.1) {
                return;
            }
        }
        let pos = self
            .items
            .partition_point(|&(d, i)| d < dd || (d == dd && i < id));
        self.items.insert(pos, (dd, id));
        self.items.truncate(self.k);
    }
    fn into_sorted(self) -> Vec<(usize, f64)> {
        self.items
            .into_iter()
            .map(|(d, i)| (i as usize, d.sqrt()))
            .collect()
    }
}

fn bbox<const D: usize>(items: &[([f64; D], u32)]) -> ([f64; D], [f64; D]) {
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    for (p, _) in items {
        for k in 0..D {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

fn build_node<const D: usize>(items: &mut [([f64; D], u32)], start: usize, nodes: &mut Vec<Node<D>>) -> u32 {
    let (lo, hi) = bbox(items);
    let me = nodes.len() as u32;
    nodes.push(Node {
        lo,
        hi,
        start: start as u32,
        end: (start + items.len()) as u32,
        left: 0,
        right: 0,
    });
    if items.len() <= LEAF {
        return me;
    }
    let mut axis = 0;
    for k in 1..D {
        if hi[k] - lo[k] > hi[axis] - lo[axis] {
            axis = k;
        }
    }
    if hi[axis] - lo[axis] == 0.0 {
        // All points identical: one big leaf is correct and cheap.
        return me;
    }
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let (l, r) = items.split_at_mut(mid);
    let left = build_node(l, start, nodes);
    let right = build_node(r, start + mid, nodes);
    nodes[me as usize].left = left;
    nodes[me as usize].right = right;
    me
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                [
                    rng.random::<f64>() * 10.0,
                    rng.random::<f64>() * 10.0,
                    rng.random::<f64>() * 3.0,
                ]
            })
            .collect()
    }

    fn brute_within(pts: &[[f64; 3]], q: &[f64; 3], r: f64) -> Vec<usize> {
        (0..pts.len()).filter(|&i| d2(&pts[i], q) <= r * r).collect()
    }

    #[test]
    fn radius_search_and_count_match_brute_force() {
        let pts = random(5000, 1);
        let t = KdTree::build(&pts);
        for (qi, r) in [(0usize, 0.3), (17, 1.0), (999, 2.5), (4000, 0.0), (123, 20.0)] {
            let q = pts[qi];
            let mut got = t.within(&q, r);
            got.sort();
            let want = brute_within(&pts, &q, r);
            assert_eq!(got, want);
            assert_eq!(t.count_within(&q, r), want.len());
        }
        let counts = t.count_within_each(0.5, pts.len());
        for i in (0..pts.len()).step_by(97) {
            assert_eq!(counts[i] as usize, brute_within(&pts, &pts[i], 0.5).len());
        }
    }

    #[test]
    fn knn_matches_brute_force() {
        let pts = random(3000, 2);
        let t = KdTree::build(&pts);
        let q = [5.0, 5.0, 1.5];
        let got = t.knn(&q, 10);
        let mut all: Vec<(usize, f64)> = (0..pts.len()).map(|i| (i, d2(&pts[i], &q).sqrt())).collect();
        all.sort_by(|a, b| a.1.total_cmp(&b.1));
        assert_eq!(
            got.iter().map(|x| x.0).collect::<Vec<_>>(),
            all[..10].iter().map(|x| x.0).collect::<Vec<_>>()
        );
        assert_eq!(t.nearest(&pts[42]).unwrap(), (42, 0.0));
        assert_eq!(t.knn(&q, 5000).len(), 3000);
    }

    #[test]
    fn identical_and_collinear_points() {
        let mut pts = vec![[1.0, 1.0, 1.0]; 1000];
        pts.extend((0..1000).map(|i| [i as f64 * 0.01, 0.0, 0.0]));
        let t = KdTree::build(&pts);
        assert_eq!(t.count_within(&[1.0, 1.0, 1.0], 0.0), 1000);
        assert_eq!(t.count_within(&[0.0, 0.0, 0.0], 0.0995), 10);
        assert_eq!(t.knn(&[1.0, 1.0, 1.0], 3).len(), 3);
    }

    #[test]
    fn empty_and_non_finite() {
        let t = KdTree::<3>::build(&[]);
        assert!(t.is_empty());
        assert_eq!(t.count_within(&[0.0; 3], 1.0), 0);
        assert!(t.knn(&[0.0; 3], 3).is_empty());
        let t = KdTree::build(&[[0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0], [0.5, 0.0, 0.0]]);
        assert_eq!(t.len(), 2);
        let mut w = t.within(&[0.0; 3], 1.0);
        w.sort();
        assert_eq!(w, vec![0, 2]);
        let counts = t.count_within_each(1.0, 3);
        assert_eq!(counts, vec![2, 0, 2]);
    }

    #[test]
    fn two_dimensional() {
        let pts: Vec<[f64; 2]> = (0..100).map(|i| [(i % 10) as f64, (i / 10) as f64]).collect();
        let t = KdTree::build(&pts);
        assert_eq!(t.count_within(&[5.0, 5.0], 1.0), 5);
        assert_eq!(t.nearest(&[9.2, 9.1]).unwrap().0, 99);
    }
}
