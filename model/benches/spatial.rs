//! Speed of the spatial integrator: factorisation, one Poisson solve (3 right-hand sides),
//! a 32-frame batch, and WKS with k = 64, on meshes of about 1k, 5k, 20k and 50k faces.
//!
//! Run with `cargo bench -p trj --bench spatial`. Each figure is the median of several runs,
//! printed beside its target and the ratio target / measured (above 1 means within target).
//! Targets (issue: spatial integrator) are for a 10k-vertex mesh: solve < 1 ms,
//! factorisation < 100 ms, WKS < 1 s; they are scaled linearly by vertex count here.

use glam::DMat3;
use std::time::Instant;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::spatial::jacobians::JacobianOperator;
use trj::spatial::poisson::PoissonSolver;
use trj::spatial::wks::{self, WksOptions};

// As in the `trj` tool and the demo: glibc hands large blocks back to the system and faults
// them in again on every call (the 32-frame batch took twice as long under it).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    // SAFETY: no other thread exists yet.
    unsafe { trj::runtime::threads::prefer_rayon_threads() };
    // `cargo bench` passes `--bench`; a name filter may follow.
    let quick = std::env::args().any(|a| a == "--quick");
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "{:>7} {:>7} | {:>10} {:>8} | {:>9} {:>8} | {:>11} | {:>9} {:>8}",
        "faces",
        "verts",
        "factor ms",
        "target",
        "solve ms",
        "target",
        "32 frames ms",
        "wks ms",
        "target"
    );
    for n in [9u32, 20, 41, 65] {
        let mesh = shapes::blob(n);
        // Seams of the cube's faces are welded here, as an imported mesh's would be.
        let surface = Surface::prepare(&mesh, &PrepareOptions::default()).expect("sphere prepares");
        let (v, f) = (surface.positions.len(), surface.faces.len());
        let scale = v as f64 / 10_000.0;
        let runs = if quick { 1 } else { 5 };
        let factor = median_ms(runs, || {
            PoissonSolver::new(&surface.positions, &surface.faces, &surface.components).unwrap();
        });
        let solver =
            PoissonSolver::new(&surface.positions, &surface.faces, &surface.components).unwrap();
        let op = JacobianOperator::new(&surface.positions, &surface.faces);
        let j = op.rest().to_vec();
        let c = solver.centroid(&surface.positions);
        let solve = median_ms(if quick { 3 } else { 31 }, || {
            std::hint::black_box(solver.solve(&j, c));
        });
        let batch_j: Vec<DMat3> = (0..32).flat_map(|_| j.iter().copied()).collect();
        let cs = vec![c; 32];
        let batch = median_ms(runs, || {
            std::hint::black_box(solver.solve_frames(&batch_j, &cs));
        });
        let opts = WksOptions {
            eigenpairs: 64,
            ..Default::default()
        };
        let wks_ms = median_ms(if quick { 1 } else { 3 }, || {
            wks::wks_faces(&surface.positions, &surface.faces, 1, &opts).unwrap();
        });
        let (tf, ts, tw) = (100.0 * scale, 1.0 * scale, 1000.0 * scale);
        println!(
            "{f:>7} {v:>7} | {factor:>10.2} {:>8} | {solve:>9.3} {:>8} | {batch:>11.2} | {wks_ms:>9.1} {:>8}",
            format!("x{:.2}", tf / factor),
            format!("x{:.2}", ts / solve),
            format!("x{:.2}", tw / wks_ms),
        );
    }
}
