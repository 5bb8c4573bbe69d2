//! The Levenberg–Marquardt loop shared by the fits with a dense normal matrix (the oval, the
//! circle with a centre per pass); the circle fit keeps its own closed-form 3 × 3 loop.

use crate::linalg::solve_dense;

/// Minimises `cost` from `theta`. `normal(θ)` returns JᵀJ (row-major, n × n) and the gradient
/// Jᵀe of the residuals e at θ; a step solves (JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀe and is taken only
/// if it lowers the cost. Stops after `iterations` or when a step gains less than `min_gain` of
/// the cost.
pub(crate) fn levenberg_marquardt(
    mut theta: Vec<f64>,
    iterations: usize,
    min_gain: f64,
    cost: impl Fn(&[f64]) -> f64,
    normal: impl Fn(&[f64]) -> (Vec<f64>, Vec<f64>),
) -> Vec<f64> {
    let n = theta.len();
    let mut c = cost(&theta);
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let (jtj, jte) = normal(&theta);
        let mut improved = false;
        for _ in 0..10 {
            let mut aug = jtj.clone();
            for i in 0..n {
                aug[i * n + i] *= 1.0 + lambda;
                aug[i * n + i] += 1e-15;
            }
            let Some(step) = solve_dense(aug, jte.iter().map(|v| -v).collect(), n) else {
                lambda *= 10.0;
                continue;
            };
            let next: Vec<f64> = theta.iter().zip(&step).map(|(a, b)| a + b).collect();
            let nc = cost(&next);
            if nc < c {
                let gain = (c - nc) / c.max(1e-300);
                theta = next;
                c = nc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = gain > min_gain;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    theta
}
