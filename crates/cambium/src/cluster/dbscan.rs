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
        // A point is labelled when it is first reached and queued at most once: queueing it
        // from every core neighbour held up to n·k entries (a dense TLS cloud's 2–8 m band,
        // thousands of neighbours a point, took 24 GiB).
        claim(&nb, &mut label, &visited, &mut stack, c);
        while let Some(j) = stack.pop() {
            visited[j] = true;
            nb.clear();
            tree.for_each_within(&points[j], p.eps, |k, _| nb.push(k));
            if nb.len() >= p.min_pts {
                claim(&nb, &mut label, &visited, &mut stack, c);
            }
        }
    }
    label
}

/// Gives cluster `c` the points of `nb` that have none yet, queueing those not yet expanded.
fn claim(nb: &[usize], label: &mut [Option<u32>], visited: &[bool], stack: &mut Vec<usize>, c: u32) {
    for &k in nb {
        if label[k].is_none() {
            label[k] = Some(c);
            if !visited[k] {
                stack.push(k);
            }
        }
    }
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

    /// DBSCAN as written in Ester et al. (1996): clusters grown one at a time, in order of
    /// their first core point, each to every point density-reachable from it, by brute force.
    fn reference(pts: &[[f64; 2]], eps: f64, min_pts: usize) -> Vec<Option<u32>> {
        let within = |i: usize| -> Vec<usize> {
            (0..pts.len())
                .filter(|&j| (pts[i][0] - pts[j][0]).hypot(pts[i][1] - pts[j][1]) <= eps)
                .collect()
        };
        let mut label = vec![None; pts.len()];
        let mut next = 0;
        for i in 0..pts.len() {
            if label[i].is_some() || within(i).len() < min_pts {
                continue;
            }
            let mut queue = vec![i];
            label[i] = Some(next);
            while let Some(j) = queue.pop() {
                let nb = within(j);
                if nb.len() < min_pts {
                    continue;
                }
                for k in nb {
                    if label[k].is_none() {
                        label[k] = Some(next);
                        queue.push(k);
                    }
                }
            }
            next += 1;
        }
        label
    }

    #[test]
    fn matches_the_definition_on_clustered_and_dense_points() {
        let mut rng = crate::rng::Stream::new(5);
        let mut pts = Vec::new();
        // Blobs of mixed density, touching chains between some, and scattered noise.
        for b in 0..12 {
            let (cx, cy) = ((b % 4) as f64 * 1.5, (b / 4) as f64 * 1.5);
            let n = 20 + 40 * (b % 3);
            for _ in 0..n {
                pts.push([cx + 0.3 * rng.normal(), cy + 0.3 * rng.normal()]);
            }
        }
        for _ in 0..200 {
            pts.push([7.0 * rng.uniform() - 1.0, 5.0 * rng.uniform() - 1.0]);
        }
        for (eps, min_pts) in [(0.1, 4), (0.2, 5), (0.35, 10), (0.05, 2)] {
            let got = dbscan(&pts, &Dbscan { eps, min_pts });
            let want = reference(&pts, eps, min_pts);
            // The same partition: labels may be numbered alike, and here are.
            assert_eq!(got, want, "eps {eps} min_pts {min_pts}");
        }
        // A blob where every point reaches every other: one cluster, each point queued once.
        let dense: Vec<[f64; 2]> = (0..20_000)
            .map(|_| [0.01 * rng.uniform(), 0.01 * rng.uniform()])
            .collect();
        let l = dbscan(&dense, &Dbscan { eps: 0.3, min_pts: 3 });
        assert!(l.iter().all(|&v| v == Some(0)));
    }
}
