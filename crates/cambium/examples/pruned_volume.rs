//! Removed wood volume between two simulated orchard clouds, against the pruned branches' true
//! volume, with the removed points' widths against their true diameters by diameter class.
//! usage: pruned_volume BEFORE.laz AFTER.laz BRANCHES.csv [GAP_M]
//! (the three files of `cambium simulate --scene orchard -o PREFIX`)
use cambium::branches::{removed_wood, WoodVolume};
use cambium::io::{read, NoProgress, ReadOptions};
use std::path::Path;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let load = |p: &str| -> (Vec<[f64; 3]>, Vec<f64>) {
        let c = read(Path::new(p), &ReadOptions::default(), &NoProgress).unwrap();
        let cls = c.classification.clone().unwrap_or_default();
        let d = c.extra("true_diameter_m").map(|e| e.values.clone());
        // Branch classes of the simulator (20 thick, 21 thin); everything when unclassified.
        let keep: Vec<usize> = (0..c.len())
            .filter(|&i| cls.is_empty() || cls[i] == 20 || cls[i] == 21)
            .collect();
        (
            keep.iter().map(|&i| c.point(i)).collect(),
            keep.iter()
                .map(|&i| d.as_ref().map_or(f64::NAN, |d| d[i]))
                .collect(),
        )
    };
    let ((before, true_d), (after, _)) = (load(&a[1]), load(&a[2]));
    let text = std::fs::read_to_string(&a[3]).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (cv, cp) = (col("volume_m3"), col("pruned"));
    let truth: f64 = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[cp] == "true")
        .map(|f| f[cv].parse::<f64>().unwrap())
        .sum();
    let mut p = WoodVolume::default();
    if let Some(g) = a.get(4) {
        p.gap_m = g.parse().unwrap();
    }
    let t = std::time::Instant::now();
    let w = removed_wood(&before, &after, &p);
    // The estimated diameters of the removed points against the true ones, by true diameter.
    let q: Vec<[f64; 3]> = w.points.iter().map(|&(i, _)| before[i as usize]).collect();
    let est = cambium::branches::local_width(&q, p.width_radius_m);
    let edges = [0.0, 0.006, 0.01, 0.015, 0.02, 0.03, 0.045, 1.0];
    for k in 0..edges.len() - 1 {
        let mut r: Vec<f64> = w
            .points
            .iter()
            .zip(&est)
            .map(|(&(i, _), e)| (true_d[i as usize], *e))
            .filter(|(t, e)| *t >= edges[k] && *t < edges[k + 1] && e.is_finite())
            .map(|(t, e)| e / t)
            .collect();
        if r.len() < 20 {
            continue;
        }
        r.sort_by(f64::total_cmp);
        let mean = r.iter().sum::<f64>() / r.len() as f64;
        let ms = r.iter().map(|x| x * x).sum::<f64>() / r.len() as f64;
        println!(
            "true d {:.3}-{:.3} m: n {:6}, estimated/true median {:.2}, mean {:.2}, mean of squares {:.2}",
            edges[k],
            edges[k + 1],
            r.len(),
            r[r.len() / 2],
            mean,
            ms
        );
    }
    println!(
        "removed {} points ({} filled, {} unmeasured), length {:.1} m, volume {:.5} m³; true {:.5} m³: {:+.1} %; {:.2} s",
        w.removed_points,
        w.filled_points,
        w.unmeasured_points,
        w.length_m,
        w.volume_m3,
        truth,
        100.0 * (w.volume_m3 / truth - 1.0),
        t.elapsed().as_secs_f64()
    );
}
