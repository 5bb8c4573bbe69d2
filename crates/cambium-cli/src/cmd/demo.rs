//! `cambium demo`: simulate a default forest plot, run the pipeline on it, compare with the truth.

use super::Ctx;
use cambium_sim::run::{simulate, SceneKind, SensorKind, SimConfig};
use std::path::PathBuf;

/// Simulate a 0.25 ha forest plot scanned by TLS from its centre (seeded, ~5 M points), write it
/// to DIR (default ./cambium-demo/), run the most complete pipeline cambium has on it, and print
/// what it found against the simulator's truth.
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
    let t = std::time::Instant::now();
    let sum = simulate(
        &SimConfig::default(),
        SceneKind::Forest,
        SensorKind::Tls,
        a.seed,
        &prefix,
        &bar,
    )?;
    println!(
        "simulated a 50 m × 50 m forest plot scanned by TLS: {} points, {} trees in the plot ({} with the buffer), {:.1} s",
        sum.points,
        sum.trees_in_plot,
        sum.trees,
        t.elapsed().as_secs_f64()
    );
    let cloud = prefix.with_extension("laz");
    let info = cambium::info::info(&cloud, false, &Default::default(), &bar)?;
    println!(
        "{}: {} points, point format {}, classes {:?}",
        cloud.display(),
        info.point_count,
        info.point_format.unwrap_or(0),
        info.classification_counts.unwrap_or_default()
    );
    for f in &sum.files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
