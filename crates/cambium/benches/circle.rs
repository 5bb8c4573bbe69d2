//! Circle-fit benchmarks on a stem slice as a single scan sees it: 600 points on the lit half
//! of a 30 cm stem (5 mm range noise), a third of them twigs and leaves scattered about it.
//! RANSAC's vote over every point for each of its draws is the inventory's hottest loop.
//! Run: `cargo bench -p cambium --bench circle`.

use cambium::fit::{fit_circle, CircleFit, Ransac};
use rand::{Rng, SeedableRng};

fn slice() -> Vec<[f64; 2]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    (0..600)
        .map(|i| {
            if i % 3 == 0 {
                [rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4)]
            } else {
                let a = rng.random_range(0.0..std::f64::consts::PI);
                let r = 0.15 + rng.random_range(-0.005..0.005);
                [r * a.cos(), r * a.sin()]
            }
        })
        .collect()
}

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 50)]
fn ransac_300_draws(b: divan::Bencher) {
    let p = slice();
    let how = CircleFit::Ransac(Ransac::default());
    b.bench(|| fit_circle(divan::black_box(&p), &how));
}

#[divan::bench(sample_count = 50)]
fn pratt(b: divan::Bencher) {
    let p = slice();
    b.bench(|| fit_circle(divan::black_box(&p), &CircleFit::Pratt));
}
