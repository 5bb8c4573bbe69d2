//! A simulated ALS plot ready for canopy work: points with heights above a TIN of the true
//! ground returns, and the treetops as a reference table in which only trees of the upper
//! canopy count. Left out (`dbh_m` 0 marks them, so `evaluate(.., min_dbh: 0.5)` neither
//! rewards nor punishes them): a tree whose top lies within 0.8 crown radii of a taller tree's
//! top, and a tree whose apex lies inside or beneath another tree's crown (seen from above,
//! it is that crown).

use crate::forest::{self, ForestParams};
use crate::geom::VolumeShape;
use crate::scene::Class;
use crate::sensor::als::{self, AlsParams};
use cambium::io::table::TreeRow;
use cambium::terrain::Tin;

pub struct AlsPlot {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
    pub hag: Vec<f64>,
    pub return_number: Vec<u8>,
    pub reference: Vec<TreeRow>,
    /// The scored plot is `[-half, half]²`.
    pub half: f64,
}

pub fn als_plot(fp: &ForestParams, ap: &AlsParams, seed: u64) -> AlsPlot {
    let g = forest::generate(fp, seed);
    let h = g.plot_half + fp.buffer_m;
    let r = als::scan(&g.scene, ap, [-h, -h], [h, h], seed);
    let ground: Vec<[f64; 3]> = (0..r.len())
        .filter(|&i| r.class[i] == 2)
        .map(|i| r.p[i])
        .collect();
    let tin = Tin::from_points(&ground, 0.2).expect("a simulated plot has ground returns");
    // Each tree's top as seen from above: its crown's highest point (a crown stands upright
    // over the leaning stem's axis at the crown), else the stem's top.
    let crown_top: std::collections::HashMap<u32, [f64; 2]> = g
        .scene
        .volumes
        .iter()
        .filter(|v| v.class == Class::Foliage)
        .map(|v| {
            let c = match v.shape {
                VolumeShape::Cone { base, .. } => base,
                VolumeShape::Ellipsoid { c, .. } => c,
            };
            (v.object, [c[0], c[1]])
        })
        .collect();
    let tops: Vec<(f64, f64, f64, f64)> = g
        .trees
        .iter()
        .map(|t| {
            let (l, a) = (t.lean_deg.to_radians(), t.lean_azimuth_deg.to_radians());
            let off = (t.height_m - 1.3) * l.tan();
            let [x, y] = crown_top
                .get(&t.tree_id)
                .copied()
                .unwrap_or([t.x + off * a.cos(), t.y + off * a.sin()]);
            (x, y, t.height_m, t.crown_radius_m)
        })
        .collect();
    let reference = (0..g.trees.len())
        .filter(|&i| g.trees[i].in_plot)
        .map(|i| {
            let (tx, ty, th, _) = tops[i];
            let near_taller = tops
                .iter()
                .enumerate()
                .any(|(j, &(ox, oy, oh, or))| j != i && oh > th && (ox - tx).hypot(oy - ty) < 0.8 * or);
            let apex_z = g.trees[i].z_ground + th;
            let buried = g.scene.volumes.iter().any(|v| {
                v.class == Class::Foliage
                    && v.object != g.trees[i].tree_id
                    && v.shape
                        .span([tx, ty, apex_z + 1e3], [0.0, 0.0, -1.0], 0.0)
                        .is_some_and(|(t_in, _)| apex_z + 1e3 - t_in > apex_z)
            });
            let covered = near_taller || buried;
            TreeRow {
                id: None,
                x: tx,
                y: ty,
                dbh_m: Some(if covered { 0.0 } else { 1.0 }),
                height_m: Some(th),
            }
        })
        .collect();
    AlsPlot {
        x: r.p.iter().map(|p| p[0]).collect(),
        y: r.p.iter().map(|p| p[1]).collect(),
        z: r.p.iter().map(|p| p[2]).collect(),
        hag: r.p.iter().map(|p| p[2] - tin.height(p[0], p[1])).collect(),
        return_number: r.return_number,
        reference,
        half: g.plot_half,
    }
}
