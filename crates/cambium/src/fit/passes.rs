//! One radius, a centre per pass: the circle of a stem seen on several passes of a mobile scanner
//! (or in several registered scans) whose poses disagree by a few centimetres.
//!
//! SLAM drift places each pass's arc of the same stem a little apart; one circle through the union
//! of the arcs is then fitted to a smeared ring and errs by up to the drift (centimetres, on
//! diameters measured to millimetres). Here the passes share the radius but each has its own
//! centre c + δₖ, with a Gaussian prior δₖ ~ N(0, σ_d²) so that a pass that sees only a short arc
//! cannot drag the radius: minimise Σᵢ (|pᵢ − c − δ_{k(i)}| − r)² / σₙ² + Σₖ |δₖ|² / σ_d² by
//! Levenberg–Marquardt from the single circle.

use crate::fit::FitError;
use crate::linalg::solve_dense;

/// Splits points into passes by their acquisition times: a pass ends where the time jumps by more
/// than `gap` seconds (the stem was out of sight). Passes with fewer than `min_points` points join
/// the pass nearest in time. Returns a pass index per point and the number of passes.
pub fn passes_by_time(times: &[f64], gap: f64, min_points: usize) -> (Vec<usize>, usize) {
    let n = times.len();
    if n == 0 || times.iter().any(|t| !t.is_finite()) {
        return (vec![0; n], usize::from(n > 0));
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| times[a].total_cmp(&times[b]));
    // Runs of the sorted times: [start, end) in `order`.
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    for k in 1..=n {
        if k == n || times[order[k]] - times[order[k - 1]] > gap {
            runs.push((start, k));
            start = k;
        }
    }
    // Merge small runs into the neighbour closer in time, smallest first.
    loop {
        if runs.len() < 2 {
            break;
        }
        let Some((k, _)) = runs
            .iter()
            .enumerate()
            .filter(|(_, r)| r.1 - r.0 < min_points)
            .min_by_key(|(_, r)| r.1 - r.0)
        else {
            break;
        };
        let t = |i: usize| times[order[i]];
        let left = (k > 0).then(|| t(runs[k].0) - t(runs[k - 1].1 - 1));
        let right = (k + 1 < runs.len()).then(|| t(runs[k + 1].0) - t(runs[k].1 - 1));
        let into = match (left, right) {
            (Some(l), Some(r)) if r < l => k + 1,
            (Some(_), _) => k - 1,
            _ => k + 1,
        };
        let (a, b) = (k.min(into), k.max(into));
        runs[a] = (runs[a].0, runs[b].1);
        runs.remove(b);
    }
    let mut pass = vec![0; n];
    for (k, &(s, e)) in runs.iter().enumerate() {
        for &i in &order[s..e] {
            pass[i] = k;
        }
    }
    (pass, runs.len())
}

/// The shared radius and the centre of each pass (`pass[i]` < `n_passes` for every point),
/// started from the circle `start` = (x, y, r). `noise_sd` is the points' scatter about their
/// circle (m), `drift_sd` the spread of the passes' centres expected a priori (m).
pub fn fit_circle_passes(
    p: &[[f64; 2]],
    pass: &[usize],
    n_passes: usize,
    start: (f64, f64, f64),
    noise_sd: f64,
    drift_sd: f64,
) -> Result<(f64, Vec<[f64; 2]>), FitError> {
    if p.len() != pass.len() || pass.iter().any(|&k| k >= n_passes) || n_passes == 0 {
        return Err(FitError::Degenerate("pass labels do not match the points".into()));
    }
    if p.len() < 3 + n_passes {
        return Err(FitError::TooFewPoints {
            got: p.len(),
            need: 3 + n_passes,
        });
    }
    if !(noise_sd > 0.0 && drift_sd > 0.0) {
        return Err(FitError::Degenerate(
            "noise and drift scales must be positive".into(),
        ));
    }
    // Parameters: centre (0, 1), radius (2), then δₖ at 3 + 2k, 4 + 2k. Work about the start.
    let (x0, y0) = (start.0, start.1);
    let q: Vec<[f64; 2]> = p.iter().map(|v| [v[0] - x0, v[1] - y0]).collect();
    let m = 3 + 2 * n_passes;
    let mut th = vec![0.0; m];
    th[2] = start.2;
    let w_prior = (noise_sd / drift_sd).powi(2);
    let cost = |th: &[f64]| -> f64 {
        let mut c = 0.0;
        for (v, &k) in q.iter().zip(pass) {
            let (dx, dy) = (v[0] - th[0] - th[3 + 2 * k], v[1] - th[1] - th[4 + 2 * k]);
            c += ((dx * dx + dy * dy).sqrt() - th[2]).powi(2);
        }
        c + w_prior * th[3..].iter().map(|d| d * d).sum::<f64>()
    };
    let mut c = cost(&th);
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let mut jtj = vec![0.0; m * m];
        let mut jte = vec![0.0; m];
        for (v, &k) in q.iter().zip(pass) {
            let (dx, dy) = (v[0] - th[0] - th[3 + 2 * k], v[1] - th[1] - th[4 + 2 * k]);
            let d = (dx * dx + dy * dy).sqrt().max(1e-12);
            let e = d - th[2];
            let (ux, uy) = (-dx / d, -dy / d);
            let idx = [0, 1, 2, 3 + 2 * k, 4 + 2 * k];
            let j = [ux, uy, -1.0, ux, uy];
            for a in 0..5 {
                jte[idx[a]] += j[a] * e;
                for b in 0..5 {
                    jtj[idx[a] * m + idx[b]] += j[a] * j[b];
                }
            }
        }
        for i in 3..m {
            jtj[i * m + i] += w_prior;
            jte[i] += w_prior * th[i];
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut aug = jtj.clone();
            for i in 0..m {
                aug[i * m + i] *= 1.0 + lambda;
                aug[i * m + i] += 1e-15;
            }
            let Some(step) = solve_dense(aug, jte.iter().map(|v| -v).collect(), m) else {
                lambda *= 10.0;
                continue;
            };
            let nt: Vec<f64> = th.iter().zip(&step).map(|(a, b)| a + b).collect();
            let nc = cost(&nt);
            if nc < c {
                let rel = (c - nc) / c.max(1e-300);
                th = nt;
                c = nc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = rel > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    if !(th[2] > 0.0) || !th.iter().all(|v| v.is_finite()) {
        return Err(FitError::Degenerate("the per-pass fit diverged".into()));
    }
    let centres = (0..n_passes)
        .map(|k| [x0 + th[0] + th[3 + 2 * k], y0 + th[1] + th[4 + 2 * k]])
        .collect();
    Ok((th[2], centres))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{fit_circle, CircleFit};

    /// Points on an arc of radius r about c, from angle a0 over `span` radians.
    fn arc(c: [f64; 2], r: f64, a0: f64, span: f64, n: usize, wobble: f64) -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| {
                let a = a0 + span * i as f64 / (n - 1) as f64;
                let rr = r + wobble * (i as f64 * 2.399).sin();
                [c[0] + rr * a.cos(), c[1] + rr * a.sin()]
            })
            .collect()
    }

    #[test]
    fn two_passes_two_centimetres_apart_give_the_radius_that_one_circle_misses() {
        // A 15 cm stem: one pass sees the east half placed 2 cm east, the other the west half
        // placed 2 cm west (drift along the line joining the two views).
        let mut p = arc([0.02, 0.0], 0.15, -1.5, 3.0, 120, 0.002);
        p.extend(arc([-0.02, 0.0], 0.15, 1.64, 3.0, 120, 0.002));
        let pass: Vec<usize> = (0..240).map(|i| i / 120).collect();
        let one = fit_circle(&p, &CircleFit::Geometric).unwrap();
        assert!(one.r > 0.16, "one circle through both arcs: {}", one.r);
        let (r, c) = fit_circle_passes(&p, &pass, 2, (one.x, one.y, one.r), 0.003, 0.05).unwrap();
        assert!((r - 0.15).abs() < 0.002, "{r}");
        assert!(
            (c[0][0] - 0.02).abs() < 0.003 && (c[1][0] + 0.02).abs() < 0.003,
            "{c:?}"
        );
    }

    #[test]
    fn one_pass_is_the_geometric_circle_and_a_short_arc_cannot_drag_the_radius() {
        let mut p = arc([0.3, -0.2], 0.2, 0.0, 6.0, 200, 0.003);
        let one = fit_circle(&p, &CircleFit::Geometric).unwrap();
        let (r, _) = fit_circle_passes(&p, &vec![0; 200], 1, (one.x, one.y, one.r), 0.003, 0.05).unwrap();
        assert!((r - one.r).abs() < 1e-6, "{r} vs {}", one.r);
        // A second pass of 12 points over 20° of arc, 1 cm noisier: the radius stays.
        let extra = arc([0.3, -0.2], 0.2, 2.0, 0.35, 12, 0.01);
        p.extend(extra);
        let pass: Vec<usize> = (0..p.len()).map(|i| usize::from(i >= 200)).collect();
        let (r2, _) = fit_circle_passes(&p, &pass, 2, (one.x, one.y, one.r), 0.003, 0.05).unwrap();
        assert!((r2 - 0.2).abs() < 0.002, "{r2}");
    }

    #[test]
    fn passes_split_at_time_gaps_and_small_runs_join_their_neighbour() {
        let t = [0.0, 0.1, 0.2, 10.0, 10.1, 10.2, 10.3, 10.35, 30.0, 0.15];
        let (pass, n) = passes_by_time(&t, 1.0, 3);
        assert_eq!(n, 2);
        assert_eq!(pass, vec![0, 0, 0, 1, 1, 1, 1, 1, 1, 0]);
        assert_eq!(passes_by_time(&[], 1.0, 3), (vec![], 0));
        assert_eq!(passes_by_time(&[f64::NAN, 1.0], 1.0, 3), (vec![0, 0], 1));
    }

    #[test]
    fn bad_labels_and_too_few_points_are_errors() {
        let p = arc([0.0, 0.0], 0.1, 0.0, 3.0, 10, 0.0);
        assert!(fit_circle_passes(&p, &[0; 9], 1, (0.0, 0.0, 0.1), 0.003, 0.05).is_err());
        assert!(fit_circle_passes(&p, &[3; 10], 2, (0.0, 0.0, 0.1), 0.003, 0.05).is_err());
        assert!(fit_circle_passes(&p[..4], &[0, 1, 2, 3], 4, (0.0, 0.0, 0.1), 0.003, 0.05).is_err());
        assert!(fit_circle_passes(&p, &[0; 10], 1, (0.0, 0.0, 0.1), 0.0, 0.05).is_err());
    }
}
