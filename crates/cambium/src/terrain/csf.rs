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

use super::GroundError;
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
const NEIGHBOURS: [(isize, isize); 16] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (-1, -1),
    (1, -1),
    (-1, 1),
    (2, 0),
    (-2, 0),
    (0, 2),
    (0, -2),
    (2, 2),
    (-2, -2),
    (2, -2),
    (-2, 2),
];
const GRAVITY: f64 = 0.2;
const SLOPE_SNAP: f64 = 0.3;

/// The cloth may hold at most this many particles (about 1.6 GB of state).
pub const MAX_PARTICLES: usize = 50_000_000;

/// Per-point ground mask by CSF. Points with non-finite coordinates are not ground.
pub fn csf_ground(cloud: &PointCloud, p: &Csf) -> Result<Vec<bool>, GroundError> {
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
        return Err(GroundError::TooLarge {
            width: x1 - x0,
            height: y1 - y0,
            res,
            cells: particles,
            max: MAX_PARTICLES,
            option: "--cloth-resolution",
        });
    }
    let nx = ((x1 - x0) / res).floor() as usize + 4;
    let ny = ((y1 - y0) / res).floor() as usize + 4;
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
    let (mut pos, mut movable) = simulate(&ihv, nx, ny, top + 0.05, p);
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

/// Lets the cloth fall until it rests (or `p.iterations`): returns its heights and which
/// particles are still free.
fn simulate(ihv: &[f64], nx: usize, ny: usize, init: f64, p: &Csf) -> (Vec<f64>, Vec<bool>) {
    // The grid is padded with two rings of absent particles, so that neighbour offsets need no
    // bounds checks. State: 0 stuck, 1 movable, 2 absent.
    const STUCK: u8 = 0;
    const FREE: u8 = 1;
    const ABSENT: u8 = 2;
    let (px, py) = (nx + 4, ny + 4);
    let np = px * py;
    let inner = |k: usize| (k % px) - 2 + ((k / px) - 2) * nx;
    let mut state = vec![ABSENT; np];
    let mut pos = vec![init; np];
    let mut old = vec![init; np];
    let mut h = vec![f64::NEG_INFINITY; np];
    for y in 0..ny {
        for x in 0..nx {
            let k = (y + 2) * px + x + 2;
            state[k] = FREE;
            h[k] = ihv[y * nx + x];
        }
    }
    let offsets: Vec<isize> = NEIGHBOURS.iter().map(|(dx, dy)| dy * px as isize + dx).collect();
    let dt2 = p.time_step * p.time_step;
    // As in the reference code, gravity enters as a force scaled by dt² and then as an
    // acceleration scaled by dt² again.
    let fall = GRAVITY * dt2 * dt2;
    let single = 1.0 - 0.7f64.powi(p.rigidness as i32);
    let double = 0.5 * (1.0 - 0.4f64.powi(p.rigidness as i32));
    let threshold = p.class_threshold / 100.0;
    // How much of a spring's stretch each end takes, by (state of a, state of b): both free
    // share it, a free end next to a stuck one takes it alone, stuck or absent ends none.
    let coef: [[(f64, f64); 3]; 3] = {
        let mut c = [[(0.0, 0.0); 3]; 3];
        c[FREE as usize][FREE as usize] = (double, double);
        c[FREE as usize][STUCK as usize] = (single, 0.0);
        c[STUCK as usize][FREE as usize] = (0.0, single);
        c
    };
    let mut moving: Vec<u32> = (0..np as u32).filter(|&k| state[k as usize] == FREE).collect();
    let mut active: Vec<u32> = Vec::new();
    let mut mark = vec![0u32; np];
    let mut stamp = 0u32;
    for _ in 0..p.iterations {
        for &k in &moving {
            let k = k as usize;
            let t = pos[k];
            pos[k] = pos[k] + (pos[k] - old[k]) * (1.0 - DAMPING) - fall;
            old[k] = t;
        }
        // Springs: each particle is tied to its 8 immediate and 8 second neighbours (two cells
        // away, straight and diagonal) and pulls on each in turn, so every spring acts twice, in
        // row-major order, as in the reference code. Only particles that are free, or next to a
        // free one, can change anything: those are visited.
        active.clear();
        if moving.len() * 8 > np {
            // Most of the cloth moves: visit it all.
            active.extend((0..np as u32).filter(|&k| state[k as usize] != ABSENT));
        } else {
            stamp += 1;
            for &m in &moving {
                for o in std::iter::once(0).chain(offsets.iter().copied()) {
                    let j = (m as isize + o) as usize;
                    if state[j] != ABSENT && mark[j] != stamp {
                        mark[j] = stamp;
                        active.push(j as u32);
                    }
                }
            }
            active.sort_unstable();
        }
        for &a in &active {
            let a = a as usize;
            let row = &coef[state[a] as usize];
            // Particle a's height stays in a register through its 16 springs (b is never a):
            // the loop was bound by storing and reloading it, then by the chain of operations
            // on it, which a ← a(1 − c) + b·c shortens (b·c does not wait for a). A spring with
            // a coefficient of 0 leaves both ends exactly as they were.
            let mut pa = pos[a];
            for &o in &offsets {
                let b = (a as isize + o) as usize;
                let (ca, cb) = row[state[b] as usize];
                let pb = pos[b];
                pos[b] = pb - (pb - pa) * cb;
                pa = pa * (1.0 - ca) + pb * ca;
            }
            pos[a] = pa;
        }
        // The largest move of the free cloth, then collisions.
        let mut max_move = 0.0f64;
        for &k in &moving {
            let k = k as usize;
            max_move = max_move.max((pos[k] - old[k]).abs());
            if pos[k] <= h[k] {
                pos[k] = h[k];
                state[k] = STUCK;
            }
        }
        moving.retain(|&k| state[k as usize] == FREE);
        if moving.is_empty() || (max_move != 0.0 && max_move < threshold) {
            break;
        }
    }
    let mut out_pos = vec![0.0; nx * ny];
    let mut out_free = vec![false; nx * ny];
    for k in 0..np {
        if state[k] != ABSENT {
            out_pos[inner(k)] = pos[k];
            out_free[inner(k)] = state[k] == FREE;
        }
    }
    (out_pos, out_free)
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
            // First value found to the right, then left, then up, then down (the reference
            // code's order).
            let found = (1..nx - ix)
                .map(|d| src[k + d])
                .find(|v| !v.is_nan())
                .or_else(|| (1..=ix).map(|d| src[k - d]).find(|v| !v.is_nan()))
                .or_else(|| (1..=iy).map(|d| src[k - d * nx]).find(|v| !v.is_nan()))
                .or_else(|| (1..ny - iy).map(|d| src[k + d * nx]).find(|v| !v.is_nan()));
            let best = found.map(|v| (0usize, v));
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
            Err(GroundError::TooLarge { .. })
        ));
        let nan = PointCloud::from_xyz(&[[f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        assert_eq!(csf_ground(&nan, &Csf::default()).unwrap(), vec![false, true]);
    }
}
