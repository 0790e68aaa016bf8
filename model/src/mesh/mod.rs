//! Mesh import and preparation: everything between a user's file and the operators.
//!
//! - [`TriMesh`]: triangles and positions exactly as imported (seams still split), the
//!   buffer the engine uploads to;
//! - [`load`] for OBJ, glTF and GLB;
//! - [`Normalization`]: the map into the canonical frame (Y up, facing +Z, feet at 0,
//!   canonical height) and back;
//! - [`Surface`]: the welded, cleaned mesh the operators are built on, with the map back to
//!   the imported vertex buffer and its connected components;
//! - [`gltf_animation`]: a glTF file's animations, its nodes and skin sampled at any time.

mod error;
mod gltf;
pub mod gltf_animation;
mod normalize;
mod obj;
pub mod shapes;
mod surface;

pub use error::MeshError;
pub use gltf::MeshBinding;
pub use gltf_animation::{AnimationInfo, GltfAnimations, SampleRate, Trs};
pub use normalize::{Axis, AxisConvention, CANONICAL_HEIGHT, Normalization};
pub use obj::{RenderBuffer, RenderOptions, load_obj_render};
pub use surface::{Components, PrepareOptions, PrepareReport, Surface, VertexLink};

use glam::DVec3;
use std::path::Path;

/// A triangle mesh as imported: one position per vertex of the source buffer, triangles
/// indexing into it. Vertices split along UV or normal seams are still separate here.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions in the file's own units and axes (node transforms applied).
    pub positions: Vec<DVec3>,
    /// Triangles as indices into `positions`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// A mesh with what the importer had to say about it.
#[derive(Debug, Clone, Default)]
pub struct ImportedMesh {
    /// The triangles.
    pub mesh: TriMesh,
    /// Which axes the file format declares (glTF: Y up, +Z forward).
    pub convention: AxisConvention,
    /// Named parts (OBJ objects and groups, glTF meshes), in triangle order.
    pub parts: Vec<Part>,
    /// Things skipped or repaired during import (points and lines ignored, ngons split, ...).
    pub warnings: Vec<String>,
    /// The file's skin, for code that drives the mesh by its own rig (ground truth of an
    /// artist-rigged character); `None` for OBJ and unskinned glTF. The method ignores it.
    pub skin: Option<ImportedSkin>,
}

/// A glTF skin as imported: the joints at their rest transforms and each vertex's weights.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportedSkin {
    /// Joints in the skin's order.
    pub joints: Vec<SkinJoint>,
    /// Per vertex of [`ImportedMesh::mesh`]: `(joint, weight)` pairs with positive weights
    /// summing to one; empty for a vertex of an unskinned part.
    pub influences: Vec<Vec<(u16, f64)>>,
}

/// One joint of an [`ImportedSkin`].
#[derive(Debug, Clone, PartialEq)]
pub struct SkinJoint {
    /// The node's name (may be empty).
    pub name: String,
    /// Parent joint (an index into [`ImportedSkin::joints`]), `None` for a root.
    pub parent: Option<usize>,
    /// The joint's position at rest, in the file's units and axes (the frame of
    /// [`TriMesh::positions`]).
    pub position: DVec3,
}

/// A named run of triangles of an imported mesh.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    /// The name in the file (may be empty).
    pub name: String,
    /// The triangles of `ImportedMesh::mesh` that belong to it.
    pub triangles: std::ops::Range<usize>,
}

impl ImportedMesh {
    /// Validates a freshly parsed mesh and wraps it. `ignored` names what the importer left
    /// out (points, lines), for the message when no triangle is left.
    pub(crate) fn finish(
        mesh: TriMesh,
        parts: Vec<Part>,
        warnings: Vec<String>,
        ignored: Option<String>,
    ) -> Result<Self, MeshError> {
        if mesh.triangles.is_empty() {
            let detail = ignored
                .map(|what| format!(" ({what} ignored)"))
                .unwrap_or_default();
            return Err(MeshError::Empty { detail });
        }
        mesh.validate()?;
        Ok(Self {
            mesh,
            convention: AxisConvention::default(),
            parts,
            warnings,
            skin: None,
        })
    }

    /// The mesh restricted to the parts whose name `keep` accepts (vertices compacted).
    /// An error if no triangle is left.
    pub fn select_parts(&self, keep: impl Fn(&str) -> bool) -> Result<TriMesh, MeshError> {
        let triangles: Vec<[u32; 3]> = self
            .parts
            .iter()
            .filter(|p| keep(&p.name))
            .flat_map(|p| self.mesh.triangles[p.triangles.clone()].iter().copied())
            .collect();
        let mut remap = vec![u32::MAX; self.mesh.positions.len()];
        let mut positions = Vec::new();
        let triangles: Vec<[u32; 3]> = triangles
            .iter()
            .map(|t| {
                t.map(|i| {
                    if remap[i as usize] == u32::MAX {
                        remap[i as usize] = positions.len() as u32;
                        positions.push(self.mesh.positions[i as usize]);
                    }
                    remap[i as usize]
                })
            })
            .collect();
        if triangles.is_empty() {
            let names: Vec<&str> = self
                .parts
                .iter()
                .map(|p| p.name.as_str())
                .take(20)
                .collect();
            return Err(MeshError::Empty {
                detail: format!(" in the selected parts (parts are: {})", names.join(", ")),
            });
        }
        Ok(TriMesh {
            positions,
            triangles,
        })
    }
}

impl TriMesh {
    /// Checks that the mesh has triangles, finite positions and in-range indices.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty {
                detail: String::new(),
            });
        }
        if let Some((index, p)) = self
            .positions
            .iter()
            .enumerate()
            .find(|(_, p)| !p.is_finite())
        {
            return Err(MeshError::NonFinite {
                index,
                position: p.to_array(),
            });
        }
        let count = self.positions.len();
        for (triangle, t) in self.triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= count) {
                return Err(MeshError::IndexOutOfRange {
                    triangle,
                    index: index.into(),
                    count,
                });
            }
        }
        Ok(())
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<(DVec3, DVec3)> {
        bounds(&self.positions)
    }
}

/// Axis-aligned bounding box of points; `None` when empty.
pub fn bounds(points: &[DVec3]) -> Option<(DVec3, DVec3)> {
    let first = *points.first()?;
    Some(
        points
            .iter()
            .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p))),
    )
}

/// Loads an OBJ, glTF or GLB file by its extension. The result is validated. An OBJ's
/// vertices come per object in the order the faces first use them, unused ones dropped; see
/// [`load_in_file_order`] for data indexed by the file's own vertices.
pub fn load(path: impl AsRef<Path>) -> Result<ImportedMesh, MeshError> {
    load_with(path.as_ref(), obj::VertexOrder::FirstUse)
}

/// Like [`load`], but an OBJ's vertices are the file's `v` lines, in order and all of them
/// (unused ones too), as glTF's are its buffers': what per-vertex data made elsewhere, such
/// as the frames of a mesh sequence, is indexed by.
pub fn load_in_file_order(path: impl AsRef<Path>) -> Result<ImportedMesh, MeshError> {
    load_with(path.as_ref(), obj::VertexOrder::File)
}

fn load_with(path: &Path, order: obj::VertexOrder) -> Result<ImportedMesh, MeshError> {
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let bytes = std::fs::read(path).map_err(|reason| MeshError::Io {
        path: path.into(),
        reason,
    })?;
    match extension.as_str() {
        "obj" => obj::load_obj_bytes(&bytes, order),
        "gltf" | "glb" => gltf::load_gltf_bytes(&bytes, path.parent()),
        _ => Err(MeshError::UnsupportedFormat { extension }),
    }
}

/// Loads an OBJ from memory. Materials are not read; only geometry matters here.
pub fn load_obj_bytes(bytes: &[u8]) -> Result<ImportedMesh, MeshError> {
    obj::load_obj_bytes(bytes, obj::VertexOrder::FirstUse)
}

/// Loads an OBJ from memory with its vertices in the file's order, as [`load_in_file_order`].
pub fn load_obj_bytes_in_file_order(bytes: &[u8]) -> Result<ImportedMesh, MeshError> {
    obj::load_obj_bytes(bytes, obj::VertexOrder::File)
}

/// Loads a glTF (JSON) or GLB from memory. `base` is the folder external buffers are read
/// from; with `None`, only embedded (GLB or data-URI) buffers are allowed.
pub fn load_gltf_bytes(bytes: &[u8], base: Option<&Path>) -> Result<ImportedMesh, MeshError> {
    gltf::load_gltf_bytes(bytes, base)
}
