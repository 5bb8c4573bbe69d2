//! Stem maps with known poses: a random stand, a global map of its dominant trees (positions
//! shifted as treetops are, DBH with ~7 cm error), local plots cut out and turned.

use super::*;
use crate::rng::Stream;

struct Stand {
    trees: Vec<Stem>,
}

fn normal(s: &mut Stream) -> f64 {
    (0..6).map(|_| s.uniform()).sum::<f64>() - 3.0
}

fn stand(size: f64, per_ha: f64, seed: u64) -> Stand {
    let mut s = Stream::new(seed);
    let n = (size * size / 1e4 * per_ha) as usize;
    let trees = (0..n)
        .map(|_| {
            let dbh = 0.1 + 0.5 * s.uniform().powi(2);
            Stem {
                x: s.uniform() * size,
                y: s.uniform() * size,
                dbh_m: Some(dbh),
                height_m: Some(1.3 + 35.0 * (1.0 - (-4.0 * dbh).exp())),
            }
        })
        .collect();
    Stand { trees }
}

/// Every other tree (the canopy's), moved up to ~1 m (lean + treetop error), DBH ± 7 cm.
fn global(st: &Stand, seed: u64) -> GlobalMap {
    let mut s = Stream::new(seed);
    let stems = st
        .trees
        .iter()
        .filter_map(|t| {
            if s.uniform() >= 0.65 {
                return None;
            }
            Some(Stem {
                x: t.x + 0.5 * normal(&mut s),
                y: t.y + 0.5 * normal(&mut s),
                dbh_m: t.dbh_m.map(|d| (d + 0.07 * normal(&mut s)).max(0.05)),
                height_m: t.height_m,
            })
        })
        .collect();
    GlobalMap::new(stems)
}

/// The stems within `r` of (x, y), 90 % of them, in a frame turned by `heading` (rad).
fn local(st: &Stand, x: f64, y: f64, heading: f64, r: f64, seed: u64) -> Vec<Stem> {
    let mut s = Stream::new(seed);
    let (sn, cs) = heading.sin_cos();
    st.trees
        .iter()
        .filter(|t| (t.x - x).hypot(t.y - y) <= r)
        .filter_map(|t| {
            if s.uniform() >= 0.9 {
                return None;
            }
            let (dx, dy) = (t.x - x, t.y - y);
            // global = R(heading) · local + (x, y)  ⇒  local = R(−heading) · (global − (x, y))
            Some(Stem {
                x: cs * dx + sn * dy + 0.02 * normal(&mut s),
                y: -sn * dx + cs * dy + 0.02 * normal(&mut s),
                dbh_m: t.dbh_m.map(|d| d + 0.01 * normal(&mut s)),
                height_m: None,
            })
        })
        .collect()
}

#[test]
fn kabsch_recovers_a_rotation_and_shift() {
    let a = [[0.0, 0.0], [3.0, 0.0], [0.0, 2.0], [5.0, 5.0]];
    let tf = Rigid {
        theta: 0.7,
        t: [100.0, -50.0],
    };
    let b: Vec<[f64; 2]> = a.iter().map(|p| tf.apply(*p)).collect();
    let k = kabsch(&a, &b, &[1.0; 4]).unwrap();
    assert!((k.theta - 0.7).abs() < 1e-12 && (k.t[0] - 100.0).abs() < 1e-9 && (k.t[1] + 50.0).abs() < 1e-9);
    assert!(kabsch(&a[..1], &b[..1], &[1.0]).is_none());
}

#[test]
fn trilateration_finds_the_centre() {
    let c = [[10.0, 0.0], [0.0, 10.0], [-7.0, -7.0]];
    let r: Vec<f64> = c.iter().map(|p| (p[0] - 1.0f64).hypot(p[1] - 2.0)).collect();
    let p = treeps::trilaterate(&c, &r, [0.0, 0.0]);
    assert!((p[0] - 1.0).abs() < 1e-6 && (p[1] - 2.0).abs() < 1e-6, "{p:?}");
}

#[test]
fn consensus_with_and_without_a_prior() {
    let st = stand(600.0, 250.0, 1);
    let g = global(&st, 2);
    let mut ok_prior = 0;
    let mut ok_free = 0;
    let mut wrong = 0;
    for k in 0..20 {
        let mut s = Stream::new(100 + k);
        let (x, y) = (50.0 + 500.0 * s.uniform(), 50.0 + 500.0 * s.uniform());
        let h = s.uniform() * std::f64::consts::TAU;
        let l = local(&st, x, y, h, 15.0, 200 + k);
        let prior = Prior {
            x: x + 7.0,
            y: y - 5.0,
            radius_m: 30.0,
            heading_deg: None,
            heading_tol_deg: 0.0,
        };
        for (p, ok) in [(Some(&prior), &mut ok_prior), (None, &mut ok_free)] {
            let r = locate(&l, &g, p, &LocateMethod::default());
            if r.is_ok() {
                let e = (r.x - x).hypot(r.y - y);
                if e <= 3.0 {
                    *ok += 1;
                    let dh = (r.heading_deg - h.to_degrees()).rem_euclid(360.0);
                    assert!(
                        dh.min(360.0 - dh) < 3.0,
                        "heading {} vs {}",
                        r.heading_deg,
                        h.to_degrees()
                    );
                    assert!(r.uncertainty_m > 0.0 && r.uncertainty_m < 1.0);
                    assert!(r.pairs.len() == r.matched && r.matched >= 5);
                } else {
                    eprintln!("plot {k}: wrong by {e:.1} m (prior {}): {r:?}", p.is_some());
                    wrong += 1;
                }
            }
        }
    }
    assert!(ok_prior >= 17, "{ok_prior}/20 with a prior");
    assert!(ok_free >= 13, "{ok_free}/20 without");
    assert_eq!(wrong, 0);
}

#[test]
fn treeps_with_a_prior_and_both_match_kinds() {
    let st = stand(300.0, 250.0, 3);
    let g = global(&st, 4);
    let (x, y, h) = (150.0, 140.0, 0.6);
    let l = local(&st, x, y, h, 15.0, 5);
    let prior = Prior {
        x: x + 1.5,
        y: y - 1.0,
        radius_m: 10.0,
        heading_deg: None,
        heading_tol_deg: 0.0,
    };
    let r = locate(&l, &g, Some(&prior), &LocateMethod::TreePs(TreePs::default()));
    assert!(r.is_ok(), "{r:?}");
    assert!((r.x - x).hypot(r.y - y) < 1.0, "{r:?}");
    let r2 = locate(
        &l,
        &g,
        Some(&prior),
        &LocateMethod::TreePs(TreePs::new(MatchKind::SpatialDbh)),
    );
    assert!(r2.matched <= r.matched + 5);
    let none = locate(&l, &g, None, &LocateMethod::TreePs(TreePs::default()));
    assert!(!none.is_ok() && none.reason.unwrap().contains("prior"));
}

#[test]
fn a_plantation_grid_or_a_handful_of_stems_is_no_solution() {
    // A perfect 4 m grid: every shift by a grid step fits as well.
    let trees: Vec<Stem> = (0..50 * 50)
        .map(|k| Stem {
            x: (k % 50) as f64 * 4.0,
            y: (k / 50) as f64 * 4.0,
            dbh_m: Some(0.3),
            height_m: None,
        })
        .collect();
    let g = GlobalMap::new(trees.clone());
    let l: Vec<Stem> = trees
        .iter()
        .filter(|t| (t.x - 100.0).hypot(t.y - 100.0) < 12.0)
        .map(|t| Stem {
            x: t.x - 100.0,
            y: t.y - 100.0,
            ..*t
        })
        .collect();
    let prior = Prior {
        x: 102.0,
        y: 99.0,
        radius_m: 30.0,
        heading_deg: None,
        heading_tol_deg: 0.0,
    };
    let r = locate(&l, &g, Some(&prior), &LocateMethod::default());
    assert!(!r.is_ok(), "{r:?}");
    assert!(r.reason.unwrap().contains("ambiguous"));
    // Two stems, NaN stems, an empty global map.
    let two = &l[..2];
    assert!(!locate(two, &g, Some(&prior), &LocateMethod::default()).is_ok());
    let nan = vec![
        Stem {
            x: f64::NAN,
            y: 0.0,
            dbh_m: None,
            height_m: None
        };
        5
    ];
    assert!(locate(&nan, &g, None, &LocateMethod::default())
        .reason
        .unwrap()
        .contains("0 local stems"));
    let empty = GlobalMap::new(Vec::new());
    assert!(locate(&l, &empty, None, &LocateMethod::default())
        .reason
        .unwrap()
        .contains("empty"));
}

#[test]
fn dbh_chance_follows_the_maps_own_dbhs() {
    let stems: Vec<Stem> = (0..100)
        .map(|i| Stem {
            x: i as f64,
            y: 0.0,
            dbh_m: Some(0.30),
            height_m: None,
        })
        .collect();
    let g = GlobalMap::new(stems);
    // All the mass near 30 cm (smoothed by 2 cm), a floor of 1/3 per m elsewhere.
    assert!(g.dbh_chance(30) > 10.0, "{}", g.dbh_chance(30));
    assert!((g.dbh_chance(60) - 1.0 / 3.0).abs() < 1e-9);
    assert_eq!(g.dbh_chance(DBH_UNKNOWN), 2.5);
    assert_eq!(dbh_code(Some(0.304)), 30);
    assert_eq!(dbh_code(Some(f64::NAN)), DBH_UNKNOWN);
    assert_eq!(dbh_code(Some(3.0)), 126);
    let none = GlobalMap::new(vec![Stem {
        x: 0.0,
        y: 0.0,
        dbh_m: None,
        height_m: None,
    }]);
    assert_eq!(none.dbh_chance(30), 2.5);
}

#[test]
fn the_margin_needed_falls_with_a_score_chance_seldom_reaches() {
    let m = consensus::Consensus::default();
    let need = |best: f64| consensus::needed_margin(&m, best);
    // Up to 12 nats the full margin; half a nat less per nat above; never below 2.5.
    assert_eq!(need(5.0), 5.0);
    assert_eq!(need(12.0), 5.0);
    assert!((need(14.0) - 4.0).abs() < 1e-12);
    assert_eq!(need(40.0), 2.5);
    // A floor above the margin never raises it.
    let strict = consensus::Consensus {
        min_margin: 2.0,
        ..m.clone()
    };
    assert_eq!(consensus::needed_margin(&strict, 30.0), 2.0);
}
