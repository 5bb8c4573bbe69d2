//! Reading and writing point clouds: LAS/LAZ, PLY, delimited text.
//!
//! The input format is found from the file's first bytes, not its name: `LASF` is LAS (LAZ when
//! the point format's compression bit is set), `ply` is PLY, anything that reads as text is
//! delimited text. A name that promises one format over bytes of another is an error. The output
//! format comes from the extension. Every writer is atomic (see [`atomic`]).

pub mod ascii_grid;
pub mod atomic;
pub mod e57;
pub mod error;
pub mod geojson;
pub mod geotiff;
pub mod las;
pub mod pcd;
pub mod ply;
pub mod ros_csv;
pub mod table;
pub mod xyz;

pub use atomic::{check_writable, note_input, write_atomic, AtomicFile};
pub use error::{Error, Result};

/// Whether the file is a raster cambium reads: a GeoTIFF or an ESRI ASCII grid (by its first
/// bytes, whatever its name).
pub fn is_raster(path: &std::path::Path) -> bool {
    geotiff::is_tiff(path) || ascii_grid::is_ascii_grid(path)
}

/// Whether the file's first `n` bytes pass `test` (false when it cannot be read or is shorter).
fn starts_with(path: &std::path::Path, n: usize, test: fn(&[u8]) -> bool) -> bool {
    use std::io::Read;
    let mut head = vec![0u8; n];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok()
        && test(&head)
}

/// A raster file, GeoTIFF or ESRI ASCII grid (told by their first bytes).
pub fn read_raster(path: &std::path::Path) -> Result<crate::raster::Raster> {
    if ascii_grid::is_ascii_grid(path) {
        ascii_grid::read(path)
    } else {
        geotiff::read(path)
    }
}

use crate::cloud::PointCloud;
use std::io::Read;
use std::path::Path;

/// Progress of long work, reported by the library and drawn by the caller (the CLI draws a bar).
pub trait Progress: Sync {
    /// Starts a phase of `total` units (points or bytes).
    fn start(&self, _total: u64, _what: &str) {}
    fn inc(&self, _n: u64) {}
    fn finish(&self) {}
}

/// Progress that goes nowhere.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoProgress;
impl Progress for NoProgress {}

/// A point cloud file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Las,
    Laz,
    Ply,
    Text,
    /// Read only.
    E57,
    /// The Point Cloud Library's; read only.
    Pcd,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::Las => "LAS",
            Format::Laz => "LAZ",
            Format::Ply => "PLY",
            Format::Text => "text",
            Format::E57 => "E57",
            Format::Pcd => "PCD",
        }
    }

    /// The format an output file name asks for.
    pub fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "las" => Format::Las,
            "laz" => Format::Laz,
            "ply" => Format::Ply,
            "xyz" | "txt" | "csv" | "pts" | "asc" => Format::Text,
            "e57" => Format::E57,
            "pcd" => Format::Pcd,
            _ => return None,
        })
    }
}

/// Finds the format of an existing file from its first bytes.
pub fn detect(path: &Path) -> Result<Format> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    if f.metadata().map_err(|e| Error::io(path, e))?.is_dir() {
        return Err(Error::format(path, "is a directory, expected a point cloud file"));
    }
    let mut head = [0u8; 512];
    let mut n = 0;
    while n < head.len() {
        let k = f.read(&mut head[n..]).map_err(|e| Error::io(path, e))?;
        if k == 0 {
            break;
        }
        n += k;
    }
    let head = &head[..n];
    if head.is_empty() {
        return Err(Error::Empty {
            path: path.to_path_buf(),
        });
    }
    let is_grid = ascii_grid::starts_as_grid(head);
    if is_grid || geotiff::starts_as_tiff(head) {
        return Err(Error::format(
            path,
            format!(
                "a raster ({}), not a point cloud: give it where a DTM or CHM is read (--dtm; treetops, crowns)",
                if is_grid { "ESRI ASCII grid" } else { "TIFF" }
            ),
        ));
    }
    let by_name = Format::from_extension(path);
    let found = if head.starts_with(b"LASF") {
        if head.len() > 104 && head[104] & 0xc0 != 0 {
            Format::Laz
        } else {
            Format::Las
        }
    } else if head.starts_with(b"ply\n") || head.starts_with(b"ply\r\n") {
        Format::Ply
    } else if head.starts_with(b"ASTM-E57") {
        Format::E57
    } else if pcd::looks_like_pcd(head) {
        Format::Pcd
    } else if looks_like_text(head) {
        Format::Text
    } else {
        let shown: String = head
            .iter()
            .take(8)
            .map(|b| format!("{b:02x}"))
            .collect::<Vec<_>>()
            .join(" ");
        return Err(Error::format(
            path,
            format!("unknown format: the file starts with bytes {shown}, not LAS/LAZ ('LASF'), PLY ('ply'), E57 ('ASTM-E57'), PCD or text"),
        ));
    };
    match (by_name, found) {
        (Some(Format::Las | Format::Laz), Format::Las | Format::Laz) => Ok(found),
        (Some(Format::Las | Format::Laz), _) => Err(Error::format(
            path,
            "the name says LAS/LAZ but the file does not start with the signature 'LASF'",
        )),
        (Some(Format::Ply), f) if f != Format::Ply => Err(Error::format(
            path,
            "the name says PLY but the file does not start with 'ply'",
        )),
        (Some(Format::E57), f) if f != Format::E57 => Err(Error::format(
            path,
            "the name says E57 but the file does not start with 'ASTM-E57'",
        )),
        _ => Ok(found),
    }
}

fn looks_like_text(head: &[u8]) -> bool {
    // UTF-8 may be cut mid-character at the end of the probe.
    let s = match std::str::from_utf8(head) {
        Ok(s) => s,
        Err(e) if e.valid_up_to() + 4 >= head.len() => std::str::from_utf8(&head[..e.valid_up_to()]).unwrap(),
        Err(_) => return false,
    };
    !s.chars().any(|c| c.is_control() && !c.is_whitespace())
}

/// Warns (naming the file) when a cloud's CRS measures in feet: every size cambium takes and
/// reports is in metres, so DBHs and heights would come out 3.28 times too large, silently.
pub(crate) fn warn_if_in_feet(crs: Option<&crate::cloud::Crs>, path: &Path) {
    if let Some(unit) = crs.and_then(crate::cloud::Crs::length_unit_in_feet) {
        tracing::warn!(
            "{}: its CRS measures in {unit}, but every size cambium takes and reports (cell \
             sizes, heights, DBH, search radii) is in metres: reproject it to a metric CRS first",
            path.display()
        );
    }
}

/// The attributes a read keeps besides x, y, z: work that needs few reads fast and keeps
/// little. A LAZ 1.4 file (point formats 6–10) compresses each attribute in a layer of its
/// own, and its decoder skips the layers left out (LASzip's selective decompression: on an
/// 11.6 M point format 6 file, decompression alone took 1.21 s for every layer, 0.87 s for
/// x, y, z and the returns); other LAS/LAZ files decode whole records and drop the columns
/// chunk by chunk, other formats once read. Either way the columns left out are absent, so
/// what is read does not depend on the file's format or compression.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fields {
    /// Return number and number of returns.
    pub returns: bool,
    pub classification: bool,
    pub intensity: bool,
    pub gps_time: bool,
    /// Everything else: flags, scan angle, user data, point source, colour, NIR, waveform
    /// packets and extra bytes.
    pub rest: bool,
}

impl Fields {
    pub const ALL: Fields = Fields {
        returns: true,
        classification: true,
        intensity: true,
        gps_time: true,
        rest: true,
    };
    /// x, y, z alone.
    pub const XYZ: Fields = Fields {
        returns: false,
        classification: false,
        intensity: false,
        gps_time: false,
        rest: false,
    };
    /// x, y, z and the return numbers.
    pub const XYZ_RETURNS: Fields = Fields {
        returns: true,
        ..Fields::XYZ
    };

    /// Takes the columns left out away from a cloud.
    pub fn keep_in(self, c: &mut PointCloud) {
        if !self.returns {
            c.return_number = None;
            c.number_of_returns = None;
        }
        if !self.classification {
            c.classification = None;
        }
        if !self.intensity {
            c.intensity = None;
        }
        if !self.gps_time {
            c.gps_time = None;
        }
        if !self.rest {
            c.flags = None;
            c.scan_angle = None;
            c.user_data = None;
            c.point_source_id = None;
            c.rgb = None;
            c.nir = None;
            c.waveform = None;
            c.extra.clear();
        }
    }
}

impl Default for Fields {
    fn default() -> Self {
        Fields::ALL
    }
}

/// Options for reading any point file.
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    pub text: xyz::TextOptions,
    /// The attributes to keep (all by default).
    pub fields: Fields,
}

/// Reads a point cloud, whatever its format.
pub fn read(path: &Path, opts: &ReadOptions, progress: &dyn Progress) -> Result<PointCloud> {
    // LAS/LAZ drop the attributes chunk by chunk as they decode; the others once read.
    let format = detect(path)?;
    atomic::note_input(path);
    let mut cloud = match format {
        Format::Las | Format::Laz => las::read_with(path, opts.fields, progress)?,
        Format::Ply => ply::read(path, progress)?,
        Format::Text => xyz::read(path, &opts.text, progress)?,
        Format::E57 => e57::read(path, progress)?,
        Format::Pcd => pcd::read(path, progress)?,
    };
    if !matches!(format, Format::Las | Format::Laz) {
        opts.fields.keep_in(&mut cloud);
    }
    debug_assert!(cloud.check_lengths().is_ok());
    tracing::debug!(path = %path.display(), points = cloud.len(), "read");
    Ok(cloud)
}

/// Reads with default options and no progress.
pub fn read_path(path: &Path) -> Result<PointCloud> {
    read(path, &ReadOptions::default(), &NoProgress)
}

/// Options for writing any point file.
#[derive(Clone, Copy, Debug, Default)]
pub struct WriteOptions {
    /// PLY: write ascii instead of binary little endian.
    pub ply_ascii: bool,
}

/// Writes a point cloud in the format its extension names, atomically.
pub fn write(cloud: &PointCloud, path: &Path, opts: &WriteOptions, progress: &dyn Progress) -> Result<()> {
    let Some(format) = Format::from_extension(path) else {
        return Err(Error::unsupported(
            path,
            "unknown output extension: use .las, .laz, .ply, .xyz, .txt or .csv",
        ));
    };
    if let Some(i) = (0..cloud.len())
        .find(|&i| !(cloud.x[i].is_finite() && cloud.y[i].is_finite() && cloud.z[i].is_finite()))
    {
        return Err(Error::point(
            path,
            i as u64,
            "cannot write a point with a non-finite coordinate",
        ));
    }
    match format {
        Format::Las | Format::Laz => {
            let out = AtomicFile::create(path)?;
            las::write(
                cloud,
                out.file()?,
                path,
                &las::LasWriteOptions {
                    compress: format == Format::Laz,
                },
                progress,
            )?;
            out.commit()
        }
        Format::Ply => write_atomic(path, |w| {
            ply::write(
                cloud,
                w,
                path,
                &ply::PlyWriteOptions {
                    ascii: opts.ply_ascii,
                },
                progress,
            )
        }),
        Format::Text => {
            let csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
            write_atomic(path, |w| {
                xyz::write(cloud, w, path, if csv { b',' } else { b' ' }, progress)
            })
        }
        Format::E57 | Format::Pcd => Err(Error::unsupported(
            path,
            format!(
                "cambium reads {} but does not write it: use .las, .laz, .ply, .xyz, .txt or .csv",
                format.name()
            ),
        )),
    }
}

/// Writes with default options and no progress.
pub fn write_path(cloud: &PointCloud, path: &Path) -> Result<()> {
    write(cloud, path, &WriteOptions::default(), &NoProgress)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn tmp(name: &str, bytes: &[u8]) -> (tempfile::TempDir, std::path::PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join(name);
        std::fs::File::create(&p).unwrap().write_all(bytes).unwrap();
        (d, p)
    }

    #[test]
    fn a_minimal_read_keeps_coordinates_intensity_and_time() {
        let d = tempfile::tempdir().unwrap();
        let mut c = PointCloud::from_xyz(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        c.intensity = Some(vec![7, 8]);
        c.gps_time = Some(vec![0.5, 1.5]);
        c.classification = Some(vec![2, 1]);
        c.rgb = Some(vec![[1, 2, 3]; 2]);
        c.set_extra(crate::cloud::ExtraColumn::new(
            "tree_id",
            crate::cloud::ScalarType::U32,
            vec![3.0, 4.0],
        ));
        for name in ["m.laz", "m.ply"] {
            let p = d.path().join(name);
            write(&c, &p, &WriteOptions::default(), &NoProgress).unwrap();
            let opts = ReadOptions {
                fields: Fields {
                    intensity: true,
                    gps_time: true,
                    ..Fields::XYZ
                },
                ..Default::default()
            };
            let m = read(&p, &opts, &NoProgress).unwrap();
            assert_eq!(
                (m.x.clone(), m.y.clone(), m.z.clone()),
                (c.x.clone(), c.y.clone(), c.z.clone()),
                "{name}"
            );
            assert_eq!(m.intensity, c.intensity, "{name}");
            assert_eq!(m.gps_time, c.gps_time, "{name}");
            assert!(
                m.classification.is_none() && m.rgb.is_none() && m.extra.is_empty(),
                "{name}"
            );
            assert!(read_path(&p).unwrap().extra("tree_id").is_some(), "{name}");
        }
    }

    #[test]
    fn detects_by_content_not_name() {
        let (_d, p) = tmp("points.dat", b"ply\nformat ascii 1.0\n");
        assert_eq!(detect(&p).unwrap(), Format::Ply);
        let (_d, p) = tmp("points.bin", b"1 2 3\n");
        assert_eq!(detect(&p).unwrap(), Format::Text);
    }

    #[test]
    fn wrong_magic_is_refused() {
        let (_d, p) = tmp("fake.las", b"PK\x03\x04 not a las file at all");
        let e = detect(&p).unwrap_err().to_string();
        assert!(e.contains("fake.las") && e.contains("LASF"), "{e}");
        let (_d, p) = tmp("blob.xyz", &[0u8, 1, 2, 3, 255, 254]);
        assert!(detect(&p).unwrap_err().to_string().contains("unknown format"));
    }

    #[test]
    fn empty_file_is_named() {
        let (_d, p) = tmp("empty.laz", b"");
        let e = read_path(&p).unwrap_err().to_string();
        assert!(e.contains("empty.laz") && e.contains("empty"), "{e}");
    }

    #[test]
    fn las_round_trip_of_a_built_cloud() {
        use crate::cloud::{Crs, ExtraColumn, ScalarType};
        let d = tempfile::tempdir().unwrap();
        let mut c = PointCloud::from_xyz(&[[500000.123, 4500000.456, 100.789], [500001.0, 4500002.0, 99.5]]);
        c.classification = Some(vec![2, 5]);
        c.intensity = Some(vec![100, 200]);
        c.gps_time = Some(vec![1.5, 2.5]);
        c.set_extra(ExtraColumn::new("tree_id", ScalarType::U32, vec![0.0, 17.0]));
        c.crs = Some(Crs::from_epsg(32633));
        for ext in ["las", "laz"] {
            let p = d.path().join(format!("a.{ext}"));
            write_path(&c, &p).unwrap();
            let back = read_path(&p).unwrap();
            assert_eq!(back.len(), 2);
            for i in 0..2 {
                assert!((back.x[i] - c.x[i]).abs() < 5e-4);
                assert!((back.y[i] - c.y[i]).abs() < 5e-4);
            }
            assert_eq!(back.classification, c.classification);
            assert_eq!(back.intensity, c.intensity);
            assert_eq!(back.gps_time, c.gps_time);
            assert_eq!(back.extra("tree_id").unwrap().values, vec![0.0, 17.0]);
            assert_eq!(back.crs.unwrap().epsg, Some(32633));
        }
    }

    #[test]
    fn nan_is_not_written() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.laz");
        let c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0]]);
        let e = write_path(&c, &p).unwrap_err().to_string();
        assert!(e.contains("point 1"), "{e}");
        assert!(!p.exists());
    }

    #[test]
    fn read_only_formats_are_refused_as_outputs() {
        let d = tempfile::tempdir().unwrap();
        let c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0]]);
        for name in ["x.e57", "x.pcd"] {
            let p = d.path().join(name);
            let e = write_path(&c, &p).unwrap_err().to_string();
            assert!(e.contains("does not write it"), "{e}");
            assert!(!p.exists());
        }
    }
}
