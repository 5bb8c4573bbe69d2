//! Thick vs thin branches on a simulated orchard scanned by TLS, against the simulator's true
//! branch diameters; the voxel change of pruning and the wood volume it removed.

use cambium::branches::{change, local_width, point_density, removed_wood, thick_by_density, WoodVolume};
use cambium_sim::orchard::{self, OrchardParams};
use cambium_sim::sensor::tls::{self, TlsParams};

fn f1(pred: &[bool], truth: &[bool]) -> f64 {
    let tp = pred.iter().zip(truth).filter(|(p, t)| **p && **t).count() as f64;
    let fp = pred.iter().zip(truth).filter(|(p, t)| **p && !**t).count() as f64;
    let fnn = pred.iter().zip(truth).filter(|(p, t)| !**p && **t).count() as f64;
    let (p, r) = (tp / (tp + fp).max(1.0), tp / (tp + fnn).max(1.0));
    2.0 * p * r / (p + r).max(1e-9)
}

#[test]
fn thick_branches_by_local_width_and_by_density() {
    let p = OrchardParams {
        rows: 1,
        trees_per_row: 2,
        ..OrchardParams::default()
    };
    let o = orchard::generate(&p, 3);
    let tp = TlsParams {
        positions: vec![[0.0, -2.5], [0.0, 2.5]],
        ..TlsParams::default()
    };
    let cloud = tls::scan(&o.before, &tp, 3).into_cloud([0.0; 3]);
    let cls = cloud.classification.as_ref().unwrap();
    let diam = &cloud.extra("true_diameter_m").unwrap().values;
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| cls[i] == 20 || cls[i] == 21)
        .collect();
    let pts: Vec<[f64; 3]> = keep.iter().map(|&i| cloud.point(i)).collect();
    let truth: Vec<bool> = keep.iter().map(|&i| diam[i] >= 0.03).collect();
    assert!(pts.len() > 10_000, "{}", pts.len());
    let w = local_width(&pts, 0.03);
    let by_width: Vec<bool> = w.iter().map(|v| v.is_finite() && *v >= 0.03).collect();
    let (by_density, _) = thick_by_density(&point_density(&pts, 0.2), 1.0);
    let (fw, fd) = (f1(&by_width, &truth), f1(&by_density, &truth));
    eprintln!("F1 thick (≥ 3 cm): local width {fw:.3}, the study's density rule {fd:.3}");
    assert!(fw >= 0.9 && fw > fd + 0.3, "{fw} vs {fd}");
    // Pruning removes voxels and adds (almost) none.
    let after = tls::scan(&o.after, &tp, 4).into_cloud([0.0; 3]);
    let acls = after.classification.as_ref().unwrap();
    let apts: Vec<[f64; 3]> = (0..after.len())
        .filter(|&i| acls[i] == 20 || acls[i] == 21)
        .map(|i| after.point(i))
        .collect();
    let (c, _) = change(&pts, &apts, 0.1, &[]);
    eprintln!("voxels: removed {} added {} kept {}", c.removed, c.added, c.kept);
    assert!(c.removed > 5 * c.added.max(1));
    // The wood it removed, from the removed points, against the pruned branches' volume.
    let truth: f64 = o.branches.iter().filter(|b| b.pruned).map(|b| b.volume_m3).sum();
    let w = removed_wood(&pts, &apts, &WoodVolume::default());
    let rel = w.volume_m3 / truth - 1.0;
    eprintln!(
        "removed wood {:.5} m³ vs pruned {truth:.5} m³ ({:+.1} %), {} points, {:.1} m of branch",
        w.volume_m3,
        100.0 * rel,
        w.removed_points,
        w.length_m
    );
    // Measured +24 % here (+7 to +13 % on 15-tree rows scanned from the alleys, +41 % on three
    // trees scanned from four corners): the widths of twigs near forks and crossings run high.
    assert!(rel > -0.3 && rel < 0.35, "{rel}");
}

/// The wood removed on the default orchard of `cambium simulate --scene orchard` (TLS from the
/// alleys between the rows), against the pruned branches' true volume.
#[test]
fn removed_wood_of_the_default_orchard_is_within_15_percent() {
    let p = OrchardParams::default();
    let hh = 0.5 * (p.rows as f64 - 1.0) * p.row_spacing_m;
    let positions: Vec<[f64; 2]> = (0..p.rows.saturating_sub(1).max(1))
        .map(|r| [0.0, -hh + (r as f64 + 0.5) * p.row_spacing_m])
        .collect();
    let tp = TlsParams {
        positions,
        ..TlsParams::default()
    };
    // Measured here +4.6 % (seed 2) and +6.5 % (3); with `cambium change` on the simulator's
    // files +12.8 % (seed 1), +5.3 % (2), +6.4 % (3), +12.0 % (5), +7.2 % (9).
    for seed in [2, 3] {
        let o = orchard::generate(&p, seed);
        let before = tls::scan(&o.before, &tp, seed).into_cloud([0.0; 3]);
        let after = tls::scan(&o.after, &tp, seed ^ 0xa5a5).into_cloud([0.0; 3]);
        let (b, a): (Vec<[f64; 3]>, Vec<[f64; 3]>) = (before.points().collect(), after.points().collect());
        let truth: f64 = o.branches.iter().filter(|b| b.pruned).map(|b| b.volume_m3).sum();
        let w = removed_wood(&b, &a, &WoodVolume::default());
        let rel = w.volume_m3 / truth - 1.0;
        eprintln!(
            "seed {seed}: removed wood {:.5} m³ vs pruned {truth:.5} m³ ({:+.1} %)",
            w.volume_m3,
            100.0 * rel
        );
        assert!(rel.abs() < 0.15, "seed {seed}: {rel:+.3}");
    }
}
