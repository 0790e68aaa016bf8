//! Speed of training: one optimiser step on one 32-frame window (forward, backward through
//! the Poisson solve, Adam) of a training-sized body, for the NJF baseline's step (which is
//! also TRJ's primary-only step) and TRJ's full step, with the fused kernels
//! (`trj::nn::layers::fused_kernels`) against candle's plain operations, in the same run.
//!
//! Run with `cargo bench -p trj --bench train` (`-- --quick` for fewer runs). Training runs
//! one thread per process (docs/TRAINING.md runs three trainings side by side), so this bench does
//! too unless `RAYON_NUM_THREADS` says otherwise.

use candle_core::{Device, Tensor};
use std::time::Instant;
use trj::learn::train::{Sample, TrainOptions, Trainer};
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::nn::model::{CharacterGeometry, ModelConfig, ModelKind};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    // SAFETY: no other thread exists yet.
    unsafe {
        if std::env::var_os("RAYON_NUM_THREADS").is_none() {
            std::env::set_var("RAYON_NUM_THREADS", "1");
        }
        trj::runtime::threads::prefer_rayon_threads();
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let runs = if quick { 3 } else { 9 };
    let device = Device::Cpu;
    println!(
        "threads: {} (RAYON_NUM_THREADS={})",
        rayon::current_num_threads(),
        std::env::var("RAYON_NUM_THREADS").unwrap_or_default()
    );
    let surface =
        Surface::prepare(&shapes::blob(11), &PrepareOptions::default()).expect("the blob prepares");
    println!(
        "\n{:>5} | {:>6} | {:>12} | {:>12} | {:>7}",
        "model", "faces", "plain ms", "fused ms", "speed-up"
    );
    for kind in [ModelKind::Njf, ModelKind::Trj] {
        let config = ModelConfig {
            kind,
            ..Default::default()
        };
        let geometry = CharacterGeometry::new(surface.clone(), &config, &device).unwrap();
        let (t, f, v) = (
            config.window,
            geometry.face_count(),
            geometry.surface.positions.len(),
        );
        // The targets' values do not change the work; the rest pose held still will do.
        let sample = Sample {
            name: "bench".into(),
            category: "bench".into(),
            poses: Tensor::randn(0f32, 0.3, (t, config.pose_dim), &device).unwrap(),
            positions: geometry
                .rest
                .unsqueeze(0)
                .unwrap()
                .broadcast_as((t, v, 3))
                .unwrap()
                .contiguous()
                .unwrap(),
            jacobians: geometry
                .j0
                .unsqueeze(0)
                .unwrap()
                .broadcast_as((t, f, 9))
                .unwrap()
                .contiguous()
                .unwrap(),
            beta: None,
            dynamic: None,
            geometry,
        };
        let mut trainer = Trainer::new(config, TrainOptions::default(), &device).unwrap();
        let samples = std::slice::from_ref(&sample);
        let mut step = |fused: bool| {
            trj::nn::layers::set_fused_kernels(fused);
            let s = Instant::now();
            trainer.epoch(samples, 0, None, |_| {}).unwrap();
            s.elapsed().as_secs_f64()
        };
        step(true);
        step(false);
        // Interleaved, so that the shared machine's slow spells fall on both alike.
        let (mut plain, mut fused) = (Vec::new(), Vec::new());
        for _ in 0..runs {
            plain.push(step(false));
            fused.push(step(true));
        }
        let (plain, fused) = (median(plain), median(fused));
        println!(
            "{:>5} | {:>6} | {:>12.1} | {:>12.1} | {:>6.2}x",
            format!("{kind:?}"),
            f,
            1e3 * plain,
            1e3 * fused,
            plain / fused
        );
    }
    trj::nn::layers::set_fused_kernels(cfg!(not(debug_assertions)));
}
