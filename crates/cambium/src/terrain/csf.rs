//! Cloth Simulation Filter (Zhang et al. 2016, "An easy-to-use airborne LiDAR data filtering
//! method based on cloth simulation", Remote Sensing 8(6):501).
//!
//! The cloud is turned upside down and a cloth of particles, `cloth_resolution` apart, falls
//! onto it under gravity. Particles that reach the (inverted) surface stick; springs between
//! neighbours keep the cloth from sinking into pits, more so the higher the rigidness. When the
//! cloth stops moving, points within `class_threshold` of it are ground.
//!
//! As in the authors' code, each particle's collision height is the height of the point nearest
//! to it in the plane on airborne clouds, the lowest of its cell on dense terrestrial ones
//! ([`Collision::Auto`]; particles without one take the nearest value along their row or column),
//! the spring correction after `rigidness` relaxations is `1 - 0.7^n` of the gap for one movable
//! particle and `(1 - 0.4^n) / 2` each for two, and the optional slope post-processing lets the
//! still-movable parts of the cloth that lie within 0.3 m of their collision heights snap to them.
//!
//! Unlike the authors' code, the springs are relaxed in bands of 48 rows on all cores (the
//! bands' edge rows after them), not in one row-major sweep: the same physics in a slightly
//! different order, 98.8 % label agreement with the C++ code on lidR's Topography.laz and
//! 99.96 % on Megaplot.laz, 3.6–3.7× faster on 2 cores (`bench/compare_csf.sh`).

use super::GroundError;
use crate::cloud::PointCloud;
use rayon::prelude::*;

/// CSF parameters. Defaults are lidR's `csf()` (cloth 0.5 m, rigidness 1, time step 0.65,
/// threshold 0.5 m, 500 iterations, no slope smoothing), which suit forest plots, with the
/// collision chosen from the cloud's density ([`Collision::Auto`]: lidR's nearest point on
/// airborne clouds).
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
    /// [`Collision::Lowest`] when the cloth's occupied cells hold on average
    /// [`DENSE_CELL_POINTS`] points or more, else [`Collision::Nearest`]: the paper's rule on
    /// airborne clouds (lidR's Megaplot.laz and Topography.laz, chablais3: 1.2–3.5 points a
    /// 0.5 m cell), the lowest point on terrestrial and mobile ones (hundreds a cell), where
    /// the point nearest a particle is most often a stem, a branch or a shrub and the cloth
    /// sinks to it (on the treeiso TLS stand the nearest-point cloth lay 3–5 m up the stems).
    #[default]
    Auto,
    /// The point nearest to the particle in the plane, whatever its height (the paper's and the
    /// reference code's choice; right for ALS, where a cell holds few points).
    Nearest,
    /// The lowest point of the particle's cell: for TLS/MLS clouds, where a cell holds many
    /// points and the nearest may be a stem or a shrub. In a cell of ten points or more, the
    /// third lowest: a lone point under the ground (multipath, a ray through a stem's foot)
    /// would otherwise pin the cloth below it, and the ground around would fail the threshold.
    Lowest,
}

/// Points per occupied cloth cell, on average, from which [`Collision::Auto`] takes the lowest
/// point; also the points of a cell from which [`Collision::Lowest`] skips its lowest two as
/// outliers.
pub const DENSE_CELL_POINTS: u32 = 10;

impl Default for Csf {
    fn default() -> Self {
        Csf {
            cloth_resolution: 0.5,
            rigidness: 1,
            time_step: 0.65,
            class_threshold: 0.5,
            iterations: 500,
            slope_smooth: false,
            collision: Collision::Auto,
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
    // Saturating: an absurd extent (1e300 m) must be refused, not wrap round to a small grid.
    let span = |d: f64| ((d / res).floor() as u128).saturating_add(5);
    let particles = span(x1 - x0).saturating_mul(span(y1 - y0));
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
    // Collision heights (inverted): the xy-nearest point, or a low point of the cell.
    let mut ihv = vec![f64::NAN; np];
    let cell_of = |i: usize| {
        let ix = ((cloud.x[i] - ox) / res).round() as usize;
        let iy = ((cloud.y[i] - oy) / res).round() as usize;
        iy * nx + ix
    };
    // Points per cell: what `Auto` decides on and what the lowest-point collision needs.
    let count = (p.collision != Collision::Nearest).then(|| {
        let mut count = vec![0u32; np];
        for &i in &finite {
            count[cell_of(i)] += 1;
        }
        count
    });
    let lowest = match (p.collision, &count) {
        (Collision::Auto, Some(count)) => {
            let cells = count.iter().filter(|&&c| c > 0).count().max(1);
            let per_cell = finite.len() as f64 / cells as f64;
            let lowest = per_cell >= DENSE_CELL_POINTS as f64;
            tracing::info!(
                per_cell,
                lowest,
                "CSF: lowest-point collision if the cloth's cells are dense"
            );
            lowest
        }
        (c, _) => c == Collision::Lowest,
    };
    match count {
        Some(count) if lowest => {
            // The three lowest heights of each cell, ascending.
            let mut low = vec![[f64::INFINITY; 3]; np];
            for &i in &finite {
                let l = &mut low[cell_of(i)];
                let z = cloud.z[i];
                if z < l[2] {
                    l[2] = z;
                    if l[2] < l[1] {
                        l.swap(1, 2);
                        if l[1] < l[0] {
                            l.swap(0, 1);
                        }
                    }
                }
            }
            for k in 0..np {
                if count[k] > 0 {
                    ihv[k] = -low[k][if count[k] >= DENSE_CELL_POINTS { 2 } else { 0 }];
                }
            }
        }
        _ => {
            let mut best_d = vec![f64::INFINITY; np];
            for &i in &finite {
                let fx = (cloud.x[i] - ox) / res;
                let fy = (cloud.y[i] - oy) / res;
                let (ix, iy) = (fx.round() as usize, fy.round() as usize);
                let k = iy * nx + ix;
                let d = (fx - ix as f64).powi(2) + (fy - iy as f64).powi(2);
                if d < best_d[k] {
                    best_d[k] = d;
                    ihv[k] = -cloud.z[i];
                }
            }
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
    let n_bands = py.div_ceil(BAND_ROWS);
    let mut edge: Vec<u32> = Vec::new();
    let mut mark = vec![0u32; np];
    let mut stamp = 0u32;
    for _ in 0..p.iterations {
        // Most of the cloth moving (the first tens of iterations, most of the time): whole rows
        // in parallel; later, the few free particles one by one.
        let whole = moving.len() * 8 > np;
        let step = |pos: &mut f64, old: &mut f64| {
            let t = *pos;
            *pos = *pos + (*pos - *old) * (1.0 - DAMPING) - fall;
            *old = t;
        };
        if whole {
            pos.par_chunks_mut(px)
                .zip(old.par_chunks_mut(px))
                .zip(state.par_chunks(px))
                .for_each(|((p, o), s)| {
                    for ((p, o), s) in p.iter_mut().zip(o).zip(s) {
                        if *s == FREE {
                            step(p, o);
                        }
                    }
                });
        } else {
            for &k in &moving {
                let k = k as usize;
                step(&mut pos[k], &mut old[k]);
            }
        }
        // Springs: each particle is tied to its 8 immediate and 8 second neighbours (two cells
        // away, straight and diagonal) and pulls on each in turn, so every spring acts twice, in
        // row-major order (within each band, below), as in the reference code. Only particles
        // that are free, or next to a free one, can change anything: those are visited.
        active.clear();
        if whole {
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
        // Bands of rows relax in parallel: a particle at least two rows inside its band only
        // pulls on particles of that band; the particles of the bands' edge rows follow, in
        // order, once all bands are done. The bands depend on the grid alone, not on the
        // number of threads, so the cloth is the same on any machine. `active` is ascending,
        // so each band's inner particles, and each run of edge ones, are a range of it.
        let at_row = |r: usize| active.partition_point(|&k| (k as usize) < r * px);
        let mut inner: Vec<(usize, &[u32])> = Vec::with_capacity(n_bands);
        edge.clear();
        for band in 0..n_bands {
            let (s, e) = (band * BAND_ROWS, ((band + 1) * BAND_ROWS).min(py));
            let (i0, i1) = if e >= s + 5 {
                (at_row(s + 2), at_row(e - 2))
            } else {
                (at_row(e), at_row(e))
            };
            edge.extend_from_slice(&active[at_row(s)..i0]);
            inner.push((s * px, &active[i0..i1]));
            edge.extend_from_slice(&active[i1..at_row(e)]);
        }
        let mut slices: Vec<&mut [f64]> = Vec::with_capacity(n_bands);
        let mut rest: &mut [f64] = &mut pos;
        for band in 0..n_bands {
            let rows = ((band + 1) * BAND_ROWS).min(py) - band * BAND_ROWS;
            let (head, tail) = rest.split_at_mut(rows * px);
            slices.push(head);
            rest = tail;
        }
        // Two bands to a task, their particles interleaved: each particle's 16 springs are a
        // chain of dependent operations, and two independent chains keep the core busy.
        let mut tasks: Vec<Vec<(usize, &mut [f64], &[u32])>> = Vec::new();
        for (slice, (base, list)) in slices.into_iter().zip(inner) {
            match tasks.last_mut() {
                Some(last) if last.len() == 1 => last.push((base, slice, list)),
                _ => tasks.push(vec![(base, slice, list)]),
            }
        }
        tasks.par_iter_mut().for_each(|task| match task.as_mut_slice() {
            [(b1, s1, l1), (b2, s2, l2)] => relax_two(s1, *b1, l1, s2, *b2, l2, &state, &offsets, &coef),
            [(b1, s1, l1)] => relax(s1, *b1, l1, &state, &offsets, &coef),
            _ => {}
        });
        relax(&mut pos, 0, &edge, &state, &offsets, &coef);
        // The largest move of the free cloth, then collisions.
        let max_move = if whole {
            pos.par_chunks_mut(px)
                .zip(old.par_chunks(px))
                .zip(state.par_chunks_mut(px))
                .zip(h.par_chunks(px))
                .map(|(((p, o), s), h)| {
                    let mut m = 0.0f64;
                    for (((p, o), s), h) in p.iter_mut().zip(o).zip(s.iter_mut()).zip(h) {
                        if *s == FREE {
                            m = m.max((*p - o).abs());
                            if *p <= *h {
                                *p = *h;
                                *s = STUCK;
                            }
                        }
                    }
                    m
                })
                .reduce(|| 0.0, f64::max)
        } else {
            let mut m = 0.0f64;
            for &k in &moving {
                let k = k as usize;
                m = m.max((pos[k] - old[k]).abs());
                if pos[k] <= h[k] {
                    pos[k] = h[k];
                    state[k] = STUCK;
                }
            }
            m
        };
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

/// Rows of the cloth per band relaxed in parallel.
const BAND_ROWS: usize = 48;

/// Relaxes the springs of particles `list` (indices into the padded grid, ascending) in a slice
/// of heights that starts at grid index `base`.
fn relax(
    pos: &mut [f64],
    base: usize,
    list: &[u32],
    state: &[u8],
    offsets: &[isize],
    coef: &[[(f64, f64); 3]; 3],
) {
    for &a in list {
        let a = a as usize;
        let (row, la) = (&coef[state[a] as usize], a - base);
        let mut pa = pos[la];
        for &o in offsets {
            pa = pull(pos, la, a, o, row, state, pa);
        }
        pos[la] = pa;
    }
}

/// [`relax`] for two independent lists at once, alternating particle by particle; each list in
/// its own order, so the result is the same as relaxing one list, then the other.
#[allow(clippy::too_many_arguments)]
fn relax_two(
    pos1: &mut [f64],
    base1: usize,
    list1: &[u32],
    pos2: &mut [f64],
    base2: usize,
    list2: &[u32],
    state: &[u8],
    offsets: &[isize],
    coef: &[[(f64, f64); 3]; 3],
) {
    let n = list1.len().min(list2.len());
    for (&a1, &a2) in list1[..n].iter().zip(&list2[..n]) {
        let (a1, a2) = (a1 as usize, a2 as usize);
        let (r1, r2) = (&coef[state[a1] as usize], &coef[state[a2] as usize]);
        let (l1, l2) = (a1 - base1, a2 - base2);
        let (mut p1, mut p2) = (pos1[l1], pos2[l2]);
        for &o in offsets {
            p1 = pull(pos1, l1, a1, o, r1, state, p1);
            p2 = pull(pos2, l2, a2, o, r2, state, p2);
        }
        pos1[l1] = p1;
        pos2[l2] = p2;
    }
    relax(pos1, base1, &list1[n..], state, offsets, coef);
    relax(pos2, base2, &list2[n..], state, offsets, coef);
}

/// One spring of particle `a` (at `la` in the slice `pos`, height `pa` held by the caller) to
/// its neighbour at offset `o`: moves the neighbour in `pos` and returns a's new height.
/// Particle a's height stays in a register through its 16 springs (b is never a): the loop was
/// bound by storing and reloading it, then by the chain of operations on it, which
/// a ← a(1 − c) + b·c shortens (b·c does not wait for a). A spring with a coefficient of 0
/// leaves both ends exactly as they were.
#[inline(always)]
fn pull(pos: &mut [f64], la: usize, a: usize, o: isize, row: &[(f64, f64); 3], state: &[u8], pa: f64) -> f64 {
    let (ca, cb) = row[state[(a as isize + o) as usize] as usize];
    let lb = (la as isize + o) as usize;
    let pb = pos[lb];
    pos[lb] = pb - (pb - pa) * cb;
    pa * (1.0 - ca) + pb * ca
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

    /// Dense flat ground (a TLS/MLS cloud: 64 points a cloth cell) with a lone point 0.5 m
    /// under it: the lowest-point collision keeps the cloth on the ground, so the ground around
    /// stays ground and the stray point does not.
    #[test]
    fn a_lone_point_under_dense_ground_does_not_pull_the_cloth_down() {
        let mut pts = Vec::new();
        for i in 0..400 {
            for j in 0..400 {
                pts.push([
                    i as f64 * 0.0625,
                    j as f64 * 0.0625,
                    0.002 * ((i * 13 + j * 7) % 5) as f64,
                ]);
            }
        }
        pts.push([12.5, 12.5, -0.5]);
        let c = PointCloud::from_xyz(&pts);
        let p = Csf {
            class_threshold: 0.2,
            collision: Collision::Lowest,
            ..Csf::default()
        };
        let g = csf_ground(&c, &p).unwrap();
        assert!(!g[pts.len() - 1], "the stray point is not ground");
        let near_missed = (0..pts.len() - 1)
            .filter(|&i| (pts[i][0] - 12.5).hypot(pts[i][1] - 12.5) < 2.0 && !g[i])
            .count();
        assert_eq!(near_missed, 0, "ground points near the stray one left out");
    }

    /// A terrestrial scan: ground seen sparsely (a point every 0.3 m) under a dense shrub layer
    /// 1–2 m up (a point every 5 cm). The point nearest a particle is then mostly a shrub and
    /// the paper's cloth settles on the shrubs; the default (`Auto`, about 100 points a cell
    /// here) takes the lowest point and stays on the ground.
    #[test]
    fn dense_clouds_collide_with_their_lowest_points() {
        let (mut pts, mut truth) = (Vec::new(), Vec::new());
        for i in 0..100 {
            for j in 0..100 {
                let (x, y) = (i as f64 * 0.3 + 0.01 * (j % 7) as f64, j as f64 * 0.3);
                pts.push([x, y, 0.05 * x]);
                truth.push(true);
            }
        }
        for i in 0..600 {
            for j in 0..600 {
                let (x, y) = (i as f64 * 0.05, j as f64 * 0.05);
                pts.push([x, y, 0.05 * x + 1.0 + ((i * 7 + j * 3) % 11) as f64 * 0.1]);
                truth.push(false);
            }
        }
        let c = PointCloud::from_xyz(&pts);
        let score = |g: &[bool]| {
            let found = g.iter().zip(&truth).filter(|(g, t)| **g && **t).count();
            let wrong = g.iter().zip(&truth).filter(|(g, t)| **g && !**t).count();
            (found as f64 / 10_000.0, wrong)
        };
        let (found, wrong) = score(&csf_ground(&c, &Csf::default()).unwrap());
        assert!(
            found > 0.99 && wrong == 0,
            "auto: {found} of the ground, {wrong} shrub points"
        );
        let nearest = Csf {
            collision: Collision::Nearest,
            ..Csf::default()
        };
        let (found, _) = score(&csf_ground(&c, &nearest).unwrap());
        assert!(found < 0.6, "nearest: {found} of the ground");
    }

    #[test]
    fn same_cloth_on_any_number_of_threads() {
        // The scene's 64 rows of particles make two bands.
        let (c, _) = scene();
        let many = csf_ground(&c, &Csf::default()).unwrap();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let one = pool.install(|| csf_ground(&c, &Csf::default()).unwrap());
        assert_eq!(many, one);
    }

    #[test]
    fn empty_and_degenerate() {
        assert!(csf_ground(&PointCloud::new(), &Csf::default())
            .unwrap()
            .is_empty());
        let one = PointCloud::from_xyz(&[[1.0, 2.0, 3.0]]);
        assert_eq!(csf_ground(&one, &Csf::default()).unwrap(), vec![true]);
        // 1e300 m once wrapped the particle count round to a small grid and indexed past it.
        for d in [1e7, 1e300] {
            let far = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [d, d, 0.0]]);
            assert!(matches!(
                csf_ground(&far, &Csf::default()),
                Err(GroundError::TooLarge { .. })
            ));
        }
        let nan = PointCloud::from_xyz(&[[f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        assert_eq!(csf_ground(&nan, &Csf::default()).unwrap(), vec![false, true]);
    }
}
