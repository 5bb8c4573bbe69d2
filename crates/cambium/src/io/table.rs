//! Tree tables and stem maps as CSV: columns found by name (case-insensitive), in any order;
//! extra columns are ignored. At least `x` and `y` (or `x_m`, `easting`; `y_m`, `northing`);
//! `dbh_m` (or `dbh` in metres, or a field inventory's `dbh_cm` or `dbh_mm`, converted) and
//! `height_m` are optional. An empty cell is a missing value.

use super::error::{Error, Result};
use std::path::Path;

/// A row of a stem map or tree table.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TreeRow {
    pub id: Option<String>,
    pub x: f64,
    pub y: f64,
    pub dbh_m: Option<f64>,
    pub height_m: Option<f64>,
}

/// Reads `x,y[,dbh_m][,height_m][,tree_id]` from a CSV with a header.
pub fn read_trees(path: &Path) -> Result<Vec<TreeRow>> {
    let data = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    super::atomic::note_input(path);
    if data.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(Error::Empty {
            path: path.to_path_buf(),
        });
    }
    let text = std::str::from_utf8(&data).map_err(|_| Error::format(path, "not UTF-8 text"))?;
    let first = text.lines().next().unwrap_or("");
    let delim = [b',', b';', b'\t']
        .into_iter()
        .find(|d| first.as_bytes().contains(d))
        .unwrap_or(b',');
    let mut rd = csv::ReaderBuilder::new()
        .delimiter(delim)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = rd
        .headers()
        .map_err(|e| Error::format(path, format!("header: {e}")))?
        .clone();
    let find = |names: &[&str]| {
        headers
            .iter()
            .position(|h| names.iter().any(|n| h.trim_matches('"').eq_ignore_ascii_case(n)))
    };
    let cols: Vec<String> = headers.iter().map(|s| s.to_string()).collect();
    let ix = find(&["x", "x_m", "easting"])
        .ok_or_else(|| Error::format(path, format!("no 'x' column (columns: {})", cols.join(","))))?;
    let iy = find(&["y", "y_m", "northing"])
        .ok_or_else(|| Error::format(path, format!("no 'y' column (columns: {})", cols.join(","))))?;
    // Diameters in metres, or in the centimetres or millimetres field crews record.
    let (idbh, dbh_scale) = [
        (&["dbh_m", "dbh"][..], 1.0),
        (&["dbh_cm"][..], 0.01),
        (&["dbh_mm"][..], 0.001),
    ]
    .into_iter()
    .find_map(|(names, scale)| find(names).map(|i| (Some(i), scale)))
    .unwrap_or((None, 1.0));
    let ih = find(&["height_m", "height", "h_m"]);
    let iid = find(&["tree_id", "id", "object_id"]);
    let mut out = Vec::new();
    for (k, rec) in rd.records().enumerate() {
        let line = k as u64 + 2;
        let rec = rec.map_err(|e| Error::line(path, line, e.to_string()))?;
        let num = |i: usize, name: &str| -> Result<Option<f64>> {
            let s = rec.get(i).unwrap_or("").trim();
            if s.is_empty() || s.eq_ignore_ascii_case("na") || s.eq_ignore_ascii_case("nan") {
                return Ok(None);
            }
            let v: f64 = s
                .parse()
                .map_err(|_| Error::line(path, line, format!("'{s}' in column '{name}' is not a number")))?;
            if !v.is_finite() {
                return Err(Error::line(path, line, format!("{name} is {v}")));
            }
            Ok(Some(v))
        };
        let x = num(ix, "x")?.ok_or_else(|| Error::line(path, line, "x is empty"))?;
        let y = num(iy, "y")?.ok_or_else(|| Error::line(path, line, "y is empty"))?;
        out.push(TreeRow {
            id: iid.and_then(|i| rec.get(i)).map(|s| s.to_string()),
            x,
            y,
            dbh_m: idbh
                .map(|i| num(i, &cols[i]))
                .transpose()?
                .flatten()
                .map(|d| d * dbh_scale),
            height_m: ih.map(|i| num(i, "height_m")).transpose()?.flatten(),
        });
    }
    let name = |i: Option<usize>| i.map_or("", |i| &cols[i]).to_string();
    if let Some(i) = idbh.filter(|_| dbh_scale != 1.0) {
        // Metres under a centimetre or millimetre column's name would read as twigs.
        let mut d: Vec<f64> = out.iter().filter_map(|t| t.dbh_m).filter(|d| *d > 0.0).collect();
        d.sort_by(f64::total_cmp);
        if let Some(m) = d.get(d.len().saturating_sub(1) / 2).filter(|m| **m < 0.02) {
            return Err(Error::format(
                path,
                format!(
                    "column '{}' has a median of {}, a diameter of {:.1} mm in the unit its name \
                     gives: these look like metres (name the column dbh_m)",
                    cols[i],
                    m / dbh_scale,
                    m * 1000.0
                ),
            ));
        }
    }
    // Row k of the table is on line k + 2, under the header.
    let lines = |f: fn(&TreeRow) -> Option<f64>| {
        out.iter()
            .enumerate()
            .filter_map(move |(k, t)| Some((k as u64 + 2, f(t)?)))
    };
    check_metres(
        path,
        (&name(idbh), lines(|t| t.dbh_m)),
        (&name(ih), lines(|t| t.height_m)),
    )?;
    Ok(out)
}

/// Refuses a table whose diameters (`dbh`: column name, (line, value) pairs) have a median
/// over 3 m or whose heights have one over 130 m: a field inventory's diameters are often in
/// centimetres and its heights sometimes in feet, and the numbers would pass with every figure
/// off by 100 or 3.3. Then refuses, naming its line, any one value no tree has: a negative one
/// (a "-9999 means missing" code), a diameter over 15 m or a height over 150 m (the widest
/// stems measured are about 12 m across, the tallest tree 116 m).
pub fn check_metres(
    path: &Path,
    dbh: (&str, impl IntoIterator<Item = (u64, f64)>),
    height: (&str, impl IntoIterator<Item = (u64, f64)>),
) -> Result<()> {
    let median = |v: &[(u64, f64)]| {
        let mut v: Vec<f64> = v.iter().map(|p| p.1).filter(|x| *x > 0.0).collect();
        v.sort_by(f64::total_cmp);
        // The lower median: of two values, one absurd row is then named by its line.
        v.get(v.len().saturating_sub(1) / 2).copied()
    };
    let (dbh_col, dbh) = dbh;
    let dbh: Vec<(u64, f64)> = dbh.into_iter().collect();
    if let Some(m) = median(&dbh).filter(|m| *m > 3.0) {
        return Err(Error::format(
            path,
            format!(
                "column '{dbh_col}' has a median of {m}, but diameters are read in metres and no \
                 stand has 3 m stems: these look like centimetres (divide by 100)"
            ),
        ));
    }
    let (h_col, height) = height;
    let height: Vec<(u64, f64)> = height.into_iter().collect();
    if let Some(m) = median(&height).filter(|m| *m > 130.0) {
        return Err(Error::format(
            path,
            format!(
                "column '{h_col}' has a median of {m}, taller than any tree: heights are read in \
                 metres, not feet or decimetres"
            ),
        ));
    }
    for (col, values, max, what) in [
        (
            dbh_col,
            &dbh,
            15.0,
            "wider than any stem (the widest are about 12 m across)",
        ),
        (
            h_col,
            &height,
            150.0,
            "taller than any tree (the tallest measured is 116 m)",
        ),
    ] {
        for &(line, v) in values {
            if v < 0.0 {
                return Err(Error::line(
                    path,
                    line,
                    format!(
                        "{col} is {v}: no tree has a negative size (leave a missing value empty or write NA)"
                    ),
                ));
            }
            if v > max {
                return Err(Error::line(
                    path,
                    line,
                    format!("{col} is {v}, {what}: values are read in metres"),
                ));
            }
        }
    }
    Ok(())
}

/// Writes rows that serialise to CSV under the given header, atomically (the header is written
/// even when there are no rows).
pub fn write_csv<T: serde::Serialize>(path: &Path, header: &[&str], rows: &[T]) -> Result<()> {
    if let Some(f) = super::Format::from_extension(path).filter(|f| *f != super::Format::Text) {
        return Err(Error::format(
            path,
            format!(
                "a table is written as CSV, but the name says {}: name it .csv",
                f.name()
            ),
        ));
    }
    super::write_atomic(path, |w| {
        let mut wr = csv::WriterBuilder::new().has_headers(false).from_writer(w);
        wr.write_record(header)
            .map_err(|e| Error::format(path, e.to_string()))?;
        for r in rows {
            wr.serialize(r).map_err(|e| Error::format(path, e.to_string()))?;
        }
        wr.flush().map_err(|e| Error::io(path, e))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_by_name_extra_ignored_errors_named() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("ref.csv");
        std::fs::write(&p, "species,Y,X,dbh_m,notes\noak,2,1,0.3,x\npine,4,3,,\n").unwrap();
        let t = read_trees(&p).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].x, t[0].y, t[0].dbh_m), (1.0, 2.0, Some(0.3)));
        assert_eq!(t[1].dbh_m, None);
        std::fs::write(&p, "x,y\n1,2\n3,abc\n").unwrap();
        let e = read_trees(&p).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("'abc'"), "{e}");
        std::fs::write(&p, "a,b\n1,2\n").unwrap();
        assert!(read_trees(&p).unwrap_err().to_string().contains("no 'x' column"));
        // Diameters in centimetres, heights in feet: refused, naming the column.
        std::fs::write(&p, "x,y,dbh\n1,2,31.5\n3,4,28\n").unwrap();
        let e = read_trees(&p).unwrap_err().to_string();
        assert!(
            e.contains("ref.csv") && e.contains("'dbh'") && e.contains("centimetres"),
            "{e}"
        );
        std::fs::write(&p, "x,y,dbh_m,height\n1,2,0.3,150\n3,4,0.2,140\n").unwrap();
        let e = read_trees(&p).unwrap_err().to_string();
        assert!(e.contains("'height'") && e.contains("feet"), "{e}");
        // A table is not written under a point cloud's name.
        let e = write_csv(&d.path().join("trees.laz"), &["x"], &[1.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("name it .csv"), "{e}");
        // One absurd row among sane ones, and a missing-value code: refused, naming the line.
        std::fs::write(&p, "x,y,dbh_m,height_m\n1,2,0.3,20\n3,4,0.2,5000\n5,6,0.25,18\n").unwrap();
        let e = read_trees(&p).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("taller than any tree"), "{e}");
        std::fs::write(&p, "x,y,dbh_m\n1,2,0.3\n3,4,-9999\n").unwrap();
        let e = read_trees(&p).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("negative"), "{e}");
        // A field inventory's centimetres or millimetres, said so by the column's name, and
        // eastings and northings: taken, in metres.
        std::fs::write(
            &p,
            "Easting,Northing,DBH_cm\n500001.5,5200002.5,31.5\n500003,5200004,\n",
        )
        .unwrap();
        let t = read_trees(&p).unwrap();
        assert_eq!((t[0].x, t[0].y), (500001.5, 5200002.5));
        assert!((t[0].dbh_m.unwrap() - 0.315).abs() < 1e-12 && t[1].dbh_m.is_none());
        std::fs::write(&p, "x_m,y_m,dbh_mm\n1,2,315\n").unwrap();
        assert!((read_trees(&p).unwrap()[0].dbh_m.unwrap() - 0.315).abs() < 1e-12);
        // Metres under a centimetre column's name: refused, naming it.
        std::fs::write(&p, "x,y,dbh_cm\n1,2,0.3\n3,4,0.25\n").unwrap();
        let e = read_trees(&p).unwrap_err().to_string();
        assert!(e.contains("'dbh_cm'") && e.contains("look like metres"), "{e}");
    }
}
