//! Live skeletons as motion sources: a rigged character in the scene, animated by whatever
//! the game runs (an `AnimationGraph`'s blends and transitions, IK, code), read onto the
//! stick figure as it moves. Characters that follow one run in the causal mode
//! ([`trj::nn::causal`]): each frame is computed from the poses seen so far, as soon as its
//! pose is read, instead of a window ahead of a playhead.

use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
use bevy::mesh::{Mesh3d, VertexAttributeValues};
use bevy::prelude::*;
use glam::DMat4;
use std::collections::VecDeque;
use std::time::Instant;
use trj::mesh::{ImportedSkin, Normalization, SkinJoint};
use trj::motion::gltf_clip::RigRetarget;
use trj::motion::{CANONICAL_FPS, Frame, JointMap, Skeleton};

/// Reads the rigged character on this entity (a glTF scene root, or any entity with a
/// skinned mesh below it) onto the stick figure, for every
/// [`TemporalJacobianAnimator`](crate::TemporalJacobianAnimator) whose `source` it is. The
/// rig's joints are recognised by their names (CesiumMan's, Quaternius', MakeHuman's,
/// Mixamo's, or any convention the generic matcher reads by side, body part and tree:
/// [`JointMap::detect_tree`]); its rest is its bind pose; poses are read relative to this
/// entity, so moving or turning it moves no follower.
#[derive(Component, Reflect, Clone, Debug)]
#[reflect(Component)]
#[require(LiveSkeletonStatus)]
pub struct LiveSkeleton {
    /// Poses read per second of the app's virtual time: the motion rate the networks were
    /// trained at, [`CANONICAL_FPS`], unless your weights say otherwise.
    pub fps: f64,
}

impl Default for LiveSkeleton {
    fn default() -> Self {
        Self { fps: CANONICAL_FPS }
    }
}

/// Where a [`LiveSkeleton`] is; kept up to date by the plugin.
#[derive(Component, Reflect, Clone, Debug, Default, PartialEq)]
#[reflect(Component, Default)]
pub enum LiveSkeletonStatus {
    /// No skinned mesh below the entity yet (a scene still spawning).
    #[default]
    Searching,
    /// Read every frame through the rig's joint map of this name.
    Following(String),
    /// The rig cannot drive the stick figure (joints it lacks are named); followers hold
    /// their last pose.
    Failed(String),
}

/// One pose read from a live skeleton.
#[derive(Clone, Debug)]
pub(crate) struct LiveFrame {
    /// Its number, counting from the first pose read.
    pub index: u64,
    pub frame: Frame,
    /// When it was read.
    pub at: Instant,
}

/// How far back a reader keeps poses (a follower that falls further behind jumps ahead).
const KEPT: usize = 64;

/// The plugin's state of one live skeleton.
#[derive(Component)]
pub(crate) struct SkeletonReader {
    /// The skin's joint entities, in the skin's order.
    joints: Vec<Entity>,
    rig: RigRetarget,
    /// Poses read, oldest first.
    pub frames: VecDeque<LiveFrame>,
    /// Seconds of virtual time since the first pose.
    clock: f64,
}

impl SkeletonReader {
    /// The stick figure the poses are on.
    pub fn skeleton(&self) -> &Skeleton {
        self.rig.skeleton()
    }

    /// The pose numbered `index`, if still kept (numbers skip where a slow tick spanned
    /// several frame times).
    pub fn get(&self, index: u64) -> Option<&LiveFrame> {
        let at = self.frames.binary_search_by_key(&index, |f| f.index).ok()?;
        self.frames.get(at)
    }

    /// Number of the next pose to be read.
    pub fn next_index(&self) -> u64 {
        self.frames.back().map_or(0, |f| f.index + 1)
    }
}

/// Bevy's single-precision matrix in the workspace's glam.
fn dmat4(m: &Mat4) -> DMat4 {
    DMat4::from_cols_array(&m.to_cols_array().map(f64::from))
}

type Transforms<'w, 's> = Query<'w, 's, (&'static Transform, Option<&'static ChildOf>)>;

/// `entity`'s transform relative to its ancestor `root`, from the local transforms (so it
/// is this tick's, whether or not the global ones are propagated yet); `None` if `root` is
/// not an ancestor.
fn relative(entity: Entity, root: Entity, transforms: &Transforms) -> Option<DMat4> {
    let mut m = DMat4::IDENTITY;
    let mut e = entity;
    while e != root {
        let (t, parent) = transforms.get(e).ok()?;
        m = dmat4(&t.to_matrix()) * m;
        e = parent?.parent();
    }
    Some(m)
}

/// A live skeleton not yet read.
type NewSkeleton = (With<LiveSkeleton>, Without<SkeletonReader>);

/// Finds the rig of every new live skeleton and maps it onto the stick figure.
#[allow(clippy::too_many_arguments)]
pub(crate) fn find_skeletons(
    mut commands: Commands,
    mut skeletons: Query<(Entity, &mut LiveSkeletonStatus), NewSkeleton>,
    children: Query<&Children>,
    skins: Query<(&SkinnedMesh, Option<&Mesh3d>)>,
    names: Query<&Name>,
    transforms: Transforms,
    bindposes: Option<Res<Assets<SkinnedMeshInverseBindposes>>>,
    meshes: Res<Assets<Mesh>>,
) {
    for (root, mut status) in &mut skeletons {
        if matches!(*status, LiveSkeletonStatus::Failed(_)) {
            continue;
        }
        let Some((mesh_entity, skin, mesh)) = std::iter::once(root)
            .chain(children.iter_descendants(root))
            .find_map(|e| skins.get(e).ok().map(|(s, m)| (e, s, m)))
        else {
            continue;
        };
        let Some(inverse) = bindposes
            .as_ref()
            .and_then(|b| b.get(&skin.inverse_bindposes))
        else {
            continue;
        };
        match read_rig(
            root,
            mesh_entity,
            skin,
            inverse,
            mesh,
            &names,
            &transforms,
            &meshes,
        ) {
            Ok(reader) => {
                *status = LiveSkeletonStatus::Following(reader.1);
                commands.entity(root).insert(reader.0);
            }
            Err(reason) => {
                warn!("live skeleton {root}: {reason}");
                *status = LiveSkeletonStatus::Failed(reason);
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn read_rig(
    root: Entity,
    mesh_entity: Entity,
    skin: &SkinnedMesh,
    inverse: &SkinnedMeshInverseBindposes,
    mesh: Option<&Mesh3d>,
    names: &Query<&Name>,
    transforms: &Transforms,
    meshes: &Assets<Mesh>,
) -> Result<(SkeletonReader, String), String> {
    if inverse.len() != skin.joints.len() {
        return Err(format!(
            "its skin has {} joints and {} inverse bind matrices",
            skin.joints.len(),
            inverse.len()
        ));
    }
    let mesh_to_root =
        relative(mesh_entity, root, transforms).ok_or("its skinned mesh is not below it")?;
    // The rest is the bind pose, in this entity's frame.
    let rest: Vec<DMat4> = inverse
        .iter()
        .map(|m| mesh_to_root * dmat4(m).inverse())
        .collect();
    if rest.iter().any(|m| !m.is_finite()) {
        return Err("its inverse bind matrices are singular or not finite".into());
    }
    let index_of = |e: Entity| skin.joints.iter().position(|&j| j == e);
    let parent_of = |e: Entity| {
        transforms
            .get(e)
            .ok()
            .and_then(|(_, p)| p.map(ChildOf::parent))
    };
    let joints: Vec<SkinJoint> = skin
        .joints
        .iter()
        .zip(&rest)
        .map(|(&e, m)| {
            // The nearest ancestor that is a joint of the skin.
            let parent = std::iter::successors(parent_of(e), |&a| parent_of(a)).find_map(index_of);
            SkinJoint {
                name: names
                    .get(e)
                    .map_or(String::new(), |n| n.as_str().to_string()),
                parent,
                position: m.w_axis.truncate(),
            }
        })
        .collect();
    let skin_data = ImportedSkin {
        joints,
        influences: Vec::new(),
    };
    let names: Vec<&str> = skin_data.joints.iter().map(|j| j.name.as_str()).collect();
    let parents: Vec<Option<usize>> = skin_data.joints.iter().map(|j| j.parent).collect();
    let map = JointMap::detect_tree(&names, &parents)?;
    let stick_of = map.resolve(&skin_data).map_err(|e| e.0)?;
    // The floor: the mesh's lowest point at rest, else the lowest joint.
    let floor = mesh
        .and_then(|m| meshes.get(&m.0))
        .and_then(|m| match m.attribute(Mesh::ATTRIBUTE_POSITION) {
            Some(VertexAttributeValues::Float32x3(v)) => Some(
                v.iter()
                    .map(|p| {
                        mesh_to_root
                            .transform_point3(glam::DVec3::from(p.map(f64::from)))
                            .y
                    })
                    .fold(f64::INFINITY, f64::min),
            ),
            _ => None,
        })
        .filter(|y| y.is_finite())
        .unwrap_or_else(|| {
            rest.iter()
                .map(|m| m.w_axis.y)
                .fold(f64::INFINITY, f64::min)
        });
    let rig = RigRetarget::new(&skin_data, &stick_of, &rest, floor, Normalization::IDENTITY)
        .map_err(|e| e.to_string())?;
    Ok((
        SkeletonReader {
            joints: skin.joints.clone(),
            rig,
            frames: VecDeque::new(),
            clock: 0.0,
        },
        map.name,
    ))
}

/// Reads the pose of every live skeleton whose next frame time has come (at most one pose a
/// tick: a slow tick skips frames rather than repeat one).
pub(crate) fn read_skeletons(
    time: Res<Time>,
    mut readers: Query<(
        Entity,
        &LiveSkeleton,
        &mut SkeletonReader,
        &mut LiveSkeletonStatus,
    )>,
    transforms: Transforms,
) {
    let dt = time.delta_secs_f64();
    for (root, live, mut reader, mut status) in &mut readers {
        // A rig that broke stays broken (and is reported once).
        if matches!(*status, LiveSkeletonStatus::Failed(_)) {
            continue;
        }
        let fps = if live.fps.is_finite() && live.fps > 0.0 {
            live.fps
        } else {
            CANONICAL_FPS
        };
        let due = reader.frames.is_empty() || {
            reader.clock += dt;
            reader.clock * fps >= reader.next_index() as f64 - 1e-9
        };
        if !due {
            continue;
        }
        let poses: Option<Vec<DMat4>> = reader
            .joints
            .iter()
            .map(|&j| relative(j, root, &transforms))
            .collect();
        let Some(poses) = poses.filter(|p| p.iter().all(DMat4::is_finite)) else {
            let reason = "a joint of its rig was removed or left its hierarchy, or holds \
                          a non-finite transform"
                .to_string();
            warn!("live skeleton {root}: {reason}");
            *status = LiveSkeletonStatus::Failed(reason);
            continue;
        };
        let frame = reader.rig.frame(&poses);
        // A slow tick: the frames it spanned are skipped, the clock kept.
        let index = if reader.frames.is_empty() {
            0
        } else {
            (reader.clock * fps + 1e-9)
                .floor()
                .max(reader.next_index() as f64) as u64
        };
        reader.frames.push_back(LiveFrame {
            index,
            frame,
            at: Instant::now(),
        });
        while reader.frames.len() > KEPT {
            reader.frames.pop_front();
        }
    }
}

/// Removes the reader of a skeleton whose [`LiveSkeleton`] was removed.
pub(crate) fn forget_skeletons(
    mut commands: Commands,
    removed: Query<Entity, (With<SkeletonReader>, Without<LiveSkeleton>)>,
) {
    for e in &removed {
        commands.entity(e).try_remove::<SkeletonReader>();
    }
}
