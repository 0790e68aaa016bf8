//! The oracle of the placement of parts: each character's ground-truth Jacobians through the
//! Poisson solve and [`trj::spatial::placement::Placement`], against the ground truth, on characters
//! made of separate pieces driven by their own skins. What the placement alone costs, before
//! any network: no network can win it back.
//!
//! `cargo run --release -p trj --example parts_oracle -- [MOCAP] [CHARACTER.glb...]`
//! (defaults: `../shared/data/mocap`, and every skinned humanoid under
//! `../shared/data/characters`). Each character plays the first clip of every category,
//! at most 4 s of it at 30 fps. Two generated bodies cut into pieces at their joints come
//! first: one whose pieces deform with the skin, one whose pieces move rigidly with their
//! bones (a robot).

use std::path::{Path, PathBuf};

use trj::learn::eval::OracleError;
use trj::motion::Motion;
use trj::motion::library::{Library, LibraryOptions};
use trj::synth::sequence::SequenceIds;
use trj::synth::skin::cut_at_joints;
use trj::synth::{Body, BodyOptions, Driven, RiggedCharacter, Sequence, SequenceOptions};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mocap = PathBuf::from(args.next().unwrap_or_else(|| "../shared/data/mocap".into()));
    let mut files: Vec<PathBuf> = args.map(PathBuf::from).collect();
    if files.is_empty() {
        let root = Path::new("../shared/data/characters");
        files.push(root.join("CesiumMan.glb"));
        for group in ["modular_men", "modular_women", "animated"] {
            let mut found: Vec<PathBuf> = std::fs::read_dir(root.join("quaternius").join(group))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "glb"))
                .collect();
            found.sort();
            files.extend(found);
        }
    }
    let library = Library::load(&mocap, &LibraryOptions::default())?;
    let clips: Vec<(String, Motion)> = library
        .categories()
        .into_iter()
        .filter_map(|c| library.in_category(c).next())
        .map(|clip| {
            let m = clip.motion.resample(30.0)?;
            let m = m.trim(0.0, m.duration().min(4.0))?;
            Ok((clip.name.clone(), m))
        })
        .collect::<anyhow::Result<_>>()?;
    println!(
        "{:<34} {:>6} {:>7} {:>9} {:>10} {:>10}",
        "character", "pieces", "faces", "v2v (cm)", "worst frm", "worst vtx"
    );
    let body = Body::generate(&BodyOptions {
        faces: 3000,
        ..Default::default()
    })?;
    for (name, rigid) in [
        ("generated, cut, skinned", false),
        ("generated, cut, rigid", true),
    ] {
        let cut = cut_at_joints(&body.mesh, &body.weights, rigid, 0.01);
        let driven = cut.driven(&body);
        report(name, &driven, &clips)?;
    }
    for file in &files {
        match RiggedCharacter::load(file, None) {
            Ok(c) => {
                let name = file
                    .strip_prefix("../shared/data/characters")
                    .unwrap_or(file)
                    .display()
                    .to_string();
                report(&name, &c.driven(), &clips)?;
            }
            Err(e) => println!("{}: skipped: {e}", file.display()),
        }
    }
    Ok(())
}

/// Drives `driven` through every clip and prints the oracle over all their frames.
fn report(name: &str, driven: &Driven<'_>, clips: &[(String, Motion)]) -> anyhow::Result<()> {
    let mut all = OracleError::default();
    let mut pieces = 0;
    let mut worst_clip = String::new();
    for (clip, motion) in clips {
        let ids = SequenceIds {
            body: name.into(),
            clip: clip.clone(),
            category: String::new(),
            split: "oracle".into(),
        };
        let options = SequenceOptions {
            soft_tissue: false,
            ..Default::default()
        };
        let seq = Sequence::drive(driven, motion, ids, &options)?;
        let o = seq.oracle()?;
        pieces = o.pieces;
        if o.worst_frame_cm > all.worst_frame_cm {
            worst_clip = clip.clone();
        }
        all.v2v_cm += o.v2v_cm * o.frames as f64;
        all.frames += o.frames;
        all.worst_frame_cm = all.worst_frame_cm.max(o.worst_frame_cm);
        all.worst_vertex_cm = all.worst_vertex_cm.max(o.worst_vertex_cm);
    }
    all.v2v_cm /= all.frames.max(1) as f64;
    println!(
        "{name:<34} {pieces:>6} {:>7} {:>9.3} {:>10.3} {:>10.3}  (worst frame in {worst_clip})",
        driven.mesh.triangles.len(),
        all.v2v_cm,
        all.worst_frame_cm,
        all.worst_vertex_cm
    );
    Ok(())
}
