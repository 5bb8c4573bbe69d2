//! `cambium eval`: detected trees against a reference table.

use super::Ctx;
use anyhow::bail;
use cambium::eval::{self, EvalParams};
use std::path::PathBuf;

/// Score a tree table against a reference: one-to-one matching (Hungarian, within --max-dist),
/// precision, recall, F1, DBH RMSE and bias (cm and %), median absolute error, R², relative
/// errors (as the 2D-scanner UAV study reports them) and height RMSE. The reference needs only
/// x,y,dbh_m (height_m optional; dbh_cm or dbh_mm are converted, easting/northing taken for
/// x/y); extra columns are ignored.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub detected: PathBuf,
    #[arg(long)]
    pub reference: PathBuf,
    #[arg(long, default_value_t = 0.75)]
    pub max_dist: f64,
    /// Only reference trees at least this thick count (m).
    #[arg(long, default_value_t = 0.0)]
    pub min_dbh: f64,
    #[arg(long, allow_hyphen_values = true)]
    pub plot_center: Option<String>,
    #[arg(long)]
    pub plot_radius: Option<f64>,
    /// Only detected rows whose `accepted` column is true (2D-scanner objects).
    #[arg(long)]
    pub accepted_only: bool,
    #[arg(long)]
    pub json: bool,
    /// Write dbh.svg and stem_map.svg here.
    #[arg(long)]
    pub plot_dir: Option<PathBuf>,
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    if !(a.max_dist > 0.0) {
        bail!("--max-dist must be positive");
    }
    let mut det = cambium::io::table::read_trees(&a.detected)?;
    if a.accepted_only {
        det = filter_accepted(&a.detected, det)?;
    }
    let refr = cambium::io::table::read_trees(&a.reference)?;
    let plot = match (&a.plot_center, a.plot_radius) {
        (Some(c), Some(r)) => {
            let (x, y) = super::pair(c, "--plot-center")?;
            if !(r > 0.0 && r.is_finite()) {
                bail!("--plot-radius must be a positive number of metres, got {r}");
            }
            if !refr.iter().any(|t| (t.x - x).hypot(t.y - y) <= r) {
                bail!(
                    "{}: no reference tree lies within {r} m of {x},{y}: give the plot in the reference's coordinates",
                    a.reference.display()
                );
            }
            Some((x, y, r))
        }
        (None, None) => None,
        _ => bail!("--plot-center and --plot-radius go together"),
    };
    let r = eval::evaluate(
        &det,
        &refr,
        &EvalParams {
            max_dist: a.max_dist,
            min_dbh: a.min_dbh,
            plot,
        },
    );
    if let Some(d) = &a.plot_dir {
        std::fs::create_dir_all(d).map_err(|e| anyhow::anyhow!("{}: {e}", d.display()))?;
        for (name, svg) in [
            ("dbh.svg", eval::svg::dbh_scatter(&det, &refr, &r)),
            ("stem_map.svg", eval::svg::stem_map(&det, &refr, &r)),
        ] {
            let p = d.join(name);
            cambium::io::write_atomic(&p, |w| {
                w.write_all(svg.as_bytes())
                    .map_err(|e| cambium::io::Error::io(&p, e))
            })?;
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report_json(&r)?)?);
    } else {
        println!("{}", summary(&r));
    }
    let _ = ctx;
    Ok(())
}

/// The report as JSON, with `null` for the errors of a quantity no matched pair has (the
/// library's zeros there would read as a perfect score).
fn report_json(r: &eval::Report) -> anyhow::Result<serde_json::Value> {
    let mut v = serde_json::to_value(r)?;
    for (key, also) in [("dbh", &["dbh_rmse_cm", "dbh_bias_cm"][..]), ("height", &[][..])] {
        if v[key]["n"] != 0 {
            continue;
        }
        if let Some(o) = v[key].as_object_mut() {
            for (k, x) in o.iter_mut() {
                if k != "n" {
                    *x = serde_json::Value::Null;
                }
            }
        }
        for k in also {
            v[*k] = serde_json::Value::Null;
        }
    }
    if r.matched == 0 {
        v["mean_distance_m"] = serde_json::Value::Null;
    }
    Ok(v)
}

pub fn summary(r: &eval::Report) -> String {
    let mut out = format!(
        "detected {}  reference {}  matched {}\nprecision {:.3}  recall {:.3}  F1 {:.3}",
        r.detected, r.reference, r.matched, r.precision, r.recall, r.f1,
    );
    if r.matched > 0 {
        out += &format!("  mean distance {:.2} m", r.mean_distance_m);
    }
    if r.dbh.n == 0 {
        out += &format!(
            "\nDBH: no matched pair has a DBH in both tables (matched without DBH: {})",
            r.dbh_missing
        );
    } else {
        out += &format!(
            "\nDBH (n={}): RMSE {:.2} cm ({:.1} %)  bias {:+.2} cm ({:+.1} %)  median |error| {:.2} cm  R² {:.3}  (matched without DBH: {})",
            r.dbh.n,
            r.dbh.rmse * 100.0,
            r.dbh.rmse_pct,
            r.dbh.bias * 100.0,
            r.dbh.bias_pct,
            r.dbh.median_abs_error * 100.0,
            r.dbh.r2,
            r.dbh_missing,
        );
    }
    if r.height.n == 0 {
        out += "\nheight: no matched pair has a height in both tables";
    } else {
        out += &format!(
            "\nheight (n={}): RMSE {:.2} m  bias {:+.2} m  R² {:.3}",
            r.height.n, r.height.rmse, r.height.bias, r.height.r2
        );
    }
    out
}

fn filter_accepted(
    path: &std::path::Path,
    rows: Vec<cambium::io::table::TreeRow>,
) -> anyhow::Result<Vec<cambium::io::table::TreeRow>> {
    let mut rd = csv::Reader::from_path(path)?;
    let h = rd.headers()?.clone();
    let Some(k) = h.iter().position(|c| c == "accepted") else {
        bail!("{}: --accepted-only needs an 'accepted' column", path.display());
    };
    let flags: Vec<bool> = rd
        .records()
        .map(|r| r.map(|r| matches!(r.get(k).unwrap_or(""), "true" | "1" | "yes")))
        .collect::<Result<_, _>>()?;
    Ok(rows
        .into_iter()
        .zip(flags)
        .filter(|(_, f)| *f)
        .map(|(r, _)| r)
        .collect())
}
