//! `cambium info`: what a point file (or a GeoTIFF raster) holds.

use super::{Ctx, InputArgs};
use std::path::PathBuf;

/// Describe a point file: format, version, point format, count, bounds, scales/offsets, CRS,
/// classification counts, point density (like lasinfo / pdal info); or a raster, GeoTIFF or
/// ESRI ASCII grid (like gdalinfo).
///
/// For LAS/LAZ the header gives most fields; classification counts and the covered-area density
/// take one streaming pass over the points (skip it with --header-only). A GeoTIFF or ESRI ASCII
/// grid (a DTM or CHM) is described as a raster: cells, cell size, extent, CRS, and its values' range.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// LAS, LAZ, PLY or text point file, or a raster (GeoTIFF, ESRI ASCII grid).
    pub file: PathBuf,
    /// Print one JSON object (snake_case keys) on stdout.
    #[arg(long)]
    pub json: bool,
    /// Read only the header (LAS/LAZ): no classification counts, no covered area.
    #[arg(long)]
    pub header_only: bool,
    #[command(flatten)]
    pub input: InputArgs,
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    if cambium::io::is_raster(&a.file) {
        return raster_info(&a);
    }
    let bar = ctx.progress();
    let info = cambium::info::info(&a.file, a.header_only, &a.input.read_options()?, &bar)?;
    for w in &info.warnings {
        tracing::warn!("{}: {w}", a.file.display());
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
        return Ok(());
    }
    let mut s = String::new();
    let mut line = |k: &str, v: String| s.push_str(&format!("{k:<22}{v}\n"));
    line("file", info.path.clone());
    line(
        "format",
        format!(
            "{}{}",
            info.format.name(),
            info.version.as_ref().map(|v| format!(" {v}")).unwrap_or_default()
        ),
    );
    line("size", format!("{} bytes", info.file_size_bytes));
    if let Some(pf) = info.point_format {
        line(
            "point format",
            format!("{pf} ({} bytes a record)", info.point_record_length.unwrap_or(0)),
        );
    }
    line("points", info.point_count.to_string());
    if let Some(r) = &info.points_by_return {
        let r: Vec<String> = r.iter().take_while(|_| true).map(|v| v.to_string()).collect();
        line("points by return", r.join(" "));
    }
    if let Some(b) = &info.bounds {
        line(
            "min x y z",
            format!("{:.3} {:.3} {:.3}", b.min[0], b.min[1], b.min[2]),
        );
        line(
            "max x y z",
            format!("{:.3} {:.3} {:.3}", b.max[0], b.max[1], b.max[2]),
        );
    }
    if let (Some(sc), Some(of)) = (info.scale, info.offset) {
        line("scale x y z", format!("{} {} {}", sc[0], sc[1], sc[2]));
        line("offset x y z", format!("{} {} {}", of[0], of[1], of[2]));
    }
    line(
        "crs",
        info.crs
            .as_ref()
            .map(|c| c.name.clone())
            .unwrap_or_else(|| "none".into()),
    );
    if let Some(sw) = &info.generating_software {
        line(
            "software",
            format!("{sw} / {}", info.system_identifier.clone().unwrap_or_default()),
        );
    }
    line("attributes", info.attributes.join(" "));
    if !info.scan_origins.is_empty() {
        let v: Vec<String> = info
            .scan_origins
            .iter()
            .map(|o| format!("({:.3}, {:.3}, {:.3})", o[0], o[1], o[2]))
            .collect();
        line("scans (origins)", format!("{}: {}", v.len(), v.join(" ")));
    }
    if let Some(cc) = &info.classification_counts {
        let v: Vec<String> = cc.iter().map(|(k, n)| format!("{k}:{n}")).collect();
        line("classes", v.join(" "));
    }
    if let Some(d) = info.density_per_m2 {
        line("density (bbox)", format!("{d:.2} points/m²"));
    }
    if let (Some(d), Some(a)) = (info.density_covered_per_m2, info.covered_area_m2) {
        line(
            "density (covered)",
            format!("{d:.2} points/m² over {a:.0} m² of 1 m cells"),
        );
    }
    print!("{s}");
    let _ = ctx;
    Ok(())
}

fn raster_info(a: &Args) -> anyhow::Result<()> {
    let r = cambium::io::read_raster(&a.file)?;
    let format = if cambium::io::geotiff::is_tiff(&a.file) {
        "GeoTIFF"
    } else {
        "ESRI ASCII grid"
    };
    let values: Vec<f32> = (0..r.ny)
        .flat_map(|row| (0..r.nx).map(move |col| (col, row)))
        .filter_map(|(c, w)| r.get(c, w))
        .collect();
    let (lo, hi) = values
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let mean = values.iter().map(|&v| v as f64).sum::<f64>() / values.len().max(1) as f64;
    let extent = r.extent();
    let crs = r.crs.as_ref().and_then(|c| c.epsg).map(|e| format!("EPSG:{e}"));
    let some = |v: f32| (!values.is_empty()).then_some(v as f64);
    if a.json {
        let j = serde_json::json!({
            "path": a.file.display().to_string(),
            "format": format,
            "file_size_bytes": std::fs::metadata(&a.file)?.len(),
            "columns": r.nx,
            "rows": r.ny,
            "cell_size": r.res,
            "extent": extent,
            "crs": crs,
            "nodata": r.nodata,
            "cells_with_a_value": values.len(),
            "min": some(lo),
            "max": some(hi),
            "mean": (!values.is_empty()).then_some(mean),
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
        return Ok(());
    }
    let mut s = String::new();
    let mut line = |k: &str, v: String| s.push_str(&format!("{k:<22}{v}\n"));
    line("file", a.file.display().to_string());
    line("format", format!("{format} raster (one band)"));
    line("size", format!("{} bytes", std::fs::metadata(&a.file)?.len()));
    line("cells", format!("{} × {} of {} m", r.nx, r.ny, r.res));
    line(
        "extent",
        format!(
            "x {:.3} to {:.3}, y {:.3} to {:.3}",
            extent[0], extent[2], extent[1], extent[3]
        ),
    );
    line("crs", crs.unwrap_or_else(|| "none".into()));
    line(
        "values",
        if values.is_empty() {
            format!("none (every cell is nodata {})", r.nodata)
        } else {
            format!(
                "{} cells, {lo:.3} to {hi:.3}, mean {mean:.3} (nodata {}: {} cells)",
                values.len(),
                r.nodata,
                r.nx * r.ny - values.len()
            )
        },
    );
    print!("{s}");
    Ok(())
}
