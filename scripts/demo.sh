#!/usr/bin/env bash
# The main job: the Martin & Moyce dam break (8,000 particles, adaptive sampling on), run headless
# on the CPU reference solver for 0.25 s of simulated time. Writes out/dam_break/stats.csv and
# particle snapshots (PLY) every 200 steps. Extra arguments go to the headless runner.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
exec cargo run --release --example headless -- --scene dam_break --backend cpu --particles 8000 \
  --adaptive on --time 0.25 --snapshot-every 200 --out out/dam_break "$@"
