//! Fuzz target: the BVH parser and the retargeting behind it must never panic, whatever the
//! bytes.
//!
//! From `model/` (with nightly, or `RUSTC_BOOTSTRAP=1` on stable; see RELIABILITY.md):
//! `cargo fuzz run -O bvh_parse fuzz/corpus/bvh_parse fuzz/seeds/bvh -- -runs=1000000`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use trj::motion::bvh::{Bvh, BvhLimits};
use trj::motion::retarget::{ImportOptions, retarget};

fuzz_target!(|data: &[u8]| {
    // Small limits keep each run fast; they are exercised as error paths too.
    let limits = BvhLimits {
        max_file_bytes: 1 << 20,
        max_joints: 256,
        max_frames: 10_000,
        max_values: 200_000,
    };
    if let Ok(bvh) = Bvh::parse_bytes(data, &limits) {
        let _ = bvh.to_bvh_string();
        let _ = retarget(&bvh, &ImportOptions::default());
    }
});
