//! Fuzz target: a user's glTF or GLB file (mesh, parts, skin and its bind pose), through the
//! importer and the checks a mesh gets before it is prepared, must give a mesh or an error,
//! never a panic, whatever the
//! bytes.
//!
//! From `model/` (with nightly, or `RUSTC_BOOTSTRAP=1` on stable; see RELIABILITY.md):
//! `cargo fuzz run -O gltf_parse fuzz/corpus/gltf_parse fuzz/seeds/gltf -- -runs=1000000`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(imported) = trj::mesh::load_gltf_bytes(data, None) {
        let _ = imported.mesh.validate();
        let _ = trj::mesh::Normalization::fit(
                &imported.mesh.positions,
                trj::mesh::AxisConvention::default(),
                trj::mesh::CANONICAL_HEIGHT,
            );
    }
});
