//! `trj inspect` end to end: the report on a real mesh, and a non-zero exit with the reason.

use std::process::Command;

fn trj() -> Command {
    Command::new(env!("CARGO_BIN_EXE_trj"))
}

#[test]
fn inspect_reports_a_mesh() {
    let Some(path) = trj::data::shared_file("characters/Fox.glb") else {
        return;
    };
    let out = trj()
        .args(["inspect", "--wks-k", "8"])
        .arg(&path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needle in [
        "1728 vertices, 576 triangles",
        "welded         290 vertices",
        "components     1",
        "rest rebuild",
        "factorisation",
        "wks            k = 8",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
}

#[test]
fn inspect_fails_clearly_on_bad_input() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mesh_bad");
    let out = trj()
        .arg("inspect")
        .arg(dir.join("accessor_overrun.gltf"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("accessor 0 claims"), "{err}");
    let out = trj()
        .arg("inspect")
        .arg(dir.join("does_not_exist.obj"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
}
