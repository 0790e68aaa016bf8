//! What a game pulls in with `bevy_trj`: only what it needs at run time. The plugin depends
//! on `trj` without its `tools` feature, so the command line, training, dataset and chart
//! crates stay out of a game's build.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

/// Crates of the tools that a game must not build (and `image` must come in one version).
const TOOLS_ONLY: [&str; 7] = [
    "clap",
    "plotters",
    "indicatif",
    "tiny-skia",
    "fast-surface-nets",
    "mimalloc",
    "anyhow",
];

/// `name version` of every crate in `package`'s normal dependency tree.
fn normal_tree(package: &str) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(cargo)
        .current_dir(&root)
        .args([
            "tree", "--locked", "-e", "normal", "--prefix", "none", "-p", package,
        ])
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| {
            let mut words = l.split_whitespace();
            Some(format!("{} {}", words.next()?, words.next()?))
        })
        .collect()
}

#[test]
fn the_plugin_pulls_in_none_of_the_tools_crates() {
    let tree = normal_tree("bevy_trj");
    assert!(tree.iter().any(|c| c.starts_with("trj ")), "{tree:?}");
    let found: Vec<&String> = tree
        .iter()
        .filter(|c| TOOLS_ONLY.iter().any(|t| c.split(' ').next() == Some(*t)))
        .collect();
    assert!(found.is_empty(), "bevy_trj's normal tree holds {found:?}");
    let images: Vec<&String> = tree.iter().filter(|c| c.starts_with("image ")).collect();
    assert!(images.len() <= 1, "several versions of image: {images:?}");
}

#[test]
fn the_tool_does_pull_them_in() {
    // The check above would pass on a broken `cargo tree` that printed nothing useful; the
    // tool's own tree has them.
    let tree = normal_tree("trj");
    for t in ["clap", "plotters", "indicatif"] {
        assert!(tree.iter().any(|c| c.starts_with(&format!("{t} "))), "{t}");
    }
}
