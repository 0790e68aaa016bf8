//! Worker time per frame of the causal mode (a live source, one frame at a time) against the
//! clip mode (32-frame windows) for the shipped TRJ on a 4,800-face body-sized mesh:
//! `cargo run --release -p trj --example causal_cost`.

use glam::DVec3;
use std::sync::Arc;
use std::time::Instant;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::motion::{ImportOptions, retarget::import_bvh_file};
use trj::runtime::inference::Animator;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> anyhow::Result<()> {
    let (model, _) = trj::weights::Shipped::Trj.load(&candle_core::Device::Cpu)?;
    let model = Arc::new(model);
    let mut mesh = shapes::cube_sphere(20, 0.5);
    for p in &mut mesh.positions {
        *p = DVec3::new(p.x * 0.5, p.y + 0.9, p.z * 0.3);
    }
    let surface = Surface::prepare(&mesh, &PrepareOptions::default())?;
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/motions/walk/cmu_02_01_walk.bvh"
    );
    let motion = import_bvh_file(path, &ImportOptions::default())?.motion;
    let looped = motion.as_loop(trj::motion::LoopOptions::default().blend_frames);
    let frames: Vec<_> = (0..256)
        .map(|k| looped.sample(k as f64 / looped.fps()))
        .collect();
    let mut clip = Animator::new(model.clone(), surface.clone())?;
    let mut live = Animator::new(model, surface)?;
    let poses: Vec<Vec<f32>> = frames.iter().map(|f| clip.pose_features(f)).collect();
    // Warm up both.
    clip.next_window(&poses[..32])?;
    live.next_frame(&poses[0])?;
    clip.reset()?;
    live.reset()?;
    let t = Instant::now();
    for chunk in poses.chunks(32) {
        clip.next_window(chunk)?;
    }
    let window = t.elapsed().as_secs_f64() * 1e3 / poses.len() as f64;
    let mut each = Vec::new();
    for pose in &poses {
        let t = Instant::now();
        live.next_frame(pose)?;
        each.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mean = each.iter().sum::<f64>() / each.len() as f64;
    let starts: Vec<f64> = each.iter().step_by(32).copied().collect();
    let others: Vec<f64> = each
        .iter()
        .enumerate()
        .filter(|(k, _)| k % 32 != 0)
        .map(|(_, &v)| v)
        .collect();
    let avg = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "{} faces, {} frames: clip mode {window:.2} ms a frame (32-frame windows); causal mode \
         {mean:.2} ms a frame ({:.2}x), of which a window's first frame {:.2} ms and the others \
         {:.2} ms",
        mesh.triangles.len(),
        poses.len(),
        mean / window,
        avg(&starts),
        avg(&others)
    );
    Ok(())
}
