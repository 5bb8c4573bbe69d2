//! cambium's default stem-map matcher: geometric consistency of stem pairs, then consensus.
//!
//! 1. Anchor pairs: pairs among the thickest local stems (the ones an airborne map most likely
//!    holds), 3–30 m apart.
//! 2. Hypotheses: each anchor pair (i, j) against every global pair (k, l) at the same distance
//!    (within `pair_tol_m`, which absorbs lean: stems are mapped at DBH, treetops at the top)
//!    with compatible DBH gives one rigid transform. A prior restricts k to where the stem can
//!    be and the transform's origin to the prior's circle; a heading prior restricts the angle.
//! 3. Each hypothesis that places enough other thick stems near global ones (a bitmap test)
//!    gets a quick score from a grid of the distance to, and the DBH of, the nearest global
//!    stem; the best `top_k` get the full score: a log-likelihood ratio, aligned against random,
//!    of each local stem's best global counterpart within `inlier_m` (position: Rayleigh(σ)
//!    against the nearest-neighbour law; DBH: N(Δdbh; σ_dbh) against the map's own DBH
//!    distribution, so that thick stems on thick stems count for more where thick stems are
//!    rare), less a penalty for each global stem in the local footprint left unexplained.
//! 4. The best few distinct hypotheses are refined (one-to-one matching and Kabsch weighted by
//!    each match's posterior probability, iterated, the best-scoring step kept) and rescored.
//!    The best is accepted when it matches at least `min_matched` stems and the best
//!    *different* solution (more than `distinct_m` or `distinct_deg` away) scores `min_margin`
//!    less (in log-likelihood; less margin for a best scoring beyond what chance alignments
//!    reach, `margin_relief`): a plot whose few stems fit in several places gets
//!    `no_solution` rather than a confident wrong answer.

use super::{dbh_code, kabsch, GlobalMap, MatchPair, NearGrid, Prior, Rigid, Solution, Stem, DBH_UNKNOWN};
use crate::index::KdTree;
use rayon::prelude::*;

#[derive(Clone, Debug, PartialEq)]
pub struct Consensus {
    /// Spread of a local stem's position about its global one (m): lean (a 25 m tree leaning
    /// 2° puts its top 0.9 m from its DBH position) plus treetop error (0.7).
    pub sigma_m: f64,
    /// A local stem matches a global one within this distance (m) (2.0).
    pub inlier_m: f64,
    /// Pair distances agree within this (m) (1.5).
    pub pair_tol_m: f64,
    /// DBH error of the global map plus the local one (m): DBH predicted from height is off by
    /// ~7 cm (0.08).
    pub dbh_sd_m: f64,
    /// Pairs whose DBH differ by more than this many `dbh_sd_m` are not hypotheses (3).
    pub dbh_gate: f64,
    /// Without a prior the search covers the whole map: tighter tolerances (1.2 m, 2 sd) keep
    /// it under 2 s on 120 000 trees (with 10 anchors), at the cost of some plots.
    pub pair_tol_free_m: f64,
    pub dbh_gate_free: f64,
    /// The thickest this-many local stems form the anchor pairs (10; 14 with a prior). Without
    /// a prior, 8 anchors solve 72 % of our test plots in 1.1 s, 10 solve 80 % in 1.9 s: the
    /// more anchors, the likelier a pair of them is in the airborne map.
    pub anchor_stems: usize,
    pub anchor_stems_with_prior: usize,
    pub min_pair_m: f64,
    pub max_pair_m: f64,
    /// Fewest matched stems of an accepted solution (5).
    pub min_matched: usize,
    /// The best solution must score at least this much more than the best different one (5):
    /// scores are log-likelihood ratios, so this asks the best to be e⁵ ≈ 150 times likelier.
    /// (On 150 simulated plots without a prior over 400 ha, 4 let one wrong answer through.)
    pub min_margin: f64,
    /// A wrong answer needs a chance alignment to outscore everything else: over a 400 ha search
    /// the best chance alignment (the rival of a right answer) scores 9.1 in the median of 326
    /// simulated plots, 11.8 at the 90th percentile, 12.6 at the 95th. Each nat the best scores
    /// above `margin_relief.0` (12) lowers the margin needed by `margin_relief.1` (0.5), down to
    /// `margin_relief.2` (2.5): a best that chance seldom reaches, with a rival close behind, is
    /// the truth; a weak best is as likely the luckiest chance. (On 360 such plots: 313 right
    /// and none wrong, against 309 with the fixed margin; from 10 instead of 12, 316 and one
    /// wrong.)
    pub margin_relief: (f64, f64, f64),
    pub distinct_m: f64,
    pub distinct_deg: f64,
    /// The best alignment must score at least this per local stem (0.2): an alignment that
    /// explains a map no better than chance is no answer, however far behind its rival is.
    pub min_score_per_stem: f64,
    /// Probability that a local stem has its counterpart in the global map (0.65: an airborne
    /// map holds the canopy trees, not the suppressed ones).
    pub completeness: f64,
    /// Pre-filter radius (m): half the other anchors, at most `prefilter_hits`, must land this
    /// close to a global stem before a hypothesis is scored (1.6).
    pub prefilter_m: f64,
    /// (4: by chance a place has a stem within 1.6 m about one time in five, so four of eight
    /// anchors pass about one random hypothesis in ten, three of eight one in four.)
    pub prefilter_hits: usize,
    /// Hypotheses kept from the quick score for full scoring (3000).
    pub top_k: usize,
    /// Score lost per global stem inside the local footprint left unmatched (2.0: the log of
    /// ~0.15 (missed, aligned) over ~0.7 (no stem there, by chance) is 1.5; a little more
    /// because a random alignment also leaves the rest of the footprint's stems unexplained).
    pub missing_penalty: f64,
    /// Radius around the sensor where the local map is complete (m); by default the farthest
    /// local stem's distance less `inlier_m`.
    pub footprint_m: Option<f64>,
}

impl Default for Consensus {
    fn default() -> Self {
        Consensus {
            sigma_m: 0.7,
            inlier_m: 2.0,
            pair_tol_m: 1.5,
            pair_tol_free_m: 1.2,
            dbh_sd_m: 0.08,
            dbh_gate: 3.0,
            dbh_gate_free: 2.0,
            anchor_stems: 10,
            anchor_stems_with_prior: 14,
            min_pair_m: 3.0,
            max_pair_m: 30.0,
            min_matched: 5,
            min_margin: 5.0,
            margin_relief: (12.0, 0.5, 2.5),
            distinct_m: 3.0,
            distinct_deg: 10.0,
            completeness: 0.65,
            min_score_per_stem: 0.2,
            prefilter_m: 1.6,
            prefilter_hits: 4,
            top_k: 3000,
            missing_penalty: 2.0,
            footprint_m: None,
        }
    }
}

struct Ctx<'a> {
    local: &'a [Stem],
    local_tree: KdTree<2>,
    /// Radius around the sensor within which the local map is taken to be complete (m).
    footprint: f64,
    /// The DBH gate in use (with or without a prior).
    gate: f64,
    g: &'a GlobalMap,
    m: &'a Consensus,
}

impl Ctx<'_> {
    fn dbh_ok(&self, a: Option<f64>, b: Option<f64>) -> bool {
        match (a, b) {
            (Some(a), Some(b)) => (a - b).abs() <= self.gate * self.m.dbh_sd_m,
            _ => true,
        }
    }

    /// Likelihood ratio of a global stem at squared distance `d2` (and its DBH) being local
    /// stem `l`'s counterpart rather than a chance neighbour: Rayleigh(σ) over the nearest-
    /// neighbour law of stems of density ρ, times N(Δdbh; σ_dbh) over the map's own DBH
    /// distribution.
    fn lr(&self, d2: f64, a: Option<f64>, b: Option<f64>) -> f64 {
        self.lr_pos(d2) * self.lr_dbh(a, dbh_code(b))
    }

    fn lr_pos(&self, d2: f64) -> f64 {
        let s2 = self.m.sigma_m * self.m.sigma_m;
        let rho = self.g.density;
        (-d2 / (2.0 * s2) + rho * std::f64::consts::PI * d2).exp() / (2.0 * std::f64::consts::PI * rho * s2)
    }

    /// The DBH part of [`Ctx::lr`], for a global DBH given by its code.
    fn lr_dbh(&self, a: Option<f64>, b: u8) -> f64 {
        match a {
            Some(a) if b != DBH_UNKNOWN => {
                let b_m = b as f64 / 100.0;
                (-(a - b_m).powi(2) / (2.0 * self.m.dbh_sd_m.powi(2))).exp()
                    / ((2.0 * std::f64::consts::PI).sqrt() * self.m.dbh_sd_m * self.g.dbh_chance(b))
            }
            _ => 1.0,
        }
    }

    /// The best global counterpart of local stem `i` under `tf`: (index, LR, distance).
    fn best_match(&self, i: usize, tf: &Rigid) -> Option<(usize, f64, f64)> {
        let l = &self.local[i];
        let p = tf.apply([l.x, l.y]);
        let mut best: Option<(usize, f64, f64)> = None;
        self.g.tree.for_each_within(&p, self.m.inlier_m, |k, d2| {
            let w = self.lr(d2, l.dbh_m, self.g.stems[k].dbh_m);
            if best.is_none_or(|b| w > b.1) {
                best = Some((k, w, d2.sqrt()));
            }
        });
        best
    }

    /// Matched weight, less `missing_penalty` for every global stem inside the local map's
    /// footprint that no local stem lands near: the local map sees (nearly) every canopy tree
    /// around the sensor, so an alignment that leaves global trees unexplained is unlikely.
    fn score(&self, tf: &Rigid) -> f64 {
        // Log-likelihood ratio, aligned against random, summed over the local stems: a stem has
        // its counterpart in the global map with probability p; then its nearest global stem
        // follows the match law, otherwise the chance law.
        let p = self.m.completeness;
        let matched: f64 = (0..self.local.len())
            .map(|i| match self.best_match(i, tf) {
                Some(b) => (p * b.1 + 1.0 - p).ln(),
                None => (1.0 - p).ln(),
            })
            .sum();
        if self.m.missing_penalty == 0.0 {
            return matched;
        }
        let (s, c) = tf.theta.sin_cos();
        let mut missing = 0usize;
        self.g.tree.for_each_within(&tf.t, self.footprint, |k, _| {
            let (dx, dy) = (self.g.stems[k].x - tf.t[0], self.g.stems[k].y - tf.t[1]);
            let q = [c * dx + s * dy, -s * dx + c * dy];
            if self.local_tree.count_within(&q, self.m.inlier_m) == 0 {
                missing += 1;
            }
        });
        matched - self.m.missing_penalty * missing as f64
    }

    /// One-to-one matches under `tf` (greedy by weight).
    fn matches(&self, tf: &Rigid) -> Vec<(MatchPair, f64)> {
        let mut c: Vec<(MatchPair, f64)> = Vec::new();
        for (i, l) in self.local.iter().enumerate() {
            let p = tf.apply([l.x, l.y]);
            self.g.tree.for_each_within(&p, self.m.inlier_m, |k, d2| {
                let w = self.lr(d2, l.dbh_m, self.g.stems[k].dbh_m);
                c.push((
                    MatchPair {
                        local: i,
                        global: k,
                        distance_m: d2.sqrt(),
                    },
                    w,
                ));
            });
        }
        c.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut used_l = vec![false; self.local.len()];
        let mut used_g = std::collections::HashSet::new();
        let mut out = Vec::new();
        for (p, w) in c {
            if !used_l[p.local] && used_g.insert(p.global) {
                used_l[p.local] = true;
                out.push((p, w));
            }
        }
        out
    }

    /// Iterated one-to-one matching and weighted Kabsch, each match weighted by the
    /// probability that it is a true one rather than a chance neighbour (an EM step on the
    /// score's mixture); the best-scoring transform on the way is kept, the start included, so
    /// a refinement pulled off by chance matches never loses a good hypothesis.
    fn refine(&self, start: Rigid) -> (Rigid, f64) {
        let p = self.m.completeness;
        let mut tf = start;
        let mut best = (start, self.score(&start));
        for _ in 0..10 {
            let m = self.matches(&tf);
            if m.len() < 2 {
                break;
            }
            let a: Vec<[f64; 2]> = m
                .iter()
                .map(|(p, _)| [self.local[p.local].x, self.local[p.local].y])
                .collect();
            let b: Vec<[f64; 2]> = m
                .iter()
                .map(|(p, _)| [self.g.stems[p.global].x, self.g.stems[p.global].y])
                .collect();
            let w: Vec<f64> = m.iter().map(|(_, lr)| p * lr / (p * lr + 1.0 - p)).collect();
            let Some(next) = kabsch(&a, &b, &w) else {
                break;
            };
            let moved =
                (next.t[0] - tf.t[0]).hypot(next.t[1] - tf.t[1]) + angle_diff(next.theta, tf.theta) * 10.0;
            tf = next;
            let score = self.score(&tf);
            if score > best.1 {
                best = (tf, score);
            }
            if moved < 1e-4 {
                break;
            }
        }
        best
    }
}

/// Distance levels of the quick score's table: 32 steps of 1/32 of the reach, and "none".
const QUICK_LEVELS: usize = 33;
/// One local stem's part of the quick score's table.
const QUICK_ROW: usize = QUICK_LEVELS * (DBH_UNKNOWN as usize + 1);

/// Keeps the `k` highest-scoring hypotheses (in no particular order).
fn keep_best(v: &mut Vec<(f64, Rigid)>, k: usize) {
    if v.len() > k {
        v.select_nth_unstable_by(k, |a, b| b.0.total_cmp(&a.0));
        v.truncate(k);
    }
}

/// One hypothesis per 0.25 m × 0.25 m × 0.5° cell of transforms, the best scoring: many anchor
/// pairs propose the same alignment, and on a regular pattern its copies would crowd the
/// rivals the ambiguity test needs out of the `top_k`.
fn dedup(v: &mut Vec<(f64, Rigid)>) {
    let key = |tf: &Rigid| {
        (
            (tf.t[0] / 0.25).round() as i64,
            (tf.t[1] / 0.25).round() as i64,
            (tf.theta.to_degrees().rem_euclid(360.0) / 0.5).round() as i64 % 720,
        )
    };
    let mut keyed: Vec<((i64, i64, i64), (f64, Rigid))> = v.drain(..).map(|h| (key(&h.1), h)).collect();
    keyed.sort_by(|a, b| {
        a.0.cmp(&b.0)
            .then(b.1 .0.total_cmp(&a.1 .0))
            .then(a.1 .1.t[0].total_cmp(&b.1 .1.t[0]))
    });
    keyed.dedup_by_key(|h| h.0);
    v.extend(keyed.into_iter().map(|h| h.1));
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

pub(super) fn locate(all: &[Stem], g: &GlobalMap, prior: Option<&Prior>, m: &Consensus) -> Solution {
    // Non-finite stems are left out; `idx` maps back to the caller's indices.
    let idx: Vec<usize> = (0..all.len())
        .filter(|&i| all[i].x.is_finite() && all[i].y.is_finite())
        .collect();
    let local: Vec<Stem> = idx.iter().map(|&i| all[i]).collect();
    let pts: Vec<[f64; 2]> = local.iter().map(|s| [s.x, s.y]).collect();
    let reach = pts.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max);
    let cx = Ctx {
        local: &local,
        local_tree: KdTree::build(&pts),
        footprint: m.footprint_m.unwrap_or(reach - m.inlier_m).max(0.0),
        gate: if prior.is_some() {
            m.dbh_gate
        } else {
            m.dbh_gate_free
        },
        g,
        m,
    };
    // Thickest first; stems without DBH last.
    let mut order: Vec<usize> = (0..local.len()).collect();
    order.sort_by(|&a, &b| {
        local[b]
            .dbh_m
            .unwrap_or(-1.0)
            .total_cmp(&local[a].dbh_m.unwrap_or(-1.0))
            .then(a.cmp(&b))
    });
    let n_anchor = if prior.is_some() {
        m.anchor_stems_with_prior
    } else {
        m.anchor_stems
    };
    let anchors: Vec<usize> = order.iter().copied().take(n_anchor.max(3)).collect();
    let mut pairs = Vec::new();
    for (a, &i) in anchors.iter().enumerate() {
        for &j in &anchors[a + 1..] {
            let d = (local[i].x - local[j].x).hypot(local[i].y - local[j].y);
            if d >= m.min_pair_m && d <= m.max_pair_m {
                pairs.push((i, j, d));
            }
        }
    }
    if pairs.is_empty() {
        return Solution::none(format!(
            "no two local stems are {}–{} m apart",
            m.min_pair_m, m.max_pair_m
        ));
    }
    let heading = prior.and_then(|p| {
        p.heading_deg
            .map(|h| (h.to_radians(), p.heading_tol_deg.to_radians()))
    });
    // With a prior, a grid of the prior's window only: a few tens of kilobytes that stay in
    // cache, where lookups in the whole map's grid (100 MB for a million trees) made a plot
    // take 55 ms instead of 20.
    let grid = match prior {
        Some(p) => {
            let r = p.radius_m + reach + 2.0 * m.inlier_m;
            let window: Vec<Stem> = g
                .tree
                .within(&[p.x, p.y], r)
                .into_iter()
                .map(|k| g.stems[k])
                .collect();
            NearGrid::build(&window, m.inlier_m, m.prefilter_m).map(std::sync::Arc::new)
        }
        None => g.near_grid(m.inlier_m, m.prefilter_m),
    };
    // The per-stem term of `Ctx::score` for each local stem, distance level (the grid's code
    // in steps of 8; level 32 is "no stem within reach") and the nearest global stem's DBH code.
    let pc = m.completeness;
    let miss = (1.0 - pc).ln() as f32;
    let table: Vec<f32> = match &grid {
        Some(gr) => local
            .iter()
            .flat_map(|l| {
                let cx = &cx;
                (0..QUICK_LEVELS).flat_map(move |q| {
                    (0..=DBH_UNKNOWN).map(move |b| {
                        if q == QUICK_LEVELS - 1 {
                            return miss;
                        }
                        let d = gr.distance((q * 8 + 4) as u8);
                        (pc * cx.lr_pos(d * d) * cx.lr_dbh(l.dbh_m, b) + 1.0 - pc).ln() as f32
                    })
                })
            })
            .collect(),
        None => Vec::new(),
    };
    // Hypotheses no better than "nothing matches" are not worth keeping.
    let floor = local.len() as f32 * miss;
    let pair_tol = if prior.is_some() {
        m.pair_tol_m
    } else {
        m.pair_tol_free_m
    };
    // Pairs grouped by their first stem: one disc query around a global stem serves them all.
    let mut by_first: Vec<(usize, Vec<(usize, f64)>)> = Vec::new();
    for &(i, j, d) in &pairs {
        match by_first.iter_mut().find(|x| x.0 == i) {
            Some(x) => x.1.push((j, d)),
            None => by_first.push((i, vec![(j, d)])),
        }
    }
    // Each anchor's partners, sorted by their distance to it: a global pair's distance then
    // finds its candidate partners by binary search.
    struct Group {
        i: usize,
        li: [f64; 2],
        reach: f64,
        /// (partner, distance, its position, the unit vector to it, the other anchors'
        /// positions)
        others: Vec<(usize, f64, [f64; 2], [f64; 2], Vec<[f64; 2]>)>,
    }
    let groups: Vec<Group> = by_first
        .iter()
        .map(|(i, js)| {
            let i = *i;
            let mut others: Vec<(usize, f64, [f64; 2], [f64; 2], Vec<[f64; 2]>)> = js
                .iter()
                .map(|&(j, d)| {
                    let checks = anchors
                        .iter()
                        .filter(|&&c| c != i && c != j)
                        .map(|&c| [local[c].x, local[c].y])
                        .collect();
                    let dir = [(local[j].x - local[i].x) / d, (local[j].y - local[i].y) / d];
                    (j, d, [local[j].x, local[j].y], dir, checks)
                })
                .collect();
            others.sort_by(|a, b| a.1.total_cmp(&b.1));
            Group {
                i,
                li: [local[i].x, local[i].y],
                reach: js.iter().map(|x| x.1).fold(0.0, f64::max) + pair_tol,
                others,
            }
        })
        .collect();
    // Global stems that can stand for some anchor: one disc query around each serves every
    // anchor it can stand for.
    let firsts: Vec<usize> = match prior {
        Some(p) => {
            let far = groups.iter().map(|g| g.li[0].hypot(g.li[1])).fold(0.0, f64::max);
            g.tree.within(&[p.x, p.y], p.radius_m + far + m.inlier_m)
        }
        None => (0..g.stems.len()).collect(),
    };
    // Chunks small enough to keep both cores busy on a prior's few hundred stems.
    let chunk = (firsts.len() / 64).clamp(4, 512);
    let hyps: Vec<(f64, Rigid)> = firsts
        .par_chunks(chunk)
        .flat_map_iter(|ks| {
            let mut out = Vec::new();
            // (global stem, distance, unit vector from k)
            let mut disc: Vec<(usize, f64, [f64; 2])> = Vec::new();
            let mut open: Vec<&Group> = Vec::new();
            for &k in ks {
                let gk = &g.stems[k];
                // The anchors this global stem can stand for: within reach of the prior (as far
                // from it as the anchor may be from the sensor) and of a compatible DBH.
                open.clear();
                open.extend(groups.iter().filter(|grp| {
                    let li = grp.li;
                    let near_prior = prior.is_none_or(|p| {
                        let r = p.radius_m + li[0].hypot(li[1]) + m.inlier_m;
                        (gk.x - p.x).powi(2) + (gk.y - p.y).powi(2) <= r * r
                    });
                    near_prior && cx.dbh_ok(local[grp.i].dbh_m, gk.dbh_m)
                }));
                let Some(reach) = open.iter().map(|grp| grp.reach).reduce(f64::max) else {
                    continue;
                };
                disc.clear();
                g.tree.for_each_within(&[gk.x, gk.y], reach, |l, d2| {
                    if l != k {
                        let gl = &g.stems[l];
                        let d = d2.sqrt();
                        disc.push((l, d, [(gl.x - gk.x) / d, (gl.y - gk.y) / d]));
                    }
                });
                for grp in &open {
                    let li = grp.li;
                    for &(l, dl, dir_g) in &disc {
                        if dl > grp.reach {
                            continue;
                        }
                        let gl = &g.stems[l];
                        let from = grp.others.partition_point(|o| o.1 < dl - pair_tol);
                        for (j, d, lj, dir_l, checks) in &grp.others[from..] {
                            if *d > dl + pair_tol {
                                break;
                            }
                            if !cx.dbh_ok(local[*j].dbh_m, gl.dbh_m) {
                                continue;
                            }
                            // The rotation taking the local pair's direction onto the global one's.
                            let c = dir_g[0] * dir_l[0] + dir_g[1] * dir_l[1];
                            let s = dir_l[0] * dir_g[1] - dir_l[1] * dir_g[0];
                            if let Some((h, tol)) = heading {
                                if angle_diff(s.atan2(c), h) > tol {
                                    continue;
                                }
                            }
                            let mid_l = [0.5 * (li[0] + lj[0]), 0.5 * (li[1] + lj[1])];
                            let mid_g = [0.5 * (gk.x + gl.x), 0.5 * (gk.y + gl.y)];
                            let t = [
                                mid_g[0] - (c * mid_l[0] - s * mid_l[1]),
                                mid_g[1] - (s * mid_l[0] + c * mid_l[1]),
                            ];
                            let apply =
                                |p: [f64; 2]| [c * p[0] - s * p[1] + t[0], s * p[0] + c * p[1] + t[1]];
                            if let Some(p) = prior {
                                let (dx, dy, lim) = (t[0] - p.x, t[1] - p.y, p.radius_m + m.inlier_m);
                                if dx * dx + dy * dy > lim * lim {
                                    continue;
                                }
                            }
                            // The angle (an atan2) only for the hypotheses that pass the pre-filter.
                            let tf = || Rigid { theta: s.atan2(c), t };
                            let q: f32 = match &grid {
                                Some(gr) => {
                                    let need = checks.len().div_ceil(2).min(m.prefilter_hits);
                                    let mut hit = 0;
                                    for (n, cpt) in checks.iter().enumerate() {
                                        if hit + (checks.len() - n) < need {
                                            break;
                                        }
                                        if gr.is_close(apply(*cpt)) {
                                            hit += 1;
                                            if hit >= need {
                                                break;
                                            }
                                        }
                                    }
                                    if hit < need {
                                        continue;
                                    }
                                    // Quick score: every local stem looked up in the distance grid.
                                    local
                                        .iter()
                                        .zip(table.chunks_exact(QUICK_ROW))
                                        .map(|(l, row)| {
                                            let [d, b] = gr.cell(apply([l.x, l.y]));
                                            let q = if d == 255 {
                                                QUICK_LEVELS - 1
                                            } else {
                                                d as usize / 8
                                            };
                                            row[q * (DBH_UNKNOWN as usize + 1) + b as usize]
                                        })
                                        .sum()
                                }
                                None => {
                                    if checks
                                        .iter()
                                        .any(|&c| g.tree.count_within(&apply(c), m.inlier_m) == 0)
                                    {
                                        continue;
                                    }
                                    cx.score(&tf()) as f32
                                }
                            };
                            if q >= floor {
                                out.push((q as f64, tf()));
                                // Keep memory bounded: only the best top_k can survive anyway.
                                if out.len() >= 4 * m.top_k {
                                    keep_best(&mut out, m.top_k);
                                }
                            }
                        }
                    }
                }
            }
            keep_best(&mut out, m.top_k);
            out
        })
        .collect();
    if hyps.is_empty() {
        return Solution::none("no pair of local stems matches a pair of global stems");
    }
    // The best `top_k` by quick score get the full score.
    let mut hyps = hyps;
    keep_best(&mut hyps, 4 * m.top_k);
    dedup(&mut hyps);
    hyps.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.t[0].total_cmp(&b.1.t[0])));
    hyps.truncate(m.top_k);
    let mut hyps: Vec<(f64, Rigid)> = hyps.par_iter().map(|(_, tf)| (cx.score(tf), *tf)).collect();
    hyps.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.t[0].total_cmp(&b.1.t[0])));
    tracing::debug!("{} hypotheses fully scored", hyps.len());
    // The best few distinct hypotheses, refined.
    let distinct = |a: &Rigid, b: &Rigid| {
        (a.t[0] - b.t[0]).hypot(a.t[1] - b.t[1]) > m.distinct_m
            || angle_diff(a.theta, b.theta) > m.distinct_deg.to_radians()
    };
    let mut tops: Vec<Rigid> = Vec::new();
    for (_, tf) in &hyps {
        if tops.iter().all(|t| distinct(t, tf)) {
            tops.push(*tf);
            if tops.len() == 8 {
                break;
            }
        }
    }
    let mut refined: Vec<(Rigid, f64)> = tops.iter().map(|t| cx.refine(*t)).collect();
    refined.sort_by(|a, b| b.1.total_cmp(&a.1));
    let (best, best_score) = refined[0];
    let matched: Vec<MatchPair> = cx.matches(&best).into_iter().map(|x| x.0).collect();
    // The rival: the best refined alignment that is elsewhere *and* explains the local map with
    // mostly other global stems (a slightly turned copy of the best shares its matches).
    let best_set: std::collections::HashSet<usize> = matched.iter().map(|p| p.global).collect();
    let rival = |t: &Rigid| {
        let other = cx.matches(t);
        let shared = other.iter().filter(|(p, _)| best_set.contains(&p.global)).count();
        distinct(t, &best) && 2 * shared < other.len().max(1)
    };
    let second = refined
        .iter()
        .skip(1)
        .find(|(t, _)| rival(t))
        .map(|x| x.1)
        .or_else(|| {
            // On a regular pattern the best few can all be the best's own shifted or turned
            // copies, sharing its stems: look further down for a real rival.
            hyps.iter()
                .take(500)
                .find(|(_, t)| rival(t))
                .map(|(_, t)| cx.refine(*t).1)
        })
        .unwrap_or(0.0);
    let n = matched.len();
    let rmse = if n > 0 {
        (matched.iter().map(|p| p.distance_m.powi(2)).sum::<f64>() / n as f64).sqrt()
    } else {
        f64::NAN
    };
    // Position uncertainty at the origin: translation from the centroid plus the lever arm of
    // the heading uncertainty.
    let (mut c0, mut c1) = (0.0, 0.0);
    for p in &matched {
        c0 += local[p.local].x / n.max(1) as f64;
        c1 += local[p.local].y / n.max(1) as f64;
    }
    let spread: f64 = matched
        .iter()
        .map(|p| (local[p.local].x - c0).powi(2) + (local[p.local].y - c1).powi(2))
        .sum();
    let sd_t = rmse / (n.max(1) as f64).sqrt();
    let sd_theta = rmse / spread.max(1e-9).sqrt();
    let uncertainty = sd_t.hypot(sd_theta * c0.hypot(c1));
    let mut s = Solution {
        status: "ok",
        reason: None,
        x: best.t[0],
        y: best.t[1],
        heading_deg: best.theta.to_degrees().rem_euclid(360.0),
        matched: n,
        rmse_m: rmse,
        uncertainty_m: uncertainty,
        score: best_score,
        second_score: second,
        pairs: matched
            .iter()
            .map(|p| MatchPair {
                local: idx[p.local],
                ..*p
            })
            .collect(),
    };
    let needed = needed_margin(m, best_score);
    if n < m.min_matched {
        s.status = "no_solution";
        s.reason = Some(format!(
            "the best alignment matches {n} stems, {} needed",
            m.min_matched
        ));
    } else if best_score < m.min_score_per_stem * local.len() as f64 {
        s.status = "no_solution";
        s.reason = Some(format!(
            "weak: the best alignment scores {best_score:.1}, below {} per local stem",
            m.min_score_per_stem
        ));
    } else if best_score - second < needed {
        s.status = "no_solution";
        s.reason = Some(format!(
            "ambiguous: a different alignment scores {second:.1} against the best's {best_score:.1} (margin {needed:.1} needed)"
        ));
    } else if let Some(p) = prior {
        if (best.t[0] - p.x).hypot(best.t[1] - p.y) > p.radius_m + m.inlier_m {
            s.status = "no_solution";
            s.reason = Some("the best alignment lies outside the prior's circle".into());
        }
    }
    s
}

/// The margin over the best different alignment that a best scoring `best` needs.
pub(crate) fn needed_margin(m: &Consensus, best: f64) -> f64 {
    let (from, per_nat, floor) = m.margin_relief;
    (m.min_margin - per_nat * (best - from).max(0.0)).max(floor.min(m.min_margin))
}
