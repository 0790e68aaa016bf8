//! `trj bake`: animate any mesh with a clip and write a standard glTF (morph-target
//! animation) plus a PNG strip of frames.

use anyhow::Context;
use candle_core::Device;
use clap::Args as ClapArgs;
use std::path::PathBuf;
use std::sync::Arc;
use trj::mesh::{self, Axis, AxisConvention, PrepareOptions, Surface};
use trj::motion::features::root_transform;
use trj::motion::gltf_clip::ClipOptions;
use trj::motion::retarget::import_bvh_file;
use trj::motion::{ImportOptions, RestEstimate, RestPose};
use trj::runtime::inference::Animator;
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
    /// Trained weights: a `.safetensors` file, or `shipped:trj`, `shipped:njf`,
    /// `shipped:vertex_ode` for those embedded in the tool.
    #[arg(long, default_value = "shipped:trj")]
    pub weights: crate::weights::WeightsArg,
    /// Output glTF binary.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write a PNG strip of this many frames.
    #[arg(long, default_value_t = 8)]
    pub strip: usize,
    /// Also write an animated GIF of the baked frames here (every other frame, looping).
    #[arg(long)]
    pub gif: Option<PathBuf>,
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
    let (model, _) = args.weights.load(&Device::Cpu)?;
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
    trj::runtime::bake::write_glb(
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
    if let Some(path) = &args.gif {
        write_gif(
            path,
            &canonical,
            &animator.geometry().surface.faces,
            motion.fps(),
        )?;
        println!("wrote {}", path.display());
    }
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

/// Writes every other frame as a looping GIF, one cell per frame at one scale, so the
/// character's size stays put while it moves.
fn write_gif(
    path: &std::path::Path,
    frames: &[Vec<glam::DVec3>],
    faces: &[[u32; 3]],
    fps: f64,
) -> anyhow::Result<()> {
    let shown: Vec<&Vec<glam::DVec3>> = frames.iter().step_by(2).collect();
    let all: Vec<glam::DVec3> = shown.iter().flat_map(|f| f.iter().copied()).collect();
    let (lo, hi) = trj::mesh::bounds(&all).context("no vertices")?;
    let extent = hi - lo;
    let cell = (320u32, 360u32);
    let scale = (0.8 * cell.1 as f64 / extent.y).min(0.8 * cell.0 as f64 / extent.x.max(extent.z));
    let view = View {
        yaw: 0.5,
        scale,
        cell,
    };
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut encoder = gif::Encoder::new(
        std::io::BufWriter::new(file),
        cell.0 as u16,
        cell.1 as u16,
        &[],
    )?;
    encoder.set_repeat(gif::Repeat::Infinite)?;
    // GIF delays are in hundredths of a second: two motion frames each.
    let delay = (200.0 / fps).round().max(2.0) as u16;
    for frame in shown {
        let image = mesh_strip(
            &[(std::slice::from_ref(frame), [0.75, 0.7, 0.85])],
            faces,
            &view,
        )?;
        let mut rgba = image.data().to_vec();
        let mut out =
            gif::Frame::from_rgba_speed(image.width() as u16, image.height() as u16, &mut rgba, 10);
        out.delay = delay;
        encoder.write_frame(&out)?;
    }
    Ok(())
}
