//! GeoTIFF output of a [`Raster`]: a float32 band with the model pixel scale and tie point, the
//! GeoKey directory naming the EPSG code (or the WKT as a citation), and GDAL's no-data tag.

use super::error::{Error, Result};
use crate::raster::Raster;
use std::path::Path;
use tiff::encoder::{colortype, TiffEncoder};
use tiff::tags::Tag;

pub fn write(r: &Raster, path: &Path) -> Result<()> {
    let out = super::AtomicFile::create(path)?;
    let file = out.file()?;
    let err = |e: tiff::TiffError| Error::format(path, format!("GeoTIFF writer: {e}"));
    let mut enc = TiffEncoder::new(std::io::BufWriter::new(file)).map_err(err)?;
    let mut img = enc
        .new_image::<colortype::Gray32Float>(r.nx as u32, r.ny as u32)
        .map_err(err)?;
    let e = img.encoder();
    e.write_tag(Tag::Unknown(33550), &[r.res, r.res, 0.0][..])
        .map_err(err)?;
    e.write_tag(Tag::Unknown(33922), &[0.0, 0.0, 0.0, r.x0, r.y0, 0.0][..])
        .map_err(err)?;
    let mut keys: Vec<u16> = vec![1, 1, 0, 0];
    let mut citation = String::new();
    let geographic = r
        .crs
        .as_ref()
        .and_then(|c| c.epsg)
        .is_some_and(|e| (4000..5000).contains(&e));
    keys.extend_from_slice(&[1024, 0, 1, if geographic { 2 } else { 1 }]);
    keys.extend_from_slice(&[1025, 0, 1, 1]); // PixelIsArea
    if let Some(crs) = &r.crs {
        if let Some(epsg) = crs.epsg {
            keys.extend_from_slice(&[if geographic { 2048 } else { 3072 }, 0, 1, epsg.min(65535) as u16]);
        } else if let Some(w) = &crs.wkt {
            citation = format!("{w}|");
            keys.extend_from_slice(&[1026, 34737, citation.len() as u16, 0]);
        }
        if let Some(v) = crs.vertical_epsg {
            keys.extend_from_slice(&[4096, 0, 1, v.min(65535) as u16]);
        }
    }
    keys[3] = ((keys.len() - 4) / 4) as u16;
    e.write_tag(Tag::Unknown(34735), &keys[..]).map_err(err)?;
    if !citation.is_empty() {
        e.write_tag(Tag::Unknown(34737), citation.as_str()).map_err(err)?;
    }
    let nodata = format!("{}", r.nodata);
    e.write_tag(Tag::Unknown(42113), nodata.as_str()).map_err(err)?;
    img.write_data(&r.data).map_err(err)?;
    drop(enc);
    out.commit()
}
