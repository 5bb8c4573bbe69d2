#!/usr/bin/env bash
# GNSS-free positioning with a prior: cambium locate --batch vs sylva-rs's stem-map matcher
# (PyPI sylva-rs 0.3, sylva.coreg.match_stem_maps) on the same simulated plots in the same run:
# a stand of SIZE_M × SIZE_M, its airborne global map (treetops, DBH from height), PLOTS local
# TLS stem maps (15 m) with a prior within 10 m, searched within 30 m.
# usage: bench/compare_locate.sh [SIZE_M] [PLOTS] [SEED]   (default 2000 154 1)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
size=${1:-2000}
plots=${2:-154}
seed=${3:-1}
sylva_venv=$root/bench/.venv-sylva
if [ ! -x "$sylva_venv/bin/sylva" ]; then
  python3 -m venv "$sylva_venv"
  "$sylva_venv/bin/pip" install -q --disable-pip-version-check sylva-rs==0.3.0
fi
cd "$root"
# The CLI and the example separately: `--example` would narrow both packages to examples.
cargo build -q --release -p cambium-cli
cargo build -q --release -p cambium-sim --example locate_bench
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
WRITE=$tmp ONLY=99 ./target/release/examples/locate_bench "$size" "$plots" "$seed" 2>&1 | grep -v "^global index"
start=$(date +%s.%N)
./target/release/cambium locate --global "$tmp/global.csv" --batch "$tmp/batch.csv" -o "$tmp/cambium.csv" -q
ours=$(python3 -c "import time; print(time.time() - $start)")
start=$(date +%s.%N)
"$sylva_venv/bin/python" bench/locate_sylva.py "$tmp" "$tmp/sylva_als.csv" als
theirs=$(python3 -c "import time; print(time.time() - $start)")
"$sylva_venv/bin/python" bench/locate_sylva.py "$tmp" "$tmp/sylva_defaults.csv" defaults
echo "wall, whole batch (map loading included): cambium $(printf %.2f "$ours") s, sylva-rs (als settings) $(printf %.2f "$theirs") s"
python3 bench/locate_score.py "$tmp/truth.csv" "$tmp/cambium.csv" "cambium (default)"
python3 bench/locate_score.py "$tmp/truth.csv" "$tmp/sylva_als.csv" "sylva-rs, ALS settings"
python3 bench/locate_score.py "$tmp/truth.csv" "$tmp/sylva_defaults.csv" "sylva-rs, defaults"
