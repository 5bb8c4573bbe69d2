//! GNSS-free positioning on simulated stem maps: a stand, its airborne global map, plots with
//! a prior within 10 m; every method with a prior (search radius 30 m) and the default without
//! one. Prints success rates, errors and time per plot.
//! Run: `cargo run --release -p cambium-sim --example locate_bench [SIZE_M] [PLOTS] [SEED]`.
//! `WRITE=DIR` also writes the maps as CSV (global.csv, plot_K.csv, batch.csv for `cambium
//! locate --batch`, truth.csv) for side-by-side runs of other matchers (bench/compare_locate.sh).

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
                x: truth.prior_x,
                y: truth.prior_y,
                radius_m: 30.0,
                heading_deg: None,
                heading_tol_deg: 0.0,
            };
            let r = locate(&l, &gm, with_prior.then_some(&prior), &m);
            if std::env::var("VERBOSE").is_ok() && !(r.is_ok() && (r.x - truth.x).hypot(r.y - truth.y) <= 3.0)
            {
                let in_g = local
                    .iter()
                    .filter(|s| s.truth_id > 0 && g.iter().any(|q| q.truth_id == s.truth_id))
                    .count();
                eprintln!("  plot {} ({} local, {} of them in the global map): {} {:?} err {:.1} matched {} score {:.2} second {:.2}", truth.plot_id, l.len(), in_g, r.status, r.reason, (r.x - truth.x).hypot(r.y - truth.y), r.matched, r.score, r.second_score);
            }
            if std::env::var("MARGINS").is_ok() {
                println!(
                    "M {} {:.2} {}",
                    name,
                    r.score - r.second_score,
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
