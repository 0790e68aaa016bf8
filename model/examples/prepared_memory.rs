//! Memory and time per prepared character: what a crowd of distinct meshes costs before
//! the first window (#35 item 2's "memory per prepared character of 5k faces"). Prepares
//! `N` distinct 4,800-face meshes (a cube sphere, each bent its own way so no two are equal)
//! with the shipped TRJ, one after another, and reads the process's resident memory
//! (`/proc/self/statm`) before the first and after each.
//!
//! `cargo run --release -p trj --example prepared_memory [N]` (default 16).

use std::sync::Arc;
use std::time::Instant;

use candle_core::Device;
use glam::DVec3;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::runtime::inference::Animator;
use trj::weights::Shipped;

/// Resident memory of this process, bytes (Linux).
fn resident() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(16);
    let (model, _) = Shipped::Trj.load(&Device::Cpu)?;
    let model = Arc::new(model);
    let Some(start) = resident() else {
        anyhow::bail!("no /proc/self/statm: resident memory is read on Linux only");
    };
    let mut animators = Vec::with_capacity(n);
    let mut last = start;
    let mut deltas = Vec::with_capacity(n);
    let began = Instant::now();
    for i in 0..n {
        let mut mesh = shapes::cube_sphere(20, 0.5);
        let k = 1.0 + 0.05 * i as f64;
        for p in &mut mesh.positions {
            *p = DVec3::new(p.x * 0.5, p.y * k + 0.9, p.z * 0.3 + 0.02 * (p.y * k).sin());
        }
        let t = Instant::now();
        let surface = Surface::prepare(&mesh, &PrepareOptions::default())?;
        let faces = surface.faces.len();
        animators.push(Animator::new(model.clone(), surface)?);
        let now = resident().unwrap_or(last);
        deltas.push(now.saturating_sub(last));
        println!(
            "character {:>2}: {faces} faces prepared in {:.2} s, resident {:.1} MB (+{:.2} MB)",
            i + 1,
            t.elapsed().as_secs_f64(),
            now as f64 / 1e6,
            now.saturating_sub(last) as f64 / 1e6
        );
        last = now;
    }
    // The first preparations also grow the allocator's pools; the mean over the later half
    // is what one more character costs.
    let later = &deltas[n / 2..];
    let mean = later.iter().sum::<u64>() as f64 / later.len().max(1) as f64;
    println!(
        "{n} prepared characters: {:.1} MB resident over the {:.1} MB before them, {:.2} MB per \
         character ({:.2} MB each over the later {}); {:.1} s in all",
        (last - start) as f64 / 1e6,
        start as f64 / 1e6,
        (last - start) as f64 / 1e6 / n as f64,
        mean / 1e6,
        later.len(),
        began.elapsed().as_secs_f64()
    );
    drop(animators);
    Ok(())
}
