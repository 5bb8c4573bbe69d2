//! DBSCAN (Ester et al. 1996) over a kd-tree, and single-linkage clustering.
//!
//! Labels are deterministic: clusters are numbered in the order of their first core point in the
//! input, and a border point reachable from two clusters joins the first one that reaches it.

use crate::index::KdTree;

/// DBSCAN settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dbscan {
    /// Neighbourhood radius (m).
    pub eps: f64,
    /// Points (itself included) within `eps` that make a point a core point.
    pub min_pts: usize,
}

/// Cluster label of each point; `None` is noise.
pub fn dbscan<const D: usize>(points: &[[f64; D]], p: &Dbscan) -> Vec<Option<u32>> {
    let tree = KdTree::build(points);
    dbscan_with(points, &tree, p)
}

/// DBSCAN with a prebuilt tree over the same points.
pub fn dbscan_with<const D: usize>(points: &[[f64; D]], tree: &KdTree<D>, p: &Dbscan) -> Vec<Option<u32>> {
    let n = points.len();
    let mut label: Vec<Option<u32>> = vec![None; n];
    let mut visited = vec![false; n];
    let mut next = 0u32;
    let mut stack = Vec::new();
    let mut nb = Vec::new();
    for i in 0..n {
        if visited[i] || !points[i].iter().all(|v| v.is_finite()) {
            continue;
        }
        visited[i] = true;
        nb.clear();
        tree.for_each_within(&points[i], p.eps, |j, _| nb.push(j));
        if nb.len() < p.min_pts {
            continue;
        }
        let c = next;
        next += 1;
        label[i] = Some(c);
        stack.clear();
        stack.extend_from_slice(&nb);
        while let Some(j) = stack.pop() {
            if label[j].is_none() {
                label[j] = Some(c);
            }
            if visited[j] {
                continue;
            }
            visited[j] = true;
            nb.clear();
            tree.for_each_within(&points[j], p.eps, |k, _| nb.push(k));
            if nb.len() >= p.min_pts {
                for &k in &nb {
                    if !visited[k] || label[k].is_none() {
                        stack.push(k);
                    }
                }
            }
        }
    }
    label
}

/// Single linkage: points closer than `dist` (transitively) share a cluster. Every point gets a
/// label; labels are numbered by first appearance.
pub fn single_linkage<const D: usize>(points: &[[f64; D]], dist: f64) -> Vec<u32> {
    let tree = KdTree::build(points);
    let n = points.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut i: u32) -> u32 {
        while p[i as usize] != i {
            p[i as usize] = p[p[i as usize] as usize];
            i = p[i as usize];
        }
        i
    }
    for i in 0..n {
        if !points[i].iter().all(|v| v.is_finite()) {
            continue;
        }
        tree.for_each_within(&points[i], dist, |j, _| {
            if j > i {
                let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j as u32));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        });
    }
    let mut map = std::collections::HashMap::new();
    (0..n)
        .map(|i| {
            let r = find(&mut parent, i as u32);
            let k = map.len() as u32;
            *map.entry(r).or_insert(k)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_blobs_and_noise() {
        let mut pts = Vec::new();
        for i in 0..50 {
            let a = i as f64 * 0.3;
            pts.push([a.cos() * 0.1, a.sin() * 0.1]);
            pts.push([5.0 + a.cos() * 0.1, a.sin() * 0.1]);
        }
        pts.push([2.5, 2.5]);
        let l = dbscan(&pts, &Dbscan { eps: 0.1, min_pts: 4 });
        assert_eq!(l[0], Some(0));
        assert_eq!(l[1], Some(1));
        assert!(l.iter().step_by(2).take(50).all(|&v| v == Some(0)));
        assert_eq!(l[100], None);
        let s = single_linkage(&pts, 0.1);
        assert_eq!(s[0], 0);
        assert_eq!(s[1], 1);
        assert_eq!(s[100], 2);
    }

    #[test]
    fn empty_single_and_identical() {
        assert!(dbscan::<2>(&[], &Dbscan { eps: 1.0, min_pts: 2 }).is_empty());
        assert_eq!(
            dbscan(&[[0.0, 0.0]], &Dbscan { eps: 1.0, min_pts: 2 }),
            vec![None]
        );
        assert_eq!(
            dbscan(&[[0.0, 0.0]], &Dbscan { eps: 1.0, min_pts: 1 }),
            vec![Some(0)]
        );
        let same = vec![[1.0, 1.0, 1.0]; 100];
        assert!(dbscan(&same, &Dbscan { eps: 0.0, min_pts: 5 })
            .iter()
            .all(|&v| v == Some(0)));
    }
}
