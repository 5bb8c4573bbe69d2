//! Registration: `register(&reference, &moving, &Icp{..})` finds the rigid (optionally scaled)
//! transform that maps the moving cloud onto the reference, by Iterative Closest Point (Besl &
//! McKay 1992; point-to-plane: Chen & Medioni 1992; scale: Umeyama 1991).
//!
//! Both clouds are moved into a frame centred on the reference before any arithmetic, so UTM-
//! sized coordinates lose nothing; the transform returned maps the moving cloud's own
//! coordinates onto the reference's.

mod coarse;
pub use coarse::{coarse_align, Coarse, CoarseAlignment, CoarseError, Keypoints};

use crate::index::KdTree;
use crate::linalg::{self, horn_rotation, mat_vec, scatter, solve6, Mat3};
use rayon::prelude::*;
use serde::Serialize;

/// Error metric of the ICP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum IcpMetric {
    PointToPoint,
    PointToPlane,
}

/// ICP settings; the defaults follow the orchard study's CloudCompare runs where it gave them
/// (500 000 sampled points, RMS change 1e-7).
#[derive(Clone, Debug, PartialEq)]
pub struct Icp {
    pub metric: IcpMetric,
    /// Also estimate a uniform scale (Umeyama); point-to-point only.
    pub scale: bool,
    /// Pairs farther apart than this are not correspondences (m).
    pub max_distance_m: f64,
    /// Moving points used per iteration (a seeded random sample).
    pub sample: usize,
    /// Stop when the RMS error changes by less than this (m).
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Neighbours for the reference's normals (point-to-plane).
    pub normal_k: usize,
    /// Start by moving the moving cloud's centroid onto the reference's.
    pub centroid_init: bool,
    /// Start from this transform (row-major 4×4, moving → reference, the clouds' own
    /// coordinates), e.g. [`coarse_align`]'s; overrides `centroid_init`.
    pub initial: Option<[[f64; 4]; 4]>,
    pub seed: u64,
}

impl Default for Icp {
    fn default() -> Self {
        Icp {
            metric: IcpMetric::PointToPoint,
            scale: false,
            max_distance_m: 1.0,
            sample: 500_000,
            tolerance: 1e-7,
            max_iterations: 100,
            normal_k: 12,
            centroid_init: false,
            initial: None,
            seed: 1,
        }
    }
}

/// The result: the 4×4 transform (row-major) mapping moving → reference, the RMS distance of
/// the correspondences, the fraction of sampled moving points with a correspondence.
#[derive(Clone, Debug, Serialize)]
pub struct Registration {
    pub transform: [[f64; 4]; 4],
    pub rmse_m: f64,
    pub overlap: f64,
    pub iterations: usize,
    pub converged: bool,
    pub scale: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegisterError {
    #[error("the {0} cloud has {1} points; ICP needs at least 3")]
    TooFewPoints(&'static str, usize),
    #[error("no correspondences within {0} m: are the clouds overlapping? (try --init features, --init centroid or a larger --max-distance)")]
    NoOverlap(f64),
    #[error("{0}")]
    Parameter(String),
}

/// A similarity transform x ↦ s·R·x + t.
#[derive(Clone, Copy, Debug)]
struct Sim3 {
    r: Mat3,
    s: f64,
    t: [f64; 3],
}

impl Sim3 {
    fn identity() -> Sim3 {
        Sim3 {
            r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            s: 1.0,
            t: [0.0; 3],
        }
    }
    fn apply(&self, p: &[f64; 3]) -> [f64; 3] {
        let q = mat_vec(&self.r, p);
        [
            self.s * q[0] + self.t[0],
            self.s * q[1] + self.t[1],
            self.s * q[2] + self.t[2],
        ]
    }
    /// self ∘ other
    fn after(&self, o: &Sim3) -> Sim3 {
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| self.r[i][k] * o.r[k][j]).sum();
            }
        }
        let t = self.apply(&o.t);
        Sim3 {
            r,
            s: self.s * o.s,
            t,
        }
    }
}

/// Unit normals of the reference by PCA of the k nearest neighbours.
fn normals(tree: &KdTree<3>, pts: &[[f64; 3]], k: usize) -> Vec<[f64; 3]> {
    pts.par_iter()
        .map(|p| {
            let nn: Vec<usize> = tree.knn(p, k.max(3)).into_iter().map(|x| x.0).collect();
            let c = scatter(pts, &nn);
            linalg::smallest_eigenvector(&c)
        })
        .collect()
}

/// Registers `moving` onto `reference`.
pub fn register(reference: &[[f64; 3]], moving: &[[f64; 3]], p: &Icp) -> Result<Registration, RegisterError> {
    if reference.len() < 3 {
        return Err(RegisterError::TooFewPoints("reference", reference.len()));
    }
    if moving.len() < 3 {
        return Err(RegisterError::TooFewPoints("moving", moving.len()));
    }
    if !(p.max_distance_m > 0.0) || p.sample < 3 || p.max_iterations == 0 || !(p.tolerance >= 0.0) {
        return Err(RegisterError::Parameter(
            "ICP needs max distance > 0, a sample of ≥ 3 points, ≥ 1 iteration and a tolerance ≥ 0".into(),
        ));
    }
    // The centred frame: the reference's centroid at the origin.
    let n = reference.len() as f64;
    let mut c = [0.0; 3];
    for q in reference {
        for a in 0..3 {
            c[a] += q[a] / n;
        }
    }
    let shift = |q: &[f64; 3]| [q[0] - c[0], q[1] - c[1], q[2] - c[2]];
    let refc: Vec<[f64; 3]> = reference.iter().map(shift).collect();
    // A seeded sample of the moving cloud (a partial Fisher–Yates shuffle).
    let mut idx: Vec<usize> = (0..moving.len()).collect();
    if moving.len() > p.sample {
        let mut rng = crate::rng::Stream::new(p.seed);
        for i in 0..p.sample {
            let j = i + ((rng.uniform() * (moving.len() - i) as f64) as usize).min(moving.len() - i - 1);
            idx.swap(i, j);
        }
        idx.truncate(p.sample);
    }
    let movc: Vec<[f64; 3]> = idx.iter().map(|&i| shift(&moving[i])).collect();
    let tree = KdTree::build(&refc);
    let nrm = if p.metric == IcpMetric::PointToPlane {
        normals(&tree, &refc, p.normal_k)
    } else {
        Vec::new()
    };
    let mut tf = Sim3::identity();
    if p.centroid_init {
        let m = movc.len() as f64;
        let mut cm = [0.0; 3];
        for q in &movc {
            for a in 0..3 {
                cm[a] += q[a] / m;
            }
        }
        tf.t = [-cm[0], -cm[1], -cm[2]];
    }
    if let Some(m) = &p.initial {
        // In the centred frame: q' = R (q' + c) + t − c = R q' + (R c + t − c).
        let r = [
            [m[0][0], m[0][1], m[0][2]],
            [m[1][0], m[1][1], m[1][2]],
            [m[2][0], m[2][1], m[2][2]],
        ];
        let s = linalg::det3(&r).cbrt();
        let rn = r.map(|row| row.map(|v| v / s));
        let rc = mat_vec(&r, &c);
        tf = Sim3 {
            r: rn,
            s,
            t: [
                rc[0] + m[0][3] - c[0],
                rc[1] + m[1][3] - c[1],
                rc[2] + m[2][3] - c[2],
            ],
        };
    }
    let max2 = p.max_distance_m * p.max_distance_m;
    let mut prev = f64::INFINITY;
    let (mut rmse, mut overlap, mut iterations, mut converged) = (f64::NAN, 0.0, 0, false);
    for it in 0..p.max_iterations {
        iterations = it + 1;
        let moved: Vec<[f64; 3]> = movc.par_iter().map(|q| tf.apply(q)).collect();
        let pairs: Vec<(usize, usize, f64)> = moved
            .par_iter()
            .enumerate()
            .filter_map(|(i, q)| {
                let (j, d) = tree.nearest(q)?;
                (d * d <= max2).then_some((i, j, d))
            })
            .collect();
        if pairs.len() < 3 {
            return Err(RegisterError::NoOverlap(p.max_distance_m));
        }
        rmse = (pairs.iter().map(|x| x.2 * x.2).sum::<f64>() / pairs.len() as f64).sqrt();
        overlap = pairs.len() as f64 / movc.len() as f64;
        if (prev - rmse).abs() < p.tolerance {
            converged = true;
            break;
        }
        prev = rmse;
        let step = match p.metric {
            IcpMetric::PointToPoint => {
                let a: Vec<[f64; 3]> = pairs.iter().map(|x| moved[x.0]).collect();
                let b: Vec<[f64; 3]> = pairs.iter().map(|x| refc[x.1]).collect();
                horn_rotation(&a, &b, p.scale).map(|(r, s, t)| Sim3 { r, s, t })
            }
            IcpMetric::PointToPlane => {
                // Minimise Σ ((R q + t − r)·n)² linearised about the identity: x = (ω, t).
                let mut ata = [[0.0; 6]; 6];
                let mut atb = [0.0; 6];
                for &(i, j, _) in &pairs {
                    let (q, r, nn) = (moved[i], refc[j], nrm[j]);
                    let cr = [
                        q[1] * nn[2] - q[2] * nn[1],
                        q[2] * nn[0] - q[0] * nn[2],
                        q[0] * nn[1] - q[1] * nn[0],
                    ];
                    let row = [cr[0], cr[1], cr[2], nn[0], nn[1], nn[2]];
                    let e = (r[0] - q[0]) * nn[0] + (r[1] - q[1]) * nn[1] + (r[2] - q[2]) * nn[2];
                    for a in 0..6 {
                        atb[a] += row[a] * e;
                        for b in 0..6 {
                            ata[a][b] += row[a] * row[b];
                        }
                    }
                }
                solve6(ata, atb).map(|x| Sim3 {
                    r: linalg::rotation_from_axis_angle([x[0], x[1], x[2]]),
                    s: 1.0,
                    t: [x[3], x[4], x[5]],
                })
            }
        };
        let Some(step) = step else {
            break;
        };
        tf = step.after(&tf);
    }
    // Back to the clouds' own coordinates: T = S(c) · tf · S(−c).
    let out = Sim3 {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        s: 1.0,
        t: c,
    }
    .after(&tf)
    .after(&Sim3 {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        s: 1.0,
        t: [-c[0], -c[1], -c[2]],
    });
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = out.s * out.r[i][j];
        }
        m[i][3] = out.t[i];
    }
    m[3][3] = 1.0;
    Ok(Registration {
        transform: m,
        rmse_m: rmse,
        overlap,
        iterations,
        converged,
        scale: out.s,
    })
}

/// Applies a row-major 4×4 transform to a point.
pub fn transform_point(m: &[[f64; 4]; 4], p: &[f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    }
    out
}

#[cfg(test)]
mod tests;
