//! `cambium register`, `c2c`, `density`, `voxels`, `change` end to end on small synthetic clouds.

mod common;
use common::cambium;
use std::path::Path;

/// A ground plane with relief, four posts and a wall, at UTM-sized coordinates.
fn scene(shift: [f64; 3], yaw: f64) -> Vec<[f64; 3]> {
    let mut pts = Vec::new();
    let (s, c) = yaw.sin_cos();
    let mut push = |x: f64, y: f64, z: f64| {
        let (xr, yr) = (
            c * (x - 10.0) - s * (y - 10.0) + 10.0,
            s * (x - 10.0) + c * (y - 10.0) + 10.0,
        );
        pts.push([
            500_000.0 + xr + shift[0],
            5_000_000.0 + yr + shift[1],
            200.0 + z + shift[2],
        ]);
    };
    for i in 0..80 {
        for j in 0..80 {
            let (x, y) = (i as f64 * 0.25, j as f64 * 0.25);
            push(x, y, 0.2 * (x / 3.0).sin() + 0.1 * (y / 2.0).cos());
        }
    }
    for (px, py) in [(4.0, 4.0), (15.0, 5.0), (6.0, 14.0), (14.0, 16.0)] {
        for k in 0..400 {
            let a = k as f64 * 0.3;
            push(px + 0.15 * a.cos(), py + 0.15 * a.sin(), (k % 40) as f64 * 0.1);
        }
    }
    for i in 0..80 {
        for k in 0..20 {
            push(20.5, i as f64 * 0.25, k as f64 * 0.1);
        }
    }
    pts
}

fn write_xyz(p: &Path, pts: &[[f64; 3]]) {
    let mut t = String::from("x,y,z\n");
    for q in pts {
        t.push_str(&format!("{:.4},{:.4},{:.4}\n", q[0], q[1], q[2]));
    }
    std::fs::write(p, t).unwrap();
}

#[test]
fn register_then_compare() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("a.xyz"), d.path().join("b.xyz"));
    write_xyz(&a, &scene([0.0; 3], 0.0));
    write_xyz(&b, &scene([0.3, -0.2, 0.05], 0.02));
    let out = d.path().join("b_aligned.laz");
    for method in ["point-to-point", "point-to-plane"] {
        let (code, stdout, err) = cambium(&[
            "register",
            "--reference",
            a.to_str().unwrap(),
            "--moving",
            b.to_str().unwrap(),
            "--method",
            method,
            "-o",
            out.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(code, 0, "{err}");
        let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        let t = j["transform"].as_array().unwrap();
        assert_eq!(t.len(), 4);
        assert!(j["rmse_m"].as_f64().unwrap() < 0.01, "{method}: {j}");
        assert!(j["overlap"].as_f64().unwrap() > 0.95);
        assert!(j["iterations"].as_u64().unwrap() >= 1);
        // The rotation part undoes 0.02 rad of yaw.
        let r01 = t[0][1].as_f64().unwrap();
        assert!((r01 - 0.02f64.sin()).abs() < 1e-3, "{method}: {r01}");
    }
    let (code, stdout, err) = cambium(&["c2c", out.to_str().unwrap(), a.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{err}");
    let s: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert!(s["mean_m"].as_f64().unwrap() < 0.01, "{s}");
    for k in [
        "sd_m", "max_m", "p50_m", "p95_m", "p99_m", "sd_x_m", "sd_y_m", "sd_z_m",
    ] {
        assert!(s.get(k).is_some(), "{k}");
    }
    // A profile across the posts.
    let svg = d.path().join("profile.svg");
    let (code, _, err) = cambium(&[
        "profile",
        a.to_str().unwrap(),
        "--from",
        "500000,5000004",
        "--to",
        "500020,5000004",
        "--width",
        "0.4",
        "-o",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<circle"));
    // Far apart without a start: a clear error.
    let far = d.path().join("far.xyz");
    write_xyz(&far, &scene([500.0, 0.0, 0.0], 0.0));
    let (code, _, err) = cambium(&[
        "register",
        "--reference",
        a.to_str().unwrap(),
        "--moving",
        far.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert!(
        err.contains("far.xyz") && err.contains("no correspondences"),
        "{err}"
    );
    // Far apart and turned by 2 rad: the coarse start from the posts brings ICP home.
    let turned = d.path().join("turned.xyz");
    write_xyz(&turned, &scene([60.0, -30.0, 2.0], 2.0));
    let (code, stdout, err) = cambium(&[
        "register",
        "--reference",
        a.to_str().unwrap(),
        "--moving",
        turned.to_str().unwrap(),
        "--init",
        "features",
        "--method",
        "point-to-plane",
        "--max-distance",
        "0.3",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    // The two grids no longer coincide once turned: points fall between the reference's.
    assert!(j["rmse_m"].as_f64().unwrap() < 0.1, "{j}");
    assert!(j["coarse"]["pairs"].as_u64().unwrap() >= 4, "{j}");
    let r01 = j["transform"][0][1].as_f64().unwrap();
    assert!((r01 - 2f64.sin()).abs() < 1e-3, "{r01}");
    // Posts on a square grid look the same turned by 90°: refused, not guessed.
    let grid = |yaw: f64, shift: [f64; 2]| -> Vec<[f64; 3]> {
        let (s, c) = yaw.sin_cos();
        let mut pts = scene([0.0; 3], 0.0)[..6400].to_vec();
        for (i, j) in (0..3).flat_map(|i| (0..3).map(move |j| (i, j))) {
            for k in 0..400 {
                let a = k as f64 * 0.3;
                let (x, y) = (
                    4.0 + 6.0 * i as f64 + 0.15 * a.cos(),
                    4.0 + 6.0 * j as f64 + 0.15 * a.sin(),
                );
                pts.push([500_000.0 + x, 5_000_000.0 + y, 200.0 + (k % 40) as f64 * 0.1]);
            }
        }
        pts.iter()
            .map(|p| {
                let (x, y) = (p[0] - 500_010.0, p[1] - 5_000_010.0);
                [
                    c * x - s * y + 500_010.0 + shift[0],
                    s * x + c * y + 5_000_010.0 + shift[1],
                    p[2],
                ]
            })
            .collect()
    };
    let (g0, g1) = (d.path().join("grid0.xyz"), d.path().join("grid1.xyz"));
    write_xyz(&g0, &grid(0.0, [0.0; 2]));
    write_xyz(&g1, &grid(0.3, [30.0, 10.0]));
    let (code, _, err) = cambium(&[
        "register",
        "--reference",
        g0.to_str().unwrap(),
        "--moving",
        g1.to_str().unwrap(),
        "--init",
        "features",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("grid1.xyz") && err.contains("ambiguous"), "{err}");
    // Nothing stands up from a bare ground: a clear error.
    let bare = d.path().join("bare.xyz");
    write_xyz(&bare, &scene([0.0; 3], 0.0)[..6400]);
    let (code, _, err) = cambium(&[
        "register",
        "--reference",
        bare.to_str().unwrap(),
        "--moving",
        turned.to_str().unwrap(),
        "--init",
        "features",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("bare.xyz") && err.contains("keypoints"), "{err}");
}

#[test]
fn density_voxels_and_change() {
    let d = tempfile::tempdir().unwrap();
    let before = scene([0.0; 3], 0.0);
    // "Pruning": the posts lose their upper half.
    let after: Vec<[f64; 3]> = before
        .iter()
        .copied()
        .filter(|p| !(p[2] > 202.0 && p[0] < 500_020.0))
        .collect();
    let (pb, pa) = (d.path().join("before.xyz"), d.path().join("after.xyz"));
    write_xyz(&pb, &before);
    write_xyz(&pa, &after);
    let out = d.path().join("dens.laz");
    let hist = d.path().join("hist.svg");
    let (code, stdout, err) = cambium(&[
        "density",
        pb.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--radius",
        "0.2",
        "--histogram",
        hist.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(j["points"].as_u64().unwrap() as usize, before.len());
    assert!(std::fs::read_to_string(&hist).unwrap().contains("threshold"));
    let (_, info, _) = cambium(&["info", out.to_str().unwrap(), "--json"]);
    assert!(info.contains("density_per_m3"), "{info}");
    let (code, stdout, _) = cambium(&["voxels", pb.to_str().unwrap(), "--size", "0.1", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert!(v["voxels"].as_u64().unwrap() > 1000);
    let blocks = d.path().join("blocks.csv");
    std::fs::write(
        &blocks,
        "id,xmin,ymin,zmin,xmax,ymax,zmax\nwest,500000,5000000,150,500010,5000020,250\neast,500010,5000000,150,500020,5000020,250\nwall,500020,5000000,150,500030,5000020,250\n",
    )
    .unwrap();
    let weights = d.path().join("weights.csv");
    std::fs::write(&weights, "id,weight_kg\nwest,2.1\neast,1.9\nwall,0.1\n").unwrap();
    let (code, stdout, err) = cambium(&[
        "change",
        "--before",
        pb.to_str().unwrap(),
        "--after",
        pa.to_str().unwrap(),
        "--size",
        "0.1",
        "--blocks",
        blocks.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let c: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert!(
        c["total"]["removed"].as_u64().unwrap() > 0 && c["total"]["added"] == 0,
        "{c}"
    );
    assert_eq!(c["blocks"].as_array().unwrap().len(), 3);
    assert_eq!(c["blocks"][2]["change"]["removed"], 0);
    assert!(c["weight_fit"]["r2"].as_f64().unwrap() > 0.9, "{c}");
    // The removed wood: in total, and none in the block where nothing changed. (This grid of
    // points is too sparse for a width: its removed points are counted but unmeasured.)
    let wood = c["removed_wood"]["volume_m3"].as_f64().unwrap();
    assert!(
        wood >= 0.0 && c["removed_wood"]["removed_points"].as_u64().unwrap() > 0,
        "{c}"
    );
    assert_eq!(c["blocks"][2]["removed_wood_m3"].as_f64().unwrap(), 0.0);
    let per_block: f64 = (0..3)
        .map(|k| c["blocks"][k]["removed_wood_m3"].as_f64().unwrap())
        .sum();
    assert!(per_block <= wood * (1.0 + 1e-9), "{c}");
    let bad = d.path().join("badw.csv");
    std::fs::write(&bad, "id,weight\nnorth,1\n").unwrap();
    let (code, _, err) = cambium(&[
        "change",
        "--before",
        pb.to_str().unwrap(),
        "--after",
        pa.to_str().unwrap(),
        "--blocks",
        blocks.to_str().unwrap(),
        "--weights",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("badw.csv") && err.contains("north"), "{err}");
}
