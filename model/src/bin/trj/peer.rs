//! `trj peer`: one window of the networks with its inputs, outputs and time, written for a
//! peer implementation of the same architecture (`bench/torch_peer.py`) to run the same
//! window on the same machine and compare both results and speed.

use anyhow::Context;
use candle_core::{Device, Tensor};
use clap::Args as ClapArgs;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::nn::model::CharacterGeometry;

/// Arguments of `trj peer`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Trained weights: a `.safetensors` file, or `shipped:trj`, `shipped:njf`,
    /// `shipped:vertex_ode` for those embedded in the tool.
    #[arg(long, default_value = "shipped:trj")]
    pub weights: crate::weights::WeightsArg,
    /// Subdivision of the benchmark blob (20: 4,800 faces).
    #[arg(long, default_value_t = 20)]
    pub blob: u32,
    /// Timed runs (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Where to write inputs and outputs (safetensors).
    #[arg(long, default_value = "target/peer_window.safetensors")]
    pub out: PathBuf,
}

/// Runs `trj peer`; prints one JSON line with the timings.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let device = Device::Cpu;
    let (model, meta) = args
        .weights
        .load(&device)
        .with_context(|| format!("loading {}", args.weights))?;
    let surface = Surface::prepare(&shapes::blob(args.blob), &PrepareOptions::default())?;
    let geometry = CharacterGeometry::new(surface, &model.config, &device)?;
    let c = &model.config;
    let (t, p) = (c.window, c.pose_dim);
    // A smooth, deterministic pose sequence in the range of real joint features.
    let poses: Vec<f32> = (0..t * p)
        .map(|i| 0.6 * ((i / p) as f32 * 0.21 + (i % p) as f32 * 0.73).sin())
        .collect();
    let poses = Tensor::from_vec(poses, (t, p), &device)?;
    let start = model.start_state(&geometry)?;
    // Per character, once (PointNet, beta, the per-face half of f_P's first layer): not timed.
    let ch = model.character(&geometry)?;
    let window = || -> anyhow::Result<(Tensor, Tensor)> {
        let primary = model.primary_jacobians(&geometry, &ch, &poses)?;
        let (residual, _) = model.residual_jacobians(&geometry, &ch, &primary, None, &start)?;
        Ok((primary, residual))
    };
    let (primary, residual) = window()?;
    let mut times: Vec<f64> = (0..args.runs.max(1))
        .map(|_| {
            let s = Instant::now();
            window().map(|w| {
                std::hint::black_box(w);
                s.elapsed().as_secs_f64()
            })
        })
        .collect::<anyhow::Result<_>>()?;
    times.sort_by(f64::total_cmp);
    let networks_s = times[times.len() / 2];
    let tensors: HashMap<String, Tensor> = [
        ("points", geometry.points.clone()),
        ("wks", geometry.wks.clone()),
        ("j0", geometry.j0.clone()),
        ("poses", poses),
        ("primary", primary),
        ("residual", residual),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    if let Some(parent) = args.out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    candle_core::safetensors::save(&tensors, &args.out)?;
    println!(
        "{}",
        serde_json::json!({
            "faces": geometry.face_count(),
            "frames": t,
            "threads": candle_core::utils::get_num_threads(),
            "networks_ms": 1e3 * networks_s,
            "config": meta.config,
            "window_file": args.out,
        })
    );
    Ok(())
}
