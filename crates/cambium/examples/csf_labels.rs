//! Times cambium's CSF (after reading) and writes one label byte a point (1 = ground), for
//! `bench/compare_csf.sh`.
//! `csf_labels IN OUT.bin CLOTH_RES RIGIDNESS TIME_STEP THRESHOLD ITERATIONS SLOPE_SMOOTH(0|1)`

use cambium::terrain::csf::{csf_ground, Csf};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 9 {
        eprintln!(
            "usage: csf_labels IN OUT.bin CLOTH_RES RIGIDNESS TIME_STEP THRESHOLD ITERATIONS SLOPE_SMOOTH"
        );
        std::process::exit(2);
    }
    let cloud = cambium::io::read_path(a[1].as_ref()).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    let p = Csf {
        cloth_resolution: a[3].parse().unwrap(),
        rigidness: a[4].parse().unwrap(),
        time_step: a[5].parse().unwrap(),
        class_threshold: a[6].parse().unwrap(),
        iterations: a[7].parse().unwrap(),
        slope_smooth: a[8] == "1",
        // The reference code's rule, whatever the density.
        collision: cambium::terrain::Collision::Nearest,
    };
    let mut best = f64::INFINITY;
    let mut g = Vec::new();
    for _ in 0..3 {
        let t = std::time::Instant::now();
        g = csf_ground(&cloud, &p).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
    }
    let bytes: Vec<u8> = g.iter().map(|&v| v as u8).collect();
    std::fs::write(&a[2], bytes).unwrap();
    println!("points={}", cloud.len());
    println!("ground={}", g.iter().filter(|&&v| v).count());
    println!("seconds={best:.4}");
}
