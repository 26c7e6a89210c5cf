#!/usr/bin/env bash
# Runs the whole test suite (unit, reference validation, headless runner) on a fresh Debian machine.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
exec cargo test --release "$@"
