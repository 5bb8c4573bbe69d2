"""Score located plots against the truth: answered, within 3 m, wrong answers given as ok.

usage: locate_score.py TRUTH.csv RESULT.csv [NAME]   (both with plot_id,x,y; RESULT with status)
"""

import csv
import math
import sys


def main():
    truth = {r["plot_id"]: r for r in csv.DictReader(open(sys.argv[1], newline=""))}
    res = list(csv.DictReader(open(sys.argv[2], newline="")))
    name = sys.argv[3] if len(sys.argv) > 3 else sys.argv[2]
    ok = within = wrong = 0
    err = secs = 0.0
    for r in res:
        secs += float(r.get("seconds") or 0.0)
        if r["status"] != "ok":
            continue
        ok += 1
        t = truth[r["plot_id"]]
        e = math.hypot(float(r["x"]) - float(t["x"]), float(r["y"]) - float(t["y"]))
        if e <= 3.0:
            within += 1
            err += e
        else:
            wrong += 1
    n = len(res)
    print(f"{name:24s} answered {ok:3d}/{n}  within 3 m {within:3d} ({100 * within / max(n, 1):.1f} %)  "
          f"wrong-but-ok {wrong:2d}  mean error of solved {err / max(within, 1):.2f} m  "
          f"{1000 * secs / max(n, 1):.1f} ms/plot")


if __name__ == "__main__":
    main()
