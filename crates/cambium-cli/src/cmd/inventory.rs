//! `cambium inventory`: a raw plot cloud to a tree table.

use super::{Ctx, InputArgs};
use anyhow::bail;
use cambium::cloud::{class, ExtraColumn, ScalarType};
use cambium::stems::{self, Inventory, Platform, PlotCircle};
use std::path::PathBuf;

/// Find every tree of a plot with its position (stem centre at 1.3 m), DBH and height, from a
/// raw, unclassified LAS/LAZ/E57/PCD/PLY/XYZ cloud of a terrestrial scan, a mobile (SLAM) cloud or UAV
/// LiDAR.
///
/// Ground by CSF, heights above a TIN, stems found in a breast-height band by DBSCAN and circle
/// fits, DBH from a robust line through circles in slices from 0.5 to 3 m (robust to a bad slice
/// and to root flare), height from the treetop the stem's axis points at (canopy height model) or a crown segmentation
/// grown from the stems, settled by the stand's own height–diameter curve where they disagree. Assumes stems are
/// roughly circular and visible at 1–3 m; very dense understory, buttresses or forked stems
/// below 1.3 m lower the quality score, which every row carries with a note.
///
/// With --platform tls, a slice seen from one side is measured across its silhouette (a
/// calliper reading), which an elliptical stem errs on a third as much as the visible arc's
/// curvature; and stems hidden at breast height (behind shrubs or other stems) but seen at
/// 2.5–7 m are found in a second look, their DBH from that stem curve's line (noted). With
/// --platform uls, stems hit too sparsely for slices (a UAV's few returns a metre of stem) are
/// measured by one leaning, tapering cylinder through their trunk points at 2–8 m (noted). A height
/// far off the stand's height–diameter curve, a lower bound below it, or a crown with no treetop
/// of its own above it (covered by a neighbour's) is replaced by the curve's
/// (height_source = curve).
///
/// Output columns: tree_id,x,y,z,dbh_m,height_m,lean_deg,n_points,n_slices,rmse_m,arc_coverage,
/// circular_sd,dbh_se_m,top_seen,height_source,quality,note (x, y, z in the input's CRS; z is
/// the ground; height_source crown|treetop|curve).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Raw point cloud of the plot (LAS, LAZ, PLY, XYZ/CSV/TXT).
    pub input: PathBuf,
    /// Tree table to write (CSV).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Sensor preset: noise, density and breast-height band (tls 1.0–1.6 m, uls 1.05–1.525 m).
    #[arg(long, default_value = "tls", value_parser = ["tls", "mls", "uls"])]
    pub platform: String,
    /// Plot centre `x,y` (with --plot-radius): only trees inside are reported.
    #[arg(long, allow_hyphen_values = true)]
    pub plot_center: Option<String>,
    #[arg(long)]
    pub plot_radius: Option<f64>,
    /// Breast-height band `lo,hi` (m above ground) for stem detection.
    #[arg(long)]
    pub band: Option<String>,
    /// DBSCAN ε (m); by default the knee of the k-distance curve.
    #[arg(long)]
    pub eps: Option<f64>,
    /// The input's z is already height above ground (a normalised cloud or a breast-height
    /// slice): skip the terrain. A slice thinner than 1 m is measured from the slices it holds.
    #[arg(long)]
    pub normalized: bool,
    /// Heights above a DTM raster, GeoTIFF or ESRI ASCII grid (same CRS and vertical datum as the cloud; e.g. a national
    /// terrain model) instead of the cloud's own ground: no ground filter runs, and points
    /// within 0.5 m of the DTM are ground. Points beyond it take its nearest edge's value.
    #[arg(long, conflicts_with = "normalized")]
    pub dtm: Option<PathBuf>,
    /// With GPS times: a stem's points split into the scanner's passes where their times jump by
    /// more than this (s), and each pass's drift is removed before the slices are measured.
    /// 0 fits one circle through all passes.
    #[arg(long, default_value_t = 2.0)]
    pub pass_gap: f64,
    /// Longest pass (s): a stem in sight for longer is split into parts this long, each with its
    /// own drift (SLAM drift changes over seconds). 0: passes end only at time gaps.
    #[arg(long, default_value_t = 5.0)]
    pub pass_max: f64,
    /// Measure every slice by a circle (by default a slice whose arc covers a quarter of the
    /// stem or more takes the tape diameter of an oval, its ovality held by a prior of a few
    /// per cent, so that a short arc keeps near the circle).
    #[arg(long)]
    pub no_oval: bool,
    /// Weight each point of a slice's circle fit by its return intensity (scaled on the stem
    /// zone's 5th–95th percentiles), so weak returns — mixed pixels at a stem's edge, leaves —
    /// pull the circle less. Off by default (on simulated TLS it lost more than it gained).
    /// Refused when the input has no intensity.
    #[arg(long)]
    pub intensity_weights: bool,
    /// Scan position `x,y,z` (input CRS; repeat for several scans) of a TLS cloud: a tree's top
    /// counts as seen only where the scanner saw open space above it. By default the positions
    /// are an E57 file's scan poses, else they are found: a single scan's where its stems' lit
    /// sides face, merged scans' where each crowds the ground round its tripod (a cloud thinned
    /// evenly shows no such crowd: give them); `none` turns the test off.
    #[arg(long, allow_hyphen_values = true)]
    pub scanner: Vec<String>,
    /// A moving scanner's trajectory (CSV: `time,x,y,z` in the cloud's CRS and the time of its
    /// GPS-time column, as `cambium simulate` writes PREFIX_trajectory_est.csv, or a ROS
    /// PoseStamped/Odometry export). With it, a crown top that the scanner saw only at the upper
    /// limit of its view (a backpack sensor with a fixed tilt looks no higher than ~40°), or
    /// under nearer foliage, counts as not seen: its height is a lower bound and the stand's
    /// height–diameter curve gives the tree's height. A scanner that looked overhead (a
    /// rotating head) changes nothing. Needs the cloud's GPS times. Without it, an MLS cloud's
    /// walk is estimated from its points' GPS times (the median of each half second's
    /// returns, a metre or two off the sensor): the ceiling is then coarser.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Do not estimate an MLS cloud's walk from its points' GPS times when no --trajectory is
    /// given: every crown top that reads as the tree's own counts as seen.
    #[arg(long)]
    pub no_walk_estimate: bool,
    /// Write the cloud with ground (2) and stem (20) classes and `tree_id` extra bytes.
    #[arg(long)]
    pub write_cloud: Option<PathBuf>,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub io: InputArgs,
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let platform: Platform = a.platform.parse().map_err(anyhow::Error::msg)?;
    let mut p = Inventory::for_platform(platform);
    p.seed = a.seed;
    p.normalized = a.normalized;
    if !(a.pass_gap >= 0.0 && a.pass_gap.is_finite()) {
        bail!(
            "--pass-gap: expected 0 (off) or a gap in seconds, got {}",
            a.pass_gap
        );
    }
    p.pass_gap_s = (a.pass_gap > 0.0).then_some(a.pass_gap);
    if !(a.pass_max >= 0.0 && a.pass_max.is_finite()) {
        bail!(
            "--pass-max: expected 0 (no limit) or a duration in seconds, got {}",
            a.pass_max
        );
    }
    p.pass_max_s = (a.pass_max > 0.0).then_some(a.pass_max);
    if a.no_oval {
        p.oval_min_arc = None;
    }
    if let Some(b) = &a.band {
        let (lo, hi) = super::pair(b, "--band")?;
        if !(lo >= 0.0 && hi > lo + 0.05 && hi < 10.0) {
            bail!("--band: expected 0 ≤ lo < hi < 10 m, got {lo},{hi}");
        }
        p.band = (lo, hi);
    }
    if a.scanner.iter().any(|s| s == "none") {
        p.scanners = Some(Vec::new());
    } else if !a.scanner.is_empty() {
        let mut v = Vec::new();
        for s in &a.scanner {
            let c: Vec<f64> = s
                .split(',')
                .map(|t| t.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .ok()
                .filter(|c: &Vec<f64>| c.len() == 3 && c.iter().all(|x| x.is_finite()))
                .ok_or_else(|| anyhow::anyhow!("--scanner: expected x,y,z (or none), got '{s}'"))?;
            v.push([c[0], c[1], c[2]]);
        }
        p.scanners = Some(v);
    }
    if let Some(e) = a.eps {
        if !(e > 0.0 && e < 2.0) {
            bail!("--eps: expected 0 to 2 m, got {e}");
        }
        p.eps = Some(e);
    }
    let plot = match (&a.plot_center, a.plot_radius) {
        (Some(c), Some(r)) => {
            let (x, y) = super::pair(c, "--plot-center")?;
            if !(r > 0.0) {
                bail!("--plot-radius must be positive");
            }
            Some(PlotCircle { x, y, r })
        }
        (None, None) => None,
        _ => bail!("--plot-center and --plot-radius go together"),
    };
    cambium::io::check_writable(&a.output)?;
    if let Some(w) = &a.write_cloud {
        cambium::io::check_writable(w)?;
    }
    let bar = ctx.progress();
    let t0 = std::time::Instant::now();
    // Without --write-cloud, nothing is written back: only what the inventory reads is kept
    // (GPS times for a moving scanner's passes and walk, intensity for --intensity-weights).
    let fields = match a.write_cloud {
        Some(_) => cambium::io::Fields::ALL,
        None => cambium::io::Fields {
            intensity: a.intensity_weights,
            gps_time: true,
            ..cambium::io::Fields::XYZ
        },
    };
    let opts = cambium::io::ReadOptions {
        fields,
        ..a.io.read_options()?
    };
    let mut cloud = cambium::io::read(&a.input, &opts, &bar)?;
    let t_read = t0.elapsed().as_secs_f64();
    if cloud.is_empty() {
        bail!("{}: the cloud has no points", a.input.display());
    }
    if let Some(t) = &a.trajectory {
        p.trajectory = Some(trajectory_for(&cloud, &a.input, t)?);
    }
    p.estimate_trajectory = !a.no_walk_estimate;
    if let Some(c) = &plot {
        // A plot given in another frame (local instead of the file's CRS) would yield an empty
        // table and no hint why.
        let b = cloud.bounds();
        let dx = (b.min[0] - c.x).max(c.x - b.max[0]).max(0.0);
        let dy = (b.min[1] - c.y).max(c.y - b.max[1]).max(0.0);
        if dx.hypot(dy) >= c.r {
            bail!(
                "--plot-center {},{} with --plot-radius {} lies outside the cloud (x {:.2} to {:.2}, y {:.2} to {:.2}): give the centre in the cloud's coordinates",
                c.x, c.y, c.r, b.min[0], b.max[0], b.min[1], b.max[1]
            );
        }
    }
    if a.intensity_weights {
        let Some(int) = &cloud.intensity else {
            bail!(
                "{}: --intensity-weights needs an intensity per point; this input has none",
                a.input.display()
            );
        };
        if int.iter().all(|v| *v == int[0]) {
            ctx.say(format!(
                "--intensity-weights: every point's intensity is {}, so the fits are unweighted",
                int[0]
            ));
        }
        p.intensity_weights = true;
    }
    let dtm = match &a.dtm {
        Some(path) => Some(super::ground::read_dtm(path, &a.input, &cloud)?),
        None => None,
    };
    let res = stems::inventory_over(&cloud, dtm.as_ref().map(|d| d as _), &p, &bar)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.input.display()))?;
    let mut trees = res.trees.clone();
    if let Some(why) = res.why_no_trees(&p) {
        ctx.say(why);
    }
    if let Some(pc) = &plot {
        stems::clip_to_plot(&mut trees, pc);
        if trees.is_empty() && !res.trees.is_empty() {
            ctx.say(format!(
                "all {} trees lie outside the plot circle",
                res.trees.len()
            ));
        }
    }
    cambium::io::table::write_csv(&a.output, stems::TREE_COLUMNS, &trees)?;
    if let Some(w) = &a.write_cloud {
        let c = cloud.classification_mut();
        for i in 0..c.len() {
            c[i] = if res.ground[i] {
                class::GROUND
            } else if res.stem_of[i] != 0 {
                20
            } else {
                class::UNCLASSIFIED
            };
        }
        cloud.set_extra(ExtraColumn::new(
            "tree_id",
            ScalarType::U32,
            res.tree_of.iter().map(|&v| v as f64).collect(),
        ));
        cloud.set_extra(ExtraColumn::new(
            "height_above_ground_m",
            ScalarType::F32,
            res.height_above_ground.clone(),
        ));
        cambium::io::write(&cloud, w, &Default::default(), &bar)?;
    }
    let with_dbh = trees.iter().filter(|t| t.dbh_m.is_some()).count();
    let with_h = trees.iter().filter(|t| t.height_m.is_some()).count();
    let secs = t0.elapsed().as_secs_f64();
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "input": a.input.display().to_string(),
                "output": a.output.display().to_string(),
                "points": cloud.len(),
                "trees": trees.len(),
                "trees_with_dbh": with_dbh,
                "trees_with_height": with_h,
                "candidates": res.candidates,
                "eps_m": res.eps_used,
                "scan_positions": res.scanners,
                "seconds": secs,
                "seconds_reading": t_read,
            })
        );
    }
    ctx.say(format!(
        "{} trees ({} with DBH, {} with height) from {} points in {:.1} s (reading {:.1} s); wrote {}",
        trees.len(),
        with_dbh,
        with_h,
        cloud.len(),
        secs,
        t_read,
        a.output.display()
    ));
    Ok(())
}

/// The trajectory `path`, checked against the cloud: it needs GPS times, and a trajectory
/// whose times miss the cloud's (another clock: GPS week seconds against adjusted standard
/// time) is refused rather than silently unused.
fn trajectory_for(
    cloud: &cambium::PointCloud,
    input: &std::path::Path,
    path: &std::path::Path,
) -> anyhow::Result<Vec<[f64; 4]>> {
    let traj = cambium::io::ros_csv::read_positions(path)?;
    let Some(times) = &cloud.gps_time else {
        bail!(
            "{}: --trajectory needs the points' GPS times, and this cloud has none",
            input.display()
        );
    };
    let (t0, t1) = (traj[0][0], traj[traj.len() - 1][0]);
    let step = times.len().div_ceil(10_000).max(1);
    let (inside, all) = times.iter().step_by(step).fold((0usize, 0usize), |(i, n), &t| {
        (i + usize::from(t >= t0 && t <= t1), n + 1)
    });
    if inside * 2 < all {
        bail!(
            "{}: its times ({t0:.3}–{t1:.3} s) cover {:.0} % of the points' GPS times: another clock, or another walk?",
            path.display(),
            100.0 * inside as f64 / all.max(1) as f64
        );
    }
    Ok(traj)
}
