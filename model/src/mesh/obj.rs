//! Wavefront OBJ import through `tobj`.

use super::{ImportedMesh, MeshError, Part, TriMesh};
use glam::DVec3;

pub(super) fn load_obj_bytes(bytes: &[u8]) -> Result<ImportedMesh, MeshError> {
    let mut warnings = Vec::new();
    let text = String::from_utf8_lossy(bytes);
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
    let mut reader = std::io::BufReader::new(bytes);
    // Materials are irrelevant to geometry; a missing .mtl must not fail the import.
    let (models, _materials) = tobj::load_obj_buf(&mut reader, &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| MeshError::Obj(e.to_string()))?;
    let mut mesh = TriMesh::default();
    let mut parts = Vec::new();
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
        mesh.positions.extend(
            m.positions
                .chunks_exact(3)
                .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)),
        );
        for (k, t) in m.indices.chunks_exact(3).enumerate() {
            let tri = [t[0], t[1], t[2]].map(|i| base + i as u64);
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
