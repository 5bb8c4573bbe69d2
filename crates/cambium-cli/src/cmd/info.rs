//! `cambium info`: what a point file holds.

use super::{Ctx, InputArgs};
use std::path::PathBuf;

/// Describe a point file: format, version, point format, count, bounds, scales/offsets, CRS,
/// classification counts, point density (like lasinfo / pdal info).
///
/// For LAS/LAZ the header gives most fields; classification counts and the covered-area density
/// take one streaming pass over the points (skip it with --header-only).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// LAS, LAZ, PLY or text point file.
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
