//! The highest point of each cell, gathered one point at a time: what a highest-point canopy
//! model (lidR's `p2r()`) and the treetop detector need of a cloud, so that both can be built
//! while a file streams past, in memory proportional to the raster rather than to the cloud.

use super::chm::{CanopyPoints, ChmError, MAX_CELLS};
use crate::raster::Raster;

/// Per cell, the highest point so far: by `key` (the height above ground for a canopy height
/// model; the elevation for a surface model), with that point's height above ground and its
/// position (as f32 offsets from the cell's corner: within a micrometre), how many first
/// returns fell in it (every point when return numbers are unknown) and the keys of the two
/// highest (how deep first returns enter the foliage: `apex::foliage_extinction`).
#[derive(Clone, Debug)]
pub struct HighestPoints {
    /// Cell geometry, and the key of each cell's highest point (`nodata` when empty).
    pub key: Raster,
    h: Vec<f64>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    /// The key in full precision (to take a terrain off it later).
    key64: Vec<f64>,
    first_returns: Vec<u32>,
    /// The keys of the two highest first returns (NEG_INFINITY until there are two).
    first_top2: Vec<[f32; 2]>,
    /// Points that fell outside the grid (left out).
    pub outside: u64,
}

impl HighestPoints {
    /// An empty grid covering `[xmin, xmax] × [ymin, ymax]`, cells of `res` aligned on
    /// multiples of `res`. Refuses a bad resolution, an empty or non-finite extent, and more
    /// than [`MAX_CELLS`] cells, before allocating.
    pub fn new(xmin: f64, ymin: f64, xmax: f64, ymax: f64, res: f64) -> Result<HighestPoints, ChmError> {
        if !(res > 0.0 && res.is_finite()) {
            return Err(ChmError::BadResolution(res));
        }
        if !(xmin.is_finite() && ymin.is_finite() && xmax.is_finite() && ymax.is_finite())
            || xmin > xmax
            || ymin > ymax
        {
            return Err(ChmError::Empty);
        }
        let cells = ((xmax - xmin) / res + 2.0) * ((ymax - ymin) / res + 2.0);
        if cells > MAX_CELLS {
            return Err(ChmError::TooLarge { cells, res });
        }
        let key = Raster::covering(xmin, ymin, xmax, ymax, res);
        let n = key.data.len();
        Ok(HighestPoints {
            key,
            h: vec![f64::NAN; n],
            dx: vec![0.0; n],
            dy: vec![0.0; n],
            key64: vec![0.0; n],
            first_returns: vec![0; n],
            first_top2: vec![[f32::NEG_INFINITY; 2]; n],
            outside: 0,
        })
    }

    /// The grid of `pts` over their extent; with `z`, cells keep their highest point by
    /// elevation (a surface model), else by `pts.h`. Points with a non-finite coordinate,
    /// height or elevation are left out.
    pub fn of_points(pts: &CanopyPoints, z: Option<&[f64]>, res: f64) -> Result<HighestPoints, ChmError> {
        let usable = |i: usize| {
            pts.x[i].is_finite()
                && pts.y[i].is_finite()
                && pts.h[i].is_finite()
                && z.is_none_or(|z| z[i].is_finite())
        };
        let [x0, y0, x1, y1] = super::chm::extent(pts, usable).ok_or(ChmError::Empty)?;
        let mut g = HighestPoints::new(x0, y0, x1, y1, res)?;
        for i in (0..pts.x.len()).filter(|&i| usable(i)) {
            g.add(pts.x[i], pts.y[i], pts.h[i], z.map(|z| z[i]), pts.is_first(i));
        }
        Ok(g)
    }

    /// One point: height above ground `h` and, for a surface model, elevation `z` (the key);
    /// `first` when it is a first return (or return numbers are unknown). Of equal keys the
    /// first added stays. Non-finite values are left out.
    #[inline]
    pub fn add(&mut self, x: f64, y: f64, h: f64, z: Option<f64>, first: bool) {
        let key = z.unwrap_or(h);
        if !(x.is_finite() && y.is_finite() && h.is_finite() && key.is_finite()) {
            return;
        }
        let Some((c, r)) = self.key.cell_of(x, y) else {
            self.outside += 1;
            return;
        };
        let k = r * self.key.nx + c;
        if first {
            self.first_returns[k] = self.first_returns[k].saturating_add(1);
            let t = &mut self.first_top2[k];
            let v = key as f32;
            if v > t[0] {
                *t = [v, t[0]];
            } else if v > t[1] {
                t[1] = v;
            }
        }
        let cur = self.key.data[k];
        if cur == self.key.nodata || key as f32 > cur {
            let res = self.key.res;
            self.key.data[k] = key as f32;
            self.h[k] = h;
            self.key64[k] = key;
            self.dx[k] = (x - (self.key.x0 + c as f64 * res)) as f32;
            self.dy[k] = (y - (self.key.y0 - (r + 1) as f64 * res)) as f32;
        }
    }

    /// For a grid keyed by elevation whose heights were not known when it was gathered: each
    /// cell's height above ground becomes its point's elevation less `terrain` there.
    pub fn subtract_terrain(&mut self, terrain: &(impl crate::terrain::TerrainModel + ?Sized)) {
        let cells: Vec<usize> = (0..self.h.len())
            .filter(|&k| self.key.data[k] != self.key.nodata)
            .collect();
        let (x, y): (Vec<f64>, Vec<f64>) = cells
            .iter()
            .map(|&k| {
                let p = self.point(k).expect("a filled cell");
                (p.0, p.1)
            })
            .unzip();
        for (&k, g) in cells.iter().zip(terrain.heights(&x, &y)) {
            self.h[k] = self.key64[k] - g;
        }
    }

    /// Cells holding a point.
    pub fn filled(&self) -> usize {
        self.key.filled()
    }

    /// The height above ground of each cell's highest point, on the same grid.
    pub fn heights(&self) -> Raster {
        let mut r = self.key.clone();
        for (v, h) in r.data.iter_mut().zip(&self.h) {
            if *v != r.nodata {
                *v = *h as f32;
            }
        }
        r
    }

    /// The highest point of cell `k` (row-major): x, y, key, height above ground.
    pub fn point(&self, k: usize) -> Option<(f64, f64, f32, f64)> {
        let v = self.key.data[k];
        if v == self.key.nodata {
            return None;
        }
        let (c, r) = (k % self.key.nx, k / self.key.nx);
        let res = self.key.res;
        Some((
            self.key.x0 + c as f64 * res + self.dx[k] as f64,
            self.key.y0 - (r + 1) as f64 * res + self.dy[k] as f64,
            v,
            self.h[k],
        ))
    }

    /// The keys of the two highest first returns of cell `k`, when it has two.
    pub fn first_top2(&self, k: usize) -> Option<[f32; 2]> {
        let t = self.first_top2[k];
        t[1].is_finite().then_some(t)
    }

    /// First returns in cell `k` (row-major).
    pub fn first_returns(&self, k: usize) -> u32 {
        self.first_returns[k]
    }

    /// The cells (row-major index, centre) whose centres lie within `reach` of (x, y), and a
    /// ring of cells beyond, so that every point within `reach` is in one of them.
    pub fn cells_near(&self, x: f64, y: f64, reach: f64) -> impl Iterator<Item = (usize, [f64; 2])> + '_ {
        let g = &self.key;
        let span = (reach / g.res).ceil() as isize + 1;
        let c0 = ((x - g.x0) / g.res).floor() as isize;
        let r0 = ((g.y0 - y) / g.res).floor() as isize;
        let rows = (r0 - span).max(0)..=(r0 + span).min(g.ny as isize - 1);
        rows.flat_map(move |r| ((c0 - span).max(0)..=(c0 + span).min(g.nx as isize - 1)).map(move |c| (r, c)))
            .map(move |(r, c)| {
                let centre = [g.x0 + (c as f64 + 0.5) * g.res, g.y0 - (r as f64 + 0.5) * g.res];
                (r as usize * g.nx + c as usize, centre)
            })
    }

    /// The highest of the cells' highest points within `reach` of (x, y), by key.
    pub fn highest_within(&self, x: f64, y: f64, reach: f64) -> Option<(f64, f64, f32, f64)> {
        self.cells_near(x, y, reach)
            .filter_map(|(k, _)| self.point(k))
            .filter(|p| (p.0 - x).hypot(p.1 - y) <= reach)
            .fold(None, |best: Option<(f64, f64, f32, f64)>, p| {
                if best.is_none_or(|b| p.2 > b.2) {
                    Some(p)
                } else {
                    best
                }
            })
    }
}

use crate::io::Fields;

/// What the streams that gather the ground read: the geometry and the classes.
const WITH_CLASSES: Fields = Fields {
    classification: true,
    ..Fields::XYZ_RETURNS
};

/// Why a streamed grid could not be made.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    #[error(transparent)]
    Read(#[from] crate::io::Error),
    /// The header's bounds give no usable grid (empty, absurd, or too many cells).
    #[error("{0}")]
    Grid(#[from] ChmError),
}

/// The highest point of each cell of a LAS/LAZ file, read chunk by chunk (in memory: the grid
/// and one chunk), over the header's bounds, with the file's CRS on the grid. Heights above
/// ground are z itself, or z less `terrain` at the point; with `key_by_elevation` cells keep
/// their highest point by z (a surface model), else by height. Points outside the header's
/// bounds are counted in [`HighestPoints::outside`], not added: a caller should then read the
/// whole cloud instead.
pub fn highest_points_of_las(
    path: &std::path::Path,
    res: f64,
    terrain: Option<&dyn crate::terrain::TerrainModel>,
    key_by_elevation: bool,
    progress: &dyn crate::io::Progress,
) -> Result<HighestPoints, StreamError> {
    let mut chunks = crate::io::las::LasChunks::open_fields(path, Fields::XYZ_RETURNS)?;
    let mut g = grid_of_header(chunks.header(), res)?;
    each_chunk(&mut chunks, "reading", progress, |c| {
        let ground = terrain.map(|t| t.heights(&c.x, &c.y));
        let first = |i: usize| c.return_number.as_ref().is_none_or(|r| r[i] <= 1);
        for i in 0..c.len() {
            let h = c.z[i] - ground.as_ref().map_or(0.0, |g| g[i]);
            g.add(c.x[i], c.y[i], h, key_by_elevation.then_some(c.z[i]), first(i));
        }
        true
    })?;
    Ok(g)
}

/// In one pass over a LAS/LAZ file: each cell's highest point by elevation (heights not yet
/// known: take them with [`HighestPoints::subtract_terrain`]) and the ground-class (2) points.
/// A file whose first chunk holds no ground point is taken for unclassified: the pass stops
/// there with no ground (the caller then reads it whole, to classify its ground).
pub fn highest_points_and_ground_of_las(
    path: &std::path::Path,
    res: f64,
    progress: &dyn crate::io::Progress,
) -> Result<(HighestPoints, Vec<[f64; 3]>), StreamError> {
    let mut chunks = crate::io::las::LasChunks::open_fields(path, WITH_CLASSES)?;
    let mut g = grid_of_header(chunks.header(), res)?;
    let mut ground = Vec::new();
    each_chunk(&mut chunks, "reading", progress, |c| {
        let first = |i: usize| c.return_number.as_ref().is_none_or(|r| r[i] <= 1);
        for i in 0..c.len() {
            g.add(c.x[i], c.y[i], c.z[i], Some(c.z[i]), first(i));
        }
        push_ground(c, &mut ground)
    })?;
    Ok((g, ground))
}

/// The ground-class (2) points of a LAS/LAZ file, read chunk by chunk; empty when it has none
/// in its first chunk (taken for unclassified, as above).
pub fn ground_points_of_las(
    path: &std::path::Path,
    progress: &dyn crate::io::Progress,
) -> Result<Vec<[f64; 3]>, crate::io::Error> {
    let mut chunks = crate::io::las::LasChunks::open_fields(path, WITH_CLASSES)?;
    let mut out = Vec::new();
    each_chunk(&mut chunks, "reading the ground", progress, |c| {
        push_ground(c, &mut out)
    })?;
    Ok(out)
}

fn grid_of_header(h: &crate::io::las::LasHeader, res: f64) -> Result<HighestPoints, ChmError> {
    let b = h.bounds;
    let mut g = HighestPoints::new(b.min[0], b.min[1], b.max[0], b.max[1], res)?;
    g.key.crs = h.crs.clone();
    Ok(g)
}

/// Feeds every chunk to `each` until it returns false, with progress over the points.
fn each_chunk(
    chunks: &mut crate::io::las::LasChunks,
    what: &str,
    progress: &dyn crate::io::Progress,
    mut each: impl FnMut(&crate::PointCloud) -> bool,
) -> Result<(), crate::io::Error> {
    progress.start(chunks.header().point_count, what);
    while let Some(c) = chunks.next_chunk()? {
        progress.inc(c.len() as u64);
        if !each(&c) {
            break;
        }
    }
    progress.finish();
    Ok(())
}

/// Adds a chunk's ground-class points; false when there are none so far (an unclassified
/// file: reading on would be wasted).
fn push_ground(c: &crate::PointCloud, out: &mut Vec<[f64; 3]>) -> bool {
    if let Some(cls) = &c.classification {
        out.extend(
            (0..c.len())
                .filter(|&i| cls[i] == crate::cloud::class::GROUND)
                .map(|i| c.point(i)),
        );
    }
    !out.is_empty()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_cell_keeps_its_highest_point_exactly() {
        let x = [500_000.13, 500_000.37, 500_001.9, f64::NAN];
        let y = [5_200_000.21, 5_200_000.44, 5_200_001.1, 5_200_000.0];
        let h = [10.0, 12.5, 3.0, 99.0];
        let g = HighestPoints::of_points(&CanopyPoints::new(&x, &y, &h), None, 0.5).unwrap();
        assert_eq!(g.filled(), 2, "the NaN point is left out");
        let (px, py, key, ph) = g.highest_within(500_000.3, 5_200_000.3, 0.5).unwrap();
        assert!((px - 500_000.37).abs() < 1e-4 && (py - 5_200_000.44).abs() < 1e-4);
        assert_eq!((key, ph), (12.5, 12.5));
        assert_eq!(g.heights().value_at(500_001.9, 5_200_001.1), Some(3.0));
    }

    #[test]
    fn with_elevations_the_key_is_z_and_the_height_travels_with_it() {
        let (x, y) = ([0.1, 0.2], [0.1, 0.2]);
        let (h, z) = ([5.0, 4.0], [100.0, 101.0]);
        let g = HighestPoints::of_points(&CanopyPoints::new(&x, &y, &h), Some(&z), 1.0).unwrap();
        let (_, _, key, ph) = g.highest_within(0.0, 0.0, 1.0).unwrap();
        assert_eq!((key, ph), (101.0, 4.0));
    }

    #[test]
    fn its_key_raster_is_the_p2r_canopy_model() {
        let mut r = crate::rng::Stream::new(3);
        let (mut x, mut y, mut h) = (vec![], vec![], vec![]);
        for _ in 0..5000 {
            x.push(1000.0 + 30.0 * r.uniform());
            y.push(2000.0 + 20.0 * r.uniform());
            h.push(25.0 * r.uniform());
        }
        let pts = CanopyPoints::new(&x, &y, &h);
        let g = HighestPoints::of_points(&pts, None, 0.5).unwrap();
        let chm = super::super::rasterize_canopy(&pts, 0.5, &super::super::ChmMethod::p2r()).unwrap();
        assert_eq!(g.key, chm);
        assert_eq!(g.heights(), chm);
    }

    #[test]
    fn absurd_grids_are_refused_before_allocating() {
        assert!(matches!(
            HighestPoints::new(0.0, 0.0, 1e7, 1e7, 0.5),
            Err(ChmError::TooLarge { .. })
        ));
        assert!(matches!(
            HighestPoints::new(0.0, 0.0, 1.0, 1.0, 0.0),
            Err(ChmError::BadResolution(_))
        ));
        assert!(matches!(
            HighestPoints::new(1.0, 0.0, 0.0, 1.0, 0.5),
            Err(ChmError::Empty)
        ));
        let mut g = HighestPoints::new(0.0, 0.0, 1.0, 1.0, 0.5).unwrap();
        g.add(5.0, 5.0, 1.0, None, true);
        assert_eq!((g.outside, g.filled()), (1, 0));
    }
}
