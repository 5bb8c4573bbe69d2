//! Airborne and UAV laser scanning: parallel flight lines, an across-track scanner swinging over
//! the field of view, several returns a pulse through porous crowns.

use super::{intensity, Returns};
use crate::geom::{at, normalize, Ray};
use crate::rng::{normal_f64, unit_f64};
use crate::scene::Scene;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct AlsParams {
    /// Flying height above the scene's mean ground (m).
    pub altitude_m: f64,
    /// Full across-track field of view (degrees).
    pub fov_deg: f64,
    /// Pulses per square metre over the whole scene (all lines together).
    pub pulse_density_per_m2: f64,
    /// Side overlap between neighbouring lines (fraction of the swath).
    pub overlap: f64,
    pub speed_mps: f64,
    pub max_returns: u8,
    /// Minimum separation of two returns of one pulse (m).
    pub dead_zone_m: f64,
    pub range_noise_m: f64,
}

impl Default for AlsParams {
    fn default() -> Self {
        AlsParams {
            altitude_m: 120.0,
            fov_deg: 60.0,
            pulse_density_per_m2: 30.0,
            overlap: 0.3,
            speed_mps: 12.0,
            max_returns: 5,
            dead_zone_m: 1.2,
            range_noise_m: 0.02,
        }
    }
}

impl AlsParams {
    /// A UAV LiDAR (ULS) flight: low, dense.
    pub fn uls() -> AlsParams {
        AlsParams {
            altitude_m: 60.0,
            fov_deg: 70.0,
            pulse_density_per_m2: 250.0,
            overlap: 0.5,
            speed_mps: 6.0,
            max_returns: 5,
            dead_zone_m: 0.8,
            range_noise_m: 0.02,
        }
    }
}

/// Flies lines along x over `[x0, x1] × [y0, y1]`.
pub fn scan(scene: &Scene, p: &AlsParams, xy_min: [f64; 2], xy_max: [f64; 2], seed: u64) -> Returns {
    let z_ref = scene
        .terrain
        .height(0.5 * (xy_min[0] + xy_max[0]), 0.5 * (xy_min[1] + xy_max[1]));
    let half = (0.5 * p.fov_deg).to_radians();
    let swath = 2.0 * p.altitude_m * half.tan();
    let spacing = swath * (1.0 - p.overlap);
    let n_lines = (((xy_max[1] - xy_min[1]) / spacing).ceil() as usize).max(1);
    // A ground point lies under swath / spacing lines: each line carries its share.
    let per_line = p.pulse_density_per_m2 * spacing / swath;
    let step = 1.0 / per_line.sqrt();
    let across_n = (swath / step).ceil() as usize;
    let along_n = ((xy_max[0] - xy_min[0] + swath) / step).ceil() as usize;
    let mut all = Returns::default();
    for l in 0..n_lines {
        let y_line = xy_min[1] + (l as f64 + 0.5) * spacing;
        let rows: Vec<Returns> = (0..along_n)
            .into_par_iter()
            .map(|a| {
                let mut r = Returns::default();
                let x = xy_min[0] - 0.5 * swath + a as f64 * step;
                let o = [x, y_line, z_ref + p.altitude_m];
                for c in 0..across_n {
                    let id = ((l as u64) << 44) | ((a as u64) << 20) | c as u64;
                    // Jitter the footprint so the pattern is not a perfect grid.
                    let frac = (c as f64 + unit_f64(seed, id, 7)) / across_n as f64;
                    let theta = -half + 2.0 * half * frac;
                    let d = normalize([0.0, theta.sin(), -theta.cos()]);
                    let time = (l * along_n + a) as f64 * step / p.speed_mps + 600.0 * l as f64;
                    let ray = Ray { o, d, time };
                    let mut t_min = 1.0;
                    let mut hits = Vec::new();
                    for pass in 0..p.max_returns as u32 {
                        let Some(h) = scene.cast(&ray, t_min, 5.0 * p.altitude_m, seed ^ id, pass) else {
                            break;
                        };
                        hits.push(h);
                        if !h.porous {
                            break;
                        }
                        t_min = h.t + p.dead_zone_m;
                    }
                    let n = hits.len() as u8;
                    for (k, h) in hits.iter().enumerate() {
                        let range = h.t + p.range_noise_m * normal_f64(seed, id, k as u64 + 1);
                        let share = 1.0 / n as f64;
                        let i = (intensity(h, d) as f64 * share.sqrt()) as u16;
                        r.push(
                            at(o, d, range),
                            h,
                            i,
                            time,
                            l as u16 + 1,
                            (k as u8 + 1, n),
                            theta.to_degrees() as f32,
                        );
                    }
                }
                r
            })
            .collect();
        for row in rows {
            all.extend(row);
        }
    }
    all
}
