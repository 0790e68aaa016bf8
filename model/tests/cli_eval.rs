//! `trj eval --sequences` on files it cannot read: it fails naming the file, with the
//! operating system's reason given once (the error's message and its source used to both
//! carry it, so the printed chain repeated it).

use std::path::{Path, PathBuf};
use std::process::Command;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trj_cli_eval_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `trj eval` on one sequence file with the shipped TRJ weights; returns stderr.
fn eval_fails_on(sequence: &Path, out: &Path) -> String {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/trj.safetensors");
    let run = Command::new(env!("CARGO_BIN_EXE_trj"))
        .arg("eval")
        .arg("--sequences")
        .arg(sequence)
        .arg("--models")
        .arg(format!("TRJ={}", weights.display()))
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(
        !run.status.success(),
        "eval succeeded on {}:\n{}\n{stderr}",
        sequence.display(),
        String::from_utf8_lossy(&run.stdout)
    );
    stderr
}

#[test]
fn an_unreadable_sequence_file_is_named_with_the_reason_once() {
    let dir = temp_dir("unreadable");
    // A missing file, and a folder where a file should be: it opens, but reading it fails
    // inside the sequence loader.
    let missing = dir.join("missing.safetensors");
    let folder = dir.join("folder.safetensors");
    std::fs::create_dir_all(&folder).unwrap();
    for (path, reason) in [
        (&missing, std::fs::read(&missing).unwrap_err().to_string()),
        (&folder, std::fs::read(&folder).unwrap_err().to_string()),
    ] {
        let err = eval_fails_on(path, &dir.join("out"));
        let name = path.display().to_string();
        assert!(err.contains(&name), "{name} not named in {err:?}");
        assert_eq!(
            err.matches(&reason).count(),
            1,
            "{reason:?} should be printed once in {err:?}"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}
