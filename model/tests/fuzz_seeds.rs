//! The fuzz targets' seed corpora (`fuzz/seeds/`, and any crash a fuzz run finds goes there
//! too) replayed through the same paths as the targets in `fuzz/fuzz_targets/`: every file
//! gives a result or an error, never a panic. The valid seeds must load, so the targets start
//! from inputs that reach past the first check, and every crash a run found (`crash_*`) must be
//! refused with its reason: the importer catches a panic inside the glTF parser as a last
//! resort, which a game built with `panic = "abort"` cannot, so a caught panic is a failure
//! here.

use std::path::{Path, PathBuf};

use candle_core::Device;
use trj::mesh::{AxisConvention, CANONICAL_HEIGHT, GltfAnimations, Normalization};
use trj::motion::bvh::{Bvh, BvhLimits};
use trj::motion::gltf_clip::ClipOptions;
use trj::motion::retarget::{ImportOptions, retarget};
use trj::motion::{Joint, JointMap};
use trj::synth::ArtistRig;

fn seeds(kind: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/seeds")
        .join(kind);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no seeds in {}", dir.display());
    files
}

fn name(path: &Path) -> String {
    path.file_name().unwrap().to_string_lossy().into_owned()
}

/// A crash seed's error must be the importer's own, not a panic it caught.
fn refused_with_a_reason(path: &Path, error: &str) {
    if name(path).starts_with("crash_") {
        assert!(
            !error.contains("panic"),
            "{}: a panic was caught: {error}",
            name(path)
        );
    }
}

#[test]
fn bvh_seeds() {
    let limits = BvhLimits {
        max_file_bytes: 1 << 20,
        max_joints: 256,
        max_frames: 10_000,
        max_values: 200_000,
    };
    let mut parsed = 0;
    for path in seeds("bvh") {
        if let Ok(bvh) = Bvh::parse_bytes(&std::fs::read(&path).unwrap(), &limits) {
            parsed += 1;
            let _ = bvh.to_bvh_string();
            let _ = retarget(&bvh, &ImportOptions::default());
        }
    }
    assert!(parsed >= 2, "only {parsed} BVH seeds parse");
}

fn mesh_checks(mesh: &trj::mesh::TriMesh) {
    let _ = mesh.validate();
    let _ = Normalization::fit(&mesh.positions, AxisConvention::default(), CANONICAL_HEIGHT);
}

#[test]
fn obj_seeds() {
    for path in seeds("obj") {
        let bytes = std::fs::read(&path).unwrap();
        for load in [
            trj::mesh::load_obj_bytes,
            trj::mesh::load_obj_bytes_in_file_order,
        ] {
            match load(&bytes) {
                Ok(imported) => mesh_checks(&imported.mesh),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
    }
    let cube = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/obj/cube.obj"));
    let cube = trj::mesh::load_obj_bytes(&cube.unwrap()).unwrap();
    assert_eq!(cube.mesh.triangles.len(), 12);
}

#[test]
fn gltf_seeds() {
    let mut loaded = Vec::new();
    for path in seeds("gltf") {
        match trj::mesh::load_gltf_bytes(&std::fs::read(&path).unwrap(), None) {
            Ok(imported) => {
                mesh_checks(&imported.mesh);
                loaded.push(name(&path));
            }
            Err(e) => refused_with_a_reason(&path, &e.to_string()),
        }
    }
    for valid in ["stick_rig.glb", "tetrahedron.glb", "tetrahedron.gltf"] {
        assert!(
            loaded.iter().any(|n| n == valid),
            "{valid} does not load: {loaded:?}"
        );
    }
}

#[test]
fn gltf_clip_seeds() {
    let stick = JointMap {
        name: "stick".into(),
        pairs: Joint::ALL
            .iter()
            .map(|j| (*j, j.name().to_string()))
            .collect(),
    };
    let mut clips = 0;
    for path in seeds("gltf_clip") {
        let anims = match GltfAnimations::from_bytes(&std::fs::read(&path).unwrap(), None) {
            Ok(anims) => anims,
            Err(e) => {
                refused_with_a_reason(&path, &e.to_string());
                continue;
            }
        };
        for map in [None, Some(&stick)] {
            let Ok(rig) = ArtistRig::new(Path::new("seed.glb"), anims.clone(), map) else {
                continue;
            };
            for a in 0..rig.anims.animations().len().min(4) {
                clips += usize::from(rig.motion(a, &ClipOptions::default()).is_ok());
            }
        }
    }
    assert!(clips >= 1, "no seed gives a clip");
}

#[test]
fn weights_seeds() {
    let mut models = 0;
    for path in seeds("weights") {
        let bytes = std::fs::read(&path).unwrap();
        match trj::nn::model::TrjModel::from_bytes(bytes, &name(&path), &Device::Cpu) {
            Ok(_) => models += 1,
            Err(e) => refused_with_a_reason(&path, &e.to_string()),
        }
    }
    assert!(models >= 2, "only {models} weights seeds load");
}
