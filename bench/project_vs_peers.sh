#!/usr/bin/env bash
# Runs `pss project` beside Open3D's smooth_mls, CGAL's jet_smooth_point_set
# and MeshLab's MLS projections (APSS, RIMLS; run in a child process)
# on noisy analytic clouds and on the horse and dragon; installs the peers
# into a venv under target/ (never needed by the tests).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/ensure-deps
data/fetch.sh horse dragon
venv=target/bench-venv
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
if ! "$venv/bin/python" -c "import open3d, CGAL, numpy, pymeshlab" 2>/dev/null; then
  dpkg -s libusb-1.0-0 >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null; }
  "$venv/bin/pip" install -q numpy open3d cgal pymeshlab || echo "some peers failed to install: they are reported as missing" >&2
fi
cargo build --release -q -p pss-cli
exec "$venv/bin/python" bench/project_vs_peers.py target/release/pss data/cache/horse_48485v.ply data/cache/dragon_vrip_res2_100250v.ply.gz
