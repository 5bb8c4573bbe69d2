//! Kneedle (Satopää et al. 2011, "Finding a 'kneedle' in a haystack"): the knee of a curve is
//! where it departs most from the straight line joining its ends, after both axes are scaled to
//! [0, 1]. Applied to the sorted k-distance curve it gives DBSCAN's ε (the robot study's choice).

use crate::index::KdTree;

/// Index of the knee of an increasing, convex curve `y` (x = 0, 1, 2, ...). `None` for fewer
/// than 3 points or a flat curve.
pub fn kneedle(y: &[f64]) -> Option<usize> {
    let n = y.len();
    if n < 3 {
        return None;
    }
    let (y0, y1) = (y[0], y[n - 1]);
    if !(y1 > y0) {
        return None;
    }
    let mut best = (0usize, f64::MIN);
    for (i, &v) in y.iter().enumerate() {
        let xn = i as f64 / (n - 1) as f64;
        let yn = (v - y0) / (y1 - y0);
        // For a convex increasing curve the knee maximises x - y.
        let d = xn - yn;
        if d > best.1 {
            best = (i, d);
        }
    }
    (best.1 > 0.0).then_some(best.0)
}

/// ε for DBSCAN: the knee of the sorted distances to each point's k-th neighbour (k = min_pts),
/// computed on at most `sample` points (evenly strided) for speed.
pub fn k_distance_knee<const D: usize>(points: &[[f64; D]], k: usize, sample: usize) -> Option<f64> {
    if points.len() <= k + 2 {
        return None;
    }
    let tree = KdTree::build(points);
    let step = (points.len() / sample.max(1)).max(1);
    let mut d: Vec<f64> = points
        .iter()
        .step_by(step)
        .filter_map(|p| tree.knn(p, k + 1).last().map(|x| x.1))
        .collect();
    d.sort_by(f64::total_cmp);
    kneedle(&d).map(|i| d[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knee_of_a_hockey_stick() {
        let y: Vec<f64> = (0..100)
            .map(|i| {
                if i < 80 {
                    0.01 * i as f64
                } else {
                    0.8 + (i - 80) as f64 * 0.5
                }
            })
            .collect();
        let k = kneedle(&y).unwrap();
        assert!((78..=82).contains(&k), "{k}");
        assert_eq!(kneedle(&[1.0, 1.0, 1.0]), None);
    }

    #[test]
    fn eps_separates_dense_clusters_from_noise() {
        let mut pts = Vec::new();
        for c in 0..5 {
            for i in 0..200 {
                let a = i as f64 * 0.0314;
                pts.push([c as f64 * 10.0 + 0.2 * a.cos(), 0.2 * a.sin()]);
            }
        }
        for i in 0..100 {
            pts.push([(i * 37 % 50) as f64, 5.0 + (i * 11 % 13) as f64]);
        }
        let eps = k_distance_knee(&pts, 4, 10_000).unwrap();
        assert!(eps > 0.005 && eps < 1.0, "{eps}");
    }
}
