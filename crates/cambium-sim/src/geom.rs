//! Small vector helpers on `[f64; 3]` and the primitives rays are cast against.
//!
//! Solids are elliptical cone frusta (stems, branches, poles, people, dead wood are stacks of
//! them); porous volumes (crowns, shrubs) are ellipsoids or vertical cones in which a ray is
//! stopped after a free path drawn from an exponential law (Beer–Lambert with extinction
//! coefficient `k` per metre).

pub type V3 = [f64; 3];

#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
pub fn normalize(a: V3) -> V3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}
#[inline]
pub fn at(o: V3, d: V3, t: f64) -> V3 {
    [o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t]
}

/// Two unit vectors perpendicular to `w` and to each other.
pub fn basis(w: V3) -> (V3, V3) {
    let helper = if w[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let u = normalize(cross(helper, w));
    let v = cross(w, u);
    (u, v)
}

/// A ray with a unit direction.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub o: V3,
    pub d: V3,
    /// Emission time (s), for moving objects.
    pub time: f64,
}

/// An elliptical cone frustum: axis from `c0` along unit `w` for `len` metres; semi-axis
/// `a0` (at the base) → `a1` (at the top) along `u`, and `a / e` along `v`.
#[derive(Clone, Copy, Debug)]
pub struct Frustum {
    pub c0: V3,
    pub w: V3,
    pub u: V3,
    pub v: V3,
    pub len: f64,
    pub a0: f64,
    pub a1: f64,
    /// Ellipticity `a / b` ≥ 1 (1 is circular).
    pub e: f64,
}

impl Frustum {
    /// A frustum from `p0` to `p1` with radii `r0`, `r1`, ellipticity `e`, the long axis turned
    /// by `psi` radians about the axis.
    pub fn new(p0: V3, p1: V3, r0: f64, r1: f64, e: f64, psi: f64) -> Frustum {
        let axis = sub(p1, p0);
        let len = norm(axis);
        let w = normalize(axis);
        let (bu, bv) = basis(w);
        let (s, c) = psi.sin_cos();
        let u = add(scale(bu, c), scale(bv, s));
        let v = cross(w, u);
        Frustum {
            c0: p0,
            w,
            u,
            v,
            len,
            a0: r0,
            a1: r1,
            e: e.max(1.0),
        }
    }

    /// Nearest intersection with `t > t_min`, and the outward normal there.
    pub fn intersect(&self, o: V3, d: V3, t_min: f64) -> Option<(f64, V3)> {
        let rel = sub(o, self.c0);
        let (ou, ov, ow) = (dot(rel, self.u), dot(rel, self.v) * self.e, dot(rel, self.w));
        let (du, dv, dw) = (dot(d, self.u), dot(d, self.v) * self.e, dot(d, self.w));
        let s = (self.a1 - self.a0) / self.len;
        let ra = self.a0 + s * ow;
        let rb = s * dw;
        let qa = du * du + dv * dv - rb * rb;
        let qb = 2.0 * (ou * du + ov * dv - ra * rb);
        let qc = ou * ou + ov * ov - ra * ra;
        let roots = solve_quadratic(qa, qb, qc)?;
        for t in roots {
            if t <= t_min {
                continue;
            }
            let wz = ow + t * dw;
            if wz < 0.0 || wz > self.len {
                continue;
            }
            let r = ra + rb * t;
            if r <= 0.0 {
                continue;
            }
            let pu = ou + t * du;
            let pv = ov + t * dv;
            // Gradient of u² + (e v)² - (a0 + s w)² in the unscaled frame.
            let n = add(
                add(scale(self.u, pu), scale(self.v, pv * self.e)),
                scale(self.w, -r * s),
            );
            return Some((t, normalize(n)));
        }
        None
    }

    /// Axis-aligned bounds.
    pub fn aabb(&self) -> (V3, V3) {
        let p1 = at(self.c0, self.w, self.len);
        let r = self.a0.max(self.a1);
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for k in 0..3 {
            lo[k] = self.c0[k].min(p1[k]) - r;
            hi[k] = self.c0[k].max(p1[k]) + r;
        }
        (lo, hi)
    }

    /// Mean diameter (m) at the axial position of point `p` (for per-point truth).
    pub fn diameter_at(&self, p: V3) -> f64 {
        let w = dot(sub(p, self.c0), self.w).clamp(0.0, self.len);
        let a = self.a0 + (self.a1 - self.a0) * w / self.len;
        ellipse_perimeter(a, a / self.e) / std::f64::consts::PI
    }
}

/// Frusta stacked along one straight axis (a stem): a ray is first tested against the stack's
/// bounding cylinder, then only against the few segments its axial span crosses.
#[derive(Clone, Debug)]
pub struct Stack {
    bound: Frustum,
    /// Axial start of each segment (relative to `bound.c0`), increasing.
    starts: Vec<f64>,
    segments: Vec<Frustum>,
}

impl Stack {
    /// Segments must share one axis (same `w`) and be given bottom to top.
    pub fn new(segments: Vec<Frustum>) -> Stack {
        assert!(!segments.is_empty());
        let first = segments[0];
        let last = segments[segments.len() - 1];
        let top = at(last.c0, last.w, last.len);
        let r = segments.iter().fold(0.0f64, |m, s| m.max(s.a0).max(s.a1)) * 1.0001;
        let bound = Frustum::new(first.c0, top, r, r, 1.0, 0.0);
        let starts = segments
            .iter()
            .map(|s| dot(sub(s.c0, first.c0), bound.w))
            .collect();
        Stack {
            bound,
            starts,
            segments,
        }
    }

    pub fn segments(&self) -> &[Frustum] {
        &self.segments
    }

    pub fn aabb(&self) -> (V3, V3) {
        self.bound.aabb()
    }

    pub fn intersect(&self, o: V3, d: V3, t_min: f64) -> Option<(f64, V3, usize)> {
        let b = &self.bound;
        let rel = sub(o, b.c0);
        let (ou, ov, ow) = (dot(rel, b.u), dot(rel, b.v), dot(rel, b.w));
        let (du, dv, dw) = (dot(d, b.u), dot(d, b.v), dot(d, b.w));
        let r = b.a0;
        // Interval of t inside the infinite bounding cylinder.
        let qa = du * du + dv * dv;
        let (ta, tb) = if qa < 1e-18 {
            if ou * ou + ov * ov > r * r {
                return None;
            }
            (t_min, f64::INFINITY)
        } else {
            let [t0, t1] = solve_quadratic(qa, 2.0 * (ou * du + ov * dv), ou * ou + ov * ov - r * r)?;
            (t0.max(t_min), t1)
        };
        if tb <= ta {
            return None;
        }
        let (w0, w1) = if tb.is_finite() {
            let (x, y) = (ow + ta * dw, ow + tb * dw);
            (x.min(y), x.max(y))
        } else if dw > 0.0 {
            (ow + ta * dw, f64::INFINITY)
        } else {
            (f64::NEG_INFINITY, ow + ta * dw)
        };
        if w1 < 0.0 || w0 > b.len {
            return None;
        }
        let first = self.starts.partition_point(|&s| s <= w0).saturating_sub(1);
        let mut best: Option<(f64, V3, usize)> = None;
        for k in first..self.segments.len() {
            if self.starts[k] > w1 {
                break;
            }
            if let Some((t, n)) = self.segments[k].intersect(o, d, t_min) {
                if best.is_none_or(|(bt, _, _)| t < bt) {
                    best = Some((t, n, k));
                }
            }
        }
        best
    }
}

/// Roots of `a t² + b t + c = 0` in increasing order (a degenerate linear equation gives one).
pub fn solve_quadratic(a: f64, b: f64, c: f64) -> Option<[f64; 2]> {
    if a.abs() < 1e-14 {
        if b.abs() < 1e-14 {
            return None;
        }
        let t = -c / b;
        return Some([t, t]);
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    // Numerically stable form.
    let q = -0.5 * (b + b.signum() * sq);
    let (t0, t1) = if q != 0.0 { (q / a, c / q) } else { (0.0, 0.0) };
    Some(if t0 < t1 { [t0, t1] } else { [t1, t0] })
}

/// Ramanujan's second approximation of an ellipse's perimeter (relative error < 1e-9 for the
/// ellipticities of stems).
pub fn ellipse_perimeter(a: f64, b: f64) -> f64 {
    let h = ((a - b) / (a + b)).powi(2);
    std::f64::consts::PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()))
}

/// A porous volume's shape.
#[derive(Clone, Copy, Debug)]
pub enum VolumeShape {
    /// Axis-aligned ellipsoid: centre and semi-axes.
    Ellipsoid { c: V3, r: V3 },
    /// Vertical cone, apex up: base centre, base radius, height.
    Cone { base: V3, radius: f64, height: f64 },
}

impl VolumeShape {
    /// The `[t_in, t_out]` interval of the ray inside the volume, clipped to `t > t_min`.
    pub fn span(&self, o: V3, d: V3, t_min: f64) -> Option<(f64, f64)> {
        let (t0, t1) = match *self {
            VolumeShape::Ellipsoid { c, r } => {
                let oo = [(o[0] - c[0]) / r[0], (o[1] - c[1]) / r[1], (o[2] - c[2]) / r[2]];
                let dd = [d[0] / r[0], d[1] / r[1], d[2] / r[2]];
                let [t0, t1] = solve_quadratic(dot(dd, dd), 2.0 * dot(oo, dd), dot(oo, oo) - 1.0)?;
                (t0, t1)
            }
            VolumeShape::Cone { base, radius, height } => cone_span(o, d, base, radius, height)?,
        };
        let t0 = t0.max(t_min);
        (t1 > t0).then_some((t0, t1))
    }

    pub fn aabb(&self) -> (V3, V3) {
        match *self {
            VolumeShape::Ellipsoid { c, r } => (sub(c, r), add(c, r)),
            VolumeShape::Cone { base, radius, height } => (
                [base[0] - radius, base[1] - radius, base[2]],
                [base[0] + radius, base[1] + radius, base[2] + height],
            ),
        }
    }
}

/// Interval inside a solid vertical cone (apex at `base.z + height`), including its base disc.
fn cone_span(o: V3, d: V3, base: V3, radius: f64, height: f64) -> Option<(f64, f64)> {
    let k = radius / height;
    let apex_z = base[2] + height;
    let (ox, oy, oz) = (o[0] - base[0], o[1] - base[1], o[2] - apex_z);
    // x² + y² = k² z² with z ≤ 0 (below the apex).
    let a = d[0] * d[0] + d[1] * d[1] - k * k * d[2] * d[2];
    let b = 2.0 * (ox * d[0] + oy * d[1] - k * k * oz * d[2]);
    let c = ox * ox + oy * oy - k * k * oz * oz;
    let inside = |t: f64| {
        let z = oz + t * d[2];
        let x = ox + t * d[0];
        let y = oy + t * d[1];
        z <= 1e-12 && z >= -height - 1e-12 && x * x + y * y <= k * k * z * z + 1e-12
    };
    let mut ts: Vec<f64> = Vec::with_capacity(4);
    if let Some([t0, t1]) = solve_quadratic(a, b, c) {
        ts.push(t0);
        ts.push(t1);
    }
    if d[2].abs() > 1e-14 {
        ts.push((-height - oz) / d[2]);
    }
    let mut hits: Vec<f64> = ts.into_iter().filter(|&t| inside(t)).collect();
    hits.sort_by(f64::total_cmp);
    if hits.len() < 2 {
        return None;
    }
    Some((hits[0], hits[hits.len() - 1]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frustum_cylinder_hit_distance() {
        let f = Frustum::new([0.0, 0.0, 0.0], [0.0, 0.0, 10.0], 0.5, 0.5, 1.0, 0.0);
        let (t, n) = f.intersect([-5.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.0).unwrap();
        assert!((t - 4.5).abs() < 1e-12);
        assert!((n[0] + 1.0).abs() < 1e-12);
        // Above the top: miss.
        assert!(f.intersect([-5.0, 0.0, 11.0], [1.0, 0.0, 0.0], 0.0).is_none());
        // Off-centre chord.
        let (t, _) = f.intersect([-5.0, 0.3, 1.0], [1.0, 0.0, 0.0], 0.0).unwrap();
        assert!((t - (5.0 - (0.25f64 - 0.09).sqrt())).abs() < 1e-12);
    }

    #[test]
    fn elliptical_cone() {
        // Semi-axis 1 along x, 0.5 along y, at the base; 0 at the top (height 2).
        let f = Frustum::new([0.0, 0.0, 0.0], [0.0, 0.0, 2.0], 1.0, 0.0, 2.0, 0.0);
        let axis_u = f.u;
        // A ray along u at mid-height hits at semi-axis 0.5.
        let o = add(scale(axis_u, -3.0), [0.0, 0.0, 1.0]);
        let (t, _) = f.intersect(o, axis_u, 0.0).unwrap();
        assert!((t - 2.5).abs() < 1e-9, "{t}");
        let (t, _) = f
            .intersect(add(scale(f.v, -3.0), [0.0, 0.0, 1.0]), f.v, 0.0)
            .unwrap();
        assert!((t - 2.75).abs() < 1e-9, "{t}");
    }

    #[test]
    fn volumes() {
        let e = VolumeShape::Ellipsoid {
            c: [0.0, 0.0, 5.0],
            r: [2.0, 2.0, 3.0],
        };
        let (a, b) = e.span([-10.0, 0.0, 5.0], [1.0, 0.0, 0.0], 0.0).unwrap();
        assert!((a - 8.0).abs() < 1e-12 && (b - 12.0).abs() < 1e-12);
        let c = VolumeShape::Cone {
            base: [0.0, 0.0, 0.0],
            radius: 1.0,
            height: 2.0,
        };
        let (a, b) = c.span([-5.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.0).unwrap();
        assert!((a - 4.5).abs() < 1e-9 && (b - 5.5).abs() < 1e-9, "{a} {b}");
        let (a, b) = c.span([0.0, 0.0, 10.0], [0.0, 0.0, -1.0], 0.0).unwrap();
        assert!((a - 8.0).abs() < 1e-9 && (b - 10.0).abs() < 1e-9, "{a} {b}");
        assert!(c.span([-5.0, 0.0, 3.0], [1.0, 0.0, 0.0], 0.0).is_none());
    }

    #[test]
    fn perimeter_of_circle() {
        assert!((ellipse_perimeter(1.0, 1.0) - 2.0 * std::f64::consts::PI).abs() < 1e-12);
        // a=2, b=1: 9.688448220547675
        assert!((ellipse_perimeter(2.0, 1.0) - 9.688448220547675).abs() < 1e-6);
    }
}
