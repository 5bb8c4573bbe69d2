//! Where the scanners stood, for the treetops' visibility: given, read from the file's scan
//! poses (E57), or, for a terrestrial cloud, found from the cloud itself — the side each stem
//! was lit from, and the ground returns that crowd round each tripod
//! ([`super::tripods`]). A top in open sight of a scanner is told from a crown cut short by
//! the foliage in front.

use super::{curve, tripods, visibility, Inventory, Platform, MAX_SCANNERS};
use crate::cloud::PointCloud;
use crate::terrain;

/// A TLS tripod's usual height above the ground (m), for a scan position found from the cloud.
const TRIPOD_HEIGHT_M: f64 = 1.5;

/// The scan positions (the input's CRS; z at the scanner): those given, else for a
/// terrestrial cloud the file's scan poses or those found from it; none for a mobile or UAV
/// cloud.
pub(super) fn scan_positions(
    cloud: &PointCloud,
    hag: &[f64],
    origin: [f64; 2],
    stems: &[curve::Stem],
    tin: Option<&dyn terrain::TerrainModel>,
    p: &Inventory,
) -> Vec<[f64; 3]> {
    match &p.scanners {
        Some(s) => s.clone(),
        // The file's own scan poses (E57), when they are few enough to map.
        None if p.platform == Platform::Tls && (1..=MAX_SCANNERS).contains(&cloud.scan_origins.len()) => {
            tracing::info!(
                "{} scan positions from the file's scan poses",
                cloud.scan_origins.len()
            );
            cloud.scan_origins.clone()
        }
        None if p.platform == Platform::Tls => {
            let lit = lit_sides(cloud, hag, origin, stems);
            let found = visibility::scan_positions(&lit);
            // The returns at the ground (within 0.3 m of it): each scan crowds them round
            // its tripod.
            let low: Vec<[f64; 2]> = (0..cloud.len())
                .filter(|&i| hag[i].abs() < 0.3)
                .map(|i| [cloud.x[i] - origin[0], cloud.y[i] - origin[1]])
                .collect();
            // One scan: where its stems' lit sides face. Merged scans: where each crowds the
            // ground (a stem lit by two scans points between them); when the cloud was thinned
            // evenly there is no crowd, and the lit sides' crossings widen what counts as seen.
            let single = found.len() == 1;
            let ground = tripods::Ground::new(&low);
            let confirmed = ground.confirmed(found);
            let positions = if single && !confirmed.is_empty() {
                confirmed
            } else {
                let crowds = ground.tripods(MAX_SCANNERS);
                tracing::info!("{} scan positions where the ground returns crowd", crowds.len());
                if crowds.is_empty() {
                    confirmed
                } else {
                    crowds
                }
            };
            positions
                .into_iter()
                .map(|s| {
                    let (x, y) = (s[0] + origin[0], s[1] + origin[1]);
                    let z = tin.map_or(0.0, |t| t.height(x, y));
                    [x, y, z + TRIPOD_HEIGHT_M]
                })
                .collect()
        }
        None => Vec::new(),
    }
}

/// Each stem's centre (local frame) and the direction to the mean of its hits about its axis:
/// the side a single scanner lit. Stems hit all around (no clear side) are left out.
fn lit_sides(
    cloud: &PointCloud,
    hag: &[f64],
    origin: [f64; 2],
    stems: &[curve::Stem],
) -> Vec<visibility::LitSide> {
    stems
        .iter()
        .filter_map(|s| {
            let offsets = s.points.iter().map(|&i| {
                let dh = hag[i] - 1.3;
                [
                    cloud.x[i] - origin[0] - s.x - s.slope_x * dh,
                    cloud.y[i] - origin[1] - s.y - s.slope_y * dh,
                ]
            });
            let (toward, resultant) = crate::linalg::mean_direction(offsets)?;
            (s.points.len() >= 10 && resultant >= 0.45).then_some(visibility::LitSide {
                centre: [s.x, s.y],
                toward,
            })
        })
        .collect()
}
