//! `cambium demo`: simulate a default forest plot, run the pipeline on it, compare with the truth.

use super::Ctx;
use cambium::eval::{self, EvalParams};
use cambium::stems::{self, Inventory, PlotCircle};
use cambium_sim::run::{simulate, SceneKind, SensorKind, SimConfig};
use std::path::PathBuf;

/// Simulate a 0.25 ha forest plot scanned by TLS from its centre (seeded, ~5 M points), write it
/// to DIR (default ./cambium-demo/), run the stem inventory on the raw cloud (ground, stems, DBH,
/// heights) and score it against the simulator's truth: trees found, DBH and height errors.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "cambium-demo")]
    pub dir: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.dir)
        .map_err(|e| anyhow::anyhow!("{}: cannot create the folder: {e}", a.dir.display()))?;
    let prefix = a.dir.join("plot");
    let bar = ctx.progress();
    let t0 = std::time::Instant::now();
    let cfg = SimConfig::default();
    let sum = simulate(&cfg, SceneKind::Forest, SensorKind::Tls, a.seed, &prefix, &bar)?;
    let t_sim = t0.elapsed().as_secs_f64();
    println!(
        "1. simulated a {0} m × {0} m forest plot scanned by TLS from its centre: {1} points, {2} trees in the plot ({3:.1} s)",
        cfg.forest.plot_size_m, sum.points, sum.trees_in_plot, t_sim
    );
    let cloud_path = a.dir.join("plot.laz");
    let t1 = std::time::Instant::now();
    let cloud = cambium::io::read(&cloud_path, &Default::default(), &bar)?;
    let res = stems::inventory(&cloud, &Inventory::tls(), &bar)?;
    let mut trees = res.trees;
    // The scan reaches 25 m well: score the 25 m circle around the scanner.
    let plot = PlotCircle {
        x: 0.0,
        y: 0.0,
        r: 0.5 * cfg.forest.plot_size_m,
    };
    stems::clip_to_plot(&mut trees, &plot);
    let table = a.dir.join("trees.csv");
    cambium::io::table::write_csv(&table, stems::TREE_COLUMNS, &trees)?;
    let t_inv = t1.elapsed().as_secs_f64();
    println!(
        "2. inventory of the raw cloud: {} trees within {} m of the scanner, {} with DBH, {} with height ({:.1} s)",
        trees.len(),
        plot.r,
        trees.iter().filter(|t| t.dbh_m.is_some()).count(),
        trees.iter().filter(|t| t.height_m.is_some()).count(),
        t_inv
    );
    let det = cambium::io::table::read_trees(&table)?;
    let truth = cambium::io::table::read_trees(&a.dir.join("plot_truth.csv"))?;
    let r = eval::evaluate(
        &det,
        &truth,
        &EvalParams {
            max_dist: 0.75,
            min_dbh: 0.1,
            plot: Some((plot.x, plot.y, plot.r)),
        },
    );
    println!(
        "3. against the truth (trees with DBH ≥ 10 cm within {} m):",
        plot.r
    );
    for line in super::eval::summary(&r).lines() {
        println!("   {line}");
    }
    println!(
        "files in {}: plot.laz, plot_truth.csv, trees.csv ({:.1} s in all)",
        a.dir.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
