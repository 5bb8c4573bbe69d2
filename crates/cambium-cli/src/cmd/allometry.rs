//! `cambium biomass` and `cambium dbh-model`: per-tree numbers from a tree table.

use super::Ctx;
use anyhow::{bail, Context};
use cambium::biomass::{self, Equation, Inputs};
use cambium::dbh_model::{self, DbhModel, Forest, ForestParams};
use std::path::{Path, PathBuf};

/// A CSV table kept as text, to be written back with new columns.
struct Table {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn read(path: &Path) -> anyhow::Result<Table> {
        cambium::io::note_input(path);
        let mut r = csv::ReaderBuilder::new()
            .flexible(false)
            .trim(csv::Trim::All)
            .from_path(path)
            .with_context(|| format!("{}: cannot open", path.display()))?;
        let header: Vec<String> = r
            .headers()
            .with_context(|| format!("{}: no header line", path.display()))?
            .iter()
            .map(str::to_string)
            .collect();
        let mut rows = Vec::new();
        for (k, rec) in r.records().enumerate() {
            let rec = rec.map_err(|e| anyhow::anyhow!("{}: line {}: {e}", path.display(), k + 2))?;
            rows.push(rec.iter().map(str::to_string).collect());
        }
        Ok(Table {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h.eq_ignore_ascii_case(name))
    }

    fn need(&self, name: &str) -> anyhow::Result<usize> {
        self.col(name).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no column '{name}' (columns: {})",
                self.path.display(),
                self.header.join(", ")
            )
        })
    }

    /// The number in row `r`, column `c`: `None` when empty or NA, an error naming the line
    /// when not a number.
    fn num(&self, r: usize, c: usize) -> anyhow::Result<Option<f64>> {
        let s = self.rows[r][c].as_str();
        if s.is_empty() || s.eq_ignore_ascii_case("na") || s.eq_ignore_ascii_case("nan") {
            return Ok(None);
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => bail!(
                "{}: line {}, column '{}': expected a number, got '{s}'",
                self.path.display(),
                r + 2,
                self.header[c]
            ),
        }
    }

    /// Refuses sizes no tree has in the `dbh_m` and `height_m` columns, when present
    /// ([`cambium::io::table::check_metres`]).
    fn check_sizes(&self) -> anyhow::Result<()> {
        let column = |name: &str| -> anyhow::Result<Vec<Option<f64>>> {
            match self.col(name) {
                Some(c) => (0..self.rows.len()).map(|r| self.num(r, c)).collect(),
                None => Ok(Vec::new()),
            }
        };
        let (d, h) = (column("dbh_m")?, column("height_m")?);
        cambium::io::table::check_metres(&self.path, ("dbh_m", lines_of(&d)), ("height_m", lines_of(&h)))?;
        Ok(())
    }

    fn write_with(&self, out: &Path, names: &[String], values: &[Vec<Option<f64>>]) -> anyhow::Result<()> {
        cambium::io::write_atomic(out, |w| {
            let mut wr = csv::Writer::from_writer(w);
            let err = |e: csv::Error| cambium::io::Error::format(out, e.to_string());
            let mut h = self.header.clone();
            h.extend(names.iter().cloned());
            wr.write_record(&h).map_err(err)?;
            for (r, row) in self.rows.iter().enumerate() {
                let mut rec = row.clone();
                rec.extend(
                    values
                        .iter()
                        .map(|col| col[r].map_or(String::new(), |v| format!("{v}"))),
                );
                wr.write_record(&rec).map_err(err)?;
            }
            wr.flush().map_err(|e| cambium::io::Error::io(out, e))
        })?;
        Ok(())
    }
}

/// A column's values with their line numbers (the header is line 1).
fn lines_of(col: &[Option<f64>]) -> impl Iterator<Item = (u64, f64)> + '_ {
    col.iter()
        .enumerate()
        .filter_map(|(r, v)| Some((r as u64 + 2, (*v)?)))
}

/// Add above-ground biomass, carbon and CO2e to every tree of a table (columns agb_kg,
/// carbon_kg, co2e_kg); the table needs dbh_m, and height_m and wood density for the
/// equations that use them. Equations: chave2014 (Chave et al. 2014 eq. 4, D, H, wood density),
/// chave2014-e:E (eq. 7, D, wood density and the site's E), jenkins:GROUP (Jenkins et al.
/// 2003: aspen-alder-cottonwood-willow, soft-maple-birch, mixed-hardwood,
/// hard-maple-oak-hickory-beech, cedar-larch, douglas-fir, true-fir-hemlock, pine, spruce,
/// woodland), or expr:EXPRESSION over dbh_cm, dbh_m, height_m, wd (e.g.
/// 'expr:0.0673*(wd*dbh_cm^2*height_m)^0.976'). With --area-ha, prints totals per hectare.
#[derive(clap::Args, Debug)]
pub struct BiomassArgs {
    /// Tree table (CSV with a header).
    pub table: PathBuf,
    #[arg(long)]
    pub equation: String,
    /// Wood density for every tree (g/cm³)...
    #[arg(long, conflicts_with = "wd_column")]
    pub wood_density: Option<f64>,
    /// ...or the column that holds it.
    #[arg(long)]
    pub wd_column: Option<String>,
    #[arg(long, default_value_t = biomass::CARBON_FRACTION)]
    pub carbon_fraction: f64,
    /// Plot area (ha), for totals per hectare.
    #[arg(long)]
    pub area_ha: Option<f64>,
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print the totals as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run_biomass(a: BiomassArgs, ctx: &Ctx) -> anyhow::Result<()> {
    let eq: Equation = a
        .equation
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--equation: {e}"))?;
    if !(a.carbon_fraction > 0.0 && a.carbon_fraction <= 1.0) {
        bail!(
            "--carbon-fraction: expected a share in (0, 1], got {}",
            a.carbon_fraction
        );
    }
    if let Some(w) = a.wood_density {
        if !(w > 0.0 && w < 2.0) {
            bail!("--wood-density: expected g/cm³ between 0 and 2, got {w}");
        }
    }
    if let Some(ar) = a.area_ha {
        if !(ar > 0.0 && ar.is_finite()) {
            bail!("--area-ha: expected a positive area in hectares, got {ar}");
        }
    }
    let t = Table::read(&a.table)?;
    let c_dbh = t.need("dbh_m")?;
    let c_h = if eq.needs_height() {
        Some(t.need("height_m")?)
    } else {
        t.col("height_m")
    };
    let c_wd = match &a.wd_column {
        Some(n) => Some(t.need(n)?),
        None => None,
    };
    if eq.needs_wood_density() && a.wood_density.is_none() && c_wd.is_none() {
        bail!(
            "--equation {}: needs a wood density (--wood-density G_CM3 or --wd-column NAME)",
            a.equation
        );
    }
    cambium::io::check_writable(&a.output)?;
    let dbhs: Vec<Option<f64>> = (0..t.rows.len())
        .map(|r| t.num(r, c_dbh))
        .collect::<Result<_, _>>()?;
    let heights: Vec<Option<f64>> = match c_h {
        Some(c) => (0..t.rows.len()).map(|r| t.num(r, c)).collect::<Result<_, _>>()?,
        None => vec![None; t.rows.len()],
    };
    cambium::io::table::check_metres(
        &a.table,
        ("dbh_m", lines_of(&dbhs)),
        ("height_m", lines_of(&heights)),
    )?;
    let (mut agb, mut carbon, mut co2) = (Vec::new(), Vec::new(), Vec::new());
    let mut missing = 0usize;
    let mut below_range = 0usize;
    for r in 0..t.rows.len() {
        let (dbh, h) = (dbhs[r], heights[r]);
        let wd = match c_wd {
            Some(c) => t.num(r, c)?,
            None => a.wood_density,
        };
        let v = dbh.and_then(|d| {
            biomass::agb_kg(
                &eq,
                &Inputs {
                    dbh_m: d,
                    height_m: h,
                    wd,
                },
            )
        });
        if v.is_none() {
            missing += 1;
        } else if let (Some(d), Some(lo)) = (dbh, eq.min_dbh_cm()) {
            if 100.0 * d < lo {
                below_range += 1;
            }
        }
        agb.push(v);
        carbon.push(v.map(|v| v * a.carbon_fraction));
        co2.push(v.map(|v| v * a.carbon_fraction * biomass::CO2_PER_C));
    }
    t.write_with(
        &a.output,
        &["agb_kg".into(), "carbon_kg".into(), "co2e_kg".into()],
        &[agb.clone(), carbon, co2],
    )?;
    let total_mg: f64 = agb.iter().flatten().sum::<f64>() / 1000.0;
    let n = agb.iter().flatten().count();
    let per_ha = a.area_ha.map(|ar| total_mg / ar);
    let summary = serde_json::json!({
        "trees": t.rows.len(),
        "trees_with_agb": n,
        "agb_mg": total_mg,
        "carbon_mg": total_mg * a.carbon_fraction,
        "co2e_mg": total_mg * a.carbon_fraction * biomass::CO2_PER_C,
        "agb_mg_per_ha": per_ha,
        "carbon_mg_per_ha": per_ha.map(|v| v * a.carbon_fraction),
        "co2e_mg_per_ha": per_ha.map(|v| v * a.carbon_fraction * biomass::CO2_PER_C),
    });
    if a.json {
        println!("{summary}");
    }
    let mut msg = format!("{n} of {} trees: AGB {total_mg:.2} Mg", t.rows.len());
    if let Some(p) = per_ha {
        msg.push_str(&format!(
            ", {p:.1} Mg/ha, carbon {:.1} Mg C/ha, {:.1} Mg CO2e/ha",
            p * a.carbon_fraction,
            p * a.carbon_fraction * biomass::CO2_PER_C
        ));
    }
    if missing > 0 {
        msg.push_str(&format!(
            " ({missing} without a value: missing DBH, height or wood density)"
        ));
    }
    ctx.say(msg);
    if below_range > 0 {
        ctx.say(format!(
            "{below_range} {} a DBH under {} cm, below the trees --equation {} was fitted to: {} AGB is an extrapolation",
            if below_range == 1 { "tree has" } else { "trees have" },
            eq.min_dbh_cm().unwrap_or(0.0),
            a.equation,
            if below_range == 1 { "its" } else { "their" }
        ));
    }
    Ok(())
}

/// Models of DBH from what ALS sees: train one on a table with measured DBH, or predict with it.
#[derive(clap::Args, Debug)]
pub struct DbhModelArgs {
    #[command(subcommand)]
    pub cmd: DbhModelCmd,
}

#[derive(clap::Subcommand, Debug)]
pub enum DbhModelCmd {
    /// Fit a model of dbh_m on features and print its k-fold cross-validated RMSE (and that of
    /// the height power law, for comparison). --kind forest (random forest, 500 trees, mtry p/3,
    /// leaves ≥ 5) or power (DBH = a·H^b on height_m).
    Train(TrainArgs),
    /// Add a predicted DBH to every row (column dbh_m, or dbh_pred_m when dbh_m exists);
    /// without --model, the default height power law DBH = 0.00404·H^1.371 (m).
    Predict(PredictArgs),
}

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    #[arg(long)]
    pub table: PathBuf,
    #[arg(long, value_delimiter = ',', default_value = "height_m")]
    pub features: Vec<String>,
    #[arg(long, default_value = "dbh_m")]
    pub target: String,
    #[arg(long, default_value = "forest", value_parser = ["forest", "power"])]
    pub kind: String,
    #[arg(long, default_value_t = 500)]
    pub trees: usize,
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print the cross-validation as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug)]
pub struct PredictArgs {
    #[arg(long)]
    pub table: PathBuf,
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run_dbh_model(a: DbhModelArgs, ctx: &Ctx) -> anyhow::Result<()> {
    match a.cmd {
        DbhModelCmd::Train(t) => train(t, ctx),
        DbhModelCmd::Predict(p) => predict(p, ctx),
    }
}

/// Rows with every feature (and the target) present.
fn design(
    t: &Table,
    features: &[String],
    target: Option<&str>,
) -> anyhow::Result<(Vec<Vec<f64>>, Vec<f64>, Vec<usize>)> {
    let cols: Vec<usize> = features
        .iter()
        .map(|f| t.need(f))
        .collect::<anyhow::Result<_>>()?;
    let ct = target.map(|n| t.need(n)).transpose()?;
    let (mut x, mut y, mut rows) = (Vec::new(), Vec::new(), Vec::new());
    'row: for r in 0..t.rows.len() {
        let mut v = Vec::with_capacity(cols.len());
        for &c in &cols {
            match t.num(r, c)? {
                Some(q) => v.push(q),
                None => continue 'row,
            }
        }
        if let Some(c) = ct {
            match t.num(r, c)? {
                Some(q) if q > 0.0 => y.push(q),
                _ => continue 'row,
            }
        }
        x.push(v);
        rows.push(r);
    }
    Ok((x, y, rows))
}

fn train(a: TrainArgs, ctx: &Ctx) -> anyhow::Result<()> {
    if a.features.is_empty() || a.features.iter().any(|f| f.is_empty()) {
        bail!("--features: expected column names, e.g. height_m,elevation_m,slope_deg");
    }
    if !(1..=10_000).contains(&a.trees) || !(2..=100).contains(&a.folds) {
        bail!("--trees must be 1 to 10000 and --folds 2 to 100");
    }
    let t = Table::read(&a.table)?;
    t.check_sizes()?;
    let power_only = a.kind == "power";
    if power_only && a.features != ["height_m"] {
        bail!("--kind power uses height_m alone; drop --features or use --kind forest");
    }
    let (x, y, rows) = design(&t, &a.features, Some(&a.target))?;
    if x.len() < 2 * a.folds {
        bail!(
            "{}: {} rows have every feature and a positive {}; at least {} are needed for {}-fold validation",
            a.table.display(),
            x.len(),
            a.target,
            2 * a.folds,
            a.folds
        );
    }
    cambium::io::check_writable(&a.output)?;
    let fp = ForestParams {
        trees: a.trees,
        seed: a.seed,
        ..Default::default()
    };
    let features = a.features.clone();
    let fit_forest = |x: &[Vec<f64>], y: &[f64]| {
        Some(DbhModel::Forest {
            features: features.clone(),
            forest: Forest::fit(x, y, &fp),
        })
    };
    // The power law on height, when height is a feature: the baseline a forest must beat.
    let hcol = a.features.iter().position(|f| f == "height_m");
    let pow_x: Vec<Vec<f64>> = x.iter().map(|r| vec![r[hcol.unwrap_or(0)]]).collect();
    let cv_pow =
        hcol.and_then(|_| dbh_model::cross_validate(&pow_x, &y, a.folds, a.seed, dbh_model::fit_power_rows));
    let (model, cv) = if power_only {
        let m = dbh_model::fit_power_rows(&pow_x, &y).context("no spread in height_m to fit a power law")?;
        (m, cv_pow)
    } else {
        let cv = dbh_model::cross_validate(&x, &y, a.folds, a.seed, fit_forest);
        (fit_forest(&x, &y).expect("a forest always fits"), cv)
    };
    let json = serde_json::to_vec(&model)?;
    cambium::io::write_atomic(&a.output, |w| {
        w.write_all(&json)
            .map_err(|e| cambium::io::Error::io(&a.output, e))
    })?;
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "rows": rows.len(),
                "skipped": t.rows.len() - rows.len(),
                "kind": a.kind,
                "folds": a.folds,
                "cv_rmse_m": cv,
                "power_law_cv_rmse_m": cv_pow,
                "mean_m": mean,
            })
        );
    }
    let fmt = |v: Option<f64>| {
        v.map_or("n/a".to_string(), |v| {
            format!("{:.2} cm ({:.1} %)", 100.0 * v, 100.0 * v / mean)
        })
    };
    ctx.say(format!(
        "{} model on {} rows ({} skipped: a feature or {} missing): {}-fold CV RMSE {}; power law on height {}; written to {}",
        a.kind,
        rows.len(),
        t.rows.len() - rows.len(),
        a.target,
        a.folds,
        fmt(cv),
        fmt(cv_pow),
        a.output.display()
    ));
    Ok(())
}

fn predict(a: PredictArgs, ctx: &Ctx) -> anyhow::Result<()> {
    let model: DbhModel = match &a.model {
        Some(p) => {
            let text = std::fs::read(p).with_context(|| format!("{}: cannot read", p.display()))?;
            serde_json::from_slice(&text)
                .with_context(|| format!("{}: not a cambium DBH model", p.display()))?
        }
        None => DbhModel::default(),
    };
    let t = Table::read(&a.table)?;
    t.check_sizes()?;
    cambium::io::check_writable(&a.output)?;
    let features = model.features();
    let (x, _, rows) = design(&t, &features, None)?;
    let mut out = vec![None; t.rows.len()];
    for (r, row) in rows.iter().zip(&x) {
        out[*r] = model.predict(row);
    }
    let name = if t.col("dbh_m").is_some() {
        "dbh_pred_m"
    } else {
        "dbh_m"
    };
    t.write_with(&a.output, &[name.to_string()], &[out.clone()])?;
    ctx.say(format!(
        "{} of {} rows got a {name} (others miss one of {})",
        out.iter().flatten().count(),
        t.rows.len(),
        features.join(", ")
    ));
    Ok(())
}
