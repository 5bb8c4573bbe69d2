//! GNSS-free positioning from trees: `locate(&local, &global, prior, &LocateMethod::..)` finds
//! the rigid 2D transform (heading + position) that lays a local stem map, measured around a
//! sensor in its own frame, onto a global stem map in a projected CRS. The sensor is the local
//! frame's origin, so its global position is the transform's translation.
//!
//! Two strategies:
//! - [`TreePs`]: the TreePS study's method (Forests 2026, 17, 483): from a prior position,
//!   match by brute force within a radius (and a DBH tolerance), Kabsch alignment, and the
//!   sensor placed by trilateration of the matched trees.
//! - [`Consensus`] (the default): hypotheses from pairs of local stems matched to pairs of global
//!   stems at the same distance (with compatible DBH), each scored by how many local stems land
//!   on a global one; the best is refined by least squares and accepted only when it is clearly
//!   better than the best *different* solution. No heading needed, the prior optional.

mod consensus;
pub mod index_file;
mod treeps;

pub use consensus::Consensus;
pub use treeps::{MatchKind, TreePs};

use crate::index::KdTree;
pub(crate) use crate::linalg::{kabsch2 as kabsch, Rigid2 as Rigid};
use serde::Serialize;

/// A stem of a stem map: position (m), DBH (m) and height (m) when known.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stem {
    pub x: f64,
    pub y: f64,
    pub dbh_m: Option<f64>,
    pub height_m: Option<f64>,
}

/// The global stem map with its spatial index, built once and shared by every query.
pub struct GlobalMap {
    pub stems: Vec<Stem>,
    pub(crate) tree: KdTree<2>,
    /// Stems per m² over the map's bounding box.
    pub(crate) density: f64,
    /// The density (per m) of the map's DBHs by whole centimetre ([`dbh_code`]): the chance
    /// law of a neighbour's DBH.
    dbh_density: Vec<f64>,
    /// The nearest stem's distance (up to r) and DBH per cell, with a bitmap of "a stem within
    /// `close_m`", for the matcher's quick tests; built on first use for the radii asked.
    near: std::sync::Mutex<Option<std::sync::Arc<NearGrid>>>,
}

impl std::fmt::Debug for GlobalMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GlobalMap({} stems)", self.stems.len())
    }
}

impl GlobalMap {
    /// Indexes the stems (non-finite positions are skipped by the index).
    pub fn new(stems: Vec<Stem>) -> GlobalMap {
        let pts: Vec<[f64; 2]> = stems.iter().map(|s| [s.x, s.y]).collect();
        let tree = KdTree::build(&pts);
        let density = match tree.bounds() {
            Some((lo, hi)) => tree.len() as f64 / ((hi[0] - lo[0]) * (hi[1] - lo[1])).max(1.0),
            None => 0.0,
        };
        let dbh_density = dbh_density(&stems);
        GlobalMap {
            tree,
            density: density.max(1e-6),
            dbh_density,
            stems,
            near: std::sync::Mutex::new(None),
        }
    }

    /// The grid of the nearest stem within `r` and its bitmap of "within `close_m`" (cached for
    /// the last pair of radii asked); `None` when the map's extent would make it too large (then
    /// the kd-tree answers).
    pub(crate) fn near_grid(&self, r: f64, close_m: f64) -> Option<std::sync::Arc<NearGrid>> {
        let mut g = self.near.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(x) = g.as_ref().filter(|x| x.r == r && x.close_m == close_m) {
            return Some(x.clone());
        }
        let built = std::sync::Arc::new(NearGrid::build(&self.stems, r, close_m)?);
        *g = Some(built.clone());
        Some(built)
    }

    pub fn len(&self) -> usize {
        self.stems.len()
    }

    /// The chance density (per m) of a global stem's DBH of `code` ([`dbh_code`]).
    pub(crate) fn dbh_chance(&self, code: u8) -> f64 {
        self.dbh_density[(code as usize).min(self.dbh_density.len() - 1)]
    }

    pub fn is_empty(&self) -> bool {
        self.stems.is_empty()
    }
}

/// Distance to the nearest stem, up to r, on cells of r/4, and that stem's DBH (two bytes per
/// cell: 0–250 is the distance in units of r/250 from the cell's centre, 255 is "none within
/// r"; then [`dbh_code`]): the matcher's quick score looks a transformed local stem up in a few
/// nanoseconds.
pub(crate) struct NearGrid {
    r: f64,
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    /// Per cell: the distance code and the nearest stem's DBH code.
    d: Vec<[u8; 2]>,
    /// One bit per cell: a stem within `close_m` (a sixteenth of the memory of `d`, so the
    /// matcher's pre-filter, which tests many more places than it scores, stays in cache).
    close_m: f64,
    close: Vec<u64>,
}

impl NearGrid {
    pub(crate) fn build(stems: &[Stem], r: f64, close_m: f64) -> Option<NearGrid> {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for s in stems.iter().filter(|s| s.x.is_finite() && s.y.is_finite()) {
            x0 = x0.min(s.x);
            y0 = y0.min(s.y);
            x1 = x1.max(s.x);
            y1 = y1.max(s.y);
        }
        if !(x0 <= x1) || !(r > 0.0) {
            return None;
        }
        let cell = r / 4.0;
        let (x0, y0) = (x0 - r - cell, y0 - r - cell);
        let nx = ((x1 + r + cell - x0) / cell).ceil() as usize + 1;
        let ny = ((y1 + r + cell - y0) / cell).ceil() as usize + 1;
        // At most 512 MB (two bytes a cell).
        if (nx as u128) * (ny as u128) > 1u128 << 28 {
            return None;
        }
        let mut d = vec![[255u8, DBH_UNKNOWN]; nx * ny];
        let k = (r / cell).ceil() as i64 + 1;
        for s in stems.iter().filter(|s| s.x.is_finite() && s.y.is_finite()) {
            let (ci, cj) = (((s.x - x0) / cell) as i64, ((s.y - y0) / cell) as i64);
            for j in (cj - k).max(0)..=(cj + k).min(ny as i64 - 1) {
                for i in (ci - k).max(0)..=(ci + k).min(nx as i64 - 1) {
                    let (cx, cy) = (x0 + (i as f64 + 0.5) * cell, y0 + (j as f64 + 0.5) * cell);
                    let dist = ((cx - s.x).powi(2) + (cy - s.y).powi(2)).sqrt();
                    if dist <= r {
                        let v = (dist / r * 250.0).round() as u8;
                        let c = &mut d[j as usize * nx + i as usize];
                        if v < c[0] {
                            *c = [v, dbh_code(s.dbh_m)];
                        }
                    }
                }
            }
        }
        let close_code = ((close_m / r) * 250.0).clamp(0.0, 250.0) as u8;
        let mut close = vec![0u64; d.len().div_ceil(64)];
        for (k, c) in d.iter().enumerate() {
            if c[0] <= close_code {
                close[k / 64] |= 1 << (k % 64);
            }
        }
        Some(NearGrid {
            close_m,
            close,
            r,
            x0,
            y0,
            cell,
            nx,
            ny,
            d,
        })
    }

    /// The cell holding p, if the grid covers it.
    #[inline]
    fn index(&self, p: [f64; 2]) -> Option<usize> {
        let (i, j) = ((p[0] - self.x0) / self.cell, (p[1] - self.y0) / self.cell);
        if !(i >= 0.0 && j >= 0.0) {
            return None;
        }
        let (i, j) = (i as usize, j as usize);
        (i < self.nx && j < self.ny).then_some(j * self.nx + i)
    }

    /// Whether a stem lies within `close_m` of p.
    #[inline]
    pub fn is_close(&self, p: [f64; 2]) -> bool {
        self.index(p)
            .is_some_and(|k| self.close[k / 64] >> (k % 64) & 1 == 1)
    }

    /// The distance code at p (255: no stem within r) and the DBH code of the stem nearest it
    /// ([`dbh_code`]).
    #[inline]
    pub fn cell(&self, p: [f64; 2]) -> [u8; 2] {
        self.index(p).map_or([255, DBH_UNKNOWN], |k| self.d[k])
    }

    /// The distance a code stands for (m).
    pub fn distance(&self, code: u8) -> f64 {
        code as f64 / 250.0 * self.r
    }
}

/// The map's DBH distribution per whole centimetre, smoothed by 2 cm, as a density per metre:
/// four fifths of it, plus a floor of a fifth of a flat law over 0–0.6 m (1/3 per m) so that a
/// rare DBH is never taken for proof. A thick stem matched to a thick global stem is strong
/// evidence where thick stems are rare. No DBH (or none in the map): the flat 1/0.4 m.
fn dbh_density(stems: &[Stem]) -> Vec<f64> {
    let n = DBH_UNKNOWN as usize;
    let mut h = vec![0.0; n];
    for s in stems {
        let c = dbh_code(s.dbh_m);
        if c != DBH_UNKNOWN {
            h[c as usize] += 1.0;
        }
    }
    let total: f64 = h.iter().sum();
    if total == 0.0 {
        return vec![1.0 / 0.4; n + 1];
    }
    let norm = total * 0.01 * (2.0 * std::f64::consts::PI).sqrt() * 2.0;
    let mut out: Vec<f64> = (0..n)
        .map(|i| {
            let smooth: f64 = (i.saturating_sub(8)..(i + 9).min(n))
                .map(|j| h[j] * (-((i as f64 - j as f64) / 2.0).powi(2) / 2.0).exp())
                .sum();
            0.8 * smooth / norm + 0.2 / 0.6
        })
        .collect();
    out.push(1.0 / 0.4);
    out
}

/// The DBH code of a stem with no DBH.
pub(crate) const DBH_UNKNOWN: u8 = 127;

/// A DBH in whole centimetres, 0–126 ([`DBH_UNKNOWN`] when there is none).
pub(crate) fn dbh_code(dbh_m: Option<f64>) -> u8 {
    match dbh_m {
        Some(d) if d.is_finite() => (d * 100.0).round().clamp(0.0, 126.0) as u8,
        _ => DBH_UNKNOWN,
    }
}

/// A prior on the sensor's position (degraded GNSS): within `radius_m` of (x, y); optionally
/// a heading (degrees, counter-clockwise from the global x axis) within `heading_tol_deg`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prior {
    pub x: f64,
    pub y: f64,
    pub radius_m: f64,
    pub heading_deg: Option<f64>,
    pub heading_tol_deg: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum LocateMethod {
    TreePs(TreePs),
    Consensus(Consensus),
}

impl Default for LocateMethod {
    fn default() -> Self {
        LocateMethod::Consensus(Consensus::default())
    }
}

/// A matched pair: indices into the local and global maps and their distance after alignment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MatchPair {
    pub local: usize,
    pub global: usize,
    pub distance_m: f64,
}

/// The answer. With `status` "no_solution", `reason` says why and the numbers are the best
/// attempt (NaN when there was none).
#[derive(Clone, Debug, Serialize)]
pub struct Solution {
    pub status: &'static str,
    pub reason: Option<String>,
    /// The sensor (the local frame's origin) in the global CRS.
    pub x: f64,
    pub y: f64,
    /// Rotation from the local frame to the global one (degrees, counter-clockwise).
    pub heading_deg: f64,
    pub matched: usize,
    /// RMS distance of the matched pairs after alignment (m).
    pub rmse_m: f64,
    /// One-sigma uncertainty of the position (m), from the residuals and the matched geometry.
    pub uncertainty_m: f64,
    /// Score of the best and of the best different solution (0 when none).
    pub score: f64,
    pub second_score: f64,
    #[serde(skip)]
    pub pairs: Vec<MatchPair>,
}

impl Solution {
    pub(crate) fn none(reason: impl Into<String>) -> Solution {
        Solution {
            status: "no_solution",
            reason: Some(reason.into()),
            x: f64::NAN,
            y: f64::NAN,
            heading_deg: f64::NAN,
            matched: 0,
            rmse_m: f64::NAN,
            uncertainty_m: f64::NAN,
            score: 0.0,
            second_score: 0.0,
            pairs: Vec::new(),
        }
    }

    pub fn is_ok(&self) -> bool {
        self.status == "ok"
    }
}

/// Locates the sensor of `local` on `global`.
pub fn locate(local: &[Stem], global: &GlobalMap, prior: Option<&Prior>, m: &LocateMethod) -> Solution {
    let finite: Vec<usize> = (0..local.len())
        .filter(|&i| local[i].x.is_finite() && local[i].y.is_finite())
        .collect();
    if finite.len() < 3 {
        return Solution::none(format!(
            "{} local stems: at least 3 are needed to fix a position and heading",
            finite.len()
        ));
    }
    if global.is_empty() {
        return Solution::none("the global map is empty");
    }
    if let Some(p) = prior {
        if !(p.radius_m >= 0.0) || !p.x.is_finite() || !p.y.is_finite() {
            return Solution::none("the prior needs a finite position and a radius ≥ 0");
        }
    }
    match m {
        LocateMethod::TreePs(t) => treeps::locate(local, global, prior, t),
        LocateMethod::Consensus(c) => consensus::locate(local, global, prior, c),
    }
}

#[cfg(test)]
mod tests;
