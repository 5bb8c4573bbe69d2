"""sylva-rs's stem-map matcher (sylva.coreg.match_stem_maps) on the plots of a batch file.

usage: locate_sylva.py DIR OUT.csv [defaults|als]

DIR holds global.csv, batch.csv and the local maps (from locate_bench with WRITE=DIR). For each
plot the global stems within the prior radius (+ 15 m, the plot radius) of the prior are the
target, the local stems the source; the sensor is the transform applied to the local origin.
`defaults`: sylva's MatchConfig as shipped; `als`: the best of a small grid on one stand for a
treetop map with DBH from height (DBH tolerances 50 % / 10 cm, pair and inlier tolerances 1 and
1.5 m for the treetop-stem offsets, at least 6 inliers, every stem of the window: max_stems 300;
with the shipped 70 most of the answers were wrong).
Writes plot_id,status,x,y,heading_deg,matched,seconds like `cambium locate --batch`.
"""

import csv
import math
import os
import sys
import time

import numpy as np
from sylva.coreg import MatchConfig, match_stem_maps, stem_map_from_arrays


def read(path, cols):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return np.array([[float(r[c]) for c in cols] for r in rows]).reshape(-1, len(cols))


def main():
    d, out = sys.argv[1], sys.argv[2]
    mode = sys.argv[3] if len(sys.argv) > 3 else "als"
    cfg = MatchConfig()
    if mode == "als":
        cfg = MatchConfig(
            use_diameters=True,
            diameter_rel_tolerance=0.5,
            diameter_abs_tolerance=0.1,
            pair_distance_tolerance=1.0,
            inlier_tolerance=1.5,
            max_pair_distance=30.0,
            min_inliers=6,
            max_stems=300,
        )
    g = read(os.path.join(d, "global.csv"), ["x", "y", "dbh_m"])
    with open(os.path.join(d, "batch.csv"), newline="") as f:
        batch = list(csv.DictReader(f))
    rows = []
    for b in batch:
        local = read(os.path.join(d, b["local"]), ["x", "y", "dbh_m"])
        px, py, pr = float(b["prior_x"]), float(b["prior_y"]), float(b["prior_radius_m"])
        near = g[np.hypot(g[:, 0] - px, g[:, 1] - py) <= pr + 15.0]
        t = time.perf_counter()
        # Centre the target on the prior: the matcher works in metres near the origin.
        src = stem_map_from_arrays(local[:, :2], local[:, 2])
        tgt = stem_map_from_arrays(near[:, :2] - [px, py], near[:, 2])
        r = match_stem_maps(src, tgt, cfg)
        dt = time.perf_counter() - t
        if r.success:
            m = r.transform
            x, y = m[0, 3] + px, m[1, 3] + py
            heading = math.degrees(math.atan2(m[1, 0], m[0, 0])) % 360.0
            rows.append([b["plot_id"], "ok", x, y, heading, r.n_inliers, dt])
        else:
            rows.append([b["plot_id"], "no_solution", "", "", "", r.n_inliers, dt])
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["plot_id", "status", "x", "y", "heading_deg", "matched", "seconds"])
        w.writerows(rows)


if __name__ == "__main__":
    main()
