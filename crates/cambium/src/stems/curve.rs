//! The stem curve of one candidate: circles in thin slices along an axis that follows the lean,
//! fitted in the plane perpendicular to the axis (so a leaning stem's tape diameter, not its
//! elongated horizontal section), and DBH at 1.3 m from a robust line through the slice
//! diameters between 0.8 and 2.6 m (above the root flare).

use super::detect::Candidate;
use super::section::{caliper_diameter, section_diameters, SectionMeasure};
use super::{push_note, Inventory};
use crate::cloud::PointCloud;
use crate::fit::{
    fit_circle, fit_circle_passes, fit_circle_sampled, fit_circle_sampled_weighted, passes_by_time, Circle,
    CircleFit, Ransac,
};
use crate::index::KdTree;

/// A stem, in the local frame.
#[derive(Clone, Debug)]
pub struct Stem {
    pub x: f64,
    pub y: f64,
    pub r_seed: f64,
    pub dbh: Option<f64>,
    pub dbh_se: Option<f64>,
    pub lean_deg: f64,
    /// Horizontal drift of the axis per metre of height (the lean as a slope).
    pub slope_x: f64,
    pub slope_y: f64,
    pub points: Vec<usize>,
    pub n_slices: usize,
    /// Levels of the stem curve its slices were sought on.
    pub n_levels: usize,
    /// Height between its lowest and highest slice (m).
    pub span: f64,
    pub rmse: Option<f64>,
    pub arc_coverage: Option<f64>,
    pub circular_sd: Option<f64>,
    pub quality: f64,
    pub note: String,
    /// The lowest accepted slice: its height above ground and the median diameter of the
    /// lowest three slices (m).
    pub lowest_slice: (f64, f64),
}

#[derive(Clone, Debug)]
struct Slice {
    h: f64,
    /// Centre in the local frame at height h.
    x: f64,
    y: f64,
    r: f64,
    /// Diameter of the slice's circle.
    d: f64,
    /// `d` is a silhouette's width, not a circle's.
    calliper: bool,
    /// What turns a calliper's width into the tape diameter, from the stem's fitted shape and
    /// the line of sight (`section::width_to_tape`); 1 for a circle's diameter or a tape's.
    shape_factor: f64,
    rmse: f64,
    arc: f64,
    csd: f64,
    inliers: Vec<usize>,
    /// The points in the cross-section plane and their circle, kept from the last axis pass
    /// until the stem's ellipses are fitted.
    section: Option<(Vec<[f64; 2]>, Circle)>,
}

/// Axis: position at height h above ground is (x0 + bx (h - 1.3), y0 + by (h - 1.3)).
#[derive(Clone, Copy, Debug)]
struct Axis {
    x0: f64,
    y0: f64,
    bx: f64,
    by: f64,
}

impl Axis {
    fn at(&self, h: f64) -> (f64, f64) {
        (self.x0 + self.bx * (h - 1.3), self.y0 + self.by * (h - 1.3))
    }
    /// A point (local x, y and height above ground) in the plane perpendicular to the axis at
    /// height h, with the axis there as origin; `uv` from `basis`.
    fn in_plane(&self, (u, v): ([f64; 3], [f64; 3]), q: [f64; 3], h: f64) -> [f64; 2] {
        let (ax, ay) = self.at(h);
        let d = [q[0] - ax, q[1] - ay, q[2] - h];
        [
            d[0] * u[0] + d[1] * u[1] + d[2] * u[2],
            d[0] * v[0] + d[1] * v[1] + d[2] * v[2],
        ]
    }
    fn basis(&self) -> ([f64; 3], [f64; 3]) {
        let n = (self.bx * self.bx + self.by * self.by + 1.0).sqrt();
        let w = [self.bx / n, self.by / n, 1.0 / n];
        // u: horizontal, perpendicular to the lean; v = w × u.
        let h = (w[0] * w[0] + w[1] * w[1]).sqrt();
        let u = if h > 1e-9 {
            [-w[1] / h, w[0] / h, 0.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let v = [
            w[1] * u[2] - w[2] * u[1],
            w[2] * u[0] - w[0] * u[2],
            w[0] * u[1] - w[1] * u[0],
        ];
        (u, v)
    }
}

/// Share of the sampled levels (those with ten points or more) a sparse stem must show on.
const SAMPLED_SHARE: f64 = 0.6;

/// The fewest slices a stem curve needs: `min_slices`, or fewer on a stem sampled on only a
/// few levels — a sparse cloud's (spanner's handheld MLS clip: stems with 5 points a 10 cm
/// level, 8 circles on the 10 levels that hold ten points) — when it shows on most of them
/// (a shrub is sampled on every level and fits on few). Never fewer than four.
fn fewest_slices(min_slices: usize, observed: usize) -> usize {
    min_slices.min(((SAMPLED_SHARE * observed as f64).ceil() as usize).max(4))
}

/// The points a stem curve draws on: the stem zone's indices into the cloud, their 2D index
/// (local coordinates), and, when the fits are weighted by intensity, a weight per cloud point.
pub struct Zone<'a> {
    pub idx: &'a [usize],
    pub tree: &'a KdTree<2>,
    pub weights: Option<&'a [f64]>,
}

pub fn stem_curve(
    cloud: &PointCloud,
    hag: &[f64],
    zone: &Zone,
    origin: [f64; 2],
    c: &Candidate,
    p: &Inventory,
) -> Option<Stem> {
    let zone_tree = zone.tree;
    // A candidate set upright by its band's drift starts from that leaning axis.
    let (x0, y0) = c.at(1.3);
    let mut axis = Axis {
        x0,
        y0,
        bx: c.drift[0],
        by: c.drift[1],
    };
    let mut r0 = c.r;
    let mut slices: Vec<Slice> = Vec::new();
    let n_levels = ((p.curve.1 - p.curve.0) / p.slice_step).round() as usize + 1;
    let mut observed = 0;
    for pass in 0..3 {
        let rs = if pass == 0 {
            1.5 * r0 + 0.08
        } else {
            1.25 * r0 + 0.04
        };
        let lean_reach = (axis.bx.hypot(axis.by)) * (p.curve.1 - 1.3).max(1.3 - p.curve.0);
        let near = zone_tree.within(&[axis.x0, axis.y0], rs + lean_reach + 0.05);
        let mut by_level: Vec<Vec<usize>> = vec![Vec::new(); n_levels];
        for &j in &near {
            let i = zone.idx[j];
            let h = hag[i];
            let (ax, ay) = axis.at(h);
            let (x, y) = (cloud.x[i] - origin[0], cloud.y[i] - origin[1]);
            // Squared: `hypot` guards against overflow at a cost this per-point loop feels.
            if (x - ax) * (x - ax) + (y - ay) * (y - ay) > rs * rs {
                continue;
            }
            let k = ((h - p.curve.0) / p.slice_step).round();
            if k < 0.0 || k as usize >= n_levels {
                continue;
            }
            let hc = p.curve.0 + k * p.slice_step;
            if (h - hc).abs() <= 0.5 * p.slice_thickness {
                by_level[k as usize].push(i);
            }
        }
        let (u, v) = axis.basis();
        observed = by_level.iter().filter(|l| l.len() >= p.slice_min_points).count();
        slices.clear();
        for (k, idx) in by_level.iter().enumerate() {
            if idx.len() < p.slice_min_points {
                continue;
            }
            let hc = p.curve.0 + k as f64 * p.slice_step;
            let (ax, ay) = axis.at(hc);
            let pts: Vec<[f64; 2]> = idx
                .iter()
                .map(|&i| {
                    axis.in_plane(
                        (u, v),
                        [cloud.x[i] - origin[0], cloud.y[i] - origin[1], hag[i]],
                        hc,
                    )
                })
                .collect();
            let how = Ransac {
                threshold: p.fit_threshold,
                iterations: 150,
                seed: p.seed ^ k as u64,
                min_r: 0.5 * r0,
                max_r: 1.8 * r0 + 0.02,
                interior_penalty: 1.0,
            };
            let fitted = match zone.weights {
                Some(w) => {
                    let ws: Vec<f64> = idx.iter().map(|&i| w[i]).collect();
                    fit_circle_sampled_weighted(&pts, &ws, &how, 600)
                }
                None => fit_circle_sampled(&pts, &how, 600),
            };
            let Ok(circle) = fitted else {
                continue;
            };
            if (circle.n as f64) < (0.4 * pts.len() as f64).max((p.slice_min_points as f64).min(8.0))
                || circle.x.hypot(circle.y) > 0.6 * r0 + 0.03
            {
                continue;
            }
            let inliers: Vec<usize> = idx
                .iter()
                .zip(&pts)
                .filter(|(_, q)| (dist(q[0] - circle.x, q[1] - circle.y) - circle.r).abs() <= p.fit_threshold)
                .map(|(&i, _)| i)
                .collect();
            let calliper = p
                .caliper
                .then(|| caliper_diameter(&pts, [circle.x, circle.y], circle.r))
                .flatten();
            // Only the last axis pass's slices are kept: the ellipses are fitted there alone,
            // once the stem's slices are known. A calliper's slice takes part too: its arc
            // shows the stem's shape, which says how its width differs from the tape.
            let d = calliper.unwrap_or(2.0 * circle.r);
            let section = (pass == 2).then_some((pts, circle));
            // Back to the plane: the centre's offset along u and v.
            let cx = ax + circle.x * u[0] + circle.y * v[0];
            let cy = ay + circle.x * u[1] + circle.y * v[1];
            slices.push(Slice {
                h: hc,
                x: cx,
                y: cy,
                r: circle.r,
                d,
                calliper: calliper.is_some(),
                shape_factor: 1.0,
                rmse: circle.rmse,
                arc: circle.arc_coverage,
                csd: circle.circular_sd,
                inliers,
                section,
            });
        }
        if slices.len() < p.min_curve.0.min(3) {
            tracing::debug!(
                x = c.x,
                y = c.y,
                r = c.r,
                pass,
                slices = slices.len(),
                "candidate rejected: fewer than 3 slice circles"
            );
            return None;
        }
        // Reject slices whose radius strays from the median (a branch whorl, a shrub).
        let med_r = median(slices.iter().map(|s| s.r).collect());
        slices.retain(|s| (s.r - med_r).abs() <= 0.25 * med_r + 0.01);
        if slices.len() < p.min_curve.0.min(3) {
            return None;
        }
        r0 = med_r;
        if pass == 2 {
            let sections: Vec<_> = slices
                .iter_mut()
                .enumerate()
                .filter_map(|(k, s)| s.section.take().map(|sec| (k, sec)))
                .collect();
            set_section_diameters(&mut slices, sections, p);
        }
        let hs: Vec<f64> = slices.iter().map(|s| s.h - 1.3).collect();
        let (x0, bx, _) = robust_line(&hs, &slices.iter().map(|s| s.x).collect::<Vec<_>>());
        let (y0, by, _) = robust_line(&hs, &slices.iter().map(|s| s.y).collect::<Vec<_>>());
        axis = Axis { x0, y0, bx, by };
    }
    correct_pass_drift(cloud, hag, origin, &axis, &mut slices, p);
    let span = slices.last().unwrap().h - slices[0].h;
    if slices.len() < fewest_slices(p.min_curve.0, observed) || span < p.min_curve.1 {
        tracing::debug!(
            x = c.x,
            y = c.y,
            r = c.r,
            slices = slices.len(),
            observed,
            span,
            "candidate rejected: stem curve too short"
        );
        return None;
    }
    let lean = axis.bx.hypot(axis.by).atan().to_degrees();
    if lean > 35.0 {
        return None;
    }
    let mut note = String::new();
    let stray = silhouettes_astray(&slices, SILHOUETTE_TOL);
    let upper: Vec<&Slice> = slices
        .iter()
        .zip(&stray)
        .filter(|(s, &x)| s.h >= 0.8 && s.h <= 2.6 && !x)
        .map(|(s, _)| s)
        .collect();
    let use_slices: Vec<&Slice> = if upper.len() >= 3 {
        upper
    } else {
        // Only a curve that reaches down into the flare has slices to distrust there.
        if p.curve.0 < 0.8 {
            push_note(&mut note, "few slices above the root flare");
        }
        slices.iter().collect()
    };
    let hs: Vec<f64> = use_slices.iter().map(|s| s.h - 1.3).collect();
    let ds: Vec<f64> = use_slices.iter().map(|s| s.d * s.shape_factor).collect();
    let (mut dbh, slope, se) = robust_line(&hs, &ds);
    // Stems taper slowly: a steep slope means the slices disagree, not a real taper.
    if !(-0.08..=0.02).contains(&slope) {
        let near: Vec<f64> = use_slices
            .iter()
            .filter(|s| (s.h - 1.3).abs() <= 0.4)
            .map(|s| s.d * s.shape_factor)
            .collect();
        dbh = if near.is_empty() {
            median(ds.clone())
        } else {
            median(near)
        };
        push_note(&mut note, "slice diameters disagree: median used");
    }
    let near13 = slices
        .iter()
        .min_by(|a, b| (a.h - 1.3).abs().total_cmp(&(b.h - 1.3).abs()))
        .unwrap();
    let rmse = median(slices.iter().map(|s| s.rmse).collect());
    let arc = median(slices.iter().map(|s| s.arc).collect());
    let (x, y) = axis.at(1.3);
    let quality = (slices.len() as f64 / n_levels as f64).min(1.0)
        * (1.0 - rmse / (0.3 * r0).max(1e-3)).clamp(0.0, 1.0)
        * (arc / 0.35).clamp(0.0, 1.0);
    let mut points: Vec<usize> = slices.iter().flat_map(|s| s.inliers.iter().copied()).collect();
    points.sort_unstable();
    points.dedup();
    let ok = dbh >= p.min_dbh && dbh <= p.max_dbh;
    if !ok {
        push_note(
            &mut note,
            &format!("fitted diameter {dbh:.3} m outside {}–{} m", p.min_dbh, p.max_dbh),
        );
    }
    Some(Stem {
        x,
        y,
        r_seed: r0,
        dbh: ok.then_some(dbh),
        dbh_se: ok.then_some(
            se.hypot(one_view_shape_sd(arc) * dbh)
                .hypot(SHARED_ERROR_PER_RMSE * rmse),
        ),
        lean_deg: lean,
        slope_x: axis.bx,
        slope_y: axis.by,
        points,
        n_slices: slices.len(),
        n_levels,
        span,
        rmse: Some(rmse),
        arc_coverage: Some(near13.arc),
        circular_sd: Some(near13.csd),
        quality,
        note,
        lowest_slice: (
            slices[0].h,
            median(slices.iter().take(3).map(|s| s.d * s.shape_factor).collect()),
        ),
    })
}

/// Removes the offsets between the scanner's passes over a stem before its slices are measured.
///
/// When the points carry GPS times, the stem's inliers are split into passes (time gaps of more
/// than `pass_gap_s`, and parts of at most `pass_max_s`: drift changes while a stem stays in
/// sight). In each slice seen by two passes or more, one radius with a centre per pass (moving
/// at the pass's own velocity, with `pass_velocity`) is fitted (`fit_circle_passes`), and each
/// pass's offset and velocity relative to the slice's circle are the medians of those over the
/// slices — drift moves a pass's whole stem, not one slice. Each slice's points, moved back by their pass's
/// offset at their time, then take an ordinary circle (or oval): the same freedom as before, so
/// no extra noise bias, but no smear between or within passes either. On the simulated MLS
/// plots (seeds 11–15) the velocities took DBH RMSE from 0.36–0.73 cm (mean 0.55) to 0.42–0.50
/// (mean 0.45); drift-free, seed 12 gives 0.36.
///
/// Parts of a pass see shorter arcs, whose shared radius is only unbiased because the passes'
/// fit measures the range error along the beams (`fit::passes`): measured across the circle,
/// 5 s parts made the simulated MLS stems 0.3–0.5 cm thin.
fn correct_pass_drift(
    cloud: &PointCloud,
    hag: &[f64],
    origin: [f64; 2],
    axis: &Axis,
    slices: &mut [Slice],
    p: &Inventory,
) {
    let (Some(gap), Some(times)) = (p.pass_gap_s, cloud.gps_time.as_ref()) else {
        return;
    };
    let mut all: Vec<usize> = slices.iter().flat_map(|s| s.inliers.iter().copied()).collect();
    all.sort_unstable();
    all.dedup();
    let t: Vec<f64> = all.iter().map(|&i| times[i]).collect();
    let (labels, n_passes) = passes_by_time(&t, gap, p.pass_max_s.unwrap_or(0.0), 20);
    if !(2..=MAX_PASSES).contains(&n_passes) {
        return;
    }
    // Each point's time from its pass's mean time: the pass's drift moves along it.
    let mut mid = vec![(0.0, 0usize); n_passes];
    for (&k, &ti) in labels.iter().zip(&t) {
        mid[k].0 += ti;
        mid[k].1 += 1;
    }
    let mid: Vec<f64> = mid.iter().map(|&(s, n)| s / n.max(1) as f64).collect();
    // An inlier's pass and its time from that pass's mean time.
    let pass_and_time = |i: usize| {
        let j = all.binary_search(&i).expect("an inlier of a slice");
        (labels[j], t[j] - mid[labels[j]])
    };
    let uv = axis.basis();
    let plane =
        |i: usize, h: f64| axis.in_plane(uv, [cloud.x[i] - origin[0], cloud.y[i] - origin[1], hag[i]], h);
    // Offsets of each pass in each slice that two passes or more see with 8 points or more.
    let mut offsets: Vec<Vec<[f64; 4]>> = vec![Vec::new(); n_passes];
    for s in slices.iter() {
        let (lab, dt): (Vec<usize>, Vec<f64>) = s.inliers.iter().map(|&i| pass_and_time(i)).unzip();
        let mut count = vec![0usize; n_passes];
        for &k in &lab {
            count[k] += 1;
        }
        if count.iter().filter(|&&c| c >= 8).count() < 2 {
            continue;
        }
        let pts: Vec<[f64; 2]> = s.inliers.iter().map(|&i| plane(i, s.h)).collect();
        let Ok(one) = fit_circle(&pts, &CircleFit::Geometric) else {
            continue;
        };
        let Ok((_, moves)) = fit_circle_passes(
            &pts,
            &lab,
            n_passes,
            (one.x, one.y, one.r),
            one.rmse.max(0.002),
            PASS_DRIFT_SD,
            p.pass_velocity.then_some((&dt[..], PASS_DRIFT_RATE_SD)),
        ) else {
            continue;
        };
        for k in (0..n_passes).filter(|&k| count[k] >= 8) {
            let m = moves[k];
            offsets[k].push([
                m.centre[0] - one.x,
                m.centre[1] - one.y,
                m.velocity[0],
                m.velocity[1],
            ]);
        }
    }
    let shift: Vec<[f64; 4]> = offsets
        .into_iter()
        .map(|o| {
            if o.len() < 3 {
                return [0.0; 4];
            }
            std::array::from_fn(|j| median(o.iter().map(|d| d[j]).collect()))
        })
        .collect();
    if shift.iter().all(|d| d.iter().all(|&v| v == 0.0)) {
        return;
    }
    let mut refitted: Vec<(usize, (Vec<[f64; 2]>, Circle))> = Vec::new();
    for (k, s) in slices.iter().enumerate().filter(|(_, s)| !s.calliper) {
        let pts: Vec<[f64; 2]> = s
            .inliers
            .iter()
            .map(|&i| {
                let (q, (k, t)) = (plane(i, s.h), pass_and_time(i));
                let d = shift[k];
                [q[0] - d[0] - d[2] * t, q[1] - d[1] - d[3] * t]
            })
            .collect();
        if let Ok(c) = fit_circle(&pts, &CircleFit::Geometric) {
            // A refit far from the slice's circle has found something else.
            if (c.r - s.r).abs() <= 0.25 * s.r {
                refitted.push((k, (pts, c)));
            }
        }
    }
    set_section_diameters(slices, refitted, p);
}

/// Sets the diameters of the slices at the given indices from their sections, fitted together
/// ([`section_diameters`]).
fn set_section_diameters(
    slices: &mut [Slice],
    sections: Vec<(usize, (Vec<[f64; 2]>, Circle))>,
    p: &Inventory,
) {
    let (which, sections): (Vec<usize>, Vec<_>) = sections.into_iter().unzip();
    let calliper: Vec<bool> = which.iter().map(|&k| slices[k].calliper).collect();
    let widths: Vec<f64> = which.iter().map(|&k| slices[k].d).collect();
    for (k, m) in which
        .into_iter()
        .zip(section_diameters(&sections, &calliper, &widths, p))
    {
        match m {
            SectionMeasure::Tape(d) => slices[k].d = d,
            SectionMeasure::WidthToTape(f) => slices[k].shape_factor = f,
        }
    }
}

/// Most passes over one stem whose offsets are estimated (a centre each, in a dense solve).
const MAX_PASSES: usize = 64;

/// Prior spread of the passes' centres (m): SLAM drift and registration errors of a few cm.
const PASS_DRIFT_SD: f64 = 0.05;

/// Prior spread of a pass's drift rate (m/s): SLAM drift of a few cm builds up over tens of
/// seconds.
const PASS_DRIFT_RATE_SD: f64 = 0.01;

/// How far a slice's calliper reading may stray from its stem's silhouette-to-curvature ratio
/// (fraction). On simulated single scans (seeds 11–17) a stem's readings stray from their
/// median ratio by 1.3 % in the median stem (2.2 % at the 90th percentile); with 8 % DBH RMSE
/// 1.34 → 1.31 cm (5 % gave the same), seed 11 1.63 → 1.42, where a shrub widened a 40 cm
/// stem's slices below 1.2 m by 16 %.
const SILHOUETTE_TOL: f64 = 0.08;

/// Per slice: whether its calliper reading disagrees with the stem's other slices. Along one
/// stem the silhouette's width and the visible arc's curvature keep one ratio (the section's
/// shape and the viewing direction hardly change over a metre or two); a shrub or a branch
/// beside an edge widens the silhouette of the slices it reaches, not the circle fitted to the
/// arc's inliers. Needs five calliper readings; a slice astray is left out of the DBH's line.
fn silhouettes_astray(slices: &[Slice], tol: f64) -> Vec<bool> {
    let ratio = |s: &Slice| s.d / (2.0 * s.r);
    let read: Vec<f64> = slices.iter().filter(|s| s.calliper).map(ratio).collect();
    if read.len() < 5 || tol <= 0.0 {
        return vec![false; slices.len()];
    }
    let m = median(read);
    slices
        .iter()
        .map(|s| s.calliper && (ratio(s) / m - 1.0).abs() > tol)
        .collect()
}

/// The length of (dx, dy): metres near a stem, where `f64::hypot`'s overflow guard buys nothing
/// and costs several square roots' time in the per-point loops.
#[inline]
pub(super) fn dist(dx: f64, dy: f64) -> f64 {
    (dx * dx + dy * dy).sqrt()
}

/// A stem seen only high up is placed at 1.3 m by its axis's line, fitted over the curve's
/// span: carried further down than that span, the line's slope (the lean) is shrunk by
/// span / distance, so that the lean shifts the stem below the curve no further than across
/// it — a slope's error times a distance beyond the data grows without bound. The axis still
/// passes through the lowest slice. (The demo's plot: a stem seen from 5.6 m up on 8 slices was put
/// 1.31 m from its foot.)
pub(crate) fn lean_within_reach(s: &mut Stem) {
    let h0 = s.lowest_slice.0;
    let down = h0 - 1.3;
    if down <= s.span || down <= 0.0 {
        return;
    }
    let k = s.span.max(0.0) / down;
    let (x0, y0) = (s.x + s.slope_x * down, s.y + s.slope_y * down);
    s.slope_x *= k;
    s.slope_y *= k;
    s.x = x0 - s.slope_x * down;
    s.y = y0 - s.slope_y * down;
    s.lean_deg = s.slope_x.hypot(s.slope_y).atan().to_degrees();
}

/// How far (m) from a stem a much weaker one is taken as its branch, not a tree: spruces' and
/// firs' hanging branches and the gaps in their foliage make short vertical arcs within a crown
/// radius of the stem (TreeLS's spruce.laz: six such "stems" 0.46–1.2 m from the tree, on 5–9
/// of their curve's levels, against its 24).
pub const BRANCH_REACH_M: f64 = 1.25;

/// Drops stems found twice (two clusters of one stem) — of stems closer than their radii, the
/// one with more slices stays — and branches taken for stems: a stem within
/// [`BRANCH_REACH_M`] of one found on at least twice its share of the curve's levels. (A stem
/// standing behind another from the scanner loses the same width of its surface at every
/// height, not levels, to the shadow: the share of levels tells a stem from a branch.)
pub fn remove_duplicates(stems: &mut Vec<Stem>) {
    stems.sort_by(|a, b| {
        b.n_slices
            .cmp(&a.n_slices)
            .then(b.points.len().cmp(&a.points.len()))
    });
    let radius = |s: &Stem| s.r_seed.max(0.5 * s.dbh.unwrap_or(0.0));
    let mut kept: Vec<Stem> = Vec::new();
    for s in stems.drain(..) {
        if kept
            .iter()
            .all(|k| (k.x - s.x).hypot(k.y - s.y) > radius(k) + radius(&s))
        {
            kept.push(s);
        }
    }
    let share = |s: &Stem| s.n_slices as f64 / s.n_levels.max(1) as f64;
    kept.sort_by(|a, b| share(b).total_cmp(&share(a)));
    let mut trees: Vec<Stem> = Vec::new();
    for s in kept {
        let branch = trees
            .iter()
            .any(|k| (k.x - s.x).hypot(k.y - s.y) <= BRANCH_REACH_M && share(k) >= 2.0 * share(&s));
        if branch {
            tracing::debug!(
                x = s.x,
                y = s.y,
                slices = s.n_slices,
                "a branch of a stronger stem beside it, not a tree"
            );
        } else {
            trees.push(s);
        }
    }
    // A stable, spatial order for the ids: west to east, then south to north.
    trees.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    *stems = trees;
}

/// The `q` quantile of `v` (0 ≤ q ≤ 1), the value of rank round((n − 1) q), found in place
/// without a full sort; NaN for no values.
pub(crate) fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The part of the slices' circle RMSE (m) that a DBH keeps however many slices it rests on.
/// The slices of a stem share what the sensor and the registration did to it (each SLAM pass's
/// offset, the range noise's bias), so the regression's standard error, which takes them as
/// independent, shrinks where the error does not: on simulated MLS seed 11 (1.5 cm range
/// noise, drift up to 3 cm) the DBH errors were 0.42 cm rms, with standard errors of
/// 0.03–0.12 cm and slice RMSEs about 1.2 cm.
const SHARED_ERROR_PER_RMSE: f64 = 0.35;

/// The relative sd of a DBH (to the tape's) that an oval stem seen from one side carries, by the
/// slices' arc coverage. Slices of one stem share its section, so their scatter (the regression's
/// standard error) misses it: a calliper across the line of sight reads whichever width faces
/// the scanner, and a short arc the curvature of whichever flank it sees, between b²/a and a²/b.
/// Stem sections are oval by a few per cent (Matérn 1956, on the geometry of stem sections; the
/// simulator draws a/b up to 1.12): single-scan TLS DBH errors on simulated
/// seeds 11–18 were 2.5 % (rms) at arc coverage 0.3–0.5, 3.6 % at 0.2–0.3 and 5.3 % below 0.2,
/// where the regression's standard errors were 0.13–0.16, 0.19 and 0.49 cm. Stems seen all
/// round (arc coverage 0.9 and more, as MLS or merged scans) average their flanks: none.
pub(crate) fn one_view_shape_sd(arc: f64) -> f64 {
    let one_side = 0.025 + 0.03 * ((0.3 - arc) / 0.15).clamp(0.0, 1.0);
    one_side * ((0.9 - arc) / 0.3).clamp(0.0, 1.0)
}

/// Tukey's biweight of residual `r` at robust scale `s` (c = 4.685 s: 95 % efficiency under
/// normal errors).
pub(crate) fn tukey_biweight(r: f64, s: f64) -> f64 {
    let u = r / (4.685 * s);
    if u.abs() < 1.0 {
        (1.0 - u * u).powi(2)
    } else {
        0.0
    }
}

/// y = a + b x by iteratively reweighted least squares with Tukey's biweight (c = 4.685 robust
/// sd); returns (a, b, standard error of a).
pub(crate) fn robust_line(x: &[f64], y: &[f64]) -> (f64, f64, f64) {
    let n = x.len();
    let mut w = vec![1.0; n];
    let (mut a, mut b) = (median(y.to_vec()), 0.0);
    for _ in 0..20 {
        let sw: f64 = w.iter().sum();
        if sw <= 0.0 {
            break;
        }
        let mx = x.iter().zip(&w).map(|(v, w)| v * w).sum::<f64>() / sw;
        let my = y.iter().zip(&w).map(|(v, w)| v * w).sum::<f64>() / sw;
        let sxx: f64 = x.iter().zip(&w).map(|(v, w)| w * (v - mx).powi(2)).sum();
        let sxy: f64 = x
            .iter()
            .zip(y)
            .zip(&w)
            .map(|((u, v), w)| w * (u - mx) * (v - my))
            .sum();
        b = if sxx > 1e-12 { sxy / sxx } else { 0.0 };
        a = my - b * mx;
        let res: Vec<f64> = x.iter().zip(y).map(|(u, v)| v - a - b * u).collect();
        let mad = median(res.iter().map(|r| r.abs()).collect()) * 1.4826;
        let s = mad.max(1e-4);
        let nw: Vec<f64> = res.iter().map(|r| tukey_biweight(*r, s)).collect();
        if nw.iter().zip(&w).all(|(a, b)| (a - b).abs() < 1e-6) {
            break;
        }
        w = nw;
    }
    let res: Vec<f64> = x.iter().zip(y).map(|(u, v)| v - a - b * u).collect();
    let sw: f64 = w.iter().sum::<f64>().max(1.0);
    let s2 = res.iter().zip(&w).map(|(r, w)| w * r * r).sum::<f64>() / (sw - 2.0).max(1.0);
    (a, b, (s2 / sw).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stem(x: f64, y: f64, r: f64, n_slices: usize) -> Stem {
        Stem {
            x,
            y,
            r_seed: r,
            dbh: Some(2.0 * r),
            dbh_se: None,
            lean_deg: 0.0,
            slope_x: 0.0,
            slope_y: 0.0,
            points: vec![0; 10 * n_slices],
            n_slices,
            n_levels: 26,
            span: 0.1 * n_slices as f64,
            rmse: None,
            arc_coverage: None,
            circular_sd: None,
            quality: 0.5,
            note: String::new(),
            lowest_slice: (0.5, 2.0 * r),
        }
    }

    #[test]
    fn sparse_stems_need_most_of_their_sampled_levels() {
        assert_eq!(fewest_slices(9, 26), 9);
        assert_eq!(fewest_slices(9, 10), 6);
        assert_eq!(fewest_slices(9, 13), 8);
        assert_eq!(fewest_slices(9, 5), 4);
        assert_eq!(fewest_slices(9, 0), 4);
        assert_eq!(fewest_slices(4, 26), 4);
        assert_eq!(fewest_slices(3, 2), 3);
    }

    #[test]
    fn a_lean_is_carried_down_no_further_than_its_span() {
        // Seen from 5.3 m up over 1 m, leaning 0.2 m a metre: placed 0.2 m, not 0.8 m, from
        // the point under its lowest slice.
        let mut s = stem(1.0, 2.0, 0.1, 10);
        (s.slope_x, s.span, s.lowest_slice.0) = (0.2, 1.0, 5.3);
        let at_h0 = s.x + s.slope_x * 4.0;
        lean_within_reach(&mut s);
        assert!((s.x + s.slope_x * 4.0 - at_h0).abs() < 1e-12);
        assert!((s.x - (at_h0 - 0.2)).abs() < 1e-12 && (s.slope_x - 0.05).abs() < 1e-12);
        assert!((s.lean_deg - 0.05f64.atan().to_degrees()).abs() < 1e-9);
        // A curve that spans the distance keeps its lean.
        let mut t = stem(1.0, 2.0, 0.1, 30);
        (t.slope_x, t.span, t.lowest_slice.0) = (0.2, 3.0, 3.0);
        lean_within_reach(&mut t);
        assert_eq!((t.x, t.slope_x), (1.0, 0.2));
    }

    #[test]
    fn duplicates_and_branches_beside_a_stem_are_dropped() {
        let mut s = vec![
            stem(0.0, 0.0, 0.12, 24),
            // The same stem found twice (closer than the two radii, its fitted one the wider).
            stem(0.15, 0.0, 0.05, 10),
            // Short vertical arcs within the crown: a branch, however wide its circle.
            stem(0.8, 0.3, 0.1, 7),
            stem(-1.1, 0.4, 0.09, 12),
            // A neighbour seen on as many levels, and a weak stem further out: trees.
            stem(0.0, 0.9, 0.1, 20),
            stem(2.0, 0.0, 0.1, 5),
        ];
        remove_duplicates(&mut s);
        let at: Vec<(f64, f64)> = s.iter().map(|s| (s.x, s.y)).collect();
        assert_eq!(at, vec![(0.0, 0.0), (0.0, 0.9), (2.0, 0.0)]);
        let mut none: Vec<Stem> = Vec::new();
        remove_duplicates(&mut none);
        assert!(none.is_empty());
    }

    #[test]
    fn a_stem_seen_from_one_side_keeps_its_sections_ovality_in_the_dbh_error() {
        // Short arcs see one flank's curvature; half a section, a calliper's width; all round,
        // the flanks average out.
        assert!((one_view_shape_sd(0.1) - 0.055).abs() < 1e-12);
        assert!((one_view_shape_sd(0.45) - 0.025).abs() < 1e-12);
        assert_eq!(one_view_shape_sd(0.95), 0.0);
        let arcs: Vec<f64> = (0..=20).map(|k| k as f64 * 0.05).collect();
        for w in arcs.windows(2) {
            assert!(one_view_shape_sd(w[1]) <= one_view_shape_sd(w[0]));
        }
    }

    #[test]
    fn robust_line_ignores_an_outlier() {
        let x: Vec<f64> = (0..10).map(|i| i as f64 * 0.1).collect();
        let mut y: Vec<f64> = x.iter().map(|v| 0.3 - 0.01 * v).collect();
        y[3] = 0.5;
        let (a, b, _) = robust_line(&x, &y);
        assert!((a - 0.3).abs() < 1e-6 && (b + 0.01).abs() < 1e-5, "{a} {b}");
    }

    /// An oval stem's readings keep one ratio to their circles (here 0.96, slightly off round);
    /// three slices a shrub widened by 15 % stray from it, and so does none of the rest.
    #[test]
    fn silhouettes_widened_by_a_shrub_are_astray() {
        let slice = |h: f64, r: f64, d: f64, calliper: bool| Slice {
            h,
            x: 0.0,
            y: 0.0,
            r,
            d,
            calliper,
            shape_factor: 1.0,
            rmse: 0.002,
            arc: 0.4,
            csd: 1.0,
            inliers: vec![],
            section: None,
        };
        let mut slices: Vec<Slice> = (0..12)
            .map(|k| {
                let r = 0.2 - 0.002 * k as f64;
                let wobble = 1.0 + 0.01 * (k as f64 * 1.7).sin();
                slice(0.8 + 0.1 * k as f64, r, 2.0 * r * 0.96 * wobble, true)
            })
            .collect();
        for s in &mut slices[..3] {
            s.d *= 1.15;
        }
        let astray = silhouettes_astray(&slices, SILHOUETTE_TOL);
        assert_eq!(astray, (0..12).map(|k| k < 3).collect::<Vec<_>>());
        // Circles (no calliper) are never astray, and four readings are too few to judge.
        slices[5].calliper = false;
        slices[5].d = 1.3 * slices[5].r;
        assert!(!silhouettes_astray(&slices, SILHOUETTE_TOL)[5]);
        assert!(silhouettes_astray(&slices[..4], SILHOUETTE_TOL)
            .iter()
            .all(|a| !a));
    }
}
