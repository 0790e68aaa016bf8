#!/usr/bin/env bash
# The project's test command, exactly as the README gives it. `.ci/run` calls this.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked
