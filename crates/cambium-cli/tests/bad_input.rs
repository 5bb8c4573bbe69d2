//! Bad input gets one clear line on stderr naming the file, a non-zero exit, no panic, and no
//! output file left behind.

mod common;
use common::cambium;

use std::path::{Path, PathBuf};

/// A small valid LAS file written by cambium itself.
fn make_las(dir: &Path, name: &str, extended: bool) -> PathBuf {
    let xyz = dir.join("src.xyz");
    let mut text = String::from("x y z classification\n");
    for i in 0..500 {
        let class = if extended { 40 } else { 2 };
        text.push_str(&format!(
            "{} {} {} {class}\n",
            i as f64 * 0.01,
            (i % 7) as f64,
            (i % 13) as f64 * 0.1
        ));
    }
    std::fs::write(&xyz, text).unwrap();
    let out = dir.join(name);
    let (code, _, err) = cambium(&["convert", xyz.to_str().unwrap(), out.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0, "{err}");
    out
}

/// Runs `cambium convert IN OUT` and checks the failure is clean; returns stderr.
fn expect_clean_failure(input: &Path, dir: &Path) -> String {
    let out = dir.join("out.laz");
    let (code, _, err) = cambium(&["convert", input.to_str().unwrap(), out.to_str().unwrap()]);
    assert_ne!(code, 0, "expected failure, stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one line expected: {err}");
    assert!(
        err.contains(input.file_name().unwrap().to_str().unwrap()),
        "names the file: {err}"
    );
    assert!(!out.exists(), "no output may be left behind");
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains(".cambium-"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
    // info fails the same way.
    let (code, _, err2) = cambium(&["info", input.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(!err2.contains("panicked"), "{err2}");
    err
}

#[test]
fn truncated_las() {
    let d = tempfile::tempdir().unwrap();
    let las = make_las(d.path(), "t.las", false);
    let bytes = std::fs::read(&las).unwrap();
    let cut = d.path().join("cut.las");
    std::fs::write(&cut, &bytes[..bytes.len() - 333]).unwrap();
    let err = expect_clean_failure(&cut, d.path());
    assert!(err.contains("truncated"), "{err}");
    // Truncated inside the header.
    std::fs::write(&cut, &bytes[..150]).unwrap();
    let err = expect_clean_failure(&cut, d.path());
    assert!(err.contains("truncated"), "{err}");
}

#[test]
fn truncated_laz() {
    let d = tempfile::tempdir().unwrap();
    let laz = make_las(d.path(), "t.laz", false);
    let bytes = std::fs::read(&laz).unwrap();
    let cut = d.path().join("cut.laz");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    expect_clean_failure(&cut, d.path());
}

#[test]
fn wrong_magic() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("zip.las");
    std::fs::write(&p, b"PK\x03\x04\x14\x00\x00\x00 this is a zip, not a LAS file").unwrap();
    let err = expect_clean_failure(&p, d.path());
    assert!(err.contains("LASF"), "{err}");
}

#[test]
fn header_promises_more_points_than_the_file_holds() {
    let d = tempfile::tempdir().unwrap();
    let las = make_las(d.path(), "t.las", false);
    let mut bytes = std::fs::read(&las).unwrap();
    bytes[107..111].copy_from_slice(&600u32.to_le_bytes());
    let p = d.path().join("more.las");
    std::fs::write(&p, &bytes).unwrap();
    let err = expect_clean_failure(&p, d.path());
    assert!(err.contains("600") && err.contains("truncated"), "{err}");
}

#[test]
fn zero_or_nan_scale_and_a_short_las14_header() {
    let d = tempfile::tempdir().unwrap();
    let las = make_las(d.path(), "t.las", false);
    let good = std::fs::read(&las).unwrap();
    // The y scale (bytes 139..147): 0 would put every point at the offset, NaN nowhere.
    for (name, v) in [("zero.las", 0.0f64), ("nan.las", f64::NAN)] {
        let mut bytes = good.clone();
        bytes[139..147].copy_from_slice(&v.to_le_bytes());
        let p = d.path().join(name);
        std::fs::write(&p, &bytes).unwrap();
        let err = expect_clean_failure(&p, d.path());
        assert!(err.contains("y scale"), "{err}");
    }
    let mut bytes = std::fs::read(make_las(d.path(), "e.las", true)).unwrap();
    bytes[94..96].copy_from_slice(&227u16.to_le_bytes());
    let p = d.path().join("short14.las");
    std::fs::write(&p, &bytes).unwrap();
    let err = expect_clean_failure(&p, d.path());
    assert!(err.contains("too small for LAS 1.4"), "{err}");
}

#[test]
fn an_absurd_extent_is_refused_not_wrapped_round() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("far.xyz");
    std::fs::write(&p, "0 0 0\n1e300 1e300 0\n").unwrap();
    let out = d.path().join("far.laz");
    let (i, o) = (p.to_str().unwrap(), out.to_str().unwrap());
    for args in [
        vec!["convert", i, o],
        vec!["ground", i, "-o", o],
        vec!["ground", i, "-o", o, "--ground", "smrf"],
    ] {
        let (code, _, err) = cambium(&args);
        assert_ne!(code, 0, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(err.contains("e300"), "{args:?}: {err}");
        assert!(!out.exists());
    }
}

#[test]
fn absurd_point_count_is_refused_before_allocating() {
    let d = tempfile::tempdir().unwrap();
    for name in ["big.las", "big.laz"] {
        // Extended classes force LAS 1.4, whose header has the 64-bit count.
        let las = make_las(d.path(), name, true);
        let mut bytes = std::fs::read(&las).unwrap();
        assert_eq!(bytes[25], 4, "LAS 1.4 expected");
        bytes[107..111].copy_from_slice(&0u32.to_le_bytes());
        bytes[247..255].copy_from_slice(&1_000_000_000_000u64.to_le_bytes());
        let p = d.path().join(format!("absurd_{name}"));
        std::fs::write(&p, &bytes).unwrap();
        let err = expect_clean_failure(&p, d.path());
        assert!(err.contains("1000000000000"), "{err}");
    }
}

#[test]
fn nan_and_infinite_coordinates() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("nan.xyz");
    std::fs::write(&p, "x y z\n1 2 3\n4 NaN 6\n").unwrap();
    let err = expect_clean_failure(&p, d.path());
    assert!(err.contains("line 3") && err.contains("y is NaN"), "{err}");
    let p = d.path().join("inf.csv");
    std::fs::write(&p, "x,y,z\n1,2,3\n4,5,-inf\n").unwrap();
    let err = expect_clean_failure(&p, d.path());
    assert!(err.contains("line 3") && err.contains("z is -inf"), "{err}");
}

#[test]
fn empty_file() {
    let d = tempfile::tempdir().unwrap();
    for name in ["empty.laz", "empty.xyz", "empty.ply"] {
        let p = d.path().join(name);
        std::fs::write(&p, b"").unwrap();
        let err = expect_clean_failure(&p, d.path());
        assert!(err.contains("empty"), "{err}");
    }
}

#[test]
fn unwritable_output() {
    let d = tempfile::tempdir().unwrap();
    let las = make_las(d.path(), "ok.las", false);
    let blocker = d.path().join("a_file");
    std::fs::write(&blocker, b"x").unwrap();
    for out in [
        d.path().join("no/such/folder/out.laz"),
        blocker.join("out.laz"),
        d.path().to_path_buf().join("out.unknownext"),
    ] {
        let (code, _, err) = cambium(&["convert", las.to_str().unwrap(), out.to_str().unwrap()]);
        assert_ne!(code, 0);
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains("out."), "names the output: {err}");
        assert!(!out.exists());
    }
}

#[test]
fn crs_mismatch_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let a = d.path().join("a.ply");
    let b = d.path().join("b.ply");
    let head = |epsg: u32| {
        format!("ply\nformat ascii 1.0\ncomment crs EPSG:{epsg}\nelement vertex 1\nproperty double x\nproperty double y\nproperty double z\nend_header\n1 2 3\n")
    };
    std::fs::write(&a, head(32631)).unwrap();
    std::fs::write(&b, head(2154)).unwrap();
    let out = d.path().join("m.laz");
    let (code, _, err) = cambium(&[
        "convert",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        out.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("EPSG:2154") && err.contains("EPSG:32631"), "{err}");
    assert!(!out.exists());
}

#[test]
fn an_output_naming_the_input_is_refused_and_the_input_kept() {
    let d = tempfile::tempdir().unwrap();
    let las = make_las(d.path(), "plot.laz", false);
    let before = std::fs::read(&las).unwrap();
    let p = las.to_str().unwrap();
    for args in [
        vec!["inventory", p, "-o", p],
        vec!["ground", p, "-o", p],
        vec!["convert", p, p],
    ] {
        let (code, _, err) = cambium(&args);
        assert_ne!(code, 0, "{args:?}");
        // (The inventory's table is refused first for its name, a point cloud's.)
        assert!(
            err.contains("input") || err.contains("name it .csv"),
            "{args:?}: {err}"
        );
        assert_eq!(std::fs::read(&las).unwrap(), before, "{args:?} changed the input");
    }
    // A tree table under a point cloud's name.
    let (code, _, err) = cambium(&["inventory", p, "-o", d.path().join("trees.laz").to_str().unwrap()]);
    assert!(code != 0 && err.contains("name it .csv"), "{err}");
}
