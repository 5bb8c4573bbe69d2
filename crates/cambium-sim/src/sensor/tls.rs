//! Terrestrial laser scanning: a panoramic scanner at one or more positions, stepping azimuth
//! and zenith by a fixed angle, one return a pulse, Gaussian range noise.

use super::{intensity, Returns};
use crate::geom::at;
use crate::scene::Scene;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct TlsParams {
    /// Scan positions (x, y) in scene coordinates; the scanner stands `height_m` above the ground.
    pub positions: Vec<[f64; 2]>,
    pub height_m: f64,
    /// Angular step in azimuth and zenith (degrees). 0.1° gives ~5 M points on 0.25 ha.
    pub step_deg: f64,
    /// Zenith range (0 = straight up; 150 looks 60° below the horizon).
    pub zenith_min_deg: f64,
    pub zenith_max_deg: f64,
    /// Range noise, one standard deviation (m).
    pub range_noise_m: f64,
    /// Bark roughness: extra range error uniform in ± this on wood (m).
    pub bark_roughness_m: f64,
    /// Full beam divergence (mrad); 0 casts one ray along the beam's axis.
    pub beam_divergence_mrad: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Pulses per second (sets the time stamps).
    pub pulse_rate_hz: f64,
}

impl Default for TlsParams {
    fn default() -> Self {
        TlsParams {
            positions: vec![[0.0, 0.0]],
            height_m: 1.5,
            step_deg: 0.1,
            zenith_min_deg: 0.0,
            zenith_max_deg: 150.0,
            range_noise_m: 0.002,
            min_range_m: 0.5,
            max_range_m: 80.0,
            bark_roughness_m: 0.002,
            beam_divergence_mrad: 0.0,
            pulse_rate_hz: 1.0e6,
        }
    }
}

/// Scans the scene from every position.
pub fn scan(scene: &Scene, p: &TlsParams, seed: u64) -> Returns {
    let beam = super::Beam {
        min_range: p.min_range_m,
        max_range: p.max_range_m,
        range_noise: p.range_noise_m,
        bark_roughness: p.bark_roughness_m,
        divergence: 1e-3 * p.beam_divergence_mrad,
    };
    let mut all = Returns::default();
    let n_az = (360.0 / p.step_deg).round() as usize;
    let n_zen = ((p.zenith_max_deg - p.zenith_min_deg) / p.step_deg).round() as usize + 1;
    for (k, xy) in p.positions.iter().enumerate() {
        let o = [xy[0], xy[1], scene.terrain.height(xy[0], xy[1]) + p.height_m];
        let t0 = k as f64 * 3600.0;
        let cols: Vec<Returns> = (0..n_az)
            .into_par_iter()
            .map(|i| {
                let mut r = Returns::default();
                let az = (i as f64 * p.step_deg).to_radians();
                let (sa, ca) = az.sin_cos();
                for j in 0..n_zen {
                    let zen = (p.zenith_min_deg + j as f64 * p.step_deg).to_radians();
                    let (sz, cz) = zen.sin_cos();
                    let d = [sz * ca, sz * sa, cz];
                    let id = ((k as u64) << 40) | ((i as u64) << 20) | j as u64;
                    let time = t0 + (i * n_zen + j) as f64 / p.pulse_rate_hz;
                    let Some((hit, d, range)) = super::fire(scene, o, d, time, &beam, seed, id) else {
                        continue;
                    };
                    r.push(
                        at(o, d, range),
                        &hit,
                        intensity(&hit, d),
                        time,
                        k as u16,
                        (1, 1),
                        0.0,
                    );
                }
                r
            })
            .collect();
        for c in cols {
            all.extend(c);
        }
    }
    all
}
