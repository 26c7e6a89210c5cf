#!/usr/bin/env bash
# The demo: the Martin & Moyce dam break.
# - With a display (DISPLAY or WAYLAND_DISPLAY set): opens the window with the egui panel
#   (`cargo run --release --features egui,avian --example dam_break`).
# - Without one: runs the same scene headless on the GPU engine (lavapipe when there is no GPU)
#   with the divergence-free solver, through the metaball material, and writes frames (PNG) of the
#   whole surge (1.0 s: it reaches the far wall and rises back), statistics (CSV) and particle
#   snapshots (PLY) to out/dam_break/, saying so at the end (2,000 particles: about eight minutes on
#   two cores with software Vulkan).
# Both branches build with `--features egui,avian`, like scripts/test.sh, so the two commands share one
# build. Extra arguments go to the example or the runner (later flags win).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
if [ -n "${DISPLAY:-}${WAYLAND_DISPLAY:-}" ] && [ -z "${SPH_HEADLESS:-}" ]; then
  exec cargo run --release --features egui,avian --example dam_break -- "$@"
fi
echo "demo: no display (DISPLAY is not set): running the dam break headless, output in out/dam_break/" >&2
export WGPU_ADAPTER_NAME="${WGPU_ADAPTER_NAME:-llvmpipe}"
cargo run --release --features egui,avian --example headless -- --scene dam_break --particles 2000 --adaptive on --solver dfsph --time 1.0 \
  --render-every 25 --size 640x360 --snapshot-every 200 --stats-every 5 --out out/dam_break "$@"
echo "demo: frames out/dam_break/frame_*.png, statistics out/dam_break/stats.csv, snapshots out/dam_break/particles_*.ply" >&2
