//! The stem inventory on simulated TLS/MLS plots against the simulator's truth, tree by tree.
//! `cargo run --release -p cambium-sim --example inventory_eval [SEED] [tls|mls|uls]`
//! (env RUST_LOG: the library's log on stderr, e.g. cambium=debug; STEP: TLS angular step, degrees; SCANS: 1, 4 (corners of the plot's middle square) or 5 (and its centre) TLS positions; DRIFT, HEADING_DRIFT, NOISE: MLS pose drift (m, deg) and range noise (m); PASS_GAP: s, 0 for one circle per slice; PASS_MAX: longest pass, s, 0 for no limit; OVAL_ARC: least arc coverage for an oval slice fit, 0 for circles only; TILT, HEAD: MLS spin-axis tilt (deg) and head turns/s; DUMP=x,y: the points near x,y as CSV on stderr; DENSITY: stems/ha; PLOT: plot side, m; CROWN_K: crown extinction, 1/m; PULSES: ULS pulses/m²; OX, OY, OZ: the cloud's origin; TRUE_SCANNER=1: the TLS scan position from the simulator instead of the stems' lit sides; NO_SCANNER=1: none, the crowns' shapes decide which tops were seen; INTENSITY=1: slice fits weighted by intensity; SE=1: each tree's DBH standard error and quality; SHAPE=1: each tree's kind, ellipticity, lean, crown and its section's long axis; ELLMAX: the stems' largest a/b (the simulator's 1.12; 1 for round stems); GROUND=1: the terrain under each tree against the truth; ORACLE=1: on stderr, the height RMSE a perfect crown segmentation would give (each tree's highest point by the simulator's labels) and which segments took each tree's top 2 m); PROFILE=1: each matched tree's crown segment by metre of height (points, the tree's own, and how far their centre stands from its stem and from the nearest other) and which true trees own the segment's points above its top; TRAJ=0: MLS without its trajectory (by default the SLAM estimate is given, as the simulator writes it beside the cloud), TRAJ=2: the walk estimated from the points' times instead; ALLDET=1: every detected tree, inside the plot or not, against the nearest true stem (the stand curve's rows include trees outside the scored plot).

use cambium::eval::{evaluate, EvalParams};
use cambium::io::table::TreeRow;
use cambium::io::NoProgress;
use cambium::stems::{inventory, Inventory};
use cambium_sim::forest::{self, ForestParams};
use cambium_sim::sensor::tls::{self, TlsParams};

fn env(k: &str, d: f64) -> f64 {
    std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(d)
}

/// One scan at the centre, or the centre and the corners of a square of half-side half/2
/// (5 scans), or that square's corners alone (4).
fn tls_positions(n: usize, half: f64) -> Vec<[f64; 2]> {
    let q = 0.5 * half;
    let corners = [[-q, -q], [q, -q], [q, q], [-q, q]];
    match n {
        4 => corners.to_vec(),
        5 => std::iter::once([0.0, 0.0]).chain(corners).collect(),
        _ => vec![[0.0, 0.0]],
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if std::env::var("RUST_LOG").is_ok() {
        tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .init();
    }
    let seed: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(11);
    let sensor = args.get(2).map(String::as_str).unwrap_or("tls");
    let p = ForestParams {
        plot_size_m: env("PLOT", 30.0),
        buffer_m: 5.0,
        density_per_ha: env("DENSITY", 400.0),
        crown_k: env("CROWN_K", ForestParams::default().crown_k),
        ellipticity_max: env("ELLMAX", ForestParams::default().ellipticity_max),
        ..ForestParams::default()
    };
    let g = forest::generate(&p, seed);
    let (cloud, params) = match sensor {
        "mls" => {
            use cambium_sim::sensor::mls;
            let mp = mls::MlsParams {
                waypoints: mls::default_waypoints(g.plot_half),
                drift_m: env("DRIFT", 0.03),
                heading_drift_deg: env("HEADING_DRIFT", 0.1),
                range_noise_m: env("NOISE", 0.015),
                tilt_deg: env("TILT", 25.0),
                head_rotation_hz: env("HEAD", 0.0),
                ..Default::default()
            };
            let mut rng = cambium_sim::rng::scene_rng(seed, 9);
            let err = cambium_sim::path::PoseError::new(
                &mut rng,
                mp.drift_m,
                mp.heading_drift_deg,
                mp.drift_period_s,
            );
            let (r, _, est) = mls::scan(&g.scene, &mp, &err, seed);
            let mut inv = Inventory::mls();
            // TRAJ=2: no trajectory, the walk estimated from the points' times; 0: neither.
            inv.estimate_trajectory = env("TRAJ", 1.0) == 2.0;
            if env("TRAJ", 1.0) == 1.0 {
                // The SLAM estimate of the path, as the simulator writes it beside the cloud.
                inv.trajectory = Some(est.iter().map(|q| [q.time, q.x, q.y, q.z]).collect());
            }
            (r.into_cloud([0.0; 3]), inv)
        }
        "uls" => {
            use cambium_sim::sensor::als::{self, AlsParams};
            let h = g.plot_half + p.buffer_m;
            let ap = AlsParams {
                pulse_density_per_m2: env("PULSES", AlsParams::uls().pulse_density_per_m2),
                ..AlsParams::uls()
            };
            let r = als::scan(&g.scene, &ap, [-h, -h], [h, h], seed);
            (r.into_cloud([0.0; 3]), Inventory::uls())
        }
        _ => {
            let s = tls::scan(
                &g.scene,
                &TlsParams {
                    step_deg: env("STEP", 0.12),
                    positions: tls_positions(env("SCANS", 1.0) as usize, g.plot_half),
                    ..TlsParams::default()
                },
                seed,
            );
            (
                s.into_cloud([env("OX", 0.0), env("OY", 0.0), env("OZ", 0.0)]),
                Inventory::tls(),
            )
        }
    };
    let mut params = params;
    if std::env::var("OVAL_ARC").is_ok() {
        params.oval_min_arc = Some(env("OVAL_ARC", 0.15)).filter(|a| *a > 0.0);
    }
    if std::env::var("PASS_MAX").is_ok() {
        params.pass_max_s = Some(env("PASS_MAX", 5.0)).filter(|g| *g > 0.0);
    }
    if std::env::var("PASS_GAP").is_ok() {
        params.pass_gap_s = Some(env("PASS_GAP", 2.0)).filter(|g| *g > 0.0);
    }
    if let Ok(at) = std::env::var("DUMP") {
        // The points within DUMP_R m (0.6) of x,y (scene frame), as x,y,z,class,tree CSV on
        // stderr.
        let v: Vec<f64> = at.split(',').filter_map(|t| t.parse().ok()).collect();
        let cls = cloud.classification.clone().unwrap_or_default();
        let tree = cloud.extra("tree_id").map(|e| e.values.clone());
        for i in 0..cloud.len() {
            if (cloud.x[i] - v[0]).hypot(cloud.y[i] - v[1]) < env("DUMP_R", 0.6) {
                eprintln!(
                    "{},{},{},{},{}",
                    cloud.x[i],
                    cloud.y[i],
                    cloud.z[i],
                    cls.get(i).copied().unwrap_or(0),
                    tree.as_ref().map_or(0.0, |t| t[i])
                );
            }
        }
    }
    if std::env::var("TRUE_SCANNER").is_ok() && sensor == "tls" {
        params.scanners = Some(
            tls_positions(env("SCANS", 1.0) as usize, g.plot_half)
                .into_iter()
                .map(|[x, y]| [x, y, g.scene.terrain.height(x, y) + 1.5])
                .collect(),
        );
    }
    if std::env::var("INTENSITY").is_ok() {
        params.intensity_weights = true;
    }
    if std::env::var("CALIPER").is_ok() {
        params.caliper = env("CALIPER", 1.0) > 0.0;
    }
    if std::env::var("TRUNKS").is_ok() {
        // `TRUNKS=1` adds the trunk look (ULS's default) to any platform, `TRUNKS=0` drops it.
        params.trunks = (env("TRUNKS", 1.0) > 0.0).then(Default::default);
    }
    if std::env::var("NO_SCANNER").is_ok() {
        // As `--scanner none`: the crowns' shapes alone say which tops were seen.
        params.scanners = Some(Vec::new());
    }
    let res = inventory(&cloud, &params, &NoProgress).unwrap();
    for sp in &res.scanners {
        eprintln!(
            "scan position (tops' visibility): {:.2}, {:.2}, {:.2}",
            sp[0], sp[1], sp[2]
        );
    }
    let truth: Vec<TreeRow> = g.trees.iter().map(|t| t.row()).collect();
    let found: Vec<TreeRow> = res.trees.iter().map(|t| t.row()).collect();
    let half = 0.5 * p.plot_size_m;
    let r = evaluate(
        &found,
        &truth,
        &EvalParams {
            max_dist: 0.75,
            min_dbh: 0.1,
            plot: Some((0.0, 0.0, half)),
        },
    );
    // Detections in the plot matched to no true tree, with the nearest true tree.
    let matched: std::collections::HashSet<usize> = r.pairs.iter().map(|p| p.detected).collect();
    for (k, d) in res.trees.iter().enumerate() {
        if matched.contains(&k) || d.x.hypot(d.y) > half {
            continue;
        }
        let near = g.trees.iter().min_by(|a, b| {
            (a.x - d.x)
                .hypot(a.y - d.y)
                .total_cmp(&(b.x - d.x).hypot(b.y - d.y))
        });
        if let Some(t) = near {
            println!(
                "unmatched {:.2},{:.2} dbh {:.1} cm ({} slices, arc {:.2}, rmse {:.1} mm, lean {:.1}°, quality {:.2}): nearest true tree {} {:.2} m away, dbh {:.1} cm",
                d.x,
                d.y,
                d.dbh_m.map_or(f64::NAN, |v| 100.0 * v),
                d.n_slices,
                d.arc_coverage.unwrap_or(f64::NAN),
                d.rmse_m.map_or(f64::NAN, |v| 1000.0 * v),
                d.lean_deg,
                d.quality,
                t.tree_id,
                (t.x - d.x).hypot(t.y - d.y),
                100.0 * t.dbh_m
            );
        }
    }
    println!(
        "tree  ref_dbh_cm  est_dbh_cm  err_cm  ref_h  est_h  slices  arc  rmse_mm  x,y  top  source  note"
    );
    for pr in &r.pairs {
        let d = &res.trees[pr.detected];
        let t = &g.trees[pr.reference];
        let e = d.dbh_m.map(|v| 100.0 * (v - t.dbh_m));
        println!(
            "{:4}/{:<3}  {:8.1}  {:8.1}  {:6.2}  {:5.1}  {:5.1}  {:3}  {:.2}  {:5.1}  {:.2},{:.2}  {} {}  {}",
            t.tree_id,
            d.tree_id,
            100.0 * t.dbh_m,
            d.dbh_m.map_or(f64::NAN, |v| 100.0 * v),
            e.unwrap_or(f64::NAN),
            t.height_m,
            d.height_m.unwrap_or(f64::NAN),
            d.n_slices,
            d.arc_coverage.unwrap_or(f64::NAN),
            d.rmse_m.map_or(f64::NAN, |v| 1000.0 * v),
            t.x,
            t.y,
            if d.top_seen { "seen" } else { "unseen" },
            d.height_source,
            d.note
        );
        if std::env::var("GROUND").is_ok() {
            // The terrain under the tree (the median over its points below 3 m) against the truth.
            let mut g0: Vec<f64> = (0..cloud.len())
                .filter(|&i| {
                    (cloud.x[i] - t.x).hypot(cloud.y[i] - t.y) < 0.6 && res.height_above_ground[i] < 3.0
                })
                .map(|i| cloud.z[i] - res.height_above_ground[i])
                .collect();
            g0.sort_by(f64::total_cmp);
            let m = g0.get(g0.len() / 2).copied().unwrap_or(f64::NAN);
            println!(
                "      ground ours {:.3} truth {:.3} diff {:+.3}",
                m,
                t.z_ground,
                m - t.z_ground
            );
        }
        if std::env::var("SE").is_ok() {
            println!(
                "      se_cm {:.2} quality {:.2}",
                d.dbh_se_m.map_or(f64::NAN, |v| 100.0 * v),
                d.quality
            );
        }
        if std::env::var("SHAPE").is_ok() {
            println!(
                "      kind {:?} ellipticity {:.3} lean {:.1}° crown base {:.1} m crown radius {:.1} m long axis {:.1}°",
                t.kind, t.ellipticity, t.lean_deg, t.crown_base_m, t.crown_radius_m, t.long_axis_deg
            );
        }
    }
    if std::env::var("ORACLE").is_ok() && cloud.extra("tree_id").is_some() {
        // Each tree's highest point by the simulator's own labels: what a perfect segmentation gives.
        let ids = cloud
            .extra("tree_id")
            .map(|c| c.values.clone())
            .unwrap_or_default();
        let mut top: std::collections::HashMap<u32, f64> = Default::default();
        for i in 0..cloud.len() {
            let e = top.entry(ids[i] as u32).or_insert(f64::MIN);
            *e = e.max(res.height_above_ground[i]);
        }
        let (mut s2, mut n) = (0.0, 0);
        for pr in &r.pairs {
            let t = &g.trees[pr.reference];
            if let Some(h) = top.get(&t.tree_id) {
                s2 += (h - t.height_m).powi(2);
                n += 1;
                eprintln!("ORACLE true {} h {:.2} oracle {:.2}", t.tree_id, t.height_m, h);
            }
        }
        eprintln!("ORACLE rmse {:.2} m over {n}", (s2 / n as f64).sqrt());
        // For each true tree: who owns its top 2 m of points (detected id -> true id).
        let det2true: std::collections::HashMap<u32, u32> = r
            .pairs
            .iter()
            .map(|pr| (res.trees[pr.detected].tree_id, g.trees[pr.reference].tree_id))
            .collect();
        for pr in &r.pairs {
            let t = &g.trees[pr.reference];
            let d = &res.trees[pr.detected];
            let Some(&h) = top.get(&t.tree_id) else { continue };
            let mut owners: std::collections::BTreeMap<i64, usize> = Default::default();
            for i in 0..cloud.len() {
                if ids[i] as u32 == t.tree_id && res.height_above_ground[i] >= h - 2.0 {
                    let l = res.tree_of[i];
                    let key = if l == 0 {
                        -1
                    } else {
                        det2true.get(&l).map_or(-(l as i64) - 1000, |v| *v as i64)
                    };
                    *owners.entry(key).or_default() += 1;
                }
            }
            eprintln!(
                "OWN true {} det {} h {:.1} est {:.1} owners of top 2 m {:?}",
                t.tree_id,
                d.tree_id,
                t.height_m,
                d.height_m.unwrap_or(f64::NAN),
                owners
            );
        }
    }
    // Per point: the simulator's tree id (empty when the cloud has none).
    let true_ids: Vec<f64> = cloud
        .extra("tree_id")
        .map(|c| c.values.clone())
        .unwrap_or_default();
    if std::env::var("HDBG").is_ok() {
        // Heights off by over 2 m: whose points are at the top of the tree's crown segment.
        let ids = &true_ids;
        for pr in &r.pairs {
            let d = &res.trees[pr.detected];
            let t = &g.trees[pr.reference];
            let Some(h) = d.height_m else { continue };
            if (h - t.height_m).abs() < 2.0 || ids.is_empty() {
                continue;
            }
            let mut owners: std::collections::BTreeMap<u32, usize> = Default::default();
            for i in 0..cloud.len() {
                if res.tree_of[i] == d.tree_id && res.height_above_ground[i] >= h - 1.0 {
                    *owners.entry(ids[i] as u32).or_default() += 1;
                }
            }
            let stem: usize = (0..cloud.len()).filter(|&i| res.tree_of[i] == d.tree_id).count();
            println!(
                "height of tree {} ({:.1} m) taken as {h:.1} m ({}): top metre's points by true tree {owners:?}; segment {stem} points",
                t.tree_id, t.height_m, d.height_source
            );
        }
    }
    if std::env::var("PROFILE").is_ok() && !true_ids.is_empty() {
        // Each tree's segment by metre of height: points, and how many are the tree's own.
        let ids = &true_ids;
        for pr in &r.pairs {
            let d = &res.trees[pr.detected];
            let t = &g.trees[pr.reference];
            let mut bins: std::collections::BTreeMap<i64, (usize, usize, f64, f64)> = Default::default();
            let mut foreign: std::collections::BTreeMap<u32, usize> = Default::default();
            for i in 0..cloud.len() {
                if res.tree_of[i] == d.tree_id && res.height_above_ground[i] > t.height_m - 8.0 {
                    let e = bins.entry(res.height_above_ground[i].floor() as i64).or_default();
                    e.0 += 1;
                    e.2 += cloud.x[i];
                    e.3 += cloud.y[i];
                    if ids[i] as u32 == t.tree_id {
                        e.1 += 1;
                    } else if res.height_above_ground[i] > t.height_m {
                        *foreign.entry(ids[i] as u32).or_default() += 1;
                    }
                }
            }
            let owners: Vec<String> = foreign
                .iter()
                .map(|(id, n)| {
                    let w = g.trees.iter().find(|u| u.tree_id == *id);
                    let det = w.is_some_and(|w| res.trees.iter().any(|u| (u.x - w.x).hypot(u.y - w.y) < 0.5));
                    format!(
                        "{id}:{n}(h {:.1} at {:.1} m{})",
                        w.map_or(f64::NAN, |w| w.height_m),
                        w.map_or(f64::NAN, |w| (w.x - t.x).hypot(w.y - t.y)),
                        if det { "" } else { ", undetected" }
                    )
                })
                .collect();
            println!("FOREIGN true {} above its top: {}", t.tree_id, owners.join(" "));
            let row: Vec<String> = bins
                .iter()
                .map(|(h, (n, o, sx, sy))| {
                    let (cx, cy) = (sx / *n as f64, sy / *n as f64);
                    let own = (cx - d.x).hypot(cy - d.y);
                    let other = res
                        .trees
                        .iter()
                        .filter(|u| u.tree_id != d.tree_id)
                        .map(|u| (cx - u.x).hypot(cy - u.y))
                        .fold(f64::MAX, f64::min);
                    format!("{h}:{n}/{o}[{own:.1},{other:.1}]")
                })
                .collect();
            println!(
                "PROFILE true {} h {:.1} est {:.1} ({}) {}",
                t.tree_id,
                t.height_m,
                d.height_m.unwrap_or(f64::NAN),
                d.height_source,
                row.join(" ")
            );
        }
    }
    if std::env::var("ALLDET").is_ok() {
        // Every detected tree, inside the plot or not, against the nearest true stem.
        for d in &res.trees {
            let near = g.trees.iter().min_by(|a, b| {
                (a.x - d.x)
                    .hypot(a.y - d.y)
                    .total_cmp(&(b.x - d.x).hypot(b.y - d.y))
            });
            if let Some(t) = near.filter(|t| (t.x - d.x).hypot(t.y - d.y) < 0.5) {
                println!(
                    "ALLDET det {} true {} dbh {:.1}/{:.1} h {:.1}/{:.1} {} {}",
                    d.tree_id,
                    t.tree_id,
                    100.0 * t.dbh_m,
                    d.dbh_m.map_or(f64::NAN, |v| 100.0 * v),
                    t.height_m,
                    d.height_m.unwrap_or(f64::NAN),
                    if d.top_seen { "seen" } else { "unseen" },
                    d.height_source
                );
            }
        }
    }
    // The missed: how much of each stem the scan saw at breast height (class 20 = stem).
    let matched: std::collections::HashSet<usize> = r.pairs.iter().map(|p| p.reference).collect();
    let cls = cloud.classification.clone();
    for (k, t) in g.trees.iter().enumerate() {
        if matched.contains(&k) || t.dbh_m < 0.1 || t.x.hypot(t.y) > half {
            continue;
        }
        let (mut bh, mut stem) = (0, 0);
        let mut zs: Vec<f64> = Vec::new();
        if let (false, Some(cls)) = (true_ids.is_empty(), &cls) {
            for i in 0..cloud.len() {
                if true_ids[i] as u32 == t.tree_id && cls[i] == 20 {
                    stem += 1;
                    let z = cloud.z[i] - t.z_ground;
                    zs.push(z);
                    if (1.0..=1.6).contains(&z) {
                        bh += 1;
                    }
                }
            }
        }
        zs.sort_by(f64::total_cmp);
        let q = |f: f64| {
            zs.get((f * zs.len() as f64) as usize)
                .copied()
                .unwrap_or(f64::NAN)
        };
        println!(
            "missed tree {:4}  dbh {:5.1} cm  at {:6.2},{:6.2}  stem points {stem} ({bh} at 1.0–1.6 m; z 5/50/95 % {:.1}/{:.1}/{:.1} m)",
            t.tree_id,
            100.0 * t.dbh_m,
            t.x,
            t.y,
            q(0.05),
            q(0.5),
            q(0.95)
        );
    }
    println!(
        "P {:.3} R {:.3} DBH RMSE {:.2} cm bias {:.2} cm; height RMSE {:.2} m bias {:.2} m (matched {} of {})",
        r.precision,
        r.recall,
        100.0 * r.dbh.rmse,
        100.0 * r.dbh.bias,
        r.height.rmse,
        r.height.bias,
        r.matched,
        r.reference
    );
}
