//! Point filters that keep a cloud's columns: crop to a box or a circle, keep classes, voxel
//! subsampling. Each streams (looks at one point at a time) except voxel subsampling, which
//! needs all points of a voxel.

use crate::cloud::PointCloud;
use crate::index::VoxelIndex;

/// Comma-separated numbers, e.g. `1.5,2,-3`.
pub fn parse_numbers(s: &str) -> Result<Vec<f64>, String> {
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{t}' is not a number"))
        })
        .collect()
}

/// A horizontal box, optionally bounded in z too.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropBox {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl CropBox {
    /// From `xmin,ymin,xmax,ymax` or `xmin,ymin,zmin,xmax,ymax,zmax`.
    pub fn parse(s: &str) -> Result<CropBox, String> {
        let v = parse_numbers(s)?;
        let b = match v.len() {
            4 => CropBox {
                min: [v[0], v[1], f64::NEG_INFINITY],
                max: [v[2], v[3], f64::INFINITY],
            },
            6 => CropBox {
                min: [v[0], v[1], v[2]],
                max: [v[3], v[4], v[5]],
            },
            n => {
                return Err(format!(
                    "expected 4 values (xmin,ymin,xmax,ymax) or 6 (xmin,ymin,zmin,xmax,ymax,zmax), got {n}"
                ))
            }
        };
        if (0..3).any(|k| b.min[k] > b.max[k]) {
            return Err("a minimum is larger than its maximum".into());
        }
        Ok(b)
    }

    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }
}

/// A vertical cylinder of radius `r` around `(x, y)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropCircle {
    pub x: f64,
    pub y: f64,
    pub r: f64,
}

impl CropCircle {
    /// From `x,y,r`.
    pub fn parse(s: &str) -> Result<CropCircle, String> {
        let v = parse_numbers(s)?;
        if v.len() != 3 {
            return Err(format!("expected x,y,r, got {} values", v.len()));
        }
        if v[2].is_nan() || v[2] < 0.0 {
            return Err("the radius must be ≥ 0".into());
        }
        Ok(CropCircle {
            x: v[0],
            y: v[1],
            r: v[2],
        })
    }

    pub fn contains(&self, p: [f64; 3]) -> bool {
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        dx * dx + dy * dy <= self.r * self.r
    }
}

/// Keeps the points inside the box.
pub fn crop_box(cloud: &PointCloud, b: &CropBox) -> PointCloud {
    let keep: Vec<bool> = cloud.points().map(|p| b.contains(p)).collect();
    cloud.filter(&keep)
}

/// Keeps the points inside the circle.
pub fn crop_circle(cloud: &PointCloud, c: &CropCircle) -> PointCloud {
    let keep: Vec<bool> = cloud.points().map(|p| c.contains(p)).collect();
    cloud.filter(&keep)
}

/// Keeps the points whose class is listed. A cloud without classes keeps nothing unless 0 or 1
/// is listed (unclassified).
pub fn keep_classes(cloud: &PointCloud, classes: &[u8]) -> PointCloud {
    let keep: Vec<bool> = match &cloud.classification {
        Some(c) => c.iter().map(|v| classes.contains(v)).collect(),
        None => vec![classes.contains(&0) || classes.contains(&1); cloud.len()],
    };
    cloud.filter(&keep)
}

/// One point per voxel of edge `size`: the point nearest the centroid of the voxel's points
/// (as PDAL's `filters.voxelcentroidnearestneighbor`), so kept points are real measurements.
/// The grid is anchored at the cloud's minimum corner; output order follows the input order.
pub fn voxel_subsample(cloud: &PointCloud, size: f64) -> PointCloud {
    if cloud.is_empty() {
        return cloud.clone();
    }
    let pts: Vec<[f64; 3]> = cloud.points().collect();
    let b = cloud.bounds();
    let vox = VoxelIndex::build(&pts, size, b.min);
    let mut keep = vec![false; cloud.len()];
    for (_, idx) in vox.iter() {
        let mut c = [0.0; 3];
        for &i in idx {
            for k in 0..3 {
                c[k] += pts[i as usize][k];
            }
        }
        let n = idx.len() as f64;
        let c = c.map(|v| v / n);
        let best = idx
            .iter()
            .min_by(|&&a, &&b| {
                let da: f64 = (0..3).map(|k| (pts[a as usize][k] - c[k]).powi(2)).sum();
                let db: f64 = (0..3).map(|k| (pts[b as usize][k] - c[k]).powi(2)).sum();
                da.total_cmp(&db).then(a.cmp(&b))
            })
            .unwrap();
        keep[*best as usize] = true;
    }
    cloud.filter(&keep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crops() {
        let c = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [5.0, 5.0, 1.0], [10.0, 0.0, 2.0]]);
        let b = CropBox::parse("-1,-1,6,6").unwrap();
        assert_eq!(crop_box(&c, &b).len(), 2);
        let b = CropBox::parse("-1,-1,0.5,6,6,2").unwrap();
        assert_eq!(crop_box(&c, &b).len(), 1);
        let r = CropCircle::parse("10,0,1").unwrap();
        assert_eq!(crop_circle(&c, &r).x, vec![10.0]);
        assert!(CropBox::parse("1,2,3").is_err());
        assert!(CropBox::parse("5,0,1,1").is_err());
        assert!(CropCircle::parse("1,2,-3").is_err());
    }

    #[test]
    fn voxel_keeps_one_real_point_per_cell() {
        let c = PointCloud::from_xyz(&[
            [0.01, 0.01, 0.0],
            [0.05, 0.05, 0.0],
            [0.09, 0.09, 0.0],
            [0.5, 0.5, 0.5],
        ]);
        let v = voxel_subsample(&c, 0.1);
        assert_eq!(v.len(), 2);
        assert_eq!(v.point(0), [0.05, 0.05, 0.0]);
    }

    #[test]
    fn classes() {
        let mut c = PointCloud::from_xyz(&[[0.0; 3], [1.0; 3], [2.0; 3]]);
        c.classification = Some(vec![2, 5, 2]);
        assert_eq!(keep_classes(&c, &[2]).len(), 2);
    }
}
