//! GNSS-free positioning on simulated stem maps: a stand, its airborne global map, plots with
//! a prior within 10 m; every method with a prior (search radius 30 m) and the default without
//! one. Prints success rates, errors and time per plot.
//! Run: `cargo run --release -p cambium-sim --example locate_bench [SIZE_M] [PLOTS] [SEED]`.
//! `WRITE=DIR` also writes the maps as CSV (global.csv, plot_K.csv, batch.csv for `cambium
//! locate --batch`, truth.csv) for side-by-side runs of other matchers (bench/compare_locate.sh).
//! `ONLY=K` runs only the K-th method (0–3); `VERBOSE=1` lists each plot not solved within 3 m
//! with the score the true pose gets (found when the true pose scores above the answer: a search
//! failure, else a scoring one); `DIAG=PLOT` dumps that plot's stems against the global map under
//! the true pose; `MARGINS=1` prints each plot's margin, score, matches, stems and whether it was
//! right. `PRIOR_SCALE=F` brings the prior F times as close to the truth; `COMPASS=DEG` adds a
//! heading prior off by up to DEG (the TreePS study's conditions: oriented scans, GNSS nearby).

use cambium::locate::{locate, GlobalMap, LocateMethod, MatchKind, Prior, Stem, TreePs};
use cambium_sim::stemmap::{self, AlsMapParams, StandParams, TlsMapParams};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let size: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(2000.0);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(154);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let t0 = Instant::now();
    let st = stemmap::stand(
        &StandParams {
            size_m: size,
            ..Default::default()
        },
        seed,
    );
    let g = stemmap::global_map(&st, &AlsMapParams::default(), seed);
    let plots = stemmap::plots(&st, size, n, 10.0, &TlsMapParams::default(), seed);
    eprintln!(
        "stand {:.0} ha: {} trees, global map {} trees, {} plots (mean {:.1} local stems) in {:.1} s",
        size * size / 1e4,
        st.len(),
        g.len(),
        plots.len(),
        plots.iter().map(|p| p.1.len()).sum::<usize>() as f64 / plots.len() as f64,
        t0.elapsed().as_secs_f64()
    );
    let (mut se, mut n_t, mut off) = (0.0, 0usize, 0.0);
    for q in g.iter().filter(|q| q.truth_id > 0) {
        let t = &st[q.truth_id - 1];
        se += (q.dbh_m - t.dbh_m).powi(2);
        off += (q.x - t.x).hypot(q.y - t.y);
        n_t += 1;
    }
    eprintln!(
        "global map vs truth: DBH RMSE {:.3} m, mean treetop–stem offset {:.2} m",
        (se / n_t as f64).sqrt(),
        off / n_t as f64
    );
    if let Ok(dir) = std::env::var("WRITE") {
        write_files(std::path::Path::new(&dir), &g, &plots);
        eprintln!("wrote the global map, the local maps, batch.csv and truth.csv to {dir}");
    }
    let t1 = Instant::now();
    let gm = GlobalMap::new(
        g.iter()
            .map(|s| Stem {
                x: s.x,
                y: s.y,
                dbh_m: Some(s.dbh_m),
                height_m: Some(s.height_m),
            })
            .collect(),
    );
    eprintln!("global index built in {:.3} s", t1.elapsed().as_secs_f64());
    let only: Option<usize> = std::env::var("ONLY").ok().and_then(|v| v.parse().ok());
    // PRIOR_SCALE shrinks the prior's offset from the truth; COMPASS (deg) gives a heading prior
    // off the true heading by up to that much (the study's TLS scans were oriented).
    let scale: f64 = std::env::var("PRIOR_SCALE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1.0);
    let compass: Option<f64> = std::env::var("COMPASS").ok().and_then(|v| v.parse().ok());
    let methods: Vec<(&str, LocateMethod, bool)> = vec![
        ("consensus, prior", LocateMethod::default(), true),
        (
            "treeps spatial, prior",
            LocateMethod::TreePs(TreePs::new(MatchKind::Spatial)),
            true,
        ),
        (
            "treeps spatial+dbh, prior",
            LocateMethod::TreePs(TreePs::new(MatchKind::SpatialDbh)),
            true,
        ),
        ("consensus, no prior", no_prior_method(), false),
    ];
    for (mi, (name, m, with_prior)) in methods.into_iter().enumerate() {
        if only.is_some_and(|o| o != mi) {
            continue;
        }
        let t = Instant::now();
        let (mut ok, mut within3, mut wrong, mut err_sum) = (0, 0, 0, 0.0);
        for (truth, local) in &plots {
            let l: Vec<Stem> = local
                .iter()
                .map(|s| Stem {
                    x: s.x,
                    y: s.y,
                    dbh_m: Some(s.dbh_m),
                    height_m: None,
                })
                .collect();
            let prior = Prior {
                x: truth.x + scale * (truth.prior_x - truth.x),
                y: truth.y + scale * (truth.prior_y - truth.y),
                radius_m: 30.0,
                heading_deg: compass.map(|c| {
                    let u = ((truth.plot_id as f64 * 0.618_034) % 1.0) * 2.0 - 1.0;
                    truth.heading_deg + c * u
                }),
                heading_tol_deg: compass.unwrap_or(0.0),
            };
            if std::env::var("DIAG").ok().and_then(|v| v.parse::<usize>().ok()) == Some(truth.plot_id) {
                diag(local, &g, truth);
            }
            let r = locate(&l, &gm, with_prior.then_some(&prior), &m);
            if std::env::var("VERBOSE").is_ok() && !(r.is_ok() && (r.x - truth.x).hypot(r.y - truth.y) <= 3.0)
            {
                let in_g = local
                    .iter()
                    .filter(|s| s.truth_id > 0 && g.iter().any(|q| q.truth_id == s.truth_id))
                    .count();
                let at_truth = Prior {
                    x: truth.x,
                    y: truth.y,
                    radius_m: 1.0,
                    heading_deg: Some(truth.heading_deg),
                    heading_tol_deg: 3.0,
                };
                let t = locate(&l, &gm, Some(&at_truth), &m);
                eprintln!("  plot {} ({} local, {} of them in the global map): {} {:?} err {:.1} matched {} score {:.2} second {:.2}; the truth scores {:.2} matching {}", truth.plot_id, l.len(), in_g, r.status, r.reason, (r.x - truth.x).hypot(r.y - truth.y), r.matched, r.score, r.second_score, t.score, t.matched);
            }
            if std::env::var("MARGINS").is_ok() {
                println!(
                    "M {} {:.2} {:.2} {} {} {}",
                    name,
                    r.score - r.second_score,
                    r.score,
                    r.matched,
                    local.len(),
                    ((r.x - truth.x).hypot(r.y - truth.y) <= 3.0) as u8
                );
            }
            if r.is_ok() {
                ok += 1;
                let e = (r.x - truth.x).hypot(r.y - truth.y);
                if e <= 3.0 {
                    within3 += 1;
                    err_sum += e;
                } else {
                    wrong += 1;
                }
            }
        }
        let per = t.elapsed().as_secs_f64() / plots.len() as f64;
        println!(
            "{name:28} answered {ok:3}/{n}  within 3 m {within3:3} ({:.1} %)  wrong-but-ok {wrong:2} ({:.1} %)  mean error of solved {:.2} m  {:.1} ms/plot",
            100.0 * within3 as f64 / n as f64,
            100.0 * wrong as f64 / n as f64,
            err_sum / within3.max(1) as f64,
            per * 1e3
        );
    }
}

/// The maps as CSV files: global.csv (x,y,dbh_m,height_m), plot_K.csv (x,y,dbh_m in the
/// sensor's frame), batch.csv (plot_id,local,prior_x,prior_y,prior_radius_m) and truth.csv
/// (plot_id,x,y,heading_deg: the sensor in the global frame).
fn write_files(
    dir: &std::path::Path,
    g: &[stemmap::MapStem],
    plots: &[(stemmap::PlotTruth, Vec<stemmap::MapStem>)],
) {
    use std::fmt::Write;
    std::fs::create_dir_all(dir).unwrap();
    let mut s = String::from("x,y,dbh_m,height_m\n");
    for q in g {
        let _ = writeln!(s, "{:.3},{:.3},{:.4},{:.2}", q.x, q.y, q.dbh_m, q.height_m);
    }
    std::fs::write(dir.join("global.csv"), s).unwrap();
    let mut batch = String::from("plot_id,local,prior_x,prior_y,prior_radius_m\n");
    let mut truth = String::from("plot_id,x,y,heading_deg\n");
    for (t, local) in plots {
        let mut s = String::from("x,y,dbh_m\n");
        for q in local {
            let _ = writeln!(s, "{:.3},{:.3},{:.4}", q.x, q.y, q.dbh_m);
        }
        let name = format!("plot_{}.csv", t.plot_id);
        std::fs::write(dir.join(&name), s).unwrap();
        let _ = writeln!(batch, "{},{name},{:.3},{:.3},30", t.plot_id, t.prior_x, t.prior_y);
        let _ = writeln!(truth, "{},{:.3},{:.3},{:.3}", t.plot_id, t.x, t.y, t.heading_deg);
    }
    std::fs::write(dir.join("batch.csv"), batch).unwrap();
    std::fs::write(dir.join("truth.csv"), truth).unwrap();
}

/// The default matcher, with the no-prior search settings overridable for experiments:
/// ANCHORS (stems), PAIR_TOL (m), GATE (DBH sd), TOP_K, and the score's MISS (missing
/// penalty), SIGMA (m), COMPLETE (completeness).
fn no_prior_method() -> LocateMethod {
    let mut c = cambium::locate::Consensus::default();
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    if let Some(v) = env("ANCHORS") {
        c.anchor_stems = v as usize;
    }
    if let Some(v) = env("PAIR_TOL") {
        c.pair_tol_free_m = v;
    }
    if let Some(v) = env("GATE") {
        c.dbh_gate_free = v;
    }
    if let Some(v) = env("MISS") {
        c.missing_penalty = v;
    }
    if let Some(v) = env("SIGMA") {
        c.sigma_m = v;
    }
    if let Some(v) = env("COMPLETE") {
        c.completeness = v;
    }
    if let Some(v) = env("TOP_K") {
        c.top_k = v as usize;
    }
    LocateMethod::Consensus(c)
}

/// The plot's local stems under the true pose: each one's own global stem (when the global map
/// holds it) and the global stems within 3 m (`*` marks its own), then how many global stems
/// inside 13 m have no local stem within 2 m; then the ten thickest local stems (the matcher's
/// anchors) with their global DBH, and how far each pair's distance differs between the maps.
fn diag(local: &[stemmap::MapStem], g: &[stemmap::MapStem], truth: &stemmap::PlotTruth) {
    let (s, c) = truth.heading_deg.to_radians().sin_cos();
    for (i, l) in local.iter().enumerate() {
        let p = [truth.x + c * l.x - s * l.y, truth.y + s * l.x + c * l.y];
        let mut near: Vec<(f64, f64, usize)> = g
            .iter()
            .map(|q| ((q.x - p[0]).hypot(q.y - p[1]), q.dbh_m, q.truth_id))
            .filter(|x| x.0 < 3.0)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let own = g
            .iter()
            .find(|q| l.truth_id > 0 && q.truth_id == l.truth_id)
            .map(|q| (q.x - p[0]).hypot(q.y - p[1]));
        eprintln!(
            "local {i}: r {:.1} dbh {:.3} own {:?}; near: {}",
            l.x.hypot(l.y),
            l.dbh_m,
            own.map(|d| format!("{d:.2}")),
            near.iter()
                .map(|x| format!(
                    "{:.2}m/{:.3}{}",
                    x.0,
                    x.1,
                    if x.2 == l.truth_id { "*" } else { "" }
                ))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    let inside = g
        .iter()
        .filter(|q| (q.x - truth.x).hypot(q.y - truth.y) < 13.0)
        .count();
    let unmatched = g
        .iter()
        .filter(|q| (q.x - truth.x).hypot(q.y - truth.y) < 13.0)
        .filter(|q| {
            !local
                .iter()
                .any(|l| (truth.x + c * l.x - s * l.y - q.x).hypot(truth.y + s * l.x + c * l.y - q.y) < 2.0)
        })
        .count();
    eprintln!("global stems within 13 m: {inside}, with no local stem within 2 m: {unmatched}");
    let mut order: Vec<usize> = (0..local.len()).collect();
    order.sort_by(|&a, &b| local[b].dbh_m.total_cmp(&local[a].dbh_m));
    let anchors: Vec<usize> = order.into_iter().take(10).collect();
    let gi = |l: &stemmap::MapStem| g.iter().find(|q| l.truth_id > 0 && q.truth_id == l.truth_id);
    for &i in &anchors {
        let l = &local[i];
        match gi(l) {
            Some(q) => eprintln!("anchor {i}: dbh {:.3} global dbh {:.3}", l.dbh_m, q.dbh_m),
            None => eprintln!("anchor {i}: dbh {:.3} not in global", l.dbh_m),
        }
    }
    for (a, &i) in anchors.iter().enumerate() {
        for &j in &anchors[a + 1..] {
            if let (Some(p), Some(q)) = (gi(&local[i]), gi(&local[j])) {
                let dl = (local[i].x - local[j].x).hypot(local[i].y - local[j].y);
                let dg = (p.x - q.x).hypot(p.y - q.y);
                eprintln!("pair {i}-{j}: local {dl:.2} global {dg:.2} diff {:.2}", dl - dg);
            }
        }
    }
}
