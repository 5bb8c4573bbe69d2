//! The stem inventory on simulated plots with known truth.

use cambium::eval::{evaluate, EvalParams};
use cambium::io::table::TreeRow;
use cambium::io::NoProgress;
use cambium::stems::{inventory, Inventory};
use cambium_sim::forest::{self, ForestParams};
use cambium_sim::sensor::tls::{self, TlsParams};

/// A 30 m plot (400 stems/ha, shrubs, lean) scanned once from its centre, 0.12° steps.
fn single_scan(seed: u64, origin: [f64; 3]) -> (forest::Generated, cambium::PointCloud) {
    scanned_plot(seed, |_| vec![[0.0, 0.0]], origin)
}

/// The same plot scanned from the positions `at(plot half-side)` gives, merged into one cloud.
fn scanned_plot(
    seed: u64,
    at: impl Fn(f64) -> Vec<[f64; 2]>,
    origin: [f64; 3],
) -> (forest::Generated, cambium::PointCloud) {
    scanned_stand(seed, 400.0, at, origin)
}

/// As [`scanned_plot`], `density` stems a hectare.
fn scanned_stand(
    seed: u64,
    density: f64,
    at: impl Fn(f64) -> Vec<[f64; 2]>,
    origin: [f64; 3],
) -> (forest::Generated, cambium::PointCloud) {
    let p = ForestParams {
        plot_size_m: 30.0,
        buffer_m: 5.0,
        density_per_ha: density,
        ..ForestParams::default()
    };
    let g = forest::generate(&p, seed);
    let scan = tls::scan(
        &g.scene,
        &TlsParams {
            step_deg: 0.12,
            positions: at(g.plot_half),
            ..TlsParams::default()
        },
        seed,
    );
    let cloud = scan.into_cloud(origin);
    (g, cloud)
}

/// Trees ≥ 10 cm within `radius` of `centre`, matched within 0.75 m.
fn score(
    trees: &[cambium::stems::Tree],
    truth: &[TreeRow],
    centre: [f64; 2],
    radius: f64,
) -> cambium::eval::Report {
    let found: Vec<TreeRow> = trees.iter().map(|t| t.row()).collect();
    evaluate(
        &found,
        truth,
        &EvalParams {
            max_dist: 0.75,
            min_dbh: 0.1,
            plot: Some((centre[0], centre[1], radius)),
        },
    )
}

#[test]
fn single_scan_tls_plot_with_shrubs_and_lean() {
    let (g, cloud) = single_scan(11, [450_000.0, 5_300_000.0, 200.0]);
    let res = inventory(&cloud, &Inventory::tls(), &NoProgress).unwrap();
    let mut truth: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    for t in &mut truth {
        t.x += 450_000.0;
        t.y += 5_300_000.0;
    }
    let r = score(&res.trees, &truth, [450_000.0, 5_300_000.0], 15.0);
    eprintln!("{r:?}");
    assert!(r.precision >= 0.95, "precision {}", r.precision);
    assert!(r.recall >= 0.8, "recall {}", r.recall);
    assert!(r.dbh.rmse < 0.025, "DBH RMSE {} m", r.dbh.rmse);
    assert!(r.dbh.bias.abs() < 0.01, "DBH bias {} m", r.dbh.bias);
    // Every tree has a DBH or says why not.
    for t in &res.trees {
        assert!(t.dbh_m.is_some() || !t.note.is_empty());
    }
    // Heights: the scan position, found where the stems' lit sides face, tells the tops in open sight
    // from crowns cut short by foliage in front; hidden ones are lower bounds, and below the
    // stand's height–diameter curve they take it. Without that test (`scanners: Some(vec![])`)
    // the crowns' shapes decide, and many cut-short crowns pass for seen tops.
    let blind = inventory(
        &cloud,
        &Inventory {
            scanners: Some(Vec::new()),
            ..Inventory::tls()
        },
        &NoProgress,
    )
    .unwrap();
    let rb = score(&blind.trees, &truth, [450_000.0, 5_300_000.0], 15.0);
    let seen_rmse = |res: &cambium::stems::InventoryResult, r: &cambium::eval::Report| {
        let e: Vec<f64> = r
            .pairs
            .iter()
            .filter(|q| res.trees[q.detected].top_seen)
            .map(|q| res.trees[q.detected].height_m.unwrap() - truth[q.reference].height_m.unwrap())
            .collect();
        (
            (e.iter().map(|v| v * v).sum::<f64>() / e.len().max(1) as f64).sqrt(),
            e.len(),
        )
    };
    let (s_with, n_with) = seen_rmse(&res, &r);
    let (s_without, n_without) = seen_rmse(&blind, &rb);
    eprintln!(
        "height RMSE {:.2} m ({n_with} tops seen, RMSE {s_with:.2} m); without the scan position {:.2} m ({n_without} seen, {s_without:.2} m)",
        r.height.rmse, rb.height.rmse
    );
    // Measured: 1.56 m against 1.45 m; the seen tops 0.44 m (5) against 1.51 m (17). On this
    // plot a crown with no treetop of its own reaching above the stand curve (which takes the
    // curve) does as well for the blind run's heights as the scan position; over seeds 11–20 of
    // `inventory_eval` the scan position gives 1.92 m against 3.40 m. What the scan position
    // always brings is the flag: the tops it calls seen are.
    assert!(r.height.rmse < 2.0);
    assert!(s_with < 1.3 && s_with < 0.6 * s_without && n_with >= 5);
}

#[test]
fn a_dense_stand_with_no_top_in_sight_is_not_metres_too_low() {
    // 800 stems/ha scanned once: the crowns close over the scanner; 2 of its 94 tops are seen.
    // The hidden tops are lower bounds; the stand curve runs through the least hidden of them
    // (their upper quartile), not their middle, which put the heights 2.5 m low on average.
    let (g, cloud) = scanned_stand(12, 800.0, |_| vec![[0.0, 0.0]], [0.0; 3]);
    let res = inventory(&cloud, &Inventory::tls(), &NoProgress).unwrap();
    let truth: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    let r = score(&res.trees, &truth, [0.0, 0.0], 15.0);
    eprintln!("{r:?}");
    let seen = res.trees.iter().filter(|t| t.top_seen).count();
    eprintln!("{seen} of {} tops seen", res.trees.len());
    assert!(r.precision >= 0.95 && r.recall >= 0.8, "{r:?}");
    assert!(
        r.height.rmse < 2.5 && r.height.bias.abs() < 1.5,
        "height RMSE {} m, bias {} m",
        r.height.rmse,
        r.height.bias
    );
}

/// A 20 m plot walked with a rotating-head scanner (a handheld or backpack MLS: VLP-16-like,
/// spin axis horizontal, the head turning at 0.5 Hz; 1.5 cm range noise, SLAM drift up to 3 cm
/// and 0.1°): every stem found, the drift between passes taken out of the diameters.
/// A 20 m plot (seed 13, 400 stems/ha) walked by an MLS sensor set up by `sensor` (tilt and
/// head rotation), with SLAM drift: the cloud, the trees, and the SLAM estimate of the path as
/// (time, x, y, z).
fn walked_plot(
    sensor: impl Fn(&mut cambium_sim::sensor::mls::MlsParams),
) -> (cambium::PointCloud, Vec<TreeRow>, Vec<[f64; 4]>) {
    use cambium_sim::sensor::mls;
    let p = ForestParams {
        plot_size_m: 20.0,
        buffer_m: 5.0,
        density_per_ha: 400.0,
        ..ForestParams::default()
    };
    let seed = 13;
    let g = forest::generate(&p, seed);
    let mut mp = mls::MlsParams {
        waypoints: mls::default_waypoints(g.plot_half),
        ..Default::default()
    };
    sensor(&mut mp);
    let mut rng = cambium_sim::rng::scene_rng(seed, 9);
    let err =
        cambium_sim::path::PoseError::new(&mut rng, mp.drift_m, mp.heading_drift_deg, mp.drift_period_s);
    let (returns, _, est) = mls::scan(&g.scene, &mp, &err, seed);
    let truth: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    let path = est.iter().map(|q| [q.time, q.x, q.y, q.z]).collect();
    (returns.into_cloud([0.0; 3]), truth, path)
}

#[test]
fn mls_plot_with_slam_drift() {
    let (cloud, truth, _) = walked_plot(|mp| {
        mp.tilt_deg = 90.0;
        mp.head_rotation_hz = 0.5;
    });
    let run = |gap: Option<f64>| {
        let params = Inventory {
            pass_gap_s: gap,
            ..Inventory::mls()
        };
        let res = inventory(&cloud, &params, &NoProgress).unwrap();
        score(&res.trees, &truth, [0.0, 0.0], 10.0)
    };
    let with = run(Some(2.0));
    let without = run(None);
    eprintln!("per pass: {with:?}\none circle: {without:?}");
    assert!(with.recall >= 0.97 && with.precision >= 0.95, "{with:?}");
    assert!(with.dbh.rmse < 0.006, "DBH RMSE {} m", with.dbh.rmse);
    assert!(
        with.dbh.rmse < 0.8 * without.dbh.rmse,
        "{} vs {} m",
        with.dbh.rmse,
        without.dbh.rmse
    );
    assert!(with.height.rmse < 2.5, "height RMSE {} m", with.height.rmse);
}

/// The same kind of plot walked with a backpack sensor of fixed tilt (16 beams pitched 25°
/// forward, no head rotation: it looks no higher than ~40°), handed over without its
/// trajectory: the walk read from the points' times tells which crown tops were cut off at
/// the view's limit, where without it every top counts as seen and the heights fall metres
/// short.
#[test]
fn a_fixed_tilt_walk_without_its_trajectory_is_read_from_the_times() {
    let (cloud, truth, given) = walked_plot(|_| {});
    let run = |estimate: bool, trajectory: Option<Vec<[f64; 4]>>| {
        let params = Inventory {
            estimate_trajectory: estimate,
            trajectory,
            ..Inventory::mls()
        };
        let res = inventory(&cloud, &params, &NoProgress).unwrap();
        let unseen = res.trees.iter().filter(|t| !t.top_seen).count();
        (
            score(&res.trees, &truth, [0.0, 0.0], 10.0),
            unseen,
            res.trees.len(),
        )
    };
    let (blind, blind_unseen, n) = run(false, None);
    let (walked, walked_unseen, _) = run(true, None);
    let (known, known_unseen, _) = run(false, Some(given));
    eprintln!(
        "height RMSE: no trajectory {:.2} m ({blind_unseen} of {n} tops unseen), walk from the times {:.2} m ({walked_unseen}), the SLAM trajectory {:.2} m ({known_unseen})",
        blind.height.rmse, walked.height.rmse, known.height.rmse
    );
    assert!(walked.height.rmse < 0.8 * blind.height.rmse);
    assert!(walked_unseen > blind_unseen);
    assert_eq!((walked.recall, walked.dbh.rmse), (blind.recall, blind.dbh.rmse));
}

#[test]
fn degenerate_clouds() {
    use cambium::PointCloud;
    // Empty.
    assert!(inventory(&PointCloud::new(), &Inventory::tls(), &NoProgress).is_err());
    // One point: no terrain.
    let one = PointCloud::from_xyz(&[[1.0, 2.0, 3.0]]);
    let e = inventory(&one, &Inventory::tls(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(e.contains("ground"), "{e}");
    // Bare ground, no trees: an empty table.
    let pts: Vec<[f64; 3]> = (0..2500)
        .map(|i| {
            [
                (i % 50) as f64 * 0.2,
                (i / 50) as f64 * 0.2,
                0.01 * (i % 7) as f64,
            ]
        })
        .collect();
    let res = inventory(&PointCloud::from_xyz(&pts), &Inventory::tls(), &NoProgress).unwrap();
    assert!(res.trees.is_empty());
    // A huge empty extent: a clear error, not an allocation of terabytes.
    let far = PointCloud::from_xyz(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [5e6, 5e6, 0.0]]);
    let e = inventory(&far, &Inventory::tls(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cloth"), "{e}");
}

#[test]
fn stems_hidden_at_breast_height_are_found_higher_up() {
    // Seed 14: tree 51's stem is hidden below 2.7 m from the scanner, seen above.
    let (g, cloud) = single_scan(14, [0.0; 3]);
    let truth: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    let eval = |inv: &Inventory| {
        let res = inventory(&cloud, inv, &NoProgress).unwrap();
        let r = score(&res.trees, &truth, [0.0, 0.0], 15.0);
        (res, r)
    };
    let (res, with) = eval(&Inventory::tls());
    let (_, without) = eval(&Inventory {
        hidden_base: false,
        ..Inventory::tls()
    });
    eprintln!(
        "recall {:.3} (without the second look {:.3}), precision {:.3}",
        with.recall, without.recall, with.precision
    );
    assert!(with.recall > without.recall && with.precision >= 0.95);
    let hidden: Vec<&cambium::stems::Tree> = res
        .trees
        .iter()
        .filter(|t| t.note.contains("breast height hidden"))
        .collect();
    assert!(!hidden.is_empty());
    for t in hidden {
        let near = g
            .trees
            .iter()
            .min_by(|a, b| {
                (a.x - t.x)
                    .hypot(a.y - t.y)
                    .total_cmp(&(b.x - t.x).hypot(b.y - t.y))
            })
            .unwrap();
        match t.dbh_m {
            Some(d) => {
                let e = d - near.dbh_m;
                assert!(e.abs() < 0.03, "tree at {:.1},{:.1}: DBH error {e}", t.x, t.y);
            }
            None => assert!(t.note.contains("too far above 1.3 m"), "{}", t.note),
        }
    }
}

#[test]
fn stems_seen_only_high_up_are_listed_without_a_dbh() {
    // Seed 17: tree 27's stem (33.8 cm, 13.6 m from the scanner) is hidden below ~6 m; the
    // look at 4.8–7.2 m finds it. A line carried down 5 m would miss the DBH by ~10 %: no DBH,
    // but the position, a height and the diameter where the stem was seen.
    let (g, cloud) = single_scan(17, [0.0; 3]);
    let res = inventory(&cloud, &Inventory::tls(), &NoProgress).unwrap();
    let truth = g.trees.iter().find(|t| t.tree_id == 27).unwrap();
    let t = res
        .trees
        .iter()
        .find(|t| (t.x - truth.x).hypot(t.y - truth.y) < 0.75)
        .expect("the stem seen only high up is found");
    eprintln!("{t:?}");
    assert_eq!(t.dbh_m, None);
    assert!(
        t.note.contains("stem seen from") && t.note.contains("too far above 1.3 m"),
        "{}",
        t.note
    );
    assert!(t.height_m.is_some());
    let truth_rows: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    let r = score(&res.trees, &truth_rows, [0.0, 0.0], 15.0);
    assert!(r.precision >= 0.95, "{r:?}");
}

#[test]
fn merged_tls_scans_are_told_from_a_single_one() {
    // Five scans (the centre and the corners of the middle square) merged into one cloud: the
    // stems' lit sides give several scan positions, so no calliper readings and every
    // position judges the tops. One scan position found there instead (as before) gave height
    // RMSE 2.09 m and DBH 1.06 cm.
    let five = |half: f64| {
        let q = 0.5 * half;
        vec![[0.0, 0.0], [-q, -q], [q, -q], [q, q], [-q, q]]
    };
    let (g, cloud) = scanned_plot(11, five, [0.0; 3]);
    let scans = five(g.plot_half);
    let res = inventory(&cloud, &Inventory::tls(), &NoProgress).unwrap();
    let truth: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    let r = score(&res.trees, &truth, [0.0, 0.0], 15.0);
    eprintln!("scan positions {:?}; {r:?}", res.scanners);
    // Each scan crowds the ground round its tripod (`stems::tripods`): the positions found are
    // the scans' own, not the crossings of stems lit by two of them.
    assert_eq!(res.scanners.len(), 5, "{:?}", res.scanners);
    for t in &scans {
        assert!(
            res.scanners
                .iter()
                .any(|s| (s[0] - t[0]).hypot(s[1] - t[1]) < 0.5),
            "{t:?} not among {:?}",
            res.scanners
        );
    }
    assert!(r.recall >= 0.97 && r.precision >= 0.97, "{r:?}");
    assert!(r.dbh.rmse < 0.013 && r.height.rmse < 1.3, "{r:?}");
}

/// A UAV flight at 60 m over a 30 m plot (400 stems/ha) and its `buffer` (m), inventoried with
/// the ULS defaults and scored on the trees of the plot's 15 m circle; with the cloud's size.
fn uls_plot(
    seed: u64,
    buffer: f64,
    pulses_per_m2: Option<f64>,
) -> (cambium::stems::InventoryResult, cambium::eval::Report, usize) {
    use cambium_sim::sensor::als::{self, AlsParams};
    let p = ForestParams {
        plot_size_m: 30.0,
        buffer_m: buffer,
        density_per_ha: 400.0,
        ..ForestParams::default()
    };
    let g = forest::generate(&p, seed);
    let h = g.plot_half + p.buffer_m;
    let mut a = AlsParams::uls();
    if let Some(d) = pulses_per_m2 {
        a.pulse_density_per_m2 = d;
    }
    let cloud = als::scan(&g.scene, &a, [-h, -h], [h, h], seed).into_cloud([0.0; 3]);
    let res = inventory(&cloud, &Inventory::uls(), &NoProgress).unwrap();
    let truth: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    let r = score(&res.trees, &truth, [0.0, 0.0], g.plot_half);
    (res, r, cloud.len())
}

#[test]
fn uls_plot_seen_from_two_flight_lines() {
    // 1500 pulses/m² over the plot and an 8 m buffer (two lines): a stem gets a few points a
    // level through the crowns.
    let (_, r, n) = uls_plot(12, 8.0, Some(1500.0));
    eprintln!(
        "ULS: P {:.3} R {:.3} DBH RMSE {:.2} cm bias {:.2} cm, height RMSE {:.2} m ({n} points)",
        r.precision, r.recall, r.dbh_rmse_cm, r.dbh_bias_cm, r.height.rmse
    );
    // Slices find 0.46 of the stems; the trunks' cylinders most of the rest.
    assert!(r.precision >= 0.9 && r.recall >= 0.75, "{r:?}");
    assert!(r.dbh_rmse_cm <= 2.5, "{:?}", r.dbh);
}

#[test]
fn sparse_uls_stems_from_their_trunks() {
    // The simulator's default UAV flight, 250 pulses/m²: stems get 0-9 points between 1.0 and
    // 1.6 m, too few for any slice; the trunks' cylinders find some, and no false one.
    let (res, r, n) = uls_plot(13, 5.0, None);
    eprintln!(
        "sparse ULS: P {:.3} R {:.3} DBH RMSE {:.2} cm bias {:.2} cm ({n} points)",
        r.precision, r.recall, r.dbh_rmse_cm, r.dbh_bias_cm
    );
    assert!(r.precision >= 0.95 && r.recall >= 0.3, "{r:?}");
    assert!(r.dbh_rmse_cm <= 3.0, "{:?}", r.dbh);
    let from_trunks = res
        .trees
        .iter()
        .filter(|t| t.note.contains("tapering cylinder"))
        .count();
    assert!(from_trunks >= 5, "{from_trunks} stems from their trunks");
}
