//! E57 (ASTM E2807), the interchange format terrestrial scanners export (FARO, Leica, Riegl,
//! Trimble): every scan of the file, each moved into the file's frame by its pose, as one
//! cloud. A point's `point_source_id` is its scan's number (from 1, in file order), and the
//! scans' origins, where the scanner stood, are kept in `scan_origins` so that the inventory
//! knows the scan positions. Intensity and colour, normalised by the file's limits, are scaled
//! to LAS's 16 bits. Points whose coordinates the file marks invalid (no return) are left out.
//! E57 states no CRS in a form cambium reads: the cloud has none.

use super::error::{Error, Result};
use super::Progress;
use crate::cloud::PointCloud;
use std::path::Path;

/// The most points cambium reads from one E57 file (the scans' record counts are checked
/// before anything is allocated).
const MAX_POINTS: u64 = 2_000_000_000;

pub fn read(path: &Path, progress: &dyn Progress) -> Result<PointCloud> {
    let err = |e: ::e57::Error| Error::format(path, format!("E57: {e}"));
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut reader = ::e57::E57Reader::new(std::io::BufReader::with_capacity(1 << 20, file)).map_err(err)?;
    let scans = reader.pointclouds();
    let records: u64 = scans.iter().map(|s| s.records).sum();
    // A record takes at least one bit, even with every field constant.
    if records > MAX_POINTS || records > size.saturating_mul(8) {
        return Err(Error::format(
            path,
            format!("the scans promise {records} points, impossible in a {size}-byte file (or over {MAX_POINTS}): refusing to read"),
        ));
    }
    if scans.len() > u16::MAX as usize {
        return Err(Error::format(
            path,
            format!("{} scans: at most {} can be told apart", scans.len(), u16::MAX),
        ));
    }
    let with_intensity = scans.iter().any(|s| s.has_intensity());
    let with_colour = scans.iter().any(|s| s.has_color());
    let mut c = PointCloud::default();
    c.reserve(records.min(1 << 26) as usize);
    let (mut intensity, mut rgb, mut scan) = (Vec::new(), Vec::new(), Vec::new());
    let mut invalid = 0u64;
    progress.start(records, "reading E57");
    for (k, s) in scans.iter().enumerate() {
        let mut points = reader.pointcloud_simple(s).map_err(err)?;
        points.apply_pose(true);
        points.spherical_to_cartesian(true);
        points.intensity_to_color(false);
        for p in points {
            let p = p.map_err(err)?;
            let ::e57::CartesianCoordinate::Valid { x, y, z } = p.cartesian else {
                invalid += 1;
                continue;
            };
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                return Err(Error::format(
                    path,
                    format!("scan {} holds a point at ({x}, {y}, {z})", k + 1),
                ));
            }
            c.x.push(x);
            c.y.push(y);
            c.z.push(z);
            let unit = |v: f32| (v.clamp(0.0, 1.0) as f64 * 65535.0).round() as u16;
            if with_intensity {
                intensity.push(p.intensity.map_or(0, unit));
            }
            if with_colour {
                rgb.push(
                    p.color
                        .map_or([0; 3], |c| [unit(c.red), unit(c.green), unit(c.blue)]),
                );
            }
            scan.push(k as u16 + 1);
        }
        progress.inc(s.records);
        // A scan's local frame has the scanner at its origin; its pose carries it into the file's.
        let t = s.transform.clone().unwrap_or_default();
        c.scan_origins
            .push([t.translation.x, t.translation.y, t.translation.z]);
    }
    progress.finish();
    if invalid > 0 {
        tracing::info!(
            "{}: {invalid} points marked invalid (no return) left out",
            path.display()
        );
    }
    c.intensity = with_intensity.then_some(intensity);
    c.rgb = with_colour.then_some(rgb);
    c.point_source_id = Some(scan);
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::NoProgress;
    use ::e57::{Quaternion, Record, RecordValue, Transform, Translation};

    /// Writes scans of (x, y, z, intensity 0–1) with their poses.
    fn write(path: &Path, scans: &[(Vec<[f64; 4]>, Option<Transform>)]) {
        let mut w = ::e57::E57Writer::from_file(path, "file-guid").unwrap();
        for (k, (pts, pose)) in scans.iter().enumerate() {
            let proto = vec![
                Record::CARTESIAN_X_F64,
                Record::CARTESIAN_Y_F64,
                Record::CARTESIAN_Z_F64,
                Record {
                    name: ::e57::RecordName::Intensity,
                    data_type: ::e57::RecordDataType::UNIT_F32,
                },
            ];
            let mut pc = w.add_pointcloud(&format!("scan-{k}"), proto).unwrap();
            pc.set_transform(pose.clone());
            for p in pts {
                pc.add_point(vec![
                    RecordValue::Double(p[0]),
                    RecordValue::Double(p[1]),
                    RecordValue::Double(p[2]),
                    RecordValue::Single(p[3] as f32),
                ])
                .unwrap();
            }
            pc.finalize().unwrap();
        }
        w.finalize().unwrap();
    }

    #[test]
    fn scans_are_moved_by_their_poses_and_keep_their_origins() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("two.e57");
        // The second scan stands at (10, 5, 1), turned 90° about z: its local (1, 0, 0) is the
        // file's (10, 6, 1).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let pose = Transform {
            rotation: Quaternion {
                w: h,
                x: 0.0,
                y: 0.0,
                z: h,
            },
            translation: Translation {
                x: 10.0,
                y: 5.0,
                z: 1.0,
            },
        };
        write(
            &p,
            &[
                (vec![[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, 6.0, 1.0]], None),
                (vec![[1.0, 0.0, 0.0, 0.0]], Some(pose)),
            ],
        );
        assert_eq!(crate::io::detect(&p).unwrap(), crate::io::Format::E57);
        let c = crate::io::read_path(&p).unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!((c.x[0], c.y[0], c.z[0]), (1.0, 2.0, 3.0));
        let q = [c.x[2], c.y[2], c.z[2]];
        assert!(
            (q[0] - 10.0).abs() < 1e-9 && (q[1] - 6.0).abs() < 1e-9 && (q[2] - 1.0).abs() < 1e-9,
            "{q:?}"
        );
        assert_eq!(c.intensity, Some(vec![32768, 65535, 0]));
        assert_eq!(c.point_source_id, Some(vec![1, 1, 2]));
        assert_eq!(c.scan_origins, vec![[0.0, 0.0, 0.0], [10.0, 5.0, 1.0]]);
        // Kept through a selection, renumbered when appended.
        let mut two = c.select(&[2]);
        assert_eq!(two.scan_origins.len(), 2);
        two.append(&c);
        assert_eq!(two.point_source_id, Some(vec![2, 3, 3, 4]));
        assert_eq!(two.scan_origins.len(), 4);
    }

    #[test]
    fn a_cut_or_forged_file_is_an_error_not_a_panic() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("one.e57");
        let pts: Vec<[f64; 4]> = (0..5000).map(|i| [i as f64 * 0.01, 1.0, 2.0, 0.5]).collect();
        write(&p, &[(pts, None)]);
        let bytes = std::fs::read(&p).unwrap();
        for cut in [bytes.len() / 2, 100, 48] {
            let q = d.path().join("cut.e57");
            std::fs::write(&q, &bytes[..cut]).unwrap();
            let e = read(&q, &NoProgress).unwrap_err().to_string();
            assert!(e.contains("cut.e57") && e.contains("E57"), "{e}");
        }
        // Points of an empty file: none, and no error.
        let q = d.path().join("empty.e57");
        write(&q, &[]);
        assert_eq!(read(&q, &NoProgress).unwrap().len(), 0);
    }
}
