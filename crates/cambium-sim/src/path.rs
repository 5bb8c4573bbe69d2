//! Trajectories: a smooth path through waypoints walked at constant speed, and the "SLAM
//! estimate" of it, which carries a smooth, bounded position and heading error.

use crate::rng::SceneRng;
use rand::Rng;
use serde::Serialize;

/// A pose in the scene's frame: position (m) and heading (rad, counter-clockwise from +x).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Pose {
    pub time: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

/// A path sampled densely along a Catmull–Rom spline through the waypoints.
#[derive(Clone, Debug)]
pub struct Path {
    pts: Vec<[f64; 2]>,
    /// Cumulative arc length at each sample.
    s: Vec<f64>,
    pub speed: f64,
}

impl Path {
    pub fn new(waypoints: &[[f64; 2]], closed: bool, speed: f64) -> Path {
        assert!(waypoints.len() >= 2 && speed > 0.0);
        let n = waypoints.len();
        let get = |i: isize| -> [f64; 2] {
            if closed {
                waypoints[i.rem_euclid(n as isize) as usize]
            } else {
                waypoints[i.clamp(0, n as isize - 1) as usize]
            }
        };
        let segs = if closed { n } else { n - 1 };
        let mut pts = Vec::new();
        for i in 0..segs as isize {
            let (p0, p1, p2, p3) = (get(i - 1), get(i), get(i + 1), get(i + 2));
            for k in 0..50 {
                let t = k as f64 / 50.0;
                let (t2, t3) = (t * t, t * t * t);
                let f = |a: f64, b: f64, c: f64, d: f64| {
                    0.5 * (2.0 * b
                        + (-a + c) * t
                        + (2.0 * a - 5.0 * b + 4.0 * c - d) * t2
                        + (-a + 3.0 * b - 3.0 * c + d) * t3)
                };
                pts.push([f(p0[0], p1[0], p2[0], p3[0]), f(p0[1], p1[1], p2[1], p3[1])]);
            }
        }
        pts.push(if closed { waypoints[0] } else { waypoints[n - 1] });
        let mut s = vec![0.0];
        for w in pts.windows(2) {
            s.push(s.last().unwrap() + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
        }
        Path { pts, s, speed }
    }

    pub fn length(&self) -> f64 {
        *self.s.last().unwrap()
    }

    pub fn duration(&self) -> f64 {
        self.length() / self.speed
    }

    /// Position and heading at time `t` (clamped to the path).
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        let d = (t * self.speed).clamp(0.0, self.length());
        let k = self.s.partition_point(|&v| v <= d).clamp(1, self.s.len() - 1);
        let (a, b) = (self.pts[k - 1], self.pts[k]);
        let seg = self.s[k] - self.s[k - 1];
        let f = if seg > 0.0 { (d - self.s[k - 1]) / seg } else { 0.0 };
        let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
        (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), yaw)
    }

    /// Distance from a point to the path (m).
    pub fn distance_to(&self, x: f64, y: f64) -> f64 {
        self.pts
            .windows(2)
            .map(|w| seg_dist([x, y], w[0], w[1]))
            .fold(f64::INFINITY, f64::min)
    }
}

fn seg_dist(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// A smooth error signal bounded by `amplitude`: a sum of slow sines with random periods
/// (`period_s` ± 50 %) and phases, whose amplitudes add up to `amplitude`.
#[derive(Clone, Debug)]
pub struct Drift {
    terms: Vec<(f64, f64, f64)>,
}

impl Drift {
    pub fn new(rng: &mut SceneRng, amplitude: f64, period_s: f64) -> Drift {
        let w: Vec<f64> = (0..3).map(|_| 0.3 + rng.random::<f64>()).collect();
        let sum: f64 = w.iter().sum();
        let terms = w
            .iter()
            .map(|wi| {
                let period = period_s * (0.5 + rng.random::<f64>());
                (
                    amplitude * wi / sum,
                    std::f64::consts::TAU / period,
                    rng.random::<f64>() * std::f64::consts::TAU,
                )
            })
            .collect();
        Drift { terms }
    }

    pub fn at(&self, t: f64) -> f64 {
        self.terms.iter().map(|(a, w, p)| a * (w * t + p).sin()).sum()
    }
}

/// The estimated pose = true pose + drift (x, y, z, yaw).
#[derive(Clone, Debug)]
pub struct PoseError {
    pub x: Drift,
    pub y: Drift,
    pub z: Drift,
    pub yaw: Drift,
}

impl PoseError {
    /// Horizontal error bounded by `position_m` (each axis by position_m / √2), heading by
    /// `heading_deg`; errors vary over about `period_s`.
    pub fn new(rng: &mut SceneRng, position_m: f64, heading_deg: f64, period_s: f64) -> PoseError {
        let axis = position_m / std::f64::consts::SQRT_2;
        PoseError {
            x: Drift::new(rng, axis, period_s),
            y: Drift::new(rng, axis, period_s),
            z: Drift::new(rng, 0.3 * axis, period_s),
            yaw: Drift::new(rng, heading_deg.to_radians(), period_s),
        }
    }

    pub fn apply(&self, p: &Pose) -> Pose {
        Pose {
            time: p.time,
            x: p.x + self.x.at(p.time),
            y: p.y + self.y.at(p.time),
            z: p.z + self.z.at(p.time),
            yaw: p.yaw + self.yaw.at(p.time),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_loop_returns_home() {
        let p = Path::new(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]], true, 1.0);
        assert!(p.length() > 35.0 && p.length() < 45.0);
        let (x, y, _) = p.at(p.duration());
        assert!(x.abs() < 1e-9 && y.abs() < 1e-9);
        assert!(p.distance_to(5.0, 5.0) > 3.0);
    }

    #[test]
    fn drift_is_bounded() {
        let mut rng = crate::rng::scene_rng(1, 0);
        let d = Drift::new(&mut rng, 0.2, 30.0);
        let max = (0..10000)
            .map(|i| d.at(i as f64 * 0.05).abs())
            .fold(0.0, f64::max);
        assert!(max <= 0.2 + 1e-12 && max > 0.05);
    }
}
