//! Stem candidates in the breast-height band.
//!
//! The band is thinned to one point per small voxel (so that near and far stems weigh alike),
//! clustered by DBSCAN, and a cluster is kept when it is compact, spans the band vertically (a
//! stem, not a branch or a low shrub top), and a RANSAC circle of a plausible radius explains at
//! least 40 % of it. A cluster with no such circle is tried again set upright by its points'
//! drift with height (a thin, leaning stem's band fills in), and the candidate keeps that drift.

use super::height::Axis;
use super::Inventory;
use crate::cloud::PointCloud;
use crate::cluster::{dbscan, k_distance_knee, Dbscan};
use crate::fit::{fit_circle_sampled, Ransac};
use rayon::prelude::*;

/// A stem candidate, in the local frame (coordinates minus the inventory's origin).
#[derive(Clone, Debug)]
pub struct Candidate {
    /// The circle's centre at height above ground `h`.
    pub x: f64,
    pub y: f64,
    pub r: f64,
    pub n: usize,
    pub h: f64,
    /// The centre's drift per metre of height, when the band's points were set upright by
    /// it (a leaning stem); zero otherwise.
    pub drift: [f64; 2],
}

impl Candidate {
    /// The centre at height `h`, moved along the candidate's drift.
    pub fn at(&self, h: f64) -> (f64, f64) {
        (
            self.x + self.drift[0] * (h - self.h),
            self.y + self.drift[1] * (h - self.h),
        )
    }
}

#[derive(Clone, Debug)]
pub struct Detection {
    pub candidates: Vec<Candidate>,
    pub eps: f64,
}

/// Candidates from the breast-height band and from the bands above and below it (stems hidden
/// by shrubs at 1.3 m are often visible higher up), merged: a candidate of another band is kept
/// unless an earlier one is the same stem ([`same_stem`]). The surface points of the `known` stems (axes in the
/// local frame) are left out of the clusters' circle fits: a later look, which seeks only
/// stems not yet found, would otherwise fit every known stem again in each of its bands.
pub fn detect(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    origin: [f64; 2],
    p: &Inventory,
    known: &[Axis],
) -> Detection {
    let w = p.band.1 - p.band.0;
    let bands = [
        p.band,
        (p.band.1, p.band.1 + w),
        (p.band.1 + w, p.band.1 + 2.0 * w),
        ((p.band.0 - w).max(0.3), p.band.0),
    ];
    // Thin the union of the bands once (one point per voxel), then cut it into bands.
    let lo = bands.iter().map(|b| b.0).fold(f64::MAX, f64::min);
    let hi = bands.iter().map(|b| b.1).fold(f64::MIN, f64::max);
    let thinned = thin(cloud, hag, ground, origin, p.thin, (lo, hi));
    let mut all: Vec<Candidate> = Vec::new();
    let mut eps0 = None;
    for band in bands {
        if band.1 - band.0 < 0.1 {
            continue;
        }
        // The breast-height band sets ε (its k-distance knee); the other bands reuse it.
        let pts: Vec<[f64; 3]> = thinned
            .iter()
            .copied()
            .filter(|q| q[2] >= band.0 && q[2] <= band.1)
            .collect();
        let d = detect_band(pts, p, band, eps0, known);
        eps0.get_or_insert(d.eps);
        for c in d.candidates {
            if !all.iter().any(|a| same_stem(a, &c)) {
                all.push(c);
            }
        }
    }
    Detection {
        candidates: all,
        eps: eps0.unwrap_or(p.eps_range.0),
    }
}

/// Whether two bands' candidates are one stem: each centre within the smaller circle. Overlap
/// alone is not enough: a band's cluster can hold a stem and its neighbour, and RANSAC may
/// then draw one wide circle through both near sides; a circle that overlapped it would have
/// hidden a stem seen cleanly in another band. On spanner's MLS clip a 44 cm stem, a full
/// ring in every band, was lost so behind an 87 cm circle of the breast-height band (which
/// then failed as a stem curve); kept, it is found (20 → 22 stems in the clip). The stems that
/// two overlapping candidates give are thinned by `curve::remove_duplicates`.
/// A leaning stem's candidates, each set upright about its own band, are compared at one
/// height along the drift either knows.
fn same_stem(a: &Candidate, c: &Candidate) -> bool {
    let drift = if c.drift != [0.0, 0.0] { c.drift } else { a.drift };
    let (cx, cy) = (c.x + drift[0] * (a.h - c.h), c.y + drift[1] * (a.h - c.h));
    (a.x - cx).hypot(a.y - cy) <= a.r.min(c.r)
}

/// One point per voxel of `size` among the non-ground points with height above ground in
/// `range`, in the local frame.
fn thin(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    origin: [f64; 2],
    size: f64,
    range: (f64, f64),
) -> Vec<[f64; 3]> {
    let kept = (0..cloud.len()).filter(|&i| !ground[i] && hag[i] >= range.0 && hag[i] <= range.1);
    first_per_voxel(cloud, hag, origin, size, kept)
        .into_iter()
        .map(|i| [cloud.x[i] - origin[0], cloud.y[i] - origin[1], hag[i]])
        .collect()
}

/// Of the points `idx`, the first (lowest index) in each voxel of `size` over (x, y in the
/// local frame, height above ground), in the voxels' order: deterministic whatever the
/// threads.
pub(super) fn first_per_voxel(
    cloud: &PointCloud,
    hag: &[f64],
    origin: [f64; 2],
    size: f64,
    idx: impl Iterator<Item = usize>,
) -> Vec<usize> {
    // Compact keys (12 + 4 bytes a point): the TLS band holds millions of points.
    let mut keyed: Vec<([i32; 3], u32)> = idx
        .map(|i| {
            let q = [cloud.x[i] - origin[0], cloud.y[i] - origin[1], hag[i]];
            (q.map(|v| (v / size).floor() as i32), i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.dedup_by_key(|e| e.0);
    keyed.into_iter().map(|(_, i)| i as usize).collect()
}

fn detect_band(
    pts: Vec<[f64; 3]>,
    p: &Inventory,
    band: (f64, f64),
    eps_known: Option<f64>,
    known: &[Axis],
) -> Detection {
    let eps = p
        .eps
        .or(eps_known)
        .or_else(|| k_distance_knee(&pts, p.min_pts, 20_000))
        .unwrap_or(0.5 * (p.eps_range.0 + p.eps_range.1))
        .clamp(p.eps_range.0, p.eps_range.1);
    let labels = dbscan(
        &pts,
        &Dbscan {
            eps,
            min_pts: p.min_pts,
        },
    );
    let members = crate::cluster::members(&labels);
    let band = band.1 - band.0;
    // Clusters are independent: fit them on all cores, keeping the clusters' order.
    let candidates = members
        .par_iter()
        .flat_map_iter(|m| cluster_stems(&pts, m, p, band, known))
        .collect();
    Detection { candidates, eps }
}

/// How far from a known stem's axis its points are left out (m): its radius with room for an
/// oval section and bark noise. A stem found later must stand clear of it by its own radius
/// plus 0.3 m (`measure_stems`), so none of its points lie this near.
fn known_reach(a: &Axis) -> f64 {
    1.15 * a.r + 0.05
}

/// The stem circles in one cluster of the band (of height `band`), taken out one by one, among
/// the cluster's points that are not on a `known` stem.
fn cluster_stems(pts: &[[f64; 3]], m: &[usize], p: &Inventory, band: f64, known: &[Axis]) -> Vec<Candidate> {
    if m.len() < 3 * p.min_pts {
        return Vec::new();
    }
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for &i in m {
        for k in 0..3 {
            lo[k] = lo[k].min(pts[i][k]);
            hi[k] = hi[k].max(pts[i][k]);
        }
    }
    if hi[2] - lo[2] < 0.4 * band {
        tracing::debug!(
            x = lo[0],
            y = lo[1],
            dz = hi[2] - lo[2],
            "cluster rejected: too flat for a stem"
        );
        return Vec::new();
    }
    let mid = 0.5 * (lo[2] + hi[2]) - 1.3;
    let near: Vec<&Axis> = known
        .iter()
        .filter(|a| {
            let reach = known_reach(a) + (hi[2] - lo[2]) * a.slope_x.hypot(a.slope_y);
            let (ax, ay) = (a.x + a.slope_x * mid, a.y + a.slope_y * mid);
            ax > lo[0] - reach && ax < hi[0] + reach && ay > lo[1] - reach && ay < hi[1] + reach
        })
        .collect();
    let off_known = |q: &[f64; 3]| {
        let dh = q[2] - 1.3;
        near.iter()
            .all(|a| (q[0] - a.x - a.slope_x * dh).hypot(q[1] - a.y - a.slope_y * dh) > known_reach(a))
    };
    let mine: Vec<[f64; 3]> = m.iter().map(|&i| pts[i]).filter(|q| off_known(q)).collect();
    let compact = (hi[0] - lo[0]).hypot(hi[1] - lo[1]) <= 1.5 * p.max_dbh + 0.3;
    let plain: Vec<[f64; 2]> = mine.iter().map(|q| [q[0], q[1]]).collect();
    let zm = 0.5 * (lo[2] + hi[2]);
    let found = take_circles(plain, p, compact, zm, [0.0, 0.0]);
    if !found.is_empty() {
        return found;
    }
    // A leaning stem's ring moves across the band (10° over 0.6 m: 11 cm), and a thin one's
    // projection fills in, so it fails as hollow. The cluster's points are then set upright
    // by their drift with height and tried again. (Tried first, the drift of a stem with a
    // shrub beside it would skew a circle that the plain projection finds.)
    match drift_per_metre(&mine) {
        // Upright, a drift under 1 cm across the band would change nothing.
        Some((bx, by)) if bx.hypot(by) * band > 0.01 => {
            let upright: Vec<[f64; 2]> = mine
                .iter()
                .map(|q| [q[0] - bx * (q[2] - zm), q[1] - by * (q[2] - zm)])
                .collect();
            take_circles(upright, p, compact, zm, [bx, by])
        }
        _ => found,
    }
}

/// The least-squares drift of x and y per metre of height over the points, `None` when they
/// span no height or the drift is steeper than 45°.
fn drift_per_metre(q: &[[f64; 3]]) -> Option<(f64, f64)> {
    let n = q.len() as f64;
    let mz = q.iter().map(|p| p[2]).sum::<f64>() / n;
    let mx = q.iter().map(|p| p[0]).sum::<f64>() / n;
    let my = q.iter().map(|p| p[1]).sum::<f64>() / n;
    let szz: f64 = q.iter().map(|p| (p[2] - mz).powi(2)).sum();
    if !(szz > 1e-9) {
        return None;
    }
    let bx = q.iter().map(|p| (p[0] - mx) * (p[2] - mz)).sum::<f64>() / szz;
    let by = q.iter().map(|p| (p[1] - my) * (p[2] - mz)).sum::<f64>() / szz;
    (bx.hypot(by) <= 1.0).then_some((bx, by))
}

/// Stem circles taken out of a cluster's projected points one by one while they look like
/// stems: a cluster may hold a stem and the shrub or branch touching it, or two stems.
/// `compact`: the cluster is no wider than one stem, whose circle must then explain 40 % of it.
/// The points are the band's at height `h`, set upright by `drift` (per metre).
fn take_circles(
    mut xy: Vec<[f64; 2]>,
    p: &Inventory,
    compact: bool,
    h: f64,
    drift: [f64; 2],
) -> Vec<Candidate> {
    let mut candidates = Vec::new();
    for round in 0..4 {
        if xy.len() < 3 * p.min_pts {
            break;
        }
        let how = Ransac {
            threshold: 1.5 * p.fit_threshold,
            iterations: 250,
            seed: p.seed ^ round,
            min_r: 0.5 * p.min_dbh,
            max_r: 0.5 * p.max_dbh,
            interior_penalty: 2.0,
        };
        let Ok(c) = fit_circle_sampled(&xy, &how, 1500) else {
            break;
        };
        // A stem's section is hollow: few points well inside the circle.
        let inside = xy
            .iter()
            .filter(|q| (q[0] - c.x).hypot(q[1] - c.y) < 0.7 * c.r)
            .count();
        let enough = if compact && round == 0 {
            c.n as f64 >= 0.4 * xy.len() as f64
        } else {
            c.n >= 3 * p.min_pts
        };
        if !enough || c.arc_coverage < 0.08 || inside as f64 > 0.15 * c.n as f64 {
            tracing::debug!(
                x = c.x,
                y = c.y,
                r = c.r,
                inliers = c.n,
                n = xy.len(),
                inside,
                "no (more) stem circles in the cluster"
            );
            break;
        }
        candidates.push(Candidate {
            x: c.x,
            y: c.y,
            r: c.r,
            n: c.n,
            h,
            drift,
        });
        let reach = c.r + 3.0 * p.fit_threshold;
        xy.retain(|q| (q[0] - c.x).hypot(q[1] - c.y) > reach);
    }
    candidates
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two full rings through the band 0.6–2.0 m (2 mm of jitter), the second 1 m east.
    fn two_stems() -> (PointCloud, Vec<f64>) {
        let mut pts = Vec::new();
        for (cx, r) in [(0.0, 0.15), (1.0, 0.1)] {
            for k in 0..140 {
                let h = 0.6 + 0.01 * k as f64;
                for a in 0..60 {
                    let t = a as f64 / 60.0 * std::f64::consts::TAU + 0.1 * k as f64;
                    let e = 0.002 * ((k * 7 + a * 13) % 5) as f64 / 4.0;
                    pts.push([cx + (r + e) * t.cos(), (r + e) * t.sin(), h]);
                }
            }
        }
        let hag = pts.iter().map(|p| p[2]).collect();
        (PointCloud::from_xyz(&pts), hag)
    }

    #[test]
    fn a_thin_leaning_stem_is_found_though_its_band_fills_in() {
        // A 13 cm stem leaning 10°: across the 0.6 m band its ring moves 11 cm, more than its
        // radius, so the band's projection is a filled patch (treeiso's TLS stand: a 15 cm
        // pine leaning 4° among voxelised points, found only from 5 m up, with no DBH).
        let (r, lean) = (0.065, 10f64.to_radians().tan());
        let mut pts = Vec::new();
        for k in 0..270 {
            let h = 0.3 + 0.01 * k as f64;
            for a in 0..40 {
                let t = a as f64 / 40.0 * std::f64::consts::TAU + 0.37 * k as f64;
                pts.push([lean * h + r * t.cos(), r * t.sin(), h]);
            }
        }
        let hag: Vec<f64> = pts.iter().map(|p| p[2]).collect();
        let cloud = PointCloud::from_xyz(&pts);
        let ground = vec![false; cloud.len()];
        let found = detect(&cloud, &hag, &ground, [0.0, 0.0], &Inventory::tls(), &[]).candidates;
        assert_eq!(found.len(), 1, "{found:?}");
        let c = &found[0];
        assert!((c.r - r).abs() < 0.01, "{c:?}");
        // Set upright about the middle of its band, it stands on the axis at that height.
        assert!(c.y.abs() < 0.02 && (0.9..1.7).contains(&(c.x / lean)), "{c:?}");
    }

    #[test]
    fn candidates_are_one_stem_only_when_each_centre_lies_in_the_smaller_circle() {
        let c = |x: f64, r: f64| Candidate {
            x,
            y: 0.0,
            r,
            n: 50,
            h: 1.3,
            drift: [0.0, 0.0],
        };
        // One stem seen in two bands: centres a few centimetres apart.
        assert!(same_stem(&c(0.0, 0.22), &c(0.03, 0.21)));
        // A wide circle drawn through two stems' near sides, and one of the stems (spanner's
        // MLS clip: 0.44 m and 0.22 m radii, 0.6 m apart): both are kept for the stem curves.
        assert!(!same_stem(&c(0.0, 0.44), &c(0.6, 0.22)));
        assert!(!same_stem(&c(0.6, 0.22), &c(0.0, 0.44)));
    }

    #[test]
    fn a_known_stem_is_not_fitted_again() {
        let (cloud, hag) = two_stems();
        let ground = vec![false; cloud.len()];
        let p = Inventory::tls();
        let both = detect(&cloud, &hag, &ground, [0.0, 0.0], &p, &[]);
        let mut xs: Vec<f64> = both.candidates.iter().map(|c| c.x).collect();
        xs.sort_by(f64::total_cmp);
        assert_eq!(xs.len(), 2, "{:?}", both.candidates);
        assert!(xs[0].abs() < 0.01 && (xs[1] - 1.0).abs() < 0.01, "{xs:?}");
        // The first stem known: only the second is a candidate.
        let known = Axis {
            x: 0.0,
            y: 0.0,
            slope_x: 0.0,
            slope_y: 0.0,
            r: 0.15,
        };
        let rest = detect(&cloud, &hag, &ground, [0.0, 0.0], &p, &[known]);
        assert_eq!(rest.candidates.len(), 1, "{:?}", rest.candidates);
        let c = &rest.candidates[0];
        assert!((c.x - 1.0).abs() < 0.01 && (c.r - 0.1).abs() < 0.005, "{c:?}");
    }
}
