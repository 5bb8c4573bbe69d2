//! `cambium chm` and `cambium treetops`: canopy height and tree tops from above.

use super::ground::CsfArgs;
use super::{Ctx, InputArgs};
use anyhow::bail;
use cambium::canopy::{self, Window};
use std::path::PathBuf;

/// Heights above ground of a cloud: z itself when normalised, else from CSF ground and a TIN.
fn heights(cloud: &mut cambium::PointCloud, normalized: bool, csf: &CsfArgs) -> anyhow::Result<Vec<f64>> {
    if normalized {
        return Ok(cloud.z.clone());
    }
    let tin = super::ground::terrain_of(cloud, csf, true)?;
    Ok(cambium::terrain::normalize(cloud, &tin))
}

/// Write a canopy height model (GeoTIFF with the input's CRS): the highest point of each cell
/// (lidR's p2r). A raw cloud is normalised first (its ground class when it has one, else CSF);
/// pass --normalized when z is already height above ground.
#[derive(clap::Args, Debug)]
pub struct ChmArgs {
    /// Point cloud (LAS, LAZ, PLY, XYZ/CSV/TXT).
    pub input: PathBuf,
    #[arg(short, long)]
    pub output: PathBuf,
    /// Cell size (m).
    #[arg(long, default_value_t = 0.5)]
    pub res: f64,
    #[arg(long, default_value = "p2r", value_parser = ["p2r"])]
    pub method: String,
    /// z is already height above ground.
    #[arg(long)]
    pub normalized: bool,
    #[command(flatten)]
    pub csf: CsfArgs,
    #[command(flatten)]
    pub io: InputArgs,
}

pub fn run_chm(a: ChmArgs, ctx: &Ctx) -> anyhow::Result<()> {
    if !(a.res > 0.0 && a.res <= 1000.0) {
        bail!("--res: expected a cell size in metres (0 to 1000), got {}", a.res);
    }
    cambium::io::check_writable(&a.output)?;
    let bar = ctx.progress();
    let mut cloud = cambium::io::read(&a.input, &a.io.read_options()?, &bar)?;
    let h = heights(&mut cloud, a.normalized, &a.csf)?;
    let Some(r) = canopy::chm_p2r(&cloud.x, &cloud.y, &h, a.res) else {
        bail!(
            "{}: no points, or an extent too large for {} m cells",
            a.input.display(),
            a.res
        );
    };
    super::write_raster(r, &cloud.crs, &a.output, "CHM", ctx)
}

/// Find treetops as local maxima of the points (lidR's locate_trees(lmf())): a point is a top
/// when no point within the window around it is higher. Writes tree_id,x,y,height_m (x, y in the
/// input's CRS).
#[derive(clap::Args, Debug)]
pub struct TreetopsArgs {
    /// Point cloud (LAS, LAZ, PLY, XYZ/CSV/TXT).
    pub input: PathBuf,
    #[arg(short, long)]
    pub output: PathBuf,
    /// Window diameter (m), fixed...
    #[arg(long, default_value_t = 5.0, conflicts_with = "ws_fn")]
    pub ws: f64,
    /// ...or a function of the height: 'a + b*h'.
    #[arg(long)]
    pub ws_fn: Option<String>,
    /// Lowest height of a top (m).
    #[arg(long, default_value_t = 2.0)]
    pub hmin: f64,
    /// z is already height above ground.
    #[arg(long)]
    pub normalized: bool,
    #[command(flatten)]
    pub csf: CsfArgs,
    #[command(flatten)]
    pub io: InputArgs,
}

#[derive(serde::Serialize)]
struct TopRow {
    tree_id: usize,
    x: f64,
    y: f64,
    height_m: f64,
}

pub fn run_treetops(a: TreetopsArgs, ctx: &Ctx) -> anyhow::Result<()> {
    let w: Window = match &a.ws_fn {
        Some(f) => f.parse().map_err(|e: String| anyhow::anyhow!("--ws-fn: {e}"))?,
        None if a.ws > 0.0 => Window::Fixed(a.ws),
        None => bail!("--ws must be positive"),
    };
    cambium::io::check_writable(&a.output)?;
    let bar = ctx.progress();
    let mut cloud = cambium::io::read(&a.input, &a.io.read_options()?, &bar)?;
    let h = heights(&mut cloud, a.normalized, &a.csf)?;
    let tops = canopy::treetops::local_maxima_points(&cloud.x, &cloud.y, &h, &w, a.hmin);
    let rows: Vec<TopRow> = tops
        .iter()
        .enumerate()
        .map(|(k, t)| TopRow {
            tree_id: k + 1,
            x: t.x,
            y: t.y,
            height_m: t.h,
        })
        .collect();
    cambium::io::table::write_csv(&a.output, &["tree_id", "x", "y", "height_m"], &rows)?;
    ctx.say(format!(
        "{} treetops written to {}",
        rows.len(),
        a.output.display()
    ));
    Ok(())
}
