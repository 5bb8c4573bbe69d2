//! The simulator's `rostopic echo -p` exports read back by cambium's ROS CSV reader.

use cambium::io::ros_csv::{pose_at, read_poses, read_scans};
use cambium::io::NoProgress;
use cambium_sim::run::{simulate, SceneKind, SensorKind, SimConfig};

#[test]
fn scan2d_exports_read_back() {
    let d = tempfile::tempdir().unwrap();
    let prefix = d.path().join("park");
    let mut cfg = SimConfig::default();
    cfg.scan2d.duration_s = 2.0;
    let sum = simulate(
        &cfg,
        SceneKind::Parkland,
        SensorKind::Scan2d,
        5,
        &prefix,
        &NoProgress,
    )
    .unwrap();
    assert_eq!(sum.scans, 80);
    let scans = read_scans(&d.path().join("park_scans.csv")).unwrap();
    assert_eq!(scans.len(), 80);
    assert_eq!(scans[0].ranges.len(), 962);
    assert!((scans[1].time - scans[0].time - 0.025).abs() < 1e-6);
    assert!(scans.iter().flat_map(|s| &s.ranges).any(|r| r.is_finite()));
    assert!(scans
        .iter()
        .flat_map(|s| &s.ranges)
        .all(|r| !r.is_finite() || (0.1..=30.0).contains(r)));
    let est = read_poses(&d.path().join("park_poses.csv")).unwrap();
    let truth = read_poses(&d.path().join("park_poses_true.csv")).unwrap();
    assert_eq!(est.len(), 80);
    let p = pose_at(&est, scans[10].time).unwrap();
    assert!((p.x - est[10].x).abs() < 1e-6 && (p.yaw - est[10].yaw).abs() < 1e-6);
    // The estimate strays from the truth, but by at most the SLAM error bound.
    let worst = est
        .iter()
        .zip(&truth)
        .map(|(a, b)| (a.x - b.x).hypot(a.y - b.y))
        .fold(0.0, f64::max);
    assert!(worst <= cfg.scan2d.slam_error_m + 1e-6, "{worst}");
}
