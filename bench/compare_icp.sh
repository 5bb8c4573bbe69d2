#!/usr/bin/env bash
# cambium's ICP vs Open3D's (PyPI open3d) on the same clouds in the same run. The reference is
# every other point of FILE, the moving cloud the remaining points moved by a known transform
# (yaw 2°, tilt 0.5°, shift 0.3/-0.2/0.1 m). Both tools: same max distance, ≤ 100 iterations,
# point-to-point and point-to-plane (normals from 12 neighbours, timed); best of REPEATS.
# usage: bench/compare_icp.sh [FILE] [MAX_DIST] [REPEATS]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
file=${1:-$root/../shared/data/treels/pine_plot.laz}
dist=${2:-1.0}
repeats=${3:-3}
venv=$root/bench/.venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -c "import open3d" 2>/dev/null || "$venv/bin/pip" install -q --disable-pip-version-check numpy open3d
# Open3D links libusb; on Debian: apt-get install libusb-1.0-0
cd "$root"
# The CLI and the example separately: `--example` would narrow both packages to examples.
cargo build -q --release -p cambium-cli
cargo build -q --release -p cambium --example icp_time
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
./target/release/cambium convert "$file" "$tmp/all.ply" -q
PYTHONPATH="$root/bench" "$venv/bin/python" - "$tmp" <<'PY'
import sys, numpy as np
from ply_points import read_xyz
d = sys.argv[1]
p = read_xyz(f"{d}/all.ply")
ref, mov = p[0::2], p[1::2]
c = ref.mean(axis=0)
a, t = np.radians(2.0), np.radians(0.5)
Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
Rx = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
R = Rz @ Rx
mov = (mov - c) @ R.T + c + np.array([0.3, -0.2, 0.1])
for name, q in (("ref", ref), ("mov", mov)):
    with open(f"{d}/{name}.ply", "wb") as f:
        f.write(f"ply\nformat binary_little_endian 1.0\nelement vertex {len(q)}\nproperty double x\nproperty double y\nproperty double z\nend_header\n".encode())
        f.write(q.astype("<f8").tobytes())
# The true moving -> reference transform, for the error check.
M = np.eye(4); M[:3, :3] = R; M[:3, 3] = c + np.array([0.3, -0.2, 0.1]) - R @ c
np.save(f"{d}/truth.npy", np.linalg.inv(M))
PY
get() { echo "$1" | sed -n "s/^$2=//p"; }
err() {
  PYTHONPATH="$root/bench" "$venv/bin/python" - "$tmp" "$1" <<'PY'
import sys, numpy as np
from ply_points import read_xyz
T = np.array([float(v) for v in sys.argv[2].split(",")]).reshape(4, 4)
G = np.load(f"{sys.argv[1]}/truth.npy")
p = read_xyz(f"{sys.argv[1]}/mov.ply")[::50]
h = np.c_[p, np.ones(len(p))]
d = np.linalg.norm((h @ T.T)[:, :3] - (h @ G.T)[:, :3], axis=1)
cosang = (np.trace(T[:3, :3] @ G[:3, :3].T) - 1) / 2
print(f"{d.max()*1000:.2f} mm, {np.degrees(np.arccos(np.clip(cosang, -1, 1))):.4f} deg")
PY
}
echo "file: $file ($(nproc) cores), max distance $dist m"
for metric in point-to-point point-to-plane; do
  ours=$(./target/release/examples/icp_time "$tmp/ref.ply" "$tmp/mov.ply" $metric "$dist" "$repeats")
  theirs=$(PYTHONPATH="$root/bench" "$venv/bin/python" "$root/bench/icp_open3d.py" "$tmp/ref.ply" "$tmp/mov.ply" $metric "$dist" "$repeats")
  echo "$metric:"
  echo "  cambium:      $(get "$ours" seconds) s, $(get "$ours" iterations) iterations, rmse $(get "$ours" rmse), error $(err "$(get "$ours" transform)")"
  echo "  open3d $(get "$theirs" open3d): $(get "$theirs" seconds) s, rmse $(get "$theirs" rmse), error $(err "$(get "$theirs" transform)")"
  python3 -c "print(f'  ratio: cambium is {$(get "$theirs" seconds)/$(get "$ours" seconds):.2f}x the speed of Open3D')"
done
