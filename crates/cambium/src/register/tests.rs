//! ICP on a TLS-like scene (ground, trunks, a wall) at UTM coordinates, against a known
//! transform.

use super::*;
use crate::linalg::rotation_from_axis_angle;

fn scene(seed: u64) -> Vec<[f64; 3]> {
    let mut s = crate::rng::Stream::new(seed);
    let (e, n) = (500_000.0, 5_000_000.0);
    let mut pts = Vec::new();
    for _ in 0..40_000 {
        let (x, y) = (s.uniform() * 30.0, s.uniform() * 30.0);
        let z = 0.03 * x - 0.02 * y + 0.3 * (x / 7.0).sin() + 0.005 * (s.uniform() - 0.5);
        pts.push([e + x, n + y, 100.0 + z]);
    }
    // The geometry is fixed; only the sampling depends on the seed.
    let mut geo = crate::rng::Stream::new(99);
    for k in 0..12 {
        let (cx, cy) = (
            3.0 + (k % 4) as f64 * 7.0 + geo.uniform(),
            4.0 + (k / 4) as f64 * 9.0 + geo.uniform(),
        );
        let r = 0.1 + 0.2 * geo.uniform();
        for _ in 0..3000 {
            let a = s.uniform() * std::f64::consts::TAU;
            let z = s.uniform() * 6.0;
            pts.push([e + cx + r * a.cos(), n + cy + r * a.sin(), 100.0 + z]);
        }
    }
    for _ in 0..8000 {
        let (y, z) = (s.uniform() * 30.0, s.uniform() * 3.0);
        pts.push([e + 31.0, n + y, 100.0 + z]);
    }
    pts
}

fn rigid(pts: &[[f64; 3]], w: [f64; 3], t: [f64; 3], scale: f64) -> (Vec<[f64; 3]>, [[f64; 4]; 4]) {
    // Rotate about the scene's middle, as a scanner's pose error would.
    let c = [500_015.0, 5_000_015.0, 101.0];
    let r = rotation_from_axis_angle(w);
    let out = pts
        .iter()
        .map(|p| {
            let q = mat_vec(&r, &[p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
            [
                scale * q[0] + c[0] + t[0],
                scale * q[1] + c[1] + t[1],
                scale * q[2] + c[2] + t[2],
            ]
        })
        .collect();
    let mut m = [[0.0; 4]; 4];
    let rc = mat_vec(&r, &c);
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = scale * r[i][j];
        }
        m[i][3] = c[i] + t[i] - scale * rc[i];
    }
    m[3][3] = 1.0;
    (out, m)
}

/// Inverse of a rigid 4×4 (rotation part orthonormal).
fn invert(m: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut o = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            o[i][j] = m[j][i];
        }
    }
    for i in 0..3 {
        o[i][3] = -(0..3).map(|k| o[i][k] * m[k][3]).sum::<f64>();
    }
    o[3][3] = 1.0;
    o
}

fn errors(found: &[[f64; 4]; 4], want: &[[f64; 4]; 4], probe: &[[f64; 3]]) -> (f64, f64) {
    let pos = probe
        .iter()
        .map(|p| {
            let (a, b) = (transform_point(found, p), transform_point(want, p));
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    // Angle of R_found · R_wantᵀ.
    let mut tr = 0.0;
    for i in 0..3 {
        for k in 0..3 {
            tr += found[i][k] * want[i][k];
        }
    }
    let ang = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    (pos, ang)
}

#[test]
fn icp_recovers_a_known_transform_both_metrics() {
    let reference = scene(1);
    // The moving cloud: another sampling of the same scene, moved.
    let (moving, m) = rigid(&scene(2), [0.01, -0.008, 0.05], [0.4, -0.3, 0.15], 1.0);
    let want = invert(&m);
    let probe = [
        reference[0],
        reference[20_000],
        reference[45_000],
        reference[70_000],
    ];
    let mut iters = Vec::new();
    for metric in [IcpMetric::PointToPoint, IcpMetric::PointToPlane] {
        let r = register(
            &reference,
            &moving,
            &Icp {
                metric,
                max_distance_m: 1.5,
                ..Icp::default()
            },
        )
        .unwrap();
        let (pos, ang) = errors(&r.transform, &want, &probe);
        eprintln!(
            "{metric:?}: {} iterations, rmse {:.4} m, overlap {:.3}; error {:.2} mm, {:.4}°",
            r.iterations,
            r.rmse_m,
            r.overlap,
            pos * 1e3,
            ang
        );
        assert!(pos < 0.005 && ang < 0.05, "{metric:?}: {pos} m, {ang}°");
        assert!(r.overlap > 0.9);
        iters.push(r.iterations);
    }
    assert!(
        iters[1] < iters[0],
        "point-to-plane {} vs point-to-point {}",
        iters[1],
        iters[0]
    );
}

#[test]
fn icp_with_scale_and_bad_inputs() {
    let reference = scene(3);
    let (moving, m) = rigid(&scene(4), [0.0, 0.0, 0.02], [0.1, 0.1, 0.0], 1.0 / 1.01);
    let r = register(
        &reference,
        &moving,
        &Icp {
            scale: true,
            ..Icp::default()
        },
    )
    .unwrap();
    assert!((r.scale - 1.01).abs() < 1e-3, "{}", r.scale);
    let back = transform_point(&r.transform, &transform_point(&m, &reference[5]));
    let d = ((back[0] - reference[5][0]).powi(2) + (back[1] - reference[5][1]).powi(2)).sqrt();
    assert!(d < 0.01, "{d}");
    assert!(matches!(
        register(&reference[..2], &moving, &Icp::default()),
        Err(RegisterError::TooFewPoints("reference", 2))
    ));
    // A NaN tolerance would never be met nor fail: refused with the other parameters.
    assert!(matches!(
        register(
            &reference,
            &moving,
            &Icp {
                tolerance: f64::NAN,
                ..Icp::default()
            }
        ),
        Err(RegisterError::Parameter(_))
    ));
    let far: Vec<[f64; 3]> = moving.iter().map(|p| [p[0] + 1000.0, p[1], p[2]]).collect();
    assert!(matches!(
        register(&reference, &far, &Icp::default()),
        Err(RegisterError::NoOverlap(_))
    ));
    // Far apart but the centroid start brings them together.
    let r = register(
        &reference,
        &far,
        &Icp {
            centroid_init: true,
            max_distance_m: 3.0,
            ..Icp::default()
        },
    )
    .unwrap();
    assert!(r.rmse_m < 0.12, "{}", r.rmse_m);
    assert!(r.overlap > 0.9, "{}", r.overlap);
}

#[test]
fn coarse_alignment_then_icp_recovers_a_large_heading_and_shift() {
    let reference = scene(5);
    // A partial view (two thirds of the scene), turned by 123° and moved 40 m away.
    let part: Vec<[f64; 3]> = scene(6).into_iter().filter(|p| p[0] < 500_022.0).collect();
    let (moving, m) = rigid(&part, [0.0, 0.0, 123f64.to_radians()], [40.0, -25.0, 3.0], 1.0);
    let want = invert(&m);
    let probe = [reference[0], reference[20_000], reference[45_000]];
    // Plain ICP cannot get there.
    let plain = register(
        &reference,
        &moving,
        &Icp {
            max_distance_m: 1.5,
            ..Icp::default()
        },
    );
    assert!(plain.map_or(true, |r| errors(&r.transform, &want, &probe).0 > 1.0));
    let c = coarse_align(&reference, &moving, &Coarse::default()).unwrap();
    let (pos, ang) = errors(&c.transform, &want, &probe);
    eprintln!(
        "coarse: yaw {:.2}°, {} pairs (runner-up {}), {}/{} keypoints; error {pos:.3} m, {ang:.3}°",
        c.yaw_deg, c.pairs, c.runner_up_pairs, c.keypoints_reference, c.keypoints_moving
    );
    assert!(pos < 1.0 && ang < 1.5, "{pos} m {ang}°");
    assert!(c.runner_up_pairs < c.pairs);
    let r = register(
        &reference,
        &moving,
        &Icp {
            metric: IcpMetric::PointToPlane,
            max_distance_m: 1.0,
            initial: Some(c.transform),
            ..Icp::default()
        },
    )
    .unwrap();
    let (pos, ang) = errors(&r.transform, &want, &probe);
    eprintln!(
        "then ICP: {} iterations; error {:.2} mm, {:.4}°",
        r.iterations,
        pos * 1e3,
        ang
    );
    assert!(pos < 0.005 && ang < 0.05, "{pos} m {ang}°");
}

#[test]
fn coarse_alignment_refuses_featureless_or_disjoint_clouds() {
    // Flat ground only: no keypoints.
    let flat: Vec<[f64; 3]> = (0..10_000)
        .map(|i| [(i % 100) as f64 * 0.2, (i / 100) as f64 * 0.2, 0.0])
        .collect();
    assert!(matches!(
        coarse_align(&flat, &flat, &Coarse::default()),
        Err(CoarseError::FewKeypoints("reference", 0, _))
    ));
    assert!(matches!(
        coarse_align(&[], &flat, &Coarse::default()),
        Err(CoarseError::FewKeypoints("reference", 0, _))
    ));
    assert!(matches!(
        coarse_align(
            &flat,
            &flat,
            &Coarse {
                keypoints: Keypoints::Tops {
                    cell_m: 0.0,
                    window_m: 1.0,
                    min_height_m: 1.0
                },
                ..Coarse::default()
            }
        ),
        Err(CoarseError::Parameter(_))
    ));
}
