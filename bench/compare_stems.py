"""Compare tree tables from cambium, 3DFin and sylva-rs (and, when given, a reference).

usage: compare_stems.py OURS.csv [--3dfin DBH_AND_HEIGHTS.txt] [--sylva TREES.csv]
                        [--truth TRUTH.csv] [--max-dist 0.5] [--plot X,Y,R]

Trees are paired one to one, nearest first, within --max-dist metres. Standard library only.
"""

import argparse
import csv
import math


def read_csv(path, x="x", y="y", dbh="dbh_m", height="height_m"):
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            def num(key):
                v = r.get(key, "")
                try:
                    v = float(v)
                except ValueError:
                    return None
                return v if math.isfinite(v) else None
            rows.append({"x": num(x), "y": num(y), "dbh": num(dbh), "h": num(height)})
    return [r for r in rows if r["x"] is not None and r["y"] is not None]


def read_3dfin(path):
    # 3DFin's _dbh_and_heights.txt: total height, DBH (0 when it gives none), x, y.
    rows = []
    with open(path) as f:
        for line in f:
            p = line.split()
            if len(p) < 4:
                continue
            th, dbh, x, y = map(float, p[:4])
            rows.append({"x": x, "y": y, "dbh": dbh if dbh > 0 else None, "h": th})
    return rows


def pair(a, b, max_dist):
    cands = []
    for i, p in enumerate(a):
        for j, q in enumerate(b):
            d = math.hypot(p["x"] - q["x"], p["y"] - q["y"])
            if d <= max_dist:
                cands.append((d, i, j))
    cands.sort()
    used_a, used_b, pairs = set(), set(), []
    for d, i, j in cands:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((a[i], b[j]))
    return pairs


def errors(pairs, key, scale):
    e = [(p[key] - q[key]) * scale for p, q in pairs if p[key] is not None and q[key] is not None]
    if not e:
        return "n=0"
    rmse = math.sqrt(sum(v * v for v in e) / len(e))
    bias = sum(e) / len(e)
    return f"n={len(e)} rmse {rmse:.2f} bias {bias:+.2f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ours")
    ap.add_argument("--3dfin", dest="fin")
    ap.add_argument("--sylva")
    ap.add_argument("--truth")
    ap.add_argument("--max-dist", type=float, default=0.5)
    ap.add_argument("--plot", help="X,Y,R: keep only trees within R metres of (X, Y)")
    a = ap.parse_args()
    tables = {"cambium": read_csv(a.ours)}
    if a.fin:
        tables["3DFin"] = read_3dfin(a.fin)
    if a.sylva:
        tables["sylva-rs"] = read_csv(a.sylva, dbh="dbh", height="height")
    inside = lambda r: True
    if a.plot:
        px, py, pr = map(float, a.plot.split(","))
        inside = lambda r: math.hypot(r["x"] - px, r["y"] - py) <= pr
        print(f"trees within {pr} m of ({px}, {py}) only")
    tables = {k: [r for r in t if inside(r)] for k, t in tables.items()}
    for name, t in tables.items():
        with_dbh = sum(1 for r in t if r["dbh"] is not None)
        print(f"{name:9s} trees {len(t):4d}, with DBH {with_dbh:4d}")
    if a.truth:
        truth = [r for r in read_csv(a.truth) if r["dbh"] is not None and r["dbh"] >= 0.1 and inside(r)]
        print(f"against the truth ({len(truth)} trees with DBH >= 10 cm), within {a.max_dist} m:")
        for name, t in tables.items():
            p = pair(t, truth, a.max_dist)
            prec = len(p) / len(t) if t else 0.0
            rec = len(p) / len(truth) if truth else 0.0
            print(f"  {name:9s} matched {len(p):4d}  precision {prec:.3f}  recall {rec:.3f}  "
                  f"DBH cm {errors(p, 'dbh', 100)}  height m {errors(p, 'h', 1)}")
    else:
        print(f"against cambium's table, within {a.max_dist} m (differences: other - cambium):")
        for name, t in tables.items():
            if name == "cambium":
                continue
            p = pair(t, tables["cambium"], a.max_dist)
            print(f"  {name:9s} matched {len(p):4d}  DBH cm {errors(p, 'dbh', 100)}  "
                  f"height m {errors(p, 'h', 1)}")


if __name__ == "__main__":
    main()
