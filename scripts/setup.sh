#!/usr/bin/env bash
# Set-up shared by scripts/demo.sh and scripts/test.sh: makes a fresh Debian 12 machine ready.
# - Debian packages: the software Vulkan driver (lavapipe) and the loader for the GPU tier,
#   pkg-config for -sys crates. Installed only when missing; needs root (or sudo).
# - A Rust toolchain (cargo); installed with rustup when missing.
# - A private XDG_RUNTIME_DIR when none is set.
set -euo pipefail

need=()
for pkg in mesa-vulkan-drivers libvulkan1 pkg-config; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing ${need[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

if ! command -v cargo >/dev/null 2>&1; then
  [ -f "$HOME/.cargo/env" ] && . "$HOME/.cargo/env"
fi
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: installing the Rust toolchain with rustup" >&2
  curl --proto '=https' --tlsv1.2 -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal --default-toolchain 1.95.0
  . "$HOME/.cargo/env"
fi

# Vulkan's window-system layer wants a private runtime directory even without a window (otherwise
# every GPU program prints "error: XDG_RUNTIME_DIR is invalid" lines: the tests, the headless demo).
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
  XDG_RUNTIME_DIR="$(mktemp -d)"
  export XDG_RUNTIME_DIR
fi
