//! ESRI ASCII grids (`.asc`, GDAL's AAIGrid): the format many national terrain models come in
//! (IGN's RGE ALTI, Spain's PNOA MDT). A header of `ncols`, `nrows`, `xllcorner` or
//! `xllcenter`, `yllcorner` or `yllcenter`, `cellsize` and an optional `NODATA_value`, then the
//! rows from the north. The CRS is the WKT of a sibling `.prj` file, when there is one.

use super::error::{Error, Result};
use crate::cloud::Crs;
use crate::raster::Raster;
use std::io::BufRead;
use std::path::Path;

/// Whether the file starts as an ASCII grid does (`ncols`, any case).
pub fn is_ascii_grid(path: &Path) -> bool {
    super::starts_with(path, 5, starts_as_grid)
}

/// Whether a file's first bytes are an ASCII grid's.
pub fn starts_as_grid(head: &[u8]) -> bool {
    head.get(..5).is_some_and(|h| h.eq_ignore_ascii_case(b"ncols"))
}

/// The grid as a [`Raster`]. A header key missing or unreadable, a size over
/// [`super::geotiff::MAX_READ_CELLS`] (refused before allocating), a value that is not a
/// number, or too few or too many values are errors naming the line.
pub fn read(path: &Path) -> Result<Raster> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let mut line_no = 0u64;
    let (mut ncols, mut nrows, mut cell) = (None, None, None);
    let (mut x, mut y, mut centre) = (None, None, false);
    let mut nodata: Option<f64> = None;
    // The header's keys, then the first row of values (kept for the values' pass).
    let first_values = loop {
        let Some(l) = lines.next() else {
            return Err(Error::line(path, line_no, "the grid ends in its header"));
        };
        line_no += 1;
        let l = l.map_err(|e| Error::io(path, e))?;
        let mut it = l.split_whitespace();
        let Some(key) = it.next() else { continue };
        if key.parse::<f64>().is_ok() {
            break l;
        }
        let v: f64 = it
            .next()
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| Error::line(path, line_no, format!("expected a number after {key}")))?;
        match key.to_ascii_lowercase().as_str() {
            "ncols" => ncols = Some(v),
            "nrows" => nrows = Some(v),
            "cellsize" => cell = Some(v),
            "xllcorner" => x = Some(v),
            "yllcorner" => y = Some(v),
            "xllcenter" => (x, centre) = (Some(v), true),
            "yllcenter" => (y, centre) = (Some(v), true),
            "nodata_value" => nodata = Some(v),
            "dx" | "dy" => {
                return Err(Error::line(
                    path,
                    line_no,
                    "cells given as dx, dy: only square cells (cellsize) are read",
                ))
            }
            _ => return Err(Error::line(path, line_no, format!("unknown header key {key}"))),
        }
    };
    let need =
        |v: Option<f64>, k: &str| v.ok_or_else(|| Error::format(path, format!("no {k} in the header")));
    let (nx, ny, res) = (
        need(ncols, "ncols")?,
        need(nrows, "nrows")?,
        need(cell, "cellsize")?,
    );
    let (xll, yll) = (need(x, "xllcorner")?, need(y, "yllcorner")?);
    let cells = nx * ny;
    if !(nx >= 1.0 && ny >= 1.0 && nx.fract() == 0.0 && ny.fract() == 0.0)
        || cells > super::geotiff::MAX_READ_CELLS as f64
    {
        return Err(Error::format(
            path,
            format!(
                "a {nx} × {ny} grid: expected whole counts and 1 to {} cells",
                super::geotiff::MAX_READ_CELLS
            ),
        ));
    }
    if !(res > 0.0 && res.is_finite() && xll.is_finite() && yll.is_finite()) {
        return Err(Error::format(
            path,
            format!("cellsize {res} at ({xll}, {yll}): expected a positive size at a finite corner"),
        ));
    }
    let (nx, ny) = (nx as usize, ny as usize);
    let (x0, ybottom) = if centre {
        (xll - 0.5 * res, yll - 0.5 * res)
    } else {
        (xll, yll)
    };
    let fill = -9999.0f32;
    let mut data: Vec<f32> = Vec::with_capacity(nx * ny);
    let mut push_row = |l: &str, line_no: u64| -> Result<()> {
        for t in l.split_whitespace() {
            let v: f64 = t
                .parse()
                .map_err(|_| Error::line(path, line_no, format!("expected a number, got '{t}'")))?;
            if data.len() == nx * ny {
                return Err(Error::line(
                    path,
                    line_no,
                    format!("more than the {nx} × {ny} values the header gives"),
                ));
            }
            data.push(if Some(v) == nodata || !v.is_finite() {
                fill
            } else {
                v as f32
            });
        }
        Ok(())
    };
    push_row(&first_values, line_no)?;
    for l in lines {
        line_no += 1;
        push_row(&l.map_err(|e| Error::io(path, e))?, line_no)?;
    }
    if data.len() != nx * ny {
        return Err(Error::format(
            path,
            format!(
                "{} values for a {nx} × {ny} grid ({} expected)",
                data.len(),
                nx * ny
            ),
        ));
    }
    let crs = std::fs::read_to_string(path.with_extension("prj"))
        .ok()
        .map(|w| w.trim().to_string())
        .filter(|w| !w.is_empty())
        .map(|w| Crs {
            epsg: super::las::epsg_from_wkt(&w),
            wkt: Some(w),
            ..Crs::default()
        });
    Ok(Raster {
        x0,
        y0: ybottom + ny as f64 * res,
        res,
        nx,
        ny,
        data,
        nodata: fill,
        crs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn corner_and_centre_headers_give_the_same_grid() {
        let d = tempfile::tempdir().unwrap();
        let corner = write(
            d.path(),
            "a.asc",
            "ncols 3\nnrows 2\nxllcorner 1000\nyllcorner 2000\ncellsize 0.5\nNODATA_value -9999\n1 2 3\n4 -9999 6\n",
        );
        let centre = write(
            d.path(),
            "b.asc",
            "NCOLS 3\nNROWS 2\nXLLCENTER 1000.25\nYLLCENTER 2000.25\nCELLSIZE 0.5\n1 2 3 4 -9999 6",
        );
        std::fs::write(
            d.path().join("a.prj"),
            r#"PROJCS["RGF93 / Lambert-93",GEOGCS["RGF93"],AUTHORITY["EPSG","2154"]]"#,
        )
        .unwrap();
        assert!(is_ascii_grid(&corner) && is_ascii_grid(&centre));
        let a = read(&corner).unwrap();
        assert_eq!((a.nx, a.ny, a.res, a.x0, a.y0), (3, 2, 0.5, 1000.0, 2001.0));
        assert_eq!(a.value_at(1000.1, 2000.9), Some(1.0));
        assert_eq!(a.value_at(1000.7, 2000.2), None, "the nodata cell");
        assert_eq!(a.value_at(1001.4, 2000.2), Some(6.0));
        assert_eq!(a.crs.as_ref().and_then(|c| c.epsg), Some(2154));
        let b = read(&centre).unwrap();
        // Without NODATA_value, -9999 (the rasters' empty value, as in the GeoTIFF reader)
        // still reads as empty: no terrain or canopy stands at -9999 m.
        assert_eq!((b.x0, b.y0, b.value_at(1000.7, 2000.2)), (1000.0, 2001.0, None));
        assert_eq!(b.value_at(1001.4, 2000.2), Some(6.0));
        assert!(b.crs.is_none());
    }

    #[test]
    fn a_bad_grid_is_refused_by_line() {
        let d = tempfile::tempdir().unwrap();
        let head = "ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n";
        for (body, says) in [
            ("1 2\n3 x\n", "line 7: expected a number, got 'x'"),
            ("1 2\n3\n", "3 values for a 2 × 2 grid"),
            ("1 2\n3 4 5\n", "line 7: more than the 2 × 2 values"),
        ] {
            let p = write(d.path(), "g.asc", &format!("{head}{body}"));
            let e = read(&p).unwrap_err().to_string();
            assert!(e.contains(says), "{body:?}: {e}");
        }
        let p = write(
            d.path(),
            "h.asc",
            "ncols 2\nnrows 2\nxllcorner 0\ncellsize 1\n1 2 3 4\n",
        );
        assert!(read(&p).unwrap_err().to_string().contains("no yllcorner"));
        let p = write(
            d.path(),
            "big.asc",
            "ncols 100000\nnrows 100000\nxllcorner 0\nyllcorner 0\ncellsize 1\n1\n",
        );
        assert!(read(&p).unwrap_err().to_string().contains("100000 × 100000 grid"));
        let p = write(
            d.path(),
            "dx.asc",
            "ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ndx 1\ndy 2\n1 2 3 4\n",
        );
        assert!(read(&p).unwrap_err().to_string().contains("square cells"));
    }
}
