//! The point cloud: a struct of columns.
//!
//! Coordinates are `f64` in the input's CRS (UTM northings need the precision). Every other
//! attribute is optional: a column is `Some` only when the source carried it, so a writer can
//! tell "absent" from "all zero" and keep a file's point format on a round trip.

use serde::Serialize;

/// Axis-aligned bounds of a set of points, in the cloud's CRS units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Bounds {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Bounds {
    /// The empty bounds: `min` is +inf and `max` is -inf, so that any point grows them.
    pub const EMPTY: Bounds = Bounds {
        min: [f64::INFINITY; 3],
        max: [f64::NEG_INFINITY; 3],
    };

    pub fn is_empty(&self) -> bool {
        self.min[0] > self.max[0]
    }

    pub fn grow(&mut self, p: [f64; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(p[k]);
            self.max[k] = self.max[k].max(p[k]);
        }
    }

    pub fn union(&self, other: &Bounds) -> Bounds {
        let mut b = *self;
        for k in 0..3 {
            b.min[k] = b.min[k].min(other.min[k]);
            b.max[k] = b.max[k].max(other.max[k]);
        }
        b
    }

    /// Horizontal area of the bounding box in square CRS units (0 when empty).
    pub fn area_xy(&self) -> f64 {
        if self.is_empty() {
            0.0
        } else {
            (self.max[0] - self.min[0]) * (self.max[1] - self.min[1])
        }
    }

    pub fn center(&self) -> [f64; 3] {
        [
            0.5 * (self.min[0] + self.max[0]),
            0.5 * (self.min[1] + self.max[1]),
            0.5 * (self.min[2] + self.max[2]),
        ]
    }
}

/// The coordinate reference system as the source file carried it.
///
/// LAS stores a CRS as VLRs (OGC WKT, or GeoTIFF keys); we keep those records verbatim so that a
/// LAS→LAS round trip is lossless, and decode what we can (EPSG code, WKT text) for reporting,
/// comparison and GeoTIFF output.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Crs {
    /// EPSG code of the horizontal (projected or geographic) CRS, when known.
    pub epsg: Option<u32>,
    /// EPSG code of the vertical CRS, when known.
    pub vertical_epsg: Option<u32>,
    /// OGC WKT text, when the source gave one.
    pub wkt: Option<String>,
    /// The source's CRS records, verbatim (LAS VLRs), for lossless LAS output.
    #[serde(skip)]
    pub las_vlrs: Vec<RawVlr>,
}

impl Crs {
    pub fn from_epsg(epsg: u32) -> Crs {
        Crs {
            epsg: Some(epsg),
            ..Crs::default()
        }
    }

    /// Whether two CRSs describe the same system, as far as can be told from what they carry.
    pub fn same_as(&self, other: &Crs) -> bool {
        if let (Some(a), Some(b)) = (self.epsg, other.epsg) {
            return a == b && self.vertical_epsg == other.vertical_epsg;
        }
        if let (Some(a), Some(b)) = (&self.wkt, &other.wkt) {
            return normalise_wkt(a) == normalise_wkt(b);
        }
        self.las_vlrs == other.las_vlrs && self.epsg == other.epsg && self.wkt == other.wkt
    }

    /// A short human description: `EPSG:2154`, the WKT's name, or `unknown`.
    pub fn describe(&self) -> String {
        if let Some(e) = self.epsg {
            return format!("EPSG:{e}");
        }
        if let Some(w) = &self.wkt {
            if let Some(name) = w.split('"').nth(1) {
                return name.to_string();
            }
        }
        "unknown".into()
    }
}

impl Crs {
    /// The name of a length unit in feet that the CRS declares — the WKT's `UNIT` /
    /// `LENGTHUNIT`, or the GeoTIFF keys' projected or vertical linear units (EPSG 9002 foot,
    /// 9003 US survey foot, 9005 Clarke's foot) — or `None` (metres, or
    /// nothing said). Every size cambium takes or reports is in metres.
    pub fn length_unit_in_feet(&self) -> Option<String> {
        if let Some(w) = &self.wkt {
            let lower = w.to_ascii_lowercase();
            for key in ["lengthunit[\"", "unit[\""] {
                for (at, _) in lower.match_indices(key) {
                    let name = &w[at + key.len()..];
                    let name = &name[..name.find('"').unwrap_or(name.len())];
                    let n = name.to_ascii_lowercase();
                    if n.contains("foot") || n.contains("feet") || n == "ftus" || n == "ft" {
                        return Some(name.to_string());
                    }
                }
            }
        }
        for v in self.las_vlrs.iter().filter(|v| v.record_id == 34735) {
            let u16_at = |k: usize| {
                v.data
                    .get(2 * k..2 * k + 2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
            };
            let n_keys = u16_at(3).unwrap_or(0) as usize;
            for k in 0..n_keys {
                let e = 4 + 4 * k;
                let (Some(id), Some(loc), Some(value)) = (u16_at(e), u16_at(e + 1), u16_at(e + 3)) else {
                    break;
                };
                // ProjLinearUnitsGeoKey, VerticalUnitsGeoKey; a location of 0 holds the value.
                if (id == 3076 || id == 4099) && loc == 0 {
                    let name = match value {
                        9002 => "foot",
                        9003 => "US survey foot",
                        9005 => "Clarke's foot",
                        _ => continue,
                    };
                    return Some(name.to_string());
                }
            }
        }
        None
    }
}

fn normalise_wkt(s: &str) -> String {
    s.chars().filter(|c| !c.is_whitespace()).collect()
}

/// A variable length record, kept verbatim.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawVlr {
    pub user_id: String,
    pub record_id: u16,
    pub description: String,
    pub data: Vec<u8>,
}

/// Storage type of an extra column, as the LAS extra-bytes VLR numbers them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ScalarType {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
}

impl ScalarType {
    pub fn size(self) -> usize {
        match self {
            ScalarType::U8 | ScalarType::I8 => 1,
            ScalarType::U16 | ScalarType::I16 => 2,
            ScalarType::U32 | ScalarType::I32 | ScalarType::F32 => 4,
            ScalarType::U64 | ScalarType::I64 | ScalarType::F64 => 8,
        }
    }

    /// The LAS 1.4 extra-bytes `data_type` code (1..=10).
    pub fn las_code(self) -> u8 {
        match self {
            ScalarType::U8 => 1,
            ScalarType::I8 => 2,
            ScalarType::U16 => 3,
            ScalarType::I16 => 4,
            ScalarType::U32 => 5,
            ScalarType::I32 => 6,
            ScalarType::U64 => 7,
            ScalarType::I64 => 8,
            ScalarType::F32 => 9,
            ScalarType::F64 => 10,
        }
    }

    pub fn from_las_code(code: u8) -> Option<ScalarType> {
        Some(match code {
            1 => ScalarType::U8,
            2 => ScalarType::I8,
            3 => ScalarType::U16,
            4 => ScalarType::I16,
            5 => ScalarType::U32,
            6 => ScalarType::I32,
            7 => ScalarType::U64,
            8 => ScalarType::I64,
            9 => ScalarType::F32,
            10 => ScalarType::F64,
            _ => return None,
        })
    }

    pub fn is_float(self) -> bool {
        matches!(self, ScalarType::F32 | ScalarType::F64)
    }

    /// Decodes one little-endian value.
    pub fn read_le(self, b: &[u8]) -> f64 {
        match self {
            ScalarType::U8 => b[0] as f64,
            ScalarType::I8 => b[0] as i8 as f64,
            ScalarType::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            ScalarType::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            ScalarType::U32 => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            ScalarType::I32 => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            ScalarType::U64 => u64::from_le_bytes(b[..8].try_into().unwrap()) as f64,
            ScalarType::I64 => i64::from_le_bytes(b[..8].try_into().unwrap()) as f64,
            ScalarType::F32 => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            ScalarType::F64 => f64::from_le_bytes(b[..8].try_into().unwrap()),
        }
    }

    /// Encodes one value little-endian, rounding and saturating for integer types.
    pub fn write_le(self, v: f64, out: &mut Vec<u8>) {
        match self {
            ScalarType::U8 => out.push(v.round() as u8),
            ScalarType::I8 => out.push(v.round() as i8 as u8),
            ScalarType::U16 => out.extend_from_slice(&(v.round() as u16).to_le_bytes()),
            ScalarType::I16 => out.extend_from_slice(&(v.round() as i16).to_le_bytes()),
            ScalarType::U32 => out.extend_from_slice(&(v.round() as u32).to_le_bytes()),
            ScalarType::I32 => out.extend_from_slice(&(v.round() as i32).to_le_bytes()),
            ScalarType::U64 => out.extend_from_slice(&(v.round() as u64).to_le_bytes()),
            ScalarType::I64 => out.extend_from_slice(&(v.round() as i64).to_le_bytes()),
            ScalarType::F32 => out.extend_from_slice(&(v as f32).to_le_bytes()),
            ScalarType::F64 => out.extend_from_slice(&v.to_le_bytes()),
        }
    }
}

/// A named per-point attribute beyond the standard ones (LAS extra bytes, PLY properties,
/// extra text columns, and cambium's own outputs such as `tree_id` or `density`).
///
/// Values are held as `f64` (exact for every storage type but 64-bit integers beyond 2^53);
/// `scale`/`offset` follow the LAS extra-bytes convention: stored = (value - offset) / scale.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtraColumn {
    pub name: String,
    pub ty: ScalarType,
    pub scale: Option<f64>,
    pub offset: Option<f64>,
    pub description: String,
    pub values: Vec<f64>,
}

impl ExtraColumn {
    pub fn new(name: impl Into<String>, ty: ScalarType, values: Vec<f64>) -> ExtraColumn {
        ExtraColumn {
            name: name.into(),
            ty,
            scale: None,
            offset: None,
            description: String::new(),
            values,
        }
    }
}

/// How the points were stored in a LAS/LAZ source, so that LAS output can keep it.
#[derive(Clone, Debug, PartialEq)]
pub struct LasLayout {
    pub version: (u8, u8),
    pub point_format: u8,
    pub scale: [f64; 3],
    pub offset: [f64; 3],
    /// Non-CRS, non-extra-bytes VLRs of the source (kept verbatim on LAS output).
    pub other_vlrs: Vec<RawVlr>,
    pub system_identifier: String,
    pub file_source_id: u16,
    pub gps_time_standard: bool,
}

/// Classification codes of ASPRS LAS 1.4 (R15), table 17, used throughout cambium.
pub mod class {
    pub const CREATED: u8 = 0;
    pub const UNCLASSIFIED: u8 = 1;
    pub const GROUND: u8 = 2;
    pub const LOW_VEGETATION: u8 = 3;
    pub const MEDIUM_VEGETATION: u8 = 4;
    pub const HIGH_VEGETATION: u8 = 5;
    pub const BUILDING: u8 = 6;
    pub const LOW_NOISE: u8 = 7;
    pub const WATER: u8 = 9;
    pub const WIRE_GUARD: u8 = 13;
    pub const HIGH_NOISE: u8 = 18;
}

/// Points as columns. All columns have `len()` entries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
    pub intensity: Option<Vec<u16>>,
    pub return_number: Option<Vec<u8>>,
    pub number_of_returns: Option<Vec<u8>>,
    pub classification: Option<Vec<u8>>,
    /// LAS bit flags of a point, packed: bit 0 synthetic, 1 key-point, 2 withheld, 3 overlap,
    /// 4 scan direction, 5 edge of flight line, bits 6–7 scanner channel.
    pub flags: Option<Vec<u8>>,
    /// Scan angle in degrees (LAS ≤ 1.3 stores whole degrees, 1.4 steps of 0.006°).
    pub scan_angle: Option<Vec<f32>>,
    pub user_data: Option<Vec<u8>>,
    pub point_source_id: Option<Vec<u16>>,
    pub gps_time: Option<Vec<f64>>,
    pub rgb: Option<Vec<[u16; 3]>>,
    pub nir: Option<Vec<u16>>,
    /// LAS waveform packet descriptors (29 bytes a point), kept opaque for round trips.
    pub waveform: Option<Vec<[u8; 29]>>,
    pub extra: Vec<ExtraColumn>,
    pub crs: Option<Crs>,
    /// Present when the cloud came from LAS/LAZ.
    pub las: Option<LasLayout>,
    /// Where each scan of the cloud was taken from, in the cloud's frame, when the file says
    /// (E57 scan poses); the points' `point_source_id` is then their scan's number, from 1.
    pub scan_origins: Vec<[f64; 3]>,
}

impl PointCloud {
    pub fn new() -> PointCloud {
        PointCloud::default()
    }

    /// A cloud of bare coordinates.
    pub fn from_xyz(points: &[[f64; 3]]) -> PointCloud {
        PointCloud {
            x: points.iter().map(|p| p[0]).collect(),
            y: points.iter().map(|p| p[1]).collect(),
            z: points.iter().map(|p| p[2]).collect(),
            ..PointCloud::default()
        }
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    pub fn point(&self, i: usize) -> [f64; 3] {
        [self.x[i], self.y[i], self.z[i]]
    }

    pub fn points(&self) -> impl ExactSizeIterator<Item = [f64; 3]> + '_ {
        (0..self.len()).map(move |i| self.point(i))
    }

    pub fn bounds(&self) -> Bounds {
        let mut b = Bounds::EMPTY;
        for i in 0..self.len() {
            b.grow(self.point(i));
        }
        b
    }

    pub fn extra(&self, name: &str) -> Option<&ExtraColumn> {
        self.extra.iter().find(|c| c.name == name)
    }

    /// Adds or replaces an extra column. Panics if its length differs from the cloud's: that is a
    /// programming error, not bad input.
    pub fn set_extra(&mut self, col: ExtraColumn) {
        assert_eq!(col.values.len(), self.len(), "extra column length");
        match self.extra.iter_mut().find(|c| c.name == col.name) {
            Some(c) => *c = col,
            None => self.extra.push(col),
        }
    }

    /// Sets every point's class, adding the column if absent.
    pub fn classification_mut(&mut self) -> &mut Vec<u8> {
        let n = self.len();
        self.classification
            .get_or_insert_with(|| vec![class::UNCLASSIFIED; n])
    }

    /// A cloud with the points whose mask entry is true, all columns kept.
    pub fn filter(&self, keep: &[bool]) -> PointCloud {
        assert_eq!(keep.len(), self.len());
        let idx: Vec<usize> = (0..self.len()).filter(|&i| keep[i]).collect();
        self.select(&idx)
    }

    /// A cloud with the points at `idx` (in that order), all columns kept.
    pub fn select(&self, idx: &[usize]) -> PointCloud {
        fn pick<T: Copy>(v: &[T], idx: &[usize]) -> Vec<T> {
            idx.iter().map(|&i| v[i]).collect()
        }
        fn pick_opt<T: Copy>(v: &Option<Vec<T>>, idx: &[usize]) -> Option<Vec<T>> {
            v.as_ref().map(|v| pick(v, idx))
        }
        PointCloud {
            x: pick(&self.x, idx),
            y: pick(&self.y, idx),
            z: pick(&self.z, idx),
            intensity: pick_opt(&self.intensity, idx),
            return_number: pick_opt(&self.return_number, idx),
            number_of_returns: pick_opt(&self.number_of_returns, idx),
            classification: pick_opt(&self.classification, idx),
            flags: pick_opt(&self.flags, idx),
            scan_angle: pick_opt(&self.scan_angle, idx),
            user_data: pick_opt(&self.user_data, idx),
            point_source_id: pick_opt(&self.point_source_id, idx),
            gps_time: pick_opt(&self.gps_time, idx),
            rgb: pick_opt(&self.rgb, idx),
            nir: pick_opt(&self.nir, idx),
            waveform: pick_opt(&self.waveform, idx),
            scan_origins: self.scan_origins.clone(),
            extra: self
                .extra
                .iter()
                .map(|c| ExtraColumn {
                    values: pick(&c.values, idx),
                    ..c.clone()
                })
                .collect(),
            crs: self.crs.clone(),
            las: self.las.clone(),
        }
    }

    /// Makes room for `additional` more points in every column the cloud has, so that a reader
    /// appending chunk by chunk allocates each column once (growth by doubling could leave a
    /// column with nearly twice the room it needs).
    pub fn reserve(&mut self, additional: usize) {
        fn opt<T>(c: &mut Option<Vec<T>>, n: usize) {
            if let Some(v) = c {
                v.reserve_exact(n);
            }
        }
        self.x.reserve_exact(additional);
        self.y.reserve_exact(additional);
        self.z.reserve_exact(additional);
        opt(&mut self.intensity, additional);
        opt(&mut self.return_number, additional);
        opt(&mut self.number_of_returns, additional);
        opt(&mut self.classification, additional);
        opt(&mut self.flags, additional);
        opt(&mut self.scan_angle, additional);
        opt(&mut self.user_data, additional);
        opt(&mut self.point_source_id, additional);
        opt(&mut self.gps_time, additional);
        opt(&mut self.rgb, additional);
        opt(&mut self.nir, additional);
        opt(&mut self.waveform, additional);
        for c in &mut self.extra {
            c.values.reserve_exact(additional);
        }
    }

    /// Appends `other`'s points. Columns present in only one side are filled with zeros (extra
    /// columns: matched by name). The CRS and LAS layout of `self` are kept; scan origins are
    /// appended, `other`'s scan numbers renumbered after `self`'s.
    pub fn append(&mut self, other: &PointCloud) {
        let n0 = self.len();
        let n1 = other.len();
        fn merge<T: Copy + Default>(a: &mut Option<Vec<T>>, b: &Option<Vec<T>>, n0: usize, n1: usize) {
            match (a.as_mut(), b) {
                (Some(a), Some(b)) => a.extend_from_slice(b),
                (Some(a), None) => a.resize(n0 + n1, T::default()),
                (None, Some(b)) => {
                    let mut v = vec![T::default(); n0];
                    v.extend_from_slice(b);
                    *a = Some(v);
                }
                (None, None) => {}
            }
        }
        self.x.extend_from_slice(&other.x);
        self.y.extend_from_slice(&other.y);
        self.z.extend_from_slice(&other.z);
        merge(&mut self.intensity, &other.intensity, n0, n1);
        merge(&mut self.return_number, &other.return_number, n0, n1);
        merge(&mut self.number_of_returns, &other.number_of_returns, n0, n1);
        merge(&mut self.classification, &other.classification, n0, n1);
        merge(&mut self.flags, &other.flags, n0, n1);
        merge(&mut self.scan_angle, &other.scan_angle, n0, n1);
        merge(&mut self.user_data, &other.user_data, n0, n1);
        merge(&mut self.point_source_id, &other.point_source_id, n0, n1);
        merge(&mut self.gps_time, &other.gps_time, n0, n1);
        merge(&mut self.rgb, &other.rgb, n0, n1);
        merge(&mut self.nir, &other.nir, n0, n1);
        merge(&mut self.waveform, &other.waveform, n0, n1);
        // The appended scans keep their origins; their points' scan numbers follow self's.
        if let Some(ids) = &mut self.point_source_id {
            if !other.scan_origins.is_empty() {
                let shift = self.scan_origins.len() as u16;
                ids[n0..].iter_mut().for_each(|i| *i = i.saturating_add(shift));
            }
        }
        self.scan_origins.extend_from_slice(&other.scan_origins);
        for c in &mut self.extra {
            match other.extra(&c.name) {
                Some(o) => c.values.extend_from_slice(&o.values),
                None => c.values.resize(n0 + n1, 0.0),
            }
        }
        for o in &other.extra {
            if self.extra(&o.name).is_none() {
                let mut values = vec![0.0; n0];
                values.extend_from_slice(&o.values);
                self.extra.push(ExtraColumn { values, ..o.clone() });
            }
        }
    }

    /// Checks that every column has `len()` entries (a guard for code that builds clouds by hand).
    pub fn check_lengths(&self) -> Result<(), String> {
        let n = self.len();
        let mut bad = Vec::new();
        let mut check = |name: &str, len: Option<usize>| {
            if let Some(l) = len {
                if l != n {
                    bad.push(format!("{name} has {l}"));
                }
            }
        };
        check("y", Some(self.y.len()));
        check("z", Some(self.z.len()));
        check("intensity", self.intensity.as_ref().map(Vec::len));
        check("return_number", self.return_number.as_ref().map(Vec::len));
        check("number_of_returns", self.number_of_returns.as_ref().map(Vec::len));
        check("classification", self.classification.as_ref().map(Vec::len));
        check("flags", self.flags.as_ref().map(Vec::len));
        check("scan_angle", self.scan_angle.as_ref().map(Vec::len));
        check("user_data", self.user_data.as_ref().map(Vec::len));
        check("point_source_id", self.point_source_id.as_ref().map(Vec::len));
        check("gps_time", self.gps_time.as_ref().map(Vec::len));
        check("rgb", self.rgb.as_ref().map(Vec::len));
        check("nir", self.nir.as_ref().map(Vec::len));
        check("waveform", self.waveform.as_ref().map(Vec::len));
        for c in &self.extra {
            check(&c.name, Some(c.values.len()));
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(format!("{n} points, but {}", bad.join(", ")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reserve_makes_room_in_every_column_it_has() {
        let mut c = PointCloud::from_xyz(&[[1.0, 2.0, 3.0]]);
        c.gps_time = Some(vec![7.0]);
        c.extra.push(ExtraColumn::new("a", ScalarType::F32, vec![0.5]));
        c.reserve(1000);
        assert_eq!(c.len(), 1);
        assert!(c.x.capacity() >= 1001 && c.z.capacity() >= 1001);
        assert!(c.gps_time.as_ref().unwrap().capacity() >= 1001);
        assert!(c.extra[0].values.capacity() >= 1001);
        assert!(c.intensity.is_none(), "a column it has not stays absent");
    }

    #[test]
    fn crs_in_feet_is_recognised() {
        let wkt = |unit: &str| Crs {
            wkt: Some(format!(
                r#"PROJCS["NAD83 / Example (ftUS)",GEOGCS["NAD83",UNIT["degree",0.0174532925199433]],UNIT["{unit}",0.304800609601219],AUTHORITY["EPSG","2229"]]"#
            )),
            ..Crs::default()
        };
        assert_eq!(
            wkt("US survey foot").length_unit_in_feet().as_deref(),
            Some("US survey foot")
        );
        assert_eq!(wkt("metre").length_unit_in_feet(), None);
        // GeoTIFF keys: version 1.1.0, two keys; ProjLinearUnitsGeoKey (3076) = 9003.
        let keys = |unit: u16| {
            let words: [u16; 12] = [1, 1, 0, 2, 3072, 0, 1, 2229, 3076, 0, 1, unit];
            Crs {
                las_vlrs: vec![RawVlr {
                    user_id: "LASF_Projection".into(),
                    record_id: 34735,
                    description: String::new(),
                    data: words.iter().flat_map(|w| w.to_le_bytes()).collect(),
                }],
                ..Crs::default()
            }
        };
        assert_eq!(
            keys(9003).length_unit_in_feet().as_deref(),
            Some("US survey foot")
        );
        assert_eq!(keys(9001).length_unit_in_feet(), None);
        // Truncated keys say nothing, and do not panic.
        let mut short = keys(9003);
        short.las_vlrs[0].data.truncate(20);
        assert_eq!(short.length_unit_in_feet(), None);
        assert_eq!(Crs::from_epsg(2154).length_unit_in_feet(), None);
    }

    #[test]
    fn bounds_of_empty_cloud_is_empty() {
        let c = PointCloud::new();
        assert!(c.bounds().is_empty());
        assert_eq!(c.bounds().area_xy(), 0.0);
    }

    #[test]
    fn select_keeps_all_columns() {
        let mut c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        c.intensity = Some(vec![1, 2, 3]);
        c.set_extra(ExtraColumn::new("tree_id", ScalarType::U32, vec![7.0, 8.0, 9.0]));
        let s = c.select(&[2, 0]);
        assert_eq!(s.x, vec![4.0, 0.0]);
        assert_eq!(s.intensity, Some(vec![3, 1]));
        assert_eq!(s.extra("tree_id").unwrap().values, vec![9.0, 7.0]);
        s.check_lengths().unwrap();
    }

    #[test]
    fn append_fills_missing_columns() {
        let mut a = PointCloud::from_xyz(&[[0.0, 0.0, 0.0]]);
        a.intensity = Some(vec![5]);
        let mut b = PointCloud::from_xyz(&[[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]);
        b.classification = Some(vec![2, 2]);
        a.append(&b);
        assert_eq!(a.len(), 3);
        assert_eq!(a.intensity, Some(vec![5, 0, 0]));
        assert_eq!(a.classification, Some(vec![0, 2, 2]));
        a.check_lengths().unwrap();
    }

    #[test]
    fn crs_comparison() {
        assert!(Crs::from_epsg(2154).same_as(&Crs::from_epsg(2154)));
        assert!(!Crs::from_epsg(2154).same_as(&Crs::from_epsg(32631)));
        assert_eq!(Crs::from_epsg(2154).describe(), "EPSG:2154");
    }
}
