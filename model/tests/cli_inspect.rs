//! The `trj` tool end to end: `inspect` reports a mesh and exits non-zero with the reason on bad
//! input; `proxy` measures the error a proxy adds on the shipped artist-rigged character.

use std::process::Command;

fn trj() -> Command {
    Command::new(env!("CARGO_BIN_EXE_trj"))
}

#[test]
fn inspect_reports_a_mesh() {
    let Some(path) = trj::learn::data::shared_file("characters/Fox.glb") else {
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
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot read"), "{err}");
    // The operating system's reason once, not again from the error's source.
    let reason = std::fs::read(dir.join("does_not_exist.obj"))
        .unwrap_err()
        .to_string();
    assert_eq!(err.matches(&reason).count(), 1, "{err}");
}

#[test]
fn proxy_measures_the_error_it_adds_on_an_artist_rigged_character() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = trj()
        .current_dir(&root)
        .args([
            "proxy",
            "--rigged",
            "assets/avatars/CesiumMan.glb",
            "--budgets",
            "2000",
            "--frames",
            "40",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("CesiumMan (its own skin) of 4672 faces"),
        "{text}"
    );
    // | budget | proxy faces | build | transfer | added v2v (cm) | ...
    let row = text
        .lines()
        .find(|l| l.starts_with("| 2000 |"))
        .unwrap_or_else(|| panic!("no row for the budget in\n{text}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert_eq!(cells[2], "2000", "{row}");
    let added: f64 = cells[5].parse().unwrap();
    assert!(added > 0.0 && added < 0.3, "added v2v {added} cm: {row}");
}
