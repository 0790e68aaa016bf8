//! `trj bake`: animate any mesh with a clip and write a standard glTF (morph-target
//! animation) plus a PNG strip of frames.

use anyhow::Context;
use candle_core::Device;
use clap::Args as ClapArgs;
use std::path::PathBuf;
use std::sync::Arc;
use trj::inference::Animator;
use trj::mesh::{self, Axis, AxisConvention, PrepareOptions, Surface};
use trj::model::TrjModel;
use trj::motion::features::root_transform;
use trj::motion::gltf_clip::ClipOptions;
use trj::motion::retarget::import_bvh_file;
use trj::motion::{ImportOptions, RestEstimate, RestPose};
use trj::synth::ArtistRig;
use trj::synth::preview::{View, mesh_strip, save_png};

/// Arguments of `trj bake`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The mesh to animate (OBJ, glTF or GLB).
    #[arg(long)]
    pub mesh: PathBuf,
    /// The motion (BVH, any supported skeleton; or a skinned glTF/GLB with --animation).
    #[arg(long)]
    pub motion: PathBuf,
    /// The animation of a glTF/GLB motion file (its name, the part after `|`, or its index).
    #[arg(long, value_name = "NAME")]
    pub animation: Option<String>,
    /// Trained weights.
    #[arg(long, default_value = "model/weights/trj.safetensors")]
    pub weights: PathBuf,
    /// Output glTF binary.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write a PNG strip of this many frames.
    #[arg(long, default_value_t = 8)]
    pub strip: usize,
    /// At most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Keep only parts whose name contains this text.
    #[arg(long)]
    pub part: Option<String>,
    /// The mesh file's up axis.
    #[arg(long, default_value = "y")]
    pub up: Axis,
    /// The axis the character faces.
    #[arg(long, default_value = "z")]
    pub forward: Axis,
    /// Apply the clip's root motion (travel and turns), not just the body's pose.
    #[arg(long)]
    pub root_motion: bool,
    /// The pose the mesh was modelled in: `auto` measures its arms (and says when it cannot,
    /// reading the mesh as it is), `t` takes the T-pose (the mesh read as it is), a number
    /// an A-pose with the arms that many degrees down.
    #[arg(long, default_value = "auto")]
    pub rest_pose: String,
}

/// The rest pose `--rest-pose` names; `None` for `auto`.
fn rest_pose_choice(text: &str) -> anyhow::Result<Option<RestPose>> {
    Ok(match text {
        "auto" => None,
        "t" | "T" => Some(RestPose::T_POSE),
        degrees => {
            let d: f64 = degrees.parse().with_context(|| {
                format!("--rest-pose takes auto, t or a number of degrees, not {degrees:?}")
            })?;
            Some(RestPose::arms_down(d)?)
        }
    })
}

/// Runs `trj bake`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let (model, _) = TrjModel::load(&args.weights, &Device::Cpu)?;
    let imported =
        mesh::load(&args.mesh).with_context(|| format!("cannot import {}", args.mesh.display()))?;
    let source = match &args.part {
        Some(text) => imported.select_parts(|n| n.contains(text.as_str()))?,
        None => imported.mesh.clone(),
    };
    let options = PrepareOptions {
        convention: AxisConvention {
            up: args.up,
            forward: args.forward,
        },
        ..Default::default()
    };
    let surface = Surface::prepare(&source, &options)?;
    let motion = if crate::motion::is_gltf(&args.motion) {
        let rig = ArtistRig::load(&args.motion, None)?;
        let name = args.animation.as_deref().with_context(|| {
            let names: Vec<&str> = rig
                .anims
                .animations()
                .iter()
                .map(|a| a.name.as_str())
                .collect();
            format!(
                "{} is a glTF file: pick its clip with --animation NAME (it has: {})",
                args.motion.display(),
                names.join(", ")
            )
        })?;
        let a = rig.animation(name)?;
        rig.motion(a, &ClipOptions::default())?.motion
    } else {
        anyhow::ensure!(
            args.animation.is_none(),
            "--animation is for glTF/GLB motion files; {} is read as BVH",
            args.motion.display()
        );
        import_bvh_file(&args.motion, &ImportOptions::default())
            .with_context(|| format!("importing {}", args.motion.display()))?
            .motion
    };
    let count = args.frames.unwrap_or(motion.len()).min(motion.len());
    anyhow::ensure!(count > 0, "the clip has no frames");
    let rest_pose = rest_pose_choice(&args.rest_pose)?;
    let mut animator = Animator::new(Arc::new(model), surface)?;
    if let Some(pose) = rest_pose {
        animator.set_rest_pose(pose)?;
    }
    match (rest_pose, animator.rest_estimate()) {
        // Not measured is not the T-pose measured: say so, and how to give it.
        (None, RestEstimate::Unknown) => println!(
            "rest pose: unknown (no arms could be measured on the mesh), read as the T-pose; \
             if its arms are modelled down, give their angle with --rest-pose DEGREES"
        ),
        (given, _) => {
            let how = if given.is_some() {
                "as given"
            } else {
                "measured"
            };
            println!(
                "rest pose: {} ({how})",
                RestEstimate::Measured(*animator.rest_pose())
            );
        }
    }
    let canonical = animator.animate(&motion.frames()[..count])?;
    let height = mesh::CANONICAL_HEIGHT;
    let frames: Vec<_> = canonical
        .iter()
        .enumerate()
        .map(|(i, x)| {
            let root = args.root_motion.then(|| root_transform(&motion, i, height));
            animator.to_imported(x, root.as_ref())
        })
        .collect();
    trj::bake::write_glb(
        &args.out,
        &source.positions,
        &source.triangles,
        &frames,
        motion.fps(),
    )?;
    println!(
        "wrote {} ({count} frames at {} fps, {} vertices)",
        args.out.display(),
        motion.fps(),
        source.positions.len()
    );
    if args.strip > 0 {
        let picks: Vec<usize> = (0..args.strip)
            .map(|k| k * (count - 1) / args.strip.max(2).saturating_sub(1).max(1))
            .map(|k| k.min(count - 1))
            .collect();
        let shown: Vec<_> = picks.iter().map(|&k| canonical[k].clone()).collect();
        let faces = &animator.geometry().surface.faces;
        // Fit the widest frame into a cell, whatever the creature's proportions.
        let (lo, hi) = trj::mesh::bounds(&shown.concat()).context("no vertices")?;
        let extent = hi - lo;
        let cell = (230u32, 250u32);
        let scale =
            (0.8 * cell.1 as f64 / extent.y).min(0.8 * cell.0 as f64 / extent.x.max(extent.z));
        let image = mesh_strip(
            &[(&shown, [0.75, 0.7, 0.85])],
            faces,
            &View {
                yaw: 0.5,
                scale,
                cell,
            },
        )?;
        let png = args.out.with_extension("png");
        save_png(&image, &png)?;
        println!("wrote {}", png.display());
    }
    Ok(())
}
