//! A slice's diameter from its cross-section: a one-sided view's calliper width (the
//! silhouette across the line of sight, which errs a third as much as the visible arc's
//! curvature on an oval stem), and ellipses that share the stem's shape, which bring a
//! circle's or a calliper's reading to the tape diameter.

use super::curve::dist;
use super::Inventory;
use crate::fit::{fit_ellipses_sharing_shape, Circle, Ellipse, Section, STEM_HARMONIC_SD};

/// How far (a fraction of the circle's diameter) a slice's ellipse may put its tape diameter
/// from its circle's. A circle fitted to the arc at the end of an ellipse's axis takes that
/// end's curvature, b²/a or a²/b, off the mean radius by about 3(a − b)/(a + b): 21 % for an
/// a/b of 1.15, the upper end of common stems. A gap wider than that is a bad fit. (0.1 before:
/// on simulated single TLS scans, seeds 11–17, DBH RMSE 1.05 → 0.99 cm, a 43.6 cm stem seen
/// at its long axis' end from −6.2 to −4.0 cm.)
const MAX_ELLIPSE_GAP: f64 = 0.2;

/// What a slice's section says of its diameter ([`section_diameters`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum SectionMeasure {
    /// A tape diameter (m): the circle's, or its ellipse's.
    Tape(f64),
    /// The factor that turns the slice's calliper width into the tape diameter.
    WidthToTape(f64),
}

/// The most a calliper's width is corrected by the stem's fitted shape (a fraction): the
/// widths of an ellipse of a/b = 1.15 lie within 7 % of its tape diameter; a larger factor
/// means a bad fit, and the width is kept as read.
const MAX_WIDTH_CORRECTION: f64 = 0.1;

/// The slices' diameters from their sections: the tape diameters of ellipses that share the
/// stem's shape ([`fit_ellipses_sharing_shape`], held by the stems' prior [`STEM_HARMONIC_SD`]),
/// fitted to the points near the circles of the slices that wrap far enough round the stem
/// (`Inventory::oval_min_arc`); a slice whose ellipse strays from its circle, or that wraps
/// too little, keeps the circle's diameter. One slice's arc hardly shows the shape; the stem's
/// slices together do, as a stem keeps its shape over the curve's metre or two.
///
/// A calliper's slice (`calliper[k]`, one line of sight) keeps its width and gets the factor
/// from that width to the tape: its ellipse's perimeter over π against the ellipse's own width
/// across the line of sight ([`width_to_tape`]). A silhouette's width lies between 2b and 2a
/// and only averages to the tape over directions: a stem seen along its long axis reads short,
/// across it long. On simulated single TLS scans DBH RMSE fell from 0.93 to 0.72 cm (seeds
/// 11–17) and from 1.04 to 0.73 cm (18–22, not used in choosing), the mean bias rising from
/// +0.03 to +0.16 cm: on seeds 11–16 the factors took 72 % of the true ones on stems seen
/// along their long axis, but 24 % on stems seen across it (`long_axis_deg` in the
/// simulator's truth). On clean half views of ellipses (a/b = 1.12, 2–3 mm of noise, 15–30
/// cm radii) they take 90–98 % either way. Since the width is the ellipse's own, held between
/// the silhouette's outermost hits and the beams that missed ([`width_to_tape`]), not the hits'
/// span with half a beam spacing added each side: DBH RMSE 0.72 → 0.66 cm on seeds 11–17 and
/// 0.73 → 0.59 cm on 18–22 (not used in choosing), the mean bias +0.16 → +0.04 cm (every plot
/// within ±0.27), 800 stems/ha (seeds 11–14) 0.79 → 0.70 cm.
pub(super) fn section_diameters(
    sections: &[(Vec<[f64; 2]>, Circle)],
    calliper: &[bool],
    widths: &[f64],
    p: &Inventory,
) -> Vec<SectionMeasure> {
    let mut out: Vec<SectionMeasure> = sections
        .iter()
        .zip(calliper)
        .map(|((_, c), &cal)| {
            if cal {
                SectionMeasure::WidthToTape(1.0)
            } else {
                SectionMeasure::Tape(2.0 * c.r)
            }
        })
        .collect();
    let Some(min_arc) = p.oval_min_arc else {
        return out;
    };
    let wide: Vec<usize> = (0..sections.len())
        .filter(|&k| sections[k].1.arc_coverage >= min_arc)
        .collect();
    // The ellipse's points reach a little beyond the circle's inlier band: its sides lie up
    // to (a − b)/2 off its mean circle.
    let near: Vec<Vec<[f64; 2]>> = wide
        .iter()
        .map(|&k| {
            let (pts, c) = &sections[k];
            let band = p.fit_threshold + 0.08 * c.r;
            pts.iter()
                .filter(|q| (dist(q[0] - c.x, q[1] - c.y) - c.r).abs() <= band)
                .copied()
                .collect()
        })
        .collect();
    let accept = |o: &Ellipse, c: &Circle| {
        let d = 2.0 * c.r;
        (o.tape_diameter() - d).abs() <= MAX_ELLIPSE_GAP * d && o.rmse <= c.rmse.max(1e-4) * 1.5
    };
    // The circles' residuals stand for the points' noise (at least a millimetre).
    let parts: Vec<Section> = wide
        .iter()
        .zip(&near)
        .map(|(&k, pts)| Section {
            points: pts,
            start: &sections[k].1,
            noise: sections[k].1.rmse.max(1e-3),
        })
        .collect();
    if let Ok(fit) = fit_ellipses_sharing_shape(&parts, Some(STEM_HARMONIC_SD)) {
        for ((&k, o), pts) in wide.iter().zip(&fit.ellipses).zip(&near) {
            let Some(o) = o.filter(|o| accept(o, &sections[k].1)) else {
                continue;
            };
            out[k] = if calliper[k] {
                match width_to_tape(&o, pts, widths[k]) {
                    Some(f) if (f - 1.0).abs() <= MAX_WIDTH_CORRECTION => SectionMeasure::WidthToTape(f),
                    _ => continue,
                }
            } else {
                SectionMeasure::Tape(o.tape_diameter())
            };
        }
    }
    out
}

/// The factor from a calliper's width `read` to the tape diameter of the slice's ellipse `o`,
/// held to what the silhouette shows: the line of sight is the mean direction of the hits `pts`
/// seen from the ellipse's centre (a one-sided view faces the scanner); across it, each of the
/// ellipse's sides is kept between the outermost hit on that side and the next beam out, which
/// missed. The width between those sides, times the ellipse's perimeter over π against its own
/// width, is the slice's tape diameter. Where the ellipse's sides fall within the beams, the
/// silhouette's quantisation drops out (a far stem's width read with half a beam spacing added
/// each side errs by up to half a spacing: 18.8 cm at 10.6 m, beams 2.2 cm apart, read 17.7 or
/// 19.9 cm); where they do not, the hits bound it. `None` when the hits have no mean
/// direction.
fn width_to_tape(o: &Ellipse, pts: &[[f64; 2]], read: f64) -> Option<f64> {
    let (m, _) = crate::linalg::mean_direction(pts.iter().map(|q| [q[0] - o.x, q[1] - o.y]))?;
    // Across the line of sight, in the ellipse's axes.
    let (s, c) = o.angle.sin_cos();
    let (along_a, along_b) = (-m[1] * c + m[0] * s, m[1] * s + m[0] * c);
    let half = ((o.a * along_a).powi(2) + (o.b * along_b).powi(2)).sqrt();
    let u = [-m[1], m[0]];
    let mut lateral: Vec<f64> = pts
        .iter()
        .map(|q| (q[0] - o.x) * u[0] + (q[1] - o.y) * u[1])
        .collect();
    lateral.sort_by(f64::total_cmp);
    // Hits closer than the spacing's floor everywhere: the silhouette's edges are its own.
    let spacing = beam_spacing(&lateral).unwrap_or(0.0);
    let (lo, hi) = (lateral[0], lateral[lateral.len() - 1]);
    let width = half.clamp(hi, hi + spacing) - (-half).clamp(lo - spacing, lo);
    (half > 0.0 && read > 0.0).then(|| width * o.tape_diameter() / (2.0 * half) / read)
}

/// The stem's width across the line of sight of a one-sided view (a calliper reading), when the
/// slice shows both edges of the silhouette; `None` otherwise.
///
/// From one side, a circle fitted to the visible arc of a slightly elliptical stem takes the
/// curvature there, between b²/a and a²/b: ±15 % at a/b = 1.1. The silhouette's width lies
/// between 2b and 2a and, over viewing directions, averages to the perimeter over π — the tape
/// diameter (Cauchy's formula for convex sections) — so it errs a third as much. The outermost
/// hits lie on average half a beam spacing inside each edge; the spacing is the median gap
/// between distinct lateral positions of the hits.
pub(super) fn caliper_diameter(pts: &[[f64; 2]], c: [f64; 2], r: f64) -> Option<f64> {
    let band = 0.15 * r + 0.005;
    let near: Vec<[f64; 2]> = pts
        .iter()
        .map(|q| [q[0] - c[0], q[1] - c[1]])
        .filter(|q| (dist(q[0], q[1]) - r).abs() <= band)
        .collect();
    if near.len() < 10 {
        return None;
    }
    // The visible side faces the scanner: the mean direction of the hits. A one-sided view has
    // its hits within about a half circle (a full ring has a resultant near 0).
    let (m, resultant) = crate::linalg::mean_direction(near.iter().copied())?;
    if resultant < 0.45 {
        return None;
    }
    let u = [-m[1], m[0]];
    let mut t: Vec<(f64, f64)> = near
        .iter()
        .map(|q| (q[0] * u[0] + q[1] * u[1], q[0] * m[0] + q[1] * m[1]))
        .collect();
    t.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (lo, hi) = (t[0], t[t.len() - 1]);
    // Both edges seen: the outermost hits lie near the tangent points (little depth), not
    // cut short by an occluder on the front of the arc.
    if lo.1 > 0.45 * r || hi.1 > 0.45 * r {
        return None;
    }
    let lateral: Vec<f64> = t.iter().map(|q| q.0).collect();
    let s = beam_spacing(&lateral)?;
    Some(hi.0 - lo.0 + s)
}

/// The beam spacing across a one-sided view: the median gap between distinct lateral positions
/// of the hits (sorted), gaps under 2 mm being hits of one beam column; `None` with fewer than
/// four gaps.
fn beam_spacing(sorted: &[f64]) -> Option<f64> {
    let mut gaps: Vec<f64> = sorted
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|g| *g > 0.002)
        .collect();
    if gaps.len() < 4 {
        return None;
    }
    let k = gaps.len() / 2;
    Some(*gaps.select_nth_unstable_by(k, f64::total_cmp).1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{fit_circle, CircleFit};

    /// Hits of parallel rays from -y, `spacing` apart, on the near side of an ellipse with
    /// semi-axes a (along x) and b, rotated by `rot`; the first ray at `phase` × spacing.
    fn one_sided(a: f64, b: f64, rot: f64, spacing: f64, phase: f64) -> Vec<[f64; 2]> {
        let (s, c) = rot.sin_cos();
        let mut out = Vec::new();
        let mut t = -1.0 + phase * spacing;
        while t < 1.0 {
            // Ray x = t, coming from y = -inf: nearest intersection with the rotated ellipse.
            let mut best: Option<f64> = None;
            for k in 0..20_000 {
                let th = k as f64 / 20_000.0 * std::f64::consts::TAU;
                let (ex, ey) = (a * th.cos(), b * th.sin());
                let (x, y) = (c * ex - s * ey, s * ex + c * ey);
                if (x - t).abs() < 2e-4 && best.is_none_or(|v| y < v) {
                    best = Some(y);
                }
            }
            if let Some(y) = best {
                for z in 0..3 {
                    // Three rows of the slice share the column.
                    out.push([t, y + 1e-4 * z as f64]);
                }
            }
            t += spacing;
        }
        out
    }

    #[test]
    fn calliper_reads_the_silhouette_of_a_one_sided_view() {
        // A circle: the width is its diameter, within a fraction of the beam spacing.
        let pts = one_sided(0.15, 0.15, 0.0, 0.006, 0.37);
        let d = caliper_diameter(&pts, [0.0, 0.0], 0.15).unwrap();
        assert!((d - 0.30).abs() < 0.003, "{d}");
        // An ellipse seen end-on (along its long axis): the arc's curvature says b²/a, the
        // silhouette 2b; the tape diameter lies between 2b and 2a.
        let (a, b): (f64, f64) = (0.165, 0.15);
        // Ramanujan's perimeter over π.
        let tape = 3.0 * (a + b) - ((3.0 * a + b) * (a + 3.0 * b)).sqrt();
        let pts = one_sided(b, a, 0.0, 0.006, 0.5);
        // The arc's circle: curvature radius b²/a, centred that far behind the near vertex.
        let d = caliper_diameter(&pts, [0.0, -a + b * b / a], b * b / a).unwrap();
        assert!((d - 2.0 * b).abs() < 0.004, "{d}");
        assert!(
            (d - tape).abs() < (2.0 * b * b / a - tape).abs() / 2.0,
            "{d} vs tape {tape}"
        );
        // A full ring (several viewpoints) and too few points: no calliper reading.
        let ring: Vec<[f64; 2]> = (0..60)
            .map(|k| {
                let t = k as f64 * 0.1047;
                [0.15 * t.cos(), 0.15 * t.sin()]
            })
            .collect();
        assert!(caliper_diameter(&ring, [0.0, 0.0], 0.15).is_none());
        assert!(caliper_diameter(&pts[..6], [0.0, 0.0], 0.15).is_none());
        // An edge hidden by an occluder in front: the outermost hit is not at the tangent.
        let cut: Vec<[f64; 2]> = one_sided(0.15, 0.15, 0.0, 0.006, 0.0)
            .into_iter()
            .filter(|q| q[0] < 0.09)
            .collect();
        assert!(caliper_diameter(&cut, [0.0, 0.0], 0.15).is_none());
    }

    /// The near half of an ellipse of semi-axes `a`, `b` (long axis at `rot`) seen from −y,
    /// with 2 mm of range noise: 20 sections and the silhouette's width across the view.
    fn half_views(a: f64, b: f64, rot: f64, seed: u64) -> (Vec<(Vec<[f64; 2]>, Circle)>, f64) {
        let mut rng = crate::rng::Stream::new(seed);
        let (sr, cr) = rot.sin_cos();
        let rim: Vec<[f64; 2]> = (0..2000)
            .filter_map(|i| {
                let t = i as f64 / 2000.0 * std::f64::consts::TAU;
                let (x, y) = (a * t.cos(), b * t.sin());
                let (nx, ny) = (t.cos() / a, t.sin() / b);
                // Facing the scanner at −y: the outward normal points to it.
                (sr * nx + cr * ny < 0.0).then_some([cr * x - sr * y, sr * x + cr * y])
            })
            .collect();
        let width = rim.iter().map(|q| q[0]).fold(f64::MIN, f64::max)
            - rim.iter().map(|q| q[0]).fold(f64::MAX, f64::min);
        let sections = (0..20)
            .map(|_| {
                let pts: Vec<[f64; 2]> = rim
                    .iter()
                    .step_by(4)
                    // Range noise: along the line of sight, which leaves the silhouette sharp.
                    .map(|q| [q[0], q[1] + 0.002 * rng.normal()])
                    .collect();
                let circle = fit_circle(&pts, &CircleFit::Geometric).unwrap();
                (pts, circle)
            })
            .collect();
        (sections, width)
    }

    #[test]
    fn a_far_stems_width_is_not_left_to_the_beam_grid() {
        // 18.8 cm seen through beams 2.2 cm apart (a far stem, a coarse scan): the silhouette
        // spans 7 or 8 spacings by where the grid falls; half a spacing added each side reads
        // 17.7 or 19.9 cm. The section's shape, held between the hits and the beams that
        // missed, reads the stem.
        let (r, sp) = (0.094, 0.022);
        let o = Ellipse {
            x: 0.0,
            y: 0.0,
            a: r,
            b: r,
            angle: 0.0,
            rmse: 0.001,
            n: 0,
        };
        let mut worst_read: f64 = 0.0;
        for phase in [0.0, 0.004, 0.009, 0.013, 0.018] {
            // Three beam rows a slice, seen from −y.
            let pts: Vec<[f64; 2]> = (-10..=10)
                .map(|k| phase + k as f64 * sp)
                .filter(|x| x.abs() < r)
                .flat_map(|x| (0..3).map(move |_| [x, -(r * r - x * x).sqrt()]))
                .collect();
            let (lo, hi) = (pts[0][0], pts[pts.len() - 1][0]);
            let read = hi - lo + sp;
            worst_read = worst_read.max((read - 2.0 * r).abs());
            let f = width_to_tape(&o, &pts, read).unwrap();
            assert!(
                (read * f - 2.0 * r).abs() < 1e-9,
                "phase {phase}: {} vs {}",
                read * f,
                2.0 * r
            );
        }
        assert!(worst_read > 0.008, "{worst_read}");
    }

    #[test]
    fn a_calliper_width_is_brought_to_the_tape_by_the_stem_shape() {
        // a/b = 1.12: seen along its long axis the silhouette is 2b, 5.5 % under the tape;
        // across it, 2a, 5.8 % over. The half arcs' shape takes most of either back.
        let (a, b) = (0.1585, 0.1415);
        let tape = crate::fit::ellipse_tape(a, b);
        for (rot, short) in [(std::f64::consts::FRAC_PI_2, true), (0.0, false)] {
            let (sections, width) = half_views(a, b, rot, 3);
            assert_eq!(width < tape, short, "{width} vs tape {tape}");
            assert!((width - tape).abs() > 0.05 * tape);
            let widths = vec![width; sections.len()];
            for m in section_diameters(&sections, &vec![true; sections.len()], &widths, &Inventory::tls()) {
                let SectionMeasure::WidthToTape(f) = m else {
                    panic!("a calliper's slice gets a factor, not {m:?}");
                };
                let d = width * f;
                assert!(
                    (d - tape).abs() < 0.35 * (width - tape).abs(),
                    "{d} vs width {width}, tape {tape}"
                );
            }
        }
        // A round stem's width stays as read.
        let (sections, width) = half_views(0.15, 0.15, 0.3, 4);
        let widths = vec![width; sections.len()];
        for m in section_diameters(&sections, &vec![true; sections.len()], &widths, &Inventory::tls()) {
            let SectionMeasure::WidthToTape(f) = m else {
                panic!("{m:?}");
            };
            assert!((f - 1.0).abs() < 0.01, "{f} (width {width})");
        }
    }

    #[test]
    fn ellipses_measure_a_stem_seen_at_the_end_of_its_long_axis() {
        // A stem of a/b 1.14 seen from +x, along its long axis: each slice's 120° arc has the
        // curvature of the axis' end, b²/a, a circle's diameter 16 % under the tape's.
        let (a, b) = (0.2131, 0.1869);
        let tape = crate::fit::ellipse_tape(a, b);
        let mut rng = crate::rng::Stream::new(7);
        let sections: Vec<(Vec<[f64; 2]>, Circle)> = (0..20)
            .map(|k| {
                let c = [0.01 * (k as f64 * 0.7).sin(), 0.004 * k as f64];
                let pts: Vec<[f64; 2]> = (0..150)
                    .map(|i| {
                        let t = (i as f64 / 149.0 - 0.5) * 120f64.to_radians();
                        // 2 mm of radial noise.
                        let (x, y) = (a * t.cos(), b * t.sin());
                        let s = 1.0 + 0.002 * rng.normal() / x.hypot(y);
                        [c[0] + x * s, c[1] + y * s]
                    })
                    .collect();
                let circle = fit_circle(&pts, &CircleFit::Geometric).unwrap();
                (pts, circle)
            })
            .collect();
        let circles: Vec<f64> = sections.iter().map(|(_, c)| 2.0 * c.r).collect();
        assert!(circles.iter().all(|d| (tape - d) / d > 0.12), "{circles:?}");
        let none = vec![f64::NAN; sections.len()];
        let ds: Vec<f64> =
            section_diameters(&sections, &vec![false; sections.len()], &none, &Inventory::tls())
                .into_iter()
                .map(|m| match m {
                    SectionMeasure::Tape(d) => d,
                    SectionMeasure::WidthToTape(_) => unreachable!("no calliper's slice"),
                })
                .collect();
        for (d, dc) in ds.iter().zip(&circles) {
            assert!(
                (d - tape).abs() < 0.5 * (dc - tape).abs(),
                "{d} vs circle {dc}, tape {tape}"
            );
        }
    }
}
