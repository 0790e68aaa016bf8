#!/usr/bin/env bash
# The project's test command, exactly as the README gives it. `.ci/run` calls this.
set -euo pipefail
cd "$(dirname "$0")/.."
# What the demo's screenshot test renders with (Xvfb, software Vulkan); best effort: without
# them that one test skips with a message.
bash ci/install-demo-deps.sh || true
# A one-off build keeps no incremental state (it would only take disk).
export CARGO_INCREMENTAL=0
cargo test --workspace --locked
# The docs build without warnings (missing docs, broken links). bevy_trj alone first: that
# also builds `trj` the way a game gets it, without the `tools` feature.
export RUSTDOCFLAGS="-D warnings"
cargo doc --no-deps --locked -p bevy_trj
cargo doc --no-deps --locked -p trj
# The library crates package for crates.io (what they include is theirs: weights, font).
cargo package --no-verify --locked -p trj -p bevy_trj
