//! Parkland: open grass with scattered trees (some palms, some two-lobed trunks), lampposts and
//! people walking, around a closed flight loop for the below-canopy UAV.

use crate::forest::lognormal;
use crate::geom::Frustum;
use crate::path::Path;
use crate::rng::scene_rng;
use crate::scene::{Class, Motion, Scene, Solid, SolidShape};
use crate::terrain::{Terrain, TerrainParams};
use crate::trees::{self, Kind, TreeSpec, TreeTruth};
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct ParklandParams {
    /// Extent of the park (m), centred on the origin.
    pub size_m: [f64; 2],
    pub trees: usize,
    pub palm_fraction: f64,
    pub irregular_fraction: f64,
    pub poles: usize,
    pub people: usize,
    pub dbh_mean_m: f64,
    pub dbh_sd_m: f64,
    pub dbh_min_m: f64,
    pub dbh_max_m: f64,
    /// Most objects stand within this distance of the flight loop (m).
    pub near_path_m: f64,
    /// Clearance between the loop and any object (m).
    pub clearance_m: f64,
    pub terrain: TerrainParams,
}

impl Default for ParklandParams {
    fn default() -> Self {
        ParklandParams {
            size_m: [80.0, 56.0],
            trees: 46,
            palm_fraction: 0.2,
            irregular_fraction: 0.12,
            poles: 4,
            people: 4,
            dbh_mean_m: 0.35,
            dbh_sd_m: 0.15,
            dbh_min_m: 0.12,
            dbh_max_m: 0.9,
            near_path_m: 8.0,
            clearance_m: 1.5,
            terrain: TerrainParams {
                slope: 0.01,
                relief_amplitude: 0.15,
                relief_wavelength: 50.0,
                roughness_amplitude: 0.01,
                roughness_wavelength: 1.0,
                ..TerrainParams::default()
            },
        }
    }
}

pub struct Park {
    pub scene: Scene,
    /// Trees and poles (kind says which).
    pub objects: Vec<TreeTruth>,
    /// The flight loop's waypoints.
    pub waypoints: Vec<[f64; 2]>,
}

/// The flight loop: a rounded rectangle inset in the park.
pub fn loop_waypoints(size: [f64; 2]) -> Vec<[f64; 2]> {
    let (a, b) = (0.34 * size[0], 0.32 * size[1]);
    (0..12)
        .map(|k| {
            let t = k as f64 / 12.0 * std::f64::consts::TAU;
            // A superellipse: straighter sides than an ellipse.
            let (c, s) = (t.cos(), t.sin());
            [
                a * c.signum() * c.abs().powf(0.6),
                b * s.signum() * s.abs().powf(0.6),
            ]
        })
        .collect()
}

pub fn generate(p: &ParklandParams, seed: u64) -> Park {
    let mut rng = scene_rng(seed, 2);
    let (hx, hy) = (0.5 * p.size_m[0], 0.5 * p.size_m[1]);
    let terrain = Terrain::new(&p.terrain, [-hx - 5.0, -hy - 5.0], [hx + 5.0, hy + 5.0], &mut rng);
    let waypoints = loop_waypoints(p.size_m);
    let path = Path::new(&waypoints, true, 1.0);
    let mut solids = Vec::new();
    let mut volumes = Vec::new();
    let mut objects = Vec::new();
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    let total = p.trees + p.poles;
    let mut id = 1u32;
    let mut tries = 0;
    while objects.len() < total && tries < 100_000 {
        tries += 1;
        let is_pole = objects.len() >= p.trees;
        let dbh = if is_pole {
            0.12 + 0.08 * rng.random::<f64>()
        } else {
            lognormal(&mut rng, p.dbh_mean_m, p.dbh_sd_m, p.dbh_min_m, p.dbh_max_m)
        };
        let (x, y) = (
            rng.random_range(-hx + 2.0..hx - 2.0),
            rng.random_range(-hy + 2.0..hy - 2.0),
        );
        let d = path.distance_to(x, y);
        let near = rng.random::<f64>() < 0.8;
        if d < p.clearance_m + dbh || (near && d > p.near_path_m) {
            continue;
        }
        if placed
            .iter()
            .any(|(q, r)| (q[0] - x).hypot(q[1] - y) < 2.5 + r + dbh)
        {
            continue;
        }
        let u = rng.random::<f64>();
        let kind = if is_pole {
            Kind::Pole
        } else if u < p.palm_fraction {
            Kind::Palm
        } else if u < p.palm_fraction + p.irregular_fraction {
            Kind::Irregular
        } else {
            Kind::Broadleaf
        };
        let height = match kind {
            Kind::Pole => 4.0 + 2.0 * rng.random::<f64>(),
            Kind::Palm => 7.0 + 6.0 * rng.random::<f64>(),
            _ => 8.0 + 30.0 * dbh * (0.7 + 0.6 * rng.random::<f64>()),
        };
        let spec = TreeSpec {
            id,
            x,
            y,
            kind,
            dbh,
            height,
            lean_deg: if kind == Kind::Pole {
                0.0
            } else {
                4.0 * rng.random::<f64>()
            },
            lean_azimuth_deg: 360.0 * rng.random::<f64>(),
            ellipticity: if kind == Kind::Pole {
                1.0
            } else {
                1.0 + 0.12 * rng.random::<f64>()
            },
            flare: if kind == Kind::Palm {
                0.6
            } else {
                0.3 * rng.random::<f64>()
            },
            crown_radius: if kind == Kind::Palm {
                2.5 + rng.random::<f64>()
            } else {
                2.0 + 8.0 * dbh
            },
            crown_base: if kind == Kind::Palm {
                height - 2.5
            } else {
                3.5 + 0.15 * height * rng.random::<f64>()
            },
            crown_k: 0.9,
            branches: if kind == Kind::Broadleaf || kind == Kind::Irregular {
                10
            } else {
                0
            },
            low_branches: 0,
        };
        let (s, v, t) = trees::build(&spec, &terrain, &mut rng);
        solids.extend(s);
        volumes.extend(v);
        placed.push(([x, y], dbh));
        objects.push(t);
        id += 1;
    }
    for k in 0..p.people {
        // People walk across the loop and back.
        let (x, y) = (
            rng.random_range(-hx * 0.6..hx * 0.6),
            rng.random_range(-hy * 0.6..hy * 0.6),
        );
        let a = rng.random::<f64>() * std::f64::consts::TAU;
        let z = terrain.height(x, y);
        solids.push(Solid {
            shape: SolidShape::Frustum(Frustum::new(
                [x, y, z - 0.1],
                [x, y, z + 1.75],
                0.22,
                0.18,
                1.6,
                a,
            )),
            class: Class::Person,
            object: 10_000 + k as u32,
            part: 0,
            reflectance: 0.3,
            motion: Some(Motion {
                delta: [10.0 * a.cos(), 10.0 * a.sin(), 0.0],
                period_s: 14.0 + 6.0 * rng.random::<f64>(),
                phase: rng.random::<f64>(),
            }),
        });
    }
    Park {
        scene: Scene::new(terrain, solids, volumes),
        objects,
        waypoints,
    }
}
