//! A scene: terrain, solids and porous volumes, with a 2D grid that finds what a ray may meet.
//!
//! A ray walks the grid cells it crosses (Amanatides & Woo 1987) and tests the primitives listed
//! in each; it stops as soon as the nearest hit lies before the exit of the current cell. Porous
//! volumes stop a ray after an exponential free path, drawn from a hash of (ray, volume, pass), so
//! results do not depend on the order of tests or on threads.

use crate::geom::{at, Frustum, Stack, VolumeShape, V3};
use crate::rng::unit_f64;

/// What a point is: the truth class written to the LAS classification.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Class {
    Ground,
    Stem,
    Branch,
    Foliage,
    Shrub,
    Pole,
    Person,
    DeadWood,
}

impl Class {
    /// LAS classification codes. Ground, shrub (low vegetation) and foliage (high vegetation)
    /// are ASPRS codes; the rest take codes from the range ASPRS reserves, below 32 so that
    /// legacy point formats hold them.
    pub fn las_code(self) -> u8 {
        match self {
            Class::Ground => 2,
            Class::Shrub => 3,
            Class::Foliage => 5,
            Class::Stem => 20,
            Class::Branch => 21,
            Class::Pole => 22,
            Class::Person => 23,
            Class::DeadWood => 24,
        }
    }

    pub const ALL: [Class; 8] = [
        Class::Ground,
        Class::Stem,
        Class::Branch,
        Class::Foliage,
        Class::Shrub,
        Class::Pole,
        Class::Person,
        Class::DeadWood,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Class::Ground => "ground",
            Class::Stem => "stem",
            Class::Branch => "branch",
            Class::Foliage => "foliage",
            Class::Shrub => "shrub",
            Class::Pole => "pole",
            Class::Person => "person",
            Class::DeadWood => "dead_wood",
        }
    }
}

/// Straight back-and-forth motion: the offset from the rest position at time `t`.
#[derive(Clone, Copy, Debug)]
pub struct Motion {
    pub delta: V3,
    pub period_s: f64,
    pub phase: f64,
}

impl Motion {
    pub fn offset(&self, t: f64) -> V3 {
        let u = ((t / self.period_s + self.phase).rem_euclid(1.0) * 2.0 - 1.0).abs();
        // u: 1 → 0 → 1 over a period (triangle wave), so the object walks to delta and back.
        let s = 1.0 - u;
        [self.delta[0] * s, self.delta[1] * s, self.delta[2] * s]
    }
}

/// The shape of an opaque primitive.
#[derive(Clone, Debug)]
pub enum SolidShape {
    Frustum(Frustum),
    Stack(Stack),
}

impl SolidShape {
    fn aabb(&self) -> (V3, V3) {
        match self {
            SolidShape::Frustum(f) => f.aabb(),
            SolidShape::Stack(s) => s.aabb(),
        }
    }

    /// Hit distance, normal and the part's diameter at the hit.
    fn intersect(&self, o: V3, d: V3, t_min: f64) -> Option<(f64, V3, f64)> {
        match self {
            SolidShape::Frustum(f) => {
                let (t, n) = f.intersect(o, d, t_min)?;
                Some((t, n, f.diameter_at(at(o, d, t))))
            }
            SolidShape::Stack(s) => {
                let (t, n, k) = s.intersect(o, d, t_min)?;
                Some((t, n, s.segments()[k].diameter_at(at(o, d, t))))
            }
        }
    }
}

/// An opaque primitive.
#[derive(Clone, Debug)]
pub struct Solid {
    pub shape: SolidShape,
    pub class: Class,
    /// Tree (or object) id, 0 for none.
    pub object: u32,
    /// Part id (branch id in orchards), 0 for none.
    pub part: u32,
    pub reflectance: f32,
    pub motion: Option<Motion>,
}

/// A porous primitive.
#[derive(Clone, Debug)]
pub struct Volume {
    pub shape: VolumeShape,
    /// Extinction coefficient (1/m): the mean free path is 1/k.
    pub k: f64,
    pub class: Class,
    pub object: u32,
    pub reflectance: f32,
}

/// What a ray met.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub point: V3,
    pub normal: V3,
    pub class: Class,
    pub object: u32,
    pub part: u32,
    /// Diameter of the solid part at the hit (m); 0 for ground and porous volumes.
    pub diameter: f64,
    pub reflectance: f32,
    pub porous: bool,
}

/// Everything rays can meet.
#[derive(Clone, Debug)]
pub struct Scene {
    pub terrain: crate::terrain::Terrain,
    pub solids: Vec<Solid>,
    pub volumes: Vec<Volume>,
    grid: Grid,
}

#[derive(Clone, Debug, Default)]
struct Grid {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    /// Per cell: solid indices, then volume indices with the high bit set.
    cells: Vec<Vec<u32>>,
}

const VOLUME_BIT: u32 = 1 << 31;

impl Scene {
    pub fn new(terrain: crate::terrain::Terrain, solids: Vec<Solid>, volumes: Vec<Volume>) -> Scene {
        let mut s = Scene {
            terrain,
            solids,
            volumes,
            grid: Grid::default(),
        };
        s.build_grid(2.0);
        s
    }

    fn build_grid(&mut self, cell: f64) {
        let mut lo = [self.terrain.xy_min[0], self.terrain.xy_min[1]];
        let mut hi = [self.terrain.xy_max[0], self.terrain.xy_max[1]];
        let boxes: Vec<(V3, V3, u32)> = self
            .solids
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let (mut a, mut b) = s.shape.aabb();
                if let Some(m) = s.motion {
                    for k in 0..3 {
                        a[k] = a[k].min(a[k] + m.delta[k]);
                        b[k] = b[k].max(b[k] + m.delta[k]);
                    }
                }
                (a, b, i as u32)
            })
            .chain(self.volumes.iter().enumerate().map(|(i, v)| {
                let (a, b) = v.shape.aabb();
                (a, b, i as u32 | VOLUME_BIT)
            }))
            .collect();
        for (a, b, _) in &boxes {
            for k in 0..2 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(b[k]);
            }
        }
        let nx = (((hi[0] - lo[0]) / cell).ceil() as usize).max(1);
        let ny = (((hi[1] - lo[1]) / cell).ceil() as usize).max(1);
        let mut cells = vec![Vec::new(); nx * ny];
        for (a, b, id) in boxes {
            let i0 = (((a[0] - lo[0]) / cell).floor() as isize).clamp(0, nx as isize - 1) as usize;
            let i1 = (((b[0] - lo[0]) / cell).floor() as isize).clamp(0, nx as isize - 1) as usize;
            let j0 = (((a[1] - lo[1]) / cell).floor() as isize).clamp(0, ny as isize - 1) as usize;
            let j1 = (((b[1] - lo[1]) / cell).floor() as isize).clamp(0, ny as isize - 1) as usize;
            for j in j0..=j1 {
                for i in i0..=i1 {
                    cells[j * nx + i].push(id);
                }
            }
        }
        self.grid = Grid {
            origin: lo,
            cell,
            nx,
            ny,
            cells,
        };
    }

    /// The nearest thing the ray meets in `(t_min, t_max)`. `key` identifies the ray (for the
    /// porous draws); `pass` distinguishes the successive returns of one pulse.
    /// A ray that starts under the ground has met it already: a pulse's next return searched
    /// from beyond the dead zone of one within that distance above the ground (a shrub, a log)
    /// finds nothing — the ground's echo merged with the first. (It used to return the start
    /// point itself, a ground point up to the dead zone under the terrain: under the simulated
    /// ULS conifers, CSF's cloth sank onto those, 0.4–0.9 m low.)
    pub fn cast(&self, ray: &crate::geom::Ray, t_min: f64, t_max: f64, key: u64, pass: u32) -> Option<Hit> {
        let start = at(ray.o, ray.d, t_min);
        if self.terrain.inside(start) && start[2] < self.terrain.height(start[0], start[1]) {
            return None;
        }
        let mut best: Option<Hit> = None;
        let mut best_t = t_max;
        let g = &self.grid;
        let (o, d) = (ray.o, ray.d);
        // Clip the ray to the grid rectangle.
        let (mut t0, mut t1) = (t_min, t_max);
        for k in 0..2 {
            let lo = g.origin[k];
            let hi = g.origin[k] + g.cell * if k == 0 { g.nx } else { g.ny } as f64;
            if d[k].abs() < 1e-15 {
                if o[k] < lo || o[k] > hi {
                    t1 = -1.0;
                }
            } else {
                let (a, b) = ((lo - o[k]) / d[k], (hi - o[k]) / d[k]);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        if t0 <= t1 {
            let p = at(o, d, t0);
            let mut i = (((p[0] - g.origin[0]) / g.cell).floor() as isize).clamp(0, g.nx as isize - 1);
            let mut j = (((p[1] - g.origin[1]) / g.cell).floor() as isize).clamp(0, g.ny as isize - 1);
            let step_i: isize = if d[0] > 0.0 { 1 } else { -1 };
            let step_j: isize = if d[1] > 0.0 { 1 } else { -1 };
            let next = |idx: isize, k: usize, step: isize| -> f64 {
                if d[k].abs() < 1e-15 {
                    return f64::INFINITY;
                }
                let edge = g.origin[k] + g.cell * (idx + if step > 0 { 1 } else { 0 }) as f64;
                (edge - o[k]) / d[k]
            };
            let mut t_next_i = next(i, 0, step_i);
            let mut t_next_j = next(j, 1, step_j);
            let dt_i = if d[0].abs() < 1e-15 {
                f64::INFINITY
            } else {
                g.cell / d[0].abs()
            };
            let dt_j = if d[1].abs() < 1e-15 {
                f64::INFINITY
            } else {
                g.cell / d[1].abs()
            };
            loop {
                let cell_exit = t_next_i.min(t_next_j).min(t1);
                for &id in &g.cells[j as usize * g.nx + i as usize] {
                    if let Some(h) = self.test(id, ray, t_min, best_t, key, pass) {
                        best_t = h.t;
                        best = Some(h);
                    }
                }
                if best_t <= cell_exit || cell_exit >= t1 {
                    break;
                }
                if t_next_i < t_next_j {
                    i += step_i;
                    t_next_i += dt_i;
                    if i < 0 || i >= g.nx as isize {
                        break;
                    }
                } else {
                    j += step_j;
                    t_next_j += dt_j;
                    if j < 0 || j >= g.ny as isize {
                        break;
                    }
                }
            }
        }
        if let Some(t) = self.terrain.intersect(o, d, t_min, best_t) {
            if t < best_t {
                let p = at(o, d, t);
                best = Some(Hit {
                    t,
                    point: p,
                    normal: self.terrain.normal(p[0], p[1]),
                    class: Class::Ground,
                    object: 0,
                    part: 0,
                    diameter: 0.0,
                    reflectance: 0.35,
                    porous: false,
                });
            }
        }
        best
    }

    fn test(
        &self,
        id: u32,
        ray: &crate::geom::Ray,
        t_min: f64,
        t_max: f64,
        key: u64,
        pass: u32,
    ) -> Option<Hit> {
        if id & VOLUME_BIT == 0 {
            let s = &self.solids[id as usize];
            let o = match s.motion {
                Some(m) => crate::geom::sub(ray.o, m.offset(ray.time)),
                None => ray.o,
            };
            let (t, n, diameter) = s.shape.intersect(o, ray.d, t_min)?;
            if t >= t_max {
                return None;
            }
            Some(Hit {
                t,
                point: at(ray.o, ray.d, t),
                normal: n,
                class: s.class,
                object: s.object,
                part: s.part,
                diameter,
                reflectance: s.reflectance,
                porous: false,
            })
        } else {
            let vi = (id & !VOLUME_BIT) as usize;
            let v = &self.volumes[vi];
            let (a, b) = v.shape.span(ray.o, ray.d, t_min)?;
            if a >= t_max {
                return None;
            }
            let u = unit_f64(key, vi as u64, pass as u64);
            let free = -(1.0 - u).ln() / v.k;
            let t = a + free;
            if t >= b || t >= t_max {
                return None;
            }
            Some(Hit {
                t,
                point: at(ray.o, ray.d, t),
                normal: crate::geom::scale(ray.d, -1.0),
                class: v.class,
                object: v.object,
                part: 0,
                diameter: 0.0,
                reflectance: v.reflectance,
                porous: true,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{normalize, Ray};
    use crate::terrain::Terrain;

    fn pole(x: f64, y: f64, r: f64, id: u32) -> Solid {
        Solid {
            shape: SolidShape::Frustum(Frustum::new([x, y, -1.0], [x, y, 20.0], r, r, 1.0, 0.0)),
            class: Class::Stem,
            object: id,
            part: 0,
            reflectance: 0.5,
            motion: None,
        }
    }

    #[test]
    fn nearest_of_several_and_occlusion() {
        let scene = Scene::new(
            Terrain::flat(0.0, [-30.0, -30.0], [30.0, 30.0]),
            vec![
                pole(5.0, 0.0, 0.2, 1),
                pole(10.0, 0.0, 0.5, 2),
                pole(-7.0, 3.0, 0.3, 3),
            ],
            vec![],
        );
        let ray = Ray {
            o: [0.0, 0.0, 1.3],
            d: [1.0, 0.0, 0.0],
            time: 0.0,
        };
        let h = scene.cast(&ray, 0.0, 100.0, 1, 0).unwrap();
        assert_eq!(h.object, 1, "the nearer stem hides the farther");
        assert!((h.t - 4.8).abs() < 1e-9);
        assert!((h.diameter - 0.4).abs() < 1e-9);
        // Down to the ground.
        let ray = Ray {
            o: [0.0, 0.0, 1.3],
            d: normalize([0.0, 1.0, -1.0]),
            time: 0.0,
        };
        let h = scene.cast(&ray, 0.0, 100.0, 2, 0).unwrap();
        assert_eq!(h.class, Class::Ground);
        assert!((h.point[1] - 1.3).abs() < 1e-4);
    }

    #[test]
    fn porous_volume_free_paths_follow_beer_lambert() {
        let k = 0.5;
        let scene = Scene::new(
            Terrain::flat(-100.0, [-30.0, -30.0], [30.0, 30.0]),
            vec![],
            vec![Volume {
                shape: VolumeShape::Ellipsoid {
                    c: [0.0, 0.0, 10.0],
                    r: [3.0, 3.0, 3.0],
                },
                k,
                class: Class::Foliage,
                object: 1,
                reflectance: 0.4,
            }],
        );
        let n = 20000;
        let mut stopped = 0;
        for i in 0..n {
            let ray = Ray {
                o: [-10.0, 0.0, 10.0],
                d: [1.0, 0.0, 0.0],
                time: 0.0,
            };
            if let Some(h) = scene.cast(&ray, 0.0, 30.0, i, 0) {
                if h.class == Class::Foliage {
                    stopped += 1;
                }
            }
        }
        // P(stop within 6 m) = 1 - exp(-3)
        let want = 1.0 - (-k * 6.0f64).exp();
        let got = stopped as f64 / n as f64;
        assert!((got - want).abs() < 0.01, "{got} vs {want}");
    }

    #[test]
    fn moving_person() {
        let m = Motion {
            delta: [10.0, 0.0, 0.0],
            period_s: 20.0,
            phase: 0.0,
        };
        assert!(m.offset(0.0)[0].abs() < 1e-12);
        assert!((m.offset(10.0)[0] - 10.0).abs() < 1e-12);
        assert!((m.offset(5.0)[0] - 5.0).abs() < 1e-12);
    }
}
