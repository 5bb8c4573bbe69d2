//! `cambium convert`: any supported format to any other, with crops, class filter, voxel
//! subsampling, and several inputs merged.

use super::{Ctx, InputArgs};
use anyhow::{bail, Context};
use cambium::filter::{self, CropBox, CropCircle};
use std::path::PathBuf;

/// Convert point files between LAS, LAZ, PLY and text (XYZ/CSV/TXT), or from E57 and PCD; several inputs are merged
/// into one output (e.g. tiles split across flight lines). Inputs with different CRSs are
/// refused. The output format comes from the output's extension.
///
/// Filters run in this order: --classes, --crop-box, --crop-circle, --voxel.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input files, then the output file (.las .laz .ply .xyz .txt .csv).
    #[arg(required = true, num_args = 2..)]
    pub files: Vec<PathBuf>,
    /// Keep points in a box: xmin,ymin,xmax,ymax or xmin,ymin,zmin,xmax,ymax,zmax.
    #[arg(long, allow_hyphen_values = true)]
    pub crop_box: Option<String>,
    /// Keep points within a horizontal circle: x,y,radius.
    #[arg(long, allow_hyphen_values = true)]
    pub crop_circle: Option<String>,
    /// Keep one point per voxel of this edge (m): the one nearest the voxel's centroid.
    #[arg(long)]
    pub voxel: Option<f64>,
    /// Keep only these classification codes, e.g. `2,5`.
    #[arg(long, value_delimiter = ',')]
    pub classes: Option<Vec<u8>>,
    /// Write PLY as ascii (binary little endian by default).
    #[arg(long)]
    pub ply_ascii: bool,
    #[command(flatten)]
    pub input: InputArgs,
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let (out, inputs) = a.files.split_last().expect("clap requires two files");
    let crop_box = a
        .crop_box
        .as_deref()
        .map(CropBox::parse)
        .transpose()
        .map_err(|e| anyhow::anyhow!("--crop-box: {e}"))?;
    let crop_circle = a
        .crop_circle
        .as_deref()
        .map(CropCircle::parse)
        .transpose()
        .map_err(|e| anyhow::anyhow!("--crop-circle: {e}"))?;
    if let Some(v) = a.voxel {
        if !(v > 0.0 && v.is_finite()) {
            bail!("--voxel: the voxel size must be a positive number of metres, got {v}");
        }
    }
    if cambium::io::Format::from_extension(out).is_none() {
        bail!(
            "{}: unknown output extension: use .las, .laz, .ply, .xyz, .txt or .csv",
            out.display()
        );
    }
    if inputs.iter().any(|i| i == out) {
        bail!("{}: the output is also an input", out.display());
    }
    cambium::io::check_writable(out)?;
    let opts = a.input.read_options()?;
    let bar = ctx.progress();
    let mut merged: Option<cambium::PointCloud> = None;
    for path in inputs {
        let mut c = cambium::io::read(path, &opts, &bar)?;
        if let Some(cl) = &a.classes {
            c = filter::keep_classes(&c, cl);
        }
        if let Some(b) = &crop_box {
            c = filter::crop_box(&c, b);
        }
        if let Some(r) = &crop_circle {
            c = filter::crop_circle(&c, r);
        }
        match merged.as_mut() {
            None => merged = Some(c),
            Some(m) => {
                match (&m.crs, &c.crs) {
                    (Some(a), Some(b)) if !a.same_as(b) => bail!(
                        "{}: its CRS ({}) differs from the first input's ({}); reproject before merging",
                        path.display(),
                        b.describe(),
                        a.describe()
                    ),
                    (Some(_), None) | (None, Some(_)) => {
                        tracing::warn!(
                            "{}: one input has a CRS and another none; keeping the first CRS found",
                            path.display()
                        )
                    }
                    _ => {}
                }
                if m.crs.is_none() {
                    m.crs = c.crs.clone();
                }
                m.append(&c);
            }
        }
    }
    let mut cloud = merged.context("no input")?;
    if let Some(v) = a.voxel {
        cloud = filter::voxel_subsample(&cloud, v);
    }
    cambium::io::write(
        &cloud,
        out,
        &cambium::io::WriteOptions {
            ply_ascii: a.ply_ascii,
        },
        &bar,
    )?;
    ctx.say(format!("wrote {} points to {}", cloud.len(), out.display()));
    Ok(())
}
