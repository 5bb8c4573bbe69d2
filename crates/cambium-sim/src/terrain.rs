//! Terrain: a height field z = h(x, y) made of a plane, smooth relief (a few long waves) and
//! roughness (short, low waves). Rays meet it by sphere tracing with the field's Lipschitz bound,
//! then bisection, so the hit is exact to 0.1 mm.

use crate::geom::{at, normalize, V3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// How the terrain is made.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct TerrainParams {
    /// Elevation at the scene origin (m).
    pub z0: f64,
    /// Mean slope (rise over run) and its downhill azimuth (degrees from +x, counter-clockwise).
    pub slope: f64,
    pub slope_azimuth_deg: f64,
    /// Amplitude (m) and wavelength (m) of the smooth relief.
    pub relief_amplitude: f64,
    pub relief_wavelength: f64,
    /// Amplitude (m) and wavelength (m) of the roughness.
    pub roughness_amplitude: f64,
    pub roughness_wavelength: f64,
}

impl Default for TerrainParams {
    fn default() -> Self {
        TerrainParams {
            z0: 0.0,
            slope: 0.08,
            slope_azimuth_deg: 30.0,
            relief_amplitude: 0.8,
            relief_wavelength: 40.0,
            roughness_amplitude: 0.03,
            roughness_wavelength: 1.5,
        }
    }
}

/// The least step of the ray march (m).
const MIN_STEP_M: f64 = 1e-3;

#[derive(Clone, Debug)]
pub struct Terrain {
    z0: f64,
    gx: f64,
    gy: f64,
    /// (kx, ky, amplitude, phase)
    waves: Vec<(f64, f64, f64, f64)>,
    lipschitz: f64,
    /// Bounds of the field over the scene: beyond them a ray cannot meet it.
    pub xy_min: [f64; 2],
    pub xy_max: [f64; 2],
    z_max: f64,
}

impl Terrain {
    pub fn new(p: &TerrainParams, xy_min: [f64; 2], xy_max: [f64; 2], rng: &mut impl Rng) -> Terrain {
        let az = p.slope_azimuth_deg.to_radians();
        // Downhill towards azimuth: the height falls along (cos, sin).
        let (gx, gy) = (-p.slope * az.cos(), -p.slope * az.sin());
        let mut waves = Vec::new();
        let mut add = |amp: f64, wl: f64, n: usize, rng: &mut dyn rand::RngCore| {
            if amp <= 0.0 || wl <= 0.0 {
                return;
            }
            for _ in 0..n {
                let dir = rng.random::<f64>() * std::f64::consts::TAU;
                let wl_i = wl * (0.7 + 0.6 * rng.random::<f64>());
                let k = std::f64::consts::TAU / wl_i;
                waves.push((
                    k * dir.cos(),
                    k * dir.sin(),
                    amp / (n as f64).sqrt(),
                    rng.random::<f64>() * std::f64::consts::TAU,
                ));
            }
        };
        add(p.relief_amplitude, p.relief_wavelength, 3, rng);
        add(p.roughness_amplitude, p.roughness_wavelength, 4, rng);
        let lipschitz =
            (gx * gx + gy * gy).sqrt() + waves.iter().map(|w| (w.0.hypot(w.1)) * w.2.abs()).sum::<f64>();
        let amp_sum: f64 = waves.iter().map(|w| w.2.abs()).sum();
        let corners = [
            (xy_min[0], xy_min[1]),
            (xy_max[0], xy_min[1]),
            (xy_min[0], xy_max[1]),
            (xy_max[0], xy_max[1]),
        ];
        let plane_max = corners
            .iter()
            .map(|(x, y)| p.z0 + gx * x + gy * y)
            .fold(f64::MIN, f64::max);
        Terrain {
            z0: p.z0,
            gx,
            gy,
            waves,
            lipschitz,
            xy_min,
            xy_max,
            z_max: plane_max + amp_sum + 1e-6,
        }
    }

    /// A flat terrain at height `z0` (for analytic tests).
    pub fn flat(z0: f64, xy_min: [f64; 2], xy_max: [f64; 2]) -> Terrain {
        Terrain {
            z0,
            gx: 0.0,
            gy: 0.0,
            waves: Vec::new(),
            lipschitz: 0.0,
            xy_min,
            xy_max,
            z_max: z0,
        }
    }

    pub fn height(&self, x: f64, y: f64) -> f64 {
        let mut z = self.z0 + self.gx * x + self.gy * y;
        for &(kx, ky, a, ph) in &self.waves {
            z += a * (kx * x + ky * y + ph).sin();
        }
        z
    }

    pub fn normal(&self, x: f64, y: f64) -> V3 {
        let mut dx = self.gx;
        let mut dy = self.gy;
        for &(kx, ky, a, ph) in &self.waves {
            let c = a * (kx * x + ky * y + ph).cos();
            dx += c * kx;
            dy += c * ky;
        }
        normalize([-dx, -dy, 1.0])
    }

    pub(crate) fn inside(&self, p: V3) -> bool {
        p[0] >= self.xy_min[0] && p[0] <= self.xy_max[0] && p[1] >= self.xy_min[1] && p[1] <= self.xy_max[1]
    }

    /// First crossing of the ray into the ground in `(t_min, t_max)`.
    pub fn intersect(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> Option<f64> {
        let step_scale = 1.0 / (1.0 + self.lipschitz * self.lipschitz).sqrt();
        let below = |t: f64| {
            let q = at(o, d, t);
            q[2] - self.height(q[0], q[1]) <= 0.0
        };
        // The crossing between `lo` (above the ground) and `hi` (on or under it).
        let bisect = |mut lo: f64, mut hi: f64| {
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if below(mid) {
                    hi = mid;
                } else {
                    lo = mid;
                }
                if hi - lo < 1e-5 {
                    break;
                }
            }
            0.5 * (lo + hi)
        };
        let mut t = t_min;
        let mut prev: Option<(f64, f64)> = None;
        for _ in 0..400 {
            if t > t_max {
                return None;
            }
            let p = at(o, d, t);
            if !self.inside(p) {
                // Outside the scene's extent there is no ground; a ray may still enter it.
                if prev.is_some() || !self.could_enter(o, d, t) {
                    return None;
                }
            }
            if p[2] > self.z_max && d[2] >= 0.0 {
                return None;
            }
            let g = p[2] - self.height(p[0], p[1]);
            if g <= 0.0 {
                return Some(match prev {
                    Some((tp, _)) => bisect(tp, t),
                    None => t,
                });
            }
            prev = Some((t, g));
            t += (g * step_scale).max(MIN_STEP_M);
        }
        // Out of steps on a ray nearly parallel to the ground (it creeps on by the least
        // step): if it is under the ground by `t_max`, where it met something else (a stem's
        // buried foot), it crossed on the way.
        match prev {
            Some((tp, _)) if t_max.is_finite() && self.inside(at(o, d, t_max)) && below(t_max) => {
                Some(bisect(tp, t_max))
            }
            _ => None,
        }
    }

    fn could_enter(&self, o: V3, d: V3, t: f64) -> bool {
        let p = at(o, d, t);
        let towards = |k: usize| {
            (p[k] < self.xy_min[k] && d[k] > 0.0)
                || (p[k] > self.xy_max[k] && d[k] < 0.0)
                || (p[k] >= self.xy_min[k] && p[k] <= self.xy_max[k])
        };
        towards(0) && towards(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn hits_are_on_the_surface() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let t = Terrain::new(&TerrainParams::default(), [-50.0, -50.0], [50.0, 50.0], &mut rng);
        let o = [0.0, 0.0, t.height(0.0, 0.0) + 1.5];
        for i in 0..200 {
            let a = i as f64 * 0.1;
            let d = normalize([a.cos(), a.sin(), -0.05 - 0.01 * (i % 30) as f64]);
            if let Some(h) = t.intersect(o, d, 0.0, 200.0) {
                let p = at(o, d, h);
                assert!((p[2] - t.height(p[0], p[1])).abs() < 1e-3);
            }
        }
        // Upward ray never hits.
        assert!(t.intersect(o, [0.0, 0.0, 1.0], 0.0, 100.0).is_none());
    }

    /// A ray sinking 2 mm a metre towards a sloping plane from 0.5 m above it meets it about
    /// 250 m on, far beyond the marcher's step budget: the crossing is still found before what
    /// the ray met under the ground.
    #[test]
    fn a_ray_nearly_parallel_to_the_ground_still_meets_it() {
        let p = TerrainParams {
            slope: 0.1,
            slope_azimuth_deg: 180.0,
            relief_amplitude: 0.0,
            roughness_amplitude: 0.0,
            ..TerrainParams::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let t = Terrain::new(&p, [-500.0, -500.0], [500.0, 500.0], &mut rng);
        // The ground rises 0.1 a metre along +x; the ray climbs 0.098.
        let n = (1.0f64 + 0.098 * 0.098).sqrt();
        let d = [1.0 / n, 0.0, 0.098 / n];
        let o = [0.0, 0.0, t.height(0.0, 0.0) + 0.5];
        let hit = t.intersect(o, d, 0.0, 300.0).expect("the ray meets the ground");
        let q = at(o, d, hit);
        assert!((q[0] - 250.0).abs() < 0.5, "met at x = {}", q[0]);
        assert!(t.intersect(o, d, 0.0, 200.0).is_none(), "not yet at 200 m");
    }

    #[test]
    fn flat_ground_distance() {
        let t = Terrain::flat(0.0, [-10.0, -10.0], [10.0, 10.0]);
        let d = normalize([1.0, 0.0, -1.0]);
        let h = t.intersect([0.0, 0.0, 2.0], d, 0.0, 100.0).unwrap();
        assert!((h - 2.0 * 2f64.sqrt()).abs() < 1e-4);
    }
}
