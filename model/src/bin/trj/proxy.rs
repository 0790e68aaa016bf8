//! `trj proxy`: what animating a dense body through a decimated proxy costs and how much
//! error the wrap deformer adds. A generated body of `--faces` faces walks a clip; for each
//! budget the ground truth of the proxy's vertices is carried back to the full surface and
//! compared with the full ground truth (the error the proxy adds to a perfect prediction).
//! With `--rigged FILE` an artist-rigged character (CesiumMan) takes the generated body's
//! place, driven with its own skin (`synth::rigged`): a real mesh instead of a generated one.
//! With `--model`, preparing the character and one window are timed on the proxy and, for
//! reference, on the full surface.

use anyhow::Context;
use clap::Args as ClapArgs;
use glam::DVec3;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;
use trj::mesh::TriMesh;
use trj::mesh::{PrepareOptions, Surface};
use trj::motion::{ImportOptions, retarget::import_bvh_file};
use trj::nn::model::TrjModel;
use trj::runtime::inference::Animator;
use trj::runtime::proxy::{Proxy, transfer_error};
use trj::synth::sequence::SequenceIds;
use trj::synth::{
    Body, BodyOptions, RiggedCharacter, Sequence, SequenceOptions, Variant, body::sample_beta,
};

/// Arguments of `trj proxy`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Faces of the generated full-resolution body.
    #[arg(long, default_value_t = 20_000)]
    pub faces: usize,
    /// Proxy face budgets to measure.
    #[arg(long, value_delimiter = ',', default_values_t = [2_000, 5_000, 10_000])]
    pub budgets: Vec<usize>,
    /// The clip the body plays.
    #[arg(long, default_value = "assets/motions/walk/cmu_02_01_walk.bvh")]
    pub clip: PathBuf,
    /// Frames of the clip used (every fourth is measured).
    #[arg(long, default_value_t = 120)]
    pub frames: usize,
    /// Body shape seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Measure on this skinned glTF character (e.g. `assets/avatars/CesiumMan.glb`) instead
    /// of a generated body (`--faces` and `--seed` are then unused).
    #[arg(long)]
    pub rigged: Option<PathBuf>,
    /// Weights to time preparation and one window with (none: geometry only).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Also time the model on the full surface (slow above a few thousand faces).
    #[arg(long)]
    pub full: bool,
    /// Write the markdown table here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn seconds(start: Instant) -> f64 {
    start.elapsed().as_secs_f64()
}

/// Prepares a character on `surface` and runs one window; returns (prepare s, window s).
fn time_model(
    model: &Arc<TrjModel>,
    full: &Surface,
    budget: Option<usize>,
    poses: &[Vec<f32>],
) -> anyhow::Result<(f64, f64)> {
    let start = Instant::now();
    let mut animator = match budget {
        Some(b) => Animator::with_face_budget(model.clone(), full.clone(), b)?,
        None => Animator::new(model.clone(), full.clone())?,
    };
    let prepare = seconds(start);
    let start = Instant::now();
    animator.next_window(&poses[..animator.window().min(poses.len())])?;
    Ok((prepare, seconds(start)))
}

/// Runs `trj proxy`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let motion = import_bvh_file(&args.clip, &ImportOptions::default())
        .with_context(|| format!("importing {}", args.clip.display()))?
        .motion;
    let motion = motion.trim_frames(0, motion.len().min(args.frames))?;
    let ids = |body: String| SequenceIds {
        body,
        clip: args.clip.display().to_string(),
        category: "proxy".into(),
        split: "test".into(),
    };
    let start = Instant::now();
    let (mesh, seq, what): (TriMesh, Sequence, String) = match &args.rigged {
        Some(file) => {
            let character = RiggedCharacter::load(file, None)
                .with_context(|| format!("preparing {}", file.display()))?;
            let seq = Sequence::drive(
                &character.driven(),
                &motion,
                ids(character.name.clone()),
                &SequenceOptions::default(),
            )?;
            let what = format!("{} (its own skin)", character.name);
            (character.mesh, seq, what)
        }
        None => {
            let body = Body::generate(&BodyOptions {
                beta: sample_beta(args.seed, 0),
                variant: Variant::Human,
                faces: args.faces,
            })?;
            let seq = Sequence::simulate(
                &body,
                &motion,
                ids(format!("seed{}", args.seed)),
                &SequenceOptions::default(),
            )?;
            (body.mesh, seq, "Body".to_string())
        }
    };
    eprintln!(
        "{what}: {} faces, {} vertices; ground truth of {} frames in {:.1} s",
        mesh.triangles.len(),
        mesh.positions.len(),
        seq.frames(),
        seconds(start)
    );
    let options = PrepareOptions {
        height: None,
        ..PrepareOptions::default()
    };
    let start = Instant::now();
    let full = Surface::prepare(&mesh, &options)?;
    let weld = seconds(start);
    let frames: Vec<Vec<DVec3>> = (0..seq.frames())
        .step_by(4)
        .map(|t| full.gather(&seq.frame_positions_f64(t)))
        .collect();
    let model = match &args.model {
        Some(path) => Some(Arc::new(
            TrjModel::load(path, &candle_core::Device::Cpu)
                .with_context(|| format!("loading {}", path.display()))?
                .0,
        )),
        None => None,
    };
    let poses: Vec<Vec<f32>> = model.as_ref().map_or_else(Vec::new, |m| {
        motion
            .frames()
            .iter()
            .map(|f| m.config.pose_features(f))
            .collect()
    });

    let mut table = String::new();
    writeln!(
        table,
        "{what} of {} faces ({} vertices), clip {} ({} frames measured); weld {:.3} s.\n",
        full.faces.len(),
        full.positions.len(),
        args.clip.file_name().unwrap_or_default().to_string_lossy(),
        frames.len(),
        weld
    )?;
    let model_columns = if model.is_some() {
        " prepare (s) | window (s) |"
    } else {
        ""
    };
    writeln!(
        table,
        "| budget | proxy faces | build (s) | transfer / frame (ms) | added v2v (cm) | max (cm) | normal error (deg) |{model_columns}"
    )?;
    writeln!(
        table,
        "|---|---|---|---|---|---|---|{}",
        if model.is_some() { "---|---|" } else { "" }
    )?;
    for &budget in &args.budgets {
        let start = Instant::now();
        let proxy = Proxy::build(&full, budget)?;
        let build = seconds(start);
        let moved = proxy.restrict(&frames[frames.len() / 2]);
        let start = Instant::now();
        let reps = 5;
        for _ in 0..reps {
            std::hint::black_box(proxy.transfer(&moved));
        }
        let transfer_ms = 1000.0 * seconds(start) / reps as f64;
        let e = transfer_error(&proxy, &full.faces, &frames);
        eprintln!("budget {budget}: {e:?}");
        write!(
            table,
            "| {budget} | {} | {build:.3} | {transfer_ms:.2} | {:.3} | {:.2} | {:.2} |",
            proxy.surface.faces.len(),
            e.v2v_cm,
            e.max_cm,
            e.normal_deg
        )?;
        if let Some(model) = &model {
            let (prepare, window) = time_model(model, &full, Some(budget), &poses)?;
            write!(table, " {prepare:.2} | {window:.2} |")?;
        }
        writeln!(table)?;
    }
    if let (Some(model), true) = (&model, args.full) {
        let (prepare, window) = time_model(model, &full, None, &poses)?;
        writeln!(
            table,
            "| full | {} | - | - | 0 | 0 | 0 | {prepare:.2} | {window:.2} |",
            full.faces.len()
        )?;
    }
    print!("{table}");
    if let Some(out) = &args.out {
        std::fs::write(out, &table).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}
