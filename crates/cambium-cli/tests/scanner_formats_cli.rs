//! The scanners' and robots' formats end to end: a simulated TLS scan written as an E57 scan
//! with its pose is read back in the file's frame, its scan position taken from the pose, and
//! inventoried as the LAZ is (and keeps its position when converted to LAZ); written as a PCL binary PCD (a SLAM map's format), it gives the
//! same trees too.

mod common;
use common::cambium;

use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Writes `cloud` as one E57 scan whose scanner stands at `origin`, turned by `yaw` about z:
/// the points are stored in the scan's own frame, as scanners export them.
fn write_e57(cloud: &cambium::cloud::PointCloud, origin: [f64; 3], yaw: f64, path: &Path) {
    use e57::{Quaternion, Record, RecordValue, Transform, Translation};
    let mut w = e57::E57Writer::from_file(path, "plot").unwrap();
    let proto = vec![
        Record::CARTESIAN_X_F64,
        Record::CARTESIAN_Y_F64,
        Record::CARTESIAN_Z_F64,
    ];
    let mut pc = w.add_pointcloud("scan-1", proto).unwrap();
    pc.set_transform(Some(Transform {
        rotation: Quaternion {
            w: (yaw / 2.0).cos(),
            x: 0.0,
            y: 0.0,
            z: (yaw / 2.0).sin(),
        },
        translation: Translation {
            x: origin[0],
            y: origin[1],
            z: origin[2],
        },
    }));
    let (c, sn) = (yaw.cos(), yaw.sin());
    for i in 0..cloud.len() {
        let (dx, dy, dz) = (
            cloud.x[i] - origin[0],
            cloud.y[i] - origin[1],
            cloud.z[i] - origin[2],
        );
        pc.add_point(vec![
            RecordValue::Double(c * dx + sn * dy),
            RecordValue::Double(-sn * dx + c * dy),
            RecordValue::Double(dz),
        ])
        .unwrap();
    }
    pc.finalize().unwrap();
    w.finalize().unwrap();
}

/// Writes `cloud` as a binary PCD of f32 x y z and a u16 ring field, as SLAM systems save maps.
fn write_pcd(cloud: &cambium::cloud::PointCloud, path: &Path) {
    let n = cloud.len();
    let mut b = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z ring\nSIZE 4 4 4 2\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    .into_bytes();
    for i in 0..n {
        for v in [cloud.x[i], cloud.y[i], cloud.z[i]] {
            b.extend_from_slice(&(v as f32).to_le_bytes());
        }
        b.extend_from_slice(&((i % 16) as u16).to_le_bytes());
    }
    std::fs::write(path, b).unwrap();
}

#[test]
fn an_e57_scan_is_inventoried_in_its_frame_from_its_pose() {
    let d = tempfile::tempdir().unwrap();
    let prefix = d.path().join("plot");
    common::simulate(
        &prefix,
        &[
            "--plot-size",
            "24",
            "--step-deg",
            "0.15",
            "--positions",
            "1,2",
            "--seed",
            "3",
        ],
    );
    let laz = d.path().join("plot.laz");
    let cloud = cambium::io::read_path(&laz).unwrap();
    let e57 = d.path().join("plot.e57");
    let origin = [1.0, 2.0, 1.5];
    write_e57(&cloud, origin, 0.5, &e57);
    // Back in the file's frame, to the E57's precision.
    let (code, out, err) = cambium(&["info", s(&e57), "--json"]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["format"], "e57");
    assert_eq!(j["point_count"].as_u64().unwrap() as usize, cloud.len());
    let o: Vec<f64> = j["scan_origins"][0]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(o, origin.to_vec());
    let back = d.path().join("back.laz");
    let (code, _, err) = cambium(&["convert", s(&e57), s(&back), "-q"]);
    assert_eq!(code, 0, "{err}");
    let b = cambium::io::read_path(&back).unwrap();
    let worst = (0..b.len())
        .map(|i| {
            (b.x[i] - cloud.x[i])
                .abs()
                .max((b.y[i] - cloud.y[i]).abs())
                .max((b.z[i] - cloud.z[i]).abs())
        })
        .fold(0.0, f64::max);
    assert!(worst < 2e-3, "{worst}");
    // The inventory takes the scan position from the pose and finds the trees the LAZ gives.
    let run = |input: &Path| {
        let (code, out, err) = cambium(&[
            "inventory",
            s(input),
            "-o",
            s(&d.path().join("t.csv")),
            "--json",
            "-q",
        ]);
        assert_eq!(code, 0, "{err}");
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    let (je, jl) = (run(&e57), run(&laz));
    assert_eq!(je["scan_positions"], serde_json::json!([origin]), "{je}");
    // Converted to LAZ, the scan keeps its position (cambium's VLR).
    assert_eq!(run(&back)["scan_positions"], serde_json::json!([origin]));
    let (ne, nl) = (je["trees"].as_i64().unwrap(), jl["trees"].as_i64().unwrap());
    assert!(nl > 5 && (ne - nl).abs() <= 1, "E57 {ne} trees, LAZ {nl}");
    let pcd = d.path().join("map.pcd");
    write_pcd(&cloud, &pcd);
    let np = run(&pcd)["trees"].as_i64().unwrap();
    assert!((np - nl).abs() <= 1, "PCD {np} trees, LAZ {nl}");
    // cambium reads E57 but does not write it.
    let (code, _, err) = cambium(&["convert", s(&laz), s(&d.path().join("out.e57"))]);
    assert!(code != 0 && err.contains("does not write"), "{err}");
}
