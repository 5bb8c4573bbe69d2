//! Mobile laser scanning: a 16-beam spinning sensor (VLP-16-like: ±15°, 10 Hz) carried along a
//! path. Rays leave from the true pose; points are placed with the estimated (SLAM) pose, so the
//! cloud carries the drift a SLAM system leaves in it.

use super::{intensity, Returns};
use crate::geom::at;
use crate::path::{Path, Pose, PoseError};
use crate::scene::Scene;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct MlsParams {
    /// Path waypoints (x, y), walked as a closed loop.
    pub waypoints: Vec<[f64; 2]>,
    pub speed_mps: f64,
    /// Sensor height above the ground (m).
    pub height_m: f64,
    /// Pitch of the spin axis towards the front (degrees): backpacks tilt to see the canopy.
    pub tilt_deg: f64,
    /// Turns of the tilted sensor about the vertical per second (a rotating head, as the
    /// handheld and backpack scanners of forest inventories have: GeoSLAM ZEB Horizon, Emesent
    /// Hovermap); 0 keeps it fixed towards the front.
    pub head_rotation_hz: f64,
    pub beams: usize,
    pub vfov_deg: f64,
    pub rotation_hz: f64,
    pub azimuth_step_deg: f64,
    pub range_noise_m: f64,
    /// Bark roughness: extra range error uniform in ± this on wood (m).
    pub bark_roughness_m: f64,
    /// Full beam divergence (mrad); 0 casts one ray along the beam's axis.
    pub beam_divergence_mrad: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// SLAM drift: bound of the horizontal position error (m) and of the heading error (deg).
    pub drift_m: f64,
    pub heading_drift_deg: f64,
    pub drift_period_s: f64,
}

impl Default for MlsParams {
    fn default() -> Self {
        MlsParams {
            waypoints: Vec::new(),
            speed_mps: 1.0,
            height_m: 1.8,
            tilt_deg: 25.0,
            head_rotation_hz: 0.0,
            beams: 16,
            vfov_deg: 30.0,
            rotation_hz: 10.0,
            azimuth_step_deg: 0.2,
            range_noise_m: 0.015,
            min_range_m: 0.5,
            max_range_m: 100.0,
            bark_roughness_m: 0.002,
            beam_divergence_mrad: 0.0,
            drift_m: 0.03,
            heading_drift_deg: 0.1,
            drift_period_s: 40.0,
        }
    }
}

/// A loop through a square plot of half-size `h`: around it at 0.6 h and across the middle.
pub fn default_waypoints(h: f64) -> Vec<[f64; 2]> {
    let r = 0.6 * h;
    vec![
        [-r, -r],
        [r, -r],
        [r, 0.0],
        [-r * 0.2, 0.1 * r],
        [-r, 0.0],
        [-r, r],
        [r, r],
        [r * 0.2, 0.5 * r],
        [-r, -r * 0.5],
    ]
}

/// The scan, and the true and estimated trajectories (10 Hz).
pub fn scan(scene: &Scene, p: &MlsParams, err: &PoseError, seed: u64) -> (Returns, Vec<Pose>, Vec<Pose>) {
    let beam = super::Beam {
        min_range: p.min_range_m,
        max_range: p.max_range_m,
        range_noise: p.range_noise_m,
        bark_roughness: p.bark_roughness_m,
        divergence: 1e-3 * p.beam_divergence_mrad,
    };
    let path = Path::new(&p.waypoints, true, p.speed_mps);
    let revs = (path.duration() * p.rotation_hz).floor() as usize;
    let n_az = (360.0 / p.azimuth_step_deg).round() as usize;
    let tilt = p.tilt_deg.to_radians();
    let (st, ct) = tilt.sin_cos();
    let head = std::f64::consts::TAU * p.head_rotation_hz;
    let pose_at = |t: f64| {
        let (x, y, yaw) = path.at(t);
        Pose {
            time: t,
            x,
            y,
            z: scene.terrain.height(x, y) + p.height_m,
            yaw,
        }
    };
    let chunks: Vec<Returns> = (0..revs)
        .into_par_iter()
        .map(|rev| {
            let mut r = Returns::default();
            for a in 0..n_az {
                let time = (rev as f64 + a as f64 / n_az as f64) / p.rotation_hz;
                let truth = pose_at(time);
                let est = err.apply(&truth);
                let (sy, cy) = (truth.yaw + head * time).sin_cos();
                let dyaw = est.yaw - truth.yaw;
                let (sd, cd) = dyaw.sin_cos();
                let az = (a as f64 * p.azimuth_step_deg).to_radians();
                let o = [truth.x, truth.y, truth.z];
                for b in 0..p.beams {
                    let el = (-0.5 * p.vfov_deg + b as f64 * p.vfov_deg / (p.beams - 1).max(1) as f64)
                        .to_radians();
                    let s = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
                    // Tilt the spin axis forward, then turn to the heading.
                    let t = [ct * s[0] - st * s[2], s[1], st * s[0] + ct * s[2]];
                    let d = [cy * t[0] - sy * t[1], sy * t[0] + cy * t[1], t[2]];
                    let id = ((rev as u64) << 28) | ((a as u64) << 8) | b as u64;
                    let Some((hit, d, range)) = super::fire(scene, o, d, time, &beam, seed, id) else {
                        continue;
                    };
                    let q = at(o, d, range);
                    // Where the SLAM estimate puts the point.
                    let (rx, ry) = (q[0] - truth.x, q[1] - truth.y);
                    let placed = [
                        est.x + cd * rx - sd * ry,
                        est.y + sd * rx + cd * ry,
                        est.z + (q[2] - truth.z),
                    ];
                    r.push(placed, &hit, intensity(&hit, d), time, 1, (1, 1), 0.0);
                }
            }
            r
        })
        .collect();
    let mut all = Returns::default();
    for c in chunks {
        all.extend(c);
    }
    let n_poses = (path.duration() * 10.0).floor() as usize;
    let truth: Vec<Pose> = (0..=n_poses).map(|i| pose_at(i as f64 / 10.0)).collect();
    let est = truth.iter().map(|t| err.apply(t)).collect();
    (all, truth, est)
}
