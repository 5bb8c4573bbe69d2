#!/usr/bin/env bash
# cambium's kd-tree vs scipy's cKDTree (PyPI) on the same points in the same run: build the tree
# and count the neighbours within RADIUS of every point, all cores, best of REPEATS.
# usage: bench/compare_kdtree.sh [FILE] [RADIUS] [REPEATS]
# default FILE: ../shared/data/treels/pine_plot.laz, RADIUS 0.2 m, REPEATS 5.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
file=${1:-$root/../shared/data/treels/pine_plot.laz}
radius=${2:-0.2}
repeats=${3:-5}
venv=$root/bench/.venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check numpy scipy
fi
cd "$root"
# The CLI and the example separately: `--example` would narrow both packages to examples.
cargo build -q --release -p cambium-cli
cargo build -q --release -p cambium --example radius_counts
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
./target/release/cambium convert "$file" "$tmp/points.ply" -q
ours=$(./target/release/examples/radius_counts "$file" "$radius" "$repeats")
theirs=$(PYTHONPATH="$root/bench" "$venv/bin/python" "$root/bench/kdtree_scipy.py" "$tmp/points.ply" "$radius" "$repeats")
get() { echo "$1" | sed -n "s/^$2=//p"; }
echo "file:      $file"
echo "points:    $(get "$ours" points), radius $radius m, $(nproc) cores"
echo "cambium:   $(get "$ours" seconds) s (sum of counts $(get "$ours" sum_counts))"
echo "scipy $(get "$theirs" scipy): $(get "$theirs" seconds) s (sum of counts $(get "$theirs" sum_counts))"
if [ "$(get "$ours" sum_counts)" != "$(get "$theirs" sum_counts)" ]; then
  echo "WARNING: the counts differ"
fi
python3 -c "print(f'ratio:     cambium is {$(get "$theirs" seconds)/$(get "$ours" seconds):.2f}x faster than scipy cKDTree')"
