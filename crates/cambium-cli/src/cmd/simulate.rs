//! `cambium simulate`: synthetic scenes scanned by simulated sensors, with ground truth.

use super::Ctx;
use anyhow::{bail, Context};
use cambium_sim::run::{simulate, SceneKind, SensorKind, SimConfig};
use std::path::PathBuf;

/// Simulate a forest plot, a parkland or an orchard scanned by TLS, MLS, ALS/ULS or a 2D
/// scanner on a below-canopy UAV. Rays are cast against the scene's primitives with occlusion;
/// every random choice comes from --seed.
///
/// Writes PREFIX.laz (true class as classification, `tree_id` and `true_diameter_m` extra
/// bytes), PREFIX_truth.csv (tree_id,x,y,z_ground,dbh_m,height_m,...: x, y is the stem centre at
/// 1.3 m, dbh_m the tape diameter there), and per sensor: MLS trajectories, 2D scans and poses as
/// `rostopic echo -p` CSV (PREFIX_scans.csv, PREFIX_poses.csv = SLAM estimate,
/// PREFIX_poses_true.csv); orchards also PREFIX_after.laz (after pruning) and PREFIX_branches.csv.
///
/// Every parameter can be set in a TOML file (--config) with sections [forest], [parkland],
/// [orchard], [tls], [mls], [als], [scan2d]; flags override it.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, default_value = "forest", value_parser = ["forest", "parkland", "orchard"])]
    pub scene: String,
    #[arg(long, default_value = "tls", value_parser = ["tls", "mls", "als", "uls", "scan2d"])]
    pub sensor: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output prefix: PREFIX.laz, PREFIX_truth.csv, ...
    #[arg(short, long)]
    pub output: PathBuf,
    /// TOML file with any of the parameters.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Forest: side of the square plot (m).
    #[arg(long)]
    pub plot_size: Option<f64>,
    /// Forest: stems per hectare.
    #[arg(long)]
    pub density: Option<f64>,
    /// TLS: angular step (degrees).
    #[arg(long)]
    pub step_deg: Option<f64>,
    /// TLS: scan positions `x,y;x,y;...` (scene frame, m).
    #[arg(long, allow_hyphen_values = true)]
    pub positions: Option<String>,
    /// Range noise, one sd (m), of the chosen sensor.
    #[arg(long)]
    pub range_noise: Option<f64>,
    /// MLS: bound of the SLAM drift (m).
    #[arg(long)]
    pub drift: Option<f64>,
    /// 2D scanner: bound of the SLAM path error (m).
    #[arg(long)]
    pub slam_error: Option<f64>,
    /// 2D scanner: flight time (s); default one loop.
    #[arg(long)]
    pub duration: Option<f64>,
    /// ALS/ULS: pulses per m².
    #[arg(long)]
    pub pulse_density: Option<f64>,
    /// ALS/ULS: flying height (m).
    #[arg(long)]
    pub altitude: Option<f64>,
    /// Added to output coordinates: `easting,northing,elevation`.
    #[arg(long, allow_hyphen_values = true)]
    pub origin: Option<String>,
    /// EPSG code to write with the cloud.
    #[arg(long)]
    pub epsg: Option<u32>,
}

fn floats(s: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .with_context(|| format!("{what}: '{t}' is not a number"))
        })
        .collect()
}

pub fn config(a: &Args) -> anyhow::Result<SimConfig> {
    let mut cfg: SimConfig = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
            toml::from_str(&text)
                .map_err(|e| anyhow::anyhow!("{}: {}", p.display(), e.to_string().replace('\n', " ")))?
        }
        None => SimConfig::default(),
    };
    let sensor: SensorKind = a.sensor.parse().map_err(anyhow::Error::msg)?;
    if let Some(v) = a.plot_size {
        if !(v > 1.0 && v <= 2000.0) {
            bail!("--plot-size: expected 1 to 2000 m, got {v}");
        }
        cfg.forest.plot_size_m = v;
    }
    if let Some(v) = a.density {
        if !(0.0..=20_000.0).contains(&v) {
            bail!("--density: expected 0 to 20000 stems/ha, got {v}");
        }
        cfg.forest.density_per_ha = v;
    }
    if let Some(v) = a.step_deg {
        if !(0.005..=5.0).contains(&v) {
            bail!("--step-deg: expected 0.005 to 5 degrees, got {v}");
        }
        cfg.tls.step_deg = v;
    }
    if let Some(s) = &a.positions {
        cfg.tls.positions = s
            .split(';')
            .map(|p| {
                let v = floats(p, "--positions")?;
                if v.len() != 2 {
                    bail!("--positions: expected x,y pairs separated by ';', got '{p}'");
                }
                Ok([v[0], v[1]])
            })
            .collect::<anyhow::Result<_>>()?;
    }
    if let Some(v) = a.range_noise {
        if !(0.0..=1.0).contains(&v) {
            bail!("--range-noise: expected 0 to 1 m, got {v}");
        }
        match sensor {
            SensorKind::Tls => cfg.tls.range_noise_m = v,
            SensorKind::Mls => cfg.mls.range_noise_m = v,
            SensorKind::Scan2d => cfg.scan2d.range_noise_m = v,
            SensorKind::Als | SensorKind::Uls => {
                let mut p = cfg.als.clone().unwrap_or_else(|| default_als(sensor));
                p.range_noise_m = v;
                cfg.als = Some(p);
            }
        }
    }
    if let Some(v) = a.drift {
        cfg.mls.drift_m = v;
    }
    if let Some(v) = a.slam_error {
        cfg.scan2d.slam_error_m = v;
    }
    if let Some(v) = a.duration {
        cfg.scan2d.duration_s = v;
    }
    if a.pulse_density.is_some() || a.altitude.is_some() {
        let mut p = cfg.als.clone().unwrap_or_else(|| default_als(sensor));
        if let Some(v) = a.pulse_density {
            if !(v > 0.0 && v <= 5000.0) {
                bail!("--pulse-density: expected 0 to 5000 pulses/m², got {v}");
            }
            p.pulse_density_per_m2 = v;
        }
        if let Some(v) = a.altitude {
            p.altitude_m = v;
        }
        cfg.als = Some(p);
    }
    if let Some(s) = &a.origin {
        let v = floats(s, "--origin")?;
        if v.len() != 3 {
            bail!("--origin: expected easting,northing,elevation");
        }
        cfg.origin = [v[0], v[1], v[2]];
    }
    if a.epsg.is_some() {
        cfg.epsg = a.epsg;
    }
    Ok(cfg)
}

fn default_als(s: SensorKind) -> cambium_sim::sensor::als::AlsParams {
    if s == SensorKind::Uls {
        cambium_sim::sensor::als::AlsParams::uls()
    } else {
        cambium_sim::sensor::als::AlsParams::default()
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let cfg = config(&a)?;
    let scene: SceneKind = a.scene.parse().map_err(anyhow::Error::msg)?;
    let sensor: SensorKind = a.sensor.parse().map_err(anyhow::Error::msg)?;
    if sensor == SensorKind::Scan2d && scene == SceneKind::Orchard {
        bail!("--sensor scan2d flies a loop through a forest or a parkland, not an orchard");
    }
    let bar = ctx.progress();
    let t = std::time::Instant::now();
    let sum = simulate(&cfg, scene, sensor, a.seed, &a.output, &bar)?;
    ctx.say(format!(
        "simulated {} {} with {}: {} points, {} trees ({} in the plot){} in {:.1} s",
        a.scene,
        if scene == SceneKind::Forest {
            "plot"
        } else {
            "scene"
        },
        a.sensor,
        sum.points,
        sum.trees,
        sum.trees_in_plot,
        if sum.scans > 0 {
            format!(", {} scans", sum.scans)
        } else {
            String::new()
        },
        t.elapsed().as_secs_f64()
    ));
    for f in &sum.files {
        ctx.say(format!("  wrote {}", f.display()));
    }
    Ok(())
}
