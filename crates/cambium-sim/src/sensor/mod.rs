//! Sensors: each casts real rays into a [`Scene`](crate::scene::Scene) and collects returns.

pub mod als;
pub mod mls;
pub mod scan2d;
pub mod tls;

use crate::geom::{dot, V3};
use crate::scene::Hit;
use cambium::cloud::{ExtraColumn, PointCloud, ScalarType};

/// Returns collected by a sensor, in scene coordinates.
#[derive(Clone, Debug, Default)]
pub struct Returns {
    pub p: Vec<V3>,
    pub intensity: Vec<u16>,
    pub class: Vec<u8>,
    pub object: Vec<u32>,
    pub diameter: Vec<f32>,
    pub return_number: Vec<u8>,
    pub number_of_returns: Vec<u8>,
    pub gps_time: Vec<f64>,
    pub source: Vec<u16>,
    pub scan_angle: Vec<f32>,
}

impl Returns {
    pub fn len(&self) -> usize {
        self.p.len()
    }

    pub fn is_empty(&self) -> bool {
        self.p.is_empty()
    }

    pub fn push(
        &mut self,
        p: V3,
        hit: &Hit,
        intensity: u16,
        time: f64,
        source: u16,
        ret: (u8, u8),
        angle: f32,
    ) {
        self.p.push(p);
        self.intensity.push(intensity);
        self.class.push(hit.class.las_code());
        self.object.push(hit.object);
        self.diameter.push(hit.diameter as f32);
        self.return_number.push(ret.0);
        self.number_of_returns.push(ret.1);
        self.gps_time.push(time);
        self.source.push(source);
        self.scan_angle.push(angle);
    }

    pub fn extend(&mut self, o: Returns) {
        self.p.extend(o.p);
        self.intensity.extend(o.intensity);
        self.class.extend(o.class);
        self.object.extend(o.object);
        self.diameter.extend(o.diameter);
        self.return_number.extend(o.return_number);
        self.number_of_returns.extend(o.number_of_returns);
        self.gps_time.extend(o.gps_time);
        self.source.extend(o.source);
        self.scan_angle.extend(o.scan_angle);
    }

    /// The cloud, shifted by `origin` (a projected CRS's easting, northing, elevation), with the
    /// truth as LAS classes and the `tree_id` (0 = none) and `true_diameter_m` extra columns.
    pub fn into_cloud(self, origin: V3) -> PointCloud {
        let n = self.len();
        let mut c = PointCloud {
            x: self.p.iter().map(|p| p[0] + origin[0]).collect(),
            y: self.p.iter().map(|p| p[1] + origin[1]).collect(),
            z: self.p.iter().map(|p| p[2] + origin[2]).collect(),
            intensity: Some(self.intensity),
            return_number: Some(self.return_number),
            number_of_returns: Some(self.number_of_returns),
            classification: Some(self.class),
            scan_angle: Some(self.scan_angle),
            point_source_id: Some(self.source),
            gps_time: Some(self.gps_time),
            ..PointCloud::default()
        };
        let mut tid = ExtraColumn::new(
            "tree_id",
            ScalarType::U32,
            self.object.iter().map(|&v| v as f64).collect(),
        );
        tid.description = "true tree id (0 none)".into();
        c.extra.push(tid);
        let mut dia = ExtraColumn::new(
            "true_diameter_m",
            ScalarType::F32,
            self.diameter.iter().map(|&v| v as f64).collect(),
        );
        dia.description = "true wood diameter at point".into();
        c.extra.push(dia);
        debug_assert_eq!(c.len(), n);
        c
    }
}

/// Extra range error on bark: uniform in ±`roughness` (m) for stem and branch hits, so that a
/// stem's surface is not a perfect cone (its mean, hence the truth, is unchanged).
pub fn bark(hit: &crate::scene::Hit, roughness: f64, key: (u64, u64)) -> f64 {
    use crate::scene::Class;
    if roughness > 0.0 && matches!(hit.class, Class::Stem | Class::Branch | Class::DeadWood) {
        roughness * (2.0 * crate::rng::unit_f64(key.0, key.1, 3) - 1.0)
    } else {
        0.0
    }
}

/// A direction within the cone of a beam's divergence (full angle, radians) around `d`: one
/// sub-ray of the footprint, drawn from the ray's key.
pub fn diverge(d: crate::geom::V3, divergence: f64, key: (u64, u64)) -> crate::geom::V3 {
    if divergence <= 0.0 {
        return d;
    }
    let (u, v) = crate::geom::basis(d);
    let r = 0.5 * divergence * crate::rng::unit_f64(key.0, key.1, 4).sqrt();
    let a = std::f64::consts::TAU * crate::rng::unit_f64(key.0, key.1, 5);
    crate::geom::normalize(crate::geom::add(
        d,
        crate::geom::add(
            crate::geom::scale(u, r * a.cos()),
            crate::geom::scale(v, r * a.sin()),
        ),
    ))
}

/// How a terrestrial or mobile scanner's pulse behaves: range window, noise, bark roughness,
/// beam divergence (full angle, rad).
#[derive(Clone, Copy, Debug)]
pub struct Beam {
    pub min_range: f64,
    pub max_range: f64,
    pub range_noise: f64,
    pub bark_roughness: f64,
    pub divergence: f64,
}

/// Fires one pulse along `d` from `o` at `time`: the hit, the (diverged) direction and the
/// measured range, all noise drawn from the pulse's key.
pub fn fire(
    scene: &crate::scene::Scene,
    o: crate::geom::V3,
    d: crate::geom::V3,
    time: f64,
    beam: &Beam,
    seed: u64,
    id: u64,
) -> Option<(Hit, crate::geom::V3, f64)> {
    let d = diverge(d, beam.divergence, (seed, id));
    let ray = crate::geom::Ray { o, d, time };
    let hit = scene.cast(&ray, beam.min_range, beam.max_range, seed ^ id, 0)?;
    let range = hit.t
        + beam.range_noise * crate::rng::normal_f64(seed, id, 1)
        + bark(&hit, beam.bark_roughness, (seed, id));
    Some((hit, d, range))
}

/// Return intensity: reflectance × |cos incidence| with a range fall-off, scaled to 16 bits.
pub fn intensity(hit: &Hit, d: V3) -> u16 {
    let cos = dot(hit.normal, d).abs().max(0.05);
    let fall = 1.0 / (1.0 + (hit.t / 30.0).powi(2));
    (65535.0 * (hit.reflectance as f64 * cos * fall).clamp(0.0, 1.0)) as u16
}
