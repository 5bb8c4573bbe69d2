//! Fits circles to the x, y of a point file with every strategy:
//! `fit_file FILE [ZMIN ZMAX]` (optionally only points with ZMIN ≤ z ≤ ZMAX).

use cambium::fit::{fit_circle, CircleFit, Ransac};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let c = cambium::io::read_path(a[1].as_ref()).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    let (z0, z1) = if a.len() == 4 {
        (a[2].parse().unwrap(), a[3].parse().unwrap())
    } else {
        (f64::MIN, f64::MAX)
    };
    let pts: Vec<[f64; 2]> = (0..c.len())
        .filter(|&i| c.z[i] >= z0 && c.z[i] <= z1)
        .map(|i| [c.x[i], c.y[i]])
        .collect();
    println!("{} points", pts.len());
    for (name, how) in [
        ("kasa", CircleFit::Kasa),
        ("pratt", CircleFit::Pratt),
        ("taubin", CircleFit::Taubin),
        ("geometric", CircleFit::Geometric),
        ("ransac", CircleFit::Ransac(Ransac::default())),
        ("default", CircleFit::default()),
    ] {
        match fit_circle(&pts, &how) {
            Ok(f) => println!(
                "{name:10} diameter {:.4} m  rmse {:.4}  n {}  arc {:.2}",
                2.0 * f.r,
                f.rmse,
                f.n,
                f.arc_coverage
            ),
            Err(e) => println!("{name:10} {e}"),
        }
    }
}
