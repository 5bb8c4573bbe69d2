//! One radius, a centre per pass: the circle of a stem seen on several passes of a mobile scanner
//! (or in several registered scans) whose poses disagree by a few centimetres.
//!
//! SLAM drift places each pass's arc of the same stem a little apart; one circle through the union
//! of the arcs is then fitted to a smeared ring and errs by up to the drift (centimetres, on
//! diameters measured to millimetres). Here the passes share the radius but each has its own
//! centre c + δₖ, with a Gaussian prior δₖ ~ N(0, σ_d²) so that a pass that sees only a short arc
//! cannot drag the radius: minimise Σᵢ eᵢ² / σₙ² + Σₖ |δₖ|² / σ_d² by Levenberg–Marquardt from
//! the single circle. Optionally each centre also moves, c + δₖ + vₖ tᵢ with vₖ ~ N(0, σ_v²):
//! drift changes while a moving scanner has the stem in sight.
//!
//! The residual eᵢ is the range error: the distance along the pass's beams from the point to the
//! circle. Range noise lies along the beams, and a pass sees its side of the stem from about one
//! direction; measured across the circle instead (|pᵢ − c − δ| − r), the noise of each short arc
//! reads as extra curvature and the shared radius comes out millimetres small — 3.7 mm on a 10 cm
//! radius with twelve passes of ±70° at 1.1 cm noise (`the_shared_radius_holds_under_beam_noise`).
//! Where a beam would meet the circle at more than acos 0.3 ≈ 73° from its normal the range error
//! is ill-conditioned, and the distance across the circle over 0.3 stands in for it.

use super::lm::levenberg_marquardt;
use crate::fit::FitError;
use crate::linalg::mean_direction;

/// Splits points into passes by their acquisition times: a pass ends where the time jumps by more
/// than `gap` seconds (the stem was out of sight), and a pass longer than `max_len` seconds is cut
/// into equal parts (drift changes while a stem stays in sight). Passes with fewer than
/// `min_points` points join the pass nearest in time. Returns a pass index per point and the
/// number of passes.
pub fn passes_by_time(times: &[f64], gap: f64, max_len: f64, min_points: usize) -> (Vec<usize>, usize) {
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
            let (t0, t1) = (times[order[start]], times[order[k - 1]]);
            let parts = if max_len > 0.0 {
                ((t1 - t0) / max_len).ceil().clamp(1.0, 1e4) as usize
            } else {
                1
            };
            let mut s = start;
            for j in 1..=parts {
                let end_t = t0 + (t1 - t0) * j as f64 / parts as f64;
                let e = if j == parts {
                    k
                } else {
                    s + order[s..k].partition_point(|&i| times[i] <= end_t)
                };
                if e > s {
                    runs.push((s, e));
                    s = e;
                }
            }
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

/// A pass's centre, and how fast it moves (m/s) when drift is fitted as changing in time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassMove {
    pub centre: [f64; 2],
    pub velocity: [f64; 2],
}

/// The shared radius and the centre (a [`PassMove`]) of each pass (`pass[i]` < `n_passes` for
/// every point), started from the circle `start` = (x, y, r). `noise_sd` is the points' scatter
/// about their circle (m), `drift_sd` the spread of the passes' centres expected a priori (m). A
/// pass's beams are taken to come from the mean direction of its points about the start; a pass
/// that sees the stem all round (mean direction shorter than 0.3) is measured across the circle.
///
/// With `moving = Some((dt, rate_sd))` each pass's centre also moves at its own constant
/// velocity: `dt` gives each point's time from its pass's mid time (s), `rate_sd` the spread of
/// the velocities expected a priori (m/s). SLAM drift changes while a stem is in sight; a
/// centre that moves follows it within a pass instead of smearing the pass's arc.
pub fn fit_circle_passes(
    p: &[[f64; 2]],
    pass: &[usize],
    n_passes: usize,
    start: (f64, f64, f64),
    noise_sd: f64,
    drift_sd: f64,
    moving: Option<(&[f64], f64)>,
) -> Result<(f64, Vec<PassMove>), FitError> {
    if p.len() != pass.len() || pass.iter().any(|&k| k >= n_passes) || n_passes == 0 {
        return Err(FitError::Degenerate("pass labels do not match the points".into()));
    }
    if p.len() < 3 + n_passes {
        return Err(FitError::TooFewPoints {
            got: p.len(),
            need: 3 + n_passes,
        });
    }
    if moving.is_some_and(|(dt, rate_sd)| {
        dt.len() != p.len() || !(rate_sd > 0.0) || dt.iter().any(|t| !t.is_finite())
    }) {
        return Err(FitError::Degenerate("times do not match the points".into()));
    }
    if !(noise_sd > 0.0 && drift_sd > 0.0) {
        return Err(FitError::Degenerate(
            "noise and drift scales must be positive".into(),
        ));
    }
    // Parameters: centre (0, 1), radius (2), then per pass δₖ and, when moving, its velocity
    // vₖ: from 3 + stride·k. Work about the start.
    let stride = if moving.is_some() { 4 } else { 2 };
    let (x0, y0) = (start.0, start.1);
    let q: Vec<[f64; 2]> = p.iter().map(|v| [v[0] - x0, v[1] - y0]).collect();
    let dt = |i: usize| moving.map_or(0.0, |(dt, _)| dt[i]);
    let m = 3 + stride * n_passes;
    let mut th = vec![0.0; m];
    th[2] = start.2;
    let w_prior = (noise_sd / drift_sd).powi(2);
    let w_rate = moving.map_or(0.0, |(_, rate_sd)| (noise_sd / rate_sd).powi(2));
    let prior = |i: usize| if (i - 3) % stride < 2 { w_prior } else { w_rate };
    let view = beam_directions(&q, pass, n_passes);
    // Residual of point v of pass k at time t, and its gradient in (centre, r, δₖ).
    let residual = |th: &[f64], v: &[f64; 2], k: usize, t: f64| -> (f64, [f64; 5]) {
        let b = 3 + stride * k;
        let (mut dx, mut dy) = (v[0] - th[0] - th[b], v[1] - th[1] - th[b + 1]);
        if stride == 4 {
            dx -= th[b + 2] * t;
            dy -= th[b + 3] * t;
        }
        let r = th[2];
        let across = |scale: f64| {
            let rho = (dx * dx + dy * dy).sqrt().max(1e-12);
            let (ux, uy) = (-dx / rho / scale, -dy / rho / scale);
            ((rho - r) / scale, [ux, uy, -1.0 / scale, ux, uy])
        };
        let Some(w) = view[k] else {
            return across(1.0);
        };
        // Along the beam w the point lies a out from the foot of its lateral offset, the
        // circle's near side √(r² − lateral²) out: the range error is the difference.
        let a = dx * w[0] + dy * w[1];
        let lat = [dx - a * w[0], dy - a * w[1]];
        let d = r * r - (lat[0] * lat[0] + lat[1] * lat[1]);
        if a <= 0.0 || d < (MIN_BEAM_COS * r).powi(2) {
            return across(MIN_BEAM_COS);
        }
        let sd = d.sqrt();
        let (ux, uy) = (-w[0] - lat[0] / sd, -w[1] - lat[1] / sd);
        (a - sd, [ux, uy, -r / sd, ux, uy])
    };
    let cost = |th: &[f64]| -> f64 {
        let c: f64 = q
            .iter()
            .zip(pass)
            .enumerate()
            .map(|(i, (v, &k))| residual(th, v, k, dt(i)).0.powi(2))
            .sum();
        c + (3..m).map(|i| prior(i) * th[i] * th[i]).sum::<f64>()
    };
    let normal = |th: &[f64]| {
        let mut jtj = vec![0.0; m * m];
        let mut jte = vec![0.0; m];
        for (i, (v, &k)) in q.iter().zip(pass).enumerate() {
            let t = dt(i);
            let (e, j) = residual(th, v, k, t);
            let b = 3 + stride * k;
            let idx = [0, 1, 2, b, b + 1, b + 2, b + 3];
            let grad = [j[0], j[1], j[2], j[3], j[4], j[3] * t, j[4] * t];
            let used = 3 + stride;
            for a in 0..used {
                jte[idx[a]] += grad[a] * e;
                for c in 0..used {
                    jtj[idx[a] * m + idx[c]] += grad[a] * grad[c];
                }
            }
        }
        for i in 3..m {
            jtj[i * m + i] += prior(i);
            jte[i] += prior(i) * th[i];
        }
        (jtj, jte)
    };
    let th = levenberg_marquardt(th, 50, 1e-12, cost, normal);
    if !(th[2] > 0.0) || !th.iter().all(|v| v.is_finite()) {
        return Err(FitError::Degenerate("the per-pass fit diverged".into()));
    }
    let moves = (0..n_passes)
        .map(|k| {
            let b = 3 + stride * k;
            PassMove {
                centre: [x0 + th[0] + th[b], y0 + th[1] + th[b + 1]],
                velocity: if stride == 4 {
                    [th[b + 2], th[b + 3]]
                } else {
                    [0.0, 0.0]
                },
            }
        })
        .collect();
    Ok((th[2], moves))
}

/// Beams meeting the circle further than acos of this from its normal: range error replaced
/// by the distance across the circle over it.
const MIN_BEAM_COS: f64 = 0.3;

/// Where each pass's beams come from: the mean direction of its points about the origin, `None`
/// when the mean unit vector is shorter than 0.3 (the pass saw the stem all round).
fn beam_directions(q: &[[f64; 2]], pass: &[usize], n_passes: usize) -> Vec<Option<[f64; 2]>> {
    let mut of_pass: Vec<Vec<[f64; 2]>> = vec![Vec::new(); n_passes];
    for (v, &k) in q.iter().zip(pass) {
        of_pass[k].push(*v);
    }
    of_pass
        .into_iter()
        .map(|pts| mean_direction(pts).and_then(|(w, resultant)| (resultant > 0.3).then_some(w)))
        .collect()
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

    /// Two passes over a 15 cm stem, each 5 s long, whose drift moves 2 cm/s while it sees its
    /// half of the stem (east half moving north, west half moving south): fixed offsets leave
    /// each arc smeared and the radius wrong; moving centres take the smear out.
    #[test]
    fn centres_that_move_follow_drift_within_a_pass() {
        let (r, n) = (0.15, 150);
        let (mut p, mut pass, mut dt) = (vec![], vec![], vec![]);
        for (k, (a0, v)) in [(-1.5f64, 0.02f64), (1.64, -0.02)].into_iter().enumerate() {
            for i in 0..n {
                let a = a0 + 3.0 * i as f64 / (n - 1) as f64;
                // Time runs across the arc and back, so time and angle are not one thing.
                let t = 2.5 * ((i as f64 * 0.7).sin());
                let wobble = 0.002 * (i as f64 * 2.399).sin();
                p.push([(r + wobble) * a.cos(), (r + wobble) * a.sin() + v * t]);
                pass.push(k);
                dt.push(t);
            }
        }
        let one = fit_circle(&p, &CircleFit::Geometric).unwrap();
        let fit = |moving| fit_circle_passes(&p, &pass, 2, (one.x, one.y, one.r), 0.003, 0.05, moving);
        let (fixed, _) = fit(None).unwrap();
        let (moving, m) = fit(Some((&dt, 0.01))).unwrap();
        assert!((fixed - r).abs() > 0.003, "fixed offsets: {fixed}");
        assert!((moving - r).abs() < 0.0015, "moving centres: {moving}");
        assert!(
            (m[0].velocity[1] - 0.02).abs() < 0.003 && (m[1].velocity[1] + 0.02).abs() < 0.003,
            "{m:?}"
        );
        // Bad times are refused, not fitted.
        assert!(fit(Some((&dt[..10], 0.01))).is_err());
        let mut nan = dt.clone();
        nan[3] = f64::NAN;
        assert!(fit(Some((&nan, 0.01))).is_err());
        assert!(fit(Some((&dt, 0.0))).is_err());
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
        let (r, m) = fit_circle_passes(&p, &pass, 2, (one.x, one.y, one.r), 0.003, 0.05, None).unwrap();
        let c: Vec<[f64; 2]> = m.iter().map(|m| m.centre).collect();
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
        let (r, _) =
            fit_circle_passes(&p, &vec![0; 200], 1, (one.x, one.y, one.r), 0.003, 0.05, None).unwrap();
        assert!((r - one.r).abs() < 1e-6, "{r} vs {}", one.r);
        // A second pass of 12 points over 20° of arc, 1 cm noisier: the radius stays.
        let extra = arc([0.3, -0.2], 0.2, 2.0, 0.35, 12, 0.01);
        p.extend(extra);
        let pass: Vec<usize> = (0..p.len()).map(|i| usize::from(i >= 200)).collect();
        let (r2, _) = fit_circle_passes(&p, &pass, 2, (one.x, one.y, one.r), 0.003, 0.05, None).unwrap();
        assert!((r2 - 0.2).abs() < 0.002, "{r2}");
    }

    #[test]
    fn passes_split_at_time_gaps_and_small_runs_join_their_neighbour() {
        let t = [0.0, 0.1, 0.2, 10.0, 10.1, 10.2, 10.3, 10.35, 30.0, 0.15];
        let (pass, n) = passes_by_time(&t, 1.0, 0.0, 3);
        assert_eq!(n, 2);
        assert_eq!(pass, vec![0, 0, 0, 1, 1, 1, 1, 1, 1, 0]);
        assert_eq!(passes_by_time(&[], 1.0, 0.0, 3), (vec![], 0));
        assert_eq!(passes_by_time(&[f64::NAN, 1.0], 1.0, 0.0, 3), (vec![0, 0], 1));
        // A stem in sight for 12 s with no gap, parts of at most 5 s: three parts of 4 s.
        let t: Vec<f64> = (0..=120).map(|k| 0.1 * k as f64).collect();
        let (pass, n) = passes_by_time(&t, 1.0, 5.0, 3);
        assert_eq!(n, 3);
        assert_eq!(
            (pass[0], pass[40], pass[41], pass[80], pass[81], pass[120]),
            (0, 0, 1, 1, 2, 2)
        );
    }

    #[test]
    fn bad_labels_and_too_few_points_are_errors() {
        let p = arc([0.0, 0.0], 0.1, 0.0, 3.0, 10, 0.0);
        assert!(fit_circle_passes(&p, &[0; 9], 1, (0.0, 0.0, 0.1), 0.003, 0.05, None).is_err());
        assert!(fit_circle_passes(&p, &[3; 10], 2, (0.0, 0.0, 0.1), 0.003, 0.05, None).is_err());
        assert!(fit_circle_passes(&p[..4], &[0, 1, 2, 3], 4, (0.0, 0.0, 0.1), 0.003, 0.05, None).is_err());
        assert!(fit_circle_passes(&p, &[0; 10], 1, (0.0, 0.0, 0.1), 0.0, 0.05, None).is_err());
    }

    #[test]
    fn the_shared_radius_holds_under_beam_noise() {
        // Twelve passes round a 20 cm stem, each seeing ±70° of it from its own side, with
        // 1.1 cm range noise along its beams (not along the stem's normal), and no drift.
        let mut rng = crate::rng::Stream::new(5);
        let mut normal = move || rng.normal();
        let (mut r_mean, mut one_r) = (0.0, 0.0);
        let (trials, n) = (100, 12);
        for _ in 0..trials {
            let (mut p, mut lab) = (Vec::new(), Vec::new());
            for k in 0..n {
                let v = (k as f64 * 30.0).to_radians();
                for j in 0..30 {
                    let a = v + (-70.0 + 140.0 * j as f64 / 29.0f64).to_radians();
                    let e = 0.011 * normal();
                    p.push([0.1 * a.cos() + e * v.cos(), 0.1 * a.sin() + e * v.sin()]);
                    lab.push(k);
                }
            }
            let one = fit_circle(&p, &CircleFit::Geometric).unwrap();
            let (r, _) = fit_circle_passes(&p, &lab, n, (one.x, one.y, one.r), one.rmse, 0.05, None).unwrap();
            r_mean += r / trials as f64;
            one_r += one.r / trials as f64;
        }
        assert!(
            (one_r - 0.1).abs() < 0.0005,
            "one circle through all passes: r {one_r}"
        );
        // Measured across the circle instead of along the beams: 0.0963.
        assert!((r_mean - 0.1).abs() < 0.0005, "shared radius {r_mean}");
    }
}
