//! Simulation speed: the default 0.25 ha forest plot scanned by TLS from its centre (about 5 M
//! points), and a two-minute 2D-scanner flight through the default parkland.
//! Run: `cargo bench -p cambium-sim --bench simulate`.

use cambium_sim::{forest, parkland, path::PoseError, rng::scene_rng, sensor};

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 3)]
fn tls_forest_quarter_hectare(b: divan::Bencher) {
    let g = forest::generate(&forest::ForestParams::default(), 1);
    b.bench(|| sensor::tls::scan(&g.scene, &sensor::tls::TlsParams::default(), 1).len());
}

#[divan::bench(sample_count = 3)]
fn generate_forest_scene(b: divan::Bencher) {
    b.bench(|| forest::generate(&forest::ForestParams::default(), 1).trees.len());
}

#[divan::bench(sample_count = 3)]
fn scan2d_two_minute_flight(b: divan::Bencher) {
    let park = parkland::generate(&parkland::ParklandParams::default(), 1);
    let p = sensor::scan2d::Scan2dParams {
        waypoints: park.waypoints.clone(),
        duration_s: 120.0,
        ..Default::default()
    };
    let err = PoseError::new(&mut scene_rng(1, 9), 0.2, 1.0, 30.0);
    b.bench(|| sensor::scan2d::fly(&park.scene, &p, &err, 1).scans.len());
}
