//! The clip library: categories by folder, metadata, and the clips shipped in assets/.

mod motion_common;

use std::path::PathBuf;

use trj::motion::library::{Library, LibraryOptions, UNCATEGORIZED};
use trj::motion::retarget::Family;

fn assets() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/motions")
}

#[test]
fn shipped_clips_load_into_categories() {
    let lib = Library::load(assets(), &LibraryOptions::default()).unwrap();
    assert!(lib.failures.is_empty(), "{:?}", lib.failures);
    let cats = lib.categories();
    for c in [
        "dance",
        "hop",
        "jump",
        "jumping_jacks",
        "punch",
        "run",
        "walk",
    ] {
        assert!(cats.contains(&c), "missing category {c}: {cats:?}");
    }
    for clip in &lib.clips {
        assert_eq!(clip.family(), Family::Trj, "{}", clip.name);
        assert_eq!(clip.fps(), 30.0);
        assert_eq!(clip.source_fps().round(), 30.0);
        assert!(
            clip.duration() > 1.0,
            "{}: {} s",
            clip.name,
            clip.duration()
        );
        assert!(clip.source.starts_with(&clip.category));
    }
    let walk = lib.get("cmu_02_01_walk").unwrap();
    assert_eq!(walk.category, "walk");
    let speed = walk.motion.root_travel() / walk.duration();
    assert!((0.5..2.0).contains(&speed), "walk at {speed}");
    assert_eq!(lib.in_category("walk").count(), 1);
    assert!(
        std::fs::read_to_string(assets().join("CREDITS.md"))
            .unwrap()
            .contains("mocap.cs.cmu.edu")
    );
}

#[test]
fn failures_are_reported_not_fatal() {
    let dir = std::env::temp_dir().join(format!("trj_motion_library_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("walk")).unwrap();
    std::fs::copy(
        assets().join("walk/cmu_02_01_walk.bvh"),
        dir.join("walk/good.bvh"),
    )
    .unwrap();
    std::fs::write(dir.join("broken.BVH"), "HIERARCHY\nROOT x\n{\n").unwrap();
    std::fs::write(dir.join("notes.txt"), "not a clip").unwrap();
    let lib = Library::load(&dir, &LibraryOptions::default()).unwrap();
    assert_eq!(lib.clips.len(), 1);
    assert_eq!(lib.failures.len(), 1);
    assert!(lib.failures[0].error.contains("unexpected end of file"));
    assert!(Library::load(dir.join("missing"), &LibraryOptions::default()).is_err());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = UNCATEGORIZED;
}

#[test]
fn shared_mocap_library_with_fps_override() {
    let Some(data) = motion_common::shared_data() else {
        return;
    };
    let mut options = LibraryOptions::default();
    options
        .source_fps
        .insert("cmu_salsa_aclstm10_daz.bvh".into(), 60.0);
    let lib = Library::load(data.join("mocap"), &options).unwrap();
    assert!(lib.failures.is_empty(), "{:?}", lib.failures);
    assert_eq!(lib.clips.len(), motion_common::mocap_files(&data).len());
    assert_eq!(lib.in_category("walk").count(), 5);
    let salsa = lib.get("cmu_salsa_aclstm10_daz").unwrap();
    assert_eq!(salsa.source_fps(), 60.0);
    assert!(
        (salsa.duration() - 19.95).abs() < 0.1,
        "{}",
        salsa.duration()
    );
}
