//! What is in a point file, like `lasinfo` / `pdal info`: format, version, point format, count,
//! bounds, scales and offsets, CRS, classification counts and point density.
//!
//! For LAS/LAZ the header answers most of it without reading a point; the classification counts,
//! the return counts and the covered area take one streaming pass over the points, in constant
//! memory (skipped with `header_only`).

use crate::cloud::{Bounds, PointCloud};
use crate::index::FxHashMap;
use crate::io::{self, las, Error, Format, Progress, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Debug, Serialize)]
pub struct BoundsInfo {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl From<Bounds> for BoundsInfo {
    fn from(b: Bounds) -> BoundsInfo {
        BoundsInfo {
            min: b.min,
            max: b.max,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct CrsInfo {
    pub name: String,
    pub epsg: Option<u32>,
    pub vertical_epsg: Option<u32>,
    pub wkt: Option<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ExtraInfo {
    pub name: String,
    #[serde(rename = "type")]
    pub ty: crate::cloud::ScalarType,
    pub scale: Option<f64>,
    pub offset: Option<f64>,
}

/// A file's summary. Keys are snake_case in JSON.
#[derive(Clone, Debug, Serialize)]
pub struct FileInfo {
    pub path: String,
    pub format: Format,
    pub file_size_bytes: u64,
    pub version: Option<String>,
    pub point_format: Option<u8>,
    pub point_record_length: Option<u16>,
    pub compressed: bool,
    pub point_count: u64,
    pub points_by_return: Option<Vec<u64>>,
    pub bounds: Option<BoundsInfo>,
    pub scale: Option<[f64; 3]>,
    pub offset: Option<[f64; 3]>,
    pub crs: Option<CrsInfo>,
    pub system_identifier: Option<String>,
    pub generating_software: Option<String>,
    pub creation_date: Option<String>,
    pub vlr_count: Option<usize>,
    pub attributes: Vec<String>,
    pub extra_dimensions: Vec<ExtraInfo>,
    /// Points per class code (keys are the codes as text); absent with `header_only`.
    pub classification_counts: Option<BTreeMap<u8, u64>>,
    /// Points per unit area of the bounding box (points/m² in metric CRSs).
    pub density_per_m2: Option<f64>,
    /// Points per unit area of the 1 × 1 cells that hold at least one point.
    pub density_covered_per_m2: Option<f64>,
    pub covered_area_m2: Option<f64>,
    /// Where each scan was taken from (E57 scan poses), in the file's frame.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub scan_origins: Vec<[f64; 3]>,
    /// Set when the points read disagree with the header (a warning, not an error).
    pub warnings: Vec<String>,
}

/// Attribute names present in a cloud, in a stable order.
pub fn attribute_names(c: &PointCloud) -> Vec<String> {
    let mut a: Vec<String> = vec!["x".into(), "y".into(), "z".into()];
    let mut add = |present: bool, n: &str| {
        if present {
            a.push(n.into());
        }
    };
    add(c.intensity.is_some(), "intensity");
    add(c.return_number.is_some(), "return_number");
    add(c.number_of_returns.is_some(), "number_of_returns");
    add(c.classification.is_some(), "classification");
    add(c.flags.is_some(), "flags");
    add(c.scan_angle.is_some(), "scan_angle");
    add(c.user_data.is_some(), "user_data");
    add(c.point_source_id.is_some(), "point_source_id");
    add(c.gps_time.is_some(), "gps_time");
    add(c.rgb.is_some(), "rgb");
    add(c.nir.is_some(), "nir");
    add(c.waveform.is_some(), "waveform");
    for e in &c.extra {
        a.push(e.name.clone());
    }
    a
}

/// Statistics gathered over the points in one pass.
#[derive(Default)]
struct Pass {
    classes: BTreeMap<u8, u64>,
    returns: Vec<u64>,
    cells: FxHashMap<(i64, i64), ()>,
    bounds: Option<Bounds>,
    count: u64,
}

impl Pass {
    fn add(&mut self, c: &PointCloud) {
        self.count += c.len() as u64;
        if let Some(cl) = &c.classification {
            for &v in cl {
                *self.classes.entry(v).or_default() += 1;
            }
        }
        if let Some(r) = &c.return_number {
            for &v in r {
                let v = v as usize;
                if v >= 1 {
                    if self.returns.len() < v {
                        self.returns.resize(v, 0);
                    }
                    self.returns[v - 1] += 1;
                }
            }
        }
        for i in 0..c.len() {
            self.cells
                .insert((c.x[i].floor() as i64, c.y[i].floor() as i64), ());
        }
        let b = c.bounds();
        self.bounds = Some(match self.bounds {
            Some(a) => a.union(&b),
            None => b,
        });
    }
}

/// Summarises a point file.
pub fn info(
    path: &Path,
    header_only: bool,
    opts: &io::ReadOptions,
    progress: &dyn Progress,
) -> Result<FileInfo> {
    let format = io::detect(path)?;
    let file_size_bytes = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    let mut out = FileInfo {
        path: path.display().to_string(),
        format,
        file_size_bytes,
        version: None,
        point_format: None,
        point_record_length: None,
        compressed: format == Format::Laz,
        point_count: 0,
        points_by_return: None,
        bounds: None,
        scale: None,
        offset: None,
        crs: None,
        system_identifier: None,
        generating_software: None,
        creation_date: None,
        vlr_count: None,
        attributes: Vec::new(),
        extra_dimensions: Vec::new(),
        classification_counts: None,
        density_per_m2: None,
        density_covered_per_m2: None,
        covered_area_m2: None,
        scan_origins: Vec::new(),
        warnings: Vec::new(),
    };
    let mut pass = Pass::default();
    let crs;
    match format {
        Format::Las | Format::Laz => {
            let mut chunks = las::LasChunks::open(path)?;
            let h = chunks.header().clone();
            out.version = Some(format!("{}.{}", h.version.0, h.version.1));
            out.point_format = Some(h.point_format);
            out.point_record_length = Some(h.record_len);
            out.point_count = h.point_count;
            out.points_by_return = Some(h.points_by_return.clone());
            out.bounds = (h.point_count > 0).then(|| h.bounds.into());
            out.scale = Some(h.scale);
            out.offset = Some(h.offset);
            out.system_identifier = Some(h.system_identifier.clone());
            out.generating_software = Some(h.generating_software.clone());
            out.creation_date = h.creation_date.clone();
            out.vlr_count = Some(h.vlr_count);
            out.scan_origins = h.scan_origins.clone();
            crs = h.crs.clone();
            if !header_only {
                progress.start(h.point_count, "scanning");
                while let Some(c) = chunks.next_chunk()? {
                    if out.attributes.is_empty() {
                        out.attributes = attribute_names(&c);
                        out.extra_dimensions = extra_info(&c);
                    }
                    progress.inc(c.len() as u64);
                    pass.add(&c);
                }
                progress.finish();
                if let Some(b) = pass.bounds.filter(|b| !b.is_empty()) {
                    let tol = h.scale.iter().fold(0.0f64, |m, &s| m.max(s));
                    let off = (0..3).any(|k| {
                        (b.min[k] - h.bounds.min[k]).abs() > tol || (b.max[k] - h.bounds.max[k]).abs() > tol
                    });
                    if off {
                        out.warnings.push(format!(
                            "the header's bounds {:?}..{:?} differ from the points' {:?}..{:?}",
                            h.bounds.min, h.bounds.max, b.min, b.max
                        ));
                    }
                }
                let by_ret: u64 = h.points_by_return.iter().sum();
                if by_ret != 0 && pass.returns.iter().sum::<u64>() != by_ret {
                    out.warnings
                        .push("the header's points-by-return counts differ from the points".into());
                }
            } else {
                let empty = chunks_header_cloud(&h);
                out.attributes = attribute_names(&empty);
            }
        }
        Format::Ply | Format::Text | Format::E57 | Format::Pcd => {
            let c = io::read(path, opts, progress)?;
            out.scan_origins = c.scan_origins.clone();
            out.point_count = c.len() as u64;
            out.bounds = (!c.is_empty()).then(|| c.bounds().into());
            out.attributes = attribute_names(&c);
            out.extra_dimensions = extra_info(&c);
            crs = c.crs.clone();
            if !header_only {
                pass.add(&c);
            }
        }
    }
    out.crs = crs.map(|c| CrsInfo {
        name: c.describe(),
        epsg: c.epsg,
        vertical_epsg: c.vertical_epsg,
        wkt: c.wkt.clone(),
    });
    if let Some(b) = &out.bounds {
        let area = (b.max[0] - b.min[0]) * (b.max[1] - b.min[1]);
        if area > 0.0 {
            out.density_per_m2 = Some(out.point_count as f64 / area);
        }
    }
    if !header_only {
        if !pass.classes.is_empty() || out.attributes.iter().any(|a| a == "classification") {
            out.classification_counts = Some(pass.classes.clone());
        }
        if !pass.cells.is_empty() {
            let a = pass.cells.len() as f64;
            out.covered_area_m2 = Some(a);
            out.density_covered_per_m2 = Some(pass.count as f64 / a);
        }
    }
    Ok(out)
}

fn extra_info(c: &PointCloud) -> Vec<ExtraInfo> {
    c.extra
        .iter()
        .map(|e| ExtraInfo {
            name: e.name.clone(),
            ty: e.ty,
            scale: e.scale,
            offset: e.offset,
        })
        .collect()
}

/// Attribute names of a LAS point format without reading a point.
fn chunks_header_cloud(h: &las::LasHeader) -> PointCloud {
    let f = h.point_format;
    let mut c = PointCloud {
        intensity: Some(vec![]),
        return_number: Some(vec![]),
        number_of_returns: Some(vec![]),
        classification: Some(vec![]),
        flags: Some(vec![]),
        scan_angle: Some(vec![]),
        user_data: Some(vec![]),
        point_source_id: Some(vec![]),
        ..PointCloud::default()
    };
    if !matches!(f, 0 | 2) {
        c.gps_time = Some(vec![]);
    }
    if matches!(f, 2 | 3 | 5 | 7 | 8 | 10) {
        c.rgb = Some(vec![]);
    }
    if matches!(f, 8 | 10) {
        c.nir = Some(vec![]);
    }
    if matches!(f, 4 | 5 | 9 | 10) {
        c.waveform = Some(vec![]);
    }
    for d in &h.extra_bytes {
        c.extra.push(crate::cloud::ExtraColumn::new(
            d.name.clone(),
            d.ty.unwrap_or(crate::cloud::ScalarType::U8),
            vec![],
        ));
    }
    c
}
