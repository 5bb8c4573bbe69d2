//! Stems from their whole trunk below the crowns, for clouds too sparse at breast height for a
//! circle a slice (UAV LiDAR through the canopy: a few returns a metre of stem, from one or
//! two flight lines). The points between [`Trunks::band`] are clustered in plan (DBSCAN), and
//! each cluster gets leaning, tapering cylinders — centre and lean, radius at 1.3 m and its
//! change per metre — fitted to every point at once by Gauss–Newton with Tukey weights from
//! a few RANSAC starts in 1 m windows, taken out one by one while they look like stems (on
//! them most points near them, none inside, a span and an arc). The taper is held by a prior
//! near the usual 3.5 % of the radius a metre (Kozak-type profiles of conifer and broadleaf
//! stems between 1 and 8 m lose 2–5 % a metre), so a trunk seen over a short span cannot
//! trade its radius for a steep taper; the DBH is the cylinder's diameter at 1.3 m, carried
//! down from the lowest trunk points (2 m by default, above most shrubs). Cylinders that fit
//! far less closely than the plot's others are dropped ([`consistent`]).

use super::curve::{one_view_shape_sd, tukey_biweight, Stem};
use super::height::Axis;
use super::Inventory;
use crate::cloud::PointCloud;
use crate::cluster::{dbscan, Dbscan};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the trunk look (defaults for UAV LiDAR).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Trunks {
    /// Heights above ground of the trunk points (m): above the root flare and most shrubs
    /// (from 1 m, shrub returns round a 47.2 cm stem of a simulated plot made it 74 cm; from
    /// 2 m, 47.6 cm), below most crowns.
    pub band: (f64, f64),
    /// DBSCAN in plan: reach (m) and fewest neighbours.
    pub eps: f64,
    pub min_pts: usize,
    /// Fewest points on the cylinder, and least height between the lowest and highest (m).
    pub min_points: usize,
    pub min_span: f64,
    /// Least circular standard deviation of the points' angles about the axis (radians): the
    /// UAV-LiDAR study accepted a stem circle only above π/8.
    pub min_circular_sd: f64,
    /// Steepest lean (degrees).
    pub max_lean_deg: f64,
    /// Largest diameter at 1.3 m (m): the UAV-LiDAR study accepted a stem circle only under
    /// 1 m. A cylinder through a few dozen returns on a short arc can be drawn on a crown's
    /// or a neighbour's flank (simulated ULS plot, 50 m, seed 12: 132 cm for an 18.5 cm tree
    /// through 28 points on a sixth of the circle).
    pub max_dbh: f64,
    /// The band's points are thinned to one a voxel of this size (m) first, so that a dense
    /// cloud's trunk (a TLS stem gives tens of thousands of points over the band, each within
    /// DBSCAN's reach of all the others) costs what the fit needs. 1 cm leaves the simulated
    /// ULS plots' stems as they were; 3 cm changed which foliage points lay on a cylinder.
    pub voxel: f64,
}

impl Default for Trunks {
    fn default() -> Self {
        Trunks {
            band: (2.0, 8.0),
            eps: 0.3,
            min_pts: 3,
            min_points: 12,
            min_span: 2.0,
            min_circular_sd: std::f64::consts::PI / 8.0,
            max_lean_deg: 20.0,
            max_dbh: 1.0,
            voxel: 0.01,
        }
    }
}

/// Half the height of the start's windows (m): a lean of 5° moves the axis by 4 cm across one.
const WINDOW_HALF_M: f64 = 0.5;

/// How far outside the cylinder's surface its neighbourhood reaches (m): foliage and twigs
/// there, thinner than a stem's own returns, and a stem's far flank when the cylinder was
/// drawn on its near one alone.
const OUTER_M: f64 = 0.2;

/// Most points of a cluster the starts are drawn from.
const RANSAC_POINTS: usize = 5000;

/// Starts refined for a cluster's trunk.
const STARTS: usize = 6;

/// How much less closely than the plot's median a stem's cylinder may fit.
const RMSE_SPREAD: f64 = 2.0;

/// How many times the levels beneath it a level must hold to be a crown's base (5 found the
/// same stems on the simulated ULS plots).
const CROWN_BASE_JUMP: f64 = 3.0;

/// Relative taper prior: the radius changes by this share of itself a metre, ± the second.
const TAPER_PRIOR: (f64, f64) = (-0.035, 0.02);

/// Stems found from their trunks' points, clear of the `known` ones (local frame).
pub fn trunks(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    origin: [f64; 2],
    p: &Inventory,
    t: &Trunks,
    known: &[Axis],
) -> Vec<Stem> {
    // The known stems' axes at mid-band, indexed; each point asks those within the widest
    // reach a lean can carry an axis over half the band.
    let (mid, half) = (0.5 * (t.band.0 + t.band.1), 0.5 * (t.band.1 - t.band.0));
    let at_mid: Vec<[f64; 2]> = known.iter().map(|a| a.at(mid).into()).collect();
    let index = crate::index::KdTree::build(&at_mid);
    let reach = known
        .iter()
        .map(|a| a.r + 0.3 + a.slope_x.hypot(a.slope_y) * half)
        .fold(0.0, f64::max);
    let clear = |x: f64, y: f64, h: f64| {
        let mut clear = true;
        index.for_each_within(&[x, y], reach, |k, _| {
            let (ax, ay) = known[k].at(h);
            clear &= (x - ax).hypot(y - ay) > known[k].r + 0.3;
        });
        clear
    };
    let band = (0..cloud.len())
        .filter(|&i| !ground[i] && hag[i] >= t.band.0 && hag[i] <= t.band.1)
        .filter(|&i| clear(cloud.x[i] - origin[0], cloud.y[i] - origin[1], hag[i]));
    let mut idx = super::detect::first_per_voxel(cloud, hag, origin, t.voxel, band);
    idx.sort_unstable();
    let plan: Vec<[f64; 2]> = idx
        .iter()
        .map(|&i| [cloud.x[i] - origin[0], cloud.y[i] - origin[1]])
        .collect();
    let labels = dbscan(
        &plan,
        &Dbscan {
            eps: t.eps,
            min_pts: t.min_pts,
        },
    );
    let members: Vec<Vec<usize>> = crate::cluster::members(&labels)
        .into_iter()
        .map(|m| m.into_iter().map(|k| idx[k]).collect())
        .collect();
    let stems: Vec<Stem> = members
        .par_iter()
        .filter(|m| m.len() >= t.min_points)
        .flat_map_iter(|m| {
            // A cluster may hold several stems in a thicket, or a stem and a small crown:
            // cylinders are taken out one by one while they fit.
            let mut m = below_crown(m, hag, t);
            let mut found = Vec::new();
            for _ in 0..4 {
                let pts: Vec<[f64; 3]> = m
                    .iter()
                    .map(|&i| [cloud.x[i] - origin[0], cloud.y[i] - origin[1], hag[i]])
                    .collect();
                let Some(c) = fit_trunk(&pts, p, t) else { break };
                found.push(stem_of(&c, &m, t));
                let keep: Vec<bool> = pts
                    .iter()
                    .map(|q| residual(&c.params(), q).0 > 3.0 * p.fit_threshold)
                    .collect();
                m = m.iter().zip(keep).filter(|(_, k)| *k).map(|(&i, _)| i).collect();
                if m.len() < t.min_points {
                    break;
                }
            }
            found
        })
        .collect();
    consistent(stems, p.fit_threshold)
}

/// A cluster's points below its crown's base: below the first half-metre level, a metre or
/// more above the band's foot, holding over [`CROWN_BASE_JUMP`] times the median of the levels
/// beneath it (at least two points a level). A low crown's foliage round a stem fills the
/// neighbourhood just outside the cylinder, which the assessment takes for a cylinder drawn
/// through foliage: on simulated ULS plots (250 pulses/m², seeds 11–15) the stems kept went
/// from 28 % to 35 % on average, and a 43.9 cm circle through a 24.0 cm stem's crown (seed 14)
/// went; 1500 pulses/m² seeds 11–13 44 → 49 %; the 50 m plot 70 → 84 %; precision 1.00.
fn below_crown(m: &[usize], hag: &[f64], t: &Trunks) -> Vec<usize> {
    let n = ((t.band.1 - t.band.0) / 0.5).ceil().max(1.0) as usize;
    let level = |i: usize| (((hag[i] - t.band.0) / 0.5).max(0.0) as usize).min(n - 1);
    let mut count = vec![0usize; n];
    for &i in m {
        count[level(i)] += 1;
    }
    let base = (2..n).find(|&b| {
        let beneath = super::curve::median(count[..b].iter().map(|&c| c as f64).collect());
        count[b] as f64 > CROWN_BASE_JUMP * beneath.max(2.0)
    });
    match base {
        Some(b) => m.iter().copied().filter(|&i| level(i) < b).collect(),
        None => m.to_vec(),
    }
}

/// The stems whose cylinders fit about as closely as the plot's others do: at most
/// [`RMSE_SPREAD`] times their median rms residual (and never less than a sixth of the inlier
/// band). A cylinder drawn through foliage has its inliers spread over the band; the plot's
/// stems show what the scanner's noise leaves on a stem.
fn consistent(stems: Vec<Stem>, band: f64) -> Vec<Stem> {
    let rmse: Vec<f64> = stems.iter().filter_map(|s| s.rmse).collect();
    if rmse.is_empty() {
        return stems;
    }
    let limit = (RMSE_SPREAD * super::curve::median(rmse)).max(band / 6.0);
    stems
        .into_iter()
        .filter(|s| {
            let keep = s.rmse.is_some_and(|r| r <= limit);
            if !keep {
                tracing::debug!(
                    x = s.x,
                    y = s.y,
                    rmse = s.rmse,
                    limit,
                    "trunk cylinder rejected: fits less closely than the plot's others"
                );
            }
            keep
        })
        .collect()
}

/// A tapering, leaning cylinder: axis at height h is (x + sx (h − 1.3), y + sy (h − 1.3)),
/// radius r + taper (h − 1.3).
#[derive(Clone, Debug)]
pub struct Cylinder {
    pub x: f64,
    pub y: f64,
    pub sx: f64,
    pub sy: f64,
    pub r: f64,
    pub taper: f64,
    /// Standard error of r from the fit (m).
    pub r_se: f64,
    /// Of the inliers: rms residual (m), circular SD of their angles, height span (m).
    pub rmse: f64,
    pub circular_sd: f64,
    pub arc_coverage: f64,
    pub span: f64,
    /// Which of the points are inliers.
    pub inlier: Vec<bool>,
    /// Metre levels of the band holding two inliers or more, of all levels.
    pub levels: (usize, usize),
}

impl Cylinder {
    fn params(&self) -> [f64; 6] {
        [self.x, self.y, self.sx, self.sy, self.r, self.taper]
    }
    pub fn n_inliers(&self) -> usize {
        self.inlier.iter().filter(|k| **k).count()
    }
}

/// The trunk's cylinder through points (local x, y, height above ground), or `None` when they
/// do not make one (a shrub, a branch, too few points, too short, too one-sided).
pub fn fit_trunk(pts: &[[f64; 3]], p: &Inventory, t: &Trunks) -> Option<Cylinder> {
    if pts.len() < t.min_points || pts.iter().any(|q| !q.iter().all(|v| v.is_finite())) {
        return None;
    }
    // Starts: circles through three points within a 1 m height window (where a lean of 5°
    // moves the axis by 9 cm), drawn near each other, that most points of the window lie on
    // and fewest inside (a stem is opaque; a shrub or a crown is full); the best few of
    // distinct places and sizes are refined. Of the stems they make, the one of least rms
    // residual among those holding 80 % of the most inliers is kept: one flight line's
    // returns cover a short arc that a smaller circle fits within the inlier band too, and a
    // circle through foliage gathers more inliers, but neither as closely as the stem's own.
    // (Keeping the best shell score instead took a crown's shell for a 1.3 m stem.)
    let fits: Vec<Cylinder> = local_ransac(pts, p)
        .into_iter()
        .filter_map(|start| refine(pts, p, start))
        .filter_map(|(th, cov_rr)| assess(pts, th, cov_rr, p, t))
        .collect();
    let most = fits.iter().map(Cylinder::n_inliers).max()?;
    fits.into_iter()
        .filter(|c| c.n_inliers() as f64 >= 0.8 * most as f64)
        .min_by(|a, b| a.rmse.total_cmp(&b.rmse))
}

/// The refined cylinder `th` if the points make a stem of it: enough on it, few inside or
/// just outside, a span, an arc and a plausible size and lean.
fn assess(pts: &[[f64; 3]], th: [f64; 6], cov_rr: f64, p: &Inventory, t: &Trunks) -> Option<Cylinder> {
    let band = p.fit_threshold;
    let e: Vec<f64> = pts.iter().map(|q| residual(&th, q).0).collect();
    let inlier: Vec<bool> = e.iter().map(|v| v.abs() <= band).collect();
    let ins: Vec<(&[f64; 3], f64)> = pts
        .iter()
        .zip(&e)
        .filter(|(_, v)| v.abs() <= band)
        .map(|(q, &v)| (q, v))
        .collect();
    // Inside 0.7 of the radius at the point's height: a residual below −0.3 of it.
    let inside = pts
        .iter()
        .zip(&e)
        .filter(|(q, &v)| v < -0.3 * (th[4] + th[5] * (q[2] - 1.3)))
        .count();
    // Just outside the stem's surface (to [`OUTER_M`]) a cylinder drawn through a shrub or a
    // crown finds as many points as on it, and one drawn on a stem's near flank the far one.
    let outer = e.iter().filter(|&&v| v > band && v <= OUTER_M).count();
    if ins.len() < t.min_points
        || inside as f64 > 0.3 * ins.len() as f64
        || outer as f64 > 0.5 * ins.len() as f64
    {
        tracing::debug!(
            x = th[0],
            y = th[1],
            r = th[4],
            inliers = ins.len(),
            inside,
            outer,
            n = pts.len(),
            "trunk cylinder rejected: too few points on it, or too many inside or just outside"
        );
        return None;
    }
    let (zlo, zhi) = ins
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), (q, _)| (a.min(q[2]), b.max(q[2])));
    let rmse = (ins.iter().map(|(_, v)| v * v).sum::<f64>() / ins.len() as f64).sqrt();
    let section: Vec<[f64; 2]> = ins
        .iter()
        .map(|(q, _)| {
            let dz = q[2] - 1.3;
            [q[0] - th[2] * dz, q[1] - th[3] * dz]
        })
        .collect();
    let q = crate::fit::circle::quality(&section, (th[0], th[1], th[4]));
    // A stem's returns crowd at its surface (range noise about a third of the inlier band:
    // 68 % within a third of it); a cylinder drawn through foliage has its inliers spread
    // evenly over the band (a third there).
    let core = ins.iter().filter(|(_, v)| v.abs() <= band / 3.0).count();
    let n_levels = (t.band.1 - t.band.0).ceil().max(1.0) as usize;
    let mut per_level = vec![0usize; n_levels];
    for (q, _) in &ins {
        per_level[(((q[2] - t.band.0).max(0.0)) as usize).min(n_levels - 1)] += 1;
    }
    let c = Cylinder {
        x: th[0],
        y: th[1],
        sx: th[2],
        sy: th[3],
        r: th[4],
        taper: th[5],
        r_se: cov_rr.sqrt(),
        rmse,
        circular_sd: q.circular_sd,
        arc_coverage: q.arc_coverage,
        span: zhi - zlo,
        inlier,
        levels: (per_level.iter().filter(|&&k| k >= 2).count(), n_levels),
    };
    let lean = th[2].hypot(th[3]).atan().to_degrees();
    let plausible = 2.0 * c.r >= p.min_dbh
        && 2.0 * c.r <= p.max_dbh.min(t.max_dbh)
        && c.span >= t.min_span
        && c.circular_sd >= t.min_circular_sd
        && lean <= t.max_lean_deg
        && core as f64 >= 0.55 * ins.len() as f64;
    if !plausible {
        tracing::debug!(
            x = c.x,
            y = c.y,
            r = c.r,
            span = c.span,
            csd = c.circular_sd,
            lean,
            rmse = c.rmse,
            core,
            inliers = ins.len(),
            "trunk cylinder rejected"
        );
    }
    plausible.then_some(c)
}

/// Gauss–Newton from a start circle (x, y, r), upright, the taper at its prior: the
/// cylinder's parameters and the variance of its radius.
fn refine(pts: &[[f64; 3]], p: &Inventory, start: (f64, f64, f64)) -> Option<([f64; 6], f64)> {
    let mut th = [start.0, start.1, 0.0, 0.0, start.2, TAPER_PRIOR.0 * start.2];
    // The last step's normal matrix and scale, for the radius's variance.
    let mut last = ([[0.0f64; 6]; 6], p.fit_threshold);
    for it in 0..40 {
        // The scale shrinks from three inlier bands (the start's circle is only roughly on the
        // stem, and its lean unknown) to half of one: a scale taken from the residuals would
        // grow with a cluster's foliage and branches, often most of its points, until the
        // cylinder swallowed them.
        let scale = p.fit_threshold * (3.0 * 0.8f64.powi(it)).max(0.5);
        // Normal equations of the Tukey-weighted residuals and the taper's prior.
        let mut a = [[0.0f64; 6]; 6];
        let mut g = [0.0f64; 6];
        let mut add = |wi: f64, ei: f64, j: &[f64; 6]| {
            for r in 0..6 {
                g[r] += wi * ei * j[r];
                for c in 0..6 {
                    a[r][c] += wi * j[r] * j[c];
                }
            }
        };
        for q in pts {
            let (ei, j) = residual(&th, q);
            let wi = tukey_biweight(ei, scale);
            if wi > 0.0 {
                add(wi, ei, &j);
            }
        }
        let sd = TAPER_PRIOR.1 * th[4].abs().max(0.01);
        add(
            (scale / sd).powi(2),
            th[5] - TAPER_PRIOR.0 * th[4],
            &[0.0, 0.0, 0.0, 0.0, -TAPER_PRIOR.0, 1.0],
        );
        let mut damped = a;
        for (k, row) in damped.iter_mut().enumerate() {
            row[k] *= 1.0 + 1e-6;
        }
        let step = crate::linalg::solve6(damped, g.map(|v| -v))?;
        for k in 0..6 {
            th[k] += step[k];
        }
        if !th.iter().all(|v| v.is_finite()) || th[4] <= 0.0 {
            return None;
        }
        last = (a, scale);
        let step_norm = step.iter().map(|v| v * v).sum::<f64>().sqrt();
        if step_norm < 1e-7 && it >= 9 {
            break;
        }
    }
    let mut unit = [0.0; 6];
    unit[4] = 1.0;
    let cov_rr = crate::linalg::solve6(last.0, unit).map_or(f64::INFINITY, |v| v[4] * last.1 * last.1);
    Some((th, cov_rr))
}

/// Twice the points within the inlier band `band` of the cylinder, less four times those
/// inside 0.7 of its radius and three times those in the two bands just outside.
fn shell_score(pts: &[[f64; 3]], th: &[f64; 6], band: f64) -> i64 {
    let mut score = 0i64;
    for q in pts {
        let dz = q[2] - 1.3;
        let r = th[4] + th[5] * dz;
        let d = (q[0] - th[0] - th[2] * dz).hypot(q[1] - th[1] - th[3] * dz);
        if (d - r).abs() <= band {
            score += 2;
        } else if d < 0.7 * r {
            score -= 4;
        } else if d > r + band && d <= r + 3.0 * band {
            score -= 3;
        }
    }
    score
}

/// The best [`STARTS`] circles (x, y, r) of [`fit_trunk`], of distinct places and sizes, by
/// [`shell_score`] of an upright cylinder (the bands just outside are as thick as the inlier
/// band, so foliage scores below nothing whatever the radius), over windows of
/// ±[`WINDOW_HALF_M`] about a drawn point's height.
fn local_ransac(pts: &[[f64; 3]], p: &Inventory) -> Vec<(f64, f64, f64)> {
    // A big cluster (a dense cloud's thicket) is drawn from and scored on an even stride of
    // its points: each draw scans a window of them.
    let stride = pts.len().div_ceil(RANSAC_POINTS).max(1);
    let sample: Vec<[f64; 3]> = pts.iter().step_by(stride).copied().collect();
    let pts = &sample[..];
    let mut rng = crate::rng::Stream::new(p.seed ^ pts.len() as u64);
    let mut pick = |n: usize| ((rng.uniform() * n as f64) as usize).min(n - 1);
    // The other two points are drawn within the width of a common stem (most of a cluster's
    // points may be a small crown's), and more draws are made in bigger clusters.
    let reach = 0.6f64.min(p.max_dbh);
    let draws = (10 * pts.len()).clamp(600, 15_000);
    let mut found: Vec<(i64, (f64, f64, f64))> = Vec::new();
    let (mut window, mut near): (Vec<[f64; 3]>, Vec<[f64; 3]>) = (Vec::new(), Vec::new());
    for _ in 0..draws {
        let a = pts[pick(pts.len())];
        window.clear();
        window.extend(
            pts.iter()
                .copied()
                .filter(|q| (q[2] - a[2]).abs() <= WINDOW_HALF_M),
        );
        near.clear();
        near.extend(
            window
                .iter()
                .copied()
                .filter(|q| (q[0] - a[0]).hypot(q[1] - a[1]) <= reach),
        );
        if near.len() < 3 {
            continue;
        }
        let b = near[pick(near.len())];
        let c = near[pick(near.len())];
        let Some((x, y, r)) = crate::fit::circle::circle_through([a[0], a[1]], [b[0], b[1]], [c[0], c[1]])
        else {
            continue;
        };
        if !(r >= 0.5 * p.min_dbh && r <= 0.5 * p.max_dbh) {
            continue;
        }
        let score = shell_score(&window, &[x, y, 0.0, 0.0, r, 0.0], p.fit_threshold);
        if score >= 3 {
            found.push((score, (x, y, r)));
        }
    }
    found.sort_by_key(|f| std::cmp::Reverse(f.0));
    let mut starts: Vec<(f64, f64, f64)> = Vec::new();
    for (_, c) in found {
        if starts
            .iter()
            .all(|s| (s.0 - c.0).hypot(s.1 - c.1) > 0.05 || (s.2 - c.2).abs() > 0.03)
        {
            starts.push(c);
            if starts.len() == STARTS {
                break;
            }
        }
    }
    starts
}

/// A point's residual (distance from the axis less the radius, at its height) and its
/// derivatives by (x, y, sx, sy, r, taper).
fn residual(th: &[f64; 6], q: &[f64; 3]) -> (f64, [f64; 6]) {
    let dz = q[2] - 1.3;
    let (dx, dy) = (q[0] - th[0] - th[2] * dz, q[1] - th[1] - th[3] * dz);
    let rho = dx.hypot(dy).max(1e-9);
    let (ux, uy) = (dx / rho, dy / rho);
    (
        rho - th[4] - th[5] * dz,
        [-ux, -uy, -ux * dz, -uy * dz, -1.0, -dz],
    )
}

fn stem_of(c: &Cylinder, members: &[usize], t: &Trunks) -> Stem {
    let dbh = 2.0 * c.r;
    let points: Vec<usize> = members
        .iter()
        .zip(&c.inlier)
        .filter(|(_, k)| **k)
        .map(|(&i, _)| i)
        .collect();
    let quality = (c.levels.0 as f64 / c.levels.1 as f64).min(1.0)
        * (1.0 - c.rmse / (0.3 * c.r).max(1e-3)).clamp(0.0, 1.0)
        * (c.arc_coverage / 0.35).clamp(0.0, 1.0);
    Stem {
        x: c.x,
        y: c.y,
        r_seed: c.r,
        dbh: Some(dbh),
        dbh_se: Some((2.0 * c.r_se).hypot(one_view_shape_sd(c.arc_coverage) * dbh)),
        lean_deg: c.sx.hypot(c.sy).atan().to_degrees(),
        slope_x: c.sx,
        slope_y: c.sy,
        note: format!(
            "DBH from one tapering cylinder through {} trunk points at {:.1}–{:.1} m (too few at breast height for slices)",
            points.len(),
            t.band.0,
            t.band.1
        ),
        points,
        n_slices: c.levels.0,
        n_levels: c.levels.1,
        span: c.span,
        rmse: Some(c.rmse),
        arc_coverage: Some(c.arc_coverage),
        circular_sd: Some(c.circular_sd),
        quality,
        lowest_slice: (t.band.0, dbh),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A stem leaning 4°, 36 cm at 1.3 m, losing 3 % of its radius a metre, hit at 40 random
    /// heights and angles between 1 and 8 m with 1 cm of range noise; and a shrub's blob.
    fn sparse_stem(rng: &mut impl Rng, n: usize) -> Vec<[f64; 3]> {
        stem_of_radius(rng, n, 0.18)
    }

    /// The same stem with another radius at 1.3 m.
    fn stem_of_radius(rng: &mut impl Rng, n: usize, r: f64) -> Vec<[f64; 3]> {
        let lean = 4f64.to_radians().tan();
        (0..n)
            .map(|_| {
                let h: f64 = rng.random_range(1.0..8.0);
                let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let rr = r * (1.0 - 0.03 * (h - 1.3)) + 0.01 * (rng.random::<f64>() - 0.5) * 2.0;
                [2.0 + lean * (h - 1.3) + rr * a.cos(), -1.0 + rr * a.sin(), h]
            })
            .collect()
    }

    #[test]
    fn a_low_crown_round_a_stem_is_cut_off_before_the_fit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        // 60 stem returns from 1 to 8 m, and a crown from 6.5 m: 300 foliage returns within
        // 1.5 m of the axis, as many just outside the bark as a stem's own.
        let mut pts = sparse_stem(&mut rng, 60);
        for _ in 0..300 {
            let h: f64 = rng.random_range(6.5..8.0);
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let d: f64 = rng.random_range(0.15..1.5);
            pts.push([2.0 + d * a.cos(), -1.0 + d * a.sin(), h]);
        }
        let cloud = PointCloud::from_xyz(&pts);
        let hag: Vec<f64> = pts.iter().map(|q| q[2]).collect();
        let ground = vec![false; pts.len()];
        let (p, t) = (Inventory::uls(), Trunks::default());
        let all: Vec<usize> = (0..pts.len()).collect();
        let kept = below_crown(&all, &hag, &t);
        assert!(
            kept.iter().all(|&i| hag[i] < 6.5),
            "the crown's levels are left out"
        );
        assert!(kept.len() >= 40, "{} stem returns kept", kept.len());
        let found = trunks(&cloud, &hag, &ground, [0.0, 0.0], &p, &t, &[]);
        assert_eq!(found.len(), 1, "{found:?}");
        assert!((found[0].dbh.unwrap() - 0.36).abs() < 0.015, "{:?}", found[0]);
        // A stem alone, spread evenly over the band, keeps every point; no points, none.
        let bare: Vec<usize> = (0..60).collect();
        assert_eq!(below_crown(&bare, &hag, &t), bare);
        assert!(below_crown(&[], &hag, &t).is_empty());
    }

    #[test]
    fn trunks_are_found_in_a_cloud_clear_of_known_stems_and_fit_alike() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        // Two sparse stems 3 m apart (the second a copy of the first moved east).
        let mut pts = sparse_stem(&mut rng, 60);
        let east: Vec<[f64; 3]> = sparse_stem(&mut rng, 60)
            .iter()
            .map(|q| [q[0] + 3.0, q[1], q[2]])
            .collect();
        pts.extend(east);
        let cloud = PointCloud::from_xyz(&pts);
        let hag: Vec<f64> = pts.iter().map(|q| q[2]).collect();
        let ground = vec![false; pts.len()];
        let (p, t) = (Inventory::uls(), Trunks::default());
        let both = trunks(&cloud, &hag, &ground, [0.0, 0.0], &p, &t, &[]);
        assert_eq!(both.len(), 2, "{both:?}");
        for s in &both {
            assert!(
                (s.dbh.unwrap() - 0.36).abs() < 0.015 && s.note.contains("cylinder"),
                "{s:?}"
            );
        }
        let known = Axis {
            x: 2.0,
            y: -1.0,
            slope_x: 4f64.to_radians().tan(),
            slope_y: 0.0,
            r: 0.18,
        };
        let rest = trunks(&cloud, &hag, &ground, [0.0, 0.0], &p, &t, &[known]);
        assert_eq!(rest.len(), 1, "{rest:?}");
        assert!((rest[0].x - 5.0).abs() < 0.03, "{:?}", rest[0]);
        // Of stems that fit within 3-4 mm, one at 2 cm is a cylinder through foliage.
        let fits = |r: f64| Stem {
            rmse: Some(r),
            ..both[0].clone()
        };
        let kept = consistent(vec![fits(0.003), fits(0.004), fits(0.0035), fits(0.02)], 0.035);
        assert_eq!(kept.len(), 3);
        assert!(consistent(vec![], 0.035).is_empty());
    }

    #[test]
    fn a_sparse_trunk_gives_its_dbh_and_a_blob_none() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let p = Inventory::uls();
        let t = Trunks::default();
        for _ in 0..10 {
            let pts = sparse_stem(&mut rng, 40);
            let c = fit_trunk(&pts, &p, &t).expect("a trunk");
            assert!((2.0 * c.r - 0.36).abs() < 0.01, "DBH {}", 2.0 * c.r);
            assert!((c.x - 2.0).abs() < 0.02 && (c.y + 1.0).abs() < 0.02, "{c:?}");
            assert!(c.r_se > 0.0 && c.r_se < 0.01, "{}", c.r_se);
        }
        // A fifth of the points from a branch beside it: the same stem.
        let mut pts = sparse_stem(&mut rng, 40);
        pts.extend((0..10).map(|k| [2.3 + 0.05 * k as f64, -1.0, 4.0 + 0.02 * k as f64]));
        let c = fit_trunk(&pts, &p, &t).expect("a trunk");
        assert!((2.0 * c.r - 0.36).abs() < 0.015, "DBH {}", 2.0 * c.r);
        // In foliage: 4500 points over 5 × 5 m around 1000 stem points (a cluster big
        // enough to be drawn from by stride).
        let mut thicket = sparse_stem(&mut rng, 1000);
        thicket.extend((0..4500).map(|_| {
            [
                rng.random_range(-0.5..4.5),
                rng.random_range(-3.5..1.5),
                rng.random_range(2.0..8.0),
            ]
        }));
        let c = fit_trunk(&thicket, &p, &t).expect("the stem in the foliage");
        assert!(
            (2.0 * c.r - 0.36).abs() < 0.015 && (c.x - 2.0).abs() < 0.03,
            "{c:?}"
        );
        // A shrub: points filling a 1 m ball 1–3 m up.
        let blob: Vec<[f64; 3]> = (0..60)
            .map(|_| {
                [
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(1.0..3.0),
                ]
            })
            .collect();
        assert!(fit_trunk(&blob, &p, &t).is_none());
        // Too few points, all at one height, one side only, non-finite.
        assert!(fit_trunk(&pts[..5], &p, &t).is_none());
        let flat: Vec<[f64; 3]> = pts.iter().map(|q| [q[0], q[1], 2.0]).collect();
        assert!(fit_trunk(&flat, &p, &t).is_none());
        let one_side: Vec<[f64; 3]> = (0..40)
            .map(|k| {
                let a = 0.2 * (k % 3) as f64;
                [0.18 * a.cos(), 0.18 * a.sin(), 1.0 + 0.15 * k as f64]
            })
            .collect();
        assert!(fit_trunk(&one_side, &p, &t).is_none());
        let mut bad = sparse_stem(&mut rng, 40);
        bad[3][2] = f64::NAN;
        assert!(fit_trunk(&bad, &p, &t).is_none());
    }

    #[test]
    fn a_trunk_over_a_metre_across_is_refused_unless_allowed() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let wide = stem_of_radius(&mut rng, 80, 0.6);
        let p = Inventory::uls();
        assert!(fit_trunk(&wide, &p, &Trunks::default()).is_none());
        // Allowed by the trunk look and by the inventory (whose ULS preset, like the UAV
        // study, refuses stems over 1 m).
        let t = Trunks {
            max_dbh: 1.6,
            ..Trunks::default()
        };
        assert!(fit_trunk(&wide, &p, &t).is_none());
        let p = Inventory { max_dbh: 1.6, ..p };
        let c = fit_trunk(&wide, &p, &t).expect("a wide trunk when allowed");
        assert!((2.0 * c.r - 1.2).abs() < 0.05, "DBH {}", 2.0 * c.r);
    }
}
