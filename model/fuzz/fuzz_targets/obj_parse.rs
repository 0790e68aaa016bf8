//! Fuzz target: a user's OBJ file, through the importer and the checks a mesh gets before it
//! is prepared, must give a mesh or an error, never a panic, whatever the
//! bytes.
//!
//! From `model/` (with nightly, or `RUSTC_BOOTSTRAP=1` on stable; see RELIABILITY.md):
//! `cargo fuzz run -O obj_parse fuzz/corpus/obj_parse fuzz/seeds/obj -- -runs=1000000`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for load in [trj::mesh::load_obj_bytes, trj::mesh::load_obj_bytes_in_file_order] {
        if let Ok(imported) = load(data) {
            let _ = imported.mesh.validate();
            let _ = trj::mesh::Normalization::fit(
                &imported.mesh.positions,
                trj::mesh::AxisConvention::default(),
                trj::mesh::CANONICAL_HEIGHT,
            );
        }
    }
});
