//! `trj sequence`: a mesh sequence made elsewhere (OBJ frames and the BVH that moves them) as
//! a ground-truth sequence file that `trj eval --sequences` measures the networks on.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args as ClapArgs;
use glam::DVec3;
use trj::mesh::TriMesh;
use trj::motion::retarget::{ImportOptions, import_bvh_file};
use trj::synth::Sequence;
use trj::synth::sequence::SequenceIds;

/// Arguments of `trj sequence`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The mesh in its rest pose (the stick figure's T-pose, facing +Z, Y up): OBJ, glTF or
    /// GLB.
    #[arg(long)]
    pub rest: PathBuf,
    /// Folder of OBJ files, one per frame in file-name order, each with the rest mesh's
    /// vertices (in the rest file's order) and triangles, in the world of the motion.
    #[arg(long)]
    pub frames: PathBuf,
    /// The BVH that moves the frames, frame for frame from its first frame, in the same world
    /// (exported from the same scene); it may run on past the last mesh frame.
    #[arg(long)]
    pub motion: PathBuf,
    /// Frame rate of the mesh frames (the motion is resampled to it).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Metres per unit of the mesh files.
    #[arg(long, default_value_t = 1.0)]
    pub units: f64,
    /// Motion category the evaluation files the sequence under.
    #[arg(long, default_value = "external")]
    pub category: String,
    /// The sequence file to write (safetensors, the dataset's format).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `trj sequence`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.units.is_finite() && args.units > 0.0,
        "--units must be a positive number of metres, not {}",
        args.units
    );
    let scale = |p: &DVec3| *p * args.units;
    // The file's own vertex order: the frames are indexed by it (an OBJ read by first use
    // would permute them against a rest mesh read otherwise).
    let rest = trj::mesh::load_in_file_order(&args.rest)
        .with_context(|| format!("loading the rest mesh {}", args.rest.display()))?
        .mesh;
    let rest = TriMesh {
        positions: rest.positions.iter().map(scale).collect(),
        triangles: rest.triangles,
    };
    let files = frame_files(&args.frames)?;
    let mut frames = Vec::with_capacity(files.len());
    for file in &files {
        let mesh = trj::mesh::load_in_file_order(file)
            .with_context(|| format!("loading mesh frame {}", file.display()))?
            .mesh;
        anyhow::ensure!(
            mesh.triangles == rest.triangles,
            "{} has other triangles than the rest mesh ({} against {}): every frame must be \
             the rest mesh moved, vertex for vertex",
            file.display(),
            mesh.triangles.len(),
            rest.triangles.len()
        );
        frames.push(mesh.positions.iter().map(scale).collect::<Vec<_>>());
    }
    // The frames and the motion share one world and start together: no re-placing, no
    // dropped reference frame.
    let options = ImportOptions {
        output_fps: Some(args.fps),
        drop_reference_frame: Some(false),
        ground: false,
        recenter: false,
        face_forward: false,
        ..ImportOptions::default()
    };
    let imported = import_bvh_file(&args.motion, &options)
        .with_context(|| format!("importing {}", args.motion.display()))?;
    for w in &imported.report.warnings {
        println!("motion warning: {w}");
    }
    let stem = |p: &Path| {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let ids = SequenceIds {
        body: stem(&args.rest),
        clip: stem(&args.motion),
        category: args.category.clone(),
        split: "external".into(),
    };
    let motion = &imported.motion;
    let seq = Sequence::from_mesh_frames(&rest, &frames, motion, ids)
        .context("making the ground-truth sequence")?;
    let ratio = seq.height / motion.skeleton().height();
    println!(
        "{} frames of {} vertices and {} triangles at {} fps (the motion has {}); mesh {:.2} m \
         tall, the motion's stick figure {:.2} m",
        seq.frames(),
        seq.vertex_count(),
        seq.face_count(),
        args.fps,
        motion.len(),
        seq.height,
        motion.skeleton().height()
    );
    if !(0.8..=1.25).contains(&ratio) {
        println!(
            "warning: the mesh is {ratio:.2} times the motion's height: check --units (the \
             frames and the motion must share one world)"
        );
    }
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    seq.save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}

/// The OBJ files of a folder in file-name order, numbers by value (`f2` before `f10`).
fn frame_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading the frame folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e.to_string_lossy().eq_ignore_ascii_case("obj"))
        })
        .collect();
    files.sort_by_cached_key(|p| {
        let name = p
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let digits: String = name
            .chars()
            .rev()
            .take_while(char::is_ascii_digit)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        let prefix = name[..name.len() - digits.len()].to_string();
        (prefix, digits.parse::<u128>().ok(), name)
    });
    anyhow::ensure!(!files.is_empty(), "no OBJ file in {}", dir.display());
    Ok(files)
}
