//! `simulate`: build a scene, scan it with a sensor, write the cloud and the truth.
//!
//! Files written (all atomically), for an output `PREFIX`:
//! - `PREFIX.laz`: the points, true class as LAS classification, `tree_id` and
//!   `true_diameter_m` extra bytes (orchards: `PREFIX_after.laz` too, after pruning);
//! - `PREFIX_truth.csv`: one row per tree (or pole) with position and tape DBH at 1.3 m, height;
//! - orchards: `PREFIX_branches.csv`; MLS: `PREFIX_trajectory_true.csv`,
//!   `PREFIX_trajectory_est.csv`; 2D scans: `PREFIX_scans.csv` (sensor_msgs/LaserScan),
//!   `PREFIX_poses.csv` (the SLAM estimate, geometry_msgs/PoseStamped), `PREFIX_poses_true.csv`.

use crate::forest::{self, ForestParams};
use crate::orchard::{self, OrchardParams};
use crate::parkland::{self, ParklandParams};
use crate::path::{Path, Pose, PoseError};
use crate::rng::scene_rng;
use crate::scene::Scene;
use crate::sensor::als::{self, AlsParams};
use crate::sensor::mls::{self, MlsParams};
use crate::sensor::scan2d::{self, Flight, Scan2dParams};
use crate::sensor::tls::{self, TlsParams};
use crate::sensor::Returns;
use crate::trees::TreeTruth;
use cambium::io::{self as cio, Progress};
use serde::{Deserialize, Serialize};
use std::path::{Path as FsPath, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneKind {
    Forest,
    Parkland,
    Orchard,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    Tls,
    Mls,
    Als,
    Uls,
    Scan2d,
}

impl std::str::FromStr for SceneKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "forest" => SceneKind::Forest,
            "parkland" => SceneKind::Parkland,
            "orchard" => SceneKind::Orchard,
            _ => return Err(format!("unknown scene '{s}' (forest, parkland, orchard)")),
        })
    }
}

impl std::str::FromStr for SensorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "tls" => SensorKind::Tls,
            "mls" => SensorKind::Mls,
            "als" => SensorKind::Als,
            "uls" => SensorKind::Uls,
            "scan2d" => SensorKind::Scan2d,
            _ => return Err(format!("unknown sensor '{s}' (tls, mls, als, uls, scan2d)")),
        })
    }
}

/// Every parameter of a simulation (each section optional in a TOML file).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SimConfig {
    pub forest: ForestParams,
    pub parkland: ParklandParams,
    pub orchard: OrchardParams,
    pub tls: TlsParams,
    pub mls: MlsParams,
    pub als: Option<AlsParams>,
    pub scan2d: Scan2dParams,
    /// Added to every output coordinate: e.g. a UTM easting, northing and elevation.
    pub origin: [f64; 3],
    /// EPSG code written with the cloud (none by default: a local frame).
    pub epsg: Option<u32>,
}

/// What was written and the main counts.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    pub files: Vec<PathBuf>,
    pub points: usize,
    pub trees: usize,
    pub trees_in_plot: usize,
    pub scans: usize,
    pub seconds_scanning: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Io(#[from] cio::Error),
    #[error("{0}")]
    Invalid(String),
}

fn with_suffix(prefix: &FsPath, suffix: &str) -> PathBuf {
    let mut s = prefix.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// Runs a simulation and writes its files.
pub fn simulate(
    cfg: &SimConfig,
    scene: SceneKind,
    sensor: SensorKind,
    seed: u64,
    prefix: &FsPath,
    progress: &dyn Progress,
) -> Result<Summary, SimError> {
    for f in [".laz", "_truth.csv"] {
        cio::check_writable(&with_suffix(prefix, f))?;
    }
    let mut sum = Summary::default();
    let t0 = std::time::Instant::now();
    match scene {
        SceneKind::Forest => {
            let g = forest::generate(&cfg.forest, seed);
            let h = g.plot_half;
            let truth: Vec<(TreeTruth, Option<f64>)> = g.trees.iter().map(|t| (t.clone(), None)).collect();
            let trajectory_wp = mls::default_waypoints(h);
            scan_and_write(
                cfg,
                &g.scene,
                sensor,
                seed,
                prefix,
                "",
                [-h, -h],
                [h, h],
                &trajectory_wp,
                &[[0.0, 0.0]],
                &mut sum,
                progress,
            )?;
            sum.trees = g.trees.len();
            sum.trees_in_plot = g.trees.iter().filter(|t| t.in_plot).count();
            write_truth(&with_suffix(prefix, "_truth.csv"), &truth, cfg.origin)?;
        }
        SceneKind::Parkland => {
            let park = parkland::generate(&cfg.parkland, seed);
            let path = Path::new(&park.waypoints, true, 1.0);
            let truth: Vec<(TreeTruth, Option<f64>)> = park
                .objects
                .iter()
                .map(|t| (t.clone(), Some(path.distance_to(t.x, t.y))))
                .collect();
            let (hx, hy) = (0.5 * cfg.parkland.size_m[0], 0.5 * cfg.parkland.size_m[1]);
            scan_and_write(
                cfg,
                &park.scene,
                sensor,
                seed,
                prefix,
                "",
                [-hx, -hy],
                [hx, hy],
                &park.waypoints,
                &[[0.0, 0.0]],
                &mut sum,
                progress,
            )?;
            sum.trees = park.objects.len();
            sum.trees_in_plot = sum.trees;
            write_truth(&with_suffix(prefix, "_truth.csv"), &truth, cfg.origin)?;
        }
        SceneKind::Orchard => {
            let o = orchard::generate(&cfg.orchard, seed);
            let p = &cfg.orchard;
            let w = 0.5 * (p.trees_per_row as f64 - 1.0) * p.tree_spacing_m;
            let hh = 0.5 * (p.rows as f64 - 1.0) * p.row_spacing_m;
            // Walk the lanes between and beside the rows.
            let mut lanes = Vec::new();
            for r in 0..=p.rows {
                let y = -hh - 0.5 * p.row_spacing_m + r as f64 * p.row_spacing_m;
                let (a, b) = if r % 2 == 0 {
                    (-w - 3.0, w + 3.0)
                } else {
                    (w + 3.0, -w - 3.0)
                };
                lanes.push([a, y]);
                lanes.push([b, y]);
            }
            let tls_pos: Vec<[f64; 2]> = (0..p.rows.saturating_sub(1).max(1))
                .map(|r| [0.0, -hh + (r as f64 + 0.5) * p.row_spacing_m])
                .collect();
            let lo = [-w - 3.0, -hh - 3.0];
            let hi = [w + 3.0, hh + 3.0];
            scan_and_write(
                cfg, &o.before, sensor, seed, prefix, "", lo, hi, &lanes, &tls_pos, &mut sum, progress,
            )?;
            let mut after = Summary::default();
            scan_and_write(
                cfg,
                &o.after,
                sensor,
                seed ^ 0xa5a5,
                prefix,
                "_after",
                lo,
                hi,
                &lanes,
                &tls_pos,
                &mut after,
                progress,
            )?;
            sum.files.extend(after.files);
            sum.trees = o.trees.len();
            sum.trees_in_plot = sum.trees;
            let rows: Vec<(TreeTruth, Option<f64>)> = o
                .trees
                .iter()
                .map(|&(id, x, y)| {
                    let trunk = o.branches.iter().find(|b| b.tree_id == id).unwrap();
                    let top = o
                        .branches
                        .iter()
                        .filter(|b| b.tree_id == id)
                        .map(|b| b.z1.max(b.z0))
                        .fold(f64::MIN, f64::max);
                    let zg = o.before.terrain.height(x, y);
                    (
                        TreeTruth {
                            tree_id: id,
                            x,
                            y,
                            z_ground: zg,
                            dbh_m: trunk.base_diameter_m,
                            height_m: top - zg,
                            lean_deg: 0.0,
                            lean_azimuth_deg: 0.0,
                            ellipticity: 1.0,
                            long_axis_deg: 0.0,
                            crown_radius_m: 0.0,
                            crown_base_m: p.trunk_height_m,
                            kind: crate::trees::Kind::Broadleaf,
                            in_plot: true,
                        },
                        None,
                    )
                })
                .collect();
            write_truth(&with_suffix(prefix, "_truth.csv"), &rows, cfg.origin)?;
            let bpath = with_suffix(prefix, "_branches.csv");
            write_csv(
                &bpath,
                o.branches.iter().map(|b| {
                    let mut b = b.clone();
                    b.x0 += cfg.origin[0];
                    b.x1 += cfg.origin[0];
                    b.y0 += cfg.origin[1];
                    b.y1 += cfg.origin[1];
                    b.z0 += cfg.origin[2];
                    b.z1 += cfg.origin[2];
                    b
                }),
            )?;
            sum.files.push(bpath);
        }
    }
    sum.files.push(with_suffix(prefix, "_truth.csv"));
    sum.seconds_scanning = t0.elapsed().as_secs_f64();
    Ok(sum)
}

#[allow(clippy::too_many_arguments)]
fn scan_and_write(
    cfg: &SimConfig,
    scene: &Scene,
    sensor: SensorKind,
    seed: u64,
    prefix: &FsPath,
    tag: &str,
    lo: [f64; 2],
    hi: [f64; 2],
    default_path: &[[f64; 2]],
    default_tls: &[[f64; 2]],
    sum: &mut Summary,
    progress: &dyn Progress,
) -> Result<(), SimError> {
    let mut err_rng = scene_rng(seed, 9);
    let returns: Returns = match sensor {
        SensorKind::Tls => {
            let mut p = cfg.tls.clone();
            if p.positions.is_empty() || (p.positions == vec![[0.0, 0.0]] && default_tls != [[0.0, 0.0]]) {
                p.positions = default_tls.to_vec();
            }
            if !(p.step_deg > 0.001) {
                return Err(SimError::Invalid(format!(
                    "TLS angular step {} is too small (≥ 0.001°)",
                    p.step_deg
                )));
            }
            tls::scan(scene, &p, seed)
        }
        SensorKind::Als | SensorKind::Uls => {
            let p = cfg.als.clone().unwrap_or_else(|| {
                if sensor == SensorKind::Uls {
                    AlsParams::uls()
                } else {
                    AlsParams::default()
                }
            });
            if !(p.pulse_density_per_m2 > 0.0) {
                return Err(SimError::Invalid("pulse density must be > 0".into()));
            }
            als::scan(scene, &p, lo, hi, seed)
        }
        SensorKind::Mls => {
            let mut p = cfg.mls.clone();
            if p.waypoints.len() < 2 {
                p.waypoints = default_path.to_vec();
            }
            let err = PoseError::new(&mut err_rng, p.drift_m, p.heading_drift_deg, p.drift_period_s);
            let (r, truth, est) = mls::scan(scene, &p, &err, seed);
            for (name, poses) in [("_trajectory_true.csv", &truth), ("_trajectory_est.csv", &est)] {
                let path = with_suffix(prefix, &format!("{tag}{name}"));
                write_csv(&path, poses.iter().map(|q| shift_pose(q, cfg.origin)))?;
                sum.files.push(path);
            }
            r
        }
        SensorKind::Scan2d => {
            let mut p = cfg.scan2d.clone();
            if p.waypoints.len() < 2 {
                p.waypoints = default_path.to_vec();
            }
            let err = PoseError::new(
                &mut err_rng,
                p.slam_error_m,
                p.heading_error_deg,
                p.error_period_s,
            );
            let flight = scan2d::fly(scene, &p, &err, seed);
            sum.scans += flight.scans.len();
            write_flight(&flight, prefix, tag, cfg.origin, sum)?;
            // A point cloud of the scans from the true poses, for viewing.
            flight_cloud(&flight)
        }
    };
    sum.points += returns.len();
    let mut cloud = returns.into_cloud(cfg.origin);
    if let Some(e) = cfg.epsg {
        cloud.crs = Some(cambium::Crs::from_epsg(e));
    }
    let path = with_suffix(prefix, &format!("{tag}.laz"));
    cio::write(&cloud, &path, &cio::WriteOptions::default(), progress)?;
    sum.files.push(path);
    Ok(())
}

fn shift_pose(p: &Pose, origin: [f64; 3]) -> Pose {
    Pose {
        time: p.time,
        x: p.x + origin[0],
        y: p.y + origin[1],
        z: p.z + origin[2],
        yaw: p.yaw,
    }
}

fn flight_cloud(f: &Flight) -> Returns {
    let mut r = Returns::default();
    for (s, pose) in f.scans.iter().zip(&f.poses_true) {
        for (b, &range) in s.ranges.iter().enumerate() {
            if !range.is_finite() {
                continue;
            }
            let a = pose.yaw + f.angle_min + b as f64 * f.angle_increment;
            let p = [
                pose.x + range as f64 * a.cos(),
                pose.y + range as f64 * a.sin(),
                pose.z,
            ];
            let hit = crate::scene::Hit {
                t: range as f64,
                point: p,
                normal: [0.0, 0.0, 1.0],
                class: s.truth_class[b].unwrap_or(crate::scene::Class::Ground),
                object: s.truth_object[b],
                part: 0,
                diameter: 0.0,
                reflectance: 0.5,
                porous: false,
            };
            r.push(p, &hit, 30000, s.time, 1, (1, 1), 0.0);
        }
    }
    r
}

/// Nanoseconds since the epoch for a flight time (flights start at an arbitrary fixed epoch).
fn ros_ns(t: f64) -> i64 {
    1_600_000_000_000_000_000 + (t * 1e9).round() as i64
}

fn write_flight(
    f: &Flight,
    prefix: &FsPath,
    tag: &str,
    origin: [f64; 3],
    sum: &mut Summary,
) -> Result<(), SimError> {
    let beams = f.scans.first().map_or(0, |s| s.ranges.len());
    let scans = with_suffix(prefix, &format!("{tag}_scans.csv"));
    cio::write_atomic(&scans, |w| {
        let e = |e: std::io::Error| cio::Error::io(&scans, e);
        let mut head = String::from("%time,field.header.seq,field.header.stamp,field.header.frame_id,field.angle_min,field.angle_max,field.angle_increment,field.time_increment,field.scan_time,field.range_min,field.range_max");
        for b in 0..beams {
            head.push_str(&format!(",field.ranges{b}"));
        }
        writeln!(w, "{head}").map_err(e)?;
        let mut line = String::new();
        for (k, s) in f.scans.iter().enumerate() {
            use std::fmt::Write as _;
            line.clear();
            let ns = ros_ns(s.time);
            write!(
                line,
                "{ns},{k},{ns},laser,{},{},{},{},{},{},{}",
                f.angle_min,
                f.angle_min + f.angle_increment * (beams as f64 - 1.0),
                f.angle_increment,
                1.0 / 40.0 / 1440.0,
                1.0 / 40.0,
                f.range_min,
                f.range_max
            )
            .unwrap();
            for r in &s.ranges {
                if r.is_finite() {
                    write!(line, ",{:.4}", r).unwrap();
                } else {
                    line.push_str(",inf");
                }
            }
            line.push('\n');
            w.write_all(line.as_bytes()).map_err(e)?;
        }
        Ok(())
    })?;
    sum.files.push(scans);
    for (name, poses) in [("_poses.csv", &f.poses_est), ("_poses_true.csv", &f.poses_true)] {
        let path = with_suffix(prefix, &format!("{tag}{name}"));
        cio::write_atomic(&path, |w| {
            let e = |e: std::io::Error| cio::Error::io(&path, e);
            writeln!(w, "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.pose.position.x,field.pose.position.y,field.pose.position.z,field.pose.orientation.x,field.pose.orientation.y,field.pose.orientation.z,field.pose.orientation.w").map_err(e)?;
            for (k, p) in poses.iter().enumerate() {
                let ns = ros_ns(p.time);
                let (s, c) = (0.5 * p.yaw).sin_cos();
                writeln!(
                    w,
                    "{ns},{k},{ns},map,{:.6},{:.6},{:.6},0,0,{:.9},{:.9}",
                    p.x + origin[0],
                    p.y + origin[1],
                    p.z + origin[2],
                    s,
                    c
                )
                .map_err(e)?;
            }
            Ok(())
        })?;
        sum.files.push(path);
    }
    Ok(())
}

#[derive(Serialize)]
struct TruthRow<'a> {
    tree_id: u32,
    x: f64,
    y: f64,
    z_ground: f64,
    dbh_m: f64,
    height_m: f64,
    lean_deg: f64,
    lean_azimuth_deg: f64,
    ellipticity: f64,
    crown_radius_m: f64,
    crown_base_m: f64,
    kind: &'a crate::trees::Kind,
    in_plot: bool,
    dist_to_path_m: Option<f64>,
}

fn write_truth(path: &FsPath, trees: &[(TreeTruth, Option<f64>)], origin: [f64; 3]) -> Result<(), SimError> {
    write_csv(
        path,
        trees.iter().map(|(t, d)| TruthRow {
            tree_id: t.tree_id,
            x: t.x + origin[0],
            y: t.y + origin[1],
            z_ground: t.z_ground + origin[2],
            dbh_m: t.dbh_m,
            height_m: t.height_m,
            lean_deg: t.lean_deg,
            lean_azimuth_deg: t.lean_azimuth_deg,
            ellipticity: t.ellipticity,
            crown_radius_m: t.crown_radius_m,
            crown_base_m: t.crown_base_m,
            kind: &t.kind,
            in_plot: t.in_plot,
            dist_to_path_m: *d,
        }),
    )
}

fn write_csv<T: Serialize>(path: &FsPath, rows: impl Iterator<Item = T>) -> Result<(), SimError> {
    cio::write_atomic(path, |w| {
        let mut wr = csv::Writer::from_writer(w);
        for r in rows {
            wr.serialize(r)
                .map_err(|e| cio::Error::format(path, e.to_string()))?;
        }
        wr.flush().map_err(|e| cio::Error::io(path, e))?;
        Ok(())
    })?;
    Ok(())
}
