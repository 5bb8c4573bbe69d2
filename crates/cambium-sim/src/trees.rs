//! One tree: a stem (tapered, leaning, slightly elliptical, with root flare), branches and a
//! porous crown, and its truth (position and tape diameter at 1.3 m, height).

use crate::geom::{
    add, at, basis, ellipse_perimeter, normalize, scale, sub, Frustum, Stack, VolumeShape, V3,
};
use crate::scene::{Class, Solid, SolidShape, Volume};
use crate::terrain::Terrain;
use rand::Rng;
use serde::Serialize;
use std::f64::consts::PI;

/// Breast height (m), the height of the DBH.
pub const BREAST_HEIGHT: f64 = 1.3;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Conifer,
    Broadleaf,
    Palm,
    /// A two-lobed (fused or buttressed) trunk.
    Irregular,
    /// A lamppost or other pole (not a tree).
    Pole,
}

/// What to build.
#[derive(Clone, Debug)]
pub struct TreeSpec {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub kind: Kind,
    /// Tape DBH wanted (m).
    pub dbh: f64,
    pub height: f64,
    pub lean_deg: f64,
    pub lean_azimuth_deg: f64,
    /// Ellipticity a/b ≥ 1 of the stem cross-section.
    pub ellipticity: f64,
    /// Relative radius increase at the ground (root flare), decaying over ~0.35 m.
    pub flare: f64,
    pub crown_radius: f64,
    /// Crown base height above ground (m).
    pub crown_base: f64,
    /// Extinction coefficient of the crown (1/m).
    pub crown_k: f64,
    pub branches: usize,
    /// Dead branch stubs below the crown.
    pub low_branches: usize,
}

/// The truth of one tree, in scene coordinates (the output adds the origin).
#[derive(Clone, Debug, Serialize)]
pub struct TreeTruth {
    pub tree_id: u32,
    /// Stem centre at 1.3 m above the ground (m).
    pub x: f64,
    pub y: f64,
    /// Ground elevation at the stem base (m).
    pub z_ground: f64,
    /// Tape diameter (perimeter / π) at 1.3 m, perpendicular to the stem axis (m).
    pub dbh_m: f64,
    /// Top of the tree above the ground at the stem base (m).
    pub height_m: f64,
    pub lean_deg: f64,
    pub lean_azimuth_deg: f64,
    pub ellipticity: f64,
    /// Direction of the stem section's long axis, degrees counterclockwise from +x (in the
    /// plane across the stem; for a leaning stem, projected on the horizontal).
    pub long_axis_deg: f64,
    pub crown_radius_m: f64,
    pub crown_base_m: f64,
    pub kind: Kind,
    /// Inside the plot (trees of the buffer zone are scanned too, but not scored).
    pub in_plot: bool,
}

/// Stem radius along the axis: taper towards the top and root flare near the ground, scaled
/// so that the tape diameter at breast height is exactly `dbh`.
struct Profile {
    r_bh: f64,
    s_bh: f64,
    len: f64,
    exponent: f64,
    flare: f64,
}

impl TreeTruth {
    /// As a row of a reference tree table (scene coordinates).
    pub fn row(&self) -> cambium::io::table::TreeRow {
        cambium::io::table::TreeRow {
            id: Some(self.tree_id.to_string()),
            x: self.x,
            y: self.y,
            dbh_m: Some(self.dbh_m),
            height_m: Some(self.height_m),
        }
    }
}

impl Profile {
    fn shape(&self, s: f64) -> f64 {
        let taper = ((self.len - s).max(0.0) / (self.len - self.s_bh)).powf(self.exponent);
        let flare = 1.0 + self.flare * (-(s.max(0.0)) / 0.35).exp();
        taper * flare
    }
    fn radius(&self, s: f64) -> f64 {
        self.r_bh * self.shape(s) / self.shape(self.s_bh)
    }
}

/// Builds the primitives of a tree standing on `terrain`.
pub fn build(spec: &TreeSpec, terrain: &Terrain, rng: &mut impl Rng) -> (Vec<Solid>, Vec<Volume>, TreeTruth) {
    let zg = terrain.height(spec.x, spec.y);
    let lean = spec.lean_deg.to_radians();
    let az = spec.lean_azimuth_deg.to_radians();
    let w = [lean.sin() * az.cos(), lean.sin() * az.sin(), lean.cos()];
    let base = [spec.x, spec.y, zg];
    let s_bh = BREAST_HEIGHT / lean.cos();
    let len = spec.height / lean.cos();
    let e = spec.ellipticity.max(1.0);
    // Tape diameter: perimeter of the a × a/e ellipse over π.
    let r_bh = spec.dbh * PI / ellipse_perimeter(1.0, 1.0 / e);
    let (exponent, stem_top) = match spec.kind {
        Kind::Palm | Kind::Pole => (0.05, 0.98),
        Kind::Conifer => (0.8, 0.97),
        _ => (0.7, 0.8),
    };
    let profile = Profile {
        r_bh,
        s_bh,
        len,
        exponent,
        flare: if spec.kind == Kind::Pole { 0.0 } else { spec.flare },
    };
    let psi = rng.random::<f64>() * PI;
    let class = if spec.kind == Kind::Pole {
        Class::Pole
    } else {
        Class::Stem
    };
    let reflectance = if spec.kind == Kind::Pole { 0.6 } else { 0.45 };
    // Axial nodes: dense near the ground and at breast height, a node exactly at s_bh.
    let mut nodes = vec![-0.6];
    let mut s = -0.3;
    while s < s_bh - 0.05 {
        nodes.push(s);
        s += if s < 1.0 { 0.08 } else { 0.1 };
    }
    nodes.push(s_bh);
    let mut s = s_bh + 0.1;
    while s < len * stem_top {
        nodes.push(s);
        s += if s < 4.0 { 0.2 } else { 0.6 };
    }
    nodes.push(len * stem_top);
    let lobes: Vec<(V3, f64)> = if spec.kind == Kind::Irregular {
        // Two fused stems side by side: a lobe of 0.75 the radius offset by 0.9 radius.
        let (u, _) = basis(w);
        let off = scale(u, 0.45 * r_bh);
        vec![(sub([0.0; 3], off), 0.78), (off, 0.78)]
    } else {
        vec![([0.0; 3], 1.0)]
    };
    let mut solids = Vec::new();
    for (off, f) in &lobes {
        let segs: Vec<Frustum> = nodes
            .windows(2)
            .map(|p| {
                Frustum::new(
                    add(at(base, w, p[0]), *off),
                    add(at(base, w, p[1]), *off),
                    profile.radius(p[0]) * f,
                    profile.radius(p[1]) * f,
                    e,
                    psi,
                )
            })
            .collect();
        solids.push(Solid {
            shape: SolidShape::Stack(Stack::new(segs)),
            class,
            object: spec.id,
            part: 0,
            reflectance,
            motion: None,
        });
    }
    let (dbh_true, centre) = if spec.kind == Kind::Irregular {
        irregular_truth(&lobes, at(base, w, s_bh), r_bh, e, psi, w)
    } else {
        (spec.dbh, at(base, w, s_bh))
    };
    let mut volumes = Vec::new();
    let top = at(base, w, len);
    if spec.kind != Kind::Pole {
        add_branches(spec, base, w, len, &profile, rng, &mut solids);
        let cb = spec.crown_base.min(spec.height - 0.5).max(0.5);
        let c_axis = at(base, w, cb / lean.cos());
        let shape = match spec.kind {
            Kind::Conifer => VolumeShape::Cone {
                base: c_axis,
                radius: spec.crown_radius,
                height: top[2] - c_axis[2],
            },
            Kind::Palm => {
                let h = (spec.height - cb).max(1.0);
                VolumeShape::Ellipsoid {
                    c: [top[0], top[1], top[2] - 0.5 * h],
                    r: [spec.crown_radius, spec.crown_radius, 0.5 * h],
                }
            }
            _ => {
                let h = top[2] - c_axis[2];
                let mid = at(base, w, (cb + 0.5 * h) / lean.cos());
                VolumeShape::Ellipsoid {
                    c: mid,
                    r: [spec.crown_radius, spec.crown_radius, 0.5 * h],
                }
            }
        };
        volumes.push(Volume {
            shape,
            k: spec.crown_k,
            class: Class::Foliage,
            object: spec.id,
            reflectance: 0.4,
        });
    }
    let truth = TreeTruth {
        tree_id: spec.id,
        x: centre[0],
        y: centre[1],
        z_ground: zg,
        dbh_m: dbh_true,
        height_m: top[2] - zg,
        lean_deg: spec.lean_deg,
        lean_azimuth_deg: spec.lean_azimuth_deg,
        ellipticity: e,
        long_axis_deg: {
            let (bu, bv) = basis(w);
            let (s, c) = psi.sin_cos();
            let u = add(scale(bu, c), scale(bv, s));
            u[1].atan2(u[0]).to_degrees()
        },
        crown_radius_m: if spec.kind == Kind::Pole {
            0.0
        } else {
            spec.crown_radius
        },
        crown_base_m: spec.crown_base,
        kind: spec.kind,
        in_plot: true,
    };
    (solids, volumes, truth)
}

/// Tape diameter and centroid of two fused elliptical lobes: the perimeter of the convex hull of
/// their cross-sections (a tape spans the gap between lobes) over π.
fn irregular_truth(lobes: &[(V3, f64)], centre: V3, r: f64, e: f64, psi: f64, w: V3) -> (f64, V3) {
    let (bu, bv) = basis(w);
    let (s, c) = psi.sin_cos();
    let u = add(scale(bu, c), scale(bv, s));
    let v = crate::geom::cross(w, u);
    let mut pts = Vec::new();
    for (off, f) in lobes {
        let (ox, oy) = (crate::geom::dot(*off, bu), crate::geom::dot(*off, bv));
        for k in 0..720 {
            let a = k as f64 * PI / 360.0;
            let p = add(scale(u, r * f * a.cos()), scale(v, r * f / e * a.sin()));
            pts.push([ox + crate::geom::dot(p, bu), oy + crate::geom::dot(p, bv)]);
        }
    }
    let hull = convex_hull(&pts);
    let mut perim = 0.0;
    let mut area = 0.0;
    let mut cx = 0.0;
    let mut cy = 0.0;
    for i in 0..hull.len() {
        let p = hull[i];
        let q = hull[(i + 1) % hull.len()];
        perim += (q[0] - p[0]).hypot(q[1] - p[1]);
        let cr = p[0] * q[1] - q[0] * p[1];
        area += cr;
        cx += (p[0] + q[0]) * cr;
        cy += (p[1] + q[1]) * cr;
    }
    let (cx, cy) = (cx / (3.0 * area), cy / (3.0 * area));
    let c3 = add(centre, add(scale(bu, cx), scale(bv, cy)));
    (perim / PI, c3)
}

/// Andrew's monotone chain; counter-clockwise.
pub fn convex_hull(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p = pts.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross =
        |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut lower: Vec<[f64; 2]> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<[f64; 2]> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

fn add_branches(
    spec: &TreeSpec,
    base: V3,
    w: V3,
    len: f64,
    profile: &Profile,
    rng: &mut impl Rng,
    out: &mut Vec<Solid>,
) {
    let lean_cos = w[2];
    let mut branch =
        |s: f64, length: f64, diameter: f64, up: f64, class: Class, rng: &mut dyn rand::RngCore| {
            let az = rng.random::<f64>() * std::f64::consts::TAU;
            let dir = normalize([up.cos() * az.cos(), up.cos() * az.sin(), up.sin()]);
            let start = at(base, w, s);
            // Start inside the stem so that the joint has no gap.
            let r_stem = profile.radius(s);
            let p0 = at(start, dir, 0.5 * r_stem);
            let p1 = at(start, dir, r_stem + length);
            out.push(Solid {
                shape: SolidShape::Frustum(Frustum::new(p0, p1, 0.5 * diameter, 0.15 * diameter, 1.0, 0.0)),
                class,
                object: spec.id,
                part: 0,
                reflectance: 0.45,
                motion: None,
            });
        };
    if spec.kind == Kind::Palm {
        return;
    }
    let cb = spec.crown_base.min(spec.height - 0.5).max(0.5) / lean_cos;
    for _ in 0..spec.branches {
        let s = cb + rng.random::<f64>() * (len * 0.9 - cb).max(0.1);
        let rel = ((len - s) / (len - cb).max(0.1)).clamp(0.1, 1.0);
        let length = spec.crown_radius * rel * (0.6 + 0.4 * rng.random::<f64>());
        let diameter = (0.25 * 2.0 * profile.radius(s)).clamp(0.015, 0.12);
        let up = (10.0 + 40.0 * rng.random::<f64>()).to_radians();
        branch(s, length, diameter, up, Class::Branch, rng);
    }
    for _ in 0..spec.low_branches {
        // Dead stubs between 2 m and the crown base: clutter above breast height.
        let lo = 2.0 / lean_cos;
        if cb <= lo {
            break;
        }
        let s = lo + rng.random::<f64>() * (cb - lo);
        let diameter = 0.015 + 0.025 * rng.random::<f64>();
        let length = 0.3 + 0.9 * rng.random::<f64>();
        let up = (-20.0 + 40.0 * rng.random::<f64>()).to_radians();
        branch(s, length, diameter, up, Class::Branch, rng);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn spec(kind: Kind) -> TreeSpec {
        TreeSpec {
            id: 1,
            x: 0.0,
            y: 0.0,
            kind,
            dbh: 0.4,
            height: 20.0,
            lean_deg: 5.0,
            lean_azimuth_deg: 30.0,
            ellipticity: 1.1,
            flare: 0.4,
            crown_radius: 3.0,
            crown_base: 8.0,
            crown_k: 1.0,
            branches: 10,
            low_branches: 3,
        }
    }

    #[test]
    fn truth_matches_the_built_stem() {
        let t = Terrain::flat(100.0, [-20.0, -20.0], [20.0, 20.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (solids, volumes, truth) = build(&spec(Kind::Conifer), &t, &mut rng);
        assert!((truth.dbh_m - 0.4).abs() < 1e-12);
        assert!((truth.height_m - 20.0).abs() < 1e-9);
        assert_eq!(truth.z_ground, 100.0);
        // The centre at breast height is displaced by the lean.
        let off = 1.3 * 5f64.to_radians().tan();
        assert!((truth.x.hypot(truth.y) - off).abs() < 1e-9);
        assert_eq!(volumes.len(), 1);
        assert!(solids.len() > 10);
        // The segment holding breast height has the tape diameter there.
        let SolidShape::Stack(st) = &solids[0].shape else {
            panic!()
        };
        let p = [truth.x, truth.y, 101.3];
        let seg = st.segments().iter().find(|s| {
            let w = crate::geom::dot(sub(p, s.c0), s.w);
            (0.0..=s.len).contains(&w)
        });
        assert!((seg.unwrap().diameter_at(p) - 0.4).abs() < 1e-3);
    }

    #[test]
    fn irregular_is_wider_than_a_lobe() {
        let t = Terrain::flat(0.0, [-20.0, -20.0], [20.0, 20.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut s = spec(Kind::Irregular);
        s.lean_deg = 0.0;
        s.ellipticity = 1.0;
        let (solids, _, truth) = build(&s, &t, &mut rng);
        assert_eq!(solids.iter().filter(|s| s.class == Class::Stem).count(), 2);
        // Two circles of radius 0.78 r with centres 0.9 r apart: hull perimeter 2π(0.78r) + 2(0.9r).
        let r = 0.2;
        let want = (2.0 * PI * 0.78 * r + 2.0 * 0.9 * r) / PI;
        assert!((truth.dbh_m - want).abs() < 1e-4, "{} vs {want}", truth.dbh_m);
        assert!(truth.x.abs() < 1e-6 && truth.y.abs() < 1e-6);
    }

    #[test]
    fn hull_of_square() {
        let h = convex_hull(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]]);
        assert_eq!(h.len(), 4);
    }
}
