//! Terrain attributes at a point: elevation, slope and aspect, from the terrain model sampled
//! on a 3 × 3 stencil (Horn 1981, "Hill shading and the reflectance map", Proc. IEEE 69 — the
//! slope and aspect of GDAL's `gdaldem` and of most GIS).

use super::TerrainModel;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TerrainAt {
    pub elevation_m: f64,
    /// Steepest slope, degrees from horizontal.
    pub slope_deg: f64,
    /// Direction the slope faces (downhill), degrees clockwise from north (grid north of the
    /// CRS); 0 on flat ground.
    pub aspect_deg: f64,
}

/// Attributes at (x, y) with the stencil's cells `spacing` apart (m; a tree-scale 2 m by
/// default in the commands).
pub fn terrain_at(terrain: &(impl TerrainModel + ?Sized), x: f64, y: f64, spacing: f64) -> TerrainAt {
    let z = |i: i32, j: i32| terrain.height(x + i as f64 * spacing, y + j as f64 * spacing);
    // Horn's weights: rows of the stencil north (j = 1) to south, columns west to east.
    let dzdx =
        ((z(1, 1) + 2.0 * z(1, 0) + z(1, -1)) - (z(-1, 1) + 2.0 * z(-1, 0) + z(-1, -1))) / (8.0 * spacing);
    let dzdy =
        ((z(1, 1) + 2.0 * z(0, 1) + z(-1, 1)) - (z(1, -1) + 2.0 * z(0, -1) + z(-1, -1))) / (8.0 * spacing);
    let g = dzdx.hypot(dzdy);
    let aspect = if g < 1e-12 {
        0.0
    } else {
        // Downhill is -gradient; compass angle from north, clockwise.
        (-dzdx).atan2(-dzdy).to_degrees().rem_euclid(360.0)
    };
    TerrainAt {
        elevation_m: z(0, 0),
        slope_deg: g.atan().to_degrees(),
        aspect_deg: aspect,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::Tin;

    #[test]
    fn a_plane_facing_east_and_one_facing_south() {
        // z falls 0.5 m per metre towards +x (east): 26.57° facing east (90°).
        let grid = |f: &dyn Fn(f64, f64) -> f64| {
            let mut p = Vec::new();
            for i in -10..=10 {
                for j in -10..=10 {
                    let (x, y) = (1000.0 + i as f64, 2000.0 + j as f64);
                    p.push([x, y, f(x, y)]);
                }
            }
            Tin::from_points(&p, 0.0).unwrap()
        };
        let east = grid(&|x, _| 100.0 - 0.5 * (x - 1000.0));
        let t = terrain_at(&east, 1000.3, 2000.2, 2.0);
        assert!((t.slope_deg - 0.5f64.atan().to_degrees()).abs() < 1e-6, "{t:?}");
        assert!((t.aspect_deg - 90.0).abs() < 1e-6, "{t:?}");
        assert!((t.elevation_m - (100.0 - 0.15)).abs() < 1e-6);
        let south = grid(&|_, y| 50.0 + (y - 2000.0));
        let t = terrain_at(&south, 1000.0, 2000.0, 2.0);
        assert!(
            (t.slope_deg - 45.0).abs() < 1e-6 && (t.aspect_deg - 180.0).abs() < 1e-6,
            "{t:?}"
        );
        let flat = grid(&|_, _| 7.0);
        let t = terrain_at(&flat, 1000.0, 2000.0, 2.0);
        assert_eq!((t.slope_deg, t.aspect_deg), (0.0, 0.0));
    }
}
