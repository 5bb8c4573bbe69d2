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
        let n = max(max(a, b), 0.0);
        near += n * n;
        let f = max(a.abs(), b.abs());
        far += f * f;
    }
    (near, far)
}

/// The larger of two finite values (one instruction, where `f64::max` must also handle NaN;
/// the tree holds no NaN).
#[inline(always)]
fn max(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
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

/// The longest side of a box.
#[inline]
fn extent<const D: usize>(lo: &[f64; D], hi: &[f64; D]) -> f64 {
    let mut e = 0.0;
    for k in 0..D {
        e = max(e, hi[k] - lo[k]);
    }
    e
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
    /// A dual-tree count (after Gray & Moore 2001): the query tree is walked down together with
    /// a list of candidate nodes, and a candidate wholly within `r` of every point of a query
    /// node is counted once for all of them, one wholly beyond is dropped, for the whole
    /// subtree. At a query group (a node of few points), the points of the candidate leaves
    /// still straddling are sorted one by one against the group's box, and each query point
    /// tests only those left undecided (10 M orchard points at r = 0.2 m: 11.1 s where walking
    /// the tree from each leaf took 20.8 s). The points are copied once, 8·D bytes each, while
    /// counting.
    pub fn count_within_each(&self, r: f64, n_original: usize) -> Vec<u32> {
        let mut out = vec![0u32; n_original];
        if self.nodes.is_empty() || r.is_nan() || r < 0.0 {
            return out;
        }
        let mut in_tree_order = vec![0u32; self.pts.len()];
        let mut shell = Shell::default();
        // The points once more, one coordinate per array, so that sorting a leaf's points
        // against a box vectorises.
        let axes: [Vec<f64>; D] = std::array::from_fn(|k| self.pts.iter().map(|p| p[k]).collect());
        self.count_node(&axes, 0, vec![0], 0, r * r, &mut in_tree_order, 0, &mut shell);
        for (&i, &c) in self.ids.iter().zip(&in_tree_order) {
            out[i as usize] = c;
        }
        out
    }

    /// Counts for the points of query node `qi`, whose points all have `full_above` neighbours
    /// settled by its ancestors and the rest among `candidates`. `out` covers the node's points.
    #[allow(clippy::too_many_arguments)]
    fn count_node(
        &self,
        axes: &[Vec<f64>; D],
        qi: u32,
        candidates: Vec<u32>,
        full_above: u32,
        r2: f64,
        out: &mut [u32],
        depth: u32,
        shell: &mut Shell<D>,
    ) {
        // Above this depth the two halves of a query node are counted in parallel.
        const PARALLEL_DEPTH: u32 = 10;
        // Query nodes of at most this many points share one shell: a larger group shares the
        // sorting of the straddling leaves among more points but thickens the shell (measured
        // on 10 M orchard points, r = 0.2 m: 24 → 11.4 s, 48 → 11.1 s, 96 → 12.4 s).
        const QUERY_GROUP: u32 = 2 * LEAF as u32;
        let q = &self.nodes[qi as usize];
        let is_leaf = q.left == 0 || q.end - q.start <= QUERY_GROUP;
        let q_extent = extent(&q.lo, &q.hi);
        let mut full = full_above;
        let mut keep = Vec::with_capacity(candidates.len() * 2);
        let mut work = candidates;
        while let Some(ci) = work.pop() {
            let c = &self.nodes[ci as usize];
            let (near, far) = box_box_d2(&q.lo, &q.hi, &c.lo, &c.hi);
            if near > r2 {
                continue;
            }
            if far <= r2 {
                full += c.end - c.start;
            } else if c.left != 0 && (is_leaf || extent(&c.lo, &c.hi) > q_extent) {
                work.push(c.left);
                work.push(c.right);
            } else {
                keep.push(ci);
            }
        }
        if is_leaf {
            shell.clear();
            for &ci in &keep {
                let c = &self.nodes[ci as usize];
                full += shell.sort_leaf(axes, c.start as usize..c.end as usize, &q.lo, &q.hi, r2);
            }
            let pts = &self.pts[q.start as usize..q.end as usize];
            for (o, p) in out.iter_mut().zip(pts) {
                *o = full + shell.count_within(p, r2);
            }
            return;
        }
        let (left, right) = (q.left, q.right);
        let split = (self.nodes[left as usize].end - q.start) as usize;
        let (out_left, out_right) = out.split_at_mut(split);
        if depth < PARALLEL_DEPTH {
            let keep_right = keep.clone();
            rayon::join(
                || {
                    self.count_node(
                        axes,
                        left,
                        keep,
                        full,
                        r2,
                        out_left,
                        depth + 1,
                        &mut Shell::default(),
                    )
                },
                || {
                    self.count_node(
                        axes,
                        right,
                        keep_right,
                        full,
                        r2,
                        out_right,
                        depth + 1,
                        &mut Shell::default(),
                    )
                },
            );
        } else {
            self.count_node(axes, left, keep.clone(), full, r2, out_left, depth + 1, shell);
            self.count_node(axes, right, keep, full, r2, out_right, depth + 1, shell);
        }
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

/// Points still to be tested against each point of a query group, one coordinate per array so
/// that the test vectorises.
struct Shell<const D: usize> {
    axes: [Vec<f64>; D],
    len: usize,
}

impl<const D: usize> Default for Shell<D> {
    fn default() -> Self {
        Shell {
            axes: std::array::from_fn(|_| Vec::new()),
            len: 0,
        }
    }
}

impl<const D: usize> Shell<D> {
    fn clear(&mut self) {
        self.len = 0;
    }

    /// Sorts the points of a leaf against the query box `lo..hi`: those within `r` of all of it
    /// are counted, those within `r` of part of it kept. Branch-free: which way a point goes is
    /// as good as random, and mispredicted branches were most of the cost.
    #[inline]
    fn sort_leaf(
        &mut self,
        from: &[Vec<f64>; D],
        range: std::ops::Range<usize>,
        lo: &[f64; D],
        hi: &[f64; D],
        r2: f64,
    ) -> u32 {
        const CHUNK: usize = 32;
        let need = self.len + range.len();
        if self.axes[0].len() < need {
            for axis in &mut self.axes {
                axis.resize(need.next_power_of_two(), 0.0);
            }
        }
        let mut full = 0u32;
        let mut len = self.len;
        let axes = self.axes.each_mut().map(|v| v.as_mut_slice());
        let mut start = range.start;
        while start < range.end {
            let m = CHUNK.min(range.end - start);
            let mut near = [0.0f64; CHUNK];
            let mut far = [0.0f64; CHUNK];
            for k in 0..D {
                let a = &from[k][start..start + m];
                for ((v, n), f) in a.iter().zip(&mut near).zip(&mut far) {
                    let below = lo[k] - v;
                    let above = v - hi[k];
                    let out = max(max(below, above), 0.0);
                    *n += out * out;
                    let reach = max(below.abs(), above.abs());
                    *f += reach * reach;
                }
            }
            for i in 0..m {
                for k in 0..D {
                    axes[k][len] = from[k][start + i];
                }
                full += (far[i] <= r2) as u32;
                len += (near[i] <= r2 && far[i] > r2) as usize;
            }
            start += m;
        }
        self.len = len;
        full
    }

    /// How many of the kept points lie within `sqrt(r2)` of `q` (inclusive).
    fn count_within(&self, q: &[f64; D], r2: f64) -> u32 {
        let n = self.len;
        match self.axes.as_slice() {
            [xs, ys] => count2(&xs[..n], &ys[..n], q[0], q[1], r2),
            [xs, ys, zs] => count3(&xs[..n], &ys[..n], &zs[..n], q[0], q[1], q[2], r2),
            axes => (0..n)
                .filter(|&i| {
                    let dd: f64 = axes.iter().zip(q).map(|(a, c)| (a[i] - c) * (a[i] - c)).sum();
                    dd <= r2
                })
                .count() as u32,
        }
    }
}

fn count2(xs: &[f64], ys: &[f64], qx: f64, qy: f64, r2: f64) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { count2_avx2(xs, ys, qx, qy, r2) };
    }
    count2_plain(xs, ys, qx, qy, r2)
}

fn count3(xs: &[f64], ys: &[f64], zs: &[f64], qx: f64, qy: f64, qz: f64, r2: f64) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { count3_avx2(xs, ys, zs, qx, qy, qz, r2) };
    }
    count3_plain(xs, ys, zs, qx, qy, qz, r2)
}

// The same loops compiled for AVX2 (4 lanes of f64 where the default target has 2), chosen at
// run time so that the binary still runs on any x86-64.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn count2_avx2(xs: &[f64], ys: &[f64], qx: f64, qy: f64, r2: f64) -> u32 {
    count2_plain(xs, ys, qx, qy, r2)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn count3_avx2(xs: &[f64], ys: &[f64], zs: &[f64], qx: f64, qy: f64, qz: f64, r2: f64) -> u32 {
    count3_plain(xs, ys, zs, qx, qy, qz, r2)
}

#[inline(always)]
fn count2_plain(xs: &[f64], ys: &[f64], qx: f64, qy: f64, r2: f64) -> u32 {
    let mut c = 0u64;
    for (&x, &y) in xs.iter().zip(ys) {
        let (dx, dy) = (x - qx, y - qy);
        c += (dx * dx + dy * dy <= r2) as u64;
    }
    c as u32
}

#[inline(always)]
fn count3_plain(xs: &[f64], ys: &[f64], zs: &[f64], qx: f64, qy: f64, qz: f64, r2: f64) -> u32 {
    let mut c = 0u64;
    for ((&x, &y), &z) in xs.iter().zip(ys).zip(zs) {
        let (dx, dy, dz) = (x - qx, y - qy, z - qz);
        c += (dx * dx + dy * dy + dz * dz <= r2) as u64;
    }
    c as u32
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
    fn counts_around_every_point_are_exact() {
        // A dense clump inside a sparse cloud (the walk goes deep and in parallel), a stack of
        // identical points (one oversized leaf) and a lattice whose neighbours lie exactly at r.
        let mut pts = random(20_000, 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for _ in 0..20_000 {
            pts.push([
                5.0 + rng.random::<f64>() * 0.3,
                5.0 + rng.random::<f64>() * 0.3,
                1.0 + rng.random::<f64>() * 0.01,
            ]);
        }
        pts.extend(std::iter::repeat_n([2.0, 2.0, 2.0], 100));
        for i in 0..1000 {
            pts.push([
                0.25 * (i % 10) as f64,
                8.0 + 0.25 * (i / 10 % 10) as f64,
                0.25 * (i / 100) as f64,
            ]);
        }
        let t = KdTree::build(&pts);
        for r in [0.0, 0.05, 0.25, 0.7] {
            let counts = t.count_within_each(r, pts.len());
            for i in (0..pts.len()).step_by(7) {
                assert_eq!(
                    counts[i] as usize,
                    brute_within(&pts, &pts[i], r).len(),
                    "point {i}, r {r}"
                );
            }
        }
        let flat: Vec<[f64; 2]> = pts.iter().map(|p| [p[0], p[1]]).collect();
        let t = KdTree::build(&flat);
        let counts = t.count_within_each(0.25, flat.len());
        for i in (0..flat.len()).step_by(11) {
            let want = flat.iter().filter(|p| d2(p, &flat[i]) <= 0.0625).count();
            assert_eq!(counts[i] as usize, want, "2-D point {i}");
        }
    }

    #[test]
    fn two_dimensional() {
        let pts: Vec<[f64; 2]> = (0..100).map(|i| [(i % 10) as f64, (i / 10) as f64]).collect();
        let t = KdTree::build(&pts);
        assert_eq!(t.count_within(&[5.0, 5.0], 1.0), 5);
        assert_eq!(t.nearest(&[9.2, 9.1]).unwrap().0, 99);
    }
}
