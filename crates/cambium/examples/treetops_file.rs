//! Treetops on a normalised cloud with a per-point `treeID` (lidR's MixedConifer.laz): the
//! highest point of each tree id is the reference; lidR's lmf(ws = 5) and cambium's default
//! detector are matched to it one-to-one within 2 m (and counted within 0.5 m of lmf's tops).
//! Run: `cargo run --release -p cambium --example treetops_file FILE.laz`

use cambium::canopy::{self, tops_as_rows as rows, CanopyPoints, Top, Treetops, Window};
use cambium::eval::{evaluate, EvalParams};

fn env(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let path = std::env::args().nth(1).expect("FILE.laz");
    let c = cambium::io::read_path(std::path::Path::new(&path)).unwrap();
    let id = c.extra("treeID").map(|e| e.values.clone());
    let hmin = env("HMIN", 2.0);
    let mut reference = Vec::new();
    if let Some(id) = &id {
        let mut best: std::collections::BTreeMap<i64, usize> = Default::default();
        for i in 0..c.len() {
            if id[i] > 0.0 {
                let e = best.entry(id[i] as i64).or_insert(i);
                if c.z[i] > c.z[*e] {
                    *e = i;
                }
            }
        }
        for &i in best.values() {
            if c.z[i] >= hmin {
                reference.push(Top {
                    x: c.x[i],
                    y: c.y[i],
                    h: c.z[i],
                });
            }
        }
    }
    let t0 = std::time::Instant::now();
    let lmf = canopy::local_maxima_points(&c.x, &c.y, &c.z, &Window::Fixed(5.0), hmin);
    let t_lmf = t0.elapsed().as_secs_f64();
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
    let t0 = std::time::Instant::now();
    let pts = CanopyPoints {
        first: c.return_number.as_deref(),
        ..CanopyPoints::new(&c.x, &c.y, &c.z)
    };
    let (ours, _) = canopy::detect_treetops(&pts, None, &tp).unwrap();
    let t_ours = t0.elapsed().as_secs_f64();
    let p2 = EvalParams {
        max_dist: 2.0,
        ..EvalParams::default()
    };
    for (name, t, s) in [("lmf ws=5", &lmf, t_lmf), ("cambium", &ours, t_ours)] {
        if reference.is_empty() {
            println!("{name:10} {} tops {s:.3} s", t.len());
            continue;
        }
        let r = evaluate(&rows(t), &rows(&reference), &p2);
        println!(
            "{name:10} tops {:4} ref {:4} P {:.3} R {:.3} F1 {:.3} height RMSE {:.2} m {s:.3} s",
            r.detected, r.reference, r.precision, r.recall, r.f1, r.height.rmse
        );
    }
}
