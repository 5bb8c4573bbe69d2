//! Treetops on simulated ALS against the truth: the default detector finds at least as much of
//! the upper canopy as lidR's lmf(ws = 5), and stays precise on a steep slope where the
//! normalised surface tilts crowns (it looks for maxima on elevations); its heights, taken at
//! the estimated apex, are within 0.9 m of the truth; a 1 m grid finds about the same tops.

use cambium::canopy::{self, tops_as_rows, CanopyPoints, Treetops, Window};
use cambium::eval::{evaluate, EvalParams, Report};
use cambium_sim::als_plot::als_plot;
use cambium_sim::forest::ForestParams;
use cambium_sim::sensor::als::AlsParams;
use cambium_sim::terrain::TerrainParams;

fn score(slope: f64, seed: u64) -> (Report, Report) {
    score_with(slope, seed, &Treetops::default())
}

fn score_with(slope: f64, seed: u64, tp: &Treetops) -> (Report, Report) {
    let fp = ForestParams {
        plot_size_m: 60.0,
        terrain: TerrainParams {
            slope,
            ..Default::default()
        },
        ..ForestParams::default()
    };
    let ap = AlsParams {
        pulse_density_per_m2: 15.0,
        ..AlsParams::default()
    };
    let s = als_plot(&fp, &ap, seed);
    let p = EvalParams {
        max_dist: 2.0,
        min_dbh: 0.5,
        plot: None,
    };
    let inside = |t: &&canopy::Top| t.x.abs() <= s.half && t.y.abs() <= s.half;
    let lmf = canopy::local_maxima_points(&s.x, &s.y, &s.hag, &Window::Fixed(5.0), 2.0);
    let pts = CanopyPoints {
        first: Some(&s.return_number),
        ..CanopyPoints::new(&s.x, &s.y, &s.hag)
    };
    let (ours, _) = canopy::detect_treetops(&pts, Some(&s.z), tp).unwrap();
    (
        evaluate(&tops_as_rows(lmf.iter().filter(inside)), &s.reference, &p),
        evaluate(&tops_as_rows(ours.iter().filter(inside)), &s.reference, &p),
    )
}

#[test]
fn default_detector_against_lmf_on_gentle_and_steep_ground() {
    for slope in [0.08, 0.75] {
        let (lmf, ours) = score(slope, 2);
        println!(
            "slope {slope}: lmf P {:.3} R {:.3} F1 {:.3} | cambium P {:.3} R {:.3} F1 {:.3}, height RMSE {:.2} m (bias {:+.2})",
            lmf.precision, lmf.recall, lmf.f1, ours.precision, ours.recall, ours.f1, ours.height.rmse, ours.height.bias
        );
        assert!(
            ours.precision >= 0.93,
            "slope {slope}: precision {}",
            ours.precision
        );
        assert!(
            ours.f1 >= lmf.f1,
            "slope {slope}: F1 {} vs lmf {}",
            ours.f1,
            lmf.f1
        );
        // The apex estimate (the highest returns alone: 1.08 / 1.09 m, bias -0.75 m).
        assert!(
            ours.height.rmse < 0.9 && ours.height.bias.abs() < 0.5,
            "slope {slope}: height RMSE {} bias {}",
            ours.height.rmse,
            ours.height.bias
        );
    }
}

/// A coarser grid finds about the same trees: its window still spans the 8 neighbours and its
/// closing the same metres (before, at 1 m every cell below 10 m was a top: precision 0.5).
#[test]
fn a_one_metre_grid_finds_about_the_same_tops() {
    let (_, fine) = score(0.08, 2);
    let coarse_grid = Treetops {
        res: 1.0,
        ..Treetops::default()
    };
    let (_, coarse) = score_with(0.08, 2, &coarse_grid);
    println!(
        "0.5 m: P {:.3} R {:.3} F1 {:.3} | 1 m: P {:.3} R {:.3} F1 {:.3}",
        fine.precision, fine.recall, fine.f1, coarse.precision, coarse.recall, coarse.f1
    );
    assert!(
        coarse.precision >= 0.9,
        "1 m grid: precision {}",
        coarse.precision
    );
    assert!(
        coarse.f1 >= fine.f1 - 0.15,
        "1 m grid: F1 {} vs {}",
        coarse.f1,
        fine.f1
    );
}
