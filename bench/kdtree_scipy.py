"""scipy cKDTree: build + radius count around every point (return_length), all cores.
usage: python kdtree_scipy.py POINTS.ply RADIUS REPEATS"""
import os
import sys
import time

import scipy
from scipy.spatial import cKDTree

from ply_points import read_xyz

pts = read_xyz(sys.argv[1])
r = float(sys.argv[2])
repeats = int(sys.argv[3])
best, total = float("inf"), 0
for _ in range(repeats):
    t = time.perf_counter()
    tree = cKDTree(pts)
    counts = tree.query_ball_point(pts, r, return_length=True, workers=-1)
    best = min(best, time.perf_counter() - t)
    total = int(counts.sum())
print(f"points={len(pts)}")
print(f"scipy={scipy.__version__}")
print(f"threads={os.cpu_count()}")
print(f"seconds={best:.6f}")
print(f"sum_counts={total}")
