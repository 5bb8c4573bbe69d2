//! Delimited text: XYZ, CSV, TXT, with a header line or a column spec.
//!
//! The delimiter is found from the first data line (comma, semicolon, tab, else whitespace)
//! unless given. A first line with a token that is not a number is a header; its names map to
//! the standard attributes as in PLY (`x y z intensity classification red green blue ...`,
//! CloudCompare's `//X` too), every other column becomes a named extra column. Without a header
//! and a spec, the first three columns are x, y, z and the rest `column_4`, `column_5`, ...
//! Lines starting with `#` are comments. Parsing runs in parallel over blocks of lines.

use super::error::{Error, Result};
use super::ply::{standard_target, target_of as col_of, Target as Col};
use super::Progress;
use crate::cloud::{ExtraColumn, PointCloud, ScalarType};
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

/// How to read a text file.
#[derive(Clone, Debug, Default)]
pub struct TextOptions {
    /// Column names in order (`x,y,z,intensity,...`); overrides a header line, which is then
    /// skipped if present. `_` or `skip` ignores a column.
    pub columns: Option<Vec<String>>,
    /// Field delimiter; `None` finds it from the data.
    pub delimiter: Option<u8>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Delim {
    Byte(u8),
    Whitespace,
}

fn split<'a>(line: &'a str, d: Delim) -> Box<dyn Iterator<Item = &'a str> + 'a> {
    match d {
        Delim::Byte(b) => Box::new(line.split(b as char).map(str::trim)),
        Delim::Whitespace => Box::new(line.split_ascii_whitespace()),
    }
}

fn sniff(line: &str) -> Delim {
    for b in [b',', b';', b'\t'] {
        if line.as_bytes().contains(&b) {
            return Delim::Byte(b);
        }
    }
    Delim::Whitespace
}

fn is_comment(line: &str) -> bool {
    line.starts_with('#')
}

/// A line holding one whole number and nothing else: a PTS block's point count.
fn is_count_line(line: &str) -> bool {
    !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit())
}

/// Reads a delimited text point file.
pub fn read(path: &Path, opts: &TextOptions, progress: &dyn Progress) -> Result<PointCloud> {
    let data = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if data.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(Error::Empty {
            path: path.to_path_buf(),
        });
    }
    let text = std::str::from_utf8(&data).map_err(|e| {
        let line = data[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
        Error::line(path, line as u64, "not UTF-8 text")
    })?;
    // Spreadsheets save CSV with a byte-order mark, which would stick to the first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // First meaningful line: header or data.
    let mut offset = 0usize;
    let mut line_no = 0u64;
    let mut first: Option<(&str, u64, usize)> = None;
    // Leica's PTS starts each scan's block with its point count, a line of one whole number.
    let mut counted = false;
    for l in text.split_inclusive('\n') {
        line_no += 1;
        let t = l.trim();
        let start = offset;
        offset += l.len();
        if t.is_empty() || (is_comment(t) && !t.starts_with("//")) {
            continue;
        }
        if !counted && is_count_line(t) {
            counted = true;
            continue;
        }
        first = Some((t, line_no, start));
        break;
    }
    let pts = counted || path.extension().is_some_and(|e| e.eq_ignore_ascii_case("pts"));
    let (first, first_line, first_start) = first.ok_or_else(|| Error::Empty {
        path: path.to_path_buf(),
    })?;
    let delim = match opts.delimiter {
        Some(b' ') => Delim::Whitespace,
        Some(b) => Delim::Byte(b),
        None => sniff(first),
    };
    let first_tokens: Vec<&str> = split(first.trim_start_matches("//"), delim).collect();
    let is_header = first_tokens.iter().any(|t| t.parse::<f64>().is_err());
    let names: Vec<String> = match (&opts.columns, is_header) {
        (Some(c), _) => c.clone(),
        (None, true) => first_tokens
            .iter()
            .map(|s| s.trim_matches('"').to_string())
            .collect(),
        (None, false) => {
            // PTS rows: x y z, then intensity and/or red green blue.
            let pts_names: &[&str] = match first_tokens.len() {
                4 if pts => &["x", "y", "z", "intensity"],
                6 if pts => &["x", "y", "z", "red", "green", "blue"],
                7 if pts => &["x", "y", "z", "intensity", "red", "green", "blue"],
                _ => &["x", "y", "z"],
            };
            (0..first_tokens.len())
                .map(|k| {
                    pts_names
                        .get(k)
                        .map_or(format!("column_{}", k + 1), |n| n.to_string())
                })
                .collect()
        }
    };
    let mut cols = Vec::new();
    let mut extra_names = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for n in &names {
        let c = if n == "_" || n.eq_ignore_ascii_case("skip") {
            Col::Skip
        } else {
            match standard_target(n) {
                Some(s) if seen.insert(s) => col_of(s),
                _ => {
                    extra_names.push(n.clone());
                    Col::Extra(extra_names.len() - 1)
                }
            }
        };
        cols.push(c);
    }
    for (axis, nm) in [(Col::X, "x"), (Col::Y, "y"), (Col::Z, "z")] {
        if !cols.contains(&axis) {
            return Err(Error::format(
                path,
                format!(
                    "no '{nm}' column (columns: {}); give --columns x,y,z,...",
                    names.join(",")
                ),
            ));
        }
    }
    let body_start = if is_header {
        text[first_start..]
            .find('\n')
            .map_or(text.len(), |p| first_start + p + 1)
    } else {
        first_start
    };
    let body_first_line = if is_header { first_line + 1 } else { first_line };
    let body = &text[body_start.min(text.len())..];

    // Blocks of whole lines, parsed in parallel, each knowing its first line number.
    let block = 4 << 20;
    let mut blocks = Vec::new();
    let mut s = 0usize;
    let mut ln = body_first_line;
    while s < body.len() {
        let mut e = (s + block).min(body.len());
        if e < body.len() {
            e = body[e..].find('\n').map_or(body.len(), |p| e + p + 1);
        }
        let chunk = &body[s..e];
        blocks.push((chunk, ln));
        ln += chunk.bytes().filter(|&b| b == b'\n').count() as u64;
        s = e;
    }
    progress.start(body.len() as u64, "reading");
    let ncols = cols.len();
    let parsed: Vec<Result<Vec<Vec<f64>>>> = blocks
        .par_iter()
        .map(|(chunk, first_ln)| {
            let mut out: Vec<Vec<f64>> = vec![Vec::new(); ncols];
            let mut ln = *first_ln;
            for l in chunk.split('\n') {
                let t = l.trim();
                if t.is_empty() || is_comment(t) || (ncols > 1 && is_count_line(t)) {
                    ln += 1;
                    continue;
                }
                let mut k = 0;
                for tok in split(t, delim) {
                    if k == ncols {
                        return Err(Error::line(
                            path,
                            ln,
                            format!("more than the {ncols} fields of the header ({})", names.join(",")),
                        ));
                    }
                    if cols[k] != Col::Skip {
                        let v = tok.parse::<f64>().map_err(|_| {
                            Error::line(
                                path,
                                ln,
                                format!("'{tok}' in column '{}' is not a number", names[k]),
                            )
                        })?;
                        out[k].push(v);
                    }
                    k += 1;
                }
                if k < ncols {
                    return Err(Error::line(
                        path,
                        ln,
                        format!("{k} fields, expected {ncols} ({})", names.join(",")),
                    ));
                }
                for (axis, nm) in [(Col::X, "x"), (Col::Y, "y"), (Col::Z, "z")] {
                    let kk = cols.iter().position(|c| *c == axis).unwrap();
                    let v = *out[kk].last().unwrap();
                    if !v.is_finite() {
                        return Err(Error::line(path, ln, format!("{nm} is {v}")));
                    }
                }
                ln += 1;
            }
            progress.inc(chunk.len() as u64);
            Ok(out)
        })
        .collect();
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); ncols];
    for p in parsed {
        for (k, mut v) in p?.into_iter().enumerate() {
            columns[k].append(&mut v);
        }
    }
    progress.finish();
    let mut cloud = PointCloud::default();
    let mut rgb: [Option<Vec<f64>>; 3] = [None, None, None];
    let mut extra: Vec<Option<ExtraColumn>> = extra_names
        .iter()
        .map(|n| Some(ExtraColumn::new(n.clone(), ScalarType::F64, Vec::new())))
        .collect();
    for (k, v) in columns.into_iter().enumerate() {
        let as_u8 = |v: &[f64]| v.iter().map(|&x| x as u8).collect::<Vec<u8>>();
        let as_u16 = |v: &[f64]| v.iter().map(|&x| x as u16).collect::<Vec<u16>>();
        // A LAS attribute holds whole numbers in a range: a column that does not (an intensity
        // scaled to 0–1, a class of 2.5) would be truncated; it stays as it is, an extra column.
        let range = match cols[k] {
            Col::Intensity | Col::SourceId | Col::Nir => Some(u16::MAX as f64),
            Col::Class | Col::Return | Col::NumReturns | Col::UserData | Col::Flags => Some(u8::MAX as f64),
            _ => None,
        };
        if let Some(max) = range {
            if let Some(i) = v
                .iter()
                .position(|&x| !(x.fract() == 0.0 && (0.0..=max).contains(&x)))
            {
                // Renamed: an extra column called "intensity" would shadow the LAS attribute in
                // other readers.
                let name = format!("{}_raw", names[k]);
                tracing::warn!(
                    "{}: column '{}' holds {} at data row {}, not a whole number from 0 to {max}: kept as the extra column '{name}', not as the LAS attribute",
                    path.display(),
                    names[k],
                    v[i],
                    i + 1
                );
                extra.push(Some(ExtraColumn::new(name, ScalarType::F64, v)));
                continue;
            }
        }
        match cols[k] {
            Col::X => cloud.x = v,
            Col::Y => cloud.y = v,
            Col::Z => cloud.z = v,
            Col::Intensity => cloud.intensity = Some(as_u16(&v)),
            Col::Class => cloud.classification = Some(as_u8(&v)),
            Col::Return => cloud.return_number = Some(as_u8(&v)),
            Col::NumReturns => cloud.number_of_returns = Some(as_u8(&v)),
            Col::ScanAngle => cloud.scan_angle = Some(v.iter().map(|&x| x as f32).collect()),
            Col::UserData => cloud.user_data = Some(as_u8(&v)),
            Col::SourceId => cloud.point_source_id = Some(as_u16(&v)),
            Col::Gps => cloud.gps_time = Some(v),
            Col::Red => rgb[0] = Some(v),
            Col::Green => rgb[1] = Some(v),
            Col::Blue => rgb[2] = Some(v),
            Col::Nir => cloud.nir = Some(as_u16(&v)),
            Col::Flags => cloud.flags = Some(as_u8(&v)),
            Col::Extra(e) => extra[e].as_mut().unwrap().values = v,
            Col::Skip => {}
        }
    }
    if rgb.iter().any(Option::is_some) {
        let n = cloud.len();
        // 8-bit colour (all values ≤ 255) is scaled to LAS's 16 bits.
        let max = rgb.iter().flatten().flatten().fold(0.0f64, |m, &v| m.max(v));
        let f = if max <= 255.0 { 257.0 } else { 1.0 };
        let get = |c: &Option<Vec<f64>>, i: usize| c.as_ref().map_or(0, |v| (v[i] * f) as u16);
        cloud.rgb = Some(
            (0..n)
                .map(|i| [get(&rgb[0], i), get(&rgb[1], i), get(&rgb[2], i)])
                .collect(),
        );
    }
    cloud.extra = extra.into_iter().flatten().collect();
    Ok(cloud)
}

/// Writes the cloud as delimited text with a header line.
pub fn write(
    cloud: &PointCloud,
    w: &mut dyn Write,
    path: &Path,
    delimiter: u8,
    progress: &dyn Progress,
) -> Result<()> {
    let ioe = |e: std::io::Error| Error::io(path, e);
    let d = delimiter as char;
    let mut names: Vec<String> = vec!["x".into(), "y".into(), "z".into()];
    let mut add = |present: bool, n: &[&str]| {
        if present {
            names.extend(n.iter().map(|s| s.to_string()));
        }
    };
    add(cloud.intensity.is_some(), &["intensity"]);
    add(cloud.return_number.is_some(), &["return_number"]);
    add(cloud.number_of_returns.is_some(), &["number_of_returns"]);
    add(cloud.classification.is_some(), &["classification"]);
    add(cloud.flags.is_some(), &["flags"]);
    add(cloud.scan_angle.is_some(), &["scan_angle"]);
    add(cloud.user_data.is_some(), &["user_data"]);
    add(cloud.point_source_id.is_some(), &["point_source_id"]);
    add(cloud.gps_time.is_some(), &["gps_time"]);
    add(cloud.rgb.is_some(), &["red", "green", "blue"]);
    add(cloud.nir.is_some(), &["nir"]);
    for e in &cloud.extra {
        names.push(e.name.replace([d, ' ', '\t'], "_"));
    }
    writeln!(w, "{}", names.join(&d.to_string())).map_err(ioe)?;
    // Coordinates with as many decimals as the source's LAS scale holds, else exactly.
    let decimals: Option<[usize; 3]> = cloud
        .las
        .as_ref()
        .map(|l| l.scale.map(|s| (-s.log10()).ceil().clamp(0.0, 12.0) as usize));
    let n = cloud.len();
    progress.start(n as u64, "writing");
    let mut line = String::with_capacity(256);
    for i in 0..n {
        use std::fmt::Write as _;
        line.clear();
        let p = [cloud.x[i], cloud.y[i], cloud.z[i]];
        for k in 0..3 {
            if k > 0 {
                line.push(d);
            }
            match decimals {
                Some(dec) => write!(line, "{:.*}", dec[k], p[k]).unwrap(),
                None => write!(line, "{}", p[k]).unwrap(),
            }
        }
        macro_rules! put {
            ($col:expr) => {
                if let Some(v) = &$col {
                    write!(line, "{d}{}", v[i]).unwrap();
                }
            };
        }
        put!(cloud.intensity);
        put!(cloud.return_number);
        put!(cloud.number_of_returns);
        put!(cloud.classification);
        put!(cloud.flags);
        put!(cloud.scan_angle);
        put!(cloud.user_data);
        put!(cloud.point_source_id);
        put!(cloud.gps_time);
        if let Some(v) = &cloud.rgb {
            let c = v[i];
            write!(line, "{d}{}{d}{}{d}{}", c[0], c[1], c[2]).unwrap();
        }
        put!(cloud.nir);
        for e in &cloud.extra {
            write!(line, "{d}{}", e.values[i]).unwrap();
        }
        line.push('\n');
        w.write_all(line.as_bytes()).map_err(ioe)?;
        if (i + 1) % (1 << 16) == 0 {
            progress.inc(1 << 16);
        }
    }
    progress.finish();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::NoProgress;

    fn tmp(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::Builder::new().suffix(".txt").tempfile().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f
    }

    #[test]
    fn header_and_delimiter_are_found() {
        let f = tmp("X,Y,Z,Intensity,dbh\n1,2,3,4,0.5\n5,6,7,8,0.25\n");
        let c = read(f.path(), &TextOptions::default(), &NoProgress).unwrap();
        assert_eq!(c.x, vec![1.0, 5.0]);
        assert_eq!(c.intensity, Some(vec![4, 8]));
        assert_eq!(c.extra("dbh").unwrap().values, vec![0.5, 0.25]);
    }

    #[test]
    fn a_byte_order_mark_and_attributes_las_cannot_hold() {
        // A spreadsheet's BOM; an intensity scaled to 0-1 and a class of 2.5 stay as they are.
        let f =
            tmp("\u{feff}x,y,z,intensity,classification,return_number\n1,2,3,0.5,2,1\n4,5,6,0.25,2.5,2\n");
        let c = read(f.path(), &TextOptions::default(), &NoProgress).unwrap();
        assert_eq!(c.x, vec![1.0, 4.0]);
        assert_eq!(c.intensity, None);
        assert_eq!(c.extra("intensity_raw").unwrap().values, vec![0.5, 0.25]);
        assert_eq!(c.classification, None);
        assert_eq!(c.extra("classification_raw").unwrap().values, vec![2.0, 2.5]);
        assert_eq!(c.return_number, Some(vec![1, 2]));
        // A class of 300 does not fit LAS's byte either; 2.0 is a whole number.
        let f = tmp("x y z classification\n1 2 3 2.0\n4 5 6 300\n");
        let c = read(f.path(), &TextOptions::default(), &NoProgress).unwrap();
        assert!(c.classification.is_none() && c.extra("classification_raw").is_some());
    }

    #[test]
    fn leica_pts_with_its_count_lines() {
        // Two scans' blocks, each after its point count; x y z intensity r g b.
        let f = tmp("2\n1 2 3 -120 10 20 30\n4 5 6 300 40 50 60\n1\n7 8 9 5 70 80 90\n");
        let c = read(f.path(), &TextOptions::default(), &NoProgress).unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!(c.point(2), [7.0, 8.0, 9.0]);
        assert_eq!(c.rgb.as_ref().unwrap()[1], [40 * 257, 50 * 257, 60 * 257]);
        // Cyclone's intensities run from -2048: kept as they are, an extra column.
        assert_eq!(c.extra("intensity_raw").unwrap().values, vec![-120.0, 300.0, 5.0]);
    }

    #[test]
    fn headerless_whitespace() {
        let f = tmp("# comment\n1 2 3\n\n4   5 6\n");
        let c = read(f.path(), &TextOptions::default(), &NoProgress).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c.point(1), [4.0, 5.0, 6.0]);
    }

    #[test]
    fn column_spec_and_cloudcompare_header() {
        let f = tmp("//X Y Z R G B\n1 2 3 255 128 0\n");
        let c = read(f.path(), &TextOptions::default(), &NoProgress).unwrap();
        assert_eq!(c.rgb.unwrap()[0], [65535, 128 * 257, 0]);
        let f = tmp("10;20;30;7\n");
        let o = TextOptions {
            columns: Some(vec!["y".into(), "x".into(), "z".into(), "classification".into()]),
            delimiter: None,
        };
        let c = read(f.path(), &o, &NoProgress).unwrap();
        assert_eq!(c.point(0), [20.0, 10.0, 30.0]);
        assert_eq!(c.classification, Some(vec![7]));
    }

    #[test]
    fn bad_lines_are_named() {
        let f = tmp("x y z\n1 2 3\n1 2\n");
        let e = read(f.path(), &TextOptions::default(), &NoProgress)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("2 fields"), "{e}");
        let f = tmp("x y z\n1 2 3\n1 abc 3\n");
        let e = read(f.path(), &TextOptions::default(), &NoProgress)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 3") && e.contains("'abc'") && e.contains("column 'y'"),
            "{e}"
        );
        let f = tmp("x y z\n1 2 inf\n");
        let e = read(f.path(), &TextOptions::default(), &NoProgress)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("z is inf"), "{e}");
    }

    #[test]
    fn round_trip() {
        let mut c = PointCloud::from_xyz(&[[1.5, 2.25, -3.125], [4.0, 5.0, 6.0]]);
        c.classification = Some(vec![2, 5]);
        c.extra
            .push(ExtraColumn::new("tree_id", ScalarType::F64, vec![1.0, 2.0]));
        let mut buf = Vec::new();
        write(&c, &mut buf, Path::new("x.csv"), b',', &NoProgress).unwrap();
        let f = tmp(std::str::from_utf8(&buf).unwrap());
        let back = read(f.path(), &TextOptions::default(), &NoProgress).unwrap();
        assert_eq!(back.x, c.x);
        assert_eq!(back.z, c.z);
        assert_eq!(back.classification, c.classification);
        assert_eq!(back.extra("tree_id").unwrap().values, vec![1.0, 2.0]);
    }
}
