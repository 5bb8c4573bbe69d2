//! Times a kd-tree build plus a radius count around every point, the work that
//! `bench/compare_kdtree.sh` also gives scipy's cKDTree.
//!
//! `cargo run --release -p cambium --example radius_counts -- FILE [RADIUS] [REPEATS]`
//! prints `points`, `radius`, `seconds` (best of REPEATS) and `sum_counts` as `key=value` lines.

use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: radius_counts FILE [RADIUS=0.2] [REPEATS=5]");
        std::process::exit(2);
    };
    let r: f64 = args.get(2).map_or(0.2, |s| s.parse().expect("radius"));
    let repeats: usize = args.get(3).map_or(5, |s| s.parse().expect("repeats"));
    let cloud = match cambium::io::read_path(std::path::Path::new(path)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let pts: Vec<[f64; 3]> = cloud.points().collect();
    let mut best = f64::INFINITY;
    let mut sum = 0u64;
    for _ in 0..repeats {
        let t = Instant::now();
        let counts = cambium::index::radius_counts(&pts, r);
        best = best.min(t.elapsed().as_secs_f64());
        sum = counts.iter().map(|&c| c as u64).sum();
    }
    println!("points={}", pts.len());
    println!("radius={r}");
    println!("threads={}", rayon::current_num_threads());
    println!("seconds={best:.6}");
    println!("sum_counts={sum}");
}
