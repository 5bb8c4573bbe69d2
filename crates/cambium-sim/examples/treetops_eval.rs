//! Treetops on simulated ALS scenes against the truth: lidR's lmf(ws = 5, hmin = 2) on the
//! points and cambium's default detector, scored on the trees of the upper canopy, matched
//! one-to-one within 2 m.
//! Run: `cargo run --release -p cambium-sim --example treetops_eval [SEEDS [FIRST]]` (SEEDS scenes from seed FIRST, 1)
//! Env: DENSITY (stems/ha, 350), CONIFER (fraction, 0.6), PULSES (per m², 15), SLOPE (0.08),
//! CROWN_K (foliage extinction, 1/m; the simulator's 0.9 by default, 100 for opaque crowns),
//! DSM (1: maxima on elevations), and the detector's RES, CLOSING_M, SIGMA, WA, WB, HMIN, PA, PF, APEX (0: heights of the
//! highest returns), EXTINCTION (the foliage's, 1/m, for the apex heights; estimated when unset, 0 for none).

use cambium::canopy::{self, tops_as_rows, CanopyPoints, Treetops, Window};
use cambium::eval::{evaluate, EvalParams};
use cambium_sim::als_plot::als_plot;
use cambium_sim::forest::ForestParams;
use cambium_sim::sensor::als::AlsParams;

fn env(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let seeds: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(4);
    let fp = ForestParams {
        plot_size_m: 80.0,
        density_per_ha: env("DENSITY", 350.0),
        conifer_fraction: env("CONIFER", 0.6),
        crown_k: env("CROWN_K", ForestParams::default().crown_k),
        terrain: cambium_sim::terrain::TerrainParams {
            slope: env("SLOPE", 0.08),
            ..Default::default()
        },
        ..ForestParams::default()
    };
    let ap = AlsParams {
        pulse_density_per_m2: env("PULSES", 15.0),
        ..AlsParams::default()
    };
    let d = Treetops::default();
    let tp = Treetops {
        res: env("RES", d.res),
        closing_m: env("CLOSING_M", d.closing_m),
        sigma: env("SIGMA", d.sigma),
        window: Window::Linear {
            a: env("WA", 1.0),
            b: env("WB", 0.1),
            min: 1.0,
            max: 6.0,
        },
        hmin: env("HMIN", d.hmin),
        prominence: (env("PA", d.prominence.0), env("PF", d.prominence.1)),
        apex: env("APEX", 1.0) > 0.0,
        crown_extinction: Some(env("EXTINCTION", -1.0)).filter(|k| *k >= 0.0),
    };
    let mut sums = [[0.0f64; 4]; 2];
    let first: u64 = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    for seed in first..first + seeds {
        let s = als_plot(&fp, &ap, seed);
        let inside = |t: &&canopy::Top| t.x.abs() <= s.half && t.y.abs() <= s.half;
        let t0 = std::time::Instant::now();
        let lmf = canopy::local_maxima_points(&s.x, &s.y, &s.hag, &Window::Fixed(5.0), 2.0);
        let t_lmf = t0.elapsed().as_secs_f64();
        let t0 = std::time::Instant::now();
        let pts = CanopyPoints {
            first: Some(&s.return_number),
            ..CanopyPoints::new(&s.x, &s.y, &s.hag)
        };
        let z = (env("DSM", 1.0) > 0.0).then_some(&s.z[..]);
        let grid = canopy::HighestPoints::of_points(&pts, z, tp.res).unwrap();
        let (ours, _) = canopy::detect_treetops_in(&grid, &tp);
        let t_ours = t0.elapsed().as_secs_f64();
        match canopy::foliage_extinction(&grid, tp.hmin) {
            Some(k) => println!("seed {seed} foliage extinction read from the first returns: {k:.2} /m"),
            None => println!("seed {seed} foliage extinction: too few level canopy cells to tell"),
        }
        for (k, (name, found, secs)) in [("lmf ws=5", lmf, t_lmf), ("cambium", ours, t_ours)]
            .into_iter()
            .enumerate()
        {
            let p = EvalParams {
                max_dist: 2.0,
                min_dbh: 0.5,
                plot: None,
            };
            let rows = tops_as_rows(found.iter().filter(inside));
            let rep = evaluate(&rows, &s.reference, &p);
            println!(
                "seed {seed} {name:10} tops {:4} ref {:4} P {:.3} R {:.3} F1 {:.3} height RMSE {:.2} m bias {:+.2} m  {:.2} s",
                rep.detected, rep.reference, rep.precision, rep.recall, rep.f1, rep.height.rmse, rep.height.bias, secs
            );
            if k == 1 && env("DIAG", 0.0) > 0.0 {
                // Each missed upper-canopy tree: its top against the highest point within 0.5 m
                // of it (buried when that is well above), and the nearest detected top.
                let hit: std::collections::HashSet<usize> = rep.pairs.iter().map(|p| p.reference).collect();
                for (i, r) in s.reference.iter().enumerate() {
                    if r.dbh_m != Some(1.0) || hit.contains(&i) || r.x.abs() > s.half || r.y.abs() > s.half {
                        continue;
                    }
                    let th = r.height_m.unwrap();
                    let mut above = f64::MIN;
                    let mut own = f64::MIN;
                    for j in 0..s.x.len() {
                        let d = (s.x[j] - r.x).hypot(s.y[j] - r.y);
                        if d < 0.5 {
                            above = above.max(s.hag[j]);
                        }
                        if d < 1.5 {
                            own = own.max(s.hag[j]);
                        }
                    }
                    let near = rows
                        .iter()
                        .map(|t| ((t.x - r.x).hypot(t.y - r.y), t.height_m.unwrap()))
                        .min_by(|a, b| a.0.total_cmp(&b.0))
                        .unwrap();
                    println!(
                        "  missed ({:6.1},{:6.1}) h {:5.1}  max within 0.5 m {:5.1}, 1.5 m {:5.1}; nearest top {:4.1} m away at {:5.1}",
                        r.x, r.y, th, above, own, near.0, near.1
                    );
                }
            }
            for (v, add) in sums[k]
                .iter_mut()
                .zip([rep.precision, rep.recall, rep.f1, rep.height.rmse])
            {
                *v += add;
            }
        }
    }
    for (k, name) in ["lmf ws=5", "cambium"].iter().enumerate() {
        let n = seeds as f64;
        let m = sums[k].map(|v| v / n);
        println!(
            "mean {name:10} P {:.3} R {:.3} F1 {:.3} height RMSE {:.2} m",
            m[0], m[1], m[2], m[3]
        );
    }
}
