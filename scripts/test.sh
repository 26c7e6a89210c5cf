#!/usr/bin/env bash
# Runs the whole test suite (unit, reference validation, GPU contract tests, headless apps and
# images, the runner, the examples) on a fresh Debian machine. The `egui` and `avian` features are on so the
# panel, the avian coupling and every example build.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
# The GPU tiers run on lavapipe (software Vulkan) unless WGPU_ADAPTER_NAME names another adapter.
export WGPU_ADAPTER_NAME="${WGPU_ADAPTER_NAME:-llvmpipe}"
exec cargo test --release --features egui,avian "$@"
