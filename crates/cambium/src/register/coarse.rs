//! Coarse alignment of two levelled clouds far apart (different dates, sensors, local frames):
//! `coarse_align(&reference, &moving, &Coarse{..})` finds the heading and the shift that
//! bring the moving cloud close enough for ICP to finish the job.
//!
//! LiDAR clouds of forests and orchards are levelled (z is up: IMU, SLAM gravity, a levelled
//! tripod), so only four of the six degrees of freedom are unknown. Both clouds give keypoints
//! where a feature stands up from the ground — stems (cells where points rise without a gap
//! through a band above the ground) for clouds from below the canopy, treetops (local maxima
//! of height above the ground) for clouds from above; every pair of a reference and a moving
//! keypoint then votes, for each heading, for the shift that would superpose them. The
//! heading and shift with most votes is refined by least squares on the keypoints it pairs;
//! the vertical shift is the median of the ground differences under the pairs. The best
//! answer is reported with the runner-up's support, so an ambiguous scene (a regular orchard
//! grid repeats itself) says so instead of passing a wrong start to ICP.

use crate::index::KdTree;
use crate::linalg::{kabsch2, Rigid2};
use rayon::prelude::*;
use serde::Serialize;

/// What the keypoints are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Keypoints {
    /// Stems, for clouds from below the canopy (TLS, MLS, backpacks): cells where points rise
    /// without a gap through a band above the ground — trunks, posts — the same from every
    /// viewpoint, where crowns seen from below are not.
    Stems {
        /// Raster cell (m).
        cell_m: f64,
        /// A keypoint is the best cell within this radius (m).
        window_m: f64,
        /// The band above the ground (m), cut in 0.2 m layers.
        band: (f64, f64),
        /// Fewest occupied layers.
        min_layers: u32,
    },
    /// Treetops, for clouds from above (ALS, UAV): local maxima of height above the ground.
    Tops {
        cell_m: f64,
        window_m: f64,
        /// Keypoints stand at least this high above their ground (m).
        min_height_m: f64,
    },
}

impl Keypoints {
    pub fn stems() -> Keypoints {
        Keypoints::Stems {
            cell_m: 0.25,
            window_m: 1.0,
            band: (0.3, 3.1),
            min_layers: 9,
        }
    }
    pub fn tops() -> Keypoints {
        Keypoints::Tops {
            cell_m: 0.5,
            window_m: 2.5,
            min_height_m: 1.0,
        }
    }
    fn cell_window(&self) -> (f64, f64) {
        match *self {
            Keypoints::Stems { cell_m, window_m, .. } | Keypoints::Tops { cell_m, window_m, .. } => {
                (cell_m, window_m)
            }
        }
    }
}

/// Settings of the coarse alignment.
#[derive(Clone, Debug, PartialEq)]
pub struct Coarse {
    pub keypoints: Keypoints,
    /// The ground under a cell is the lowest point within this radius (m).
    pub ground_window_m: f64,
    /// Strongest keypoints kept per cloud.
    pub max_keypoints: usize,
    /// Two keypoints pair when they fall within this distance after alignment (m).
    pub tolerance_m: f64,
    /// Heading step (degrees); finer when the keypoints spread wider than tolerance / step.
    pub yaw_step_deg: f64,
    /// Fewest paired keypoints for an answer.
    pub min_pairs: usize,
}

impl Default for Coarse {
    fn default() -> Self {
        Coarse {
            keypoints: Keypoints::stems(),
            ground_window_m: 2.5,
            max_keypoints: 300,
            tolerance_m: 0.75,
            yaw_step_deg: 1.0,
            min_pairs: 4,
        }
    }
}

/// The coarse answer: the 4×4 transform (row-major, moving → reference, in the clouds' own
/// coordinates), the heading, the keypoints paired, and the runner-up's pairs.
#[derive(Clone, Debug, Serialize)]
pub struct CoarseAlignment {
    pub transform: [[f64; 4]; 4],
    pub yaw_deg: f64,
    pub pairs: usize,
    pub rmse_m: f64,
    /// Pairs of the best answer at another pose (≥ 5° or ≥ 2 tolerances away).
    pub runner_up_pairs: usize,
    pub keypoints_reference: usize,
    pub keypoints_moving: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoarseError {
    #[error("the {0} cloud has {1} keypoints; at least {2} are needed (try the other --keypoints)")]
    FewKeypoints(&'static str, usize, usize),
    #[error("no heading and shift pairs {0} keypoints (best: {1}); do the clouds overlap?")]
    NoMatch(usize, usize),
    #[error("the {0} cloud spans {1:.0} m: a {2} m raster would have too many cells")]
    TooLarge(&'static str, f64, f64),
    #[error("{0}")]
    Parameter(String),
}

/// A keypoint in a cloud's own frame, minus the frame's offset.
#[derive(Clone, Copy, Debug)]
struct Key {
    x: f64,
    y: f64,
    ground: f64,
}

const MAX_CELLS: usize = 50_000_000;

/// The keypoints of a cloud, strongest first.
fn keypoints(
    pts: &[[f64; 3]],
    off: [f64; 3],
    c: &Coarse,
    which: &'static str,
) -> Result<Vec<Key>, CoarseError> {
    let (cell, window) = c.keypoints.cell_window();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let finite = || pts.iter().filter(|p| p.iter().all(|v| v.is_finite()));
    for p in finite() {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k] - off[k]);
            hi[k] = hi[k].max(p[k] - off[k]);
        }
    }
    if !(lo[0] <= hi[0]) {
        return Ok(Vec::new());
    }
    let nx = ((hi[0] - lo[0]) / cell) as usize + 1;
    let ny = ((hi[1] - lo[1]) / cell) as usize + 1;
    if nx.saturating_mul(ny) > MAX_CELLS {
        return Err(CoarseError::TooLarge(
            which,
            (hi[0] - lo[0]).max(hi[1] - lo[1]),
            cell,
        ));
    }
    let cell_of = |p: &[f64; 3]| {
        let i = ((p[0] - off[0] - lo[0]) / cell) as usize;
        let j = ((p[1] - off[1] - lo[1]) / cell) as usize;
        j.min(ny - 1) * nx + i.min(nx - 1)
    };
    let mut top = vec![f64::NEG_INFINITY; nx * ny];
    let mut top_xy = vec![[0.0; 2]; nx * ny];
    let mut bottom = vec![f64::INFINITY; nx * ny];
    for p in finite() {
        let k = cell_of(p);
        let z = p[2] - off[2];
        if z > top[k] {
            top[k] = z;
            top_xy[k] = [p[0] - off[0], p[1] - off[1]];
        }
        bottom[k] = bottom[k].min(z);
    }
    let disc = |radius: f64| -> Vec<(isize, isize)> {
        let w = (radius / cell).ceil() as isize;
        (-w..=w)
            .flat_map(|dj| (-w..=w).map(move |di| (di, dj)))
            .filter(|&(di, dj)| ((di * di + dj * dj) as f64).sqrt() * cell <= radius)
            .collect()
    };
    // The cells of a disc around cell k (no allocation: this runs for every cell).
    fn neighbours(k: usize, d: &[(isize, isize)], nx: usize, ny: usize) -> impl Iterator<Item = usize> + '_ {
        let (i, j) = ((k % nx) as isize, (k / nx) as isize);
        d.iter().filter_map(move |&(di, dj)| {
            let (a, b) = (i + di, j + dj);
            (a >= 0 && b >= 0 && a < nx as isize && b < ny as isize).then(|| b as usize * nx + a as usize)
        })
    }
    let gdisc = disc(c.ground_window_m.max(cell));
    let ground: Vec<f64> = (0..nx * ny)
        .into_par_iter()
        .map(|k| {
            if !top[k].is_finite() {
                return f64::INFINITY;
            }
            neighbours(k, &gdisc, nx, ny)
                .map(|kk| bottom[kk])
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    // The strength of each cell, and where in it the keypoint sits.
    let (strength, place): (Vec<f64>, Vec<[f64; 2]>) = match c.keypoints {
        Keypoints::Tops { min_height_m, .. } => (0..nx * ny)
            .map(|k| {
                let h = top[k] - ground[k];
                (if h >= min_height_m { h } else { f64::NEG_INFINITY }, top_xy[k])
            })
            .unzip(),
        Keypoints::Stems { band, min_layers, .. } => {
            let mut mask = vec![0u64; nx * ny];
            let mut sum = vec![[0.0f64; 3]; nx * ny];
            for p in finite() {
                let k = cell_of(p);
                let h = p[2] - off[2] - ground[k];
                if h >= band.0 && h < band.1 {
                    mask[k] |= 1 << (((h - band.0) / 0.2) as u32).min(63);
                    sum[k] = [
                        sum[k][0] + p[0] - off[0],
                        sum[k][1] + p[1] - off[1],
                        sum[k][2] + 1.0,
                    ];
                }
            }
            (0..nx * ny)
                .map(|k| {
                    let n = mask[k].count_ones();
                    if n >= min_layers {
                        (n as f64, [sum[k][0] / sum[k][2], sum[k][1] / sum[k][2]])
                    } else {
                        (f64::NEG_INFINITY, [0.0; 2])
                    }
                })
                .unzip()
        }
    };
    let wdisc = disc(window);
    let mut keys: Vec<(f64, usize, Key)> = (0..nx * ny)
        .into_par_iter()
        .filter_map(|k| {
            let v = strength[k];
            if !v.is_finite() {
                return None;
            }
            // Ties go to the lower index: one keypoint per plateau.
            for kk in neighbours(k, &wdisc, nx, ny) {
                if strength[kk] > v || (strength[kk] == v && kk < k) {
                    return None;
                }
            }
            let [x, y] = place[k];
            Some((
                v,
                k,
                Key {
                    x,
                    y,
                    ground: ground[k],
                },
            ))
        })
        .collect();
    keys.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    keys.truncate(c.max_keypoints);
    Ok(keys.into_iter().map(|(_, _, k)| k).collect())
}

/// Pairs each moving keypoint with the nearest reference keypoint within the tolerance.
fn pair(tree: &KdTree<2>, mov: &[Key], pose: &Rigid2, tol: f64) -> Vec<(usize, usize, f64)> {
    mov.iter()
        .enumerate()
        .filter_map(|(j, m)| {
            let (i, d) = tree.nearest(&pose.apply([m.x, m.y]))?;
            (d <= tol).then_some((i, j, d))
        })
        .collect()
}

/// Least-squares heading and shift of paired keypoints.
fn fit(refk: &[Key], mov: &[Key], pairs: &[(usize, usize, f64)]) -> Option<Rigid2> {
    let a: Vec<[f64; 2]> = pairs.iter().map(|&(_, j, _)| [mov[j].x, mov[j].y]).collect();
    let b: Vec<[f64; 2]> = pairs.iter().map(|&(i, _, _)| [refk[i].x, refk[i].y]).collect();
    kabsch2(&a, &b, &vec![1.0; a.len()])
}

fn centroid(pts: &[[f64; 3]]) -> [f64; 3] {
    let fin: Vec<&[f64; 3]> = pts.iter().filter(|p| p.iter().all(|v| v.is_finite())).collect();
    let n = fin.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in fin {
        for k in 0..3 {
            c[k] += p[k] / n;
        }
    }
    c
}

pub fn coarse_align(
    reference: &[[f64; 3]],
    moving: &[[f64; 3]],
    c: &Coarse,
) -> Result<CoarseAlignment, CoarseError> {
    let (cell, window) = c.keypoints.cell_window();
    if !(cell > 0.0 && window >= cell && c.tolerance_m > 0.0 && c.yaw_step_deg > 0.0) {
        return Err(CoarseError::Parameter(
            "coarse alignment needs cell > 0, window ≥ cell, tolerance > 0 and a heading step > 0".into(),
        ));
    }
    // Each cloud in a frame centred on itself: UTM values lose nothing.
    let (oref, omov) = (centroid(reference), centroid(moving));
    let refk = keypoints(reference, oref, c, "reference")?;
    let movk = keypoints(moving, omov, c, "moving")?;
    let need = c.min_pairs.max(3);
    if refk.len() < need {
        return Err(CoarseError::FewKeypoints("reference", refk.len(), need));
    }
    if movk.len() < need {
        return Err(CoarseError::FewKeypoints("moving", movk.len(), need));
    }
    let tree = KdTree::build(&refk.iter().map(|k| [k.x, k.y]).collect::<Vec<_>>());
    let spread = movk.iter().map(|k| k.x.hypot(k.y)).fold(0.0, f64::max).max(1.0);
    let step = c
        .yaw_step_deg
        .to_radians()
        .min((0.5 * c.tolerance_m / spread).atan());
    let n_yaw = ((std::f64::consts::TAU / step).ceil() as usize).min(7200);
    // Votes for the shift on a grid of the tolerance, one accumulator per heading.
    let (mut tlo, mut thi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for k in &refk {
        tlo = [tlo[0].min(k.x - spread), tlo[1].min(k.y - spread)];
        thi = [thi[0].max(k.x + spread), thi[1].max(k.y + spread)];
    }
    let bin = c.tolerance_m.max((thi[0] - tlo[0]).max(thi[1] - tlo[1]) / 2000.0);
    let (bx, by) = (
        ((thi[0] - tlo[0]) / bin) as usize + 1,
        ((thi[1] - tlo[1]) / bin) as usize + 1,
    );
    let mut votes: Vec<(u32, f64, [f64; 2])> = (0..n_yaw)
        .into_par_iter()
        .map_init(
            || vec![0u16; bx * by],
            |acc, k| {
                acc.iter_mut().for_each(|v| *v = 0);
                let yaw = k as f64 * std::f64::consts::TAU / n_yaw as f64;
                let (s, co) = yaw.sin_cos();
                let mut best = (0u16, 0usize);
                for m in &movk {
                    let (rx, ry) = (co * m.x - s * m.y, s * m.x + co * m.y);
                    for r in &refk {
                        let (tx, ty) = (r.x - rx - tlo[0], r.y - ry - tlo[1]);
                        let cell = (ty / bin) as usize * bx + (tx / bin) as usize;
                        let v = &mut acc[cell];
                        *v = v.saturating_add(1);
                        if *v > best.0 {
                            best = (*v, cell);
                        }
                    }
                }
                let t = [
                    tlo[0] + ((best.1 % bx) as f64 + 0.5) * bin,
                    tlo[1] + ((best.1 / bx) as f64 + 0.5) * bin,
                ];
                (best.0 as u32, yaw, t)
            },
        )
        .collect();
    votes.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)));
    // Refine the strongest few by least squares on their pairs.
    let mut answers: Vec<(usize, f64, Rigid2)> = Vec::new();
    for &(_, yaw, t) in votes.iter().take(12) {
        let mut pose = Rigid2 { theta: yaw, t };
        let mut pairs = pair(&tree, &movk, &pose, 1.5 * c.tolerance_m);
        for _ in 0..4 {
            if pairs.len() < 3 {
                break;
            }
            let Some(p) = fit(&refk, &movk, &pairs) else { break };
            pose = p;
            pairs = pair(&tree, &movk, &pose, c.tolerance_m);
        }
        let rmse = (pairs.iter().map(|p| p.2 * p.2).sum::<f64>() / pairs.len().max(1) as f64).sqrt();
        answers.push((pairs.len(), rmse, pose));
    }
    answers.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)));
    let (n_best, rmse, best) = answers[0];
    let runner_up = answers
        .iter()
        .filter(|a| {
            let dyaw = (a.2.theta - best.theta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            dyaw.abs().to_degrees() >= 5.0
                || (a.2.t[0] - best.t[0]).hypot(a.2.t[1] - best.t[1]) >= 2.0 * c.tolerance_m
        })
        .map(|a| a.0)
        .max()
        .unwrap_or(0);
    if n_best < c.min_pairs {
        return Err(CoarseError::NoMatch(c.min_pairs, n_best));
    }
    let pairs = pair(&tree, &movk, &best, c.tolerance_m);
    let mut dz: Vec<f64> = pairs
        .iter()
        .map(|&(i, j, _)| refk[i].ground - movk[j].ground)
        .collect();
    dz.sort_by(f64::total_cmp);
    let tz = dz[dz.len() / 2];
    // Own coordinates: q_ref = R (q − o_mov) + t + o_ref.
    let (s, co) = best.theta.sin_cos();
    let r = [[co, -s, 0.0], [s, co, 0.0], [0.0, 0.0, 1.0]];
    let t = [best.t[0], best.t[1], tz];
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = r[i][j];
        }
        m[i][3] = t[i] + oref[i] - (0..3).map(|j| r[i][j] * omov[j]).sum::<f64>();
    }
    m[3][3] = 1.0;
    Ok(CoarseAlignment {
        transform: m,
        yaw_deg: best.theta.to_degrees().rem_euclid(360.0),
        pairs: n_best,
        rmse_m: rmse,
        runner_up_pairs: runner_up,
        keypoints_reference: refk.len(),
        keypoints_moving: movk.len(),
    })
}
