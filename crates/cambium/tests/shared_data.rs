//! Reads every point file of ../shared/data and checks it against an independent parse of the
//! LAS header bytes; round trips LAS→LAZ→LAS and LAS→PLY→LAS keep every point.
//! Skipped, with a message, when ../shared is absent.

use cambium::io::{self, NoProgress};
use cambium::PointCloud;
use std::path::{Path, PathBuf};

fn shared() -> Option<PathBuf> {
    let p = std::env::var_os("CAMBIUM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    if p.join("data").is_dir() {
        Some(p.join("data"))
    } else {
        eprintln!("SKIP: ../shared/data not found (set CAMBIUM_SHARED); shared-data tests skipped");
        None
    }
}

fn files(dir: &Path, exts: &[&str]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files(&p, exts));
        } else if p
            .extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| exts.contains(&x.to_ascii_lowercase().as_str()))
        {
            out.push(p);
        }
    }
    out.sort();
    out
}

/// The fields of a LAS header, parsed here from the bytes (LAS 1.4 R15 table 3), independent of
/// the `las` crate.
struct RawHeader {
    point_format: u8,
    count: u64,
    min: [f64; 3],
    max: [f64; 3],
    scale: [f64; 3],
}

fn raw_header(p: &Path) -> RawHeader {
    let b = std::fs::read(p).unwrap();
    let f64_at = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().unwrap());
    let minor = b[25];
    let legacy = u32::from_le_bytes(b[107..111].try_into().unwrap()) as u64;
    let count = if minor >= 4 {
        let c = u64::from_le_bytes(b[247..255].try_into().unwrap());
        if c == 0 {
            legacy
        } else {
            c
        }
    } else {
        legacy
    };
    RawHeader {
        point_format: b[104] & 0x3f,
        count,
        scale: [f64_at(131), f64_at(139), f64_at(147)],
        max: [f64_at(179), f64_at(195), f64_at(211)],
        min: [f64_at(187), f64_at(203), f64_at(219)],
    }
}

#[test]
fn info_agrees_with_every_las_header() {
    let Some(data) = shared() else { return };
    let las_files = files(&data, &["las", "laz"]);
    assert!(
        las_files.len() >= 10,
        "expected the shared LAS/LAZ files, found {}",
        las_files.len()
    );
    for p in &las_files {
        let h = raw_header(p);
        let info = cambium::info::info(p, false, &Default::default(), &NoProgress).unwrap();
        assert_eq!(info.point_count, h.count, "{}", p.display());
        assert_eq!(info.point_format, Some(h.point_format), "{}", p.display());
        let b = info.bounds.as_ref().unwrap();
        for k in 0..3 {
            assert_eq!(b.min[k], h.min[k], "{} min[{k}]", p.display());
            assert_eq!(b.max[k], h.max[k], "{} max[{k}]", p.display());
        }
        // The points themselves: as many as promised, inside the header's bounds.
        let c = io::read_path(p).unwrap();
        assert_eq!(c.len() as u64, h.count, "{}", p.display());
        let pb = c.bounds();
        for k in 0..3 {
            assert!(
                (pb.min[k] - h.min[k]).abs() <= h.scale[k],
                "{} points min[{k}] {} vs header {}",
                p.display(),
                pb.min[k],
                h.min[k]
            );
            assert!(
                (pb.max[k] - h.max[k]).abs() <= h.scale[k],
                "{} points max[{k}] {} vs header {}",
                p.display(),
                pb.max[k],
                h.max[k]
            );
        }
        // And the JSON form parses with the promised keys.
        let j: serde_json::Value = serde_json::from_str(&serde_json::to_string(&info).unwrap()).unwrap();
        for key in [
            "point_count",
            "bounds",
            "point_format",
            "crs",
            "classification_counts",
            "density_per_m2",
        ] {
            assert!(j.get(key).is_some(), "{}: JSON lacks {key}", p.display());
        }
    }
}

#[test]
fn text_files_read() {
    let Some(data) = shared() else { return };
    let dir = data.join("itsme");
    for name in ["tree_1_pc.txt", "dtm.txt"] {
        let p = dir.join(name);
        if !p.exists() {
            continue;
        }
        let c = io::read_path(&p).unwrap();
        let lines = std::fs::read_to_string(&p)
            .unwrap()
            .lines()
            .filter(|l| !l.trim().is_empty())
            .count();
        assert_eq!(c.len(), lines, "{}", p.display());
        let info = cambium::info::info(&p, false, &Default::default(), &NoProgress).unwrap();
        assert_eq!(info.point_count as usize, lines);
    }
}

/// Every column of `a` equals `b`'s, coordinates within half the LAS scale.
fn assert_same_points(a: &PointCloud, b: &PointCloud, scale: [f64; 3], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: count");
    for i in 0..a.len() {
        let (pa, pb) = (a.point(i), b.point(i));
        for k in 0..3 {
            assert!(
                (pa[k] - pb[k]).abs() <= 0.5 * scale[k] + 1e-9,
                "{what}: point {i} axis {k}: {} vs {}",
                pa[k],
                pb[k]
            );
        }
    }
    assert_eq!(a.intensity, b.intensity, "{what}: intensity");
    assert_eq!(a.return_number, b.return_number, "{what}: return_number");
    assert_eq!(
        a.number_of_returns, b.number_of_returns,
        "{what}: number_of_returns"
    );
    assert_eq!(a.classification, b.classification, "{what}: classification");
    assert_eq!(a.flags, b.flags, "{what}: flags");
    assert_eq!(a.scan_angle, b.scan_angle, "{what}: scan_angle");
    assert_eq!(a.user_data, b.user_data, "{what}: user_data");
    assert_eq!(a.point_source_id, b.point_source_id, "{what}: point_source_id");
    assert_eq!(a.gps_time, b.gps_time, "{what}: gps_time");
    assert_eq!(a.rgb, b.rgb, "{what}: rgb");
    assert_eq!(a.nir, b.nir, "{what}: nir");
    assert_eq!(a.extra.len(), b.extra.len(), "{what}: extra columns");
    for (ea, eb) in a.extra.iter().zip(&b.extra) {
        assert_eq!(ea.name, eb.name, "{what}: extra name");
        for i in 0..a.len() {
            let tol = ea.scale.unwrap_or(0.0) * 0.5 + 1e-9 * ea.values[i].abs().max(1.0);
            assert!(
                (ea.values[i] - eb.values[i]).abs() <= tol,
                "{what}: extra {} point {i}",
                ea.name
            );
        }
    }
    assert_eq!(
        a.crs.as_ref().map(|c| c.epsg),
        b.crs.as_ref().map(|c| c.epsg),
        "{what}: crs"
    );
}

#[test]
fn round_trips_keep_points_and_attributes() {
    let Some(data) = shared() else { return };
    let tmp = tempfile::tempdir().unwrap();
    for p in files(&data, &["las", "laz"]) {
        let src = io::read_path(&p).unwrap();
        let scale = src.las.as_ref().unwrap().scale;
        let name = p.file_stem().unwrap().to_string_lossy().to_string();
        // LAS → LAZ → LAS
        let laz = tmp.path().join(format!("{name}.laz"));
        io::write_path(&src, &laz).unwrap();
        let back = io::read_path(&laz).unwrap();
        let las = tmp.path().join(format!("{name}.las"));
        io::write_path(&back, &las).unwrap();
        let back = io::read_path(&las).unwrap();
        assert_same_points(&src, &back, scale, &format!("{name} LAS→LAZ→LAS"));
        assert_eq!(
            back.las.as_ref().unwrap().point_format,
            src.las.as_ref().unwrap().point_format
        );
        // LAS → PLY → LAS
        let ply = tmp.path().join(format!("{name}.ply"));
        io::write_path(&src, &ply).unwrap();
        let via_ply = io::read_path(&ply).unwrap();
        let las2 = tmp.path().join(format!("{name}_ply.las"));
        io::write_path(&via_ply, &las2).unwrap();
        let back = io::read_path(&las2).unwrap();
        assert_same_points(&src, &back, scale, &format!("{name} LAS→PLY→LAS"));
    }
}

#[test]
fn a_read_of_some_fields_gives_what_the_whole_read_does() {
    // spanner's clips are LAZ 1.4 of point formats 6 and 7, whose layers the decoder can skip;
    // the other files decode whole records. The inventory's read and the canopy streams'
    // must give the columns a whole read gives.
    let Some(data) = shared() else { return };
    use cambium::io::{las::LasChunks, Fields};
    let mut layered = 0;
    for p in files(&data, &["las", "laz"]) {
        let whole = io::read_path(&p).unwrap();
        let minimal = io::las::read_with(
            &p,
            Fields {
                intensity: true,
                gps_time: true,
                ..Fields::XYZ
            },
            &NoProgress,
        )
        .unwrap();
        assert_eq!(
            (&minimal.x, &minimal.y, &minimal.z),
            (&whole.x, &whole.y, &whole.z),
            "{}",
            p.display()
        );
        assert_eq!(
            (&minimal.intensity, &minimal.gps_time),
            (&whole.intensity, &whole.gps_time)
        );
        let fields = Fields {
            classification: true,
            ..Fields::XYZ_RETURNS
        };
        let mut chunks = LasChunks::open_fields(&p, fields).unwrap();
        layered += chunks.skips_layers() as usize;
        let mut at = 0;
        while let Some(c) = chunks.next_chunk().unwrap() {
            let range = at..at + c.len();
            assert_eq!(c.z[..], whole.z[range.clone()], "{}", p.display());
            assert_eq!(
                c.classification.as_deref(),
                whole.classification.as_ref().map(|v| &v[range.clone()])
            );
            assert_eq!(
                c.return_number.as_deref(),
                whole.return_number.as_ref().map(|v| &v[range])
            );
            at += c.len();
        }
        assert_eq!(at, whole.len());
    }
    assert!(
        layered >= 4,
        "spanner's four LAZ 1.4 clips are read by layers ({layered})"
    );
}

#[test]
fn default_circle_fit_is_sane_on_lidr_dbh_slice() {
    // lidR's dbh.laz: a partial stem arc with branch points. Algebraic fits blow up on it (here
    // 0.69–0.87 m); lidR's RANSAC fit gives 0.289 m.
    let Some(data) = shared() else { return };
    let c = io::read_path(&data.join("lidr/dbh.laz")).unwrap();
    let pts: Vec<[f64; 2]> = (0..c.len()).map(|i| [c.x[i], c.y[i]]).collect();
    let f = cambium::fit::fit_circle(&pts, &cambium::fit::CircleFit::default()).unwrap();
    let d = 2.0 * f.r;
    assert!((0.27..=0.31).contains(&d), "diameter {d}");
    let pratt = cambium::fit::fit_circle(&pts, &cambium::fit::CircleFit::Pratt).unwrap();
    assert!(2.0 * pratt.r > 0.5, "the algebraic fit is expected to fail here");
}

#[test]
fn stems_of_a_normalised_breast_height_slice() {
    // FORTLS's diameters.laz: a normalised 1.2–1.4 m slice of a spruce plot.
    let Some(data) = shared() else { return };
    let c = io::read_path(&data.join("fortls/diameters.laz")).unwrap();
    let mut p = cambium::stems::Inventory::mls();
    p.normalized = true;
    let r = cambium::stems::inventory(&c, &p, &NoProgress).unwrap();
    assert!(r.trees.len() >= 15, "{} trees", r.trees.len());
    for t in &r.trees {
        let d = t.dbh_m.unwrap();
        assert!((0.08..=0.9).contains(&d), "tree {} DBH {d}", t.tree_id);
        assert!(t.height_m.is_none() && t.note.contains("slice"));
    }
}

#[test]
fn a_thin_leaning_pine_gets_its_dbh_at_breast_height() {
    // treeiso's TLS pine stand (voxelised points): a 15 cm pine leaning 4° fills its band in
    // (plain circles through its 1.0–1.1 and 1.5–1.6 m points: 14.7 cm both), so it was found
    // only from 5 m up, with no DBH; set upright, its band gives a candidate at breast height.
    let Some(data) = shared() else { return };
    let c = io::read_path(&data.join("treeiso/treeiso_LPine1_demo.laz")).unwrap();
    let r = cambium::stems::inventory(&c, &cambium::stems::Inventory::tls(), &NoProgress).unwrap();
    let t = r
        .trees
        .iter()
        .find(|t| (t.x - 5.89).hypot(t.y - 0.26) < 0.15)
        .expect("the leaning pine");
    let d = t.dbh_m.expect("a DBH at breast height");
    assert!((0.13..0.17).contains(&d), "DBH {d}");
    assert!(r.trees.iter().all(|t| t.dbh_m.is_some()), "every stem with a DBH");
}

#[test]
fn default_ground_of_a_raw_tls_stand_lies_at_the_stems_feet() {
    // treeiso's TLS pine stand, ground not removed: about 2,800 points a 0.5 m cloth cell, the
    // ground between 1.0 m below and 0.3 m above z = 0. The paper's nearest-point collision let
    // the cloth settle on stems and shrubs 3–5 m up; the default takes each cell's low points.
    let Some(data) = shared() else { return };
    let mut c = io::read_path(&data.join("treeiso/treeiso_LPine1_demo.laz")).unwrap();
    let how = cambium::terrain::Ground::Csf(cambium::terrain::Csf::default());
    let n = cambium::terrain::classify_ground(&mut c, &how).unwrap();
    let class = c.classification.as_ref().unwrap();
    let mut z: Vec<f64> = (0..c.len()).filter(|&i| class[i] == 2).map(|i| c.z[i]).collect();
    z.sort_by(f64::total_cmp);
    let (median, p99) = (z[z.len() / 2], z[z.len() * 99 / 100]);
    assert!(n > 5000, "{n} ground points");
    assert!(
        median < 0.0 && p99 < 0.5,
        "ground z median {median:.2}, 99 % {p99:.2} m"
    );
}

#[test]
fn a_single_spruce_is_one_tree() {
    // TreeLS's spruce.laz: one Norway spruce with branches to the ground. Its hanging branches
    // and the gaps in its foliage make short vertical arcs around the stem, which were taken
    // for six more trees before a stem found on at least twice their share of levels within
    // 1.25 m made them branches.
    let Some(data) = shared() else { return };
    let c = io::read_path(&data.join("treels/spruce.laz")).unwrap();
    let r = cambium::stems::inventory(&c, &cambium::stems::Inventory::tls(), &NoProgress).unwrap();
    assert_eq!(
        r.trees.len(),
        1,
        "{:?}",
        r.trees.iter().map(|t| (t.x, t.y)).collect::<Vec<_>>()
    );
    let t = &r.trees[0];
    assert!(t.x.hypot(t.y) < 0.3, "the stem at {:.2}, {:.2}", t.x, t.y);
    // Hidden by branches below 5 m: no DBH, and the reason given.
    assert!(
        t.dbh_m.is_some() || t.note.contains("breast height hidden"),
        "{}",
        t.note
    );
}

#[test]
fn a_tree_without_its_ground_stands_on_its_foot() {
    // aRchi's Tree_2: a small branchy tree cut from its scan with no ground round it (the cloth
    // finds two ground points). Heights are taken above its lowest points: one tree, its top
    // the cloud's, a DBH.
    let Some(data) = shared() else { return };
    let c = io::read_path(&data.join("archi/Tree_2_point_cloud.las")).unwrap();
    let r = cambium::stems::inventory(&c, &cambium::stems::Inventory::tls(), &NoProgress).unwrap();
    assert_eq!(r.trees.len(), 1);
    let t = &r.trees[0];
    let d = t.dbh_m.unwrap_or_else(|| panic!("no DBH: {}", t.note));
    assert!((0.05..0.10).contains(&d), "DBH {d}");
    let top = c.z.iter().fold(f64::MIN, |m, z| m.max(*z));
    assert!(
        (t.height_m.unwrap() - top).abs() < 0.3,
        "height {:?}, top {top}",
        t.height_m
    );
}

#[test]
fn a_stem_beside_a_wide_false_circle_is_found_in_the_mls_clip() {
    // spanner's MLS clip: a 44 cm stem (a full, noisy ring: a plain Kasa circle through its
    // 63 points at 1.0–1.6 m gives 0.443 m, 2.8 cm rms) stands 1.35 m from a 30 cm one.
    // RANSAC drew one 87 cm circle through both near sides at breast height, and that circle,
    // though it failed as a stem, hid the stem's own candidates from the other bands.
    use cambium::stems::{inventory, Inventory};
    let Some(data) = shared() else { return };
    let c = io::read_path(&data.join("spanner/MLS_Clip.laz")).unwrap();
    let trees = inventory(&c, &Inventory::mls(), &NoProgress).unwrap().trees;
    let (x, y) = (470_648.537, 3_810_233.613);
    let t = trees
        .iter()
        .find(|t| (t.x - x).hypot(t.y - y) < 0.15)
        .unwrap_or_else(|| panic!("no stem at {x}, {y} among {} trees", trees.len()));
    let d = t.dbh_m.unwrap();
    assert!((0.40..0.50).contains(&d), "DBH {d}");
}

#[test]
fn uav_heights_of_stems_under_a_neighbours_crown_agree_with_mls() {
    // spanner's UAS and MLS clips of one patch: 5 UAS trees have a measured height, too few
    // for a full stand curve, and two stems under their neighbours' crowns read 15.2 and
    // 5.8 m as lower bounds, where the MLS clip, from below, has 28.5 and 28.9 m. The few
    // trees' curve lifts the bounds; every stem in both clips then agrees within 2 m.
    use cambium::stems::{inventory, Inventory};
    let Some(data) = shared() else { return };
    let run = |name: &str, p: Inventory| {
        let c = io::read_path(&data.join(name)).unwrap();
        inventory(&c, &p, &NoProgress).unwrap().trees
    };
    let uas = run("spanner/UAS_Clip.laz", Inventory::uls());
    let mls = run("spanner/MLS_Clip.laz", Inventory::mls());
    let mut pairs = 0;
    for u in &uas {
        // The clips are 0.6 m apart; a stem's own twin is the nearest within 1 m.
        let Some(m) = mls
            .iter()
            .filter(|m| (m.x - u.x).hypot(m.y - u.y) < 1.0)
            .min_by(|a, b| {
                (a.x - u.x)
                    .hypot(a.y - u.y)
                    .total_cmp(&(b.x - u.x).hypot(b.y - u.y))
            })
        else {
            continue;
        };
        let (hu, hm) = (u.height_m.unwrap(), m.height_m.unwrap());
        assert!(
            (hu - hm).abs() < 2.0,
            "UAS {hu:.1} m against MLS {hm:.1} m at {:.1}, {:.1}",
            u.x,
            u.y
        );
        pairs += 1;
    }
    assert!(pairs >= 8, "{pairs} stems in both clips");
}

#[test]
fn itsme_single_trees_agree_with_their_qsms() {
    // ITSMe's TLS test trees (two of them buttressed tropical trees) against the TreeQSM models
    // shipped beside them (`treedata.DBHqsm`, read from the .mat files) and ITSMe's own tree
    // height, the cloud's z range. The buttresses flare to 1.3 m and above: a looser bound.
    let Some(data) = shared() else { return };
    for (name, qsm_dbh, tol_cm) in [
        ("tree_1_pc.txt", 0.15355, 1.0),
        ("tree_2_pc.txt", 0.31118, 1.0),
        ("buttressed_tree_1_pc.txt", 0.31846, 2.0),
        ("buttressed_tree_2_pc.txt", 0.42596, 2.0),
    ] {
        let c = io::read_path(&data.join("itsme").join(name)).unwrap();
        let r = cambium::stems::inventory(&c, &cambium::stems::Inventory::tls(), &NoProgress).unwrap();
        assert_eq!(r.trees.len(), 1, "{name}");
        let t = &r.trees[0];
        let dbh = t.dbh_m.unwrap_or_else(|| panic!("{name}: no DBH: {}", t.note));
        assert!(
            (dbh - qsm_dbh).abs() * 100.0 <= tol_cm,
            "{name}: DBH {dbh:.4} m, TreeQSM {qsm_dbh} m"
        );
        let (lo, hi) =
            c.z.iter()
                .fold((f64::MAX, f64::MIN), |(l, h), z| (l.min(*z), h.max(*z)));
        let h = t.height_m.unwrap();
        assert!(
            (h - (hi - lo)).abs() < 0.5,
            "{name}: height {h:.2} m, z range {:.2} m",
            hi - lo
        );
    }
}

#[test]
fn treetops_on_lidr_mixed_conifer() {
    // Normalised ALS with lidR's lmf(ws = 5) defaults (hmin 2 m).
    let Some(data) = shared() else { return };
    let c = io::read_path(&data.join("lidr/MixedConifer.laz")).unwrap();
    let tops = cambium::canopy::treetops::local_maxima_points(
        &c.x,
        &c.y,
        &c.z,
        &cambium::canopy::Window::Fixed(5.0),
        2.0,
    );
    assert!((150..=200).contains(&tops.len()), "{} tops", tops.len());
    // No two tops closer than the window's radius unless one is strictly lower... every top is
    // the highest point of its window.
    for t in &tops {
        assert!(t.h >= 2.0);
        let higher = (0..c.len()).any(|i| (c.x[i] - t.x).hypot(c.y[i] - t.y) <= 2.5 && c.z[i] > t.h);
        assert!(!higher);
    }
}

#[test]
fn dbh_from_als_height_on_syssifoss() {
    // Field DBH against ALS height for the SYSSIFOSS trees that have both: the default power
    // law is this fit, and a forest on height and position does at least as well in 5-fold CV.
    let Some(data) = shared() else { return };
    let path = data.join("pytreedb/syssifoss_trees_positions_dbh_heights.csv");
    let mut r = csv::Reader::from_path(&path).unwrap();
    let h = r.headers().unwrap().clone();
    let c = |n: &str| h.iter().position(|x| x == n).unwrap();
    let (ch, cd, cx, cy, cz) = (c("ALS_height_m"), c("FI_dbh_cm"), c("x"), c("y"), c("z"));
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for rec in r.records() {
        let rec = rec.unwrap();
        let (Ok(hh), Ok(d)) = (rec[ch].parse::<f64>(), rec[cd].parse::<f64>()) else {
            continue;
        };
        if hh > 2.0 {
            let p = |k: usize| rec[k].parse::<f64>().unwrap();
            x.push(vec![hh, p(cx), p(cy), p(cz)]);
            y.push(d / 100.0);
        }
    }
    assert_eq!(x.len(), 1056);
    use cambium::dbh_model::{cross_validate, fit_power, fit_power_rows, DbhModel, Forest, ForestParams};
    let heights: Vec<f64> = x.iter().map(|r| r[0]).collect();
    let Some(DbhModel::Power { a, b }) = fit_power(&heights, &y) else {
        panic!()
    };
    let Some(DbhModel::Power { a: a0, b: b0 }) = Some(DbhModel::default()) else {
        panic!()
    };
    assert!((a - a0).abs() < 1e-5 && (b - b0).abs() < 1e-3, "fit a {a} b {b}");
    let hx: Vec<Vec<f64>> = x.iter().map(|r| vec![r[0]]).collect();
    let pw = cross_validate(&hx, &y, 5, 1, fit_power_rows).unwrap();
    let rf = cross_validate(&x, &y, 5, 1, |x, y| {
        Some(DbhModel::Forest {
            features: vec![],
            forest: Forest::fit(
                x,
                y,
                &ForestParams {
                    trees: 200,
                    ..Default::default()
                },
            ),
        })
    })
    .unwrap();
    println!(
        "SYSSIFOSS 5-fold CV RMSE: power law {:.2} cm, forest (height, x, y, z) {:.2} cm",
        100.0 * pw,
        100.0 * rf
    );
    assert!(pw < 0.09 && rf < pw, "power {pw} forest {rf}");
}

#[test]
fn uav_lidar_turned_and_moved_far_is_registered_onto_als() {
    // spanner's UAS and ALS clips of one patch (both georeferenced): the UAS cloud turned by
    // 0.7 rad and moved 1.1 km, then brought back onto the ALS by treetop keypoints + ICP.
    use cambium::register::{coarse_align, register, transform_point, Coarse, Icp, IcpMetric, Keypoints};
    let Some(data) = shared() else { return };
    let als: Vec<[f64; 3]> = io::read_path(&data.join("spanner/ALS_Clip.laz"))
        .unwrap()
        .points()
        .collect();
    let uas: Vec<[f64; 3]> = io::read_path(&data.join("spanner/UAS_Clip.laz"))
        .unwrap()
        .points()
        .collect();
    let (s, c) = 0.7f64.sin_cos();
    let moved: Vec<[f64; 3]> = uas
        .iter()
        .map(|p| {
            let (x, y) = (p[0] - 470_640.0, p[1] - 3_810_235.0);
            [c * x - s * y + 1000.0, s * x + c * y - 500.0, p[2] - 2000.0]
        })
        .collect();
    let coarse = coarse_align(
        &als,
        &moved,
        &Coarse {
            keypoints: Keypoints::tops(),
            ..Coarse::default()
        },
    )
    .unwrap();
    let r = register(
        &als,
        &moved,
        &Icp {
            metric: IcpMetric::PointToPlane,
            max_distance_m: 0.5,
            initial: Some(coarse.transform),
            ..Icp::default()
        },
    )
    .unwrap();
    let rms = |m: &[[f64; 4]; 4]| {
        let d2: Vec<f64> = moved
            .iter()
            .zip(&uas)
            .step_by(97)
            .map(|(q, p)| {
                let a = transform_point(m, q);
                (a[0] - p[0]).powi(2) + (a[1] - p[1]).powi(2) + (a[2] - p[2]).powi(2)
            })
            .collect();
        (d2.iter().sum::<f64>() / d2.len() as f64).sqrt()
    };
    let (ec, ei) = (rms(&coarse.transform), rms(&r.transform));
    eprintln!(
        "UAS onto ALS: coarse heading {:.2}° (true {:.2}°), {} pairs (runner-up {}), rms error {ec:.3} m; ICP {} iterations, rms error {ei:.3} m",
        coarse.yaw_deg,
        360.0 - 0.7f64.to_degrees(),
        coarse.pairs,
        coarse.runner_up_pairs,
        r.iterations
    );
    assert!(ec < 0.3 && ei < 0.15, "{ec} {ei}");
    assert!(coarse.pairs > 2 * coarse.runner_up_pairs);
}

/// PRF025 (TreeMatching, Petawawa): the field tree map (plot frame, north up) and an MLS tree
/// map of the same plot (UTM), as (x, y, DBH m) rows, and the plot centre in UTM.
fn prf025(data: &Path) -> (Vec<[f64; 3]>, Vec<[f64; 3]>, [f64; 2]) {
    let read = |name: &str, cols: [&str; 3], dbh_scale: f64| {
        let mut r = csv::Reader::from_path(data.join("prf025").join(name)).unwrap();
        let h = r.headers().unwrap().clone();
        let c: Vec<usize> = cols
            .iter()
            .map(|n| h.iter().position(|x| x == *n).unwrap())
            .collect();
        let e = (
            h.iter().position(|x| x == "Easting"),
            h.iter().position(|x| x == "Northing"),
        );
        let mut centre = [f64::NAN; 2];
        let mut rows = Vec::new();
        for rec in r.records() {
            let rec = rec.unwrap();
            let v = |k: usize| rec[k].parse::<f64>().unwrap();
            rows.push([v(c[0]), v(c[1]), v(c[2]) * dbh_scale]);
            if let (Some(a), Some(b)) = e {
                centre = [v(a), v(b)];
            }
        }
        (rows, centre)
    };
    let (field, centre) = read("PRF025_Field.csv", ["Field_X", "Field_Y", "DBH"], 0.01);
    let (mls, _) = read("PRF025_Lidar.csv", ["X", "Y", "DBH"], 1.0);
    (field, mls, centre)
}

#[test]
fn field_map_of_prf025_is_located_on_its_mls_map() {
    // A real pair of stem maps: 62 field-measured trees (plot frame, turned here by an unknown
    // heading) against 93 trees from an MLS cloud in UTM; the dataset's authors place the
    // plot centre from the field azimuths taken as grid north. The default matcher, with no
    // prior and with a 30 m one, must place it within a metre and recover the turn (the field
    // azimuths and UTM grid north differ by a few degrees).
    use cambium::locate::{locate, GlobalMap, LocateMethod, Prior, Stem};
    let Some(data) = shared() else { return };
    let (field, mls, centre) = prf025(&data);
    assert_eq!((field.len(), mls.len()), (62, 93));
    let stem = |r: &[f64; 3]| Stem {
        x: r[0],
        y: r[1],
        dbh_m: Some(r[2]),
        height_m: None,
    };
    let g = GlobalMap::new(mls.iter().map(stem).collect());
    for turn in [0.0f64, 37.0, 123.0, 250.0] {
        let (s, c) = (-turn.to_radians()).sin_cos();
        let local: Vec<Stem> = field
            .iter()
            .map(|r| stem(&[c * r[0] - s * r[1], s * r[0] + c * r[1], r[2]]))
            .collect();
        let prior = Prior {
            x: centre[0] + 6.0,
            y: centre[1] - 5.0,
            radius_m: 30.0,
            heading_deg: None,
            heading_tol_deg: 0.0,
        };
        for p in [None, Some(&prior)] {
            let sol = locate(&local, &g, p, &LocateMethod::default());
            let err = (sol.x - centre[0]).hypot(sol.y - centre[1]);
            let dh = (sol.heading_deg - turn + 180.0).rem_euclid(360.0) - 180.0;
            eprintln!(
                "PRF025 turned {turn}°, prior {}: {} error {err:.2} m, heading {:+.1}° off, {} matched, rmse {:.2} m",
                p.is_some(),
                sol.status,
                dh,
                sol.matched,
                sol.rmse_m
            );
            assert!(
                sol.is_ok() && err < 1.0 && dh.abs() < 6.0 && sol.matched >= 50,
                "{sol:?}"
            );
        }
    }
}
