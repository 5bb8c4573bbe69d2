//! Deterministic randomness. Scene generation draws from a ChaCha8 stream seeded by the user's
//! seed; per-ray draws (noise, porous free paths) come from hashing the ray's key, so that they do
//! not depend on the order in which threads cast rays.

use rand::SeedableRng;

pub type SceneRng = rand_chacha::ChaCha8Rng;

/// The scene's random stream for `seed`, separated by `stream` for independent parts.
pub fn scene_rng(seed: u64, stream: u64) -> SceneRng {
    let mut r = SceneRng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// SplitMix64 finaliser.
#[inline]
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform draw in [0, 1) from three keys.
#[inline]
pub fn unit_f64(a: u64, b: u64, c: u64) -> f64 {
    let h = mix(mix(mix(a) ^ b.wrapping_mul(0x2545_f491_4f6c_dd1d)) ^ c.wrapping_mul(0x9e37_79b9));
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal draw from three keys (Box–Muller).
#[inline]
pub fn normal_f64(a: u64, b: u64, c: u64) -> f64 {
    let u1 = unit_f64(a, b, c.wrapping_mul(2)).max(1e-300);
    let u2 = unit_f64(a, b, c.wrapping_mul(2) + 1);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_uniform_and_normal() {
        let n = 100_000;
        let mean: f64 = (0..n).map(|i| unit_f64(7, i, 0)).sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 0.005);
        let v: Vec<f64> = (0..n).map(|i| normal_f64(7, i, 0)).collect();
        let m = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
        assert!(m.abs() < 0.01 && (var - 1.0).abs() < 0.02, "{m} {var}");
    }
}
