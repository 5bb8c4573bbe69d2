//! `cambium simulate` end to end: every scene and sensor writes its files, deterministically.

mod common;
use common::cambium;

#[test]
fn forest_tls_is_deterministic_and_has_truth() {
    let d = tempfile::tempdir().unwrap();
    let a = d.path().join("a");
    let b = d.path().join("b");
    for p in [&a, &b] {
        let (code, _, err) = cambium(&[
            "simulate",
            "--plot-size",
            "20",
            "--step-deg",
            "0.3",
            "--seed",
            "4",
            "-o",
            p.to_str().unwrap(),
            "-q",
        ]);
        assert_eq!(code, 0, "{err}");
    }
    let la = std::fs::read(a.with_extension("laz")).unwrap();
    let lb = std::fs::read(b.with_extension("laz")).unwrap();
    assert_eq!(la.len(), lb.len());
    let ta = std::fs::read_to_string(d.path().join("a_truth.csv")).unwrap();
    let tb = std::fs::read_to_string(d.path().join("b_truth.csv")).unwrap();
    assert_eq!(ta, tb, "same seed, same truth");
    assert!(ta.starts_with("tree_id,x,y,z_ground,dbh_m,height_m,lean_deg"));
    let (_, out, _) = cambium(&["info", a.with_extension("laz").to_str().unwrap(), "--json"]);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(j["point_count"].as_u64().unwrap() > 10_000);
    let names: Vec<&str> = j["extra_dimensions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"tree_id"));
}

#[test]
fn every_scene_and_sensor_writes_its_files() {
    let d = tempfile::tempdir().unwrap();
    let cases: &[(&str, &str, &[&str], &[&str])] = &[
        (
            "parkland",
            "scan2d",
            &["--duration", "3"],
            &[
                "_scans.csv",
                "_poses.csv",
                "_poses_true.csv",
                ".laz",
                "_truth.csv",
            ],
        ),
        (
            "orchard",
            "tls",
            &["--step-deg", "0.5"],
            &[".laz", "_after.laz", "_branches.csv", "_truth.csv"],
        ),
        (
            "forest",
            "uls",
            &["--plot-size", "20", "--pulse-density", "20"],
            &[".laz", "_truth.csv"],
        ),
    ];
    for (scene, sensor, extra, files) in cases {
        let prefix = d.path().join(format!("{scene}_{sensor}"));
        let mut args = vec![
            "simulate",
            "--scene",
            scene,
            "--sensor",
            sensor,
            "-o",
            prefix.to_str().unwrap(),
            "-q",
        ];
        args.extend_from_slice(extra);
        let (code, _, err) = cambium(&args);
        assert_eq!(code, 0, "{scene}/{sensor}: {err}");
        for f in *files {
            let p = format!("{}{f}", prefix.display());
            assert!(std::path::Path::new(&p).exists(), "{p} missing");
        }
    }
    let scans = std::fs::read_to_string(d.path().join("parkland_scan2d_scans.csv")).unwrap();
    let head = scans.lines().next().unwrap();
    assert!(
        head.starts_with("%time,field.header.seq")
            && head.contains("field.angle_increment")
            && head.ends_with("field.ranges961")
    );
    assert_eq!(scans.lines().count(), 1 + 120);
}

#[test]
fn bad_parameters_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("x");
    let (code, _, err) = cambium(&["simulate", "--step-deg", "0", "-o", p.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("--step-deg"), "{err}");
    let cfg = d.path().join("bad.toml");
    std::fs::write(&cfg, "[forest]\nplot_size_m = \"big\"\n").unwrap();
    let (code, _, err) = cambium(&[
        "simulate",
        "--config",
        cfg.to_str().unwrap(),
        "-o",
        p.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml"), "{err}");
    assert!(!p.with_extension("laz").exists());
}
