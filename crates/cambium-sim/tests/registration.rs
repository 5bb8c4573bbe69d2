//! Coarse alignment + ICP of two TLS scans of one simulated plot from different positions (the
//! multi-scan registration problem: different occlusion, different sampling), one of them in
//! a frame turned and moved far away.

use cambium::register::{coarse_align, register, transform_point, Coarse, Icp, IcpMetric};
use cambium_sim::forest::{self, ForestParams};
use cambium_sim::sensor::tls::{self, TlsParams};

#[test]
fn two_tls_scans_far_apart_are_registered() {
    let g = forest::generate(
        &ForestParams {
            plot_size_m: 30.0,
            buffer_m: 5.0,
            density_per_ha: 500.0,
            ..ForestParams::default()
        },
        21,
    );
    let scan = |pos: [f64; 2], seed: u64| -> Vec<[f64; 3]> {
        let c = tls::scan(
            &g.scene,
            &TlsParams {
                positions: vec![pos],
                step_deg: 0.2,
                ..TlsParams::default()
            },
            seed,
        )
        .into_cloud([500_000.0, 5_000_000.0, 300.0]);
        (0..c.len()).map(|i| c.point(i)).collect()
    };
    let reference = scan([0.0, 0.0], 1);
    let second = scan([7.0, 4.0], 2);
    // The second scanner's own frame: turned by 77°, 140 m away, 6 m higher.
    let (yaw, t) = (77f64.to_radians(), [140.0, -60.0, 6.0]);
    let (s, c) = yaw.sin_cos();
    let moving: Vec<[f64; 3]> = second
        .iter()
        .map(|p| {
            [
                c * p[0] - s * p[1] + t[0],
                s * p[0] + c * p[1] + t[1],
                p[2] + t[2],
            ]
        })
        .collect();
    let t0 = std::time::Instant::now();
    let coarse = coarse_align(&reference, &moving, &Coarse::default()).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    // ICP from the coarse start, and from the true transform: the sampling of two scans from
    // different places biases ICP's own optimum by centimetres; from the coarse start it must
    // reach the same one.
    let icp = |initial: [[f64; 4]; 4]| {
        register(
            &reference,
            &moving,
            &Icp {
                metric: IcpMetric::PointToPlane,
                max_distance_m: 0.1,
                initial: Some(initial),
                ..Icp::default()
            },
        )
        .unwrap()
    };
    let r = icp(coarse.transform);
    let (si, ci) = (-yaw).sin_cos();
    let truth = [
        [ci, -si, 0.0, -(ci * t[0] - si * t[1])],
        [si, ci, 0.0, -(si * t[0] + ci * t[1])],
        [0.0, 0.0, 1.0, -t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let from_truth = icp(truth);
    // Every moving point should land back on its place in the first scan's frame.
    let worst = |m: &[[f64; 4]; 4]| {
        moving
            .iter()
            .zip(&second)
            .step_by(997)
            .map(|(q, p)| {
                let a = transform_point(m, q);
                ((a[0] - p[0]).powi(2) + (a[1] - p[1]).powi(2) + (a[2] - p[2]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max)
    };
    let (ec, ei, et) = (
        worst(&coarse.transform),
        worst(&r.transform),
        worst(&from_truth.transform),
    );
    let apart = moving
        .iter()
        .step_by(997)
        .map(|q| {
            let (a, b) = (
                transform_point(&r.transform, q),
                transform_point(&from_truth.transform, q),
            );
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    eprintln!(
        "{} + {} points; coarse: yaw {:.2}° (true {:.2}°), {} pairs (runner-up {}), worst error {ec:.3} m, {secs:.2} s; \
         ICP from it: {} iterations, rmse {:.4} m, worst error {:.1} mm; from the truth {:.1} mm; the two {:.2} mm apart",
        reference.len(),
        moving.len(),
        coarse.yaw_deg,
        360.0 - 77.0,
        coarse.pairs,
        coarse.runner_up_pairs,
        r.iterations,
        r.rmse_m,
        ei * 1e3,
        et * 1e3,
        apart * 1e3
    );
    assert!(ec < 0.3, "coarse error {ec} m");
    assert!(coarse.pairs >= 2 * coarse.runner_up_pairs.max(2), "{coarse:?}");
    assert!(
        ei < 0.05 && apart < 0.002,
        "ICP error {ei} m, {apart} m from the truth's optimum"
    );
}
