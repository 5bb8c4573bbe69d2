//! PCD, the Point Cloud Library's format, which SLAM systems (LIO-SAM, FAST-LIO and others)
//! save their maps in: `DATA ascii`, `binary` and `binary_compressed` (LZF), fields of any
//! type and size. `x y z` are the coordinates; `intensity` becomes the LAS intensity when it
//! holds whole numbers 0–65535, `rgb`/`rgba` (packed in 4 bytes) the colour; every other
//! field is kept as a named extra column (a field of several elements as `name_1`…; one named as
//! a LAS attribute but not fit for it, such as a fractional intensity, as `name_raw`).
//! Points with a NaN coordinate — the holes of an organised cloud — are left out.

use super::error::{Error, Result};
use super::Progress;
use crate::cloud::{ExtraColumn, PointCloud, ScalarType};
use std::path::Path;

/// The most points read from one file (checked against the file's size before allocating).
const MAX_POINTS: u64 = 2_000_000_000;

/// How the points follow the header.
#[derive(Clone, Copy)]
enum Data {
    Ascii,
    /// Point after point.
    Binary,
    /// LZF of field after field.
    Compressed,
}

#[derive(Clone, Debug)]
struct Field {
    name: String,
    size: usize,
    /// 'I', 'U' or 'F'.
    kind: u8,
    count: usize,
}

impl Field {
    fn decode(&self, b: &[u8]) -> f64 {
        let le = |n: usize| {
            let mut a = [0u8; 8];
            a[..n].copy_from_slice(&b[..n]);
            a
        };
        match (self.kind, self.size) {
            (b'F', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            (b'F', 8) => f64::from_le_bytes(le(8)),
            (b'U', n) => u64::from_le_bytes(le(n)) as f64,
            (b'I', n) => {
                let v = u64::from_le_bytes(le(n));
                let shift = 64 - 8 * n as u32;
                (((v << shift) as i64) >> shift) as f64
            }
            _ => f64::NAN,
        }
    }
}

/// Whether the file starts like a PCD header.
pub(crate) fn looks_like_pcd(head: &[u8]) -> bool {
    head.starts_with(b"# .PCD") || head.starts_with(b"VERSION")
}

pub fn read(path: &Path, progress: &dyn Progress) -> Result<PointCloud> {
    let data = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |line: u64, msg: String| Error::line(path, line, msg);
    // The header: text lines up to and including DATA.
    let (mut fields, mut sizes, mut kinds, mut counts) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut width, mut height, mut points) = (None::<u64>, 1u64, None::<u64>);
    let mut pos = 0usize;
    let mut line_no = 0u64;
    let mut mode = None;
    while mode.is_none() {
        let Some(end) = data[pos..].iter().position(|&b| b == b'\n') else {
            return Err(Error::format(path, "PCD header without a DATA line"));
        };
        line_no += 1;
        let line = std::str::from_utf8(&data[pos..pos + end])
            .map_err(|_| bad(line_no, "the PCD header is not text".into()))?
            .trim();
        pos += end + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or("").to_ascii_uppercase();
        let rest: Vec<&str> = it.collect();
        let number = |s: &str| {
            s.parse::<u64>()
                .map_err(|_| bad(line_no, format!("{key}: '{s}' is not a count")))
        };
        match key.as_str() {
            "FIELDS" | "COLUMNS" => fields = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => sizes = rest.iter().map(|s| number(s)).collect::<Result<Vec<_>>>()?,
            "TYPE" => {
                kinds = rest
                    .iter()
                    .map(|s| s.as_bytes().first().copied().unwrap_or(b'?'))
                    .collect()
            }
            "COUNT" => counts = rest.iter().map(|s| number(s)).collect::<Result<Vec<_>>>()?,
            "WIDTH" => width = Some(number(rest.first().unwrap_or(&""))?),
            "HEIGHT" => height = number(rest.first().unwrap_or(&""))?,
            "POINTS" => points = Some(number(rest.first().unwrap_or(&""))?),
            "DATA" => mode = Some(rest.first().unwrap_or(&"").to_ascii_lowercase()),
            _ => {} // VERSION, VIEWPOINT
        }
    }
    let mode = mode.unwrap_or_default();
    let layout = match mode.as_str() {
        "ascii" => Data::Ascii,
        "binary" => Data::Binary,
        "binary_compressed" => Data::Compressed,
        _ => {
            return Err(Error::unsupported(
                path,
                format!("PCD DATA '{mode}' (cambium reads ascii, binary and binary_compressed)"),
            ))
        }
    };
    if counts.is_empty() {
        counts = vec![1; fields.len()];
    }
    if fields.is_empty()
        || sizes.len() != fields.len()
        || kinds.len() != fields.len()
        || counts.len() != fields.len()
    {
        return Err(Error::format(
            path,
            format!(
                "PCD header: {} FIELDS but {} SIZE, {} TYPE and {} COUNT entries",
                fields.len(),
                sizes.len(),
                kinds.len(),
                counts.len()
            ),
        ));
    }
    let fields: Vec<Field> = (0..fields.len())
        .map(|k| Field {
            name: fields[k].clone(),
            size: sizes[k] as usize,
            kind: kinds[k].to_ascii_uppercase(),
            count: counts[k] as usize,
        })
        .collect();
    if let Some(f) = fields.iter().find(|f| {
        !matches!((f.kind, f.size), (b'F', 4 | 8) | (b'I' | b'U', 1 | 2 | 4 | 8))
            || f.count == 0
            || f.count > 1 << 16
    }) {
        return Err(Error::format(
            path,
            format!(
                "PCD field '{}': TYPE {} SIZE {} COUNT {} is not a PCD type",
                f.name, f.kind as char, f.size, f.count
            ),
        ));
    }
    let n = points.unwrap_or(width.unwrap_or(0).saturating_mul(height));
    let record: usize = fields.iter().map(|f| f.size * f.count).sum();
    let body = &data[pos..];
    // Refuse a count the file cannot hold (LZF can at best shrink 32 bytes to about one).
    let room = match layout {
        Data::Binary => body.len() as u64 / record as u64,
        Data::Compressed => (body.len() as u64).saturating_mul(40) / record as u64,
        Data::Ascii => body.len() as u64 / 2,
    };
    if n > room || n > MAX_POINTS {
        return Err(Error::format(
            path,
            format!(
                "the PCD header promises {n} points, impossible in {} bytes of {mode} data: refusing to read",
                body.len()
            ),
        ));
    }
    let n = n as usize;
    // Columns, one per field element.
    let names: Vec<String> = fields
        .iter()
        .flat_map(|f| {
            (0..f.count).map(move |k| {
                if f.count == 1 {
                    f.name.clone()
                } else {
                    format!("{}_{}", f.name, k + 1)
                }
            })
        })
        .collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::with_capacity(n); names.len()];
    let elements: Vec<&Field> = fields
        .iter()
        .flat_map(|f| std::iter::repeat_n(f, f.count))
        .collect();
    // Packed colour must keep its bits, not pass through a float's value.
    let packed: Vec<bool> = names
        .iter()
        .zip(&elements)
        .map(|(nm, f)| matches!(nm.to_ascii_lowercase().as_str(), "rgb" | "rgba") && f.size == 4)
        .collect();
    let raw32 = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64;
    progress.start(n as u64, "reading PCD");
    match layout {
        Data::Ascii => {
            let text =
                std::str::from_utf8(body).map_err(|_| Error::format(path, "PCD ascii data is not text"))?;
            let mut ln = line_no;
            for l in text.lines() {
                ln += 1;
                let t = l.trim();
                if t.is_empty() {
                    continue;
                }
                if cols[0].len() == n {
                    return Err(bad(ln, format!("more points than the header's {n}")));
                }
                let toks: Vec<&str> = t.split_whitespace().collect();
                if toks.len() != names.len() {
                    return Err(bad(
                        ln,
                        format!("{} values, the header's fields need {}", toks.len(), names.len()),
                    ));
                }
                for (k, tok) in toks.iter().enumerate() {
                    let v: Option<f64> = if packed[k] {
                        // PCL writes packed colour as an integer, older writers as the float
                        // with those bits.
                        tok.parse::<u32>()
                            .ok()
                            .map(f64::from)
                            .or_else(|| tok.parse::<f32>().ok().map(|f| f.to_bits() as f64))
                    } else {
                        tok.parse::<f64>().ok()
                    };
                    cols[k].push(v.ok_or_else(|| {
                        bad(ln, format!("'{tok}' in field '{}' is not a number", names[k]))
                    })?);
                }
            }
            if cols[0].len() != n {
                return Err(Error::format(
                    path,
                    format!(
                        "truncated: the header promises {n} points, the data holds {}",
                        cols[0].len()
                    ),
                ));
            }
        }
        Data::Binary => {
            for i in 0..n {
                let rec = &body[i * record..(i + 1) * record];
                let mut o = 0;
                for (k, f) in elements.iter().enumerate() {
                    let b = &rec[o..o + f.size];
                    cols[k].push(if packed[k] { raw32(b) } else { f.decode(b) });
                    o += f.size;
                }
            }
        }
        Data::Compressed => {
            if body.len() < 8 {
                return Err(Error::format(
                    path,
                    "truncated: binary_compressed data without its sizes",
                ));
            }
            let packed_len = u32::from_le_bytes([body[0], body[1], body[2], body[3]]) as usize;
            let plain_len = u32::from_le_bytes([body[4], body[5], body[6], body[7]]) as usize;
            if plain_len != n * record || packed_len > body.len() - 8 {
                return Err(Error::format(
                    path,
                    format!("binary_compressed sizes ({packed_len} → {plain_len} bytes) do not match {n} points of {record} bytes in a {}-byte body", body.len()),
                ));
            }
            let plain = lzf_decompress(&body[8..8 + packed_len], plain_len)
                .map_err(|e| Error::format(path, format!("binary_compressed data: {e}")))?;
            // Field by field: every point's first element, then every point's second…
            let mut o = 0;
            for (k, f) in elements.iter().enumerate() {
                for i in 0..n {
                    let b = &plain[o + i * f.size..o + (i + 1) * f.size];
                    cols[k].push(if packed[k] { raw32(b) } else { f.decode(b) });
                }
                o += n * f.size;
            }
        }
    }
    progress.inc(n as u64);
    progress.finish();
    let find = |name: &str| names.iter().position(|c| c.eq_ignore_ascii_case(name));
    let (Some(ix), Some(iy), Some(iz)) = (find("x"), find("y"), find("z")) else {
        return Err(Error::format(
            path,
            format!("PCD fields {} lack x, y or z", names.join(" ")),
        ));
    };
    let keep: Vec<usize> = (0..n)
        .filter(|&i| cols[ix][i].is_finite() && cols[iy][i].is_finite() && cols[iz][i].is_finite())
        .collect();
    if keep.len() < n {
        tracing::info!(
            "{}: {} points with a NaN coordinate (an organised cloud's holes) left out",
            path.display(),
            n - keep.len()
        );
    }
    let pick = |k: usize| keep.iter().map(|&i| cols[k][i]).collect::<Vec<f64>>();
    let mut c = PointCloud {
        x: pick(ix),
        y: pick(iy),
        z: pick(iz),
        ..PointCloud::default()
    };
    for (k, name) in names.iter().enumerate() {
        if k == ix || k == iy || k == iz {
            continue;
        }
        let v = pick(k);
        match name.to_ascii_lowercase().as_str() {
            "intensity" if v.iter().all(|x| x.fract() == 0.0 && (0.0..=65535.0).contains(x)) => {
                c.intensity = Some(v.iter().map(|&x| x as u16).collect());
            }
            "rgb" | "rgba" if packed[k] => {
                let byte = |x: f64, s: u32| (((x as u32) >> s) & 0xff) as u16 * 257;
                c.rgb = Some(v.iter().map(|&x| [byte(x, 16), byte(x, 8), byte(x, 0)]).collect());
            }
            _ => {
                // A field named as a LAS attribute but not taken as one (a fractional
                // intensity, a class field) is renamed: it would shadow the attribute in
                // other readers.
                let kept = match super::ply::standard_target(name) {
                    Some(_) => {
                        let kept = format!("{name}_raw");
                        tracing::warn!(
                            "{}: field '{name}' is not read as the LAS attribute (intensity must be whole numbers 0–65535, colour packed rgb): kept as the extra column '{kept}'",
                            path.display()
                        );
                        kept
                    }
                    None => name.clone(),
                };
                c.extra.push(ExtraColumn::new(kept, ScalarType::F64, v))
            }
        }
    }
    Ok(c)
}

/// LZF decompression (Lehmann's liblzf format, which PCL uses): a control byte below 32 starts
/// a run of that many plus one literal bytes; any other holds a back reference's length (its
/// top 3 bits, 7 meaning "add the next byte") and the high bits of its distance.
fn lzf_decompress(input: &[u8], out_len: usize) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(out_len);
    let mut i = 0;
    let short = || "the compressed stream ends early".to_string();
    while i < input.len() {
        let ctrl = input[i] as usize;
        i += 1;
        if ctrl < 32 {
            let run = ctrl + 1;
            let lit = input.get(i..i + run).ok_or_else(short)?;
            out.extend_from_slice(lit);
            i += run;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input.get(i).ok_or_else(short)? as usize;
                i += 1;
            }
            let back = ((ctrl & 0x1f) << 8) + *input.get(i).ok_or_else(short)? as usize + 1;
            i += 1;
            if back > out.len() {
                return Err(format!("a back reference {back} bytes behind the start"));
            }
            let from = out.len() - back;
            for k in 0..len + 2 {
                let b = out[from + k];
                out.push(b);
            }
        }
        if out.len() > out_len {
            return Err(format!("decompresses to more than the {out_len} bytes announced"));
        }
    }
    if out.len() != out_len {
        return Err(format!(
            "decompresses to {} bytes, {out_len} announced",
            out.len()
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::NoProgress;

    fn header(fields: &str, size: &str, ty: &str, n: usize, data: &str) -> String {
        format!(
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {ty}\nCOUNT {}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n",
            vec!["1"; fields.split(' ').count()].join(" ")
        )
    }

    fn file(bytes: &[u8]) -> tempfile::NamedTempFile {
        use std::io::Write;
        let mut f = tempfile::Builder::new().suffix(".pcd").tempfile().unwrap();
        f.write_all(bytes).unwrap();
        f
    }

    /// Three points, the second a hole; x y z as f32, intensity f32, ring u16, rgb packed.
    fn points() -> Vec<([f32; 4], u16, u32)> {
        vec![
            ([1.5, -2.0, 3.25, 12.0], 3, 0x00ff8000),
            ([f32::NAN, f32::NAN, f32::NAN, 0.0], 0, 0),
            ([4.0, 5.0, 6.0, 7.0], 9, 0x000000ff),
        ]
    }

    fn check(c: &PointCloud) {
        assert_eq!(c.len(), 2);
        assert_eq!((c.x[0], c.y[0], c.z[0]), (1.5, -2.0, 3.25));
        assert_eq!(c.intensity, Some(vec![12, 7]));
        assert_eq!(c.extra("ring").unwrap().values, vec![3.0, 9.0]);
        assert_eq!(c.rgb.as_ref().unwrap()[0], [255 * 257, 128 * 257, 0]);
        assert_eq!(c.rgb.as_ref().unwrap()[1], [0, 0, 255 * 257]);
    }

    #[test]
    fn ascii_binary_and_compressed_give_the_same_cloud() {
        let h = |data| header("x y z intensity ring rgb", "4 4 4 4 2 4", "F F F F U F", 3, data);
        let mut ascii = h("ascii");
        for (p, ring, rgb) in points() {
            let c = f32::from_bits(rgb);
            ascii.push_str(
                &format!("{} {} {} {} {ring} {c:e}\n", p[0], p[1], p[2], p[3]).replace("NaN", "nan"),
            );
        }
        let mut binary = h("binary").into_bytes();
        let mut columns: Vec<Vec<u8>> = vec![Vec::new(); 6];
        for (p, ring, rgb) in points() {
            for (k, v) in p.iter().enumerate() {
                binary.extend_from_slice(&v.to_le_bytes());
                columns[k].extend_from_slice(&v.to_le_bytes());
            }
            binary.extend_from_slice(&ring.to_le_bytes());
            binary.extend_from_slice(&rgb.to_le_bytes());
            columns[4].extend_from_slice(&ring.to_le_bytes());
            columns[5].extend_from_slice(&rgb.to_le_bytes());
        }
        // Stored as literal runs (at most 32 bytes each): valid LZF.
        let plain: Vec<u8> = columns.concat();
        let mut lzf = Vec::new();
        for chunk in plain.chunks(32) {
            lzf.push(chunk.len() as u8 - 1);
            lzf.extend_from_slice(chunk);
        }
        let mut compressed = h("binary_compressed").into_bytes();
        compressed.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
        compressed.extend_from_slice(&(plain.len() as u32).to_le_bytes());
        compressed.extend_from_slice(&lzf);
        for bytes in [ascii.into_bytes(), binary, compressed] {
            let f = file(&bytes);
            assert_eq!(crate::io::detect(f.path()).unwrap(), crate::io::Format::Pcd);
            check(&crate::io::read_path(f.path()).unwrap());
        }
    }

    #[test]
    fn a_fractional_intensity_is_kept_renamed() {
        let text = format!(
            "{}1 2 3 0.5\n",
            header("x y z intensity", "4 4 4 4", "F F F F", 1, "ascii")
        );
        let c = read(file(text.as_bytes()).path(), &NoProgress).unwrap();
        assert_eq!(c.intensity, None);
        assert_eq!(c.extra("intensity_raw").unwrap().values, vec![0.5]);
    }

    #[test]
    fn lzf_back_references_and_bad_streams() {
        // "abc" then a reference 3 back, 6 long: "abcabcabc".
        let s = [2, b'a', b'b', b'c', (4 << 5) as u8, 2];
        assert_eq!(lzf_decompress(&s, 9).unwrap(), b"abcabcabc");
        assert!(lzf_decompress(&s, 8).is_err());
        assert!(lzf_decompress(&[(1 << 5) as u8, 0], 3)
            .unwrap_err()
            .contains("behind"));
        assert!(lzf_decompress(&[5, b'a'], 6).unwrap_err().contains("early"));
    }

    #[test]
    fn bad_headers_and_sizes_are_errors_naming_the_file() {
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (
                b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n1 2 3\n".to_vec(),
                "SIZE",
            ),
            (
                header("x y z", "4 4 4", "F F F", 1_000_000, "binary").into_bytes(),
                "promises 1000000",
            ),
            (
                format!("{}1 2 3\n", header("x y z", "4 4 4", "F F F", 2, "ascii")).into_bytes(),
                "truncated",
            ),
            (
                header("x y z", "3 4 4", "F F F", 1, "binary").into_bytes(),
                "not a PCD type",
            ),
            (
                header("a b c", "4 4 4", "F F F", 1, "ascii")
                    .replace("DATA ascii\n", "DATA ascii\n1 2 3\n")
                    .into_bytes(),
                "lack x",
            ),
            (
                header("x y z", "4 4 4", "F F F", 1, "zip").into_bytes(),
                "DATA 'zip'",
            ),
            (b"VERSION 0.7\nFIELDS x y z\n".to_vec(), "without a DATA line"),
        ];
        for (bytes, says) in cases {
            let f = file(&bytes);
            let e = read(f.path(), &NoProgress).unwrap_err().to_string();
            assert!(e.contains(".pcd") && e.contains(says), "{says}: {e}");
        }
    }
}
