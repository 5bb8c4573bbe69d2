//! `cambium density`, `cambium voxels`, `cambium change`: branches and pruning.

use super::{Ctx, InputArgs};
use anyhow::{bail, Context};
use cambium::branches::{self, Block};
use cambium::{ExtraColumn, ScalarType};
use std::path::{Path, PathBuf};

/// Thick branch class written by `density`; thin twigs get THIN.
pub const THICK: u8 = 64;
pub const THIN: u8 = 65;

/// Spherical point density N / (4/3·π·R³) of every point (extra attribute `density_per_m3`)
/// and the thick (class 64) / thin (class 65) branch split.
///
/// --classify width (default): a point is thick when its neighbourhood within --width-radius
/// (3 cm) implies a diameter of at least --min-diameter (3 cm): 2√3·√λ₂ of the local scatter
/// for hits from one side, sliding to 2√2·√λ₂ when λ₃/λ₂ says they come from all round. F1
/// 0.92–0.96 against the simulator's TLS truth where the study's rule gets 0.4; range noise
/// comparable to the twigs (MLS, 1–2 cm) makes everything look thick (F1 0.72). --classify
/// density: the peach-orchard study's rule, thick above mean + k·sd of the density.
#[derive(clap::Args, Debug)]
pub struct DensityArgs {
    pub input: PathBuf,
    #[arg(short, long)]
    pub output: PathBuf,
    #[arg(long, default_value_t = 0.2)]
    pub radius: f64,
    #[arg(long, default_value_t = 1.0)]
    pub k: f64,
    /// width | density
    #[arg(long, default_value = "width")]
    pub classify: String,
    /// Thick branches are at least this thick (m).
    #[arg(long, default_value_t = 0.03)]
    pub min_diameter: f64,
    /// Neighbourhood of the width estimate (m); by default --min-diameter.
    #[arg(long)]
    pub width_radius: Option<f64>,
    /// Histogram of the densities as SVG.
    #[arg(long)]
    pub histogram: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub io: InputArgs,
}

pub fn run_density(a: DensityArgs, ctx: &Ctx) -> anyhow::Result<()> {
    if !(a.radius > 0.0) {
        bail!("--radius must be positive");
    }
    cambium::io::check_writable(&a.output)?;
    let bar = ctx.progress();
    let mut c = cambium::io::read(&a.input, &a.io.read_options()?, &bar)?;
    if c.is_empty() {
        bail!("{}: the cloud has no points", a.input.display());
    }
    let t0 = std::time::Instant::now();
    let pts: Vec<[f64; 3]> = c.points().collect();
    let d = branches::point_density(&pts, a.radius);
    let (mut thick, cut) = branches::thick_by_density(&d, a.k);
    match a.classify.as_str() {
        "density" => {}
        "width" => {
            let w = branches::local_width(&pts, a.width_radius.unwrap_or(a.min_diameter));
            thick = w.iter().map(|v| v.is_finite() && *v >= a.min_diameter).collect();
            c.set_extra(ExtraColumn::new("width_m", ScalarType::F32, w));
        }
        m => bail!("--classify: unknown '{m}' (width, density)"),
    }
    let secs = t0.elapsed().as_secs_f64();
    let cls = c.classification_mut();
    for (i, t) in thick.iter().enumerate() {
        cls[i] = if *t { THICK } else { THIN };
    }
    c.set_extra(ExtraColumn::new("density_per_m3", ScalarType::F32, d.clone()));
    cambium::io::write(&c, &a.output, &Default::default(), &bar)?;
    if let Some(h) = &a.histogram {
        let (e, n) = branches::histogram(&d, 60);
        let svg = branches::histogram_svg(&e, &n, cut, "point density (points / m³)");
        cambium::io::write_atomic(h, |w| {
            w.write_all(svg.as_bytes())
                .map_err(|e| cambium::io::Error::io(h, e))
        })?;
    }
    let n_thick = thick.iter().filter(|t| **t).count();
    if a.json {
        println!(
            "{}",
            serde_json::json!({"points": c.len(), "threshold_per_m3": cut, "thick": n_thick, "thin": c.len() - n_thick, "seconds": secs})
        );
    }
    ctx.say(format!(
        "{} points: {} thick ({}), {} thin, in {:.2} s; wrote {}",
        c.len(),
        n_thick,
        if a.classify == "density" {
            format!("density > {cut:.0} /m³")
        } else {
            format!("≥ {} m across", a.min_diameter)
        },
        c.len() - n_thick,
        secs,
        a.output.display()
    ));
    Ok(())
}

/// Occupied voxels and their volume.
#[derive(clap::Args, Debug)]
pub struct VoxelsArgs {
    pub input: PathBuf,
    #[arg(long, default_value_t = 0.1)]
    pub size: f64,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub io: InputArgs,
}

pub fn run_voxels(a: VoxelsArgs, ctx: &Ctx) -> anyhow::Result<()> {
    if !(a.size > 0.0) {
        bail!("--size must be positive");
    }
    let c = cambium::io::read(&a.input, &a.io.read_options()?, &ctx.progress())?;
    let pts: Vec<[f64; 3]> = c.points().collect();
    let b = c.bounds();
    let o = [
        (b.min[0] / a.size).floor() * a.size,
        (b.min[1] / a.size).floor() * a.size,
        (b.min[2] / a.size).floor() * a.size,
    ];
    let occ = branches::occupancy(&pts, a.size, if c.is_empty() { [0.0; 3] } else { o });
    if a.json {
        println!("{}", serde_json::to_string(&occ)?);
    } else {
        println!(
            "{} voxels of {} m: {:.4} m³",
            occ.voxels, occ.size_m, occ.volume_m3
        );
    }
    Ok(())
}

/// Voxel change before → after (removed, added, kept; volumes), optionally per block (CSV
/// id,xmin,ymin,zmin,xmax,ymax,zmax) and regressed against measured weights (CSV id,weight).
#[derive(clap::Args, Debug)]
pub struct ChangeArgs {
    #[arg(long)]
    pub before: PathBuf,
    #[arg(long)]
    pub after: PathBuf,
    #[arg(long, default_value_t = 0.1)]
    pub size: f64,
    /// A point before counts as removed when no point after lies within this distance (m), for
    /// the removed wood volume; it must exceed the after cloud's spacing and noise on branches.
    #[arg(long, default_value_t = 0.025)]
    pub gap: f64,
    #[arg(long)]
    pub blocks: Option<PathBuf>,
    #[arg(long)]
    pub weights: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub io: InputArgs,
}

fn read_table(p: &Path, cols: usize) -> anyhow::Result<Vec<(String, Vec<f64>)>> {
    let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() < cols + 1 {
            bail!(
                "{} line {}: expected {} columns, got {}",
                p.display(),
                k + 1,
                cols + 1,
                f.len()
            );
        }
        let v = f[1..=cols]
            .iter()
            .map(|s| {
                s.parse::<f64>()
                    .with_context(|| format!("{} line {}: '{s}' is not a number", p.display(), k + 1))
            })
            .collect::<anyhow::Result<Vec<f64>>>()?;
        out.push((f[0].to_string(), v));
    }
    Ok(out)
}

pub fn run_change(a: ChangeArgs, ctx: &Ctx) -> anyhow::Result<()> {
    if !(a.size > 0.0) {
        bail!("--size must be positive");
    }
    if !(a.gap > 0.0 && a.gap.is_finite()) {
        bail!("--gap must be a positive distance in metres");
    }
    let bar = ctx.progress();
    let opts = a.io.read_options()?;
    let before: Vec<[f64; 3]> = cambium::io::read(&a.before, &opts, &bar)?.points().collect();
    let after: Vec<[f64; 3]> = cambium::io::read(&a.after, &opts, &bar)?.points().collect();
    let blocks: Vec<Block> = match &a.blocks {
        None => Vec::new(),
        Some(p) => read_table(p, 6)?
            .into_iter()
            .map(|(id, v)| Block {
                id,
                min: [v[0], v[1], v[2]],
                max: [v[3], v[4], v[5]],
            })
            .collect(),
    };
    let (all, per) = branches::change(&before, &after, a.size, &blocks);
    let wood = branches::removed_wood(
        &before,
        &after,
        &branches::WoodVolume {
            gap_m: a.gap,
            ..Default::default()
        },
    );
    // The cloud's range noise: twigs are lost in more than a few mm of it.
    let noise_m = branches::surface_noise(&before, 0.1, 20_000);
    if let Some(noise) = noise_m.filter(|&n| n > branches::NOISY_M) {
        // A warning, not a summary line: shown even with -q.
        eprintln!(
            "warning: {}: flat surfaces are {:.1} mm thick (range noise); branches thinner than a few times that read too thick, so the removed wood volume runs high (about 13 times the true volume on a simulated backpack orchard with 6 mm)",
            a.before.display(),
            1000.0 * noise
        );
    }
    let wood_in =
        |b: &Block| wood.volume_where(&before, |q| (0..3).all(|k| q[k] >= b.min[k] && q[k] <= b.max[k]));
    let fit = match &a.weights {
        None => None,
        Some(p) => {
            let w = read_table(p, 1)?;
            let (mut x, mut y) = (Vec::new(), Vec::new());
            for (id, v) in &w {
                match per.iter().find(|(b, _)| b == id) {
                    Some((_, c)) => {
                        x.push(c.removed_m3);
                        y.push(v[0]);
                    }
                    None => bail!("{}: block '{id}' is not in --blocks", p.display()),
                }
            }
            branches::linear_fit(&x, &y)
        }
    };
    if a.json {
        let rows: Vec<serde_json::Value> = per
            .iter()
            .zip(&blocks)
            .map(|((id, c), b)| serde_json::json!({"id": id, "change": c, "removed_wood_m3": wood_in(b)}))
            .collect();
        println!(
            "{}",
            serde_json::json!({"total": all, "removed_wood": wood, "noise_m": noise_m, "blocks": rows, "weight_fit": fit})
        );
    } else {
        println!(
            "voxels {} m: kept {}, removed {} ({:.4} m³), added {} ({:.4} m³); before {:.4} m³, after {:.4} m³",
            all.size_m, all.kept, all.removed, all.removed_m3, all.added, all.added_m3, all.before_m3, all.after_m3
        );
        println!(
            "removed wood (from the {} points with no point after within {} m): {:.5} m³ along {:.1} m of branch",
            wood.removed_points, a.gap, wood.volume_m3, wood.length_m
        );
        for ((id, c), b) in per.iter().zip(&blocks) {
            println!(
                "  {id}: removed {:.4} m³, added {:.4} m³, removed wood {:.5} m³",
                c.removed_m3,
                c.added_m3,
                wood_in(b)
            );
        }
        if let Some(f) = &fit {
            println!(
                "weight = {:.3} + {:.3} × removed volume; R² {:.3}, RMSE {:.3} (n {})",
                f.intercept, f.slope, f.r2, f.rmse, f.n
            );
        }
    }
    let _ = ctx;
    Ok(())
}
