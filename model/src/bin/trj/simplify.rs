//! `trj simplify`: decimate an OBJ to a face budget while keeping its texture coordinates,
//! so a dense character can ship at a size the model animates quickly.
//!
//! The OBJ is read with one index per corner (a vertex per position/UV pair), the index
//! buffer is simplified over that same vertex buffer with meshoptimizer (which keeps UV
//! seams intact), and the vertices still in use are compacted and written with `v/vt/vn`.

use anyhow::{Context, bail};
use clap::Args as ClapArgs;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Arguments of `trj simplify`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The OBJ to decimate.
    #[arg(long)]
    pub input: PathBuf,
    /// The OBJ to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Target number of triangles.
    #[arg(long, default_value_t = 3000)]
    pub faces: usize,
    /// Keep only objects and groups whose name contains this text.
    #[arg(long)]
    pub part: Option<String>,
    /// Material library to reference from the output (`mtllib` and `usemtl` lines).
    #[arg(long)]
    pub mtllib: Option<String>,
    /// Material name for `usemtl` (with `--mtllib`).
    #[arg(long, default_value = "material")]
    pub material: String,
}

/// One corner-unique vertex buffer with triangles.
struct Buffer {
    positions: Vec<[f32; 3]>,
    uvs: Option<Vec<[f32; 2]>>,
    indices: Vec<u32>,
}

fn read(args: &Args) -> anyhow::Result<Buffer> {
    let options = trj::mesh::RenderOptions {
        flip_v: false,
        part: args.part.clone(),
    };
    let read = trj::mesh::load_obj_render(&args.input, &options)
        .with_context(|| format!("cannot use {}", args.input.display()))?;
    eprintln!(
        "read {} triangles, {} vertices from parts {:?}",
        read.indices.len() / 3,
        read.positions.len(),
        read.parts
    );
    Ok(Buffer {
        positions: read.positions,
        uvs: read.uvs,
        indices: read.indices,
    })
}

/// Keeps only the vertices the triangles use, renumbered in order of first use.
fn compact(buffer: &Buffer, indices: &[u32]) -> Buffer {
    let mut remap = vec![u32::MAX; buffer.positions.len()];
    let mut out = Buffer {
        positions: Vec::new(),
        uvs: buffer.uvs.as_ref().map(|_| Vec::new()),
        indices: Vec::with_capacity(indices.len()),
    };
    for &i in indices {
        let i = i as usize;
        if remap[i] == u32::MAX {
            remap[i] = out.positions.len() as u32;
            out.positions.push(buffer.positions[i]);
            if let (Some(dst), Some(src)) = (&mut out.uvs, &buffer.uvs) {
                dst.push(src[i]);
            }
        }
        out.indices.push(remap[i]);
    }
    out
}

/// Area-weighted smooth normals, shared by vertices at the same position so that UV seams
/// do not show as creases.
fn smooth_normals(buffer: &Buffer) -> Vec<[f32; 3]> {
    use std::collections::HashMap;
    let key = |p: &[f32; 3]| p.map(f32::to_bits);
    let mut sums: HashMap<[u32; 3], [f64; 3]> = HashMap::new();
    for t in buffer.indices.chunks_exact(3) {
        let [a, b, c] = [0, 1, 2].map(|k| buffer.positions[t[k] as usize].map(f64::from));
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        for &i in t {
            let s = sums.entry(key(&buffer.positions[i as usize])).or_default();
            for k in 0..3 {
                s[k] += n[k];
            }
        }
    }
    buffer
        .positions
        .iter()
        .map(|p| {
            let s = sums.get(&key(p)).copied().unwrap_or([0.0, 1.0, 0.0]);
            let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
            if len > 0.0 {
                s.map(|x| (x / len) as f32)
            } else {
                [0.0, 1.0, 0.0]
            }
        })
        .collect()
}

fn write(args: &Args, buffer: &Buffer) -> anyhow::Result<()> {
    let normals = smooth_normals(buffer);
    let mut text = String::new();
    writeln!(
        text,
        "# Simplified by `trj simplify` from {}: {} triangles",
        args.input
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        buffer.indices.len() / 3
    )?;
    if let Some(lib) = &args.mtllib {
        writeln!(text, "mtllib {lib}")?;
    }
    for p in &buffer.positions {
        writeln!(text, "v {} {} {}", p[0], p[1], p[2])?;
    }
    if let Some(uvs) = &buffer.uvs {
        for t in uvs {
            writeln!(text, "vt {} {}", t[0], t[1])?;
        }
    }
    for n in &normals {
        writeln!(text, "vn {} {} {}", n[0], n[1], n[2])?;
    }
    writeln!(text, "o {}", args.part.as_deref().unwrap_or("mesh"))?;
    if args.mtllib.is_some() {
        writeln!(text, "usemtl {}", args.material)?;
    }
    for t in buffer.indices.chunks_exact(3) {
        let corner = |i: u32| {
            let i = i + 1;
            if buffer.uvs.is_some() {
                format!("{i}/{i}/{i}")
            } else {
                format!("{i}//{i}")
            }
        };
        writeln!(text, "f {} {} {}", corner(t[0]), corner(t[1]), corner(t[2]))?;
    }
    std::fs::write(&args.out, text).with_context(|| format!("cannot write {}", args.out.display()))
}

/// Runs `trj simplify`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let buffer = read(args)?;
    let target = (3 * args.faces).min(buffer.indices.len());
    let mut error = 0.0f32;
    // Error bound 1 (relative to the mesh's extent): the face budget decides, not the error.
    let indices = meshopt::simplify_decoder(
        &buffer.indices,
        &buffer.positions,
        target,
        1.0,
        meshopt::SimplifyOptions::None,
        Some(&mut error),
    );
    if indices.is_empty() {
        bail!("simplification left no triangles");
    }
    let indices = meshopt::optimize_vertex_cache(&indices, buffer.positions.len());
    let out = compact(&buffer, &indices);
    write(args, &out)?;
    eprintln!(
        "wrote {}: {} triangles, {} vertices (relative error {error:.4})",
        args.out.display(),
        out.indices.len() / 3,
        out.positions.len()
    );
    Ok(())
}
