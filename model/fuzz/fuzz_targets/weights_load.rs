//! Fuzz target: a weights file (safetensors with the model's metadata) must load or be
//! refused with an error, never panic or allocate without bound, whatever the
//! bytes.
//!
//! From `model/` (with nightly, or `RUSTC_BOOTSTRAP=1` on stable; see RELIABILITY.md):
//! `cargo fuzz run -O weights_load fuzz/corpus/weights_load fuzz/seeds/weights -- -runs=1000000`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = trj::nn::model::TrjModel::from_bytes(data.to_vec(), "fuzz", &candle_core::Device::Cpu);
});
