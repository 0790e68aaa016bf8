#!/usr/bin/env bash
# The project's test command, exactly as the README gives it. `.ci/run` calls this.
set -euo pipefail
cd "$(dirname "$0")/.."
# What the demo's screenshot test renders with (Xvfb, software Vulkan); best effort: without
# them that one test skips with a message.
bash ci/install-demo-deps.sh || true
cargo test --workspace --locked
