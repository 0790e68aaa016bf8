//! `trj train`: train the networks on a synthetic dataset and write the weights.

use anyhow::Context;
use candle_core::Device;
use clap::Args as ClapArgs;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use sha2::Digest;
use std::path::PathBuf;
use std::time::Instant;
use trj::learn::train::{PRIMARY_PREFIXES, Sample, TrainOptions, Trainer, warm_start};
use trj::motion::RotationEncoding;
use trj::nn::model::{
    ModelConfig, ModelKind, TrjModel, WEIGHTS_FORMAT_VERSION, WeightsMetadata, save_weights,
};
use trj::nn::primary::PrimaryOutput;
use trj::synth::{BodySource, Dataset, Split};

/// Arguments of `trj train`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The dataset folder (from `trj synth`).
    #[arg(long, default_value = "data/synth")]
    pub data: PathBuf,
    /// Where to write the weights (safetensors).
    #[arg(long, default_value = "model/weights/trj.safetensors")]
    pub out: PathBuf,
    /// Train the NJF baseline (primary network alone) instead of TRJ.
    #[arg(long, conflicts_with = "vertex_ode")]
    pub njf: bool,
    /// Train the VertexODE baseline (per-vertex velocities, no Jacobians) instead of TRJ.
    #[arg(long)]
    pub vertex_ode: bool,
    /// How the pose features `M_t` encode the joint rotations (a fresh model only; resuming
    /// keeps the weights' own).
    #[arg(long, default_value = "body_six_d", value_parser = ["euler", "six_d", "body_six_d"])]
    pub pose_encoding: String,
    /// How `f_P`'s output makes `J^P` (a fresh model only).
    #[arg(long, default_value = "left_multiplied", value_parser = ["additive", "left_multiplied"])]
    pub primary_output: String,
    /// Hidden widths of `f_P` (and of the VertexODE baseline's MLP), a fresh model only.
    #[arg(long, value_delimiter = ',', num_args = 1..=3, default_values_t = ModelConfig::default().primary_widths)]
    pub primary_widths: Vec<usize>,
    /// Passes over the training sequences.
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Learning-rate schedule: cosine decay over `--epochs`, or reduce on plateau.
    #[arg(long, default_value = "cosine", value_parser = ["cosine", "plateau"])]
    pub schedule: String,
    /// TRJ: train the primary network alone for this many of the epochs first.
    #[arg(long, default_value_t = 0)]
    pub primary_epochs: usize,
    /// Seed of initialisation and order.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many minutes.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Use at most this many training sequences.
    #[arg(long)]
    pub max_sequences: Option<usize>,
    /// Train only on the bodies of these sources (all when left out): what each kind of
    /// body adds, measured by runs of the same budget on the same dataset.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub sources: Vec<Source>,
    /// Train on one stretch of this many frames per sequence and epoch, at a start the seed
    /// and the epoch choose (longer clips are then seen whole over the epochs, at the cost
    /// per epoch of clips cut to this length); whole sequences when left out.
    #[arg(long)]
    pub crop_frames: Option<usize>,
    /// Resume from these weights instead of a fresh initialisation. The optimiser's moments
    /// and the schedule start again (over this run's `--epochs`, from `--lr`); the epochs
    /// in the order `--seed` gives, so pass another seed for new orders. The weights'
    /// training record and loss curve carry on from the earlier run's.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Train TRJ with its shared networks (the per-face features, the shape code and `f_P`)
    /// starting from these weights, an NJF model's or a TRJ model's; the encoders and the
    /// residual start fresh. The architecture is those weights' own, and their training
    /// record and loss curve carry on, so the recorded time counts both runs.
    #[arg(long, conflicts_with_all = ["resume", "njf", "vertex_ode"])]
    pub primary_from: Option<PathBuf>,
    /// With `--primary-from` (or `--resume` of a TRJ): hold the networks it sets as they
    /// are, and train only the encoders and the residual.
    #[arg(long)]
    pub freeze_primary: bool,
    /// TRJ: train the shared networks (the per-face features, the shape code and `f_P`)
    /// at this learning rate, and the encoders and the residual at `--lr`, both under
    /// `--schedule`: a warm-started `f_P` goes on fitting gently while the residual learns.
    #[arg(long, conflicts_with_all = ["freeze_primary", "njf", "vertex_ode"])]
    pub primary_lr: Option<f64>,
    /// TRJ: leak `lambda` of the residual ODE, `dJ^R/dt = f_R - lambda J^R`, per window of
    /// time (0: the paper's ODE, whose state can drift over a long sequence). A fresh model
    /// or `--primary-from` only; resuming keeps the weights' own.
    #[arg(long, default_value_t = ModelConfig::default().residual_leak)]
    pub residual_leak: f64,
    /// TRJ: `f_R` also reads the pelvis' motion over the last 0.6 s beside the time (a
    /// departure from the paper, for parts that swing behind the body; see
    /// `ModelConfig::residual_root_motion`). The engine does not run such weights yet.
    #[arg(long)]
    pub root_motion: bool,
    /// Only redraw the loss curve of these weights (from their training record) and exit.
    #[arg(long)]
    pub replot: Option<PathBuf>,
}

/// A kind of training body, for `--sources`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The procedural generator's bodies.
    Generated,
    /// MakeHuman bodies.
    Makehuman,
    /// Artists' rigged characters.
    Rigged,
}

impl Source {
    fn body_source(self) -> BodySource {
        match self {
            Source::Generated => BodySource::Generated,
            Source::Makehuman => BodySource::MakeHuman,
            Source::Rigged => BodySource::Rigged,
        }
    }
}

/// Runs `trj train`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let device = Device::Cpu;
    if let Some(path) = &args.replot {
        let (_, meta) = TrjModel::load(path, &device)?;
        let name = kind_name(meta.config.kind);
        let history: Vec<[f64; 3]> = serde_json::from_value(meta.training["loss_history"].clone())
            .context("the weights carry no loss history")?;
        let png = path.with_extension("loss.png");
        crate::plot::loss_curve(name, &history, &run_starts(&meta.training), &png)?;
        println!("wrote {}", png.display());
        return Ok(());
    }
    let dataset = Dataset::open(&args.data)
        .with_context(|| format!("opening dataset {}", args.data.display()))?;
    let mut entries: Vec<_> = dataset
        .sequences(Split::Train)
        .filter(|e| {
            args.sources.is_empty()
                || dataset
                    .manifest
                    .source_of(&e.body)
                    .is_some_and(|s| args.sources.iter().any(|a| a.body_source() == s))
        })
        .cloned()
        .collect();
    if let Some(n) = args.max_sequences {
        entries.truncate(n);
    }
    anyhow::ensure!(
        !entries.is_empty(),
        "the dataset has no training sequences{}",
        if args.sources.is_empty() {
            ""
        } else {
            " from those --sources"
        }
    );
    anyhow::ensure!(
        args.primary_widths.len() == 3,
        "--primary-widths takes three widths, e.g. 64,64,32"
    );
    // A resumed run carries the earlier run's record on, so the weights' history and loss
    // curve cover the whole training.
    let mut earlier: Option<serde_json::Value> = None;
    let config = match (&args.resume, &args.primary_from) {
        (Some(path), _) => {
            let (_, meta) = TrjModel::load(path, &device)?;
            earlier = Some(meta.training);
            meta.config
        }
        (None, Some(path)) => {
            let (_, meta) = TrjModel::load(path, &device)?;
            anyhow::ensure!(
                meta.config.kind != ModelKind::VertexOde,
                "{} holds a VertexODE model, which has no primary network",
                path.display()
            );
            earlier = Some(meta.training);
            ModelConfig {
                kind: ModelKind::Trj,
                residual_leak: args.residual_leak,
                residual_root_motion: args.root_motion,
                ..meta.config
            }
        }
        (None, None) => {
            let pose_encoding = match args.pose_encoding.as_str() {
                "euler" => RotationEncoding::Euler,
                "six_d" => RotationEncoding::SixD,
                _ => RotationEncoding::BodySixD,
            };
            ModelConfig {
                kind: if args.njf {
                    ModelKind::Njf
                } else if args.vertex_ode {
                    ModelKind::VertexOde
                } else {
                    ModelKind::Trj
                },
                pose_dim: pose_encoding.feature_len(),
                primary_widths: [
                    args.primary_widths[0],
                    args.primary_widths[1],
                    args.primary_widths[2],
                ],
                primary_output: if args.primary_output == "additive" {
                    PrimaryOutput::Additive
                } else {
                    PrimaryOutput::LeftMultiplied
                },
                pose_encoding,
                residual_leak: args.residual_leak,
                residual_root_motion: args.root_motion,
                ..Default::default()
            }
        }
    };
    anyhow::ensure!(
        (0.0..=config.window as f64).contains(&config.residual_leak),
        "--residual-leak takes 0 to {} (the steps in a window), not {}",
        config.window,
        config.residual_leak
    );
    anyhow::ensure!(
        !args.freeze_primary
            || (config.kind == ModelKind::Trj
                && (args.primary_from.is_some() || args.resume.is_some())),
        "--freeze-primary holds the primary network of --primary-from, or of a resumed TRJ"
    );
    anyhow::ensure!(
        !args.root_motion || config.kind == ModelKind::Trj,
        "--root-motion is for TRJ's residual; {} has none",
        kind_name(config.kind)
    );
    anyhow::ensure!(
        args.primary_lr.is_none() || config.kind == ModelKind::Trj,
        "--primary-lr is for TRJ, whose residual has a rate of its own; {} has one network",
        kind_name(config.kind)
    );
    let started = Instant::now();
    let bar = ProgressBar::new(entries.len() as u64).with_style(ProgressStyle::with_template(
        "preparing {bar:30} {pos}/{len} {msg}",
    )?);
    let samples: Vec<Sample> = entries
        .par_iter()
        .map(|e| {
            let seq = dataset.load(e)?;
            let s = Sample::from_sequence(&seq, &config, &device)?;
            bar.inc(1);
            Ok(s)
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_with_message(format!("{:.1} s", started.elapsed().as_secs_f64()));
    let frames: usize = samples.iter().map(Sample::frames).sum();
    println!("{} training sequences, {frames} frames", samples.len());

    let options = TrainOptions {
        epochs: args.epochs,
        learning_rate: args.lr,
        seed: args.seed,
        time_limit_s: args.minutes.map(|m| m * 60.0),
        cosine: args.schedule == "cosine",
        primary_epochs: args.primary_epochs,
        freeze_primary: args.freeze_primary,
        crop_frames: args.crop_frames,
        primary_learning_rate: args.primary_lr,
        ..Default::default()
    };
    let mut trainer = match &args.resume {
        Some(path) => {
            let varmap = candle_nn::VarMap::new();
            let model = TrjModel::new(
                config.clone(),
                candle_nn::VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &device),
            )?;
            let mut vm = varmap;
            vm.load(path)
                .with_context(|| format!("resuming from {}", path.display()))?;
            Trainer::with_model(model, vm, options.clone())?
        }
        None => {
            let trainer = Trainer::new(config.clone(), options.clone(), &device)?;
            if let Some(path) = &args.primary_from {
                let names = warm_start(&trainer.varmap, path, &PRIMARY_PREFIXES)?;
                println!(
                    "{} variables of the primary network from {}",
                    names.len(),
                    path.display()
                );
            }
            trainer
        }
    };
    let deadline = options
        .time_limit_s
        .map(|s| Instant::now() + std::time::Duration::from_secs_f64(s));
    let windows: usize = samples
        .iter()
        .map(|s| s.frames().div_ceil(config.window))
        .sum();
    let bar = ProgressBar::new((windows * args.epochs) as u64).with_style(
        ProgressStyle::with_template("epoch {msg} {bar:30} {pos}/{len} windows, ETA {eta}")?,
    );
    let mut history: Vec<[f64; 3]> = earlier
        .as_ref()
        .and_then(|t| serde_json::from_value(t["loss_history"].clone()).ok())
        .unwrap_or_default();
    let epochs_before = history.len();
    let earlier_seconds = earlier
        .as_ref()
        .and_then(|t| t["seconds"].as_f64())
        .unwrap_or(0.0);
    let (mut best, mut stale, mut lr) = (f64::INFINITY, 0, args.lr);
    if let Some(parent) = args.out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let train_start = Instant::now();
    for epoch in 0..args.epochs {
        let Some(loss) = trainer.epoch(&samples, epoch, deadline, |p| {
            bar.set_message(format!(
                "{} v2v {:.2} cm",
                p.epoch + 1,
                100.0 * p.loss.vertex.sqrt()
            ));
            bar.inc(1);
        })?
        else {
            break;
        };
        history.push([loss.vertex, loss.jacobian, loss.beta]);
        let lr_now = trainer.learning_rate();
        let line = format!(
            "epoch {:>3}: vertex {:.3e} (rms {:.2} cm), jacobian {:.3e}, beta {:.3e}, lr {lr_now:.1e}",
            epochs_before + epoch + 1,
            loss.vertex,
            100.0 * loss.vertex.sqrt(),
            loss.jacobian,
            loss.beta
        );
        if bar.is_hidden() {
            println!("{line}")
        } else {
            bar.println(line)
        }
        // Without the cosine schedule: reduce on plateau (x0.7, patience 2), as the
        // reference implementation does.
        if !options.cosine {
            if loss.vertex < best * 0.999 {
                best = loss.vertex;
                stale = 0;
            } else {
                stale += 1;
                if stale >= 2 {
                    lr *= 0.7;
                    trainer.set_learning_rate(lr);
                    stale = 0;
                }
            }
        }
        let record = Record {
            history: &history,
            earlier: earlier.as_ref(),
            seconds: earlier_seconds + train_start.elapsed().as_secs_f64(),
        };
        write(&trainer, &config, &options, args, &dataset, &record)?;
        if deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
    }
    bar.finish();
    anyhow::ensure!(
        history.len() > epochs_before,
        "the time limit ended training before the first window"
    );
    let png = args.out.with_extension("loss.png");
    let mut runs = earlier.as_ref().map(run_starts).unwrap_or_default();
    if earlier.is_some() {
        runs.push((epochs_before, start_name(args.primary_from.is_some())));
    }
    crate::plot::loss_curve(kind_name(config.kind), &history, &runs, &png)?;
    println!(
        "weights: {} ({} epochs, {:.1} min); loss curve: {}",
        args.out.display(),
        history.len(),
        (earlier_seconds + train_start.elapsed().as_secs_f64()) / 60.0,
        png.display()
    );
    Ok(())
}

/// What the weights' record says of the training so far, earlier runs included.
struct Record<'a> {
    /// Mean loss terms per epoch, the earlier run's first.
    history: &'a [[f64; 3]],
    /// The record of the run this one continues (`--resume` or `--primary-from`).
    earlier: Option<&'a serde_json::Value>,
    /// Training seconds of both runs.
    seconds: f64,
}

fn write(
    trainer: &Trainer,
    config: &ModelConfig,
    options: &TrainOptions,
    args: &Args,
    dataset: &Dataset,
    record: &Record,
) -> anyhow::Result<()> {
    let history = record.history;
    let manifest = std::fs::read(dataset.root.join("manifest.json")).unwrap_or_default();
    let metadata = WeightsMetadata {
        format_version: WEIGHTS_FORMAT_VERSION,
        config: config.clone(),
        training: serde_json::json!({
            "command": crate::command_line(),
            "options": options,
            "dataset_manifest_sha256": format!("{:x}", sha2::Sha256::digest(&manifest)),
            "dataset_seed": dataset.manifest.seed,
            "epochs_done": history.len(),
            "seconds": record.seconds,
            "loss_history": history,
            "sequences": args.max_sequences,
            "sources": args.sources,
            // The record of the run this one resumed (with its own command and options);
            // `epochs_done`, `seconds` and `loss_history` above count both.
            "resumed_from": record.earlier.filter(|_| args.resume.is_some()),
            // The NJF (or TRJ) run whose primary network this TRJ run started from.
            "primary_from": record.earlier.filter(|_| args.primary_from.is_some()),
        }),
    };
    save_weights(&trainer.varmap, &metadata, &args.out)?;
    Ok(())
}

/// Where each run after the first began in a training record's history: the epochs before
/// it (the earlier run's `epochs_done`) and how it began, the earliest first.
fn run_starts(record: &serde_json::Value) -> Vec<(usize, &'static str)> {
    let mut starts = Vec::new();
    let mut run = record;
    loop {
        let (earlier, warm) = match (&run["resumed_from"], &run["primary_from"]) {
            (r, _) if r.is_object() => (r, false),
            (_, p) if p.is_object() => (p, true),
            _ => break,
        };
        if let Some(n) = earlier["epochs_done"].as_u64() {
            starts.push((n as usize, start_name(warm)));
        }
        run = earlier;
    }
    starts.reverse();
    starts
}

fn start_name(warm_start: bool) -> &'static str {
    if warm_start {
        "TRJ from here"
    } else {
        "resumed"
    }
}

fn kind_name(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::Trj => "TRJ",
        ModelKind::Njf => "NJF",
        ModelKind::VertexOde => "VertexODE",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_records_chain_gives_where_each_run_began() {
        let first = serde_json::json!({ "epochs_done": 21, "resumed_from": null });
        let resumed = serde_json::json!({ "epochs_done": 32, "resumed_from": first });
        let trj = serde_json::json!({
            "epochs_done": 34,
            "resumed_from": null,
            "primary_from": resumed,
        });
        assert_eq!(
            run_starts(&trj),
            vec![(21, start_name(false)), (32, start_name(true))]
        );
        assert!(run_starts(&first).is_empty());
    }
}
