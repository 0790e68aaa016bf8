//! Ground truth for an artist-rigged character: its own mesh and its own skinning weights,
//! driven by the stick figure.
//!
//! The generated bodies share one generator; a character made and rigged by an artist
//! (CesiumMan) tests whether what the networks learnt carries over to real meshes. Its rig is
//! not the stick figure's, so it is retargeted in two steps:
//!
//! 1. **To the T-pose.** Each of the character's joints that corresponds to a stick joint
//!    ([`JointMap`]) is swung (the shortest rotation) so that its bone points the way the
//!    stick bone points in the T-pose; unmapped joints follow their parent. Linear blend
//!    skinning with the character's own weights gives the T-posed mesh, the rest pose the
//!    method expects.
//! 2. **Along the motion.** A [`Rig`] of the 22 stick joints is built at the character's
//!    proportions (mapped joints at the T-posed joint positions, the others placed along
//!    their chain), and the character's weights are carried over to it: a joint's weight
//!    goes to the stick bone it maps to, or to that of its nearest mapped ancestor. From
//!    there the generated bodies' path ([`Sequence::drive`](super::Sequence::drive)) poses
//!    it frame by frame.
//!
//! Soft tissue is left out: the character's skin is the artist's, and adding the
//! generator's springs would make it partly generated again.

use glam::DVec3;
use std::path::Path;

use super::SynthError;
use super::body::{Beta, Driver, Rig, RigBone};
use super::sequence::Driven;
use super::skin::SkinWeights;
use crate::mesh::{ImportedSkin, PrepareOptions, Surface, TriMesh};
use crate::motion::rig_map::{JointMap, TPose, joint_names, tpose};
use crate::motion::skeleton::PRIMARY_CHILD;
use crate::motion::{JOINT_COUNT, PARENTS, Skeleton};
use crate::runtime::proxy::Subset;

/// An artist-rigged character ready to be driven: the T-posed mesh in the canonical frame,
/// a rig of the 22 stick joints at its proportions, and its own weights carried over.
#[derive(Debug, Clone)]
pub struct RiggedCharacter {
    /// Name (the file stem, e.g. `CesiumMan`).
    pub name: String,
    /// The welded surface in the T-pose: the rest mesh of its sequences.
    pub mesh: TriMesh,
    /// The same surface in the file's bind pose (canonical frame), for comparison.
    pub bind: Vec<DVec3>,
    /// Bones `0..22` are the stick joints, each driven by its joint.
    pub rig: Rig,
    /// The character's weights, per surface vertex, over the rig's bones.
    pub weights: SkinWeights,
    /// Height of the T-posed mesh, metres.
    pub height: f64,
}

impl RiggedCharacter {
    /// Loads a skinned glTF/GLB and retargets it with `map`, or with the known map its
    /// joints match when `map` is `None`.
    pub fn load(path: impl AsRef<Path>, map: Option<&JointMap>) -> Result<Self, SynthError> {
        let path = path.as_ref();
        let imported = crate::mesh::load(path).map_err(|e| SynthError::Format {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let name = path.file_stem().map_or_else(
            || "character".to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        let in_file = |detail: String| SynthError::Format {
            path: path.to_path_buf(),
            detail,
        };
        let skin = imported
            .skin
            .as_ref()
            .ok_or_else(|| in_file("the file has no skin to drive".into()))?;
        let detected;
        let map = match map {
            Some(m) => m,
            None => {
                detected = JointMap::detect_names(&joint_names(skin)).map_err(in_file)?;
                &detected
            }
        };
        Self::from_skin(name, &imported.mesh, skin, map)
    }

    /// Retargets an imported mesh and its skin (see the module notes), brought to the
    /// canonical frame at the canonical height.
    pub fn from_skin(
        name: String,
        mesh: &TriMesh,
        skin: &ImportedSkin,
        map: &JointMap,
    ) -> Result<Self, SynthError> {
        Self::from_skin_prepared(name, mesh, skin, map, &PrepareOptions::default())
    }

    /// [`RiggedCharacter::from_skin`] with the surface prepared by `prepare` (`height: None`
    /// keeps a mesh that is already in metres and canonical axes at its own size).
    pub fn from_skin_prepared(
        name: String,
        mesh: &TriMesh,
        skin: &ImportedSkin,
        map: &JointMap,
        prepare: &PrepareOptions,
    ) -> Result<Self, SynthError> {
        if skin.influences.len() != mesh.positions.len() {
            return Err(SynthError::InvalidOption(format!(
                "the skin has weights for {} vertices, the mesh has {}",
                skin.influences.len(),
                mesh.positions.len()
            )));
        }
        let stick_of = map.resolve(skin)?;
        let surface =
            Surface::prepare(mesh, prepare).map_err(|e| SynthError::Meshing(e.to_string()))?;
        let norm = &surface.normalization;
        let joints_n = skin.joints.len();
        let bind_joints: Vec<DVec3> = skin
            .joints
            .iter()
            .map(|j| norm.apply_point(j.position))
            .collect();

        // Per surface vertex, the weights of the imported vertex welded to it nearest to it
        // (the first of them on a tie): copies along a seam may sit a little apart.
        let mut nearest: Vec<Option<(f64, &Vec<(u16, f64)>)>> = vec![None; surface.positions.len()];
        for (i, link) in surface.links.iter().enumerate() {
            let d = link.offset.length_squared();
            let slot = &mut nearest[link.vertex as usize];
            if !skin.influences[i].is_empty() && slot.is_none_or(|(best, _)| d < best) {
                *slot = Some((d, &skin.influences[i]));
            }
        }
        let mut influences: Vec<Option<&Vec<(u16, f64)>>> =
            nearest.into_iter().map(|n| n.map(|(_, inf)| inf)).collect();
        // Vertices the file leaves unweighted take the weights of the nearest weighted
        // vertex along the surface (breadth first over edges), as exporters mean them to.
        let mut queue: std::collections::VecDeque<usize> = (0..influences.len())
            .filter(|&v| influences[v].is_some())
            .collect();
        let mut neighbours = vec![Vec::new(); influences.len()];
        for f in &surface.faces {
            for k in 0..3 {
                neighbours[f[k] as usize].push(f[(k + 1) % 3] as usize);
                neighbours[f[(k + 1) % 3] as usize].push(f[k] as usize);
            }
        }
        while let Some(v) = queue.pop_front() {
            for &u in &neighbours[v] {
                if influences[u].is_none() {
                    influences[u] = influences[v];
                    queue.push_back(u);
                }
            }
        }
        // A piece left wholly unweighted (an accessory the artist never weighted) follows
        // the weighted vertex nearest to it in space.
        if influences.iter().any(Option::is_none) {
            use rstar::primitives::GeomWithData;
            let weighted: rstar::RTree<GeomWithData<[f64; 3], usize>> = rstar::RTree::bulk_load(
                (0..influences.len())
                    .filter(|&v| influences[v].is_some())
                    .map(|v| GeomWithData::new(surface.positions[v].to_array(), v))
                    .collect(),
            );
            for v in 0..influences.len() {
                if influences[v].is_none() {
                    let p = surface.positions[v].to_array();
                    influences[v] = weighted
                        .nearest_neighbor(&p)
                        .and_then(|hit| influences[hit.data]);
                }
            }
        }
        let influences: Vec<&Vec<(u16, f64)>> = influences
            .into_iter()
            .enumerate()
            .map(|(v, inf)| match inf {
                Some(inf) if !inf.is_empty() => Ok(inf),
                _ => Err(SynthError::InvalidOption(format!(
                    "{name}: surface vertex {v} has no skinning weights"
                ))),
            })
            .collect::<Result<_, _>>()?;
        if let Some(bad) = influences
            .iter()
            .flat_map(|inf| inf.iter())
            .find(|(j, _)| *j as usize >= joints_n)
        {
            return Err(SynthError::InvalidOption(format!(
                "{name}: a weight refers to joint {} of a {joints_n}-joint skin",
                bad.0
            )));
        }

        // The stick figure at the character's height: the directions of the T-pose.
        let (lo, hi) = crate::mesh::bounds(&surface.positions)
            .ok_or_else(|| SynthError::Meshing("empty surface".into()))?;
        let stick = Skeleton::with_height(hi.y - lo.y)?;
        let stick_rest = stick.rest_positions();
        let rig_of: Vec<Option<usize>> = (0..joints_n)
            .map(|k| stick_of.iter().position(|s| *s == Some(k)))
            .collect();

        // 1. World swings to the T-pose and where they take the joints.
        let TPose {
            swing,
            joints: tpose_joints,
        } = tpose(skin, &stick_of, &bind_joints, &stick_rest)?;
        let tposed: Vec<DVec3> = surface
            .positions
            .iter()
            .zip(&influences)
            .map(|(&x, inf)| {
                inf.iter().fold(DVec3::ZERO, |acc, &(k, w)| {
                    let k = k as usize;
                    acc + (tpose_joints[k] + swing[k] * (x - bind_joints[k])) * w
                })
            })
            .collect();
        // Feet back on the ground (the swing moves them a little).
        let floor = tposed.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
        let lift = DVec3::new(0.0, -floor, 0.0);
        let tposed: Vec<DVec3> = tposed.iter().map(|&p| p + lift).collect();
        let tpose_joints: Vec<DVec3> = tpose_joints.iter().map(|&p| p + lift).collect();

        // 2. The stick rig at these proportions.
        let heads = stick_heads(&stick_of, &tpose_joints, &stick_rest);
        let bones: Vec<RigBone> = (0..JOINT_COUNT)
            .map(|j| {
                let tail = match PRIMARY_CHILD[j] {
                    Some(c) => heads[c],
                    None => heads[j] + (stick_rest[j] - stick_rest[PARENTS[j].unwrap_or(0)]) * 0.3,
                };
                RigBone {
                    parent: PARENTS[j],
                    head: heads[j],
                    tail,
                    driver: Driver::Joint(j),
                }
            })
            .collect();
        // A rig joint's weight goes to its stick bone, or its nearest mapped ancestor's.
        let bone_of: Vec<u16> = (0..joints_n)
            .map(|k| {
                let mut up = Some(k);
                while let Some(a) = up {
                    if let Some(j) = rig_of[a] {
                        return j as u16;
                    }
                    up = skin.joints[a].parent;
                }
                0
            })
            .collect();
        let weights = SkinWeights {
            bones: JOINT_COUNT,
            influences: influences
                .iter()
                .map(|inf| {
                    let mut out: Vec<(u16, f64)> = Vec::new();
                    for &(k, w) in inf.iter() {
                        let b = bone_of[k as usize];
                        match out.iter_mut().find(|(ob, _)| *ob == b) {
                            Some(e) => e.1 += w,
                            None => out.push((b, w)),
                        }
                    }
                    out.sort_by_key(|(b, _)| *b);
                    out
                })
                .collect(),
        };
        let (lo, hi) = crate::mesh::bounds(&tposed)
            .ok_or_else(|| SynthError::Meshing("empty surface".into()))?;
        Ok(RiggedCharacter {
            name,
            mesh: TriMesh {
                positions: tposed,
                triangles: surface.faces.clone(),
            },
            bind: surface.positions.clone(),
            rig: Rig { bones },
            weights,
            height: hi.y - lo.y,
        })
    }

    /// The character decimated to at most about `faces` triangles over a subset of its
    /// vertices ([`Subset`]), each keeping its weights and bind position: the training
    /// resolution. Small pieces may vanish.
    pub fn decimated(&self, faces: usize) -> Result<RiggedCharacter, SynthError> {
        let subset =
            Subset::decimate(&self.mesh, faces).map_err(|e| SynthError::Meshing(e.to_string()))?;
        let positions = subset.restrict(&self.mesh.positions);
        let (lo, hi) = crate::mesh::bounds(&positions)
            .ok_or_else(|| SynthError::Meshing("empty surface".into()))?;
        Ok(RiggedCharacter {
            name: self.name.clone(),
            mesh: TriMesh {
                positions,
                triangles: subset.triangles.clone(),
            },
            bind: subset.restrict(&self.bind),
            rig: self.rig.clone(),
            weights: SkinWeights {
                bones: self.weights.bones,
                influences: subset.restrict(&self.weights.influences),
            },
            height: hi.y - lo.y,
        })
    }

    /// What [`Sequence::drive`](super::Sequence::drive) moves. A rigged character has no
    /// shape parameters: its `beta` is the average body's ([`Beta::default`]) at its own
    /// height.
    pub fn driven(&self) -> Driven<'_> {
        let beta = Beta {
            height: self.height,
            ..Beta::default()
        };
        Driven {
            mesh: &self.mesh,
            rig: &self.rig,
            weights: &self.weights,
            softness: None,
            variant: "rigged",
            height: self.height,
            beta,
        }
    }
}

/// Rest heads of the 22 stick joints: mapped joints at their rig joint; the others along
/// their chain between a mapped ancestor and a mapped descendant, spaced like the stick
/// figure's bones (or, below the last mapped joint, the stick figure's own offsets).
fn stick_heads(
    stick_of: &[Option<usize>; JOINT_COUNT],
    joints: &[DVec3],
    stick_rest: &[DVec3; JOINT_COUNT],
) -> [DVec3; JOINT_COUNT] {
    let mut heads = [DVec3::ZERO; JOINT_COUNT];
    // Parents come before children in the stick figure's index order.
    for j in 0..JOINT_COUNT {
        if let Some(k) = stick_of[j] {
            heads[j] = joints[k];
            continue;
        }
        let p = PARENTS[j].unwrap_or(0);
        let mut below = Some(j);
        let mut target = None;
        while let Some(d) = below {
            if let Some(k) = stick_of[d] {
                target = Some((d, joints[k]));
                break;
            }
            below = PRIMARY_CHILD[d];
        }
        heads[j] = match target {
            Some((d, at)) => {
                // The chain p -> j -> ... -> d: j sits at the stick figure's share of it.
                let first = (stick_rest[j] - stick_rest[p]).length();
                let mut total = 0.0;
                let mut c = d;
                while c != p {
                    let q = PARENTS[c].unwrap_or(0);
                    total += (stick_rest[c] - stick_rest[q]).length();
                    c = q;
                }
                let f = if total > 0.0 { first / total } else { 0.5 };
                heads[p].lerp(at, f)
            }
            None => heads[p] + (stick_rest[j] - stick_rest[p]),
        };
    }
    heads
}
