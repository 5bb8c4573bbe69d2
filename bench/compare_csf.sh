#!/usr/bin/env bash
# cambium's Cloth Simulation Filter vs the authors' C++ CSF (PyPI cloth-simulation-filter) with
# the same parameters, on the same points, in the same run: label agreement and speed ratio.
# usage: bench/compare_csf.sh [FILE...]   (default: lidR's Topography.laz and Megaplot.laz)
# Parameters: CLOTH=0.5 RIGID=1 DT=0.65 THR=0.5 ITER=500 SMOOTH=0 (environment) — lidR's csf().
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
files=("$@")
[ ${#files[@]} -gt 0 ] || files=("$root/../shared/data/lidr/Topography.laz" "$root/../shared/data/lidr/Megaplot.laz")
CLOTH=${CLOTH:-0.5} RIGID=${RIGID:-1} DT=${DT:-0.65} THR=${THR:-0.5} ITER=${ITER:-500} SMOOTH=${SMOOTH:-0}
venv=$root/bench/.venv
if [ ! -x "$venv/bin/python" ]; then python3 -m venv "$venv"; fi
"$venv/bin/pip" install -q --disable-pip-version-check numpy cloth-simulation-filter
cd "$root"
# The CLI and the example separately: `--example` would narrow both packages to examples.
cargo build -q --release -p cambium-cli
cargo build -q --release -p cambium --example csf_labels
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
get() { echo "$1" | sed -n "s/^$2=//p"; }
echo "CSF: cloth $CLOTH m, rigidness $RIGID, time step $DT, threshold $THR m, $ITER iterations, slope smoothing $SMOOTH; $(nproc) cores"
for f in "${files[@]}"; do
  ./target/release/cambium convert "$f" "$tmp/p.ply" -q
  ours=$(RAYON_NUM_THREADS=${THREADS:-$(nproc)} ./target/release/examples/csf_labels "$f" "$tmp/l.bin" "$CLOTH" "$RIGID" "$DT" "$THR" "$ITER" "$SMOOTH")
  theirs=$(PYTHONPATH="$root/bench" "$venv/bin/python" "$root/bench/csf_reference.py" "$tmp/p.ply" "$tmp/l.bin" "$CLOTH" "$RIGID" "$DT" "$THR" "$ITER" "$SMOOTH")
  printf '%s: %s points; ground cambium %s, CSF %s; agreement %s (only cambium %s, only CSF %s)\n' \
    "$(basename "$f")" "$(get "$ours" points)" "$(get "$ours" ground)" "$(get "$theirs" ground)" \
    "$(get "$theirs" agreement)" "$(get "$theirs" only_cambium_ground)" "$(get "$theirs" only_csf_ground)"
  python3 -c "print(f'  time: cambium {$(get "$ours" seconds):.3f} s, CSF {$(get "$theirs" seconds):.3f} s: cambium {$(get "$theirs" seconds)/$(get "$ours" seconds):.1f}x faster')"
done
