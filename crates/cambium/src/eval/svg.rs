//! Two plots of an evaluation as SVG: estimated against reference DBH with the 1:1 line, and the
//! stem map (reference, detected, matches).

use super::Report;
use crate::io::table::TreeRow;
use std::fmt::Write;

fn frame(title: &str, xl: &str, yl: &str) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="520" height="520" viewBox="0 0 520 520" font-family="sans-serif" font-size="12">
<rect width="520" height="520" fill="white"/>
<text x="260" y="22" text-anchor="middle" font-size="15">{title}</text>
<text x="260" y="510" text-anchor="middle">{xl}</text>
<text x="14" y="260" text-anchor="middle" transform="rotate(-90 14 260)">{yl}</text>
<rect x="60" y="40" width="420" height="420" fill="none" stroke="#444"/>
"##
    );
    s
}

/// Estimated vs reference DBH (cm).
pub fn dbh_scatter(det: &[TreeRow], refr: &[TreeRow], r: &Report) -> String {
    let pts: Vec<(f64, f64)> = r
        .pairs
        .iter()
        .filter_map(|p| Some((refr[p.reference].dbh_m? * 100.0, det[p.detected].dbh_m? * 100.0)))
        .collect();
    let max = pts.iter().fold(10.0f64, |m, p| m.max(p.0).max(p.1)) * 1.05;
    let sc = |v: f64| 420.0 * v / max;
    let mut s = frame(
        &format!(
            "DBH: RMSE {:.2} cm, bias {:+.2} cm, n = {}",
            r.dbh.rmse * 100.0,
            r.dbh.bias * 100.0,
            r.dbh.n
        ),
        "reference DBH (cm)",
        "estimated DBH (cm)",
    );
    let _ = writeln!(
        s,
        r##"<line x1="60" y1="460" x2="480" y2="40" stroke="#999" stroke-dasharray="5,4"/>"##
    );
    for k in 0..=5 {
        let v = max * k as f64 / 5.0;
        let _ = writeln!(
            s,
            r##"<text x="{:.1}" y="476" text-anchor="middle">{v:.0}</text><text x="54" y="{:.1}" text-anchor="end">{v:.0}</text>"##,
            60.0 + sc(v),
            464.0 - sc(v)
        );
    }
    for (a, b) in pts {
        let _ = writeln!(
            s,
            r##"<circle cx="{:.1}" cy="{:.1}" r="3" fill="#1f77b4" fill-opacity="0.7"/>"##,
            60.0 + sc(a),
            460.0 - sc(b)
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Stem map: reference trees as grey circles sized by DBH, detected as blue dots, matches as
/// lines, misses in red.
pub fn stem_map(det: &[TreeRow], refr: &[TreeRow], r: &Report) -> String {
    let all = det.iter().chain(refr);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for t in all {
        x0 = x0.min(t.x);
        y0 = y0.min(t.y);
        x1 = x1.max(t.x);
        y1 = y1.max(t.y);
    }
    let span = (x1 - x0).max(y1 - y0).max(1.0) * 1.05;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let px = |x: f64| 270.0 + 420.0 * (x - cx) / span;
    let py = |y: f64| 250.0 - 420.0 * (y - cy) / span;
    let mut s = frame(
        &format!(
            "stems: precision {:.2}, recall {:.2}, F1 {:.2}",
            r.precision, r.recall, r.f1
        ),
        &format!("x (span {span:.0} m)"),
        "y",
    );
    let matched_ref: std::collections::HashSet<usize> = r.pairs.iter().map(|p| p.reference).collect();
    for (i, t) in refr.iter().enumerate() {
        let rad = (t.dbh_m.unwrap_or(0.2) * 420.0 / span * 3.0).max(2.0);
        let col = if matched_ref.contains(&i) {
            "#999"
        } else {
            "#d62728"
        };
        let _ = writeln!(
            s,
            r##"<circle cx="{:.1}" cy="{:.1}" r="{rad:.1}" fill="none" stroke="{col}"/>"##,
            px(t.x),
            py(t.y)
        );
    }
    for p in &r.pairs {
        let (a, b) = (&det[p.detected], &refr[p.reference]);
        let _ = writeln!(
            s,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#2ca02c"/>"##,
            px(a.x),
            py(a.y),
            px(b.x),
            py(b.y)
        );
    }
    for t in det {
        let _ = writeln!(
            s,
            r##"<circle cx="{:.1}" cy="{:.1}" r="2" fill="#1f77b4"/>"##,
            px(t.x),
            py(t.y)
        );
    }
    s.push_str("</svg>\n");
    s
}
