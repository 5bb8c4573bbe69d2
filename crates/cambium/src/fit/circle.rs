//! Circle fitting: `fit_circle(&points, &Strategy)`.
//!
//! Algebraic fits (Kåsa 1976, Pratt 1987, Taubin 1991, in Chernov's Newton-on-the-characteristic-
//! polynomial form, "Circular and linear regression", 2010) are fast and exact on exact data but
//! biased on arcs and unstable on short ones. The geometric fit minimises the sum of squared
//! orthogonal distances by Levenberg–Marquardt, started from Pratt. RANSAC (Fischler & Bolles
//! 1981) draws three-point circles, keeps the one with most inliers and refits geometrically on
//! them: what a slice with branch points or a partial arc needs.
//!
//! All fits work in a frame centred on the points' mean, so UTM-sized coordinates lose nothing.

use crate::fit::FitError;

/// A fitted circle with its quality.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Circle {
    pub x: f64,
    pub y: f64,
    pub r: f64,
    /// Root mean square of the orthogonal residuals |p - c| - r (m), over the points used.
    pub rmse: f64,
    /// Points used (inliers for RANSAC).
    pub n: usize,
    /// Circular standard deviation of the points' angles about the centre (radians):
    /// 0 for points all at one angle, large (> 1.5) for a full ring.
    pub circular_sd: f64,
    /// Fraction of 10° sectors around the centre that hold a point.
    pub arc_coverage: f64,
    /// 1 − Σ(orthogonal residual²) / Σ|p − mean|²: how much of the points' scatter the circle
    /// explains (1 on the circle, ≤ 0 for a blob the circle misses).
    pub r2: f64,
}

impl Circle {
    pub fn diameter(&self) -> f64 {
        2.0 * self.r
    }
}

/// Which fit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum CircleFit {
    Kasa,
    Pratt,
    Taubin,
    /// Orthogonal least squares by Levenberg–Marquardt from the Pratt fit.
    Geometric,
    Ransac(Ransac),
}

impl Default for CircleFit {
    /// RANSAC that prefers hollow sections, then a geometric refit on its inliers: the fit that
    /// stays sane on partial arcs with branch or leaf points, where algebraic fits explode.
    fn default() -> Self {
        CircleFit::Ransac(Ransac {
            interior_penalty: 1.0,
            ..Ransac::default()
        })
    }
}

/// RANSAC settings. Defaults: inlier band of 1.5 cm (3–5 × TLS range noise and bark roughness),
/// 300 draws (a 95 % chance of one all-inlier triple at 35 % inliers is ~70 draws).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Ransac {
    pub threshold: f64,
    pub iterations: usize,
    pub seed: u64,
    /// Radius limits of accepted candidates (m).
    pub min_r: f64,
    pub max_r: f64,
    /// Score = inliers − penalty × points inside the circle (closer to the centre than
    /// r − 3 × threshold): > 0 prefers hollow sections (stems) over circles through a shrub.
    pub interior_penalty: f64,
}

impl Default for Ransac {
    fn default() -> Self {
        Ransac {
            threshold: 0.015,
            iterations: 300,
            seed: 1,
            min_r: 0.01,
            max_r: 2.0,
            interior_penalty: 0.0,
        }
    }
}

/// Moments of centred points.
struct Moments {
    mx: f64,
    my: f64,
    xx: f64,
    yy: f64,
    xy: f64,
    xz: f64,
    yz: f64,
    zz: f64,
}

fn moments(p: &[[f64; 2]]) -> Moments {
    moments_w(p, None)
}

/// Moments weighted by `w` (all 1 when `None`), normalised by the weights' sum.
fn moments_w(p: &[[f64; 2]], w: Option<&[f64]>) -> Moments {
    let wt = |i: usize| w.map_or(1.0, |w| w[i]);
    let sw: f64 = (0..p.len()).map(wt).sum();
    let mx = p.iter().enumerate().map(|(i, q)| wt(i) * q[0]).sum::<f64>() / sw;
    let my = p.iter().enumerate().map(|(i, q)| wt(i) * q[1]).sum::<f64>() / sw;
    let mut m = Moments {
        mx,
        my,
        xx: 0.0,
        yy: 0.0,
        xy: 0.0,
        xz: 0.0,
        yz: 0.0,
        zz: 0.0,
    };
    for (i, q) in p.iter().enumerate() {
        let (x, y) = (q[0] - mx, q[1] - my);
        let z = x * x + y * y;
        let k = wt(i);
        m.xx += k * x * x;
        m.yy += k * y * y;
        m.xy += k * x * y;
        m.xz += k * x * z;
        m.yz += k * y * z;
        m.zz += k * z * z;
    }
    m.xx /= sw;
    m.yy /= sw;
    m.xy /= sw;
    m.xz /= sw;
    m.yz /= sw;
    m.zz /= sw;
    m
}

fn check(p: &[[f64; 2]]) -> Result<(), FitError> {
    if p.len() < 3 {
        return Err(FitError::TooFewPoints {
            got: p.len(),
            need: 3,
        });
    }
    if p.iter().any(|q| !(q[0].is_finite() && q[1].is_finite())) {
        return Err(FitError::NonFinite);
    }
    Ok(())
}

/// Newton on the characteristic polynomial (Pratt: `taubin = false`).
fn newton_fit(p: &[[f64; 2]], w: Option<&[f64]>, taubin: bool) -> Result<(f64, f64, f64), FitError> {
    let m = moments_w(p, w);
    let mz = m.xx + m.yy;
    let cov_xy = m.xx * m.yy - m.xy * m.xy;
    let (mxz2, myz2) = (m.xz * m.xz, m.yz * m.yz);
    let a0 = mxz2 * m.yy + myz2 * m.xx - m.zz * cov_xy - 2.0 * m.xz * m.yz * m.xy + mz * mz * cov_xy;
    let a1 = m.zz * mz + 4.0 * cov_xy * mz - mxz2 - myz2 - mz * mz * mz;
    let (a2, a3) = if taubin {
        (-3.0 * mz * mz - m.zz, 4.0 * mz)
    } else {
        (4.0 * cov_xy - 3.0 * mz * mz - m.zz, 0.0)
    };
    let poly = |x: f64| {
        if taubin {
            a0 + x * (a1 + x * (a2 + x * a3))
        } else {
            a0 + x * (a1 + x * (a2 + 4.0 * x * x))
        }
    };
    let dpoly = |x: f64| {
        if taubin {
            a1 + x * (2.0 * a2 + 3.0 * a3 * x)
        } else {
            a1 + x * (2.0 * a2 + 16.0 * x * x)
        }
    };
    let mut x = 0.0f64;
    let mut y = f64::INFINITY;
    for _ in 0..50 {
        let y_old = y;
        y = poly(x);
        if y.abs() > y_old.abs() {
            x = 0.0;
            break;
        }
        let dy = dpoly(x);
        if dy == 0.0 {
            break;
        }
        let x_old = x;
        x = x_old - y / dy;
        if ((x - x_old) / x).abs() < 1e-12 {
            break;
        }
    }
    if x < 0.0 || !x.is_finite() {
        x = 0.0;
    }
    let det = x * x - x * mz + cov_xy;
    if det.abs() < 1e-300 {
        return Err(FitError::Degenerate("the points are collinear".into()));
    }
    let cx = (m.xz * (m.yy - x) - m.yz * m.xy) / det / 2.0;
    let cy = (m.yz * (m.xx - x) - m.xz * m.xy) / det / 2.0;
    let r2 = cx * cx + cy * cy + mz + if taubin { 0.0 } else { 2.0 * x };
    if !(r2 > 0.0) || !cx.is_finite() || !cy.is_finite() {
        return Err(FitError::Degenerate("no circle fits these points".into()));
    }
    Ok((cx + m.mx, cy + m.my, r2.sqrt()))
}

/// Kåsa: linear least squares of x² + y² + D x + E y + F = 0.
fn kasa(p: &[[f64; 2]], w: Option<&[f64]>) -> Result<(f64, f64, f64), FitError> {
    let m = moments_w(p, w);
    // Centred: the normal equations decouple F: [xx xy; xy yy] [a; b] = [xz; yz] / 2.
    let det = m.xx * m.yy - m.xy * m.xy;
    if det.abs() < 1e-30 * (m.xx + m.yy).powi(2).max(1e-300) {
        return Err(FitError::Degenerate("the points are collinear".into()));
    }
    let a = 0.5 * (m.xz * m.yy - m.yz * m.xy) / det;
    let b = 0.5 * (m.yz * m.xx - m.xz * m.xy) / det;
    let r2 = a * a + b * b + m.xx + m.yy;
    Ok((a + m.mx, b + m.my, r2.sqrt()))
}

/// The length of (dx, dy). Coordinates here are metres near the origin, so the overflow guard
/// of `f64::hypot` buys nothing, and it is several times slower than a square root.
#[inline]
fn norm(dx: f64, dy: f64) -> f64 {
    (dx * dx + dy * dy).sqrt()
}

/// Orthogonal least squares by Levenberg–Marquardt from a start.
pub fn geometric_refine(p: &[[f64; 2]], start: (f64, f64, f64)) -> Result<(f64, f64, f64), FitError> {
    geometric_refine_w(p, None, start)
}

/// Weighted orthogonal least squares (Σ wᵢ eᵢ²) by Levenberg–Marquardt from a start.
fn geometric_refine_w(
    p: &[[f64; 2]],
    w: Option<&[f64]>,
    start: (f64, f64, f64),
) -> Result<(f64, f64, f64), FitError> {
    let m = moments(p);
    let wt = |i: usize| w.map_or(1.0, |w| w[i]);
    let (mut a, mut b, mut r) = (start.0 - m.mx, start.1 - m.my, start.2);
    let pts: Vec<[f64; 2]> = p.iter().map(|q| [q[0] - m.mx, q[1] - m.my]).collect();
    let cost = |a: f64, b: f64, r: f64| {
        pts.iter()
            .enumerate()
            .map(|(i, q)| wt(i) * (norm(q[0] - a, q[1] - b) - r).powi(2))
            .sum::<f64>()
    };
    let mut lambda = 1e-3;
    let mut c = cost(a, b, r);
    for _ in 0..100 {
        // J^T J and J^T e for residual e_i = d_i - r, d_i = |q - c|.
        let mut jtj = [[0.0f64; 3]; 3];
        let mut jte = [0.0f64; 3];
        for (n, q) in pts.iter().enumerate() {
            let (dx, dy) = (q[0] - a, q[1] - b);
            let d = norm(dx, dy).max(1e-12);
            let j = [-dx / d, -dy / d, -1.0];
            let e = d - r;
            let wn = wt(n);
            for i in 0..3 {
                jte[i] += wn * j[i] * e;
                for k in 0..3 {
                    jtj[i][k] += wn * j[i] * j[k];
                }
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut aug = jtj;
            for i in 0..3 {
                aug[i][i] *= 1.0 + lambda;
                aug[i][i] += 1e-15;
            }
            let Some(step) = solve3(aug, [-jte[0], -jte[1], -jte[2]]) else {
                lambda *= 10.0;
                continue;
            };
            let (na, nb, nr) = (a + step[0], b + step[1], r + step[2]);
            let nc = cost(na, nb, nr);
            if nc < c {
                let rel = (c - nc) / c.max(1e-300);
                a = na;
                b = nb;
                r = nr;
                c = nc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = rel > 1e-14;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    if !(r > 0.0) || !a.is_finite() || !b.is_finite() {
        return Err(FitError::Degenerate("the geometric fit diverged".into()));
    }
    Ok((a + m.mx, b + m.my, r))
}

fn solve3(m: [[f64; 3]; 3], v: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-300 || !d.is_finite() {
        return None;
    }
    let mut out = [0.0; 3];
    for c in 0..3 {
        let mut mc = m;
        for r in 0..3 {
            mc[r][c] = v[r];
        }
        out[c] = det(&mc) / d;
    }
    Some(out)
}

/// The circle through three points, if they are not collinear.
pub fn circle_through(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> Option<(f64, f64, f64)> {
    let (bx, by) = (b[0] - a[0], b[1] - a[1]);
    let (cx, cy) = (c[0] - a[0], c[1] - a[1]);
    let d = 2.0 * (bx * cy - by * cx);
    if d.abs() < 1e-14 {
        return None;
    }
    let (b2, c2) = (bx * bx + by * by, cx * cx + cy * cy);
    let ux = (cy * b2 - by * c2) / d;
    let uy = (bx * c2 - cx * b2) / d;
    Some((ux + a[0], uy + a[1], ux.hypot(uy)))
}

/// RANSAC; with weights, a candidate scores the weight of its inliers (less that of the points
/// inside it), and the refits are weighted. Returns the circle and the inliers' indices.
fn ransac(p: &[[f64; 2]], w: Option<&[f64]>, s: &Ransac) -> Result<((f64, f64, f64), Vec<usize>), FitError> {
    let n = p.len();
    // Coordinates and weights in columns: the vote below runs iterations × points times, and
    // in columns it runs in SIMD lanes without a branch per point.
    let xs: Vec<f64> = p.iter().map(|q| q[0]).collect();
    let ys: Vec<f64> = p.iter().map(|q| q[1]).collect();
    let ws: Vec<f64> = w.map_or_else(|| vec![1.0; n], <[f64]>::to_vec);
    let mut state = s.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = |k: usize| {
        // xorshift64*: a cheap deterministic stream.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        ((state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 33) as usize) % k
    };
    let mut best: Option<((f64, f64, f64), f64, f64)> = None;
    for _ in 0..s.iterations {
        let (i, j, k) = (next(n), next(n), next(n));
        if i == j || j == k || i == k {
            continue;
        }
        let Some(c) = circle_through(p[i], p[j], p[k]) else {
            continue;
        };
        if c.2 < s.min_r || c.2 > s.max_r {
            continue;
        }
        let (count, interior, err) = vote(&xs, &ys, &ws, c, s.threshold);
        let score = count - s.interior_penalty * interior;
        if best.is_none_or(|(_, bs, be)| score > bs || (score == bs && err < be)) {
            best = Some((c, score, err));
        }
    }
    let Some((c, score, _)) = best else {
        return Err(FitError::Degenerate(
            "RANSAC found no circle within the radius limits".into(),
        ));
    };
    // Three points' worth of score, in the weights' own scale.
    let unit = w.map_or(1.0, |w| w.iter().sum::<f64>() / w.len() as f64);
    if score < 3.0 * unit {
        return Err(FitError::TooFewPoints {
            got: (score / unit).max(0.0) as usize,
            need: 3,
        });
    }
    Ok(refit_inliers(p, w, c, s.threshold))
}

/// A candidate circle's vote: the weight of the points within `threshold` of it, the weight
/// of those inside it (closer to the centre than r − 3 × threshold) and the inliers' summed
/// squared residuals, summed in four lanes (points 0, 4, 8, … in the first). Without branches
/// in AVX2 registers where the CPU has them: whether a point is an inlier is a coin toss the
/// branch predictor loses.
fn vote(xs: &[f64], ys: &[f64], ws: &[f64], c: (f64, f64, f64), threshold: f64) -> (f64, f64, f64) {
    let b = VoteBounds::new(c.2, threshold);
    let n = xs.len().min(ys.len()).min(ws.len());
    let whole = n - n % LANES;
    let (xs, ys, ws) = (&xs[..n], &ys[..n], &ws[..n]);
    #[cfg(target_arch = "x86_64")]
    let sums = if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        unsafe { lanes_avx2(&xs[..whole], &ys[..whole], &ws[..whole], c, &b) }
    } else {
        lanes_plain(&xs[..whole], &ys[..whole], &ws[..whole], c, &b)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let sums = lanes_plain(&xs[..whole], &ys[..whole], &ws[..whole], c, &b);
    let [mut count, mut interior, mut err] = sums;
    // The points past the last whole set of lanes, into the first lane's sums.
    for m in whole..n {
        let (dx, dy) = (xs[m] - c.0, ys[m] - c.1);
        let d2 = dx * dx + dy * dy;
        if d2 >= b.lo2 && d2 <= b.hi2 {
            let e = d2.sqrt() - c.2;
            count[0] += ws[m];
            err[0] += e * e;
        } else if d2 < b.inner2 {
            interior[0] += ws[m];
        }
    }
    let sum = |a: [f64; LANES]| a.iter().sum::<f64>();
    (sum(count), sum(interior), sum(err))
}

/// Lanes of the vote's sums.
const LANES: usize = 4;

/// The vote's lane sums (count, interior, squared residuals) over points whose number is a
/// multiple of [`LANES`]: point k goes to lane k mod 4.
type LaneSums = [[f64; LANES]; 3];

/// [`lanes_plain`] in AVX2 registers, its four lanes the plain loop's four sums, so the two
/// give the same bits; chosen at run time so that the binary still runs on any x86-64. (The
/// compiler does not vectorise the plain loop: it keeps the selects as branches.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lanes_avx2(xs: &[f64], ys: &[f64], ws: &[f64], c: (f64, f64, f64), b: &VoteBounds) -> LaneSums {
    use std::arch::x86_64::*;
    let n = xs.len().min(ys.len()).min(ws.len()) / LANES * LANES;
    let (cx, cy, r) = (_mm256_set1_pd(c.0), _mm256_set1_pd(c.1), _mm256_set1_pd(c.2));
    let (lo2, hi2, inner2) = (
        _mm256_set1_pd(b.lo2),
        _mm256_set1_pd(b.hi2),
        _mm256_set1_pd(b.inner2),
    );
    let (mut count, mut interior, mut err) = (_mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd());
    let mut i = 0;
    while i < n {
        // SAFETY: i + 4 <= n <= the length of each slice.
        let (x, y, w) = unsafe {
            (
                _mm256_loadu_pd(xs.as_ptr().add(i)),
                _mm256_loadu_pd(ys.as_ptr().add(i)),
                _mm256_loadu_pd(ws.as_ptr().add(i)),
            )
        };
        let (dx, dy) = (_mm256_sub_pd(x, cx), _mm256_sub_pd(y, cy));
        let d2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
        let inlier = _mm256_and_pd(
            _mm256_cmp_pd::<_CMP_GE_OQ>(d2, lo2),
            _mm256_cmp_pd::<_CMP_LE_OQ>(d2, hi2),
        );
        let e = _mm256_sub_pd(_mm256_sqrt_pd(d2), r);
        count = _mm256_add_pd(count, _mm256_and_pd(inlier, w));
        err = _mm256_add_pd(err, _mm256_and_pd(inlier, _mm256_mul_pd(e, e)));
        interior = _mm256_add_pd(
            interior,
            _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d2, inner2), w),
        );
        i += LANES;
    }
    let lanes = |v: __m256d| {
        let mut a = [0.0f64; LANES];
        // SAFETY: `a` holds four f64.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        a
    };
    [lanes(count), lanes(interior), lanes(err)]
}

/// The vote's lane sums in plain code: branch-free selects, point k into lane k mod 4, the
/// order [`lanes_avx2`] adds in.
fn lanes_plain(xs: &[f64], ys: &[f64], ws: &[f64], c: (f64, f64, f64), b: &VoteBounds) -> LaneSums {
    let mut sums = [[0.0f64; LANES]; 3];
    for ((x, y), w) in xs
        .chunks_exact(LANES)
        .zip(ys.chunks_exact(LANES))
        .zip(ws.chunks_exact(LANES))
    {
        for l in 0..LANES {
            let (dx, dy) = (x[l] - c.0, y[l] - c.1);
            let d2 = dx * dx + dy * dy;
            let inlier = (d2 >= b.lo2) & (d2 <= b.hi2);
            let e = d2.sqrt() - c.2;
            sums[0][l] += if inlier { w[l] } else { 0.0 };
            sums[1][l] += if d2 < b.inner2 { w[l] } else { 0.0 };
            sums[2][l] += if inlier { e * e } else { 0.0 };
        }
    }
    sums
}

/// Squared bounds of a candidate's inlier annulus and of its interior disc (none when
/// r − 3 × threshold ≤ 0).
struct VoteBounds {
    lo2: f64,
    hi2: f64,
    inner2: f64,
}

impl VoteBounds {
    fn new(r: f64, threshold: f64) -> VoteBounds {
        let inner = r - 3.0 * threshold;
        let lo = (r - threshold).max(0.0);
        VoteBounds {
            lo2: lo * lo,
            hi2: (r + threshold) * (r + threshold),
            inner2: if inner > 0.0 { inner * inner } else { -1.0 },
        }
    }
}

/// Refits on the inliers of `c`, re-selects the inliers of the refined circle once and refits
/// again (weighted by `w` when given). Returns the circle and the final inliers' indices.
fn refit_inliers(
    p: &[[f64; 2]],
    w: Option<&[f64]>,
    c: (f64, f64, f64),
    threshold: f64,
) -> ((f64, f64, f64), Vec<usize>) {
    let mut circle = c;
    let mut inliers: Vec<usize> = Vec::new();
    for _ in 0..2 {
        inliers = (0..p.len())
            .filter(|&i| (norm(p[i][0] - circle.0, p[i][1] - circle.1) - circle.2).abs() <= threshold)
            .collect();
        if inliers.len() < 3 {
            break;
        }
        let pts: Vec<[f64; 2]> = inliers.iter().map(|&i| p[i]).collect();
        let ws: Option<Vec<f64>> = w.map(|w| inliers.iter().map(|&i| w[i]).collect());
        circle = geometric_refine_w(&pts, ws.as_deref(), circle).unwrap_or(circle);
    }
    (circle, inliers)
}

/// Fits a circle to 2D points with the chosen strategy.
pub fn fit_circle(points: &[[f64; 2]], how: &CircleFit) -> Result<Circle, FitError> {
    fit(points, None, how)
}

/// Fits a circle with a weight per point (e.g. [`intensity_weights`]): each point's squared
/// residual, moment or RANSAC vote counts by its weight, so weak returns — mixed pixels at a
/// stem's silhouette, leaves, twigs — pull the circle less. The quality figures stay unweighted.
pub fn fit_circle_weighted(
    points: &[[f64; 2]],
    weights: &[f64],
    how: &CircleFit,
) -> Result<Circle, FitError> {
    check_weights(points, weights)?;
    fit(points, Some(weights), how)
}

fn check_weights(points: &[[f64; 2]], weights: &[f64]) -> Result<(), FitError> {
    if weights.len() != points.len() {
        return Err(FitError::Degenerate(format!(
            "{} weights for {} points",
            weights.len(),
            points.len()
        )));
    }
    if weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
        return Err(FitError::Degenerate("a weight is negative or not finite".into()));
    }
    if weights.iter().filter(|w| **w > 0.0).count() < 3 {
        return Err(FitError::TooFewPoints {
            got: weights.iter().filter(|w| **w > 0.0).count(),
            need: 3,
        });
    }
    Ok(())
}

fn fit(points: &[[f64; 2]], w: Option<&[f64]>, how: &CircleFit) -> Result<Circle, FitError> {
    check(points)?;
    let (c, used): ((f64, f64, f64), std::borrow::Cow<'_, [[f64; 2]]>) = match how {
        CircleFit::Kasa => (kasa(points, w)?, points.into()),
        CircleFit::Pratt => (newton_fit(points, w, false)?, points.into()),
        CircleFit::Taubin => (newton_fit(points, w, true)?, points.into()),
        CircleFit::Geometric => {
            let start = newton_fit(points, w, false).or_else(|_| kasa(points, w))?;
            (geometric_refine_w(points, w, start)?, points.into())
        }
        CircleFit::Ransac(s) => {
            let (c, inl) = ransac(points, w, s)?;
            (c, inl.iter().map(|&i| points[i]).collect::<Vec<_>>().into())
        }
    };
    Ok(quality(&used, c))
}

/// Weights from return intensities: linear from 0.05 at the 5th percentile to 1 at the 95th,
/// clamped; so the scanner's gain and the file's scale do not matter. Non-finite intensities
/// weigh 0.05. All equal: all 1.
pub fn intensity_weights(intensity: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = intensity.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return vec![1.0; intensity.len()];
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((f * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    let (lo, hi) = (q(0.05), q(0.95));
    if !(hi > lo) {
        return vec![1.0; intensity.len()];
    }
    intensity
        .iter()
        .map(|x| {
            if x.is_finite() {
                (0.05 + 0.95 * (x - lo) / (hi - lo)).clamp(0.05, 1.0)
            } else {
                0.05
            }
        })
        .collect()
}

/// Quality measures of a circle over the points.
pub fn quality(p: &[[f64; 2]], (x, y, r): (f64, f64, f64)) -> Circle {
    let n = p.len();
    let mut se = 0.0;
    let (mut sc, mut ss) = (0.0, 0.0);
    let mut sectors = [false; 36];
    for q in p {
        let (dx, dy) = (q[0] - x, q[1] - y);
        let d = norm(dx, dy);
        se += (d - r).powi(2);
        let a = dy.atan2(dx);
        sc += a.cos();
        ss += a.sin();
        let k = (((a + std::f64::consts::PI) / std::f64::consts::TAU * 36.0) as usize).min(35);
        sectors[k] = true;
    }
    let rbar = (sc.hypot(ss) / n.max(1) as f64).clamp(1e-300, 1.0);
    // R²: the share of the points' spread about their mean that the circle explains (orthogonal
    // residuals against total scatter). Unlike the R² of the algebraic regression, it stays
    // meaningful for a full ring, where x² + y² has no variance to explain.
    let m = moments(p);
    let ss_tot = (m.xx + m.yy) * n as f64;
    let ss_res = se;
    Circle {
        x,
        y,
        r,
        rmse: (se / n.max(1) as f64).sqrt(),
        n,
        circular_sd: (-2.0 * rbar.ln()).sqrt(),
        arc_coverage: sectors.iter().filter(|&&s| s).count() as f64 / 36.0,
        r2: if ss_tot > 0.0 { 1.0 - ss_res / ss_tot } else { 0.0 },
    }
}

/// RANSAC on at most `max_points` of the points (an even stride through them), then the
/// inliers among *all* points refitted geometrically: the same answer as RANSAC on everything
/// for dense slices, at a fraction of the cost.
pub fn fit_circle_sampled(points: &[[f64; 2]], s: &Ransac, max_points: usize) -> Result<Circle, FitError> {
    sampled(points, None, s, max_points)
}

/// [`fit_circle_sampled`] with a weight per point, as [`fit_circle_weighted`].
pub fn fit_circle_sampled_weighted(
    points: &[[f64; 2]],
    weights: &[f64],
    s: &Ransac,
    max_points: usize,
) -> Result<Circle, FitError> {
    check_weights(points, weights)?;
    sampled(points, Some(weights), s, max_points)
}

fn sampled(
    points: &[[f64; 2]],
    w: Option<&[f64]>,
    s: &Ransac,
    max_points: usize,
) -> Result<Circle, FitError> {
    let how = CircleFit::Ransac(*s);
    if points.len() <= max_points {
        return fit(points, w, &how);
    }
    let step = points.len().div_ceil(max_points);
    let sub: Vec<[f64; 2]> = points.iter().step_by(step).copied().collect();
    let sub_w: Option<Vec<f64>> = w.map(|w| w.iter().step_by(step).copied().collect());
    let c = fit(&sub, sub_w.as_deref(), &how)?;
    let (circle, inliers) = refit_inliers(points, w, (c.x, c.y, c.r), s.threshold);
    if inliers.len() < 3 {
        return Err(FitError::TooFewPoints {
            got: inliers.len(),
            need: 3,
        });
    }
    let used: Vec<[f64; 2]> = inliers.iter().map(|&i| points[i]).collect();
    Ok(quality(&used, circle))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arc(cx: f64, cy: f64, r: f64, a0: f64, a1: f64, n: usize, noise: f64) -> Vec<[f64; 2]> {
        let mut s = 12345u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        (0..n)
            .map(|i| {
                let a = a0 + (a1 - a0) * i as f64 / (n - 1) as f64;
                let rr = r + noise * rnd();
                [cx + rr * a.cos(), cy + rr * a.sin()]
            })
            .collect()
    }

    #[test]
    fn the_simd_vote_gives_the_plain_loops_bits() {
        // Odd length (a tail past the lanes), outliers inside and outside, uneven weights.
        let mut p = arc(3.0, -2.0, 0.2, 0.0, 3.0, 203, 0.02);
        p.extend(arc(3.0, -2.0, 0.05, 0.0, 6.0, 17, 0.01));
        let xs: Vec<f64> = p.iter().map(|q| q[0]).collect();
        let ys: Vec<f64> = p.iter().map(|q| q[1]).collect();
        let ws: Vec<f64> = (0..p.len()).map(|i| 0.05 + (i % 7) as f64 / 7.0).collect();
        let whole = p.len() / LANES * LANES;
        let (xw, yw, ww) = (&xs[..whole], &ys[..whole], &ws[..whole]);
        for c in [(3.0, -2.0, 0.2), (3.01, -1.99, 0.21), (2.9, -2.1, 0.02)] {
            let b = VoteBounds::new(c.2, 0.015);
            let plain = lanes_plain(xw, yw, ww, c, &b);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, checked just above.
                let fast = unsafe { lanes_avx2(xw, yw, ww, c, &b) };
                let bits = |s: LaneSums| s.map(|l| l.map(f64::to_bits));
                assert_eq!(bits(plain), bits(fast), "{plain:?} {fast:?}");
            }
        }
        let on_it = vote(&xs, &ys, &ws, (3.0, -2.0, 0.2), 0.015);
        assert!(on_it.0 > 0.0 && on_it.1 > 0.0 && on_it.2 > 0.0, "{on_it:?}");
    }

    #[test]
    fn exact_circle_all_methods() {
        let p = arc(500_000.0, 5_000_000.0, 0.2, 0.0, 6.2, 100, 0.0);
        for how in [
            CircleFit::Kasa,
            CircleFit::Pratt,
            CircleFit::Taubin,
            CircleFit::Geometric,
            CircleFit::Ransac(Ransac::default()),
        ] {
            let c = fit_circle(&p, &how).unwrap();
            assert!((c.r - 0.2).abs() < 1e-6, "{how:?}: {}", c.r);
            assert!(
                (c.x - 500_000.0).abs() < 1e-6 && (c.y - 5_000_000.0).abs() < 1e-6,
                "{how:?}"
            );
            assert!(c.rmse < 1e-6 && c.r2 > 0.999 && c.circular_sd > 2.0 && c.arc_coverage > 0.95);
        }
    }

    #[test]
    fn half_arc_with_noise_geometric_is_unbiased() {
        let p = arc(1.0, 2.0, 0.15, 0.0, 3.1, 400, 0.006);
        let g = fit_circle(&p, &CircleFit::Geometric).unwrap();
        assert!((g.r - 0.15).abs() < 0.002, "{}", g.r);
        assert!(g.arc_coverage > 0.45 && g.arc_coverage < 0.56);
    }

    #[test]
    fn ransac_ignores_outliers() {
        let mut p = arc(0.0, 0.0, 0.3, 0.0, 4.0, 200, 0.004);
        for i in 0..80 {
            p.push([0.5 + i as f64 * 0.01, 0.1 + (i % 5) as f64 * 0.03]);
        }
        let c = fit_circle(&p, &CircleFit::Ransac(Ransac::default())).unwrap();
        assert!((c.r - 0.3).abs() < 0.005, "{}", c.r);
        assert!(c.n >= 190 && c.n <= 205);
    }

    #[test]
    fn degenerate_inputs() {
        assert!(matches!(
            fit_circle(&[[0.0, 0.0], [1.0, 1.0]], &CircleFit::Pratt),
            Err(FitError::TooFewPoints { .. })
        ));
        let line: Vec<[f64; 2]> = (0..10).map(|i| [i as f64, 2.0 * i as f64]).collect();
        for how in [
            CircleFit::Kasa,
            CircleFit::Pratt,
            CircleFit::Geometric,
            CircleFit::Ransac(Ransac::default()),
        ] {
            let r = fit_circle(&line, &how);
            assert!(r.is_err() || r.unwrap().r > 1e3, "{how:?}");
        }
        assert!(matches!(
            fit_circle(&[[0.0, 0.0], [1.0, f64::NAN], [0.0, 1.0]], &CircleFit::Pratt),
            Err(FitError::NonFinite)
        ));
        let same = vec![[1.0, 1.0]; 10];
        assert!(fit_circle(&same, &CircleFit::Pratt).is_err());
    }

    #[test]
    fn weak_returns_pull_a_weighted_fit_less() {
        // A half ring of strong returns, r = 0.2 m, and weak mixed-pixel returns 2.5 cm behind
        // it (inside the RANSAC band of 3 cm, so every strategy sees them).
        let mut p = arc(0.0, 0.0, 0.2, 0.0, 3.1, 200, 0.002);
        let mut intensity = vec![3000.0; p.len()];
        for q in arc(0.0, 0.0, 0.225, 0.2, 2.9, 120, 0.002) {
            p.push(q);
            intensity.push(300.0);
        }
        let w = intensity_weights(&intensity);
        assert!((w[0] - 1.0).abs() < 1e-12 && (w[p.len() - 1] - 0.05).abs() < 1e-12);
        let ransac = CircleFit::Ransac(Ransac {
            threshold: 0.03,
            ..Ransac::default()
        });
        for how in [
            CircleFit::Kasa,
            CircleFit::Pratt,
            CircleFit::Taubin,
            CircleFit::Geometric,
            ransac,
        ] {
            let plain = fit_circle(&p, &how).unwrap();
            let weighted = fit_circle_weighted(&p, &w, &how).unwrap();
            // Unweighted 2.3 (Kåsa) to 6.5 mm (Pratt) too large; weighted within 0.4 mm.
            let (e_plain, e_weighted) = ((plain.r - 0.2).abs(), (weighted.r - 0.2).abs());
            assert!(
                e_plain > 0.002 && e_weighted < 0.001 && e_weighted < e_plain / 3.0,
                "{how:?}: r {} unweighted, {} weighted",
                plain.r,
                weighted.r
            );
        }
        let CircleFit::Ransac(s) = ransac else {
            unreachable!()
        };
        let sampled = fit_circle_sampled_weighted(&p, &w, &s, 100).unwrap();
        assert!((sampled.r - 0.2).abs() < 0.001, "{}", sampled.r);
        // Equal weights give the unweighted answer.
        let ones = vec![1.0; p.len()];
        let a = fit_circle(&p, &CircleFit::Geometric).unwrap();
        let b = fit_circle_weighted(&p, &ones, &CircleFit::Geometric).unwrap();
        assert!((a.r - b.r).abs() < 1e-12 && (a.x - b.x).abs() < 1e-12);
        // Bad weights are refused, not fitted.
        assert!(fit_circle_weighted(&p, &ones[1..], &CircleFit::Pratt).is_err());
        let mut nan = ones.clone();
        nan[3] = f64::NAN;
        assert!(fit_circle_weighted(&p, &nan, &CircleFit::Pratt).is_err());
        let mut zero = vec![0.0; p.len()];
        zero[0] = 1.0;
        assert!(matches!(
            fit_circle_weighted(&p, &zero, &CircleFit::Pratt),
            Err(FitError::TooFewPoints { got: 1, need: 3 })
        ));
        // Constant or missing intensities weigh all points alike.
        assert_eq!(intensity_weights(&[5.0; 4]), vec![1.0; 4]);
        assert_eq!(intensity_weights(&[f64::NAN, 1.0, 2.0])[0], 0.05);
    }

    #[test]
    fn through_three_points() {
        let (x, y, r) = circle_through([1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]).unwrap();
        assert!(x.abs() < 1e-12 && y.abs() < 1e-12 && (r - 1.0).abs() < 1e-12);
        assert!(circle_through([0.0, 0.0], [1.0, 1.0], [2.0, 2.0]).is_none());
    }
}
