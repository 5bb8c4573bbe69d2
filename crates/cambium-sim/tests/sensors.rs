//! The simulated sensors against analytic geometry.

use cambium::fit::{fit_circle, CircleFit};
use cambium_sim::forest::{self, ForestParams};
use cambium_sim::geom::Frustum;
use cambium_sim::path::PoseError;
use cambium_sim::rng::scene_rng;
use cambium_sim::scene::{Class, Scene, Solid, SolidShape};
use cambium_sim::sensor::{als, scan2d, tls};
use cambium_sim::terrain::Terrain;
use cambium_sim::trees::{self, Kind, TreeSpec};

fn cylinder(x: f64, y: f64, r: f64, id: u32) -> Solid {
    Solid {
        shape: SolidShape::Frustum(Frustum::new([x, y, -1.0], [x, y, 15.0], r, r, 1.0, 0.0)),
        class: Class::Stem,
        object: id,
        part: 0,
        reflectance: 0.5,
        motion: None,
    }
}

fn tls_noiseless(step: f64) -> tls::TlsParams {
    tls::TlsParams {
        positions: vec![[0.0, 0.0]],
        step_deg: step,
        range_noise_m: 0.0,
        bark_roughness_m: 0.0,
        zenith_min_deg: 60.0,
        zenith_max_deg: 120.0,
        ..tls::TlsParams::default()
    }
}

fn slice(r: &cambium_sim::sensor::Returns, id: u32, z0: f64, z1: f64) -> Vec<[f64; 2]> {
    (0..r.len())
        .filter(|&i| r.object[i] == id && r.p[i][2] >= z0 && r.p[i][2] <= z1)
        .map(|i| [r.p[i][0], r.p[i][1]])
        .collect()
}

#[test]
fn tls_cylinder_radius_recovered_below_a_millimetre() {
    let scene = Scene::new(
        Terrain::flat(0.0, [-20.0, -20.0], [20.0, 20.0]),
        vec![cylinder(6.0, 1.0, 0.15, 1)],
        vec![],
    );
    let r = tls::scan(&scene, &tls_noiseless(0.05), 1);
    let pts = slice(&r, 1, 1.2, 1.4);
    assert!(pts.len() > 50, "{} points", pts.len());
    let c = fit_circle(&pts, &CircleFit::Geometric).unwrap();
    assert!((c.r - 0.15).abs() < 1e-3, "radius {}", c.r);
    assert!((c.x - 6.0).abs() < 1e-3 && (c.y - 1.0).abs() < 1e-3);
}

#[test]
fn tls_built_stem_gives_its_true_dbh() {
    let terrain = Terrain::flat(0.0, [-20.0, -20.0], [20.0, 20.0]);
    let spec = TreeSpec {
        id: 7,
        x: 5.0,
        y: -2.0,
        kind: Kind::Conifer,
        dbh: 0.32,
        height: 18.0,
        lean_deg: 0.0,
        lean_azimuth_deg: 0.0,
        ellipticity: 1.0,
        flare: 0.3,
        crown_radius: 2.0,
        crown_base: 9.0,
        crown_k: 1.0,
        branches: 0,
        low_branches: 0,
    };
    let (solids, volumes, truth) = trees::build(&spec, &terrain, &mut scene_rng(1, 0));
    let scene = Scene::new(terrain, solids, volumes);
    let r = tls::scan(&scene, &tls_noiseless(0.04), 1);
    let pts = slice(&r, 7, 1.28, 1.32);
    let c = fit_circle(&pts, &CircleFit::Geometric).unwrap();
    assert!(
        (2.0 * c.r - truth.dbh_m).abs() < 1e-3,
        "{} vs {}",
        2.0 * c.r,
        truth.dbh_m
    );
}

#[test]
fn a_hidden_stem_gets_no_points() {
    // Stem 2 stands right behind stem 1 as seen from the scanner, and is thinner.
    let scene = Scene::new(
        Terrain::flat(0.0, [-30.0, -30.0], [30.0, 30.0]),
        vec![
            cylinder(4.0, 0.0, 0.25, 1),
            cylinder(12.0, 0.0, 0.2, 2),
            cylinder(0.0, 8.0, 0.2, 3),
        ],
        vec![],
    );
    let r = tls::scan(&scene, &tls_noiseless(0.1), 1);
    let count = |id: u32| r.object.iter().filter(|&&o| o == id).count();
    assert!(count(1) > 100);
    assert!(count(3) > 100, "an unhidden stem is seen");
    assert_eq!(count(2), 0, "the hidden stem must get no points");
}

#[test]
fn als_ground_share_of_first_returns_falls_with_canopy_cover() {
    let mut shares = Vec::new();
    for density in [50.0, 300.0, 900.0] {
        let p = ForestParams {
            plot_size_m: 40.0,
            density_per_ha: density,
            min_spacing_m: 1.5,
            shrubs_per_ha: 0.0,
            ..ForestParams::default()
        };
        let g = forest::generate(&p, 3);
        let a = als::AlsParams {
            pulse_density_per_m2: 4.0,
            ..als::AlsParams::default()
        };
        let r = als::scan(&g.scene, &a, [-20.0, -20.0], [20.0, 20.0], 5);
        let first: Vec<usize> = (0..r.len()).filter(|&i| r.return_number[i] == 1).collect();
        let ground = first
            .iter()
            .filter(|&&i| r.class[i] == Class::Ground.las_code())
            .count();
        shares.push(ground as f64 / first.len() as f64);
        // Multiple returns through foliage.
        assert!(r.number_of_returns.iter().any(|&n| n > 1) || density < 100.0);
    }
    assert!(shares[0] > shares[1] && shares[1] > shares[2], "{shares:?}");
}

#[test]
fn no_return_lies_under_the_ground() {
    // A pulse's next return is searched beyond the dead zone (0.8 m for ULS) of the last; when
    // that was a shrub or a log closer than that to the ground, the ground's echo is lost in it,
    // not placed under the terrain (it was, up to 1.3 m down, and sank CSF's cloth there).
    let p = ForestParams {
        plot_size_m: 20.0,
        ..ForestParams::default()
    };
    let g = forest::generate(&p, 11);
    let a = als::AlsParams {
        pulse_density_per_m2: 300.0,
        ..als::AlsParams::uls()
    };
    let r = als::scan(&g.scene, &a, [-10.0, -10.0], [10.0, 10.0], 5);
    let later = (0..r.len()).filter(|&i| r.return_number[i] > 1).count();
    assert!(later > 1000, "{later} later returns");
    let deepest = (0..r.len())
        .map(|i| r.p[i][2] - g.scene.terrain.height(r.p[i][0], r.p[i][1]))
        .fold(f64::INFINITY, f64::min);
    // Range noise 2 cm: five of those.
    assert!(deepest > -0.1, "a return {deepest:.2} m under the ground");
}

#[test]
fn scan2d_ranges_equal_analytic_ray_circle_distances() {
    let (cx, cy, rad) = (5.0, 2.0, 0.3);
    let scene = Scene::new(
        Terrain::flat(0.0, [-40.0, -40.0], [40.0, 40.0]),
        vec![cylinder(cx, cy, rad, 1), cylinder(-3.0, -6.0, 0.5, 2)],
        vec![],
    );
    let p = scan2d::Scan2dParams {
        waypoints: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
        range_noise_m: 0.0,
        duration_s: 0.5,
        ..scan2d::Scan2dParams::default()
    };
    let err = PoseError::new(&mut scene_rng(1, 1), 0.0, 0.0, 10.0);
    let f = scan2d::fly(&scene, &p, &err, 1);
    assert_eq!(f.scans.len(), 20);
    assert_eq!(f.scans[0].ranges.len(), 962);
    let mut checked = 0;
    for (s, pose) in f.scans.iter().zip(&f.poses_true) {
        for (b, &range) in s.ranges.iter().enumerate() {
            let a = pose.yaw + f.angle_min + b as f64 * f.angle_increment;
            let (dx, dy) = (a.cos(), a.sin());
            let mut best = f64::INFINITY;
            for (x, y, r) in [(cx, cy, rad), (-3.0, -6.0, 0.5)] {
                let (ox, oy) = (pose.x - x, pose.y - y);
                let bq = ox * dx + oy * dy;
                let disc = bq * bq - (ox * ox + oy * oy - r * r);
                if disc >= 0.0 {
                    let t = -bq - disc.sqrt();
                    if t > 0.0 {
                        best = best.min(t);
                    }
                }
            }
            if best > 30.0 {
                assert!(range.is_infinite(), "beam {b}: {range} where nothing is in range");
            } else {
                assert!((range as f64 - best).abs() < 1e-4, "beam {b}: {range} vs {best}");
                checked += 1;
            }
        }
    }
    assert!(checked > 100);
}

#[test]
fn beam_divergence_and_bark_roughness_spread_the_returns() {
    let scene = Scene::new(
        Terrain::flat(0.0, [-20.0, -20.0], [20.0, 20.0]),
        vec![cylinder(6.0, 0.0, 0.15, 1)],
        vec![],
    );
    let mut p = tls_noiseless(0.1);
    let sharp = tls::scan(&scene, &p, 1);
    p.beam_divergence_mrad = 3.0;
    p.bark_roughness_m = 0.004;
    let soft = tls::scan(&scene, &p, 1);
    let rmse = |r: &cambium_sim::sensor::Returns| {
        let pts = slice(r, 1, 1.0, 1.6);
        fit_circle(&pts, &CircleFit::Geometric).unwrap()
    };
    let (a, b) = (rmse(&sharp), rmse(&soft));
    assert!(a.rmse < 1e-4, "{}", a.rmse);
    assert!(b.rmse > 1e-3 && b.rmse < 5e-3, "{}", b.rmse);
    // Roughness has mean zero: the radius stays within a millimetre or two.
    assert!((b.r - 0.15).abs() < 2e-3, "{}", b.r);
}
