//! Wavefront OBJ import through `tobj`.

use super::{ImportedMesh, MeshError, Part, TriMesh};
use glam::DVec3;

/// Which order an OBJ's vertices come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum VertexOrder {
    /// tobj's: per object, in order of first use by the faces, unused vertices dropped.
    FirstUse,
    /// The file's `v` lines, all of them: what per-vertex data made elsewhere (mesh sequence
    /// frames) is indexed by.
    File,
}

/// Most vertices [`VertexOrder::File`] reads: their indices pass through tobj as `f32`.
const MAX_FILE_ORDER_VERTICES: usize = 1 << 24;

pub(super) fn load_obj_bytes(bytes: &[u8], order: VertexOrder) -> Result<ImportedMesh, MeshError> {
    let mut warnings = Vec::new();
    let text = String::from_utf8_lossy(bytes);
    // In file order, tobj reads a copy whose `v` lines hold each vertex's index instead of its
    // position: its output then names, per object vertex, the file's vertex, whatever order
    // it renumbered them in. The positions are read here.
    let file_order = match order {
        VertexOrder::FirstUse => None,
        VertexOrder::File => Some(index_copy(&text)?),
    };
    let (mut points, mut lines, mut ngons) = (0usize, 0usize, 0usize);
    for line in text.lines() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("p") => points += 1,
            Some("l") => lines += 1,
            Some("f") if words.count() > 3 => ngons += 1,
            _ => {}
        }
    }
    if points + lines > 0 {
        warnings.push(format!("ignored {points} point and {lines} line elements"));
    }
    if ngons > 0 {
        warnings.push(format!(
            "triangulated {ngons} faces with more than three corners"
        ));
    }
    let options = tobj::LoadOptions {
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let mut reader = std::io::BufReader::new(match &file_order {
        Some((copy, _)) => copy.as_bytes(),
        None => bytes,
    });
    // Materials are irrelevant to geometry; a missing .mtl must not fail the import.
    let (models, _materials) = tobj::load_obj_buf(&mut reader, &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| MeshError::Obj(e.to_string()))?;
    let mut mesh = TriMesh::default();
    let mut parts = Vec::new();
    if let Some((_, positions)) = file_order {
        mesh.positions = positions;
    }
    for model in &models {
        let first = mesh.triangles.len();
        let base = mesh.positions.len() as u64;
        let m = &model.mesh;
        if m.positions.len() % 3 != 0 {
            return Err(MeshError::Obj(format!(
                "object {:?} has a partial position",
                model.name
            )));
        }
        // Per object vertex, its index in the combined buffer.
        let global: Vec<u64> = match order {
            VertexOrder::FirstUse => {
                mesh.positions.extend(
                    m.positions
                        .chunks_exact(3)
                        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)),
                );
                (base..mesh.positions.len() as u64).collect()
            }
            // The index copy's x coordinates are whole numbers below 2^24, exact in f32.
            VertexOrder::File => m.positions.chunks_exact(3).map(|p| p[0] as u64).collect(),
        };
        for (k, t) in m.indices.chunks_exact(3).enumerate() {
            let tri =
                [t[0], t[1], t[2]].map(|i| global.get(i as usize).copied().unwrap_or(u64::MAX));
            if let Some(&bad) = tri.iter().find(|&&i| i >= mesh.positions.len() as u64) {
                return Err(MeshError::IndexOutOfRange {
                    triangle: mesh.triangles.len() + k,
                    index: bad,
                    count: mesh.positions.len(),
                });
            }
            mesh.triangles.push(tri.map(|i| i as u32));
        }
        parts.push(Part {
            name: model.name.clone(),
            triangles: first..mesh.triangles.len(),
        });
    }
    let what = (points + lines > 0).then(|| format!("{points} points and {lines} lines"));
    ImportedMesh::finish(mesh, parts, warnings, what)
}

/// The OBJ text with every `v` line's position replaced by the vertex's index (`v 7 0 0`),
/// and the positions in file order, parsed as tobj parses them (`f32`, divided by an
/// optional `w`; vertex colours ignored).
fn index_copy(text: &str) -> Result<(String, Vec<DVec3>), MeshError> {
    let mut copy = String::with_capacity(text.len());
    let mut positions = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        if words.next() != Some("v") {
            copy.push_str(line);
            copy.push('\n');
            continue;
        }
        let bad = || {
            MeshError::Obj(format!(
                "line {}: a vertex needs three numbers: {line:?}",
                n + 1
            ))
        };
        let rest: Vec<&str> = words.collect();
        let number = |w: &str| w.parse::<f32>().map_err(|_| bad());
        if rest.len() < 3 {
            return Err(bad());
        }
        // As tobj: three coordinates, then nothing, a weight w or an r g b colour.
        if rest.len() == 5 || rest.len() > 6 {
            return Err(MeshError::Obj(format!(
                "line {}: a vertex is x y z, then an optional w or r g b: {line:?}",
                n + 1
            )));
        }
        let mut p = [number(rest[0])?, number(rest[1])?, number(rest[2])?];
        if rest.len() == 4 {
            let w = number(rest[3])?;
            if w == 0.0 {
                return Err(MeshError::Obj(format!(
                    "line {}: vertex weight w is 0",
                    n + 1
                )));
            }
            p = p.map(|c| c / w);
        }
        if positions.len() >= MAX_FILE_ORDER_VERTICES {
            return Err(MeshError::Obj(format!(
                "more than {MAX_FILE_ORDER_VERTICES} vertices: too many to keep in file order"
            )));
        }
        copy.push_str(&format!("v {} 0 0\n", positions.len()));
        positions.push(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
    }
    Ok((copy, positions))
}

/// Options of [`load_obj_render`].
#[derive(Debug, Clone, Default)]
pub struct RenderOptions {
    /// Flip texture coordinates to the top-left origin of images (`v -> 1 - v`), as GPU
    /// engines sample them; off keeps OBJ's bottom-left origin.
    pub flip_v: bool,
    /// Keep only objects and groups whose name contains this text.
    pub part: Option<String>,
}

/// An OBJ as a renderer (or a decimator that must keep UV seams) needs it: one vertex per
/// distinct position/UV/normal corner, triangles over that buffer.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RenderBuffer {
    /// Positions in the file's units and axes.
    pub positions: Vec<[f32; 3]>,
    /// Per-vertex normals, when every kept part has them.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Texture coordinates, when every kept part has them (a part without UVs makes the whole
    /// buffer UV-less rather than half-mapped).
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Triangle corners.
    pub indices: Vec<u32>,
    /// The first diffuse texture the material library names that exists on disk.
    pub texture: Option<std::path::PathBuf>,
    /// Names of the parts kept.
    pub parts: Vec<String>,
}

/// Reads an OBJ into a [`RenderBuffer`] (ngons triangulated, points and lines ignored). A
/// missing or broken material library only costs the texture.
pub fn load_obj_render(
    path: &std::path::Path,
    options: &RenderOptions,
) -> Result<RenderBuffer, MeshError> {
    let load = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, materials) = tobj::load_obj(path, &load).map_err(|e| match e {
        tobj::LoadError::OpenFileFailed => MeshError::Io {
            path: path.to_path_buf(),
            reason: std::io::Error::new(std::io::ErrorKind::NotFound, "cannot open the file"),
        },
        e => MeshError::Obj(e.to_string()),
    })?;
    let materials = materials.unwrap_or_default();
    let mut out = RenderBuffer {
        normals: Some(Vec::new()),
        uvs: Some(Vec::new()),
        ..Default::default()
    };
    for model in &models {
        if let Some(part) = &options.part
            && !model.name.contains(part.as_str())
        {
            continue;
        }
        let m = &model.mesh;
        if m.positions.len() % 3 != 0 {
            return Err(MeshError::Obj(format!(
                "object {:?} has a partial position",
                model.name
            )));
        }
        let base = out.positions.len() as u32;
        let n = m.positions.len() / 3;
        out.positions
            .extend(m.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        match (&mut out.uvs, m.texcoords.len() == 2 * n) {
            (Some(uvs), true) => uvs.extend(m.texcoords.chunks_exact(2).map(|t| {
                if options.flip_v {
                    [t[0], 1.0 - t[1]]
                } else {
                    [t[0], t[1]]
                }
            })),
            _ => out.uvs = None,
        }
        match (&mut out.normals, m.normals.len() == 3 * n) {
            (Some(normals), true) => {
                normals.extend(m.normals.chunks_exact(3).map(|v| [v[0], v[1], v[2]]))
            }
            _ => out.normals = None,
        }
        for (k, &i) in m.indices.iter().enumerate() {
            if i as usize >= n {
                return Err(MeshError::IndexOutOfRange {
                    triangle: out.indices.len() / 3 + k / 3,
                    index: u64::from(i),
                    count: n,
                });
            }
        }
        out.indices.extend(m.indices.iter().map(|&i| i + base));
        if out.texture.is_none()
            && let Some(texture) = m
                .material_id
                .and_then(|id| materials.get(id))
                .and_then(|mat| mat.diffuse_texture.as_ref())
        {
            let file = path
                .parent()
                .unwrap_or(std::path::Path::new("."))
                .join(texture);
            out.texture = file.is_file().then_some(file);
        }
        out.parts.push(model.name.clone());
    }
    if out.indices.is_empty() {
        let detail = match &options.part {
            Some(p) => format!(" in parts named like {p:?}"),
            None => String::new(),
        };
        return Err(MeshError::Empty { detail });
    }
    Ok(out)
}

impl TriMesh {
    /// The mesh as OBJ text (positions and faces only).
    pub fn to_obj(&self) -> String {
        use std::fmt::Write as _;
        let mut text = String::with_capacity(32 * (self.positions.len() + self.triangles.len()));
        for p in &self.positions {
            let _ = writeln!(text, "v {} {} {}", p.x, p.y, p.z);
        }
        for t in &self.triangles {
            let _ = writeln!(text, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    fn temp(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("trj-obj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn to_obj_reads_back_as_the_same_mesh() {
        let mesh = shapes::grid(3, 2, 1.5, 1.0);
        let back = load_obj_bytes(mesh.to_obj().as_bytes(), VertexOrder::FirstUse)
            .unwrap()
            .mesh;
        // tobj renumbers vertices in order of first use: compare the triangles' corners.
        assert_eq!(back.triangles.len(), mesh.triangles.len());
        assert_eq!(back.positions.len(), mesh.positions.len());
        for (a, b) in back.triangles.iter().zip(&mesh.triangles) {
            for k in 0..3 {
                let (p, q) = (back.positions[a[k] as usize], mesh.positions[b[k] as usize]);
                assert!(p.distance(q) < 1e-6, "{p} vs {q}");
            }
        }
    }

    #[test]
    fn render_buffer_splits_seams_flips_v_and_filters_parts() {
        // Two triangles sharing an edge whose UVs differ across it: the shared positions
        // appear twice in the render buffer.
        let text = "o body\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 0.5 0.25\n\
                    f 1/1 2/2 3/3\nf 2/4 4/2 3/4\no hat\nv 0 2 0\nv 1 2 0\nv 0 3 0\nf 5 6 7\n";
        let path = temp("seams.obj", text);
        let body = load_obj_render(
            &path,
            &RenderOptions {
                flip_v: true,
                part: Some("body".into()),
            },
        )
        .unwrap();
        assert_eq!(body.parts, ["body"]);
        assert_eq!(body.indices.len(), 6);
        assert_eq!(
            body.positions.len(),
            6,
            "corners with distinct UVs stay apart"
        );
        let uvs = body.uvs.as_ref().unwrap();
        assert_eq!(uvs[0], [0.0, 1.0], "v flipped");
        assert!(body.normals.is_none());
        // The hat has no UVs, so the whole buffer loses them.
        let all = load_obj_render(&path, &RenderOptions::default()).unwrap();
        assert_eq!(all.parts, ["body", "hat"]);
        assert_eq!(all.indices.len(), 9);
        assert!(all.uvs.is_none());
        assert!(matches!(
            load_obj_render(
                &path,
                &RenderOptions {
                    part: Some("wheel".into()),
                    ..Default::default()
                }
            ),
            Err(MeshError::Empty { .. })
        ));
        assert!(matches!(
            load_obj_render(
                &path.with_file_name("missing.obj"),
                &RenderOptions::default()
            ),
            Err(MeshError::Io { .. })
        ));
    }
}
