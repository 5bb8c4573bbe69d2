//! `cambium register` (ICP) and `cambium c2c` (cloud-to-cloud distance).

use super::{Ctx, InputArgs};
use anyhow::bail;
use cambium::register::{coarse_align, register, transform_point, Coarse, Icp, IcpMetric, Keypoints};
use cambium::{ExtraColumn, PointCloud, ScalarType};
use std::path::PathBuf;

/// Align a moving cloud onto a reference by ICP and write it transformed. Prints the 4×4
/// transform (row-major, the clouds' own coordinates), RMSE, overlap and iterations; --json
/// prints one object with keys transform, rmse_m, overlap, iterations, converged, scale (and
/// coarse, with --init features).
///
/// Clouds far apart (another frame, another date, another sensor) need a start: --init
/// features matches keypoints of the two levelled clouds over every heading (stems for clouds
/// from below the canopy, --keypoints tops for clouds from above), then ICP refines; a
/// --max-distance of a few times the point spacing (0.1–0.3 m) then suits ICP. A match that
/// another pose nearly equals (a regular planting, too few shared stems) is refused.
#[derive(clap::Args, Debug)]
pub struct RegisterArgs {
    #[arg(long)]
    pub reference: PathBuf,
    #[arg(long)]
    pub moving: PathBuf,
    /// The moving cloud, aligned.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// point-to-point | point-to-plane
    #[arg(long, default_value = "point-to-point")]
    pub method: String,
    /// Estimate a uniform scale too (point-to-point).
    #[arg(long)]
    pub scale: bool,
    /// Largest correspondence distance (m).
    #[arg(long, default_value_t = 1.0)]
    pub max_distance: f64,
    /// Moving points sampled per iteration.
    #[arg(long, default_value_t = 500_000)]
    pub sample: usize,
    /// Stop when the RMS error changes by less than this (m).
    #[arg(long, default_value_t = 1e-7)]
    pub tolerance: f64,
    #[arg(long, default_value_t = 100)]
    pub max_iterations: usize,
    /// none | centroid | features: a coarse start for clouds far apart.
    #[arg(long, default_value = "none")]
    pub init: String,
    /// Keypoints of --init features: stems (TLS, MLS, backpacks) | tops (ALS, UAV).
    #[arg(long, default_value = "stems")]
    pub keypoints: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub io: InputArgs,
}

fn xyz(c: &PointCloud) -> Vec<[f64; 3]> {
    c.points().collect()
}

pub fn run_register(a: RegisterArgs, ctx: &Ctx) -> anyhow::Result<()> {
    let metric = match a.method.as_str() {
        "point-to-point" => IcpMetric::PointToPoint,
        "point-to-plane" => IcpMetric::PointToPlane,
        m => bail!("--method: unknown '{m}' (point-to-point, point-to-plane)"),
    };
    let (centroid_init, features) = match a.init.as_str() {
        "none" => (false, false),
        "centroid" => (true, false),
        "features" => (false, true),
        m => bail!("--init: unknown '{m}' (none, centroid, features)"),
    };
    let keypoints = match a.keypoints.as_str() {
        "stems" => Keypoints::stems(),
        "tops" => Keypoints::tops(),
        m => bail!("--keypoints: unknown '{m}' (stems, tops)"),
    };
    if a.scale && metric == IcpMetric::PointToPlane {
        bail!("--scale works with --method point-to-point");
    }
    if let Some(o) = &a.output {
        cambium::io::check_writable(o)?;
    }
    let bar = ctx.progress();
    let opts = a.io.read_options()?;
    let reference = cambium::io::read(&a.reference, &opts, &bar)?;
    let mut moving = cambium::io::read(&a.moving, &opts, &bar)?;
    let t0 = std::time::Instant::now();
    let (rp, mp) = (xyz(&reference), xyz(&moving));
    let coarse = if features {
        let c = coarse_align(
            &rp,
            &mp,
            &Coarse {
                keypoints,
                ..Coarse::default()
            },
        )
        .map_err(|e| {
            anyhow::anyhow!(
                "{} onto {}: coarse alignment: {e}",
                a.moving.display(),
                a.reference.display()
            )
        })?;
        ctx.say(format!(
            "coarse alignment: heading {:.2}°, {} keypoint pairs (the next best pose {}), keypoints {} / {}",
            c.yaw_deg, c.pairs, c.runner_up_pairs, c.keypoints_reference, c.keypoints_moving
        ));
        if c.runner_up_pairs * 3 > c.pairs * 2 {
            bail!(
                "{} onto {}: the coarse alignment is ambiguous: another pose pairs {} keypoints against the best's {} \
                 (too few shared stems or tops; try --keypoints {}, or give a start with --init centroid)",
                a.moving.display(),
                a.reference.display(),
                c.runner_up_pairs,
                c.pairs,
                if a.keypoints == "stems" { "tops" } else { "stems" }
            );
        }
        Some(c)
    } else {
        None
    };
    let r = register(
        &rp,
        &mp,
        &Icp {
            metric,
            scale: a.scale,
            max_distance_m: a.max_distance,
            sample: a.sample,
            tolerance: a.tolerance,
            max_iterations: a.max_iterations,
            centroid_init,
            initial: coarse.as_ref().map(|c| c.transform),
            seed: a.seed,
            ..Icp::default()
        },
    )
    .map_err(|e| anyhow::anyhow!("{} onto {}: {e}", a.moving.display(), a.reference.display()))?;
    let secs = t0.elapsed().as_secs_f64();
    if let Some(o) = &a.output {
        for i in 0..moving.len() {
            let q = transform_point(&r.transform, &moving.point(i));
            moving.x[i] = q[0];
            moving.y[i] = q[1];
            moving.z[i] = q[2];
        }
        cambium::io::write(&moving, o, &Default::default(), &bar)?;
    }
    if a.json {
        let mut v = serde_json::to_value(&r)?;
        if let Some(c) = &coarse {
            v["coarse"] = serde_json::to_value(c)?;
        }
        println!("{v}");
    } else {
        for row in &r.transform {
            println!("{:.9} {:.9} {:.9} {:.6}", row[0], row[1], row[2], row[3]);
        }
    }
    ctx.say(format!(
        "ICP ({}): rmse {:.4} m, overlap {:.3}, {} iterations{}, scale {:.6}, {:.2} s",
        a.method,
        r.rmse_m,
        r.overlap,
        r.iterations,
        if r.converged { "" } else { " (not converged)" },
        r.scale,
        secs
    ));
    Ok(())
}

/// Nearest-neighbour distance from every point of A to B: mean, sd, max, percentiles 50/95/99,
/// per-axis sd. --write stores A with a `c2c_m` attribute.
#[derive(clap::Args, Debug)]
pub struct C2cArgs {
    pub a: PathBuf,
    pub b: PathBuf,
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub write: Option<PathBuf>,
    #[command(flatten)]
    pub io: InputArgs,
}

pub fn run_c2c(a: C2cArgs, ctx: &Ctx) -> anyhow::Result<()> {
    if let Some(o) = &a.write {
        cambium::io::check_writable(o)?;
    }
    let bar = ctx.progress();
    let opts = a.io.read_options()?;
    let mut ca = cambium::io::read(&a.a, &opts, &bar)?;
    let cb = cambium::io::read(&a.b, &opts, &bar)?;
    if ca.is_empty() || cb.is_empty() {
        bail!(
            "{}: the cloud has no points",
            if ca.is_empty() {
                a.a.display()
            } else {
                a.b.display()
            }
        );
    }
    let d = cambium::compare::c2c(&xyz(&ca), &xyz(&cb));
    let s = cambium::compare::stats(&d);
    if let Some(o) = &a.write {
        ca.set_extra(ExtraColumn::new(
            "c2c_m",
            ScalarType::F32,
            d.iter().map(|x| x.0).collect(),
        ));
        cambium::io::write(&ca, o, &Default::default(), &bar)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!(
            "n {}  mean {:.4} m  sd {:.4}  max {:.4}  p50 {:.4}  p95 {:.4}  p99 {:.4}  sd x/y/z {:.4}/{:.4}/{:.4}",
            s.n, s.mean_m, s.sd_m, s.max_m, s.p50_m, s.p95_m, s.p99_m, s.sd_x_m, s.sd_y_m, s.sd_z_m
        );
    }
    Ok(())
}

/// A vertical slab along a line, drawn to scale as SVG (the study's trunk profiles): points
/// within --width / 2 of the segment --from → --to (x,y in the cloud's CRS).
#[derive(clap::Args, Debug)]
pub struct ProfileArgs {
    pub input: PathBuf,
    #[arg(long, allow_hyphen_values = true)]
    pub from: String,
    #[arg(long, allow_hyphen_values = true)]
    pub to: String,
    #[arg(long, default_value_t = 0.1)]
    pub width: f64,
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub io: InputArgs,
}

fn xy(s: &str, what: &str) -> anyhow::Result<[f64; 2]> {
    let v = cambium::filter::parse_numbers(s).map_err(|e| anyhow::anyhow!("{what}: {e}"))?;
    if v.len() != 2 || !v.iter().all(|c| c.is_finite()) {
        bail!("{what}: expected two finite numbers x,y, got '{s}'");
    }
    Ok([v[0], v[1]])
}

pub fn run_profile(a: ProfileArgs, ctx: &Ctx) -> anyhow::Result<()> {
    let (from, to) = (xy(&a.from, "--from")?, xy(&a.to, "--to")?);
    if !(a.width > 0.0) {
        bail!("--width must be positive");
    }
    if from == to {
        bail!("--from and --to are the same point");
    }
    cambium::io::check_writable(&a.output)?;
    let c = cambium::io::read(&a.input, &a.io.read_options()?, &ctx.progress())?;
    let p = cambium::compare::profile(&xyz(&c), from, to, a.width);
    let name = a
        .input
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    let svg = cambium::compare::profile_svg(&p, &name, 60_000);
    cambium::io::write_atomic(&a.output, |w| {
        w.write_all(svg.as_bytes())
            .map_err(|e| cambium::io::Error::io(&a.output, e))
    })?;
    ctx.say(format!(
        "{} points in the slab; wrote {}",
        p.len(),
        a.output.display()
    ));
    Ok(())
}
