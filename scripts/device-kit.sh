#!/usr/bin/env bash
# Builds, on this machine, what a session lent a GPU machine (the tool `device`) needs to take
# every GPU figure the open issues ask for in one call of at most 10 minutes: the device machine
# has no Rust toolchain and no network, so the binaries travel ready-made.
#
#   scripts/device-kit.sh            # here: ~10 min (four builds of the crate, warm target dir)
#   device run, carry [".device-kit"], command "bash scripts/device-run.sh", timeout_s 600
#
# It writes .device-kit/ (ignored through .git/info/exclude, ~48 MiB):
# - debs/: the Vulkan loader (libvulkan1), which that machine lacks; its NVIDIA driver is there.
# - bench-<scheme>.xz, stripped and compressed: `bench` built with each neighbour-search scheme
#   that the issue-10 measurement left to a hardware GPU (src/neighbours.rs: MAX_LEVELS,
#   LEVEL_RATIO, CELLS_PER_RADIUS, X_CELLS_PER_CELL, TABLE_BUCKETS_PER_PARTICLE), from the working
#   tree as it is (uncommitted edits included); a scheme may also apply a patch of
#   scripts/device-variants/ (bench-batched: the neighbour visits in batches, README there).
#   The main one also takes `bench --interactive` there: the plugin in a Bevy app, drawn every
#   frame at 1280x720 under the default frame-budget pacing (issue 12: real time on a GPU).
# Everything is built with the test suite's features (egui,avian): the dependencies are then the
# ones CI keeps warm in the target dir.
# scripts/device-run.sh (tracked, so it travels without being carried) runs them there.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
KIT=.device-kit
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/bevy_adaptive_sph-target}"
mkdir -p .git/info
grep -qx "/$KIT/" .git/info/exclude 2>/dev/null || echo "/$KIT/" >> .git/info/exclude
rm -rf "$KIT"
mkdir -p "$KIT/debs"
(cd "$KIT/debs" && { apt-get download libvulkan1 >/dev/null 2>&1 || { apt-get update -qq && apt-get download libvulkan1; }; })

# name, levels, ratio, cells per radius, cells along x per cell, table buckets per particle; the
# first is the crate's own
# (checked against the source); the second stays at or below 2.5 candidates per neighbour over the
# whole adaptive dam break (1.2x the GPU time on lavapipe); the third is the scheme before the
# narrow cells along x; the fourth is the main scheme with scripts/device-variants/<name>.patch
# applied (a seventh field: the patch must apply, or the kit stops).
SCHEMES=("main 4 2.0 2.0 4 4" "l6r141c2x4 6 1.41421356 2.0 4 4" "l4r2c2x1 4 2.0 2.0 1 2" "batched 4 2.0 2.0 4 4 neighbours-batched")
# The five lines of src/neighbours.rs that a scheme rewrites.
consts() { # levels ratio cells x-cells buckets
  printf '%s\n' "pub const MAX_LEVELS: usize = $1;" "pub const LEVEL_RATIO: f32 = $2;" "pub const CELLS_PER_RADIUS: f32 = $3;" "pub const X_CELLS_PER_CELL: u32 = $4;" "pub const TABLE_BUCKETS_PER_PARTICLE: u32 = $5;"
}
has_scheme() { # file levels ratio cells x-cells buckets
  local line
  while IFS= read -r line; do grep -qxF "$line" "$1" || return 1; done < <(consts "$2" "$3" "$4" "$5" "$6")
}
read -r _ levels ratio cells xcells buckets <<<"${SCHEMES[0]}"
has_scheme src/neighbours.rs "$levels" "$ratio" "$cells" "$xcells" "$buckets" || { echo "device-kit: src/neighbours.rs is not the scheme '${SCHEMES[0]}': update SCHEMES" >&2; exit 1; }

pack() { # built binary, kit name
  strip -o "$KIT/$2" "$CARGO_TARGET_DIR/release/examples/$1"
  xz -T0 -6 "$KIT/$2"
}

for scheme in "${SCHEMES[@]}"; do
  read -r name levels ratio cells xcells buckets patch <<<"$scheme"
  if [ "$name" = main ]; then
    dir=$ROOT
  else
    # A copy of the working tree with the scheme's five constants (cargo rebuilds only the crate).
    dir=/tmp/sph-device-kit-$name
    rm -rf "$dir"
    mkdir -p "$dir"
    # Existing files only (a tracked file deleted here is not copied); Cargo.lock is tracked, so
    # the copy builds against the same dependency versions.
    git ls-files -co --exclude-standard -z | while IFS= read -r -d '' f; do [ -e "$f" ] && printf '%s\0' "$f"; done | xargs -0 cp --parents -t "$dir"
    sed -i -e "s/^pub const MAX_LEVELS: usize = .*;/pub const MAX_LEVELS: usize = $levels;/" \
           -e "s/^pub const LEVEL_RATIO: f32 = .*;/pub const LEVEL_RATIO: f32 = $ratio;/" \
           -e "s/^pub const CELLS_PER_RADIUS: f32 = .*;/pub const CELLS_PER_RADIUS: f32 = $cells;/" \
           -e "s/^pub const X_CELLS_PER_CELL: u32 = .*;/pub const X_CELLS_PER_CELL: u32 = $xcells;/" \
           -e "s/^pub const TABLE_BUCKETS_PER_PARTICLE: u32 = .*;/pub const TABLE_BUCKETS_PER_PARTICLE: u32 = $buckets;/" "$dir/src/neighbours.rs"
    has_scheme "$dir/src/neighbours.rs" "$levels" "$ratio" "$cells" "$xcells" "$buckets" || { echo "device-kit: the scheme $name was not written into the copy's src/neighbours.rs" >&2; exit 1; }
    if [ -n "${patch:-}" ]; then
      (cd "$dir" && patch -p1 -s --no-backup-if-mismatch < "$ROOT/scripts/device-variants/$patch.patch") || { echo "device-kit: scripts/device-variants/$patch.patch does not apply to the working tree: remake it (README there)" >&2; exit 1; }
    fi
  fi
  echo "device-kit: building bench ($name: $levels levels x$ratio, R/$cells cells, $xcells along x per cell, $buckets buckets per particle)" >&2
  (cd "$dir" && cargo build -q --release --features egui,avian --example bench)
  pack bench "bench-$name"
  [ "$dir" = "$ROOT" ] || rm -rf "$dir"
done
du -sh "$KIT"
echo "device-kit: ready; carry .device-kit and run scripts/device-run.sh there" >&2
