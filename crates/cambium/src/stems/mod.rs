//! The stem inventory: from a raw cloud of a forest plot to one row per tree with position,
//! DBH and height, each with its quality. `inventory(&cloud, &Inventory::tls())`.
//!
//! Stages (each its own file):
//! 1. terrain: CSF ground, TIN, height above ground of every point;
//! 2. [`detect`]: a breast-height band, thinned, clustered by DBSCAN (ε from the k-distance
//!    knee), clusters kept if a circle explains them;
//! 3. [`curve`]: for each candidate, circles in thin slices from 0.5 to 3 m around a stem axis
//!    that follows the lean, and DBH at 1.3 m from a robust line through the slice diameters —
//!    robust to one bad slice and to root flare; `section`: each slice's diameter from its
//!    cross-section (calliper widths, ellipses sharing the stem's shape);
//! 4. `scanners`: where the scanners stood (given, the file's scan poses, or found from the
//!    stems' lit sides and the ground returns crowding round each tripod);
//! 5. `tree_heights`: each stem's treetop in the canopy model; [`height`]: every vegetation
//!    voxel goes to the stem it is nearest to along the voxel graph (multi-source Dijkstra),
//!    a crown's answer its highest voxel; whether a scanner saw over each top
//!    ([`visibility`], [`walk`]); [`stand_curve`]: the stand's height–diameter curve settles
//!    each tree's answers.

pub mod curve;
pub mod detect;
pub mod height;
mod scanners;
mod section;
pub mod stand_curve;
mod tree_heights;
pub mod tripods;
pub mod trunk;
pub mod visibility;
pub mod walk;

use crate::cloud::PointCloud;
use crate::index::KdTree;
use crate::io::Progress;
use crate::terrain::{self, Collision, Csf, Tin};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The kind of scanner: sets defaults for noise, density and the breast-height band.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Platform {
    Tls,
    Mls,
    Uls,
}

impl std::str::FromStr for Platform {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tls" => Ok(Platform::Tls),
            "mls" => Ok(Platform::Mls),
            "uls" => Ok(Platform::Uls),
            _ => Err(format!("unknown platform '{s}' (tls, mls, uls)")),
        }
    }
}

/// Inventory settings. `Inventory::tls()`, `::mls()`, `::uls()` give the platform defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Inventory {
    pub platform: Platform,
    pub ground: Csf,
    /// Height-above-ground band of the detection slice (m). TLS 1.0–1.6; ULS 1.05–1.525 as in
    /// the UAV-LiDAR study.
    pub band: (f64, f64),
    /// Voxel size that thins the detection slice to an even density (m).
    pub thin: f64,
    /// DBSCAN ε (m); `None` takes the knee of the k-distance curve (Kneedle), clamped to
    /// `eps_range`.
    pub eps: Option<f64>,
    pub eps_range: (f64, f64),
    pub min_pts: usize,
    /// Inlier band of the RANSAC circle fits (m): ~3 × the range noise.
    pub fit_threshold: f64,
    pub min_dbh: f64,
    pub max_dbh: f64,
    /// Slices of the stem curve: lowest and highest centre, spacing and thickness (m).
    pub curve: (f64, f64),
    pub slice_step: f64,
    pub slice_thickness: f64,
    /// Fewest points of a slice for a circle (below: the level counts as not sampled).
    #[serde(default = "default_slice_min_points")]
    pub slice_min_points: usize,
    /// Voxel size of the crown segmentation for heights (m).
    pub height_voxel: f64,
    /// Extra cost, per metre, of a step of the crown graph away from the axis of the tree it
    /// grows (0: each voxel joins the stem nearest along the graph). A crown seen from all
    /// sides is grown from its own stem, not through a neighbour's touching foliage.
    #[serde(default)]
    pub crown_outward_cost: f64,
    pub seed: u64,
    /// The cloud's z is already height above ground (a normalised cloud or a breast-height
    /// slice, as FORTLS and lidR examples ship): no terrain is computed, and when the cloud is
    /// a thin slice, stems are measured from the slices it has.
    #[serde(default)]
    pub normalized: bool,
    /// Fewest accepted slices, and least vertical span between them (m), for a stem; a stem
    /// sampled on few levels needs fewer: 60 % of the levels that hold ten points, at least four.
    #[serde(default = "default_min_curve")]
    pub min_curve: (usize, f64),
    /// Measure one-sided slices by their silhouette's width (a calliper reading) rather than
    /// the curvature of the visible arc: right for scans from fixed positions (TLS), whose hits
    /// on a stem share one line of sight; wrong for a moving sensor's many.
    #[serde(default)]
    pub caliper: bool,
    /// Slices whose circle wraps at least this share of the stem (arc coverage) are measured by
    /// ellipses that share the stem's shape (`fit::fit_ellipses_sharing_shape`: a centre and
    /// size per slice, one ellipticity and orientation for the stem, held by a prior of a few
    /// per cent), whose tape diameters a partial arc of an oval stem does not bias as it does a
    /// circle's; `None`: circles only. Default 0.15: on simulated single TLS scans (seeds
    /// 11–17) DBH RMSE 0.93 cm (0.99 from 0.25, 0.93 from 0.10; 1.20 with an oval per slice
    /// and the same prior from 0.25, 1.31 with free ovals from 0.6); seeds 18–22, not used in
    /// choosing it, 1.04 (1.07 from 0.25, 1.03 from 0.10, 1.13 an oval per slice).
    #[serde(default = "default_oval_min_arc")]
    pub oval_min_arc: Option<f64>,
    /// Look again for stems hidden at breast height but seen higher up (occluded by shrubs or
    /// other stems from a single scan position): found at 2.4–4.8 m, then 4.8–7.2 m, their DBH
    /// from the stem curve's line when it starts within `MAX_DBH_REACH_M` of 1.3 m.
    #[serde(default)]
    pub hidden_base: bool,
    /// When the points carry GPS times, a stem's points are split into the scanner's passes and
    /// each pass's offset (SLAM drift, or a registration error between scans) is measured across
    /// the slices (`fit::fit_circle_passes`) and taken out before the slices' circles are fitted,
    /// so that the offsets do not widen the stem; a pass ends where a stem's times jump by more
    /// than this (s). `None` fits one circle through all passes.
    #[serde(default = "default_pass_gap")]
    pub pass_gap_s: Option<f64>,
    /// Longest pass (s): a stem in sight for longer is split into parts this long, each with its
    /// own offset (and drift rate, with `pass_velocity`), since SLAM drift changes over seconds;
    /// `None`: passes end only at time gaps. Default 5 s: on the simulated MLS plots (drift up
    /// to 3 cm and 0.1° over 40 s, a rotating head; seeds 11–15) DBH RMSE 0.42–0.50 cm (mean
    /// 0.45), 2.5 s parts 0.37–0.53 (mean 0.45); with a fixed offset a part, 5 s 0.36–0.73
    /// (mean 0.55), 2.5 s 0.33–0.57 (mean 0.47), no parts 0.70 on average: shorter parts leave
    /// less drift in but each sees less of the stem.
    #[serde(default = "default_pass_max")]
    pub pass_max_s: Option<f64>,
    /// Each pass's offset moves at its own velocity, fitted with it: for a moving scanner, whose
    /// drift changes while a stem is in sight (default for MLS). Not for static scans: a
    /// scanner turning past a stem sees its edges at different times, so a velocity there
    /// shears the arc and reads as a change of radius (merged simulated TLS scans, seed 12:
    /// DBH RMSE 1.21 → 1.41 cm with it).
    #[serde(default)]
    pub pass_velocity: bool,
    /// Scan positions (x, y, z in the input's CRS) of a terrestrial scan, which tell a top in
    /// open sight from a crown cut short by foliage in front (`visibility`). `None`: for
    /// `Platform::Tls`, the cloud's own scan origins (E57 scan poses) or else the scans'
    /// positions found: a single scan's where its stems' lit sides face
    /// (`visibility::scan_positions`), merged scans' where each crowds the ground round its
    /// tripod (`tripods::Ground::tripods`); none for the other
    /// platforms. `Some(vec![])`: none. With more than one position (given or found), stems are
    /// measured without the calliper: merged scans see them from several sides.
    #[serde(default)]
    pub scanners: Option<Vec<[f64; 3]>>,
    /// A moving scanner's trajectory, (time s, x, y, z) in the cloud's frame and the time of
    /// its GPS-time column: with it, a crown top above what the scanner could look up to from
    /// its path ([`visibility::ViewCeiling`]: a fixed-tilt backpack sensor) is not counted as
    /// seen, and its height is a lower bound for the stand's height–diameter curve.
    #[serde(default)]
    pub trajectory: Option<Vec<[f64; 4]>>,
    /// Without a `trajectory`, read a mobile scanner's walk from its points' GPS times
    /// ([`walk::estimate`]) for the view ceiling (MLS only).
    #[serde(default = "yes")]
    pub estimate_trajectory: bool,
    /// Weight each point of a slice's circle fit by its return intensity
    /// (`fit::circle::intensity_weights`, scaled on the stem zone's 5th–95th percentiles), so
    /// weak returns — mixed pixels at a stem's silhouette, leaves, twigs — pull the circle less.
    /// Off by default: on simulated single TLS scans (intensity falling with range and
    /// incidence) it helped some plots and hurt more — seeds 11–17 DBH RMSE mean 0.93 → 0.97 cm
    /// (seed 12 0.80 → 0.70 but a stem lost, seed 16 0.65 → 0.97), seeds 18–22 1.04 → 1.06 —
    /// and real scanners' intensities differ by make and range correction. Ignored when the
    /// cloud has no intensity.
    #[serde(default)]
    pub intensity_weights: bool,
    /// A last look for stems too sparsely hit at breast height for slices (UAV LiDAR): one
    /// tapering cylinder through each trunk's points below the crowns ([`trunk`]). `None` (TLS,
    /// MLS): no such look.
    #[serde(default)]
    pub trunks: Option<trunk::Trunks>,
}

/// Farthest a stem curve's line is carried down to 1.3 m for a DBH (m): a stem seen only from
/// higher up is listed with its position and height, and the diameter where it was seen.
/// Taper varies between trees and steepens towards the root flare, so a line through slices
/// from 5–6 m misses the DBH by ~10 % (3.6 cm on a 34 cm stem in the simulator).
const MAX_DBH_REACH_M: f64 = 3.0;

fn yes() -> bool {
    true
}

fn default_slice_min_points() -> usize {
    10
}

fn default_min_curve() -> (usize, f64) {
    (4, 0.7)
}

fn default_oval_min_arc() -> Option<f64> {
    Some(0.15)
}

fn default_pass_max() -> Option<f64> {
    Some(5.0)
}

fn default_pass_gap() -> Option<f64> {
    Some(2.0)
}

impl Inventory {
    pub fn tls() -> Inventory {
        Inventory {
            platform: Platform::Tls,
            ground: Csf {
                class_threshold: 0.2,
                collision: Collision::Lowest,
                ..Csf::default()
            },
            band: (1.0, 1.6),
            thin: 0.01,
            eps: None,
            eps_range: (0.03, 0.12),
            min_pts: 6,
            fit_threshold: 0.01,
            min_dbh: 0.04,
            max_dbh: 1.6,
            curve: (0.5, 3.0),
            slice_step: 0.1,
            slice_thickness: 0.1,
            slice_min_points: default_slice_min_points(),
            height_voxel: 0.25,
            crown_outward_cost: 0.0,
            seed: 1,
            normalized: false,
            min_curve: default_min_curve(),
            caliper: true,
            oval_min_arc: default_oval_min_arc(),
            hidden_base: true,
            pass_gap_s: default_pass_gap(),
            pass_max_s: default_pass_max(),
            pass_velocity: false,
            scanners: None,
            trajectory: None,
            estimate_trajectory: true,
            intensity_weights: false,
            trunks: None,
        }
    }

    pub fn mls() -> Inventory {
        Inventory {
            platform: Platform::Mls,
            fit_threshold: 0.025,
            caliper: false,
            hidden_base: false,
            thin: 0.015,
            eps_range: (0.04, 0.15),
            // Seen from many places along the path, a stem shows on most of its curve's 26
            // levels (on simulated MLS plots, seeds 11–15, every true stem on 25 or 26; a shrub
            // and a branch taken for stems on 5 and 8): a third of them, as if hidden up to 2.2 m.
            // A sparse cloud's stem, sampled on fewer levels, needs 60 % of those it was
            // sampled on (`curve::fewest_slices`).
            min_curve: (9, 0.8),
            // Simulated MLS plots, seeds 11–15: height RMSE 0.70 / 0.89 / 0.91 / 0.93 / 0.91 m
            // → 0.58 / 0.88 / 0.76 / 0.97 / 0.68 with a cost of 3 (1: 0.81 m on average, 8:
            // as 3), P, R and DBH unchanged. Not for single-scan TLS, whose crowns are seen
            // from one side (seeds 11–22: 1.78 → 1.82 m; the demo 1.50 → 1.53), nor for ULS,
            // from above (1500 pulses/m², seeds 11–13: 0.92 / 0.26 / 1.08 → 0.92 / 0.39 / 1.09).
            crown_outward_cost: 3.0,
            pass_velocity: true,
            ..Inventory::tls()
        }
    }

    pub fn uls() -> Inventory {
        Inventory {
            platform: Platform::Uls,
            ground: Csf {
                class_threshold: 0.3,
                collision: Collision::Lowest,
                ..Csf::default()
            },
            band: (1.05, 1.525),
            thin: 0.02,
            eps_range: (0.06, 0.3),
            min_pts: 4,
            fit_threshold: 0.035,
            curve: (0.6, 3.0),
            slice_thickness: 0.2,
            // Seen from above through the crowns, a stem gets a few points a level: with ten
            // a slice, simulated ULS plots (1500 pulses/m², seeds 11–13) kept 32–50 % of their
            // stems; with six 52–75 %, DBH RMSE 0.96–2.03 cm as before, one false stem in 52.
            // (Four found 64–83 %, but on spanner's UAS clip 17 stems, several 1.3–1.6 m
            // across or leaning 25–32°, where six find 6 and the TLS clip shows 9 trees.)
            slice_min_points: 6,
            // The UAV-LiDAR study accepted a stem circle only under 1 m across.
            max_dbh: 1.0,
            height_voxel: 0.4,
            caliper: false,
            hidden_base: false,
            trunks: Some(trunk::Trunks::default()),
            ..Inventory::tls()
        }
    }

    pub fn for_platform(p: Platform) -> Inventory {
        match p {
            Platform::Tls => Inventory::tls(),
            Platform::Mls => Inventory::mls(),
            Platform::Uls => Inventory::uls(),
        }
    }
}

impl Default for Inventory {
    fn default() -> Self {
        Inventory::tls()
    }
}

/// Column names of a tree table, in [`Tree`]'s field order.
pub const TREE_COLUMNS: &[&str] = &[
    "tree_id",
    "x",
    "y",
    "z",
    "dbh_m",
    "height_m",
    "lean_deg",
    "n_points",
    "n_slices",
    "rmse_m",
    "arc_coverage",
    "circular_sd",
    "dbh_se_m",
    "top_seen",
    "height_source",
    "quality",
    "note",
];

/// One tree of the inventory. Coordinates are in the input's CRS.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Tree {
    pub tree_id: u32,
    /// Stem centre at 1.3 m above the ground.
    pub x: f64,
    pub y: f64,
    /// Ground elevation at the stem.
    pub z: f64,
    pub dbh_m: Option<f64>,
    pub height_m: Option<f64>,
    pub lean_deg: f64,
    /// Stem points used by the stem curve.
    pub n_points: usize,
    /// Slices whose circle was accepted.
    pub n_slices: usize,
    /// Median RMSE of the accepted slice circles (m).
    pub rmse_m: Option<f64>,
    /// Arc coverage and circular sd of the slices nearest 1.3 m.
    pub arc_coverage: Option<f64>,
    pub circular_sd: Option<f64>,
    /// Standard error of the DBH (m): the slice regression's, and for a stem seen from one side
    /// the spread an oval section gives one view (`curve::one_view_shape_sd`).
    pub dbh_se_m: Option<f64>,
    pub top_seen: bool,
    /// Where the height comes from: `crown` (the highest voxel of the tree's segment),
    /// `treetop` (a CHM maximum on the stem's axis), `curve` (the stand's height–diameter
    /// curve, when the measurement was far off it, a lower bound below it, or a crown with no
    /// treetop of its own above it), or empty.
    pub height_source: &'static str,
    /// 0–1: agreement of slices, residuals and coverage.
    pub quality: f64,
    /// Why a value is missing or doubtful (empty when all is well).
    pub note: String,
}

impl Tree {
    /// As a row of a tree table, for evaluation.
    pub fn row(&self) -> crate::io::table::TreeRow {
        crate::io::table::TreeRow {
            id: Some(self.tree_id.to_string()),
            x: self.x,
            y: self.y,
            dbh_m: self.dbh_m,
            height_m: self.height_m,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StemError {
    #[error("the cloud is empty")]
    Empty,
    #[error("{0}")]
    Terrain(#[from] terrain::dtm::TerrainError),
    #[error("{0}")]
    Ground(#[from] terrain::GroundError),
    #[error("{0} scan positions given; at most {max} (each takes a {mb} MB range map)", max = MAX_SCANNERS, mb = visibility::MAP_MB)]
    TooManyScanners(usize),
    #[error("scan position {0:?} is not finite")]
    BadScanner([f64; 3]),
}

/// Most scan positions a TLS inventory takes (a range map each).
pub const MAX_SCANNERS: usize = 100;

/// What the inventory found, with the per-point labels for `--write-cloud`.
#[derive(Debug)]
pub struct InventoryResult {
    pub trees: Vec<Tree>,
    /// Per point: is ground.
    pub ground: Vec<bool>,
    /// Per point: tree id of the stem points (0 = none).
    pub stem_of: Vec<u32>,
    /// Per point: tree id from the crown segmentation (0 = none).
    pub tree_of: Vec<u32>,
    pub height_above_ground: Vec<f64>,
    pub eps_used: f64,
    pub candidates: usize,
    /// The scan positions that judged whether tops were in sight (given, or found).
    pub scanners: Vec<[f64; 3]>,
}

impl InventoryResult {
    /// Why no tree was found, for the user (`None` when some were): no points in the
    /// breast-height band, points there but no cluster, or candidates none of which held a stem.
    pub fn why_no_trees(&self, p: &Inventory) -> Option<String> {
        if !self.trees.is_empty() {
            return None;
        }
        let (lo, hi) = p.band;
        let in_band = self
            .height_above_ground
            .iter()
            .zip(&self.ground)
            .filter(|(h, g)| !**g && (lo..=hi).contains(*h))
            .count();
        let ground = self.ground.iter().filter(|g| **g).count();
        Some(if in_band == 0 {
            format!(
                "no stems: no point lies {lo}–{hi} m above the ground ({ground} ground points); \
                 a canopy-only or segmented cloud without its stem base has no breast height"
            )
        } else if self.candidates == 0 {
            format!(
                "no stems: the {in_band} points {lo}–{hi} m above the ground form no cluster of \
                 {} points (DBSCAN ε {:.3} m); too sparse for stems, or no trees",
                p.min_pts, self.eps_used
            )
        } else {
            let n = self.candidates;
            format!(
                "no stems: {n} cluster{} {lo}–{hi} m above the ground, but too few slices above \
                 {} fitted a circle {}–{} m across (a slice needs {} points on the stem); is \
                 --platform right for this cloud, and does the scan sample the stems densely enough?",
                if n == 1 { "" } else { "s" },
                if n == 1 { "it" } else { "each" },
                p.min_dbh,
                p.max_dbh,
                p.slice_min_points
            )
        })
    }
}

/// A plot to clip the result to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlotCircle {
    pub x: f64,
    pub y: f64,
    pub r: f64,
}

/// The stem curves of candidates, from the points of the curve's height range.
fn stem_curves(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    origin: [f64; 2],
    candidates: &[detect::Candidate],
    p: &Inventory,
) -> Vec<curve::Stem> {
    // Stem-zone points, indexed in 2D (local coordinates).
    let zone: Vec<usize> = (0..cloud.len())
        .filter(|&i| {
            !ground[i] && hag[i] >= p.curve.0 - p.slice_thickness && hag[i] <= p.curve.1 + p.slice_thickness
        })
        .collect();
    let zone_xy: Vec<[f64; 2]> = zone
        .iter()
        .map(|&i| [cloud.x[i] - origin[0], cloud.y[i] - origin[1]])
        .collect();
    let zone_tree = KdTree::build(&zone_xy);
    // Weights from the stem zone's own intensities, so shrubs and stems set the scale.
    let weights: Option<Vec<f64>> = match (&cloud.intensity, p.intensity_weights) {
        (Some(int), true) => {
            let of_zone = crate::fit::circle::intensity_weights(
                &zone.iter().map(|&i| int[i] as f64).collect::<Vec<_>>(),
            );
            let mut w = vec![0.0; cloud.len()];
            for (&i, v) in zone.iter().zip(of_zone) {
                w[i] = v;
            }
            Some(w)
        }
        _ => None,
    };
    let z = curve::Zone {
        idx: &zone,
        tree: &zone_tree,
        weights: weights.as_deref(),
    };
    candidates
        .par_iter()
        .filter_map(|c| curve::stem_curve(cloud, hag, &z, origin, c, p))
        .collect()
}

/// The settings of the later looks, for stems seen only above breast height: bands (with the
/// two above and one below that `detect` adds) 2.4–4.8 m, then 4.8–7.2 m with slices twice as
/// thick — a stem hidden that far up is mostly a far one, sparsely hit through gaps in what
/// hides it. (Higher, the crowns begin: DBSCAN in foliage costs seconds and finds branches.)
fn hidden_base_looks(p: &Inventory) -> Vec<Inventory> {
    let min_curve = (p.min_curve.0.max(6), p.min_curve.1.max(1.5));
    vec![
        Inventory {
            band: (3.0, 3.6),
            curve: (2.5, 7.0),
            min_curve,
            ..p.clone()
        },
        Inventory {
            band: (5.4, 6.0),
            curve: (5.0, 10.0),
            min_curve,
            slice_thickness: 2.0 * p.slice_thickness,
            slice_step: 2.0 * p.slice_step,
            ..p.clone()
        },
    ]
}

/// A look for stems: its settings and, once sought, its candidates.
struct Look {
    settings: Inventory,
    candidates: Option<Vec<detect::Candidate>>,
}

/// The axis of a stem, in the local frame.
fn axis_of(s: &curve::Stem) -> height::Axis {
    height::Axis {
        x: s.x,
        y: s.y,
        slope_x: s.slope_x,
        slope_y: s.slope_y,
        r: s.r_seed,
    }
}

/// The stems of every look (the breast-height band's candidates, then the later looks'),
/// each look's candidates kept only where no stem stands yet; `caliper` overrides the
/// settings' calliper readings. A later look's candidates are sought on its first pass, with
/// the stems found so far left out, and kept for the next.
fn measure_stems(
    cloud: &PointCloud,
    hag: &[f64],
    ground: &[bool],
    origin: [f64; 2],
    looks: &mut [Look],
    caliper: bool,
) -> Vec<curve::Stem> {
    let mut stems: Vec<curve::Stem> = Vec::new();
    for (k, look) in looks.iter_mut().enumerate() {
        let hp = Inventory {
            caliper,
            ..look.settings.clone()
        };
        let candidates = look.candidates.get_or_insert_with(|| {
            let known: Vec<height::Axis> = stems.iter().map(axis_of).collect();
            detect::detect(cloud, hag, ground, origin, &look.settings, &known).candidates
        });
        if k == 0 {
            stems = stem_curves(cloud, hag, ground, origin, candidates, &hp);
            curve::remove_duplicates(&mut stems);
            continue;
        }
        let h = 0.5 * (hp.band.0 + hp.band.1) - 1.3;
        let fresh: Vec<detect::Candidate> = candidates
            .iter()
            .filter(|c| {
                let (cx, cy) = c.at(1.3 + h);
                stems.iter().all(|s| {
                    (cx - s.x - s.slope_x * h).hypot(cy - s.y - s.slope_y * h) > s.r_seed + c.r + 0.3
                })
            })
            .cloned()
            .collect();
        let mut more = stem_curves(cloud, hag, ground, origin, &fresh, &hp);
        for s in &mut more {
            let (h0, d0) = s.lowest_slice;
            let mut note = if h0 - 1.3 <= MAX_DBH_REACH_M {
                format!(
                    "breast height hidden: DBH from the stem curve at {h0:.1}–{} m",
                    hp.curve.1
                )
            } else {
                s.dbh = None;
                s.dbh_se = None;
                curve::lean_within_reach(s);
                format!(
                    "breast height hidden: stem seen from {h0:.1} m up (diameter {d0:.3} m there), too far above 1.3 m for a DBH"
                )
            };
            if !s.note.is_empty() {
                push_note(&mut note, &s.note);
            }
            s.note = note;
        }
        let from = hp.band.0 - (hp.band.1 - hp.band.0);
        tracing::info!("{} stems seen only above {from:.1} m", more.len());
        stems.extend(more);
        curve::remove_duplicates(&mut stems);
    }
    stems
}

/// Runs the whole inventory on a raw (unclassified) cloud.
pub fn inventory(
    cloud: &PointCloud,
    p: &Inventory,
    progress: &dyn Progress,
) -> Result<InventoryResult, StemError> {
    inventory_over(cloud, None, p, progress)
}

/// As [`inventory`], over a terrain model given (e.g. a DTM raster, [`terrain::RasterDtm`])
/// rather than the cloud's own ground: no ground filter runs, and the ground is the points
/// within the ground filter's class threshold (0.5 m) of the model. `None`: the cloud's own.
pub fn inventory_over(
    cloud: &PointCloud,
    given: Option<&dyn terrain::TerrainModel>,
    p: &Inventory,
    progress: &dyn Progress,
) -> Result<InventoryResult, StemError> {
    if cloud.is_empty() {
        return Err(StemError::Empty);
    }
    if let Some(s) = &p.scanners {
        if s.len() > MAX_SCANNERS {
            return Err(StemError::TooManyScanners(s.len()));
        }
        if let Some(bad) = s.iter().find(|q| !q.iter().all(|v| v.is_finite())) {
            return Err(StemError::BadScanner(*bad));
        }
    }
    progress.start(5, "inventory");
    let clock = std::time::Instant::now();
    let lap = |what: &str| tracing::info!(seconds = clock.elapsed().as_secs_f64(), "inventory: {what}");
    let own: Tin;
    let (ground, hag, tin): (Vec<bool>, Vec<f64>, Option<&dyn terrain::TerrainModel>) = if p.normalized {
        (vec![false; cloud.len()], cloud.z.clone(), None)
    } else if let Some(t) = given {
        let hag = terrain::normalize(cloud, t);
        let ground = hag.iter().map(|h| h.abs() <= p.ground.class_threshold).collect();
        (ground, hag, Some(t))
    } else {
        let ground = terrain::csf::csf_ground(cloud, &p.ground)?;
        lap("ground");
        own = terrain_of(cloud, &ground)?;
        lap("TIN");
        let hag = terrain::normalize(cloud, &own);
        (ground, hag, Some(&own))
    };
    lap("terrain and heights above ground");
    progress.inc(1);
    // A thin slice (a normalised breast-height band) cannot hold a long stem curve.
    let (zmin, zmax) = hag
        .iter()
        .filter(|h| h.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), &h| (a.min(h), b.max(h)));
    let mut p = p.clone();
    if p.normalized && zmax - zmin < 1.0 {
        p.band = (p.band.0.max(zmin), p.band.1.min(zmax));
        p.min_curve = (1, 0.0);
    }
    let p = &p;
    let b = cloud.bounds();
    let origin = [b.center()[0], b.center()[1]];
    let det = detect::detect(cloud, &hag, &ground, origin, p, &[]);
    lap("stem candidates");
    progress.inc(1);
    let n_candidates = det.candidates.len();
    let mut looks = vec![Look {
        settings: p.clone(),
        candidates: Some(det.candidates),
    }];
    if p.hidden_base && p.min_curve.1 > 0.0 {
        // Stems hidden below (by shrubs, by other stems) but seen higher up: found in bands
        // above breast height, DBH from the stem curve's line at 1.3 m.
        looks.extend(hidden_base_looks(p).into_iter().map(|settings| Look {
            settings,
            candidates: None,
        }));
    }
    let mut stems = measure_stems(cloud, &hag, &ground, origin, &mut looks, p.caliper);
    lap("stem curves");
    let scanners = scanners::scan_positions(cloud, &hag, origin, &stems, tin, p);
    if scanners.len() > 1 && p.caliper {
        // Merged scans see a stem from several sides: no single line of sight for a calliper.
        tracing::info!(
            "{} scan positions: stems measured again without the calliper",
            scanners.len()
        );
        stems = measure_stems(cloud, &hag, &ground, origin, &mut looks, false);
        lap("stem curves without the calliper");
    }
    if let Some(t) = &p.trunks {
        let known: Vec<height::Axis> = stems.iter().map(axis_of).collect();
        let more = trunk::trunks(cloud, &hag, &ground, origin, p, t, &known);
        tracing::info!("{} stems from their trunks' points", more.len());
        stems.extend(more);
        curve::remove_duplicates(&mut stems);
        lap("trunks");
    }
    progress.inc(1);
    let mut stem_of = vec![0u32; cloud.len()];
    for (k, s) in stems.iter().enumerate() {
        for &i in &s.points {
            stem_of[i] = k as u32 + 1;
        }
    }
    let heights =
        tree_heights::tree_heights(cloud, &hag, &ground, &stem_of, origin, &stems, &scanners, tin, p);
    lap("heights");
    progress.inc(1);
    progress.finish();
    let trees = stems
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let (x, y) = (s.x + origin[0], s.y + origin[1]);
            let h = &heights.trees[k];
            let mut note = s.note.clone();
            if let Some(n) = h.note {
                push_note(&mut note, n);
            }
            if h.height.is_none() && h.note.is_none() {
                push_note(&mut note, "no crown points reached from the stem");
            } else if !h.top_seen && !h.modelled {
                push_note(&mut note, "top not seen: height is a lower bound");
            }
            let height_source = match (h.height, h.modelled) {
                (None, _) => "",
                (Some(_), true) => "curve",
                (Some(v), false) if h.from_top == Some(v) => "treetop",
                _ => "crown",
            };
            Tree {
                tree_id: k as u32 + 1,
                x,
                y,
                z: tin.map_or(0.0, |t| t.height(x, y)),
                dbh_m: s.dbh,
                height_m: h.height,
                lean_deg: s.lean_deg,
                n_points: s.points.len(),
                n_slices: s.n_slices,
                rmse_m: s.rmse,
                arc_coverage: s.arc_coverage,
                circular_sd: s.circular_sd,
                dbh_se_m: s.dbh_se,
                top_seen: h.top_seen,
                height_source,
                quality: s.quality,
                note,
            }
        })
        .collect();
    Ok(InventoryResult {
        trees,
        ground,
        stem_of,
        tree_of: heights.point_tree,
        height_above_ground: hag,
        eps_used: det.eps,
        candidates: n_candidates,
        scanners,
    })
}

pub(crate) fn push_note(note: &mut String, s: &str) {
    if !note.is_empty() {
        note.push_str("; ");
    }
    note.push_str(s);
}

/// Keeps the trees inside a plot circle and numbers them again from 1.
pub fn clip_to_plot(trees: &mut Vec<Tree>, plot: &PlotCircle) {
    trees.retain(|t| (t.x - plot.x).hypot(t.y - plot.y) <= plot.r);
}

/// The TIN of the ground points, or, when they are too few for one, [`flat_ground`].
fn terrain_of(cloud: &PointCloud, ground: &[bool]) -> Result<Tin, StemError> {
    match Tin::from_cloud_points(cloud, |i| ground[i], 0.2) {
        Err(terrain::dtm::TerrainError::TooFewGround(n)) => match flat_ground(cloud) {
            Some((tin, z0)) => {
                tracing::warn!(
                    "no ground in this cloud ({n} ground points), but it stands over 2 m tall: heights are taken above its lowest points (z {z0:.3}), as for a single tree's cloud; give --normalized if z is already height above ground"
                );
                Ok(tin)
            }
            None => Err(terrain::dtm::TerrainError::TooFewGround(n).into()),
        },
        t => Ok(t?),
    }
}

/// A level terrain under a cloud that has no ground of its own (a tree segmented from its
/// plot, a trunk cut from a scan), at the height of its lowest points (the 0.1 % quantile, so
/// that a stray low return does not lower it): `None` when the cloud rises less than 2 m above
/// that, since then it holds no breast height to measure.
fn flat_ground(cloud: &PointCloud) -> Option<(Tin, f64)> {
    let mut z: Vec<f64> = cloud.z.iter().copied().filter(|v| v.is_finite()).collect();
    if z.is_empty() {
        return None;
    }
    let k = z.len() / 1000;
    let (_, z0, _) = z.select_nth_unstable_by(k, f64::total_cmp);
    let z0 = *z0;
    let top = z.iter().copied().fold(f64::MIN, f64::max);
    if top - z0 < 2.0 {
        return None;
    }
    let b = cloud.bounds();
    let (x0, y0, x1, y1) = (b.min[0] - 1.0, b.min[1] - 1.0, b.max[0] + 1.0, b.max[1] + 1.0);
    let corners = [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0]];
    Tin::from_points(&corners, 0.0).ok().map(|t| (t, z0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tree with nothing measured.
    fn bare_tree() -> Tree {
        Tree {
            tree_id: 1,
            x: 0.0,
            y: 0.0,
            z: 0.0,
            dbh_m: None,
            height_m: None,
            lean_deg: 0.0,
            n_points: 0,
            n_slices: 0,
            rmse_m: None,
            arc_coverage: None,
            circular_sd: None,
            dbh_se_m: None,
            top_seen: false,
            height_source: "",
            quality: 0.0,
            note: String::new(),
        }
    }

    #[test]
    fn an_empty_inventory_says_why() {
        let p = Inventory::tls();
        let empty = |hag: Vec<f64>, candidates| InventoryResult {
            trees: Vec::new(),
            ground: vec![false; hag.len()],
            stem_of: vec![0; hag.len()],
            tree_of: vec![0; hag.len()],
            height_above_ground: hag,
            eps_used: 0.05,
            candidates,
            scanners: Vec::new(),
        };
        let why = |r: InventoryResult| r.why_no_trees(&p).unwrap();
        assert!(why(empty(vec![0.1, 5.0], 0)).contains("no point lies 1–1.6 m above the ground"));
        assert!(
            why(empty(vec![1.2, 1.3], 0)).contains("the 2 points 1–1.6 m above the ground form no cluster")
        );
        assert!(why(empty(vec![1.2, 1.3], 3)).contains("3 clusters"));
        assert!(why(empty(vec![1.2, 1.3], 1)).contains("1 cluster 1–1.6 m"));
        let mut found = empty(vec![1.2], 1);
        found.trees.push(bare_tree());
        assert!(found.why_no_trees(&p).is_none());
    }

    /// Three upright stems scanned on two passes, 50 s apart, from opposite sides; the second
    /// pass's poses are off by 3 cm. Points carry GPS times; z is height above ground.
    fn two_pass_stems() -> (PointCloud, Vec<(f64, f64, f64)>) {
        let stems = [(0.0, 0.0, 0.10), (4.0, 1.0, 0.15), (-3.0, 3.5, 0.21)];
        let mut rng = crate::rng::Stream::new(7);
        let (mut pts, mut t) = (Vec::new(), Vec::new());
        for (pass, shift, from) in [(0, [0.0, 0.0], 0.0f64), (1, [-0.025, 0.015], 180.0)] {
            for &(x, y, r) in &stems {
                for layer in 0..250 {
                    let z = 0.3 + 0.02 * layer as f64;
                    for k in 0..50 {
                        // A half ring facing the pass's side, range noise ±4 mm.
                        let a = (from - 85.0 + 3.4 * k as f64).to_radians();
                        let rr = r + 0.008 * (rng.uniform() - 0.5);
                        pts.push([x + shift[0] + rr * a.cos(), y + shift[1] + rr * a.sin(), z]);
                        t.push(50.0 * pass as f64 + 0.01 * layer as f64);
                    }
                }
            }
        }
        let mut cloud = PointCloud::from_xyz(&pts);
        cloud.gps_time = Some(t);
        (cloud, stems.to_vec())
    }

    /// The inventory's DBH error for each stem of `truth` (x, y, diameter), all of them found.
    fn dbh_errors(cloud: &PointCloud, p: &Inventory, truth: &[(f64, f64, f64)]) -> Vec<f64> {
        let res = inventory(cloud, p, &crate::io::NoProgress).unwrap();
        assert_eq!(res.trees.len(), truth.len());
        truth
            .iter()
            .map(|&(x, y, d)| {
                let t = res.trees.iter().find(|t| (t.x - x).hypot(t.y - y) < 0.1).unwrap();
                t.dbh_m.unwrap() - d
            })
            .collect()
    }

    #[test]
    fn passes_offset_by_drift_keep_their_stems_diameters() {
        let (cloud, stems) = two_pass_stems();
        let truth: Vec<(f64, f64, f64)> = stems.iter().map(|&(x, y, r)| (x, y, 2.0 * r)).collect();
        let run = |gap: Option<f64>| {
            let p = Inventory {
                normalized: true,
                pass_gap_s: gap,
                ..Inventory::mls()
            };
            dbh_errors(&cloud, &p, &truth)
        };
        let with = run(Some(2.0));
        let without = run(None);
        for (a, b) in with.iter().zip(&without) {
            assert!(a.abs() < 0.004, "per pass: DBH errors {with:?}");
            assert!(
                *b > 0.01,
                "one circle through both passes: DBH errors {without:?}"
            );
        }
    }

    #[test]
    fn an_oval_stem_seen_round_three_quarters_keeps_its_tape_diameter() {
        // Three upright stems, a/b = 1.12, seen over 260° (the far side hidden), radial noise
        // ±1.5 cm: a circle takes the curvature of the side it sees.
        let stems: [(f64, f64, f64, f64); 3] = [
            (0.0, 0.0, 0.13, 0.4),
            (4.0, 1.0, 0.18, 1.3),
            (-3.0, 3.5, 0.24, 2.2),
        ];
        let mut rng = crate::rng::Stream::new(3);
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        for &(x, y, r, turn) in &stems {
            // The truth: the ellipse's perimeter over π (Ramanujan's second approximation).
            let (a, b) = (r * 1.12 / 1.0566, r / 1.0566);
            let h = ((a - b) / (a + b)).powi(2);
            truth.push((a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt())));
            for layer in 0..200 {
                let z = 0.3 + 0.02 * layer as f64;
                for k in 0..60 {
                    let t = (turn + 1.0) + (260.0f64 * k as f64 / 60.0).to_radians();
                    let (u, w) = (a * t.cos(), b * t.sin());
                    let (ex, ey) = (u * turn.cos() - w * turn.sin(), u * turn.sin() + w * turn.cos());
                    let f = 1.0 + 0.03 * (rng.uniform() - 0.5) / ex.hypot(ey);
                    pts.push([x + f * ex, y + f * ey, z]);
                }
            }
        }
        let cloud = PointCloud::from_xyz(&pts);
        let truth: Vec<(f64, f64, f64)> = stems
            .iter()
            .zip(&truth)
            .map(|(&(x, y, ..), &d)| (x, y, d))
            .collect();
        let run = |oval: Option<f64>| {
            let p = Inventory {
                normalized: true,
                oval_min_arc: oval,
                ..Inventory::mls()
            };
            dbh_errors(&cloud, &p, &truth)
        };
        let oval = run(Some(0.6));
        let circle = run(None);
        let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
        assert!(oval.iter().all(|e| e.abs() < 0.003), "oval: DBH errors {oval:?}");
        assert!(
            rms(&circle) > 2.0 * rms(&oval),
            "circle {circle:?} vs oval {oval:?}"
        );
    }

    #[test]
    fn a_tree_cut_from_its_plot_is_measured_and_without_ground_stands_on_its_foot() {
        // A leaning 30 cm stem 8 m tall standing at z = 412 m, seen all round, no ground.
        let mut rng = crate::rng::Stream::new(5);
        let mut pts = Vec::new();
        for layer in 0..400 {
            let h = 0.02 * layer as f64;
            for k in 0..50 {
                let t = std::f64::consts::TAU * k as f64 / 50.0;
                let r = 0.15 + 0.004 * (rng.uniform() - 0.5);
                pts.push([3.0 + 0.05 * h + r * t.cos(), -2.0 + r * t.sin(), 412.0 + h]);
            }
        }
        let cloud = PointCloud::from_xyz(&pts);
        let r = inventory(&cloud, &Inventory::mls(), &crate::io::NoProgress).unwrap();
        assert_eq!(r.trees.len(), 1, "{:?}", r.trees);
        let t = &r.trees[0];
        let d = t.dbh_m.unwrap();
        assert!((d - 0.30).abs() < 0.01, "DBH {d}");
        // At breast height, 1.3 m above the stem's foot.
        assert!(
            (t.x - (3.0 + 0.05 * 1.3)).abs() < 0.02 && (t.y + 2.0).abs() < 0.02,
            "{} {}",
            t.x,
            t.y
        );
        // With two ground points, no TIN: the level stands at the foot; a cloud under 2 m tall
        // gets none (nothing to measure) and the error stays.
        let two = |n: usize| -> Vec<bool> { (0..n).map(|i| i < 2).collect() };
        let tin = terrain_of(&cloud, &two(cloud.len())).unwrap();
        assert!((tin.height(3.5, -2.0) - 412.0).abs() < 0.01);
        let low = PointCloud::from_xyz(&pts[..50 * 90]);
        assert!(matches!(
            terrain_of(&low, &two(low.len())),
            Err(StemError::Terrain(_))
        ));
    }

    #[test]
    fn absurd_scan_positions_are_refused_before_any_work() {
        let cloud = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.5]]);
        let many = Inventory {
            scanners: Some(vec![[0.0, 0.0, 1.5]; MAX_SCANNERS + 1]),
            ..Inventory::tls()
        };
        let e = inventory(&cloud, &many, &crate::io::NoProgress).unwrap_err();
        assert!(
            matches!(e, StemError::TooManyScanners(101)) && e.to_string().contains("at most 100"),
            "{e}"
        );
        let nan = Inventory {
            scanners: Some(vec![[0.0, f64::NAN, 1.5]]),
            ..Inventory::tls()
        };
        let e = inventory(&cloud, &nan, &crate::io::NoProgress).unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
    }

    #[test]
    fn tree_columns_match_the_fields() {
        let t = bare_tree();
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&t).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next().unwrap(), TREE_COLUMNS.join(","));
    }
}
