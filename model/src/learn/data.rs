//! Where the project's external public data lives (mocap clips, characters, meshes).

use std::path::PathBuf;

/// The shared data folder: `$TRJ_SHARED_DATA` if set, else `shared/data` beside the
/// repository root. `None` when neither exists, so tests and tools can skip with a reason.
pub fn shared_data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("TRJ_SHARED_DATA") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    };
    dir.is_dir().then_some(dir)
}

/// A file under the shared data folder, or `None` (with a printed `SKIPPED` reason) when the
/// folder or the file is absent. For tests that must skip cleanly without the data.
pub fn shared_file(relative: &str) -> Option<PathBuf> {
    let found = shared_data_dir()
        .map(|d| d.join(relative))
        .filter(|p| p.exists());
    if found.is_none() {
        eprintln!(
            "SKIPPED: shared data file {relative} not found (set TRJ_SHARED_DATA to the data folder)"
        );
    }
    found
}
