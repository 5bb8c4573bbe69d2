//! Orchard branches: spherical point density and the thick/thin split of the peach-orchard
//! study, voxel occupancy and the volume removed by pruning.
//!
//! Density (CloudCompare's "volume density"): N / (4/3·π·R³) with N the points within R of the
//! point, itself included. Thick branches return more points per volume than thin twigs do (a
//! twig thinner than the point spacing is a sparse line), so points above mean + k·sd of the
//! density are classified thick.
//!
//! Change: both clouds are voxelised on one grid (anchored at a common origin); a voxel occupied
//! before and empty after is removed, the reverse added; volumes are counts × size³. That is the
//! study's occupancy volume (a 1 cm twig fills a 10 cm voxel); the wood volume removed is
//! estimated from the removed points themselves, see [`removed_wood`].

use crate::index::{KdTree, VoxelIndex};
use serde::Serialize;

mod pruned;
pub use pruned::{removed_wood, RemovedWood, WoodVolume, NOISY_M};

/// Point density (points / m³) of every point within `radius_m`.
pub fn point_density(points: &[[f64; 3]], radius_m: f64) -> Vec<f64> {
    let tree = KdTree::build(points);
    let vol = 4.0 / 3.0 * std::f64::consts::PI * radius_m.powi(3);
    tree.count_within_each(radius_m, points.len())
        .into_iter()
        .map(|c| c as f64 / vol)
        .collect()
}

/// Local cross-section width of every point (m): the diameter that the spread of its
/// neighbourhood across the branch (the scatter's two smaller eigenvalues within `radius_m`)
/// implies, see [`diameter_from_spread`]: about the diameter of a branch thinner than the ball
/// (a twig is a line of points whose spread across it is its width), capped by the ball on
/// thick ones (a patch of bark as wide as the ball). NaN with fewer than 5 neighbours.
/// The widths are then smoothed by the median over 2 × `radius_m`: a branch is thick or thin
/// along a stretch, not point by point.
pub fn local_width(points: &[[f64; 3]], radius_m: f64) -> Vec<f64> {
    // Dense clouds are thinned to one point per (r/3)³ cell first (the width of a 3 cm ball
    // does not need 0.1 mm spacing); every point then takes its cell's width.
    if !(radius_m > 0.0 && radius_m.is_finite()) {
        return vec![f64::NAN; points.len()];
    }
    let cell = radius_m / 3.0;
    let v = VoxelIndex::build(points, cell, [0.0; 3]);
    if v.len() * 2 > points.len() {
        return widths(points, radius_m);
    }
    let reps: Vec<[f64; 3]> = v.iter().map(|(_, idx)| points[idx[0] as usize]).collect();
    let w = widths(&reps, radius_m);
    let mut out = vec![f64::NAN; points.len()];
    for ((_, idx), wv) in v.iter().zip(&w) {
        for &i in idx {
            out[i as usize] = *wv;
        }
    }
    out
}

fn widths(points: &[[f64; 3]], radius_m: f64) -> Vec<f64> {
    use rayon::prelude::*;
    let tree = KdTree::build(points);
    // Queries in the tree's order: neighbouring queries read the same leaves (in the input's
    // order they missed the cache, and this took twice as long).
    let order: Vec<usize> = tree.points_in_tree_order().map(|(i, _)| i).collect();
    let in_order = |f: &(dyn Fn(&[f64; 3]) -> f64 + Sync)| -> Vec<f64> {
        let values: Vec<f64> = order.par_iter().map(|&i| f(&points[i])).collect();
        let mut out = vec![f64::NAN; points.len()];
        for (&i, v) in order.iter().zip(values) {
            out[i] = v;
        }
        out
    };
    let raw = in_order(&|p| {
        let nn = tree.within(p, radius_m);
        if nn.len() < 5 {
            return f64::NAN;
        }
        let c = crate::linalg::scatter(points, &nn);
        let w = crate::linalg::eigenvalues3(&c);
        diameter_from_spread(w[1], w[2])
    });
    in_order(&|p| {
        let mut v: Vec<f64> = tree
            .within(p, 2.0 * radius_m)
            .into_iter()
            .map(|i| raw[i])
            .filter(|x| x.is_finite())
            .collect();
        upper_median(&mut v)
    })
}

/// The upper median of finite values (the lower of the two middle ones is not averaged in, so
/// the answer is one of the values); NaN when empty. Reorders `v`.
fn upper_median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let k = v.len() / 2;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// A branch's diameter from the spread of its points across it: λ₂ (the larger variance across
/// the axis) and λ₃ (the smaller). Seen from one side, the hits lie uniformly across the
/// silhouette, so λ₂ = r²/3 and λ₃ ≈ 0.05 r² (the arc's depth): d = 2√3·√λ₂. Seen all round,
/// λ₂ = λ₃ = r²/2: d = 2√2·√λ₂. The factor slides between the two with λ₃/λ₂.
fn diameter_from_spread(l2: f64, l3: f64) -> f64 {
    if !(l2 > 0.0) {
        return 0.0;
    }
    let rho = ((l3.max(0.0) / l2 - 0.15) / 0.85).clamp(0.0, 1.0);
    let k = 2.0 * 3f64.sqrt() * (1.0 - rho) + 2.0 * 2f64.sqrt() * rho;
    k * l2.sqrt()
}

/// The cloud's range noise (m, one sd) as the thickness of its flat patches: the smallest
/// spread of neighbourhoods of radius `radius_m` that are discs rather than lines (the middle
/// spread at least a quarter of the largest), the median over up to `samples` points taken
/// evenly through the cloud. `None` with no flat patch. Measured on simulated orchards: TLS
/// (2 mm range noise) 1.2 mm, backpack MLS (1.5 cm range noise, many view directions) 6.1 mm.
pub fn surface_noise(points: &[[f64; 3]], radius_m: f64, samples: usize) -> Option<f64> {
    use rayon::prelude::*;
    if points.is_empty() || !(radius_m > 0.0) || samples == 0 {
        return None;
    }
    let tree = KdTree::build(points);
    let step = points.len().div_ceil(samples).max(1);
    let mut thickness: Vec<f64> = (0..points.len())
        .into_par_iter()
        .step_by(step)
        .filter_map(|i| {
            let nn = tree.within(&points[i], radius_m);
            if nn.len() < 20 {
                return None;
            }
            let w = crate::linalg::eigenvalues3(&crate::linalg::scatter(points, &nn));
            (w[1] >= 0.25 * w[0]).then(|| w[2].max(0.0).sqrt())
        })
        .collect();
    if thickness.is_empty() {
        return None;
    }
    Some(upper_median(&mut thickness))
}

/// Thick (true) where the density exceeds mean + k·sd of the densities.
pub fn thick_by_density(density: &[f64], k: f64) -> (Vec<bool>, f64) {
    let n = density.len().max(1) as f64;
    let mean = density.iter().sum::<f64>() / n;
    let sd = (density.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
    let cut = mean + k * sd;
    (density.iter().map(|&d| d > cut).collect(), cut)
}

/// A histogram of values: `bins` equal bins from 0 to the maximum; (bin lower edges, counts).
pub fn histogram(v: &[f64], bins: usize) -> (Vec<f64>, Vec<usize>) {
    let max = v.iter().copied().filter(|x| x.is_finite()).fold(0.0, f64::max);
    let w = if max > 0.0 { max / bins as f64 } else { 1.0 };
    let mut c = vec![0usize; bins.max(1)];
    for &x in v.iter().filter(|x| x.is_finite()) {
        c[((x / w) as usize).min(bins.max(1) - 1)] += 1;
    }
    ((0..bins.max(1)).map(|i| i as f64 * w).collect(), c)
}

/// The histogram as an SVG bar chart with the threshold marked.
pub fn histogram_svg(edges: &[f64], counts: &[usize], cut: f64, xlabel: &str) -> String {
    use std::fmt::Write;
    let max = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let top = edges.last().copied().unwrap_or(1.0) + edges.get(1).copied().unwrap_or(1.0);
    let mut s = String::from(
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="620" height="400" viewBox="0 0 620 400" font-family="sans-serif" font-size="12">
<rect width="620" height="400" fill="white"/>
"##,
    );
    let bw = 540.0 / counts.len().max(1) as f64;
    for (i, &c) in counts.iter().enumerate() {
        let h = 320.0 * c as f64 / max;
        let _ = writeln!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{h:.1}" fill="#1f77b4"/>"##,
            50.0 + i as f64 * bw,
            350.0 - h,
            (bw - 0.5).max(0.5)
        );
    }
    let xc = 50.0 + 540.0 * (cut / top).clamp(0.0, 1.0);
    let _ = writeln!(
        s,
        r##"<line x1="{xc:.1}" y1="25" x2="{xc:.1}" y2="350" stroke="#d62728" stroke-width="2"/>
<text x="{xc:.1}" y="20" text-anchor="middle" fill="#d62728">threshold {cut:.0}</text>
<text x="320" y="385" text-anchor="middle">{xlabel} (0 – {top:.0})</text>
<text x="14" y="190" transform="rotate(-90 14 190)" text-anchor="middle">points</text>
</svg>"##
    );
    s
}

/// Occupied voxels and their volume.
#[derive(Clone, Debug, Serialize)]
pub struct Occupancy {
    pub size_m: f64,
    pub voxels: usize,
    pub volume_m3: f64,
}

pub fn occupancy(points: &[[f64; 3]], size_m: f64, origin: [f64; 3]) -> Occupancy {
    let v = VoxelIndex::build(points, size_m, origin);
    Occupancy {
        size_m,
        voxels: v.len(),
        volume_m3: v.len() as f64 * size_m.powi(3),
    }
}

/// Before/after voxel change.
#[derive(Clone, Debug, Serialize)]
pub struct Change {
    pub size_m: f64,
    pub kept: usize,
    pub removed: usize,
    pub added: usize,
    pub removed_m3: f64,
    pub added_m3: f64,
    pub before_m3: f64,
    pub after_m3: f64,
}

/// An axis-aligned box (a block or a tree) to report change in.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Block {
    pub id: String,
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// Voxel change between two clouds on one grid; optionally per block (voxel centres inside).
pub fn change(
    before: &[[f64; 3]],
    after: &[[f64; 3]],
    size_m: f64,
    blocks: &[Block],
) -> (Change, Vec<(String, Change)>) {
    // One grid for both: anchored at the lower corner of everything.
    let mut o = [f64::INFINITY; 3];
    for p in before.iter().chain(after) {
        for k in 0..3 {
            if p[k].is_finite() {
                o[k] = o[k].min(p[k]);
            }
        }
    }
    if !o.iter().all(|v| v.is_finite()) {
        o = [0.0; 3];
    }
    // On the lattice of multiples of the size, so the grid does not depend on the data.
    for v in o.iter_mut() {
        *v = (*v / size_m).floor() * size_m;
    }
    let vb = VoxelIndex::build(before, size_m, o);
    let va = VoxelIndex::build(after, size_m, o);
    let tally = |inside: &dyn Fn(&[f64; 3]) -> bool| {
        let (mut kept, mut removed, mut added, mut nb, mut na) = (0, 0, 0, 0, 0);
        for (k, _) in vb.iter() {
            if !inside(&vb.center(k)) {
                continue;
            }
            nb += 1;
            if va.contains(k) {
                kept += 1;
            } else {
                removed += 1;
            }
        }
        for (k, _) in va.iter() {
            if !inside(&va.center(k)) {
                continue;
            }
            na += 1;
            if !vb.contains(k) {
                added += 1;
            }
        }
        let v = size_m.powi(3);
        Change {
            size_m,
            kept,
            removed,
            added,
            removed_m3: removed as f64 * v,
            added_m3: added as f64 * v,
            before_m3: nb as f64 * v,
            after_m3: na as f64 * v,
        }
    };
    let all = tally(&|_| true);
    let per = blocks
        .iter()
        .map(|b| {
            let inside = |c: &[f64; 3]| (0..3).all(|k| c[k] >= b.min[k] && c[k] <= b.max[k]);
            (b.id.clone(), tally(&inside))
        })
        .collect();
    (all, per)
}

/// Least-squares line y = a + b·x with R² and RMSE.
#[derive(Clone, Debug, Serialize)]
pub struct LinearFit {
    pub n: usize,
    pub slope: f64,
    pub intercept: f64,
    pub r2: f64,
    pub rmse: f64,
}

pub fn linear_fit(x: &[f64], y: &[f64]) -> Option<LinearFit> {
    let n = x.len();
    if n < 2 || y.len() != n {
        return None;
    }
    let nf = n as f64;
    let (mx, my) = (x.iter().sum::<f64>() / nf, y.iter().sum::<f64>() / nf);
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let syy: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
    if !(sxx > 0.0) {
        return None;
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let ss_res: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (b - intercept - slope * a).powi(2))
        .sum();
    Some(LinearFit {
        n,
        slope,
        intercept,
        r2: if syy > 0.0 { 1.0 - ss_res / syy } else { 1.0 },
        rmse: (ss_res / nf).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn surface_noise_is_the_thickness_of_flat_patches() {
        let mut rng = crate::rng::Stream::new(7);
        // Box–Muller normals.
        let mut normal = move || {
            let (u, v) = (rng.uniform().max(1e-300), rng.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let mut plane = |sd: f64| -> Vec<[f64; 3]> {
            (0..40_000)
                .map(|i| [(i % 200) as f64 * 0.01, (i / 200) as f64 * 0.01, sd * normal()])
                .collect()
        };
        let clean = surface_noise(&plane(0.0), 0.1, 2000).unwrap();
        let noisy = surface_noise(&plane(0.01), 0.1, 2000).unwrap();
        assert!(clean < 1e-6, "{clean}");
        assert!((noisy - 0.01).abs() < 0.0015, "{noisy}");
        // A line (a wire) has no flat patch; nothing at all has no noise.
        let line: Vec<[f64; 3]> = (0..1000).map(|i| [i as f64 * 0.005, 0.0, 0.0]).collect();
        assert_eq!(surface_noise(&line, 0.1, 100), None);
        assert_eq!(surface_noise(&[], 0.1, 100), None);
    }

    #[test]
    fn diameter_from_the_spread_of_one_sided_and_all_round_hits() {
        let r: f64 = 0.02;
        // Parallel rays from -y, evenly across the silhouette: the near half of the circle.
        let one: Vec<[f64; 2]> = (0..200)
            .map(|k| {
                let x = -r + (k as f64 + 0.5) / 200.0 * 2.0 * r;
                [x, -(r * r - x * x).sqrt()]
            })
            .collect();
        // Rays from every side: the whole circle, evenly in angle.
        let all: Vec<[f64; 2]> = (0..200)
            .map(|k| {
                let a = k as f64 / 200.0 * std::f64::consts::TAU;
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        for (pts, what) in [(one, "one side"), (all, "all round")] {
            let n = pts.len() as f64;
            let m = pts
                .iter()
                .fold([0.0; 2], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
            let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
            for p in &pts {
                let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
                sxx += dx * dx / n;
                syy += dy * dy / n;
                sxy += dx * dy / n;
            }
            let tr = sxx + syy;
            let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
            let d = diameter_from_spread(0.5 * (tr + disc), 0.5 * (tr - disc));
            assert!((d - 2.0 * r).abs() < 0.05 * 2.0 * r, "{what}: {d}");
        }
        assert_eq!(diameter_from_spread(0.0, 0.0), 0.0);
        assert_eq!(diameter_from_spread(f64::NAN, 0.0), 0.0);
    }

    #[test]
    fn density_of_a_grid_and_the_thick_split() {
        // A 1 cm lattice: ~4/3·π·(2 cm)³ / 1 cm³ ≈ 33 points within 2 cm.
        let mut p = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                for k in 0..30 {
                    p.push([i as f64 * 0.01, j as f64 * 0.01, k as f64 * 0.01]);
                }
            }
        }
        let d = point_density(&p, 0.02);
        let centre = d[15 * 900 + 15 * 30 + 15];
        // 33 lattice points lie within 2 cm, 6 of them exactly at 2 cm (in or out by rounding).
        let n = centre * (4.0 / 3.0 * std::f64::consts::PI * 8e-6);
        assert!((26.5..=33.5).contains(&n), "{n}");
        let (thick, cut) = thick_by_density(&[1.0, 1.0, 1.0, 1.0, 10.0], 1.0);
        assert_eq!(thick, vec![false, false, false, false, true]);
        assert!(cut > 1.0 && cut < 10.0);
        let (e, c) = histogram(&[0.0, 1.0, 2.0, 3.0, 4.0], 4);
        assert_eq!(c.iter().sum::<usize>(), 5);
        assert_eq!(e[1], 1.0);
        assert!(histogram_svg(&e, &c, 2.5, "density").contains("threshold"));
    }

    #[test]
    fn change_counts_voxels_and_regression() {
        let before: Vec<[f64; 3]> = (0..100).map(|i| [i as f64 * 0.1 + 0.05, 0.05, 0.05]).collect();
        let after: Vec<[f64; 3]> = before[..60].to_vec();
        let blocks = vec![Block {
            id: "a".into(),
            min: [0.0, -1.0, -1.0],
            max: [5.0, 1.0, 1.0],
        }];
        let (c, per) = change(&before, &after, 0.1, &blocks);
        assert_eq!((c.kept, c.removed, c.added), (60, 40, 0));
        assert!((c.removed_m3 - 40.0 * 1e-3).abs() < 1e-12);
        assert_eq!(per[0].1.removed, 0);
        let f = linear_fit(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]).unwrap();
        assert!((f.slope - 2.0).abs() < 1e-12 && f.intercept.abs() < 1e-12 && (f.r2 - 1.0).abs() < 1e-12);
        assert!(linear_fit(&[1.0, 1.0], &[1.0, 2.0]).is_none());
        assert_eq!(occupancy(&before, 0.1, [0.0; 3]).voxels, 100);
    }
}
