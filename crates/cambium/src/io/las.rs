//! LAS 1.0–1.4 and LAZ, point formats 0–10, through the `las`/`laz` crates.
//!
//! The `las` crate does the container work (header, VLRs, LAZ chunks, parallel decompression;
//! for a LAZ 1.4 file read for some fields only, the `laz` crate's selective decompressor);
//! cambium decodes the raw point records into columns itself, which keeps every attribute and
//! extra byte and is several times faster than going through one `Point` struct a point.
//! Before anything is allocated, the header is checked against the file's size, so a header that
//! promises 10^12 points is refused at once.

use super::error::{Error, Result};
use super::{Fields, Progress};
use crate::cloud::{Bounds, Crs, ExtraColumn, LasLayout, PointCloud, RawVlr, ScalarType};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom};
use std::path::Path;

/// Points decoded per chunk when streaming.
pub const CHUNK_POINTS: u64 = 1 << 20;

/// The LAZ layers to decompress for `fields`: x, y and the returns are one layer, always
/// decoded.
fn laz_selection(fields: Fields) -> laz::DecompressionSelection {
    use laz::DecompressionSelection as S;
    let mut bits = S::Z;
    for (wanted, layer) in [
        (fields.classification, S::CLASSIFICATION),
        (fields.intensity, S::INTENSITY),
        (fields.gps_time, S::GPS_TIME),
    ] {
        if wanted {
            bits |= layer;
        }
    }
    if fields.rest {
        bits |= S::FLAGS
            | S::SCAN_ANGLE
            | S::USER_DATA
            | S::POINT_SOURCE_ID
            | S::RGB
            | S::NIR
            | S::WAVEPACKET
            | S::ALL_EXTRA_BYTES;
    }
    S(bits)
}

/// A LAZ chunk cannot compress a point record below this many bits on average; used only to
/// refuse absurd headers (real LAZ files take 8–80 bits a point).
const MIN_LAZ_BITS_PER_POINT: u64 = 1;

/// What the header says, checked against the file.
#[derive(Clone, Debug)]
pub struct LasHeader {
    pub version: (u8, u8),
    pub point_format: u8,
    pub compressed: bool,
    pub record_len: u16,
    pub point_count: u64,
    pub points_by_return: Vec<u64>,
    pub bounds: Bounds,
    pub scale: [f64; 3],
    pub offset: [f64; 3],
    pub system_identifier: String,
    pub generating_software: String,
    pub creation_date: Option<String>,
    pub crs: Option<Crs>,
    pub extra_bytes: Vec<ExtraDescriptor>,
    pub vlr_count: usize,
    pub file_size: u64,
    /// Where the scans were taken from, from cambium's own VLR ([`scan_origins_vlr`]).
    pub scan_origins: Vec<[f64; 3]>,
}

/// One field of the LAS extra-bytes VLR (LAS 1.4 R15 §2.5).
#[derive(Clone, Debug, PartialEq)]
pub struct ExtraDescriptor {
    pub name: String,
    pub ty: Option<ScalarType>,
    /// Bytes of this field in a record (for `ty == None`, undocumented bytes).
    pub size: usize,
    pub scale: Option<f64>,
    pub offset: Option<f64>,
    pub description: String,
}

/// Minimal record length of each point format.
pub fn base_record_len(format: u8) -> Option<u16> {
    Some(match format {
        0 => 20,
        1 => 28,
        2 => 26,
        3 => 34,
        4 => 57,
        5 => 63,
        6 => 30,
        7 => 36,
        8 => 38,
        9 => 59,
        10 => 67,
        _ => return None,
    })
}

fn le_u16(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn le_u32(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(b[o..o + 4].try_into().unwrap())
}
fn le_u64(b: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(b[o..o + 8].try_into().unwrap())
}
fn le_f64(b: &[u8], o: usize) -> f64 {
    f64::from_le_bytes(b[o..o + 8].try_into().unwrap())
}

/// Checks the fixed part of a LAS header against the file before the `las` crate sees it.
fn precheck(path: &Path, file: &mut File) -> Result<()> {
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if size == 0 {
        return Err(Error::Empty {
            path: path.to_path_buf(),
        });
    }
    let mut head = vec![0u8; 375.min(size as usize)];
    file.read_exact(&mut head).map_err(|e| Error::io(path, e))?;
    file.seek(SeekFrom::Start(0)).map_err(|e| Error::io(path, e))?;
    if &head[..4.min(head.len())] != b"LASF" {
        return Err(Error::format(
            path,
            format!(
                "not a LAS/LAZ file: expected the signature 'LASF', found {:?}",
                String::from_utf8_lossy(&head[..4.min(head.len())])
            ),
        ));
    }
    if head.len() < 227 {
        return Err(Error::format(
            path,
            format!("truncated LAS header: the file has {size} bytes, a header needs at least 227"),
        ));
    }
    let (major, minor) = (head[24], head[25]);
    if major != 1 || minor > 4 {
        return Err(Error::unsupported(
            path,
            format!("LAS version {major}.{minor} (cambium reads 1.0 to 1.4)"),
        ));
    }
    let header_size = le_u16(&head, 94) as u64;
    let offset_to_points = le_u32(&head, 96) as u64;
    let format_byte = head[104];
    let format = format_byte & 0x3f;
    let compressed = format_byte & 0xc0 != 0;
    let record_len = le_u16(&head, 105) as u64;
    let legacy_count = le_u32(&head, 107) as u64;
    let count = if minor >= 4 && head.len() >= 255 && header_size >= 375 {
        let c = le_u64(&head, 247);
        if c == 0 {
            legacy_count
        } else {
            c
        }
    } else {
        legacy_count
    };
    let Some(base) = base_record_len(format) else {
        return Err(Error::unsupported(
            path,
            format!("point format {format} (LAS has 0 to 10)"),
        ));
    };
    if record_len < base as u64 {
        return Err(Error::format(
            path,
            format!(
                "point record length {record_len} is shorter than point format {format} needs ({base} bytes)"
            ),
        ));
    }
    if header_size < 227 || header_size > size {
        return Err(Error::format(
            path,
            format!("header size {header_size} is impossible for a {size}-byte file"),
        ));
    }
    // LAS 1.4's point counts are in its longer header (1.3's few more bytes are often left
    // out by old writers, and hold only the waveform's offset).
    if minor == 4 && header_size < 375 {
        return Err(Error::format(
            path,
            format!("header size {header_size} is too small for LAS 1.4, whose header has 375 bytes"),
        ));
    }
    // A zero or non-finite scale puts every point at the offset (or at NaN), silently.
    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
        let (scale, offset) = (le_f64(&head, 131 + 8 * k), le_f64(&head, 155 + 8 * k));
        if scale == 0.0 || !scale.is_finite() || !offset.is_finite() {
            return Err(Error::format(
                path,
                format!("the header's {axis} scale is {scale} and offset {offset}: a coordinate is offset + scale × the stored integer, so the scale must be a non-zero number and the offset a number"),
            ));
        }
    }
    if offset_to_points > size {
        return Err(Error::format(
            path,
            format!("truncated: the points should start at byte {offset_to_points} but the file has only {size} bytes"),
        ));
    }
    let data = size - offset_to_points;
    if !compressed {
        let need = count.saturating_mul(record_len);
        if need > data {
            return Err(Error::format(
                path,
                format!(
                    "truncated: the header promises {count} points ({need} bytes) but the file holds only {data} bytes of point data ({} whole points)",
                    data / record_len
                ),
            ));
        }
    } else if count > data.saturating_mul(8) / MIN_LAZ_BITS_PER_POINT {
        return Err(Error::format(
            path,
            format!("the header promises {count} points, impossible in {data} bytes of compressed point data: refusing to read"),
        ));
    }
    Ok(())
}

/// The file's header and VLRs, with the file positioned at its first point record.
fn open_las(path: &Path) -> Result<(las::Header, BufReader<File>)> {
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    precheck(path, &mut file)?;
    let mut read = BufReader::with_capacity(1 << 20, file);
    let header = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| las::Header::new(&mut read)))
        .map_err(|_| Error::format(path, "the LAS/LAZ decoder failed on this header"))?
        .map_err(|e| Error::format(path, format!("invalid LAS/LAZ header: {e}")))?;
    Ok((header, read))
}

fn raw_vlr(v: &las::Vlr) -> RawVlr {
    RawVlr {
        user_id: v.user_id.clone(),
        record_id: v.record_id,
        description: v.description.clone(),
        data: v.data.clone(),
    }
}

fn is_extra_bytes_vlr(v: &las::Vlr) -> bool {
    v.user_id == "LASF_Spec" && v.record_id == 4
}

/// cambium's VLR for a cloud's scan origins (from E57 scan poses), which LAS has no field for:
/// x, y, z of each as little-endian f64, so that a scan converted to LAZ keeps its positions.
fn is_scan_origins_vlr(v: &las::Vlr) -> bool {
    v.user_id == "cambium" && v.record_id == 1
}

fn scan_origins_vlr(origins: &[[f64; 3]]) -> las::Vlr {
    las::Vlr {
        user_id: "cambium".into(),
        record_id: 1,
        description: "scan origins: x y z f64 LE".into(),
        data: origins.iter().flatten().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

fn is_laz_vlr(v: &las::Vlr) -> bool {
    v.user_id == "laszip encoded" && v.record_id == 22204
}

fn decode_crs(header: &las::Header) -> Option<Crs> {
    let crs_vlrs: Vec<RawVlr> = header.all_vlrs().filter(|v| v.is_crs()).map(raw_vlr).collect();
    if crs_vlrs.is_empty() {
        return None;
    }
    let mut crs = Crs {
        las_vlrs: crs_vlrs,
        ..Crs::default()
    };
    if let Some(bytes) = header.get_wkt_crs_bytes() {
        let text = String::from_utf8_lossy(bytes)
            .trim_end_matches('\0')
            .trim()
            .to_string();
        if !text.is_empty() {
            crs.epsg = epsg_from_wkt(&text);
            crs.wkt = Some(text);
        }
    }
    if let Ok(Some(geo)) = header.get_geotiff_crs() {
        if crs.epsg.is_none() {
            crs.epsg = geo
                .get_projected_crs_geo_key_value()
                .or(geo.get_geodetic_crs_geo_key_value())
                .filter(|&c| c != 0 && c != 32767)
                .map(u32::from);
        }
        if crs.vertical_epsg.is_none() {
            crs.vertical_epsg = geo
                .get_vertical_crs_geo_key_value()
                .filter(|&c| c != 0 && c != 32767)
                .map(u32::from);
        }
    }
    // An empty WKT record (some writers leave one) says nothing.
    let has_geokeys = crs.las_vlrs.iter().any(|v| v.record_id == 34735);
    if crs.epsg.is_none() && crs.wkt.is_none() && !has_geokeys {
        return None;
    }
    Some(crs)
}

/// The EPSG code in the outermost `AUTHORITY["EPSG","n"]` / `ID["EPSG",n]` of a WKT string.
pub fn epsg_from_wkt(wkt: &str) -> Option<u32> {
    // The CRS's own authority is the last one at nesting depth 1.
    let bytes = wkt.as_bytes();
    let mut depth = 0i32;
    let mut found = None;
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'[' | b'(' => depth += 1,
            b']' | b')' => depth -= 1,
            _ => {
                if depth == 1 {
                    let rest = &wkt[i..];
                    let up = rest.get(..10).unwrap_or(rest).to_ascii_uppercase();
                    if up.starts_with("AUTHORITY[") || up.starts_with("ID[") {
                        let inner = &rest[rest.find('[').unwrap() + 1..];
                        let end = inner.find(']').unwrap_or(inner.len());
                        let parts: Vec<&str> = inner[..end].split(',').collect();
                        if parts.len() >= 2 && parts[0].trim().trim_matches('"').eq_ignore_ascii_case("EPSG")
                        {
                            found = parts[1].trim().trim_matches('"').parse().ok();
                        }
                    }
                }
            }
        }
        i += 1;
    }
    found
}

fn decode_extra_descriptors(header: &las::Header, path: &Path) -> Result<Vec<ExtraDescriptor>> {
    let Some(vlr) = header.all_vlrs().find(|v| is_extra_bytes_vlr(v)) else {
        return Ok(Vec::new());
    };
    if vlr.data.len() % 192 != 0 {
        return Err(Error::format(
            path,
            format!(
                "extra-bytes VLR has {} bytes, not a multiple of 192",
                vlr.data.len()
            ),
        ));
    }
    let mut out = Vec::new();
    for d in vlr.data.chunks_exact(192) {
        let data_type = d[2];
        let options = d[3];
        let name = String::from_utf8_lossy(&d[4..36])
            .trim_end_matches('\0')
            .trim()
            .to_string();
        let description = String::from_utf8_lossy(&d[160..192])
            .trim_end_matches('\0')
            .trim()
            .to_string();
        let scales = [le_f64(d, 112), le_f64(d, 120), le_f64(d, 128)];
        let offsets = [le_f64(d, 136), le_f64(d, 144), le_f64(d, 152)];
        let has_scale = options & 0x08 != 0;
        let has_offset = options & 0x10 != 0;
        if data_type == 0 {
            out.push(ExtraDescriptor {
                name,
                ty: None,
                size: options as usize,
                scale: None,
                offset: None,
                description,
            });
            continue;
        }
        if data_type > 30 {
            return Err(Error::unsupported(
                path,
                format!("extra-bytes data type {data_type} of '{name}'"),
            ));
        }
        let base = ScalarType::from_las_code((data_type - 1) % 10 + 1).unwrap();
        let count = (data_type as usize - 1) / 10 + 1;
        for k in 0..count {
            out.push(ExtraDescriptor {
                name: if count == 1 {
                    name.clone()
                } else {
                    format!("{name}[{k}]")
                },
                ty: Some(base),
                size: base.size(),
                scale: has_scale.then_some(scales[k]),
                offset: has_offset.then_some(offsets[k]),
                description: description.clone(),
            });
        }
    }
    Ok(out)
}

/// Reads the header of a LAS/LAZ file (and checks it against the file's size).
pub fn read_header(path: &Path) -> Result<LasHeader> {
    let (h, _) = open_las(path)?;
    let file_size = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    header_of(&h, path, file_size)
}

fn header_of(h: &las::Header, path: &Path, file_size: u64) -> Result<LasHeader> {
    let crs = decode_crs(h);
    super::warn_if_in_feet(crs.as_ref(), path);
    let fmt = h.point_format();
    let format = fmt
        .to_u8()
        .map_err(|e| Error::format(path, format!("point format: {e}")))?;
    let b = h.bounds();
    let t = h.transforms();
    let extra_bytes = decode_extra_descriptors(h, path)?;
    let max_return = if fmt.is_extended { 15 } else { 5 };
    Ok(LasHeader {
        version: (h.version().major, h.version().minor),
        point_format: format,
        compressed: fmt.is_compressed,
        record_len: fmt.len(),
        point_count: h.number_of_points(),
        points_by_return: (1..=max_return)
            .map(|r| h.number_of_points_by_return(r).unwrap_or(0))
            .collect(),
        bounds: Bounds {
            min: [b.min.x, b.min.y, b.min.z],
            max: [b.max.x, b.max.y, b.max.z],
        },
        scale: [t.x.scale, t.y.scale, t.z.scale],
        offset: [t.x.offset, t.y.offset, t.z.offset],
        system_identifier: h.system_identifier().to_string(),
        generating_software: h.generating_software().to_string(),
        creation_date: h.date().map(|d| d.to_string()),
        crs,
        extra_bytes,
        vlr_count: h.all_vlrs().count(),
        file_size,
        scan_origins: h
            .all_vlrs()
            .find(|v| is_scan_origins_vlr(v))
            .map(|v| {
                v.data
                    .chunks_exact(24)
                    .map(|c| [le_f64(c, 0), le_f64(c, 8), le_f64(c, 16)])
                    .filter(|o| o.iter().all(|x| x.is_finite()))
                    .collect()
            })
            .unwrap_or_default(),
    })
}

/// Streams a LAS/LAZ file as clouds of at most [`CHUNK_POINTS`] points. A thread of its own
/// reads, and for LAZ decompresses (in parallel over LASzip's chunks), the next chunk's
/// records while this one is decoded and used: the decoder's serial work no longer waits on
/// the decompression's.
pub struct LasChunks {
    header: LasHeader,
    layout: LasLayout,
    fields: Fields,
    path: std::path::PathBuf,
    read: u64,
    skips_layers: bool,
    /// Raw records from the reading thread, chunk by chunk (`None` once dropped, to stop it).
    records: Option<std::sync::mpsc::Receiver<Result<Vec<u8>>>>,
    /// Buffers handed back for reuse, so that each chunk does not allocate (and fault in) its
    /// tens of megabytes afresh.
    spent: std::sync::mpsc::Sender<Vec<u8>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

/// Where the raw point records come from.
enum Records {
    Las(BufReader<File>),
    Laz(Box<dyn laz::LazDecompressor + Send>),
}

impl Records {
    /// Fills `out` (whole records) from the source.
    fn fill(&mut self, out: &mut [u8]) -> std::result::Result<(), String> {
        match self {
            Records::Las(f) => f.read_exact(out).map_err(|e| e.to_string()),
            Records::Laz(d) => d.decompress_many(out).map_err(|e| e.to_string()),
        }
    }
}

impl LasChunks {
    pub fn open(path: &Path) -> Result<LasChunks> {
        LasChunks::open_fields(path, Fields::ALL)
    }

    /// Opens the file to read only `fields` (with x, y, z and the return numbers).
    pub fn open_fields(path: &Path, fields: Fields) -> Result<LasChunks> {
        let (h, points) = open_las(path)?;
        super::atomic::note_input(path);
        let file_size = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
        let header = header_of(&h, path, file_size)?;
        let layout = LasLayout {
            version: header.version,
            point_format: header.point_format,
            scale: header.scale,
            offset: header.offset,
            other_vlrs: h
                .all_vlrs()
                .filter(|v| {
                    !v.is_crs() && !is_extra_bytes_vlr(v) && !is_laz_vlr(v) && !is_scan_origins_vlr(v)
                })
                .map(raw_vlr)
                .collect(),
            system_identifier: header.system_identifier.clone(),
            file_source_id: h.file_source_id(),
            gps_time_standard: matches!(h.gps_time_type(), las::GpsTimeType::Standard),
        };
        let (source, skips_layers) = open_records(path, points, &h, &header, fields)?;
        let (records, spent, thread) = spawn_reader(source, &header, path);
        Ok(LasChunks {
            header,
            layout,
            fields,
            path: path.to_path_buf(),
            read: 0,
            skips_layers,
            records: Some(records),
            spent,
            reader: Some(thread),
        })
    }

    pub fn header(&self) -> &LasHeader {
        &self.header
    }

    /// Whether the LAZ decoder skips the layers of the fields left out (point formats 6–10).
    pub fn skips_layers(&self) -> bool {
        self.skips_layers
    }

    /// The next chunk, or `None` at the end.
    pub fn next_chunk(&mut self) -> Result<Option<PointCloud>> {
        if self.read >= self.header.point_count {
            return Ok(None);
        }
        let bytes = match self.records.as_ref().map(|r| r.recv()) {
            Some(Ok(got)) => got?,
            _ => return Err(Error::point(&self.path, self.read, "the LAS/LAZ reader stopped")),
        };
        let record_len = self.header.record_len as usize;
        let mut cloud = decode_records(&bytes, record_len, &self.header, &self.layout, self.fields);
        self.fields.keep_in(&mut cloud);
        self.read += cloud.len() as u64;
        // The reader may have ended; then the buffer is simply dropped.
        let _ = self.spent.send(bytes);
        Ok(Some(cloud))
    }
}

impl Drop for LasChunks {
    fn drop(&mut self) {
        // Hanging up makes the reading thread's next send fail, and it ends.
        self.records = None;
        if let Some(t) = self.reader.take() {
            let _ = t.join();
        }
    }
}

/// The file's point records, positioned at the first: a LAS file's bytes, or a LAZ file's
/// decompressor (LASzip's chunked ones in parallel; a layered file's for `fields` alone, when
/// its records are the header's); with whether layers are skipped.
fn open_records(
    path: &Path,
    source: BufReader<File>,
    h: &las::Header,
    header: &LasHeader,
    fields: Fields,
) -> Result<(Records, bool)> {
    if !header.compressed {
        return Ok((Records::Las(source), false));
    }
    let raw = h
        .all_vlrs()
        .find(|v| is_laz_vlr(v))
        .ok_or_else(|| Error::format(path, "a LAZ file without its LASzip VLR"))?;
    let vlr = laz::LazVlr::read_from(&raw.data[..])
        .map_err(|e| Error::format(path, format!("invalid LASzip VLR: {e}")))?;
    if vlr.items_size() != header.record_len as u64 {
        return Err(Error::format(
            path,
            format!(
                "the LASzip VLR describes {}-byte points, the header {}-byte ones",
                vlr.items_size(),
                header.record_len
            ),
        ));
    }
    // The VLR's first field names the compressor: 1 LASzip's first, unchunked one; 2 chunks
    // of whole records; 3 chunks of layers (LAZ 1.4, point formats 6–10).
    const POINTWISE: u16 = 1;
    const LAYERED_CHUNKED: u16 = 3;
    let compressor = if raw.data.len() >= 2 {
        le_u16(&raw.data, 0)
    } else {
        0
    };
    let layered = compressor == LAYERED_CHUNKED && fields != Fields::ALL;
    let selection = if layered {
        laz_selection(fields)
    } else {
        laz::DecompressionSelection::all()
    };
    let decoder_failed = || Error::format(path, "the LAZ decoder failed on the chunk table");
    let d: Box<dyn laz::LazDecompressor + Send> = if compressor == POINTWISE {
        Box::new(
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                laz::LasZipDecompressor::new(source, vlr)
            }))
            .map_err(|_| decoder_failed())?
            .map_err(|e| Error::format(path, format!("LAZ: {e}")))?,
        )
    } else {
        Box::new(
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                laz::ParLasZipDecompressor::selective(source, vlr, selection)
            }))
            .map_err(|_| decoder_failed())?
            .map_err(|e| Error::format(path, format!("invalid LAZ chunk table: {e}")))?,
        )
    };
    Ok((Records::Laz(d), layered))
}

/// Starts the thread that fills chunks of at most [`CHUNK_POINTS`] records from `source`, one
/// ahead of the decoder: the channel of chunks, the one that takes buffers back, and the thread.
fn spawn_reader(
    mut source: Records,
    header: &LasHeader,
    path: &Path,
) -> (
    std::sync::mpsc::Receiver<Result<Vec<u8>>>,
    std::sync::mpsc::Sender<Vec<u8>>,
    std::thread::JoinHandle<()>,
) {
    let (send, records) = std::sync::mpsc::sync_channel::<Result<Vec<u8>>>(0);
    let (spent, back) = std::sync::mpsc::channel::<Vec<u8>>();
    let (count, record_len, path) = (header.point_count, header.record_len as usize, path.to_path_buf());
    let thread = std::thread::spawn(move || {
        let mut read = 0u64;
        while read < count {
            let want = (count - read).min(CHUNK_POINTS) as usize;
            let mut bytes = back.try_recv().unwrap_or_default();
            bytes.resize(want * record_len, 0);
            let filled = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| source.fill(&mut bytes)));
            let chunk = match filled {
                Ok(Ok(())) => Ok(bytes),
                Ok(Err(e)) => Err(Error::format(
                    &path,
                    format!("truncated or corrupt point data: read {read} of the {count} points the header promises ({e})"),
                )),
                Err(_) => Err(Error::point(&path, read, "the LAS/LAZ decoder failed (corrupt data?)")),
            };
            let failed = chunk.is_err();
            if send.send(chunk).is_err() || failed {
                return;
            }
            read += want as u64;
        }
    });
    (records, spent, thread)
}

/// Reads the whole file.
pub fn read(path: &Path, progress: &dyn Progress) -> Result<PointCloud> {
    read_with(path, Fields::ALL, progress)
}

/// Reads a LAS/LAZ file for `fields` alone, chunk by chunk, so that the other attributes never
/// fill memory (and a LAZ 1.4 file's layers of them are not even decompressed).
pub fn read_with(path: &Path, fields: Fields, progress: &dyn Progress) -> Result<PointCloud> {
    let mut chunks = LasChunks::open_fields(path, fields)?;
    let total = chunks.header.point_count;
    progress.start(total, "reading");
    let mut cloud: Option<PointCloud> = None;
    while let Some(c) = chunks.next_chunk()? {
        progress.inc(c.len() as u64);
        match cloud.as_mut() {
            None => {
                let mut first = c;
                let more = (total as usize).saturating_sub(first.len());
                first.reserve(more);
                cloud = Some(first);
            }
            Some(acc) => acc.append(&c),
        }
    }
    progress.finish();
    let mut cloud = cloud.unwrap_or_else(|| {
        let mut c = empty_cloud(&chunks.header, &chunks.layout);
        fields.keep_in(&mut c);
        c
    });
    // Set once read: chunks carry none, so that appending them renumbers nothing.
    cloud.scan_origins = chunks.header.scan_origins.clone();
    Ok(cloud)
}

fn empty_cloud(h: &LasHeader, layout: &LasLayout) -> PointCloud {
    decode_records(&[], h.record_len as usize, h, layout, Fields::ALL)
}

/// Decodes raw point records (LAS 1.4 R15 tables 7–16) into columns; without `fields.rest`
/// the colour, NIR, waveform and extra-byte columns are not built (the caller drops the rest).
fn decode_records(
    bytes: &[u8],
    record_len: usize,
    h: &LasHeader,
    layout: &LasLayout,
    fields: Fields,
) -> PointCloud {
    let n = bytes.len() / record_len;
    let f = h.point_format;
    let extended = f >= 6;
    let has_gps = !matches!(f, 0 | 2);
    let rgb_at = match f {
        2 => Some(20),
        3 | 5 => Some(28),
        7 | 8 | 10 => Some(30),
        _ => None,
    }
    .filter(|_| fields.rest);
    let nir_at = match f {
        8 | 10 => Some(36),
        _ => None,
    }
    .filter(|_| fields.rest);
    let wave_at = match f {
        4 => Some(28),
        5 => Some(34),
        9 => Some(30),
        10 => Some(38),
        _ => None,
    }
    .filter(|_| fields.rest);
    let [sx, sy, sz] = h.scale;
    let [ox, oy, oz] = h.offset;
    let mut c = PointCloud {
        x: Vec::with_capacity(n),
        y: Vec::with_capacity(n),
        z: Vec::with_capacity(n),
        ..PointCloud::default()
    };
    let mut intensity = Vec::with_capacity(n);
    let mut ret = Vec::with_capacity(n);
    let mut nret = Vec::with_capacity(n);
    let mut class = Vec::with_capacity(n);
    let mut flags = Vec::with_capacity(n);
    let mut angle = Vec::with_capacity(n);
    let mut user = Vec::with_capacity(n);
    let mut psid = Vec::with_capacity(n);
    let mut gps = Vec::with_capacity(if has_gps { n } else { 0 });
    let mut rgb = Vec::with_capacity(if rgb_at.is_some() { n } else { 0 });
    let mut nir = Vec::with_capacity(if nir_at.is_some() { n } else { 0 });
    let mut wave = Vec::with_capacity(if wave_at.is_some() { n } else { 0 });
    for r in bytes.chunks_exact(record_len) {
        let xi = i32::from_le_bytes(r[0..4].try_into().unwrap());
        let yi = i32::from_le_bytes(r[4..8].try_into().unwrap());
        let zi = i32::from_le_bytes(r[8..12].try_into().unwrap());
        c.x.push(xi as f64 * sx + ox);
        c.y.push(yi as f64 * sy + oy);
        c.z.push(zi as f64 * sz + oz);
        intensity.push(le_u16(r, 12));
        if extended {
            ret.push(r[14] & 0x0f);
            nret.push(r[14] >> 4);
            let b = r[15];
            // synthetic, key, withheld, overlap (bits 0-3), channel (4-5), dir (6), edge (7)
            flags.push((b & 0x0f) | ((b >> 6) & 1) << 4 | ((b >> 7) & 1) << 5 | ((b >> 4) & 3) << 6);
            class.push(r[16]);
            user.push(r[17]);
            angle.push(i16::from_le_bytes([r[18], r[19]]) as f32 * 0.006);
            psid.push(le_u16(r, 20));
            gps.push(le_f64(r, 22));
        } else {
            let b = r[14];
            ret.push(b & 0x07);
            nret.push((b >> 3) & 0x07);
            let cb = r[15];
            class.push(cb & 0x1f);
            flags.push(((cb >> 5) & 0x07) | ((b >> 6) & 1) << 4 | ((b >> 7) & 1) << 5);
            angle.push(r[16] as i8 as f32);
            user.push(r[17]);
            psid.push(le_u16(r, 18));
            if has_gps {
                gps.push(le_f64(r, 20));
            }
        }
        if let Some(o) = rgb_at {
            rgb.push([le_u16(r, o), le_u16(r, o + 2), le_u16(r, o + 4)]);
        }
        if let Some(o) = nir_at {
            nir.push(le_u16(r, o));
        }
        if let Some(o) = wave_at {
            wave.push(r[o..o + 29].try_into().unwrap());
        }
    }
    c.intensity = Some(intensity);
    c.return_number = Some(ret);
    c.number_of_returns = Some(nret);
    c.classification = Some(class);
    c.flags = Some(flags);
    c.scan_angle = Some(angle);
    c.user_data = Some(user);
    c.point_source_id = Some(psid);
    if has_gps {
        c.gps_time = Some(gps);
    }
    if rgb_at.is_some() {
        c.rgb = Some(rgb);
    }
    if nir_at.is_some() {
        c.nir = Some(nir);
    }
    if wave_at.is_some() {
        c.waveform = Some(wave);
    }
    // Extra bytes: described fields first, then anything left over as raw bytes.
    let base = base_record_len(f).unwrap() as usize;
    let mut at = base;
    let mut extras = Vec::new();
    let described = if fields.rest { &h.extra_bytes[..] } else { &[] };
    for d in described {
        if at + d.size > record_len {
            break;
        }
        match d.ty {
            Some(ty) => {
                let (s, o) = (d.scale.unwrap_or(1.0), d.offset.unwrap_or(0.0));
                let values = bytes
                    .chunks_exact(record_len)
                    .map(|r| ty.read_le(&r[at..]) * s + o)
                    .collect();
                extras.push(ExtraColumn {
                    name: d.name.clone(),
                    ty,
                    scale: d.scale,
                    offset: d.offset,
                    description: d.description.clone(),
                    values,
                });
            }
            None => {
                for k in 0..d.size {
                    extras.push(ExtraColumn::new(
                        format!("{}[{k}]", d.name),
                        ScalarType::U8,
                        bytes.chunks_exact(record_len).map(|r| r[at + k] as f64).collect(),
                    ));
                }
            }
        }
        at += d.size;
    }
    for k in (at..record_len).filter(|_| fields.rest) {
        extras.push(ExtraColumn::new(
            format!("extra_byte_{}", k - base),
            ScalarType::U8,
            bytes.chunks_exact(record_len).map(|r| r[k] as f64).collect(),
        ));
    }
    c.extra = extras;
    c.crs = h.crs.clone();
    c.las = Some(layout.clone());
    c
}

/// Options for LAS/LAZ output.
#[derive(Clone, Debug, Default)]
pub struct LasWriteOptions {
    pub compress: bool,
}

/// The point format a cloud needs: the source's when it still holds everything, else the
/// smallest format that carries every column present.
fn choose_format(c: &PointCloud) -> u8 {
    let needs_extended = c
        .classification
        .as_ref()
        .is_some_and(|v| v.iter().any(|&x| x > 31))
        || c.return_number.as_ref().is_some_and(|v| v.iter().any(|&x| x > 7))
        || c.number_of_returns
            .as_ref()
            .is_some_and(|v| v.iter().any(|&x| x > 7))
        || c.flags.as_ref().is_some_and(|v| v.iter().any(|&x| x & 0xc8 != 0));
    let src = c.las.as_ref().map(|l| l.point_format);
    let extended = needs_extended || src.is_some_and(|f| f >= 6);
    let gps = c.gps_time.is_some() || src.is_some_and(|f| !matches!(f, 0 | 2));
    let rgb = c.rgb.is_some();
    let nir = c.nir.is_some();
    let wave = c.waveform.is_some();
    if extended || nir {
        match (rgb || nir, nir, wave) {
            (false, _, false) => 6,
            (true, false, false) => 7,
            (true, true, false) => 8,
            (false, _, true) => 9,
            (true, _, true) => 10,
        }
    } else {
        match (gps, rgb, wave) {
            (false, false, false) => 0,
            (true, false, false) => 1,
            (false, true, false) => 2,
            (true, true, false) => 3,
            (_, false, true) => 4,
            (_, true, true) => 5,
        }
    }
}

/// Scale and offset keeping the source's when they still fit the coordinates in i32, else
/// millimetres with an offset at a round number below the minimum, coarsened tenfold until
/// the extent fits. An extent that would need steps coarser than a metre (over 4 million km)
/// is refused: LAS cannot hold it, and no survey spans it.
fn choose_transform(c: &PointCloud, b: &Bounds) -> std::result::Result<([f64; 3], [f64; 3]), String> {
    let fits = |scale: f64, offset: f64, lo: f64, hi: f64| {
        let a = (lo - offset) / scale;
        let z = (hi - offset) / scale;
        a >= i32::MIN as f64 && z <= i32::MAX as f64
    };
    if let Some(l) = &c.las {
        if b.is_empty() || (0..3).all(|k| fits(l.scale[k], l.offset[k], b.min[k], b.max[k])) {
            return Ok((l.scale, l.offset));
        }
    }
    let mut scale = [0.001; 3];
    let mut offset = [0.0; 3];
    if !b.is_empty() {
        for k in 0..3 {
            offset[k] = (b.min[k] / 1000.0).floor() * 1000.0;
            while !fits(scale[k], offset[k], b.min[k], b.max[k]) {
                scale[k] *= 10.0;
                if scale[k] > 1.0 {
                    return Err(format!(
                        "the points span {:.3e} m along {} ({:.3e} to {:.3e}): a LAS file cannot hold that extent to a metre; crop the cloud",
                        b.max[k] - b.min[k],
                        ["x", "y", "z"][k],
                        b.min[k],
                        b.max[k]
                    ));
                }
            }
        }
    }
    Ok((scale, offset))
}

fn extra_bytes_vlr(extra: &[ExtraColumn]) -> las::Vlr {
    let mut data = Vec::with_capacity(192 * extra.len());
    for c in extra {
        let mut d = [0u8; 192];
        d[2] = c.ty.las_code();
        let mut options = 0u8;
        let name = c.name.as_bytes();
        d[4..4 + name.len().min(32)].copy_from_slice(&name[..name.len().min(32)]);
        if let Some(s) = c.scale {
            options |= 0x08;
            d[112..120].copy_from_slice(&s.to_le_bytes());
        }
        if let Some(o) = c.offset {
            options |= 0x10;
            d[136..144].copy_from_slice(&o.to_le_bytes());
        }
        d[3] = options;
        let desc = c.description.as_bytes();
        d[160..160 + desc.len().min(32)].copy_from_slice(&desc[..desc.len().min(32)]);
        data.extend_from_slice(&d);
    }
    las::Vlr {
        user_id: "LASF_Spec".into(),
        record_id: 4,
        description: "extra bytes".into(),
        data,
    }
}

/// A GeoTIFF GeoKeyDirectory VLR naming an EPSG code (for CRSs that came without LAS VLRs).
fn geokeys_vlr(epsg: u32, vertical: Option<u32>) -> las::Vlr {
    let geographic = (4000..5000).contains(&epsg);
    let mut keys: Vec<[u16; 4]> = vec![
        [1024, 0, 1, if geographic { 2 } else { 1 }], // GTModelTypeGeoKey
        [1025, 0, 1, 1],                              // GTRasterTypeGeoKey: PixelIsArea
        [if geographic { 2048 } else { 3072 }, 0, 1, epsg.min(65535) as u16],
    ];
    if let Some(v) = vertical {
        keys.push([4096, 0, 1, v.min(65535) as u16]);
    }
    let mut data = Vec::new();
    for v in [1u16, 1, 0, keys.len() as u16] {
        data.extend_from_slice(&v.to_le_bytes());
    }
    for k in &keys {
        for v in k {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    las::Vlr {
        user_id: "LASF_Projection".into(),
        record_id: 34735,
        description: "GeoKeyDirectoryTag".into(),
        data,
    }
}

fn to_las_vlr(v: &RawVlr) -> las::Vlr {
    las::Vlr {
        user_id: v.user_id.clone(),
        record_id: v.record_id,
        description: v.description.clone(),
        data: v.data.clone(),
    }
}

/// Writes a cloud as LAS or LAZ into `file` (which the caller commits).
pub fn write(
    cloud: &PointCloud,
    file: File,
    path: &Path,
    opts: &LasWriteOptions,
    progress: &dyn Progress,
) -> Result<()> {
    let err = |e: las::Error| Error::format(path, format!("LAS writer: {e}"));
    let bounds = cloud.bounds();
    let format = choose_format(cloud);
    let (scale, offset) = choose_transform(cloud, &bounds).map_err(|e| Error::format(path, e))?;
    let mut version = cloud.las.as_ref().map(|l| l.version).unwrap_or((1, 2));
    let min_minor = match format {
        0..=3 => 0,
        4 | 5 => 3,
        _ => 4,
    };
    if version.1 < min_minor {
        version.1 = min_minor;
    }
    // Before 1.4 the header counts only returns 1–5.
    if cloud
        .return_number
        .as_ref()
        .is_some_and(|v| v.iter().any(|&r| r > 5))
    {
        version.1 = 4;
    }
    let mut has_wkt = false;
    let mut b = las::Builder::from((version.0, version.1));
    let mut pf = las::point::Format::new(format).map_err(err)?;
    let extra_len: usize = cloud.extra.iter().map(|c| c.ty.size()).sum();
    pf.extra_bytes = extra_len as u16;
    pf.is_compressed = opts.compress;
    b.point_format = pf;
    b.transforms = las::Vector {
        x: las::Transform {
            scale: scale[0],
            offset: offset[0],
        },
        y: las::Transform {
            scale: scale[1],
            offset: offset[1],
        },
        z: las::Transform {
            scale: scale[2],
            offset: offset[2],
        },
    };
    b.generating_software = format!("cambium {}", env!("CARGO_PKG_VERSION"));
    if let Some(l) = &cloud.las {
        b.system_identifier = l.system_identifier.clone();
        b.file_source_id = l.file_source_id;
        b.gps_time_type = if l.gps_time_standard {
            las::GpsTimeType::Standard
        } else {
            las::GpsTimeType::Week
        };
        b.vlrs.extend(l.other_vlrs.iter().map(to_las_vlr));
    } else {
        b.system_identifier = "cambium".into();
    }
    if let Some(crs) = &cloud.crs {
        if !crs.las_vlrs.is_empty() {
            for v in &crs.las_vlrs {
                if v.user_id == "LASF_Projection" && v.record_id == 2112 {
                    has_wkt = true;
                }
                b.vlrs.push(to_las_vlr(v));
            }
        } else if let Some(e) = crs.epsg {
            b.vlrs.push(geokeys_vlr(e, crs.vertical_epsg));
        } else if let Some(w) = &crs.wkt {
            has_wkt = true;
            let mut data = w.as_bytes().to_vec();
            data.push(0);
            b.vlrs.push(las::Vlr {
                user_id: "LASF_Projection".into(),
                record_id: 2112,
                description: "OGC WKT".into(),
                data,
            });
        }
    }
    b.has_wkt_crs = has_wkt && version.1 >= 4;
    if !cloud.extra.is_empty() {
        b.vlrs.push(extra_bytes_vlr(&cloud.extra));
    }
    // A VLR holds at most 65535 bytes: 2730 origins.
    match cloud.scan_origins.len() {
        0 => {}
        n if n <= 2730 => b.vlrs.push(scan_origins_vlr(&cloud.scan_origins)),
        n => tracing::warn!(
            "{}: {n} scan origins are more than a LAS VLR holds: not written",
            path.display()
        ),
    }
    let header = b.into_header().map_err(err)?;
    let mut writer = las::Writer::new(BufWriter::with_capacity(1 << 20, file), header).map_err(err)?;
    let record_len = base_record_len(format).unwrap() as usize + extra_len;
    let n = cloud.len();
    progress.start(n as u64, "writing");
    let inv = [1.0 / scale[0], 1.0 / scale[1], 1.0 / scale[2]];
    let mut body = || -> Result<()> {
        let mut start = 0usize;
        while start < n {
            let end = (start + CHUNK_POINTS as usize).min(n);
            let mut bytes = Vec::with_capacity((end - start) * record_len);
            for i in start..end {
                encode_record(cloud, i, format, &scale, &offset, &inv, &mut bytes)
                    .map_err(|m| Error::point(path, i as u64, m))?;
            }
            debug_assert_eq!(bytes.len(), (end - start) * record_len);
            let pd = las::PointDataBuilder::new()
                .for_header(writer.header())
                .build_from_bytes(bytes)
                .map_err(err)?;
            writer.write_points(&pd).map_err(err)?;
            progress.inc((end - start) as u64);
            start = end;
        }
        writer.close().map_err(err)
    };
    let result = body();
    if result.is_err() {
        // las::Writer closes itself on drop and panics if that fails: the output is discarded
        // anyway (the temporary file is removed), so skip its destructor.
        std::mem::forget(writer);
    }
    result?;
    progress.finish();
    Ok(())
}

fn encode_record(
    c: &PointCloud,
    i: usize,
    format: u8,
    scale: &[f64; 3],
    offset: &[f64; 3],
    inv: &[f64; 3],
    out: &mut Vec<u8>,
) -> std::result::Result<(), String> {
    let p = [c.x[i], c.y[i], c.z[i]];
    for k in 0..3 {
        if !p[k].is_finite() {
            return Err(format!("coordinate {} is {}", ["x", "y", "z"][k], p[k]));
        }
        let v = ((p[k] - offset[k]) * inv[k]).round();
        if v < i32::MIN as f64 || v > i32::MAX as f64 {
            return Err(format!(
                "coordinate {} = {} does not fit LAS with scale {} and offset {}",
                ["x", "y", "z"][k],
                p[k],
                scale[k],
                offset[k]
            ));
        }
        out.extend_from_slice(&(v as i32).to_le_bytes());
    }
    let get = |v: &Option<Vec<u8>>| v.as_ref().map_or(0, |v| v[i]);
    out.extend_from_slice(&c.intensity.as_ref().map_or(0, |v| v[i]).to_le_bytes());
    let ret = c.return_number.as_ref().map_or(1, |v| v[i]);
    let nret = c.number_of_returns.as_ref().map_or(1, |v| v[i]);
    let flags = get(&c.flags);
    let class = c.classification.as_ref().map_or(1, |v| v[i]);
    let angle = c.scan_angle.as_ref().map_or(0.0, |v| v[i]);
    let user = get(&c.user_data);
    let psid = c.point_source_id.as_ref().map_or(0, |v| v[i]);
    let gps = c.gps_time.as_ref().map_or(0.0, |v| v[i]);
    if format >= 6 {
        out.push((ret & 0x0f) | (nret & 0x0f) << 4);
        out.push(
            (flags & 0x0f) | ((flags >> 6) & 3) << 4 | ((flags >> 4) & 1) << 6 | ((flags >> 5) & 1) << 7,
        );
        out.push(class);
        out.push(user);
        out.extend_from_slice(&((angle / 0.006).round().clamp(-30000.0, 30000.0) as i16).to_le_bytes());
        out.extend_from_slice(&psid.to_le_bytes());
        out.extend_from_slice(&gps.to_le_bytes());
    } else {
        out.push((ret & 0x07) | (nret & 0x07) << 3 | ((flags >> 4) & 1) << 6 | ((flags >> 5) & 1) << 7);
        out.push((class & 0x1f) | (flags & 0x07) << 5);
        out.push(angle.round().clamp(-128.0, 127.0) as i8 as u8);
        out.push(user);
        out.extend_from_slice(&psid.to_le_bytes());
        if !matches!(format, 0 | 2) {
            out.extend_from_slice(&gps.to_le_bytes());
        }
    }
    let rgb = c.rgb.as_ref().map_or([0; 3], |v| v[i]);
    let wave = c.waveform.as_ref().map_or([0u8; 29], |v| v[i]);
    match format {
        2 | 3 | 7 => rgb.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
        4 | 9 => out.extend_from_slice(&wave),
        5 => {
            rgb.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
            out.extend_from_slice(&wave);
        }
        8 | 10 => {
            rgb.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
            out.extend_from_slice(&c.nir.as_ref().map_or(0, |v| v[i]).to_le_bytes());
            if format == 10 {
                out.extend_from_slice(&wave);
            }
        }
        _ => {}
    }
    for col in &c.extra {
        let v = (col.values[i] - col.offset.unwrap_or(0.0)) / col.scale.unwrap_or(1.0);
        col.ty.write_le(v, out);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsg_of_wkt_is_the_outer_authority() {
        let wkt = r#"PROJCS["RGF93 / Lambert-93",GEOGCS["RGF93",DATUM["x",SPHEROID["GRS 1980",6378137,298.257222101,AUTHORITY["EPSG","7019"]],AUTHORITY["EPSG","6171"]],AUTHORITY["EPSG","4171"]],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AUTHORITY["EPSG","2154"]]"#;
        assert_eq!(epsg_from_wkt(wkt), Some(2154));
        assert_eq!(epsg_from_wkt(r#"PROJCRS["x",ID["EPSG",32631]]"#), Some(32631));
        assert_eq!(epsg_from_wkt("LOCAL_CS[\"x\"]"), None);
    }

    #[test]
    fn formats_are_chosen_from_columns() {
        let mut c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0]]);
        assert_eq!(choose_format(&c), 0);
        c.gps_time = Some(vec![1.0]);
        assert_eq!(choose_format(&c), 1);
        c.rgb = Some(vec![[1, 2, 3]]);
        assert_eq!(choose_format(&c), 3);
        c.classification = Some(vec![40]);
        assert_eq!(choose_format(&c), 7);
        c.nir = Some(vec![9]);
        assert_eq!(choose_format(&c), 8);
    }

    #[test]
    fn scan_origins_survive_round_trips_once() {
        let d = tempfile::tempdir().unwrap();
        let mut c = PointCloud::from_xyz(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        c.point_source_id = Some(vec![1, 2]);
        c.scan_origins = vec![[0.5, -1.25, 1.5], [10.0, 20.0, 1.75]];
        let (a, b) = (d.path().join("a.laz"), d.path().join("b.las"));
        crate::io::write_path(&c, &a).unwrap();
        let back = crate::io::read_path(&a).unwrap();
        assert_eq!(back.scan_origins, c.scan_origins);
        // Written again from what was read: still one VLR, not a copy kept among the others.
        crate::io::write_path(&back, &b).unwrap();
        let again = crate::io::read_path(&b).unwrap();
        assert_eq!(again.scan_origins, c.scan_origins);
        assert!(again
            .las
            .unwrap()
            .other_vlrs
            .iter()
            .all(|v| v.user_id != "cambium"));
        assert!(crate::io::read_path(&a)
            .unwrap()
            .las
            .unwrap()
            .other_vlrs
            .is_empty());
    }

    /// Every chunk of `path` read for `fields`, appended.
    fn read_fields(path: &Path, fields: Fields) -> (PointCloud, bool) {
        let mut chunks = LasChunks::open_fields(path, fields).unwrap();
        let skips = chunks.skips_layers();
        let mut all: Option<PointCloud> = None;
        while let Some(c) = chunks.next_chunk().unwrap() {
            match all.as_mut() {
                None => all = Some(c),
                Some(a) => a.append(&c),
            }
        }
        (all.unwrap(), skips)
    }

    #[test]
    fn a_layered_laz_is_read_for_the_fields_asked_and_nothing_else() {
        // Over a million points: two of the reader's chunks, many of LASzip's; point format 7
        // (classes above 31, colour), with intensity, GPS time and an extra column.
        let n = CHUNK_POINTS as usize + 70_001;
        let f = |i: usize, k: usize| ((i * 7919 + k * 104_729) % 100_003) as f64;
        let mut c = PointCloud::from_xyz(
            &(0..n)
                .map(|i| [f(i, 1) * 0.01, f(i, 2) * 0.01, f(i, 3) * 0.001])
                .collect::<Vec<_>>(),
        );
        c.classification = Some((0..n).map(|i| (i % 40) as u8).collect());
        c.intensity = Some((0..n).map(|i| (i % 65_000) as u16).collect());
        c.gps_time = Some((0..n).map(|i| 1e5 + i as f64 * 1e-4).collect());
        c.return_number = Some((0..n).map(|i| 1 + (i % 3) as u8).collect());
        c.number_of_returns = Some(vec![3; n]);
        c.rgb = Some((0..n).map(|i| [i as u16, 2, 3]).collect());
        c.extra = vec![ExtraColumn::new(
            "w",
            ScalarType::U16,
            (0..n).map(|i| (i % 9) as f64).collect(),
        )];
        let d = tempfile::tempdir().unwrap();
        let (laz, las) = (d.path().join("p.laz"), d.path().join("p.las"));
        crate::io::write_path(&c, &laz).unwrap();
        crate::io::write_path(&c, &las).unwrap();
        let (full, skipped) = read_fields(&laz, Fields::ALL);
        assert!(!skipped);
        assert_eq!(full.las.as_ref().unwrap().point_format, 7);
        let classes = Fields {
            classification: true,
            ..Fields::XYZ_RETURNS
        };
        let minimal = Fields {
            intensity: true,
            gps_time: true,
            ..Fields::XYZ_RETURNS
        };
        for fields in [Fields::XYZ_RETURNS, classes, minimal] {
            for (path, layered) in [(&laz, true), (&las, false)] {
                let (got, skipped) = read_fields(path, fields);
                assert_eq!(skipped, layered, "{fields:?} {}", path.display());
                assert_eq!((&got.x, &got.y, &got.z), (&full.x, &full.y, &full.z));
                assert_eq!(got.return_number, full.return_number);
                assert_eq!(got.number_of_returns, full.number_of_returns);
                let pick = |on: bool, v: &Option<Vec<u8>>| if on { v.clone() } else { None };
                assert_eq!(
                    got.classification,
                    pick(fields.classification, &full.classification)
                );
                assert_eq!(got.intensity, full.intensity.clone().filter(|_| fields.intensity));
                assert_eq!(got.gps_time, full.gps_time.clone().filter(|_| fields.gps_time));
                assert!(got.rgb.is_none() && got.flags.is_none() && got.extra.is_empty());
            }
        }
        // The whole read keeps everything, both ways.
        let (whole, _) = read_fields(&las, Fields::ALL);
        assert_eq!(whole.rgb, full.rgb);
        assert_eq!(whole.extra, full.extra);
        assert_eq!(full.classification, c.classification);
        // A reader left after one chunk, or before any, stops its reading thread on drop.
        for stop_after in [0, 1] {
            let mut r = LasChunks::open(&laz).unwrap();
            for _ in 0..stop_after {
                assert!(r.next_chunk().unwrap().is_some());
            }
        }
        // Cut short (the chunk table, at the end, lost) or with a chunk's bytes damaged: an
        // error naming the file, not a panic.
        let bytes = std::fs::read(&laz).unwrap();
        let cut = d.path().join("cut.laz");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let mut damaged = bytes.clone();
        let mid = bytes.len() / 3;
        damaged[mid..mid + 4096].iter_mut().for_each(|b| *b = !*b);
        let bad = d.path().join("bad.laz");
        std::fs::write(&bad, &damaged).unwrap();
        for path in [&cut, &bad] {
            let read = LasChunks::open_fields(path, Fields::XYZ_RETURNS).and_then(|mut r| {
                while r.next_chunk()?.is_some() {}
                Ok(())
            });
            if let Err(e) = read {
                assert!(e.to_string().contains(&*path.to_string_lossy()), "{e}");
            } else {
                assert!(path == &bad, "a file cut in half read without error");
            }
        }
    }

    #[test]
    fn transform_grows_scale_for_huge_extents() {
        let c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1e8, 1.0, 1.0]]);
        let (s, _) = choose_transform(&c, &c.bounds()).unwrap();
        assert!(s[0] >= 0.01 && s[1] == 0.001);
        // Beyond what LAS can hold to a metre: refused, naming the axis.
        let c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1.0, 1e300, 1.0]]);
        let e = choose_transform(&c, &c.bounds()).unwrap_err();
        assert!(e.contains("along y"), "{e}");
    }
}
