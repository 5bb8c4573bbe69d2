//! The small dense linear algebra of registration and local shape: neighbourhood scatter,
//! symmetric eigenproblems by Jacobi rotations, Horn's quaternion solution of absolute
//! orientation, a 6×6 solve, Rodrigues' formula.

pub type Mat3 = [[f64; 3]; 3];

pub fn mat_vec(m: &Mat3, p: &[f64; 3]) -> [f64; 3] {
    [
        m[0][0] * p[0] + m[0][1] * p[1] + m[0][2] * p[2],
        m[1][0] * p[0] + m[1][1] * p[1] + m[1][2] * p[2],
        m[2][0] * p[0] + m[2][1] * p[1] + m[2][2] * p[2],
    ]
}

/// Eigen-decomposition of a symmetric N×N matrix by cyclic Jacobi rotations: (eigenvalues,
/// eigenvectors as columns).
fn jacobi<const N: usize>(mut a: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut v = [[0.0; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..60 {
        let off: f64 = (0..N)
            .flat_map(|i| (0..N).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..N {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..N {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for k in 0..N {
                    let (vkp, vkq) = (v[k][p], v[k][q]);
                    v[k][p] = c * vkp - s * vkq;
                    v[k][q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut w = [0.0; N];
    for i in 0..N {
        w[i] = a[i][i];
    }
    (w, v)
}

/// Determinant of a 3×3 matrix.
pub fn det3(m: &Mat3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The scatter (covariance, divided by n) of the points `idx` of `points` about their mean.
pub fn scatter(points: &[[f64; 3]], idx: &[usize]) -> Mat3 {
    let n = idx.len().max(1) as f64;
    let mut m = [0.0; 3];
    for &i in idx {
        for k in 0..3 {
            m[k] += points[i][k] / n;
        }
    }
    let mut c = [[0.0; 3]; 3];
    for &i in idx {
        let d = [points[i][0] - m[0], points[i][1] - m[1], points[i][2] - m[2]];
        for a in 0..3 {
            for b in 0..3 {
                c[a][b] += d[a] * d[b] / n;
            }
        }
    }
    c
}

/// Eigenvalues of a symmetric 3×3 matrix, largest first.
pub fn eigenvalues3(c: &Mat3) -> [f64; 3] {
    let (mut w, _) = jacobi(*c);
    w.sort_by(|a, b| b.total_cmp(a));
    w
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix (a surface normal
/// from a neighbourhood's scatter matrix).
pub fn smallest_eigenvector(c: &Mat3) -> [f64; 3] {
    let (w, v) = jacobi(*c);
    let k = (0..3).min_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap_or(0);
    let n = [v[0][k], v[1][k], v[2][k]];
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if l > 0.0 {
        [n[0] / l, n[1] / l, n[2] / l]
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// The rotation, scale (1 unless `scale`) and translation taking points `a` onto `b` in the
/// least-squares sense (Horn 1987, quaternions; scale as Umeyama 1991).
pub fn horn_rotation(a: &[[f64; 3]], b: &[[f64; 3]], scale: bool) -> Option<(Mat3, f64, [f64; 3])> {
    let n = a.len();
    if n < 3 || b.len() != n {
        return None;
    }
    let mut ca = [0.0; 3];
    let mut cb = [0.0; 3];
    for (p, q) in a.iter().zip(b) {
        for k in 0..3 {
            ca[k] += p[k] / n as f64;
            cb[k] += q[k] / n as f64;
        }
    }
    let mut s = [[0.0; 3]; 3];
    let mut var_a = 0.0;
    for (p, q) in a.iter().zip(b) {
        let pa = [p[0] - ca[0], p[1] - ca[1], p[2] - ca[2]];
        let qb = [q[0] - cb[0], q[1] - cb[1], q[2] - cb[2]];
        var_a += pa[0] * pa[0] + pa[1] * pa[1] + pa[2] * pa[2];
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += pa[i] * qb[j];
            }
        }
    }
    let (sxx, sxy, sxz) = (s[0][0], s[0][1], s[0][2]);
    let (syx, syy, syz) = (s[1][0], s[1][1], s[1][2]);
    let (szx, szy, szz) = (s[2][0], s[2][1], s[2][2]);
    let nmat = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (w, v) = jacobi(nmat);
    let k = (0..4).max_by(|&x, &y| w[x].total_cmp(&w[y]))?;
    let (q0, qx, qy, qz) = (v[0][k], v[1][k], v[2][k], v[3][k]);
    let r = [
        [
            q0 * q0 + qx * qx - qy * qy - qz * qz,
            2.0 * (qx * qy - q0 * qz),
            2.0 * (qx * qz + q0 * qy),
        ],
        [
            2.0 * (qy * qx + q0 * qz),
            q0 * q0 - qx * qx + qy * qy - qz * qz,
            2.0 * (qy * qz - q0 * qx),
        ],
        [
            2.0 * (qz * qx - q0 * qy),
            2.0 * (qz * qy + q0 * qx),
            q0 * q0 - qx * qx - qy * qy + qz * qz,
        ],
    ];
    let sc = if scale && var_a > 0.0 {
        // Σ b'·(R a') / Σ |a'|²
        let mut num = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                num += r[j][i] * s[i][j];
            }
        }
        num / var_a
    } else {
        1.0
    };
    let rc = mat_vec(&r, &ca);
    let t = [cb[0] - sc * rc[0], cb[1] - sc * rc[1], cb[2] - sc * rc[2]];
    if !t.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some((r, sc, t))
}

/// The mean direction of 2D offsets (from a stem's axis, a circle's centre), and the length of
/// the mean of their unit vectors (1 when all point one way, near 0 for offsets all around): the
/// side a scanner saw and how one-sided the view was. `None` without offsets or with a zero mean.
pub(crate) fn mean_direction(offsets: impl IntoIterator<Item = [f64; 2]>) -> Option<([f64; 2], f64)> {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for [dx, dy] in offsets {
        let len = dx.hypot(dy);
        if len > 1e-12 {
            sx += dx / len;
            sy += dy / len;
        }
        n += 1;
    }
    let r = sx.hypot(sy);
    (n > 0 && r > 0.0).then(|| ([sx / r, sy / r], r / n as f64))
}

/// Solves the 6×6 system A x = b by Gaussian elimination with partial pivoting; `None` when a
/// pivot falls below 1e-12.
pub fn solve6(a: [[f64; 6]; 6], b: [f64; 6]) -> Option<[f64; 6]> {
    let x = eliminate(a.concat(), b.to_vec(), 6, 1e-12)?;
    let mut out = [0.0; 6];
    out.copy_from_slice(&x);
    Some(out)
}

/// Solves the n×n system A x = b (A row-major) by Gaussian elimination with partial pivoting;
/// `None` when A is singular or the solution is not finite.
pub fn solve_dense(a: Vec<f64>, b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    if a.len() != n * n || b.len() != n {
        return None;
    }
    eliminate(a, b, n, 1e-300).filter(|x| x.iter().all(|v| v.is_finite()))
}

/// Gaussian elimination with partial pivoting; `None` when a pivot's magnitude is below
/// `min_pivot` (or NaN).
fn eliminate(mut a: Vec<f64>, mut b: Vec<f64>, n: usize, min_pivot: f64) -> Option<Vec<f64>> {
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))?;
        if !(a[p * n + c].abs() >= min_pivot) {
            return None;
        }
        if p != c {
            for k in 0..n {
                a.swap(c * n + k, p * n + k);
            }
            b.swap(c, p);
        }
        for r in c + 1..n {
            let f = a[r * n + c] / a[c * n + c];
            if f == 0.0 {
                continue;
            }
            for k in c..n {
                a[r * n + k] -= f * a[c * n + k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r * n + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * n + r];
    }
    Some(x)
}

/// Rotation matrix of the rotation vector `w` (axis × angle), by Rodrigues' formula.
pub fn rotation_from_axis_angle(w: [f64; 3]) -> Mat3 {
    let th = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if th < 1e-15 {
        return [[1.0, -w[2], w[1]], [w[2], 1.0, -w[0]], [-w[1], w[0], 1.0]];
    }
    let k = [w[0] / th, w[1] / th, w[2] / th];
    let (s, c) = th.sin_cos();
    let v = 1.0 - c;
    [
        [
            c + k[0] * k[0] * v,
            k[0] * k[1] * v - k[2] * s,
            k[0] * k[2] * v + k[1] * s,
        ],
        [
            k[1] * k[0] * v + k[2] * s,
            c + k[1] * k[1] * v,
            k[1] * k[2] * v - k[0] * s,
        ],
        [
            k[2] * k[0] * v - k[1] * s,
            k[2] * k[1] * v + k[0] * s,
            c + k[2] * k[2] * v,
        ],
    ]
}

/// A rigid 2D transform: p ↦ R(theta) · p + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid2 {
    pub theta: f64,
    pub t: [f64; 2],
}

impl Rigid2 {
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [c * p[0] - s * p[1] + self.t[0], s * p[0] + c * p[1] + self.t[1]]
    }
}

/// Least-squares rigid transform (Kabsch in 2D) taking `a[i]` onto `b[i]`, weighted.
pub fn kabsch2(a: &[[f64; 2]], b: &[[f64; 2]], w: &[f64]) -> Option<Rigid2> {
    let sw: f64 = w.iter().sum();
    if a.len() < 2 || !(sw > 0.0) {
        return None;
    }
    let mut ca = [0.0; 2];
    let mut cb = [0.0; 2];
    for ((p, q), wi) in a.iter().zip(b).zip(w) {
        for k in 0..2 {
            ca[k] += wi * p[k] / sw;
            cb[k] += wi * q[k] / sw;
        }
    }
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for ((p, q), wi) in a.iter().zip(b).zip(w) {
        let (px, py) = (p[0] - ca[0], p[1] - ca[1]);
        let (qx, qy) = (q[0] - cb[0], q[1] - cb[1]);
        sxx += wi * (px * qx + py * qy);
        sxy += wi * (px * qy - py * qx);
    }
    if sxx == 0.0 && sxy == 0.0 {
        return None;
    }
    let theta = sxy.atan2(sxx);
    let (s, c) = theta.sin_cos();
    Some(Rigid2 {
        theta,
        t: [cb[0] - (c * ca[0] - s * ca[1]), cb[1] - (s * ca[0] + c * ca[1])],
    })
}
