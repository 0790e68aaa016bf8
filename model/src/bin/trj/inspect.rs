//! `trj inspect MESH`: what a technical artist needs to know before animating a mesh.

use anyhow::Context;
use clap::Args as ClapArgs;
use std::path::PathBuf;
use std::time::Instant;
use trj::mesh::{self, Axis, AxisConvention, PrepareOptions, Surface};
use trj::spatial::jacobians::JacobianOperator;
use trj::spatial::poisson::PoissonSolver;
use trj::spatial::wks::{self, WksOptions};

/// Arguments of `trj inspect`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The mesh file (OBJ, glTF or GLB).
    pub mesh: PathBuf,
    /// The file's up axis (x, -x, y, -y, z, -z).
    #[arg(long, default_value = "y")]
    pub up: Axis,
    /// The axis the character faces.
    #[arg(long, default_value = "z")]
    pub forward: Axis,
    /// Canonical height in metres.
    #[arg(long, default_value_t = mesh::CANONICAL_HEIGHT)]
    pub height: f64,
    /// Weld tolerance as a fraction of the bounding-box diagonal.
    #[arg(long, default_value_t = 1e-6)]
    pub weld: f64,
    /// Keep only parts (OBJ groups, glTF meshes) whose name contains this text.
    #[arg(long)]
    pub part: Option<String>,
    /// Eigenpairs for the Wave Kernel Signature (0 skips it).
    #[arg(long, default_value_t = 64)]
    pub wks_k: usize,
}

/// Runs `trj inspect`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let t = Instant::now();
    let imported =
        mesh::load(&args.mesh).with_context(|| format!("cannot import {}", args.mesh.display()))?;
    let load_ms = ms(t);
    for w in &imported.warnings {
        println!("warning: {w}");
    }
    let source = match &args.part {
        Some(text) => imported.select_parts(|name| name.contains(text.as_str()))?,
        None => imported.mesh.clone(),
    };
    let options = PrepareOptions {
        convention: AxisConvention {
            up: args.up,
            forward: args.forward,
        },
        height: Some(args.height),
        weld_tolerance: args.weld,
        ..Default::default()
    };
    let t = Instant::now();
    let surface = Surface::prepare(&source, &options)?;
    let prepare_ms = ms(t);
    let r = &surface.report;
    let (lo, hi) = source.bounds().context("no vertices")?;
    println!("file           {}", args.mesh.display());
    println!(
        "parts          {} ({})",
        imported.parts.len(),
        summarise_parts(&imported.parts)
    );
    println!(
        "imported       {} vertices, {} triangles ({load_ms:.1} ms)",
        r.imported_vertices, r.imported_triangles
    );
    println!(
        "welded         {} vertices ({} seam duplicates merged)",
        r.welded_vertices,
        r.imported_vertices - r.welded_vertices
    );
    println!(
        "surface        {} vertices, {} faces; {} degenerate triangles removed, {} unreferenced vertices",
        surface.positions.len(),
        surface.faces.len(),
        r.degenerate_triangles,
        r.unreferenced_vertices
    );
    println!(
        "edges          {} boundary (holes/borders), {} non-manifold",
        r.boundary_edges, r.nonmanifold_edges
    );
    let total: f64 = surface.components.areas.iter().sum();
    let shares: Vec<String> = surface
        .components
        .areas
        .iter()
        .take(6)
        .map(|a| format!("{:.1}%", 100.0 * a / total))
        .collect();
    println!(
        "components     {} (area share: {}{})",
        surface.components.count(),
        shares.join(", "),
        if surface.components.count() > 6 {
            ", ..."
        } else {
            ""
        }
    );
    println!(
        "bounds (file)  min {:.4?} max {:.4?}",
        lo.to_array(),
        hi.to_array()
    );
    let n = &surface.normalization;
    println!(
        "normalisation  up {:?}, forward {:?}, scale {:.6}, translation {:.4?} (to {} m tall)",
        args.up,
        args.forward,
        n.scale,
        n.translation.to_array(),
        args.height
    );
    println!("prepare        {prepare_ms:.1} ms");

    let t = Instant::now();
    let solver = PoissonSolver::new(&surface.positions, &surface.faces, &surface.components)?;
    let factor_ms = ms(t);
    let op = JacobianOperator::new(&surface.positions, &surface.faces);
    let t = Instant::now();
    let rebuilt = solver.solve(op.rest(), solver.centroid(&surface.positions));
    let solve_ms = ms(t);
    let frames = 32;
    let batch: Vec<_> = (0..frames)
        .flat_map(|_| op.rest().iter().copied())
        .collect();
    let centroids = vec![solver.centroid(&surface.positions); frames];
    let t = Instant::now();
    let _ = solver.solve_frames(&batch, &centroids);
    let batch_ms = ms(t);
    let diag = (hi - lo).length() * n.scale;
    let max_err = rebuilt
        .iter()
        .zip(&surface.positions)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0, f64::max);
    let nonzeros = match solver.single_frame_nonzeros() {
        Some(single) => format!(
            "{} factor non-zeros, {single} in the single-frame factor",
            solver.factor_nonzeros()
        ),
        None => format!("{} factor non-zeros", solver.factor_nonzeros()),
    };
    println!(
        "poisson        factorisation {factor_ms:.1} ms ({nonzeros}), one solve {solve_ms:.2} ms, {frames} frames {batch_ms:.1} ms"
    );
    println!(
        "rest rebuild   max error {:.3e} m ({:.3e} of the diagonal)",
        max_err,
        max_err / diag
    );
    if args.wks_k > 0 {
        let t = Instant::now();
        let opts = WksOptions {
            eigenpairs: args.wks_k,
            ..Default::default()
        };
        match wks::wks_faces(
            &surface.positions,
            &surface.faces,
            surface.components.count(),
            &opts,
        ) {
            Ok(w) => println!(
                "wks            k = {}, {} energies, {:.1} ms",
                args.wks_k,
                w.ncols(),
                ms(t)
            ),
            Err(e) => println!("wks            failed: {e}"),
        }
    }
    Ok(())
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn summarise_parts(parts: &[mesh::Part]) -> String {
    let names: Vec<String> = parts
        .iter()
        .take(5)
        .map(|p| format!("{:?}: {} triangles", p.name, p.triangles.len()))
        .collect();
    let more = if parts.len() > 5 {
        format!(", {} more", parts.len() - 5)
    } else {
        String::new()
    };
    names.join(", ") + &more
}
