//! `cambium locate`: the sensor's position from its stem map matched to a global one.

use super::Ctx;
use anyhow::{bail, Context};
use cambium::io::table::{read_trees, TreeRow};
use cambium::locate::{
    index_file, locate, GlobalMap, LocateMethod, MatchKind, Prior, Solution, Stem, TreePs,
};
use std::path::{Path, PathBuf};

/// Locate a sensor without GNSS: match its local stem map (x,y in the sensor's frame, dbh_m) to
/// a global stem map (x,y in a projected CRS, dbh_m; CSV or an index from --save-index).
/// Reports status (ok / no_solution with the reason), x, y (the sensor in the global CRS),
/// heading_deg (local → global, counter-clockwise), matched, rmse_m, uncertainty_m.
///
/// --method consensus (default): pairs of stems matched by distance and DBH, no heading or
/// prior needed, with an ambiguity test. --method treeps / treeps-dbh: the TreePS study's
/// brute-force matching (2.5 m; or 5 m and 5 cm) with trilateration; needs --prior.
/// --batch plots.csv runs many local maps (columns plot_id,local[,prior_x,prior_y,prior_radius_m];
/// `local` relative to the batch file) against the global map loaded once.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub local: Option<PathBuf>,
    #[arg(long)]
    pub global: PathBuf,
    /// Prior position `x,y` (degraded GNSS) in the global CRS.
    #[arg(long, allow_hyphen_values = true)]
    pub prior: Option<String>,
    /// Radius of the prior (m).
    #[arg(long, default_value_t = 30.0)]
    pub prior_radius: f64,
    /// Heading prior (degrees, local → global, counter-clockwise) and its tolerance.
    #[arg(long, allow_hyphen_values = true)]
    pub heading: Option<f64>,
    #[arg(long, default_value_t = 20.0)]
    pub heading_tol: f64,
    /// consensus | treeps | treeps-dbh
    #[arg(long, default_value = "consensus")]
    pub method: String,
    /// Write the matched pairs as CSV.
    #[arg(long)]
    pub pairs: Option<PathBuf>,
    /// Many plots: a CSV with plot_id,local[,prior_x,prior_y,prior_radius_m].
    #[arg(long)]
    pub batch: Option<PathBuf>,
    /// Batch results (CSV); stdout when absent.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Save the global map as an index file for fast loading, then exit.
    #[arg(long)]
    pub save_index: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

fn stems(rows: Vec<TreeRow>) -> Vec<Stem> {
    rows.into_iter()
        .map(|r| Stem {
            x: r.x,
            y: r.y,
            dbh_m: r.dbh_m,
            height_m: r.height_m,
        })
        .collect()
}

fn load_global(p: &Path) -> anyhow::Result<GlobalMap> {
    if index_file::is_index(p) {
        return Ok(index_file::read_index(p)?);
    }
    Ok(GlobalMap::new(stems(read_trees(p)?)))
}

fn method(name: &str) -> anyhow::Result<LocateMethod> {
    Ok(match name {
        "consensus" => LocateMethod::default(),
        "treeps" => LocateMethod::TreePs(TreePs::new(MatchKind::Spatial)),
        "treeps-dbh" => LocateMethod::TreePs(TreePs::new(MatchKind::SpatialDbh)),
        m => bail!("--method: unknown '{m}' (consensus, treeps, treeps-dbh)"),
    })
}

fn json_of(s: &Solution) -> serde_json::Value {
    let num = |v: f64| {
        if v.is_finite() {
            serde_json::json!(v)
        } else {
            serde_json::Value::Null
        }
    };
    serde_json::json!({
        "status": s.status,
        "reason": s.reason,
        "x": num(s.x),
        "y": num(s.y),
        "heading_deg": num(s.heading_deg),
        "matched": s.matched,
        "rmse_m": num(s.rmse_m),
        "uncertainty_m": num(s.uncertainty_m),
        "score": s.score,
        "second_score": s.second_score,
    })
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let g = load_global(&a.global)?;
    let t_load = t0.elapsed().as_secs_f64();
    if let Some(out) = &a.save_index {
        index_file::write_index(out, &g)?;
        ctx.say(format!(
            "wrote {} stems to {} in {:.2} s",
            g.len(),
            out.display(),
            t0.elapsed().as_secs_f64()
        ));
        return Ok(());
    }
    let m = method(&a.method)?;
    let heading = a.heading;
    if heading.is_some_and(|h| !h.is_finite()) || !(a.heading_tol > 0.0 && a.heading_tol <= 180.0) {
        bail!(
            "--heading must be a finite angle in degrees and --heading-tol 0 to 180°, got {} and {}",
            heading.map_or("none".to_string(), |h| h.to_string()),
            a.heading_tol
        );
    }
    let prior_at = |xy: Option<(f64, f64)>, r: f64| {
        xy.map(|(x, y)| Prior {
            x,
            y,
            radius_m: r,
            heading_deg: heading,
            heading_tol_deg: a.heading_tol,
        })
    };
    let cli_prior = match &a.prior {
        None => None,
        Some(s) => {
            let v = cambium::filter::parse_numbers(s).map_err(|e| anyhow::anyhow!("--prior: {e}"))?;
            if v.len() != 2 {
                bail!("--prior: expected x,y");
            }
            Some((v[0], v[1]))
        }
    };
    if !(a.prior_radius >= 0.0) {
        bail!("--prior-radius must be ≥ 0");
    }
    if let Some(batch) = &a.batch {
        return run_batch(batch, &a, &g, &m, heading, ctx, t_load);
    }
    let Some(local_path) = &a.local else {
        bail!("give --local L.csv (or --batch plots.csv)");
    };
    let local = stems(read_trees(local_path)?);
    if let Some(p) = &a.pairs {
        cambium::io::check_writable(p)?;
    }
    let prior = prior_at(cli_prior, a.prior_radius);
    let t1 = std::time::Instant::now();
    let s = locate(&local, &g, prior.as_ref(), &m);
    let secs = t1.elapsed().as_secs_f64();
    if let Some(p) = &a.pairs {
        let rows: Vec<(usize, usize, f64, f64, f64, f64, f64)> = s
            .pairs
            .iter()
            .map(|q| {
                let (l, gs) = (&local[q.local], &g.stems[q.global]);
                (q.local, q.global, l.x, l.y, gs.x, gs.y, q.distance_m)
            })
            .collect();
        cambium::io::table::write_csv(
            p,
            &[
                "local_index",
                "global_index",
                "local_x",
                "local_y",
                "global_x",
                "global_y",
                "distance_m",
            ],
            &rows,
        )?;
    }
    if a.json {
        println!("{}", json_of(&s));
    } else {
        match s.status {
            "ok" => println!(
                "ok: x {:.3} y {:.3} heading {:.2}° — {} stems matched, rmse {:.2} m, uncertainty {:.2} m",
                s.x, s.y, s.heading_deg, s.matched, s.rmse_m, s.uncertainty_m
            ),
            _ => println!("no_solution: {}", s.reason.as_deref().unwrap_or("")),
        }
    }
    ctx.say(format!(
        "{} local stems against {} global ({} loaded in {:.2} s); matched in {:.3} s",
        local.len(),
        g.len(),
        a.global.display(),
        t_load,
        secs
    ));
    Ok(())
}

fn run_batch(
    batch: &Path,
    a: &Args,
    g: &GlobalMap,
    m: &LocateMethod,
    heading: Option<f64>,
    ctx: &Ctx,
    t_load: f64,
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(batch).with_context(|| format!("{}: cannot read", batch.display()))?;
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let head = rd
        .headers()
        .with_context(|| format!("{}: no header", batch.display()))?
        .clone();
    let col = |n: &str| head.iter().position(|h| h.eq_ignore_ascii_case(n));
    let Some(il) = col("local") else {
        bail!(
            "{}: no 'local' column (plot_id,local[,prior_x,prior_y,prior_radius_m])",
            batch.display()
        );
    };
    let (iid, ipx, ipy, ipr) = (
        col("plot_id"),
        col("prior_x"),
        col("prior_y"),
        col("prior_radius_m"),
    );
    let dir = batch.parent().unwrap_or(Path::new("."));
    let mut rows = Vec::new();
    let t0 = std::time::Instant::now();
    for (k, rec) in rd.records().enumerate() {
        let line = k + 2;
        let rec = rec.with_context(|| format!("{} line {line}", batch.display()))?;
        let get = |i: Option<usize>| i.and_then(|i| rec.get(i)).filter(|s| !s.is_empty());
        let num = |i: Option<usize>, n: &str| -> anyhow::Result<Option<f64>> {
            get(i)
                .map(|s| {
                    s.parse::<f64>().with_context(|| {
                        format!(
                            "{} line {line}: '{s}' in column '{n}' is not a number",
                            batch.display()
                        )
                    })
                })
                .transpose()
        };
        let id = get(iid).unwrap_or("").to_string();
        let path = dir.join(rec.get(il).unwrap_or(""));
        let local = stems(read_trees(&path)?);
        let px = num(ipx, "prior_x")?;
        let py = num(ipy, "prior_y")?;
        let r = num(ipr, "prior_radius_m")?.unwrap_or(a.prior_radius);
        let prior = match (px, py) {
            (Some(x), Some(y)) => Some(Prior {
                x,
                y,
                radius_m: r,
                heading_deg: heading,
                heading_tol_deg: a.heading_tol,
            }),
            _ => None,
        };
        let t = std::time::Instant::now();
        let s = locate(&local, g, prior.as_ref(), m);
        rows.push((id, s, t.elapsed().as_secs_f64()));
    }
    let ok = rows.iter().filter(|r| r.1.is_ok()).count();
    let header = [
        "plot_id",
        "status",
        "x",
        "y",
        "heading_deg",
        "matched",
        "rmse_m",
        "uncertainty_m",
        "seconds",
        "reason",
    ];
    let table: Vec<(String, &str, f64, f64, f64, usize, f64, f64, f64, String)> = rows
        .iter()
        .map(|(id, s, t)| {
            (
                id.clone(),
                s.status,
                s.x,
                s.y,
                s.heading_deg,
                s.matched,
                s.rmse_m,
                s.uncertainty_m,
                *t,
                s.reason.clone().unwrap_or_default(),
            )
        })
        .collect();
    match &a.output {
        Some(o) => cambium::io::table::write_csv(o, &header, &table)?,
        None => {
            let mut w = csv::Writer::from_writer(std::io::stdout());
            w.write_record(header)?;
            for r in &table {
                w.serialize(r)?;
            }
            w.flush()?;
        }
    }
    ctx.say(format!(
        "{} plots: {ok} located, {} no_solution; global map of {} stems loaded once in {:.2} s; {:.1} ms per plot",
        rows.len(),
        rows.len() - ok,
        g.len(),
        t_load,
        1e3 * t0.elapsed().as_secs_f64() / rows.len().max(1) as f64
    ));
    Ok(())
}
