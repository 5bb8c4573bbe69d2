"""The authors' CSF (PyPI cloth-simulation-filter): times do_filtering (best of 3) and compares
its labels with cambium's. usage: csf_reference.py POINTS.ply CAMBIUM_LABELS.bin RES RIGID DT THR ITER SMOOTH"""
import sys
import time

import numpy as np
import CSF

from ply_points import read_xyz

pts = read_xyz(sys.argv[1])
ours = np.fromfile(sys.argv[2], dtype=np.uint8).astype(bool)
res, rigid, dt, thr, it, smooth = float(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6]), int(sys.argv[7]), sys.argv[8] == "1"
best, labels = float("inf"), None
for _ in range(3):
    c = CSF.CSF()
    c.params.bSloopSmooth = smooth
    c.params.cloth_resolution = res
    c.params.rigidness = rigid
    c.params.time_step = dt
    c.params.class_threshold = thr
    c.params.interations = it
    c.setPointCloud(pts)
    ground, non_ground = CSF.VecInt(), CSF.VecInt()
    t = time.perf_counter()
    c.do_filtering(ground, non_ground, exportCloth=False)
    best = min(best, time.perf_counter() - t)
    labels = np.zeros(len(pts), dtype=bool)
    labels[np.array(ground, dtype=np.int64)] = True
print(f"points={len(pts)}")
print(f"ground={int(labels.sum())}")
print(f"seconds={best:.4f}")
print(f"agreement={float((labels == ours).mean()):.5f}")
print(f"only_cambium_ground={int((ours & ~labels).sum())}")
print(f"only_csf_ground={int((labels & ~ours).sum())}")
