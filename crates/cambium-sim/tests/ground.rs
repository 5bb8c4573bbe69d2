//! Ground filters against the simulator's ground class on a steep ALS plot: there the cloth of
//! CSF bridges the slope and misses ground, which is what SMRF (`Ground::Smrf`) is for.

use cambium::terrain::{ground_mask, Csf, Ground, Smrf};
use cambium::PointCloud;
use cambium_sim::forest::{self, ForestParams};
use cambium_sim::sensor::als::{self, AlsParams};
use cambium_sim::terrain::TerrainParams;

/// Share of points whose ground label matches the truth, and of true ground points missed.
fn agreement(slope: f64, how: &Ground) -> (f64, f64) {
    let fp = ForestParams {
        plot_size_m: 50.0,
        terrain: TerrainParams {
            slope,
            ..Default::default()
        },
        ..ForestParams::default()
    };
    let g = forest::generate(&fp, 3);
    let h = g.plot_half + fp.buffer_m;
    let r = als::scan(&g.scene, &AlsParams::default(), [-h, -h], [h, h], 3);
    let cloud = PointCloud::from_xyz(&r.p);
    let got = ground_mask(&cloud, how).unwrap();
    let truth: Vec<bool> = r.class.iter().map(|&c| c == 2).collect();
    let n = got.len() as f64;
    let agree = got.iter().zip(&truth).filter(|(a, b)| a == b).count() as f64 / n;
    let ground = truth.iter().filter(|&&t| t).count() as f64;
    let missed = got.iter().zip(&truth).filter(|(a, b)| **b && !**a).count() as f64 / ground;
    (agree, missed)
}

#[test]
fn smrf_keeps_the_ground_of_a_steep_slope() {
    let csf = agreement(0.5, &Ground::Csf(Csf::default()));
    let smrf = agreement(0.5, &Ground::Smrf(Smrf::default()));
    let steep = agreement(
        0.5,
        &Ground::Smrf(Smrf {
            slope: 0.6,
            ..Smrf::default()
        }),
    );
    eprintln!(
        "slope 0.5: agreement / ground missed: CSF {csf:.4?}, SMRF {smrf:.4?}, SMRF slope 0.6 {steep:.4?}"
    );
    assert!(smrf.0 > csf.0 && smrf.1 < csf.1, "CSF {csf:?} SMRF {smrf:?}");
    assert!(steep.0 > 0.99 && steep.1 < 0.01, "{steep:?}");
    // On gentle terrain SMRF is as good as the cloth.
    let gentle = agreement(0.1, &Ground::Smrf(Smrf::default()));
    assert!(gentle.0 > 0.985, "{gentle:?}");
}
