//! Speed of the networks against the machine they run on: one 32-frame window of the shipped
//! TRJ weights on characters of about 1k, 5k and 10k faces, split by stage, with the dense
//! layers' arithmetic rate beside the same machine's large-matmul rate measured in the same
//! run (target: at least 50 %). Each row's baseline ("peak", GFLOP/s) is measured between
//! that row's stage timings, run by run, so a slow spell of the shared machine slows both.
//!
//! Run with `cargo bench -p trj --bench network` (`-- --quick` for one run of each).

use candle_core::{Device, Tensor};
use std::path::Path;
use std::time::Instant;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::nn::model::{CharacterGeometry, TrjModel, WindowState};

// candle allocates every intermediate tensor; glibc hands large blocks back to the system and
// faults them in again on every window, which mimalloc avoids (about 1.3x per window, see
// BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn time_s(f: impl FnOnce()) -> f64 {
    let s = Instant::now();
    f();
    s.elapsed().as_secs_f64()
}

fn median(t: &mut [f64]) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn median_s(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// GFLOP/s of `(m, k) x (k, n)` f32 products on the CPU.
fn matmul_rate(m: usize, k: usize, n: usize, runs: usize) -> f64 {
    let device = Device::Cpu;
    let a = Tensor::randn(0f32, 1.0, (m, k), &device).unwrap();
    let b = Tensor::randn(0f32, 1.0, (k, n), &device).unwrap();
    a.matmul(&b).unwrap();
    let s = median_s(runs, || {
        std::hint::black_box(a.matmul(&b).unwrap());
    });
    2.0 * (m * k * n) as f64 / s / 1e9
}

fn main() {
    // SAFETY: no other thread exists yet.
    unsafe { trj::runtime::threads::prefer_rayon_threads() };
    let quick = std::env::args().any(|a| a == "--quick");
    let runs = if quick { 1 } else { 11 };
    let device = Device::Cpu;
    println!(
        "threads: {} (rayon: matrix products and face chunks), CANDLE_NUM_THREADS={}, {} cores",
        candle_core::utils::get_num_threads(),
        std::env::var("CANDLE_NUM_THREADS").unwrap_or_default(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    let peak = matmul_rate(2048, 2048, 2048, runs.max(3));
    println!("large matmul (2048^3, f32): {peak:.1} GFLOP/s  <- the baseline");
    let shaped = matmul_rate(32 * 5000, 64, 64, runs.max(3));
    println!(
        "f_P's hidden layer alone ((32 x 5000, 64) x (64, 64)): {shaped:.1} GFLOP/s = {:.0} % of the baseline",
        100.0 * shaped / peak
    );

    let base_a = Tensor::randn(0f32, 1.0, (2048, 2048), &device).unwrap();
    let base_b = Tensor::randn(0f32, 1.0, (2048, 2048), &device).unwrap();
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/trj.safetensors");
    let (model, _) = TrjModel::load(&weights, &device).expect("the shipped weights load");
    let frames = model.config.window;
    println!(
        "\n{:>6} | {:>9} | {:>9} | {:>8} {:>9} {:>8} | {:>7} {:>9} {:>8} {:>8}",
        "faces",
        "prepare s",
        "window ms",
        "f_P ms",
        "resid. ms",
        "Poisson",
        "GFLOP",
        "GFLOP/s",
        "of peak",
        "peak"
    );
    for n in [10u32, 20, 29] {
        let surface = Surface::prepare(&shapes::blob(n), &PrepareOptions::default())
            .expect("the blob prepares");
        let start = Instant::now();
        let geometry = CharacterGeometry::new(surface, &model.config, &device).unwrap();
        let character = model.character(&geometry).unwrap();
        let prepare = start.elapsed().as_secs_f64();
        let f = geometry.face_count();
        let poses = Tensor::randn(0f32, 0.3, (frames, model.config.pose_dim), &device).unwrap();
        // One window first, so the residual encoder sees a previous window as in steady state.
        let start_state = WindowState::start(f, &device).unwrap();
        let (_, state) = model
            .forward_window(&geometry, &character, &poses, &start_state)
            .unwrap();
        let primary = model
            .primary_jacobians(&geometry, &character, &poses)
            .unwrap();
        // The stages and the baseline product interleaved, run by run, so that the shared
        // machine's slow spells fall on both sides of the ratio alike.
        let mut samples: [Vec<f64>; 5] = Default::default();
        for _ in 0..runs {
            let times = [
                time_s(|| {
                    model
                        .forward_window(&geometry, &character, &poses, &state)
                        .unwrap();
                }),
                time_s(|| {
                    model
                        .primary_jacobians(&geometry, &character, &poses)
                        .unwrap();
                }),
                time_s(|| {
                    model
                        .residual_jacobians(&geometry, &character, &primary, None, &state)
                        .unwrap();
                }),
                time_s(|| {
                    model.poisson_positions(&geometry, &primary).unwrap();
                }),
                time_s(|| {
                    base_a.matmul(&base_b).unwrap();
                }),
            ];
            for (s, t) in samples.iter_mut().zip(times) {
                s.push(t);
            }
        }
        let [window, primary_s, residual_s, poisson_s, base_s] =
            std::array::from_fn(|i| median(&mut samples[i]));
        let base = 2.0 * 2048f64.powi(3) / base_s / 1e9;
        let flops = model.window_flops(f, frames) as f64;
        let rate = flops / (primary_s + residual_s) / 1e9;
        println!(
            "{f:>6} | {prepare:>9.2} | {:>9.1} | {:>8.1} {:>9.1} {:>8.1} | {:>7.2} {rate:>9.1} {:>7.0} % {base:>8.1}",
            1e3 * window,
            1e3 * primary_s,
            1e3 * residual_s,
            1e3 * poisson_s,
            flops / 1e9,
            100.0 * rate / base
        );
    }
}
