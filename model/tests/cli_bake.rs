//! `trj bake` from any folder: the shipped weights are embedded in the tool, so it needs no
//! file of the repository, and `--weights FILE` with the same weights gives the same bake.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(relative)
}

fn bake(dir: &Path, out: &str, extra: &[&str]) -> Vec<u8> {
    let result = Command::new(env!("CARGO_BIN_EXE_trj"))
        .current_dir(dir)
        .arg("bake")
        .arg("--mesh")
        .arg(repo("assets/avatars/bob.obj"))
        .arg("--motion")
        .arg(repo("assets/motions/walk/cmu_02_01_walk.bvh"))
        .args(["--frames", "8", "--strip", "0", "--out", out])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        result.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&result.stdout),
        String::from_utf8_lossy(&result.stderr)
    );
    std::fs::read(dir.join(out)).unwrap()
}

#[test]
fn bake_works_outside_the_repository_with_the_embedded_weights() {
    // A folder with no model/weights below it.
    let dir = std::env::temp_dir().join(format!("trj_cli_bake_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    assert!(!dir.join("model/weights/trj.safetensors").exists());
    let embedded = bake(&dir, "embedded.glb", &[]);
    let weights = repo("model/weights/trj.safetensors");
    let from_file = bake(&dir, "file.glb", &["--weights", weights.to_str().unwrap()]);
    assert!(embedded.len() > 1000);
    assert_eq!(
        embedded, from_file,
        "the embedded weights are the shipped file"
    );
    let njf = bake(&dir, "njf.glb", &["--weights", "shipped:njf"]);
    assert_ne!(njf, embedded, "shipped:njf is another model");
    let bad = Command::new(env!("CARGO_BIN_EXE_trj"))
        .current_dir(&dir)
        .args([
            "bake", "--mesh", "m.obj", "--motion", "c.bvh", "--out", "x.glb",
        ])
        .args(["--weights", "shipped:nope"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no shipped model"));
    std::fs::remove_dir_all(&dir).ok();
}
