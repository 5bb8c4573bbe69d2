//! One-to-one matching that minimises the total distance (Kuhn–Munkres, the Hungarian method,
//! in the O(n³) shortest-augmenting-path form), run separately on each group of trees linked by
//! candidate pairs closer than the limit, so large plots stay fast.

use crate::index::KdTree;

/// Pairs (a, b, distance) of points of `a` and `b` closer than `max_dist`, one-to-one, with the
/// smallest total distance.
pub fn match_points(a: &[[f64; 2]], b: &[[f64; 2]], max_dist: f64) -> Vec<(usize, usize, f64)> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let tb = KdTree::build(b);
    let mut edges: Vec<Vec<(usize, f64)>> = vec![Vec::new(); a.len()];
    for (i, p) in a.iter().enumerate() {
        tb.for_each_within(p, max_dist, |j, d2| edges[i].push((j, d2.sqrt())));
    }
    // Groups: union-find over a ∪ b.
    let na = a.len();
    let mut parent: Vec<usize> = (0..na + b.len()).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for (i, es) in edges.iter().enumerate() {
        for &(j, _) in es {
            let (x, y) = (find(&mut parent, i), find(&mut parent, na + j));
            if x != y {
                parent[x] = y;
            }
        }
    }
    let mut groups: std::collections::BTreeMap<usize, (Vec<usize>, Vec<usize>)> = Default::default();
    for i in 0..na {
        if !edges[i].is_empty() {
            let r = find(&mut parent, i);
            groups.entry(r).or_default().0.push(i);
        }
    }
    for j in 0..b.len() {
        let r = find(&mut parent, na + j);
        if let Some(g) = groups.get_mut(&r) {
            g.1.push(j);
        }
    }
    let mut out = Vec::new();
    for (_, (ga, gb)) in groups {
        // Cost matrix rows = ga, cols = gb; forbidden pairs cost a large constant.
        let big = 1e6;
        let (n, m) = (ga.len(), gb.len());
        let size = n.max(m);
        let mut cost = vec![vec![big; size]; size];
        for (r, &i) in ga.iter().enumerate() {
            for &(j, d) in &edges[i] {
                if let Some(c) = gb.iter().position(|&x| x == j) {
                    cost[r][c] = d;
                }
            }
        }
        for (r, c) in hungarian(&cost).into_iter().enumerate() {
            if r < n && c < m && cost[r][c] < big {
                out.push((ga[r], gb[c], cost[r][c]));
            }
        }
    }
    out.sort_by_key(|x| x.0);
    out
}

/// Assignment of rows to columns of a square cost matrix minimising the sum.
pub fn hungarian(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    let inf = f64::INFINITY;
    let (mut u, mut v) = (vec![0.0; n + 1], vec![0.0; n + 1]);
    let mut p = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = inf;
            let mut j1 = 0;
            for j in 1..=n {
                if !used[j] {
                    let cur = cost[i0 - 1][j - 1] - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut assign = vec![0usize; n];
    for j in 1..=n {
        if p[j] > 0 {
            assign[p[j] - 1] = j - 1;
        }
    }
    assign
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optimal_not_greedy() {
        // Greedy would pair a0–b0 (0.4) and leave a1 unmatched; optimal pairs a0–b1, a1–b0.
        let a = [[0.0, 0.0], [0.8, 0.0]];
        let b = [[0.4, 0.0], [-0.5, 0.0]];
        let m = match_points(&a, &b, 0.6);
        assert_eq!(m.len(), 2);
        assert_eq!((m[0].0, m[0].1), (0, 1));
        assert_eq!((m[1].0, m[1].1), (1, 0));
        assert!(match_points(&a, &[], 1.0).is_empty());
    }

    #[test]
    fn square_assignment() {
        let c = vec![vec![4.0, 1.0, 3.0], vec![2.0, 0.0, 5.0], vec![3.0, 2.0, 2.0]];
        assert_eq!(hungarian(&c), vec![1, 0, 2]);
    }
}
