#!/usr/bin/env bash
# Raw cloud to tree table: cambium vs 3DFin (PyPI 3dfin, its CLI with --normalize) vs sylva-rs
# (PyPI sylva-rs: `sylva ground` then `sylva trees`), on the same file in the same run. Prints
# each tool's wall time (best of REPEATS) and peak memory, the speed ratios, and the tables
# compared: tree counts, trees with a DBH, DBH and height differences of paired trees, or, with
# TRUTH (a CSV with x,y,dbh_m[,height_m]), precision, recall and errors against it.
# usage: bench/compare_stems.sh [FILE] [TRUTH] [REPEATS] [X,Y,R]
# default FILE: ../shared/data/treels/pine_plot.laz, REPEATS 3; X,Y,R: compare only the trees
# within R m of (X, Y). KEEP=DIR keeps the three tables there.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
file=$(realpath "${1:-$root/../shared/data/treels/pine_plot.laz}")
truth=${2:-}
repeats=${3:-3}
plot=${4:-}
fin_venv=$root/bench/.venv-3dfin
sylva_venv=$root/bench/.venv-sylva
if [ ! -x "$fin_venv/bin/3DFin" ]; then
  python3 -m venv "$fin_venv"
  "$fin_venv/bin/pip" install -q --disable-pip-version-check 3dfin==0.6.0
fi
if [ ! -x "$sylva_venv/bin/sylva" ]; then
  python3 -m venv "$sylva_venv"
  "$sylva_venv/bin/pip" install -q --disable-pip-version-check sylva-rs==0.3.0
fi
cd "$root"
cargo build -q --release -p cambium-cli
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
name=$(basename "$file")
name=${name%.*}

# best wall time (s) and the peak RSS (MB) of its run, of REPEATS runs of "$@"; "failed -"
# (and the run's last lines on stderr) when it fails
timed() {
  local best="" mem=""
  for _ in $(seq "$repeats"); do
    /usr/bin/time -f "%e %M" -o "$tmp/time" "$@" > "$tmp/log" 2>&1 || { tail -n 3 "$tmp/log" >&2; echo "failed -"; return 0; }
    read -r t m < "$tmp/time"
    if [ -z "$best" ] || python3 -c "import sys; sys.exit(0 if $t < $best else 1)"; then
      best=$t; mem=$((m / 1024))
    fi
  done
  echo "$best $mem"
}

read -r t_ours m_ours < <(timed ./target/release/cambium inventory "$file" -o "$tmp/cambium.csv" -q)

# 3DFin: first its shipped defaults, then settings for a sparse single-scan plot.
fin_ini=$("$fin_venv/bin/python" -c "import three_d_fin, os; print(os.path.join(os.path.dirname(three_d_fin.__file__), '3DFinconfig.ini'))")
mkdir -p "$tmp/fin_default" "$tmp/fin"
if "$fin_venv/bin/3DFin" cli --normalize --export_txt "$file" "$tmp/fin_default" "$fin_ini" > "$tmp/fin_default.log" 2>&1; then
  fin_default="ran with its defaults: $(wc -l < "$tmp/fin_default/${name}_dbh_and_heights.txt") trees"
else
  fin_default="failed with its defaults: $(grep -a 'Error:' "$tmp/fin_default.log" | tail -n 1 || tail -n 1 "$tmp/fin_default.log")"
fi
# Coarser stripe voxels (DBSCAN's eps is sqrt(3) voxels: 2 cm voxels split a stem scanned from
# 5-10 m into pieces), fewer points per stem and per section, 5 of 16 sectors (a single scan sees
# half a stem), one peeling iteration.
sed -e 's/^number_of_iterations=.*/number_of_iterations=1/' \
    -e 's/^res_xy_stripe=.*/res_xy_stripe=0.05/' -e 's/^res_z_stripe=.*/res_z_stripe=0.05/' \
    -e 's/^number_of_points=.*/number_of_points=50/' \
    -e 's/^verticality_scale_stripe=.*/verticality_scale_stripe=0.2/' \
    -e 's/^verticality_scale_stems=.*/verticality_scale_stems=0.2/' \
    -e 's/^number_points_section=.*/number_points_section=20/' \
    -e 's/^m_number_sectors=.*/m_number_sectors=5/' "$fin_ini" > "$tmp/fin.ini"
read -r t_fin m_fin < <(timed "$fin_venv/bin/3DFin" cli --normalize --export_txt "$file" "$tmp/fin" "$tmp/fin.ini")

sylva() {
  "$sylva_venv/bin/sylva" --no-progress ground "$file" "$tmp/sylva_norm.laz" &&
    "$sylva_venv/bin/sylva" --no-progress trees "$tmp/sylva_norm.laz" -o "$tmp/sylva.csv"
}
export -f sylva
export file tmp sylva_venv
read -r t_sylva m_sylva < <(timed bash -c sylva)

echo "file:      $file ($(./target/release/cambium info "$file" --header-only | sed -n 's/^points  *\([0-9]*\)$/\1/p') points), $(nproc) cores"
echo "cambium:   $t_ours s, peak $m_ours MB  (cambium inventory FILE -o trees.csv)"
echo "3DFin:     $t_fin s, peak $m_fin MB  (3DFin 0.6.0 cli --normalize; it $fin_default)"
echo "sylva-rs:  $t_sylva s, peak $m_sylva MB  (sylva-rs 0.3.0 ground + trees)"
ratio() { [ "$1" = failed ] && echo "$2 failed" || python3 -c "print(f'{$1/$t_ours:.1f}x faster than $2')"; }
echo "ratio:     cambium is $(ratio "$t_fin" 3DFin), $(ratio "$t_sylva" sylva-rs)"
args=("$tmp/cambium.csv")
fin_table=$tmp/fin/${name}_dbh_and_heights.txt
[ "$t_fin" != failed ] && [ -f "$fin_table" ] && args+=(--3dfin "$fin_table")
[ "$t_sylva" != failed ] && [ -f "$tmp/sylva.csv" ] && args+=(--sylva "$tmp/sylva.csv")
if [ -n "$truth" ]; then
  args+=(--truth "$truth")
fi
if [ -n "$plot" ]; then
  args+=(--plot "$plot")
fi
if [ -n "${KEEP:-}" ]; then
  mkdir -p "$KEEP"
  cp "$tmp/cambium.csv" "$KEEP/"
  cp "$fin_table" "$tmp/sylva.csv" "$KEEP/" 2> /dev/null || true
fi
python3 "$root/bench/compare_stems.py" "${args[@]}"
