//! `trj scaling`: what one window costs against the faces the networks see, and what a
//! window of every character costs against the number of characters, as markdown tables and
//! PNG charts beside the real-time budget (32 frames at 30 fps).

use anyhow::Context;
use candle_core::{Device, Tensor};
use clap::Args as ClapArgs;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::nn::model::CharacterGeometry;
use trj::runtime::inference::Animator;

/// Arguments of `trj scaling`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Trained weights: a `.safetensors` file, or `shipped:trj`, `shipped:njf`,
    /// `shipped:vertex_ode` for those embedded in the tool.
    #[arg(long, default_value = "shipped:trj")]
    pub weights: crate::weights::WeightsArg,
    /// Subdivisions of the benchmark blob for the faces sweep (12 n^2 faces each).
    #[arg(long, value_delimiter = ',', default_values_t = [9u32, 13, 20, 29, 41])]
    pub blobs: Vec<u32>,
    /// Character counts for the characters sweep.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2, 4, 8])]
    pub characters: Vec<usize>,
    /// Subdivision of every character in the characters sweep (20: 4,800 faces).
    #[arg(long, default_value_t = 20)]
    pub character_blob: u32,
    /// Worker threads sharing the characters (default: one per core).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Timed runs per point (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Folder for `scaling.md`, `scaling_faces.png` and `scaling_characters.png`.
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn timed<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<(T, f64)> {
    let s = Instant::now();
    let out = f()?;
    Ok((out, s.elapsed().as_secs_f64()))
}

/// Smooth deterministic poses in the range of real joint features.
fn poses(frames: usize, dim: usize, phase: f32) -> Vec<Vec<f32>> {
    (0..frames)
        .map(|t| {
            (0..dim)
                .map(|j| 0.6 * (t as f32 * 0.21 + j as f32 * 0.73 + phase).sin())
                .collect()
        })
        .collect()
}

/// Runs `trj scaling`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let device = Device::Cpu;
    let (model, _) = args
        .weights
        .load(&device)
        .with_context(|| format!("loading {}", args.weights))?;
    let model = Arc::new(model);
    let (w, p) = (model.config.window, model.config.pose_dim);
    let budget_ms = 1e3 * w as f64 / 30.0;
    let runs = args.runs.max(1);
    std::fs::create_dir_all(&args.out)?;
    let mut md = String::new();
    writeln!(
        md,
        "# Scaling\n\nProduced by `{}` ({} cores, {} rayon threads, CANDLE_NUM_THREADS={}).\n",
        crate::command_line(),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        candle_core::utils::get_num_threads(),
        std::env::var("CANDLE_NUM_THREADS").unwrap_or_default()
    )?;

    // One window against faces, split into the three stages.
    writeln!(
        md,
        "## One {w}-frame window against faces\n\n| faces | window (ms) | f_P (ms) | residual (ms) | Poisson (ms) |\n|---|---|---|---|---|"
    )?;
    let mut series: [Vec<(f64, f64)>; 4] = Default::default();
    for &n in &args.blobs {
        let surface = Surface::prepare(&shapes::blob(n), &PrepareOptions::default())?;
        let geometry = CharacterGeometry::new(surface, &model.config, &device)?;
        let ch = model.character(&geometry)?;
        let rows = poses(w, p, 0.0).concat();
        let poses = Tensor::from_vec(rows, (w, p), &device)?;
        // A first window, so the residual encoder sees a previous window as in steady state.
        let start = model.start_state(&geometry)?;
        let (_, state) = model.forward_window(&geometry, &ch, &poses, &start)?;
        let mut stages = [Vec::new(), Vec::new(), Vec::new()];
        for _ in 0..runs {
            let (jp, a) = timed(|| Ok(model.primary_jacobians(&geometry, &ch, &poses)?))?;
            let ((jr, _), b) =
                timed(|| Ok(model.residual_jacobians(&geometry, &ch, &jp, None, &state)?))?;
            let j = (&jp + &jr)?;
            let (_, c) = timed(|| Ok(model.poisson_positions(&geometry, &j)?))?;
            for (s, v) in stages.iter_mut().zip([a, b, c]) {
                s.push(1e3 * v);
            }
        }
        let [a, b, c] = stages.map(median);
        let faces = geometry.face_count();
        writeln!(
            md,
            "| {faces} | {:.1} | {a:.1} | {b:.1} | {c:.1} |",
            a + b + c
        )?;
        let x = faces as f64 / 1000.0;
        for (s, v) in series.iter_mut().zip([a + b + c, a, b, c]) {
            s.push((x, v));
        }
        eprintln!("{faces} faces: window {:.1} ms", a + b + c);
    }
    let [total, fp, res, poisson] = series;
    crate::plot::lines(
        &format!("One {w}-frame window against faces"),
        "faces (thousands)",
        "milliseconds",
        &[
            ("window", total),
            ("f_P", fp),
            ("residual (A^P, A^R, f_R)", res),
            ("Poisson", poisson),
        ],
        Some((budget_ms, "real-time budget of one character")),
        &args.out.join("scaling_faces.png"),
    )?;

    // A window of every character against the number of characters.
    let workers = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let surface = Surface::prepare(
        &shapes::blob(args.character_blob),
        &PrepareOptions::default(),
    )?;
    let faces = surface.faces.len();
    writeln!(
        md,
        "\n## A window of every character against characters\n\n{faces}-face characters, {workers} worker threads taking characters in turn (as the plugin's workers do); real time needs a window of every character within {budget_ms:.0} ms.\n\n| characters | all windows (ms) | per character (ms) | real time |\n|---|---|---|---|"
    )?;
    let most = args.characters.iter().copied().max().unwrap_or(1);
    let animators: Vec<Mutex<Animator>> = (0..most)
        .map(|_| Ok(Mutex::new(Animator::new(model.clone(), surface.clone())?)))
        .collect::<anyhow::Result<_>>()?;
    let inputs: Vec<Vec<Vec<f32>>> = (0..most).map(|i| poses(w, p, i as f32)).collect();
    let mut all = Vec::new();
    for &n in &args.characters {
        let mut samples = Vec::new();
        for _ in 0..runs + 1 {
            let next = std::sync::atomic::AtomicUsize::new(0);
            let s = Instant::now();
            std::thread::scope(|scope| {
                for _ in 0..workers.min(n) {
                    scope.spawn(|| {
                        loop {
                            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            if i >= n {
                                break;
                            }
                            let mut a = animators[i].lock().unwrap_or_else(|e| e.into_inner());
                            if let Err(e) = a.next_window(&inputs[i]) {
                                eprintln!("character {i}: {e}");
                            }
                        }
                    });
                }
            });
            samples.push(1e3 * s.elapsed().as_secs_f64());
        }
        // The first round of each count warms the residual state; not counted.
        let ms = median(samples[1..].to_vec());
        writeln!(
            md,
            "| {n} | {ms:.0} | {:.0} | {} |",
            ms / n as f64,
            if ms <= budget_ms { "yes" } else { "no" }
        )?;
        all.push((n as f64, ms));
        eprintln!("{n} characters: {ms:.0} ms per window of all");
    }
    crate::plot::lines(
        &format!("A window of every {faces}-face character"),
        "characters",
        "milliseconds",
        &[("all characters' windows", all)],
        Some((budget_ms, "real-time budget")),
        &args.out.join("scaling_characters.png"),
    )?;
    let path = args.out.join("scaling.md");
    std::fs::write(&path, md)?;
    println!("wrote {} and two charts", path.display());
    Ok(())
}
