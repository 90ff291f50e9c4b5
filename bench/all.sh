#!/usr/bin/env bash
# One command for the whole benchmark report: installs the peers into a venv
# under target/ (never needed by the tests; a peer that fails to install is
# reported as missing), fetches the data, builds pss and runs bench/all.py,
# which rewrites the generated part of BENCHMARKS.md and bench/plots/*.png.
# usage: bench/all.sh [--large]    (--large adds a 384^3 volume)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/ensure-deps
data/fetch.sh mni horse dragon
venv=target/bench-venv
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
dpkg -s libusb-1.0-0 >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null; } || true
for pkg in numpy:numpy vtk:vtk scikit-image:skimage open3d:open3d cgal:CGAL pymeshlab:pymeshlab; do
  name="${pkg%%:*}"; module="${pkg##*:}"
  "$venv/bin/python" -c "import $module" 2>/dev/null || "$venv/bin/pip" install -q "$name" \
    || echo "bench: $name failed to install; it is reported as missing" >&2
done
cargo build --release -q -p pss-cli
exec "$venv/bin/python" bench/all.py target/release/pss "$@"
