//! A forest plot: terrain, trees placed by a spatial process, understory shrubs, dead wood.
//!
//! The plot is the square `[-size/2, size/2]²`; trees also grow in a buffer around it so that its
//! edges are occluded as in a real stand, but only trees inside the plot are `in_plot`.

use crate::geom::{Frustum, VolumeShape};
use crate::rng::{scene_rng, SceneRng};
use crate::scene::{Class, Scene, Solid, SolidShape, Volume};
use crate::terrain::{Terrain, TerrainParams};
use crate::trees::{self, Kind, TreeSpec, TreeTruth};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// How stems are placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// Poisson process thinned to a minimum spacing.
    Random,
    /// Thomas cluster process (parents with Gaussian offspring) with a minimum spacing.
    Clustered,
}

/// Everything that makes a forest plot. Defaults: a managed mixed temperate stand.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct ForestParams {
    /// Side of the square plot (m); 50 m is 0.25 ha.
    pub plot_size_m: f64,
    /// Width of the buffer of trees around the plot (m).
    pub buffer_m: f64,
    pub density_per_ha: f64,
    pub pattern: Pattern,
    pub min_spacing_m: f64,
    /// DBH distribution: lognormal with this mean and sd, truncated (m).
    pub dbh_mean_m: f64,
    pub dbh_sd_m: f64,
    pub dbh_min_m: f64,
    pub dbh_max_m: f64,
    /// Height–diameter curve H = 1.3 + a (1 - exp(-b D))^c with D in cm (Chapman–Richards).
    pub hd_a: f64,
    pub hd_b: f64,
    pub hd_c: f64,
    pub height_sd_m: f64,
    pub conifer_fraction: f64,
    /// Lean: |N(0, sd)| degrees, at most `lean_max_deg`.
    pub lean_sd_deg: f64,
    pub lean_max_deg: f64,
    /// Stem ellipticity a/b drawn in [1, max].
    pub ellipticity_max: f64,
    pub flare_max: f64,
    pub crown_k: f64,
    pub branches_per_tree: usize,
    pub low_branches_max: usize,
    pub shrubs_per_ha: f64,
    pub shrub_k: f64,
    pub dead_wood_per_ha: f64,
    pub terrain: TerrainParams,
}

impl Default for ForestParams {
    fn default() -> Self {
        ForestParams {
            plot_size_m: 50.0,
            buffer_m: 8.0,
            density_per_ha: 350.0,
            pattern: Pattern::Random,
            min_spacing_m: 2.0,
            dbh_mean_m: 0.30,
            dbh_sd_m: 0.11,
            dbh_min_m: 0.08,
            dbh_max_m: 0.85,
            hd_a: 30.0,
            hd_b: 0.045,
            hd_c: 1.2,
            height_sd_m: 1.5,
            conifer_fraction: 0.6,
            lean_sd_deg: 3.0,
            lean_max_deg: 12.0,
            ellipticity_max: 1.12,
            flare_max: 0.5,
            crown_k: 0.9,
            branches_per_tree: 14,
            low_branches_max: 3,
            shrubs_per_ha: 250.0,
            shrub_k: 2.5,
            dead_wood_per_ha: 40.0,
            terrain: TerrainParams::default(),
        }
    }
}

/// A generated scene with its truth.
#[derive(Clone, Debug)]
pub struct Generated {
    pub scene: Scene,
    pub trees: Vec<TreeTruth>,
    /// The plot's half-size (m): the plot is `[-h, h]²`.
    pub plot_half: f64,
}

/// Stem positions in `[lo, hi]²` by the chosen process, at least `min_spacing` apart.
pub fn place(
    rng: &mut SceneRng,
    lo: f64,
    hi: f64,
    density_per_ha: f64,
    pattern: Pattern,
    min_spacing: f64,
) -> Vec<[f64; 2]> {
    let area = (hi - lo) * (hi - lo);
    let n = (density_per_ha * area / 10_000.0).round() as usize;
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(n);
    let parents: Vec<[f64; 2]> = match pattern {
        Pattern::Random => Vec::new(),
        Pattern::Clustered => {
            let k = (n / 8).max(1);
            (0..k)
                .map(|_| [rng.random_range(lo..hi), rng.random_range(lo..hi)])
                .collect()
        }
    };
    let spread = Normal::new(0.0, 6.0).unwrap();
    let mut tries = 0;
    while pts.len() < n && tries < n * 200 {
        tries += 1;
        let p = match pattern {
            Pattern::Random => [rng.random_range(lo..hi), rng.random_range(lo..hi)],
            Pattern::Clustered => {
                let c = parents[rng.random_range(0..parents.len())];
                [c[0] + spread.sample(rng), c[1] + spread.sample(rng)]
            }
        };
        if p[0] < lo || p[0] > hi || p[1] < lo || p[1] > hi {
            continue;
        }
        if pts
            .iter()
            .all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= min_spacing)
        {
            pts.push(p);
        }
    }
    pts
}

/// A lognormal draw with the given mean and sd, truncated to `[lo, hi]`.
pub fn lognormal(rng: &mut SceneRng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    let s2 = (1.0 + (sd / mean).powi(2)).ln();
    let mu = mean.ln() - 0.5 * s2;
    let d = Normal::new(mu, s2.sqrt()).unwrap();
    for _ in 0..1000 {
        let v = d.sample(rng).exp();
        if v >= lo && v <= hi {
            return v;
        }
    }
    mean.clamp(lo, hi)
}

/// Draws the spec of one tree of this stand.
pub fn tree_spec(p: &ForestParams, rng: &mut SceneRng, id: u32, x: f64, y: f64) -> TreeSpec {
    let dbh = lognormal(rng, p.dbh_mean_m, p.dbh_sd_m, p.dbh_min_m, p.dbh_max_m);
    let d_cm = dbh * 100.0;
    let h_mean = 1.3 + p.hd_a * (1.0 - (-p.hd_b * d_cm).exp()).powf(p.hd_c);
    let height = (h_mean + Normal::new(0.0, p.height_sd_m).unwrap().sample(rng)).max(4.0);
    let conifer = rng.random::<f64>() < p.conifer_fraction;
    let lean = (Normal::new(0.0, p.lean_sd_deg).unwrap().sample(rng))
        .abs()
        .min(p.lean_max_deg);
    let crown_ratio = if conifer {
        0.45 + 0.25 * rng.random::<f64>()
    } else {
        0.35 + 0.25 * rng.random::<f64>()
    };
    let crown_radius =
        (0.8 + 7.0 * dbh) * if conifer { 0.8 } else { 1.1 } * (0.85 + 0.3 * rng.random::<f64>());
    TreeSpec {
        id,
        x,
        y,
        kind: if conifer { Kind::Conifer } else { Kind::Broadleaf },
        dbh,
        height,
        lean_deg: lean,
        lean_azimuth_deg: rng.random::<f64>() * 360.0,
        ellipticity: 1.0 + rng.random::<f64>() * (p.ellipticity_max - 1.0).max(0.0),
        flare: rng.random::<f64>() * p.flare_max,
        crown_radius,
        crown_base: height * (1.0 - crown_ratio),
        crown_k: p.crown_k * (0.8 + 0.4 * rng.random::<f64>()),
        branches: p.branches_per_tree,
        low_branches: rng.random_range(0..=p.low_branches_max),
    }
}

/// Generates the plot.
pub fn generate(p: &ForestParams, seed: u64) -> Generated {
    let half = 0.5 * p.plot_size_m;
    let outer = half + p.buffer_m;
    let mut rng = scene_rng(seed, 1);
    let terrain = Terrain::new(
        &p.terrain,
        [-outer - 5.0, -outer - 5.0],
        [outer + 5.0, outer + 5.0],
        &mut rng,
    );
    let positions = place(
        &mut rng,
        -outer,
        outer,
        p.density_per_ha,
        p.pattern,
        p.min_spacing_m,
    );
    let mut solids = Vec::new();
    let mut volumes = Vec::new();
    let mut truth = Vec::new();
    for (k, xy) in positions.iter().enumerate() {
        let spec = tree_spec(p, &mut rng, k as u32 + 1, xy[0], xy[1]);
        let (s, v, mut t) = trees::build(&spec, &terrain, &mut rng);
        t.in_plot = t.x.abs() <= half && t.y.abs() <= half;
        solids.extend(s);
        volumes.extend(v);
        truth.push(t);
    }
    add_understory(
        p,
        &terrain,
        &positions,
        outer,
        &mut rng,
        &mut solids,
        &mut volumes,
    );
    Generated {
        scene: Scene::new(terrain, solids, volumes),
        trees: truth,
        plot_half: half,
    }
}

fn add_understory(
    p: &ForestParams,
    terrain: &Terrain,
    stems: &[[f64; 2]],
    outer: f64,
    rng: &mut SceneRng,
    solids: &mut Vec<Solid>,
    volumes: &mut Vec<Volume>,
) {
    let area = (2.0 * outer).powi(2) / 10_000.0;
    let n_shrubs = (p.shrubs_per_ha * area).round() as usize;
    for _ in 0..n_shrubs {
        let (x, y) = (rng.random_range(-outer..outer), rng.random_range(-outer..outer));
        let r = 0.4 + 1.0 * rng.random::<f64>();
        let h = 0.5 + 1.5 * rng.random::<f64>();
        let z = terrain.height(x, y);
        volumes.push(Volume {
            shape: VolumeShape::Ellipsoid {
                c: [x, y, z + 0.5 * h],
                r: [r, r * (0.7 + 0.6 * rng.random::<f64>()), 0.5 * h],
            },
            k: p.shrub_k,
            class: Class::Shrub,
            object: 0,
            reflectance: 0.4,
        });
    }
    let n_logs = (p.dead_wood_per_ha * area).round() as usize;
    for _ in 0..n_logs {
        let (x, y) = (rng.random_range(-outer..outer), rng.random_range(-outer..outer));
        if stems.iter().any(|s| (s[0] - x).hypot(s[1] - y) < 1.0) {
            continue;
        }
        let len = 1.5 + 4.0 * rng.random::<f64>();
        let a = rng.random::<f64>() * std::f64::consts::PI;
        let r = 0.04 + 0.12 * rng.random::<f64>();
        let (x1, y1) = (x + len * a.cos(), y + len * a.sin());
        let z0 = terrain.height(x, y) + r * 0.7;
        let z1 = terrain.height(x1, y1) + r * 0.7;
        solids.push(Solid {
            shape: SolidShape::Frustum(Frustum::new([x, y, z0], [x1, y1, z1], r, r * 0.8, 1.0, 0.0)),
            class: Class::DeadWood,
            object: 0,
            part: 0,
            reflectance: 0.35,
            motion: None,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_spaced() {
        let p = ForestParams {
            plot_size_m: 30.0,
            ..ForestParams::default()
        };
        let a = generate(&p, 7);
        let b = generate(&p, 7);
        assert_eq!(a.trees.len(), b.trees.len());
        assert_eq!(a.trees[3].dbh_m, b.trees[3].dbh_m);
        let c = generate(&p, 8);
        assert_ne!(a.trees[0].x, c.trees[0].x);
        for t in &a.trees {
            assert!(t.dbh_m >= p.dbh_min_m - 1e-9 && t.height_m >= 4.0);
        }
        assert!(a.trees.iter().any(|t| t.in_plot) && a.trees.iter().any(|t| !t.in_plot));
    }

    #[test]
    fn clustered_pattern() {
        let mut rng = scene_rng(1, 0);
        let pts = place(&mut rng, 0.0, 100.0, 300.0, Pattern::Clustered, 1.5);
        assert!(pts.len() > 250);
    }
}
