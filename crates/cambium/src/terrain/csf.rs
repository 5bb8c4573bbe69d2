//! Cloth Simulation Filter (Zhang et al. 2016, "An easy-to-use airborne LiDAR data filtering
//! method based on cloth simulation", Remote Sensing 8(6):501).
//!
//! The cloud is turned upside down and a cloth of particles, `cloth_resolution` apart, falls
//! onto it under gravity. Particles that reach the (inverted) surface stick; springs between
//! neighbours keep the cloth from sinking into pits, more so the higher the rigidness. When the
//! cloth stops moving, points within `class_threshold` of it are ground.
//!
//! As in the authors' code, each particle's collision height is the height of the point nearest
//! to it in the plane (particles without one take the nearest value along their row or column),
//! the spring correction after `rigidness` relaxations is `1 - 0.7^n` of the gap for one movable
//! particle and `(1 - 0.4^n) / 2` each for two, and the optional slope post-processing lets the
//! still-movable parts of the cloth that lie within 0.3 m of their collision heights snap to them.

use crate::cloud::PointCloud;
use rayon::prelude::*;

/// CSF parameters. Defaults are lidR's `csf()` (cloth 0.5 m, rigidness 1, time step 0.65,
/// threshold 0.5 m, 500 iterations, no slope smoothing), which suit forest plots.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Csf {
    pub cloth_resolution: f64,
    /// 1 (steep slopes) to 3 (flat terrain).
    pub rigidness: u32,
    pub time_step: f64,
    pub class_threshold: f64,
    pub iterations: usize,
    pub slope_smooth: bool,
    /// Which point of a particle's cell the cloth collides with.
    pub collision: Collision,
}

/// The collision height of a cloth particle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Collision {
    /// The point nearest to the particle in the plane, whatever its height (the paper's and the
    /// reference code's choice; right for ALS, where a cell holds few points).
    #[default]
    Nearest,
    /// The lowest point of the particle's cell: for TLS/MLS clouds, where a cell holds many
    /// points and the nearest may be a stem or a shrub.
    Lowest,
}

impl Default for Csf {
    fn default() -> Self {
        Csf {
            cloth_resolution: 0.5,
            rigidness: 1,
            time_step: 0.65,
            class_threshold: 0.5,
            iterations: 500,
            slope_smooth: false,
            collision: Collision::Nearest,
        }
    }
}

const DAMPING: f64 = 0.01;
const GRAVITY: f64 = 0.2;
const SLOPE_SNAP: f64 = 0.3;

/// The cloth may hold at most this many particles (about 1.6 GB of state).
pub const MAX_PARTICLES: usize = 50_000_000;

/// Why the cloth cannot be laid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsfError {
    #[error("the cloud spans {width:.0} m × {height:.0} m: a {res} m cloth would need {particles} particles (at most {max}); use a coarser --cloth-resolution or crop the cloud")]
    TooLarge {
        width: f64,
        height: f64,
        res: f64,
        particles: u128,
        max: usize,
    },
}

/// Per-point ground mask by CSF. Points with non-finite coordinates are not ground.
pub fn csf_ground(cloud: &PointCloud, p: &Csf) -> Result<Vec<bool>, CsfError> {
    let n = cloud.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let finite: Vec<usize> = (0..n)
        .filter(|&i| cloud.x[i].is_finite() && cloud.y[i].is_finite() && cloud.z[i].is_finite())
        .collect();
    if finite.is_empty() {
        return Ok(vec![false; n]);
    }
    let res = p.cloth_resolution;
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    let mut top = f64::MIN;
    for &i in &finite {
        x0 = x0.min(cloud.x[i]);
        y0 = y0.min(cloud.y[i]);
        x1 = x1.max(cloud.x[i]);
        y1 = y1.max(cloud.y[i]);
        top = top.max(-cloud.z[i]);
    }
    // Two particles of margin on each side, as the reference implementation.
    let ox = x0 - 2.0 * res;
    let oy = y0 - 2.0 * res;
    let particles = (((x1 - x0) / res).floor() as u128 + 5) * (((y1 - y0) / res).floor() as u128 + 5);
    if particles > MAX_PARTICLES as u128 {
        return Err(CsfError::TooLarge {
            width: x1 - x0,
            height: y1 - y0,
            res,
            particles,
            max: MAX_PARTICLES,
        });
    }
    let nx = ((x1 - x0) / res).floor() as usize + 5;
    let ny = ((y1 - y0) / res).floor() as usize + 5;
    let np = nx * ny;
    // Collision heights: the (inverted) height of the xy-nearest point.
    let mut ihv = vec![f64::NAN; np];
    let mut best_d = vec![f64::INFINITY; np];
    for &i in &finite {
        let fx = (cloud.x[i] - ox) / res;
        let fy = (cloud.y[i] - oy) / res;
        let (ix, iy) = (fx.round() as usize, fy.round() as usize);
        let k = iy * nx + ix;
        let d = match p.collision {
            Collision::Nearest => (fx - ix as f64).powi(2) + (fy - iy as f64).powi(2),
            Collision::Lowest => cloud.z[i],
        };
        if d < best_d[k] {
            best_d[k] = d;
            ihv[k] = -cloud.z[i];
        }
    }
    fill_scanline(&mut ihv, nx, ny);
    // Cloth state.
    let init = top + 0.05 + GRAVITY * p.time_step * p.time_step;
    let mut pos = vec![init; np];
    let mut old = vec![init; np];
    let mut movable = vec![true; np];
    let dt2 = p.time_step * p.time_step;
    let single = 1.0 - 0.7f64.powi(p.rigidness as i32);
    let double = 0.5 * (1.0 - 0.4f64.powi(p.rigidness as i32));
    let threshold = p.class_threshold / 100.0;
    for _ in 0..p.iterations {
        // Gravity (Verlet with damping), in parallel by rows.
        pos.par_chunks_mut(nx)
            .zip(old.par_chunks_mut(nx))
            .zip(movable.par_chunks(nx))
            .for_each(|((pr, or), mr)| {
                for k in 0..pr.len() {
                    if mr[k] {
                        let t = pr[k];
                        pr[k] = pr[k] + (pr[k] - or[k]) * (1.0 - DAMPING) - GRAVITY * dt2;
                        or[k] = t;
                    }
                }
            });
        // Springs to the right and lower neighbours.
        for iy in 0..ny {
            for ix in 0..nx {
                let a = iy * nx + ix;
                for b in [
                    if ix + 1 < nx { Some(a + 1) } else { None },
                    if iy + 1 < ny { Some(a + nx) } else { None },
                ]
                .into_iter()
                .flatten()
                {
                    let d = pos[b] - pos[a];
                    match (movable[a], movable[b]) {
                        (true, true) => {
                            pos[a] += d * double;
                            pos[b] -= d * double;
                        }
                        (true, false) => pos[a] += d * single,
                        (false, true) => pos[b] -= d * single,
                        _ => {}
                    }
                }
            }
        }
        // Collisions, and the largest move of the still-moving cloth.
        let max_move = pos
            .par_iter_mut()
            .zip(old.par_iter())
            .zip(movable.par_iter_mut())
            .zip(ihv.par_iter())
            .map(|(((p, o), m), h)| {
                if !*m {
                    return 0.0;
                }
                if *p <= *h {
                    *p = *h;
                    *m = false;
                    return 0.0;
                }
                (*p - *o).abs()
            })
            .reduce(|| 0.0, f64::max);
        if max_move != 0.0 && max_move < threshold {
            break;
        }
    }
    if p.slope_smooth {
        snap_slopes(&mut pos, &mut movable, &ihv, nx, ny);
    }
    // Classify: distance between each point and the cloth, bilinear between particles.
    let mut ground = vec![false; n];
    let flags: Vec<(usize, bool)> = finite
        .par_iter()
        .map(|&i| {
            let fx = ((cloud.x[i] - ox) / res).clamp(0.0, (nx - 1) as f64);
            let fy = ((cloud.y[i] - oy) / res).clamp(0.0, (ny - 1) as f64);
            let (ix, iy) = (
                (fx.floor() as usize).min(nx - 2),
                (fy.floor() as usize).min(ny - 2),
            );
            let (tx, ty) = (fx - ix as f64, fy - iy as f64);
            let k = iy * nx + ix;
            let h = pos[k] * (1.0 - tx) * (1.0 - ty)
                + pos[k + 1] * tx * (1.0 - ty)
                + pos[k + nx] * (1.0 - tx) * ty
                + pos[k + nx + 1] * tx * ty;
            (i, (h - (-cloud.z[i])).abs() < p.class_threshold)
        })
        .collect();
    for (i, g) in flags {
        ground[i] = g;
    }
    Ok(ground)
}

/// Fills particles without a point from the nearest filled particle along their row and column,
/// then by growing from filled neighbours.
fn fill_scanline(h: &mut [f64], nx: usize, ny: usize) {
    let src = h.to_vec();
    for iy in 0..ny {
        for ix in 0..nx {
            let k = iy * nx + ix;
            if !src[k].is_nan() {
                continue;
            }
            let mut best: Option<(usize, f64)> = None;
            let mut consider = |d: usize, v: f64| {
                if !v.is_nan() && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, v));
                }
            };
            if let Some(d) = (1..=ix).find(|d| !src[k - d].is_nan()) {
                consider(d, src[k - d]);
            }
            if let Some(d) = (1..nx - ix).find(|d| !src[k + d].is_nan()) {
                consider(d, src[k + d]);
            }
            if let Some(d) = (1..=iy).find(|d| !src[k - d * nx].is_nan()) {
                consider(d, src[k - d * nx]);
            }
            if let Some(d) = (1..ny - iy).find(|d| !src[k + d * nx].is_nan()) {
                consider(d, src[k + d * nx]);
            }
            if let Some((_, v)) = best {
                h[k] = v;
            }
        }
    }
    // Anything still empty: grow from neighbours.
    let mut changed = true;
    while changed {
        changed = false;
        for k in 0..h.len() {
            if h[k].is_nan() {
                let (ix, iy) = (k % nx, k / nx);
                let nb = [
                    (ix > 0).then(|| k - 1),
                    (ix + 1 < nx).then(|| k + 1),
                    (iy > 0).then(|| k - nx),
                    (iy + 1 < ny).then(|| k + nx),
                ];
                if let Some(v) = nb.into_iter().flatten().map(|j| h[j]).find(|v| !v.is_nan()) {
                    h[k] = v;
                    changed = true;
                }
            }
        }
    }
}

/// Slope post-processing: movable particles connected to stuck ones snap to their collision
/// height when within `SLOPE_SNAP` of it, spreading from the stuck edge.
fn snap_slopes(pos: &mut [f64], movable: &mut [bool], ihv: &[f64], nx: usize, ny: usize) {
    let mut queue: std::collections::VecDeque<usize> = std::collections::VecDeque::new();
    for k in 0..pos.len() {
        if !movable[k] {
            queue.push_back(k);
        }
    }
    while let Some(k) = queue.pop_front() {
        let (ix, iy) = (k % nx, k / nx);
        for j in [
            (ix > 0).then(|| k - 1),
            (ix + 1 < nx).then(|| k + 1),
            (iy > 0).then(|| k - nx),
            (iy + 1 < ny).then(|| k + nx),
        ]
        .into_iter()
        .flatten()
        {
            if movable[j] && (pos[j] - ihv[j]).abs() < SLOPE_SNAP {
                pos[j] = ihv[j];
                movable[j] = false;
                queue.push_back(j);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gently sloping ground with box-shaped "trees" on it.
    fn scene() -> (PointCloud, Vec<bool>) {
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        for i in 0..120 {
            for j in 0..120 {
                let (x, y) = (i as f64 * 0.25, j as f64 * 0.25);
                let zg = 0.1 * x + 0.3 * (y * 0.3).sin();
                pts.push([x, y, zg]);
                truth.push(true);
                let inside_tree = ((x - 10.0).powi(2) + (y - 12.0).powi(2)).sqrt() < 3.0
                    || ((x - 22.0).powi(2) + (y - 20.0).powi(2)).sqrt() < 2.0;
                if inside_tree && (i + j) % 2 == 0 {
                    pts.push([x, y, zg + 6.0 + 0.2 * ((i * 7 + j) % 5) as f64]);
                    truth.push(false);
                    pts.push([x + 0.1, y, zg + 2.0]);
                    truth.push(false);
                }
            }
        }
        (PointCloud::from_xyz(&pts), truth)
    }

    #[test]
    fn separates_ground_from_canopy() {
        let (c, truth) = scene();
        let g = csf_ground(&c, &Csf::default()).unwrap();
        let agree = g.iter().zip(&truth).filter(|(a, b)| a == b).count();
        assert!(
            agree as f64 / truth.len() as f64 > 0.995,
            "{agree} of {}",
            truth.len()
        );
    }

    #[test]
    fn empty_and_degenerate() {
        assert!(csf_ground(&PointCloud::new(), &Csf::default())
            .unwrap()
            .is_empty());
        let one = PointCloud::from_xyz(&[[1.0, 2.0, 3.0]]);
        assert_eq!(csf_ground(&one, &Csf::default()).unwrap(), vec![true]);
        let far = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1e7, 1e7, 0.0]]);
        assert!(matches!(
            csf_ground(&far, &Csf::default()),
            Err(CsfError::TooLarge { .. })
        ));
        let nan = PointCloud::from_xyz(&[[f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        assert_eq!(csf_ground(&nan, &Csf::default()).unwrap(), vec![false, true]);
    }
}
