//! Fuzz target: the animations of a rigged glTF or GLB, read as stick-figure clips (the
//! skin's joints mapped by name, each animation sampled), must give clips or errors, never a
//! panic, whatever the
//! bytes.
//!
//! From `model/` (with nightly, or `RUSTC_BOOTSTRAP=1` on stable; see RELIABILITY.md):
//! `cargo fuzz run -O gltf_clip fuzz/corpus/gltf_clip fuzz/seeds/gltf_clip -- -runs=1000000`.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use trj::mesh::GltfAnimations;
use trj::motion::gltf_clip::ClipOptions;
use trj::motion::JointMap;
use trj::motion::skeleton::Joint;
use trj::synth::artist_clip::ArtistRig;

fuzz_target!(|data: &[u8]| {
    let Ok(anims) = GltfAnimations::from_bytes(data, None) else {
        return;
    };
    // The seeds name their joints after the stick figure's; real rigs are detected.
    let stick = JointMap {
        name: "stick".into(),
        pairs: Joint::ALL.iter().map(|j| (*j, j.name().to_string())).collect(),
    };
    for map in [None, Some(&stick)] {
        let Ok(rig) = ArtistRig::new(Path::new("fuzz.glb"), anims.clone(), map) else {
            continue;
        };
        for a in 0..rig.anims.animations().len().min(4) {
            let _ = rig.motion(a, &ClipOptions::default());
        }
    }
});
