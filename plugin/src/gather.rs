//! From a Bevy entity hierarchy to one character: the meshes under an animator's entity,
//! in its space, as one [`TriMesh`] (parts stay separate components there, placed together
//! by `trj::spatial::placement`), plus the way back into each mesh's own local space.
//!
//! Skinned meshes are taken in the pose their skin gives them now: for a freshly spawned
//! glTF scene, the pose of the file's nodes, as `trj::mesh::load` takes it (the bind pose
//! only where the nodes' rest transforms match the inverse bind matrices); the rig is
//! ignored afterwards.

use crate::worker::TargetSpace;
use bevy::math::Affine3A;
use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
use bevy::mesh::{Indices, Mesh, Mesh3d, PrimitiveTopology, VertexAttributeValues};
use bevy::prelude::*;
use glam::{DAffine3, DMat4, DVec3};
use trj::mesh::TriMesh;

/// One mesh entity of a character.
pub(crate) struct GatheredTarget {
    pub entity: Entity,
    pub handle: Handle<Mesh>,
    pub skinned: Option<SkinnedMesh>,
    pub space: TargetSpace,
}

/// A character ready to be prepared.
pub(crate) struct Gathered {
    pub mesh: TriMesh,
    pub targets: Vec<GatheredTarget>,
}

/// Whether gathering can go ahead.
pub(crate) enum GatherState {
    /// Meshes are still loading or the scene has not spawned yet.
    NotYet,
    /// Everything is there.
    Ready(Gathered),
}

fn daffine(a: &Affine3A) -> DAffine3 {
    DAffine3::from_cols_array(&a.to_cols_array().map(f64::from))
}

fn dmat4(m: &Mat4) -> DMat4 {
    DMat4::from_cols_array(&m.to_cols_array().map(f64::from))
}

/// Read access the gathering needs.
pub(crate) struct GatherInput<'a, 'w, 's> {
    pub children: &'a Query<'w, 's, &'static Children>,
    pub nodes: &'a Query<
        'w,
        's,
        (
            Option<&'static Mesh3d>,
            &'static GlobalTransform,
            Option<&'static SkinnedMesh>,
        ),
    >,
    pub meshes: &'a Assets<Mesh>,
    pub bindposes: Option<&'a Assets<SkinnedMeshInverseBindposes>>,
    pub assets: &'a AssetServer,
}

/// The mesh entities at and under `root`, in hierarchy order.
pub(crate) fn mesh_entities(root: Entity, input: &GatherInput) -> Vec<Entity> {
    std::iter::once(root)
        .chain(input.children.iter_descendants(root))
        .filter(|&e| matches!(input.nodes.get(e), Ok((Some(_), _, _))))
        .collect()
}

/// The shape of the character under `root` (mesh entities, vertices), for noticing that it
/// has stopped changing before it is gathered; `None` while meshes are still loading.
pub(crate) fn gather_shape(
    root: Entity,
    input: &GatherInput,
) -> Result<Option<(usize, usize)>, String> {
    let entities = mesh_entities(root, input);
    if entities.is_empty() {
        return Ok(None);
    }
    let mut vertices = 0;
    for &entity in &entities {
        let Ok((Some(mesh3d), _, _)) = input.nodes.get(entity) else {
            unreachable!("mesh_entities keeps only entities with a mesh");
        };
        if input.assets.load_state(&mesh3d.0).is_failed() {
            return Err(format!("the mesh of {entity} failed to load"));
        }
        let Some(mesh) = input.meshes.get(&mesh3d.0) else {
            return Ok(None);
        };
        vertices += mesh.count_vertices();
    }
    Ok(Some((entities.len(), vertices)))
}

/// Gathers the character under `root`.
pub(crate) fn gather(root: Entity, input: &GatherInput) -> Result<GatherState, String> {
    let Ok((_, root_global, _)) = input.nodes.get(root) else {
        return Err("the animator's entity has no GlobalTransform".into());
    };
    let root_inverse = daffine(&root_global.affine()).inverse();
    let entities = mesh_entities(root, input);
    if entities.is_empty() {
        return Ok(GatherState::NotYet);
    }
    let mut all = TriMesh::default();
    let mut targets = Vec::new();
    for entity in entities {
        let (Some(mesh3d), global, skinned) = input.nodes.get(entity).map_err(|e| e.to_string())?
        else {
            unreachable!("mesh_entities keeps only entities with a mesh");
        };
        if input.assets.load_state(&mesh3d.0).is_failed() {
            return Err(format!("the mesh of {entity} failed to load"));
        }
        let Some(mesh) = input.meshes.get(&mesh3d.0) else {
            return Ok(GatherState::NotYet);
        };
        let to_root = root_inverse * daffine(&global.affine());
        let (positions, triangles) = read_mesh(mesh).map_err(|e| format!("{entity}: {e}"))?;
        let positions = match skinned {
            Some(skin) => skinned_positions(mesh, skin, &positions, &root_inverse, input)
                .unwrap_or_else(|| {
                    positions
                        .iter()
                        .map(|&p| to_root.transform_point3(p))
                        .collect()
                }),
            None => positions
                .iter()
                .map(|&p| to_root.transform_point3(p))
                .collect(),
        };
        let base = all.positions.len();
        all.triangles
            .extend(triangles.iter().map(|t| t.map(|i| i + base as u32)));
        all.positions.extend(positions);
        targets.push(GatheredTarget {
            entity,
            handle: mesh3d.0.clone(),
            skinned: skinned.cloned(),
            space: TargetSpace {
                range: base..all.positions.len(),
                root_to_local: to_root.inverse(),
            },
        });
    }
    Ok(GatherState::Ready(Gathered { mesh: all, targets }))
}

/// A Bevy mesh of a [`TriMesh`] (positions and indices; the plugin fills in normals), with
/// its data kept in the main world so it can be animated.
pub fn mesh_from_trimesh(mesh: &TriMesh) -> Mesh {
    Mesh::new(
        PrimitiveTopology::TriangleList,
        bevy::asset::RenderAssetUsages::default(),
    )
    .with_inserted_attribute(
        Mesh::ATTRIBUTE_POSITION,
        mesh.positions
            .iter()
            .map(|p| p.to_array().map(|v| v as f32))
            .collect::<Vec<_>>(),
    )
    .with_inserted_indices(Indices::U32(mesh.triangles.concat()))
}

/// Positions and triangles of a triangle-list mesh.
pub(crate) fn read_mesh(mesh: &Mesh) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), String> {
    if mesh.primitive_topology() != PrimitiveTopology::TriangleList {
        return Err(format!(
            "the mesh is a {:?}, only triangle lists can be animated",
            mesh.primitive_topology()
        ));
    }
    let positions = match mesh.try_attribute(Mesh::ATTRIBUTE_POSITION) {
        Ok(VertexAttributeValues::Float32x3(p)) => p,
        Ok(_) => return Err("vertex positions are not three floats".into()),
        Err(e) => {
            return Err(format!(
                "no vertex positions in the main world ({e}); keep MAIN_WORLD in the mesh's asset usage"
            ));
        }
    };
    let n = positions.len();
    let flat: Vec<u32> = match mesh.try_indices_option() {
        Ok(Some(Indices::U16(i))) => i.iter().map(|&i| i as u32).collect(),
        Ok(Some(Indices::U32(i))) => i.clone(),
        Ok(None) => (0..n as u32).collect(),
        Err(e) => return Err(format!("indices are not in the main world ({e})")),
    };
    if flat.len() % 3 != 0 {
        return Err(format!("{} indices do not make triangles", flat.len()));
    }
    if let Some(bad) = flat.iter().find(|&&i| i as usize >= n) {
        return Err(format!("index {bad} is past the {n} vertices"));
    }
    Ok((
        positions
            .iter()
            .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect(),
        flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    ))
}

/// Linear-blend-skinned positions in the root's space, or `None` when the skin's data is
/// incomplete (the mesh is then taken as it lies).
fn skinned_positions(
    mesh: &Mesh,
    skin: &SkinnedMesh,
    positions: &[DVec3],
    root_inverse: &DAffine3,
    input: &GatherInput,
) -> Option<Vec<DVec3>> {
    let bindposes = input.bindposes?.get(&skin.inverse_bindposes)?;
    let joints: Vec<DMat4> = skin
        .joints
        .iter()
        .zip(bindposes.iter())
        .map(|(&j, inverse_bind)| {
            let (_, global, _) = input.nodes.get(j).ok()?;
            Some(DMat4::from(*root_inverse) * dmat4(&global.to_matrix()) * dmat4(inverse_bind))
        })
        .collect::<Option<_>>()?;
    let indices = match mesh.try_attribute(Mesh::ATTRIBUTE_JOINT_INDEX).ok()? {
        VertexAttributeValues::Uint16x4(v) => v.clone(),
        _ => return None,
    };
    let weights = match mesh.try_attribute(Mesh::ATTRIBUTE_JOINT_WEIGHT).ok()? {
        VertexAttributeValues::Float32x4(v) => v.clone(),
        _ => return None,
    };
    positions
        .iter()
        .zip(indices.iter().zip(&weights))
        .map(|(&p, (idx, w))| {
            let mut out = DVec3::ZERO;
            let mut total = 0.0;
            for k in 0..4 {
                let w = w[k] as f64;
                if w > 0.0 {
                    out += w * joints.get(idx[k] as usize)?.transform_point3(p);
                    total += w;
                }
            }
            (total > 0.0).then(|| out / total)
        })
        .collect()
}
