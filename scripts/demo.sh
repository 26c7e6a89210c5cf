#!/usr/bin/env bash
# The main job: the Martin & Moyce dam break (4,000 particles, adaptive sampling on), run headless
# for 0.2 s of simulated time (the surge reaches the far third of the tank), about a minute on two
# cores. Writes out/dam_break/stats.csv and particle snapshots (PLY) every 200 steps. It uses the
# CPU reference, which beats software Vulkan; on a machine with a GPU pass `--backend gpu`.
# Extra arguments go to the headless runner (later flags win).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
exec cargo run --release --example headless -- --scene dam_break --backend cpu --particles 4000 \
  --adaptive on --time 0.2 --snapshot-every 200 --out out/dam_break "$@"
