//! A stem section that is not quite round: the radius about a centre as a Fourier series to the
//! second harmonic, r(φ) = R + c·cos 2φ + s·sin 2φ, fitted by Levenberg–Marquardt on the radial
//! residuals.
//!
//! Why not a circle: stems are oval (a/b of 1.05–1.15 is common), and a circle fitted to the part
//! of an oval a scanner saw takes the curvature of that part — a 260° arc of a 30 cm stem with
//! a/b = 1.1 gives a diameter a centimetre off, though the points lie within millimetres of the
//! stem. To first order in the eccentricity an ellipse with semi-axes R ± m, turned by θ, has
//! exactly this radius function (c, s) = m (cos 2θ, sin 2θ); unlike the semi-axes and angle, the
//! harmonics have no singularity at the circle, so the fit starts from the circle and stays
//! well-posed there. What it measures is the tape diameter, the section's perimeter over π.
//!
//! The harmonics are only determined by an arc that wraps well around the stem: on a half arc
//! they trade off against the radius and the centre. Free, they suit a wide arc; with a prior
//! on them ([`fit_oval_with_prior`], [`STEM_HARMONIC_SD`]) the fit takes what an arc shows of
//! the oval and stays near the circle where it shows nothing, so `stems` uses it from a quarter
//! of the stem up.

use super::circle::Circle;
use super::lm::levenberg_marquardt;
use super::FitError;
use std::f64::consts::TAU;

/// Prior sd of each second harmonic of a stem's radius, as a fraction of the radius: stems are
/// oval by a few per cent (a/b of 1.05–1.15 is common, an rms a/b of about 1.07 for an
/// ellipse turned any way gives 0.025). Used with [`fit_oval_with_prior`], it lets a short
/// arc keep the circle's answer and a wide one measure the oval.
pub const STEM_HARMONIC_SD: f64 = 0.025;

/// An oval section: centre, mean radius and the second harmonic of the radius (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oval {
    pub x: f64,
    pub y: f64,
    /// Mean radius R.
    pub r: f64,
    /// Second-harmonic coefficients (c, s) of the radius: semi-axes R ± |(c, s)|.
    pub c: f64,
    pub s: f64,
    /// RMS radial residual of the points (m).
    pub rmse: f64,
    pub n: usize,
}

impl Oval {
    /// Radius at polar angle `phi` about the centre.
    pub fn radius_at(&self, phi: f64) -> f64 {
        self.r + self.c * (2.0 * phi).cos() + self.s * (2.0 * phi).sin()
    }

    /// Semi-axes (a ≥ b) of the ellipse to first order: R ± √(c² + s²).
    pub fn semi_axes(&self) -> (f64, f64) {
        let m = self.c.hypot(self.s);
        (self.r + m, self.r - m)
    }

    /// Tape diameter: the perimeter of the curve r(φ) over π (numerically, 720 steps; exact to
    /// well under a micrometre for stems).
    pub fn tape_diameter(&self) -> f64 {
        const N: usize = 720;
        let mut p = 0.0;
        for k in 0..N {
            let phi = (k as f64 + 0.5) * TAU / N as f64;
            let r = self.radius_at(phi);
            let dr = 2.0 * (-self.c * (2.0 * phi).sin() + self.s * (2.0 * phi).cos());
            p += (r * r + dr * dr).sqrt();
        }
        p * (TAU / N as f64) / std::f64::consts::PI
    }
}

/// Fits the oval to `points` from a circle `start` (the geometric circle of the same points).
/// Errors when there are fewer than 8 points, a coordinate is not finite, or the fit runs away
/// (a harmonic of more than half the radius: not a stem section).
pub fn fit_oval(points: &[[f64; 2]], start: &Circle) -> Result<Oval, FitError> {
    fit_oval_with_prior(points, start, None)
}

/// [`fit_oval`] with a Gaussian prior on the harmonics: `prior` = (sd of each of c and s, sd of
/// the points' radial noise), both in metres. The harmonics then take what the arc shows of the
/// oval and fall back to the circle where the arc cannot tell (a short one-sided arc); `None`
/// leaves them free.
pub fn fit_oval_with_prior(
    points: &[[f64; 2]],
    start: &Circle,
    prior: Option<(f64, f64)>,
) -> Result<Oval, FitError> {
    if points.len() < 8 {
        return Err(FitError::TooFewPoints {
            got: points.len(),
            need: 8,
        });
    }
    if points.iter().any(|q| !q[0].is_finite() || !q[1].is_finite()) {
        return Err(FitError::NonFinite);
    }
    if prior.is_some_and(|(h, noise)| !(h > 0.0 && h.is_finite() && noise > 0.0 && noise.is_finite())) {
        return Err(FitError::Degenerate(
            "the harmonics' prior and the noise must be positive and finite".into(),
        ));
    }
    // Work about the start's centre: small numbers, well-conditioned sums.
    let (ox, oy) = (start.x, start.y);
    let pts: Vec<[f64; 2]> = points.iter().map(|q| [q[0] - ox, q[1] - oy]).collect();
    // The prior as two more residuals, w·c and w·s, in the points' units.
    let w2 = prior.map_or(0.0, |(h, noise)| (noise / h).powi(2));
    let data_cost = |v: &[f64]| pts.iter().map(|q| residual(q, v).0.powi(2)).sum::<f64>();
    let cost = |v: &[f64]| data_cost(v) + w2 * (v[3] * v[3] + v[4] * v[4]);
    let normal = |v: &[f64]| {
        let (mut jtj, mut jte) = (vec![0.0; 25], vec![0.0; 5]);
        for a in [3, 4] {
            jtj[a * 5 + a] += w2;
            jte[a] += w2 * v[a];
        }
        for q in &pts {
            let (e, j) = residual(q, v);
            for a in 0..5 {
                jte[a] += j[a] * e;
                for b in 0..5 {
                    jtj[a * 5 + b] += j[a] * j[b];
                }
            }
        }
        (jtj, jte)
    };
    let v = levenberg_marquardt(vec![0.0, 0.0, start.r, 0.0, 0.0], 100, 1e-14, cost, normal);
    let c = data_cost(&v);
    let oval = Oval {
        x: v[0] + ox,
        y: v[1] + oy,
        r: v[2],
        c: v[3],
        s: v[4],
        rmse: (c / pts.len() as f64).sqrt(),
        n: pts.len(),
    };
    if !(oval.r > 0.0) || !oval.x.is_finite() || !oval.y.is_finite() || oval.c.hypot(oval.s) > 0.5 * oval.r {
        return Err(FitError::Degenerate("the oval fit ran away".into()));
    }
    Ok(oval)
}

/// Radial residual ρ − r(φ) of a point and its gradient in (x0, y0, R, c, s).
fn residual(q: &[f64; 2], v: &[f64]) -> (f64, [f64; 5]) {
    let (dx, dy) = (q[0] - v[0], q[1] - v[1]);
    let rho2 = (dx * dx + dy * dy).max(1e-24);
    let rho = rho2.sqrt();
    let phi = dy.atan2(dx);
    let (s2, c2) = (2.0 * phi).sin_cos();
    let r = v[2] + v[3] * c2 + v[4] * s2;
    let dr = 2.0 * (-v[3] * s2 + v[4] * c2);
    // ∂ρ/∂x0 = −dx/ρ, ∂φ/∂x0 = dy/ρ²; ∂ρ/∂y0 = −dy/ρ, ∂φ/∂y0 = −dx/ρ².
    let j = [
        -dx / rho - dr * dy / rho2,
        -dy / rho + dr * dx / rho2,
        -1.0,
        -c2,
        -s2,
    ];
    (rho - r, j)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::fit::{ellipse_tape, fit_circle, CircleFit};
    use crate::rng::Stream;

    /// Points on an ellipse (semi-axes a, b, turned by theta, centred at c) between polar angles
    /// `from` and `from + span`, with Gaussian radial noise.
    pub(in crate::fit) fn ellipse_arc(
        c: [f64; 2],
        a: f64,
        b: f64,
        theta: f64,
        from: f64,
        span: f64,
        n: usize,
        noise: f64,
        seed: u64,
    ) -> Vec<[f64; 2]> {
        let mut rng = Stream::new(seed);
        let mut normal = move || rng.normal();
        (0..n)
            .map(|k| {
                let t = from + span * (k as f64 + 0.5) / n as f64;
                let (u, w) = (a * t.cos(), b * t.sin());
                let (x, y) = (
                    u * theta.cos() - w * theta.sin(),
                    u * theta.sin() + w * theta.cos(),
                );
                let rho = x.hypot(y) + noise * normal();
                let phi = y.atan2(x);
                [c[0] + rho * phi.cos(), c[1] + rho * phi.sin()]
            })
            .collect()
    }

    #[test]
    fn a_circle_is_an_oval_without_harmonics() {
        let p = ellipse_arc([2.0, -1.0], 0.2, 0.2, 0.0, 0.0, TAU, 200, 0.0, 1);
        let circle = fit_circle(&p, &CircleFit::Geometric).unwrap();
        let o = fit_oval(&p, &circle).unwrap();
        assert!(o.c.hypot(o.s) < 1e-9 && (o.r - 0.2).abs() < 1e-9, "{o:?}");
        assert!((o.tape_diameter() - 0.4).abs() < 1e-9);
    }

    #[test]
    fn a_partial_arc_of_an_oval_stem_gives_its_tape_diameter_where_a_circle_errs() {
        // a/b = 1.1, 30 cm tape diameter, 260° seen with the flat side missing, 1.5 cm noise.
        let (a, b) = (0.1571, 0.1428);
        let truth = ellipse_tape(a, b);
        let mut circle_err = Vec::new();
        let mut oval_err = Vec::new();
        for seed in 0..20 {
            let p = ellipse_arc(
                [0.0, 0.0],
                a,
                b,
                0.3,
                0.3 + 2.0,
                260f64.to_radians(),
                400,
                0.015,
                seed,
            );
            let circle = fit_circle(&p, &CircleFit::Geometric).unwrap();
            let o = fit_oval(&p, &circle).unwrap();
            circle_err.push(circle.diameter() - truth);
            oval_err.push(o.tape_diameter() - truth);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            mean(&circle_err).abs() > 0.004,
            "the circle's bias {}",
            mean(&circle_err)
        );
        assert!(
            mean(&oval_err).abs() < 0.0015,
            "the oval's bias {}",
            mean(&oval_err)
        );
        assert!(
            rms(&oval_err) < rms(&circle_err),
            "{} vs {}",
            rms(&oval_err),
            rms(&circle_err)
        );
        // Without noise the oval recovers the ellipse to first order in the eccentricity.
        let p = ellipse_arc([0.0, 0.0], a, b, 0.3, 2.3, 260f64.to_radians(), 400, 0.0, 0);
        let o = fit_oval(&p, &fit_circle(&p, &CircleFit::Geometric).unwrap()).unwrap();
        let (oa, ob) = o.semi_axes();
        assert!(
            (o.tape_diameter() - truth).abs() < 5e-4,
            "{} vs {truth}",
            o.tape_diameter()
        );
        assert!((oa - a).abs() < 2e-3 && (ob - b).abs() < 2e-3, "{oa} {ob}");
    }

    #[test]
    fn a_prior_on_the_harmonics_helps_short_arcs_and_leaves_wide_ones_free() {
        // Ovals of a/b up to 1.12 in any orientation, 30 cm tape diameter, 3 mm noise, seen on
        // a 110° one-sided arc (a single scan) and on a 300° arc.
        let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
        let (mut circle_err, mut free_err, mut prior_err) = (vec![], vec![], vec![]);
        let mut rng = Stream::new(7);
        for seed in 0..40 {
            let e = 1.0 + 0.12 * rng.uniform();
            let b = 0.3 / (1.0 + e);
            let a = e * b;
            let truth = ellipse_tape(a, b);
            let turn = TAU * rng.uniform();
            let p = ellipse_arc([0.0, 0.0], a, b, turn, 1.0, 110f64.to_radians(), 150, 0.003, seed);
            let circle = fit_circle(&p, &CircleFit::Geometric).unwrap();
            circle_err.push(circle.diameter() - truth);
            if let Ok(o) = fit_oval(&p, &circle) {
                free_err.push(o.tape_diameter() - truth);
            }
            let prior = Some((STEM_HARMONIC_SD * circle.r, 0.003));
            let o = fit_oval_with_prior(&p, &circle, prior).unwrap();
            prior_err.push(o.tape_diameter() - truth);
            assert!(o.c.hypot(o.s) < 0.1 * o.r, "{o:?}");
        }
        let (c, f, pr) = (rms(&circle_err), rms(&free_err), rms(&prior_err));
        assert!(pr < 0.9 * c, "prior {pr} vs circle {c}");
        assert!(pr < 0.9 * f, "prior {pr} vs free oval {f}");
        eprintln!("110° arcs, tape diameter RMSE: circle {c:.4}, free oval {f:.4}, with the prior {pr:.4} m");
        // A wide arc shows the oval: the prior hardly moves the free fit.
        let (a, b) = (0.1571, 0.1428);
        let p = ellipse_arc([0.0, 0.0], a, b, 0.3, 2.3, 300f64.to_radians(), 400, 0.003, 3);
        let circle = fit_circle(&p, &CircleFit::Geometric).unwrap();
        let free = fit_oval(&p, &circle).unwrap();
        let o = fit_oval_with_prior(&p, &circle, Some((STEM_HARMONIC_SD * circle.r, 0.003))).unwrap();
        assert!((o.tape_diameter() - free.tape_diameter()).abs() < 5e-4);
        assert!((o.tape_diameter() - ellipse_tape(a, b)).abs() < 1e-3);
    }

    #[test]
    fn too_few_or_non_finite_points_are_refused() {
        let p = ellipse_arc([0.0, 0.0], 0.2, 0.2, 0.0, 0.0, TAU, 7, 0.0, 1);
        let circle = fit_circle(&p, &CircleFit::Geometric).unwrap();
        assert!(matches!(
            fit_oval(&p, &circle),
            Err(FitError::TooFewPoints { got: 7, need: 8 })
        ));
        let good = ellipse_arc([0.0, 0.0], 0.2, 0.2, 0.0, 0.0, TAU, 20, 0.0, 1);
        for bad in [
            (0.0, 0.003),
            (0.005, 0.0),
            (f64::NAN, 0.003),
            (0.005, f64::INFINITY),
        ] {
            assert!(matches!(
                fit_oval_with_prior(&good, &circle, Some(bad)),
                Err(FitError::Degenerate(_))
            ));
        }
        let mut p = good;
        p[3][1] = f64::NAN;
        assert!(matches!(fit_oval(&p, &circle), Err(FitError::NonFinite)));
    }
}
