//! kd-tree benchmarks on a real TLS plot: build, and a radius count (r = 0.2 m) around every
//! point. Reads ../shared/data/treels/pine_plot.laz (skipped when absent).
//! Run: `cargo bench -p cambium --bench kdtree`.

use cambium::index::KdTree;
use std::path::Path;
use std::sync::OnceLock;

fn points() -> &'static [[f64; 3]] {
    static PTS: OnceLock<Vec<[f64; 3]>> = OnceLock::new();
    PTS.get_or_init(|| {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/treels/pine_plot.laz");
        match cambium::io::read_path(&p) {
            Ok(c) => c.points().collect(),
            Err(e) => {
                eprintln!("SKIP: {e}");
                Vec::new()
            }
        }
    })
}

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 20)]
fn build(b: divan::Bencher) {
    let pts = points();
    b.bench(|| KdTree::build(divan::black_box(pts)));
}

#[divan::bench(sample_count = 20)]
fn radius_count_every_point_r02(b: divan::Bencher) {
    let pts = points();
    let tree = KdTree::build(pts);
    b.bench(|| tree.count_within_each(divan::black_box(0.2), pts.len()));
}

#[divan::bench(sample_count = 20)]
fn build_and_count_r02(b: divan::Bencher) {
    let pts = points();
    b.bench(|| cambium::index::radius_counts(divan::black_box(pts), 0.2));
}

#[divan::bench(sample_count = 10)]
fn knn16_every_point(b: divan::Bencher) {
    use rayon::prelude::*;
    let pts = points();
    let tree = KdTree::build(pts);
    b.bench(|| pts.par_iter().map(|p| tree.knn(p, 16).len()).sum::<usize>());
}
