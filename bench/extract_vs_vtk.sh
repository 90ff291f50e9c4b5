#!/usr/bin/env bash
# The extraction issue's speed target, as whole commands on the same machine:
# `pss extract --stage predictor` (and predictor+corrector) against a Python
# script that reads the same file and runs VTK's vtkFlyingEdges3D. Prints the
# median wall time of each over N runs and the ratio pss / VTK.
# usage: bench/extract_vs_vtk.sh [VOLUME ISO] [RUNS]
set -euo pipefail
cd "$(dirname "$0")/.."
vol="${1:-data/cache/mni152_t1_197x233x189_u8.nii.gz}"
iso="${2:-90}"
runs="${3:-5}"
scripts/ensure-deps
[ -f "$vol" ] || data/fetch.sh mni
venv=target/bench-venv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import vtk" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q vtk
fi
cargo build --release -q -p pss-cli
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT

median() { sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }'; }
timeit() { # prints the median wall seconds of "$@" over $runs runs
  for _ in $(seq "$runs"); do
    s=$(date +%s.%N); "$@" >/dev/null 2>&1; e=$(date +%s.%N)
    awk -v s="$s" -v e="$e" 'BEGIN { print e - s }' 
  done | median
}
"$venv/bin/python" bench/flying_edges.py "$vol" "$iso" # warm the file cache, show counts
vtk_s=$(timeit "$venv/bin/python" bench/flying_edges.py "$vol" "$iso")
pred_s=$(timeit target/release/pss extract "$vol" --iso "$iso" --stage predictor -o "$out/p.ply")
corr_s=$(timeit target/release/pss extract "$vol" --iso "$iso" --stage corrector -o "$out/c.ply")
cpu_s=$(timeit target/release/pss extract "$vol" --iso "$iso" --stage predictor --backend cpu -o "$out/q.ply")
device=$(target/release/pss devices | head -1)
echo "volume: $vol, iso $iso, median of $runs runs, $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
echo "OpenCL: $device"
printf "| command | wall s | ratio to VTK Flying Edges |\n|---|---|---|\n"
printf "| python + vtkFlyingEdges3D | %.3f | 1.00 |\n" "$vtk_s"
printf "| pss extract --stage predictor (OpenCL) | %.3f | %.2f |\n" "$pred_s" "$(awk -v a="$pred_s" -v b="$vtk_s" 'BEGIN { print a / b }')"
printf "| pss extract --stage predictor --backend cpu | %.3f | %.2f |\n" "$cpu_s" "$(awk -v a="$cpu_s" -v b="$vtk_s" 'BEGIN { print a / b }')"
printf "| pss extract (predictor + corrector, OpenCL) | %.3f | %.2f |\n" "$corr_s" "$(awk -v a="$corr_s" -v b="$vtk_s" 'BEGIN { print a / b }')"
