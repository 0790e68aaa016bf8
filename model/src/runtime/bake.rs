//! Baking an animation into a standard glTF binary: the imported mesh with one morph target
//! per frame and a weights animation that steps through them, so any glTF viewer (Blender,
//! three.js, Bevy) plays it without this project.

use glam::DVec3;
use serde_json::json;
use std::path::Path;

/// Errors of baking.
#[derive(Debug, thiserror::Error)]
pub enum BakeError {
    /// Nothing to write.
    #[error("nothing to bake: {0}")]
    Empty(String),
    /// The file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

fn push_f32s(bin: &mut Vec<u8>, values: impl IntoIterator<Item = f32>) -> (usize, usize) {
    let start = bin.len();
    for v in values {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    (start, bin.len() - start)
}

fn min_max(points: &[DVec3]) -> ([f64; 3], [f64; 3]) {
    let lo = points
        .iter()
        .fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p));
    let hi = points
        .iter()
        .fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
    // glTF bounds are compared against f32 data: round outwards.
    let f = |v: DVec3, up: bool| {
        v.to_array().map(|x| {
            let y = x as f32 as f64;
            if up { y.max(x) } else { y.min(x) }
        })
    };
    (f(lo, false), f(hi, true))
}

/// Writes `frames` (each a full vertex buffer matching `rest`) as a GLB with morph-target
/// animation at `fps`.
pub fn write_glb(
    path: &Path,
    rest: &[DVec3],
    triangles: &[[u32; 3]],
    frames: &[Vec<DVec3>],
    fps: f64,
) -> Result<(), BakeError> {
    if rest.is_empty() || triangles.is_empty() || frames.is_empty() {
        return Err(BakeError::Empty(
            "a mesh and at least one frame are needed".into(),
        ));
    }
    if let Some(bad) = frames.iter().position(|f| f.len() != rest.len()) {
        return Err(BakeError::Empty(format!(
            "frame {bad} has {} vertices, the mesh {}",
            frames[bad].len(),
            rest.len()
        )));
    }
    let n = frames.len();
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut view = |(offset, length): (usize, usize), target: Option<u32>| {
        let mut v = json!({"buffer": 0, "byteOffset": offset, "byteLength": length});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        views.push(v);
        views.len() - 1
    };
    let indices = {
        let start = bin.len();
        for t in triangles {
            for i in t {
                bin.extend_from_slice(&i.to_le_bytes());
            }
        }
        view((start, bin.len() - start), Some(34963))
    };
    accessors.push(json!({"bufferView": indices, "componentType": 5125, "count": triangles.len() * 3, "type": "SCALAR"}));
    let base = view(
        push_f32s(
            &mut bin,
            rest.iter().flat_map(|p| p.to_array().map(|x| x as f32)),
        ),
        Some(34962),
    );
    let (lo, hi) = min_max(rest);
    accessors.push(json!({"bufferView": base, "componentType": 5126, "count": rest.len(), "type": "VEC3", "min": lo, "max": hi}));
    let mut targets = Vec::with_capacity(n);
    for frame in frames {
        let delta: Vec<DVec3> = frame.iter().zip(rest).map(|(p, r)| *p - *r).collect();
        let v = view(
            push_f32s(
                &mut bin,
                delta.iter().flat_map(|p| p.to_array().map(|x| x as f32)),
            ),
            Some(34962),
        );
        let (lo, hi) = min_max(&delta);
        accessors.push(json!({"bufferView": v, "componentType": 5126, "count": rest.len(), "type": "VEC3", "min": lo, "max": hi}));
        targets.push(json!({"POSITION": accessors.len() - 1}));
    }
    let times: Vec<f32> = (0..n).map(|k| (k as f64 / fps) as f32).collect();
    let input = view(push_f32s(&mut bin, times.iter().copied()), None);
    accessors.push(json!({"bufferView": input, "componentType": 5126, "count": n, "type": "SCALAR", "min": [times[0]], "max": [times[n - 1]]}));
    let input = accessors.len() - 1;
    let weights = view(
        push_f32s(
            &mut bin,
            (0..n * n).map(|i| if i / n == i % n { 1.0 } else { 0.0 }),
        ),
        None,
    );
    accessors.push(
        json!({"bufferView": weights, "componentType": 5126, "count": n * n, "type": "SCALAR"}),
    );
    let output = accessors.len() - 1;
    let doc = json!({
        "asset": {"version": "2.0", "generator": "trj bake (Temporal Residual Jacobians)"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "character"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "targets": targets}], "weights": vec![0.0; n]}],
        "animations": [{"name": "trj", "samplers": [{"input": input, "output": output, "interpolation": "LINEAR"}], "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": accessors,
    });
    let mut json_bytes = serde_json::to_vec(&doc).expect("a JSON value serialises");
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut glb = Vec::with_capacity(total);
    glb.extend_from_slice(b"glTF");
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&(total as u32).to_le_bytes());
    glb.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&json_bytes);
    glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"BIN\0");
    glb.extend_from_slice(&bin);
    std::fs::write(path, glb).map_err(|source| BakeError::Io {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn baked_glb_reads_back_with_its_morph_targets() {
        let m = shapes::icosphere(1, 1.0);
        let frames: Vec<Vec<DVec3>> = (0..5)
            .map(|k| {
                m.positions
                    .iter()
                    .map(|p| *p * (1.0 + 0.1 * k as f64))
                    .collect()
            })
            .collect();
        let path = std::env::temp_dir().join(format!("trj-bake-{}.glb", std::process::id()));
        write_glb(&path, &m.positions, &m.triangles, &frames, 30.0).unwrap();
        let (doc, buffers, _) = gltf::import(&path).unwrap();
        let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
        let reader = prim.reader(|b| Some(&buffers[b.index()]));
        let base: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
        let targets: Vec<_> = reader.read_morph_targets().collect();
        assert_eq!(targets.len(), 5);
        let (pos, _, _) = &targets[3];
        for ((d, b), want) in pos.clone().unwrap().zip(&base).zip(&frames[3]) {
            for k in 0..3 {
                assert!(((b[k] + d[k]) as f64 - want[k]).abs() < 1e-5);
            }
        }
        let anim = doc.animations().next().unwrap();
        assert_eq!(anim.channels().count(), 1);
        std::fs::remove_file(&path).ok();
        assert!(write_glb(&path, &m.positions, &m.triangles, &[], 30.0).is_err());
    }
}
