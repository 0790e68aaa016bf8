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

use glam::{DQuat, DVec3};
use std::path::Path;

use super::SynthError;
use super::body::{Beta, Driver, Rig, RigBone};
use super::sequence::Driven;
use super::skin::SkinWeights;
use crate::mesh::{ImportedSkin, PrepareOptions, Surface, TriMesh};
use crate::motion::skeleton::PRIMARY_CHILD;
use crate::motion::{JOINT_COUNT, Joint, PARENTS, Skeleton};
use crate::proxy::Subset;

/// Which joint of a character's rig plays each stick joint. Stick joints left out (the
/// collars, say, for a rig without clavicles) are placed along their chain.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JointMap {
    /// The rig's name, for messages (`CesiumMan`).
    pub name: String,
    /// `(stick joint, rig joint name)` pairs.
    pub pairs: Vec<(Joint, String)>,
}

/// Stick joints every map must name: without them the limbs cannot be posed.
pub const REQUIRED_JOINTS: [Joint; 15] = [
    Joint::Pelvis,
    Joint::LeftHip,
    Joint::RightHip,
    Joint::LeftKnee,
    Joint::RightKnee,
    Joint::LeftAnkle,
    Joint::RightAnkle,
    Joint::Neck,
    Joint::Head,
    Joint::LeftShoulder,
    Joint::RightShoulder,
    Joint::LeftElbow,
    Joint::RightElbow,
    Joint::LeftWrist,
    Joint::RightWrist,
];

impl JointMap {
    /// The rig of Khronos' CesiumMan sample (the COLLADA2GLTF export: 19 joints, no
    /// clavicles; `L` is the character's left).
    pub fn cesium_man() -> JointMap {
        let pairs = [
            (Joint::Pelvis, "Skeleton_torso_joint_1"),
            (Joint::Spine1, "Skeleton_torso_joint_2"),
            (Joint::Spine3, "torso_joint_3"),
            (Joint::Neck, "Skeleton_neck_joint_1"),
            (Joint::Head, "Skeleton_neck_joint_2"),
            (Joint::LeftShoulder, "Skeleton_arm_joint_L__4_"),
            (Joint::LeftElbow, "Skeleton_arm_joint_L__3_"),
            (Joint::LeftWrist, "Skeleton_arm_joint_L__2_"),
            (Joint::RightShoulder, "Skeleton_arm_joint_R"),
            (Joint::RightElbow, "Skeleton_arm_joint_R__2_"),
            (Joint::RightWrist, "Skeleton_arm_joint_R__3_"),
            (Joint::LeftHip, "leg_joint_L_1"),
            (Joint::LeftKnee, "leg_joint_L_2"),
            (Joint::LeftAnkle, "leg_joint_L_3"),
            (Joint::LeftFoot, "leg_joint_L_5"),
            (Joint::RightHip, "leg_joint_R_1"),
            (Joint::RightKnee, "leg_joint_R_2"),
            (Joint::RightAnkle, "leg_joint_R_3"),
            (Joint::RightFoot, "leg_joint_R_5"),
        ];
        JointMap {
            name: "CesiumMan".into(),
            pairs: pairs.iter().map(|(j, n)| (*j, n.to_string())).collect(),
        }
    }

    /// The rig of Quaternius' characters (Blender names, `.L` the character's left):
    /// `Hips, Abdomen, Torso, Chest, Neck, Head`, then per side `Shoulder, UpperArm,
    /// LowerArm, Hand, UpperLeg, LowerLeg, Foot`. Some leave out the `Chest` (the third spine
    /// joint is then placed along its chain) or name the hand `Fist`; `has` says which names
    /// the rig holds.
    pub fn quaternius(has: impl Fn(&str) -> bool) -> JointMap {
        let mut pairs: Vec<(Joint, String)> = [
            (Joint::Pelvis, "Hips"),
            (Joint::Spine1, "Abdomen"),
            (Joint::Spine2, "Torso"),
            (Joint::Neck, "Neck"),
            (Joint::Head, "Head"),
        ]
        .iter()
        .map(|(j, n)| (*j, n.to_string()))
        .collect();
        if has("Chest") {
            pairs.push((Joint::Spine3, "Chest".into()));
        }
        let hand = if !has("Hand.L") && has("Fist.L") {
            "Fist"
        } else {
            "Hand"
        };
        for (side, joints) in [
            (
                "L",
                [
                    Joint::LeftCollar,
                    Joint::LeftShoulder,
                    Joint::LeftElbow,
                    Joint::LeftWrist,
                    Joint::LeftHip,
                    Joint::LeftKnee,
                    Joint::LeftAnkle,
                ],
            ),
            (
                "R",
                [
                    Joint::RightCollar,
                    Joint::RightShoulder,
                    Joint::RightElbow,
                    Joint::RightWrist,
                    Joint::RightHip,
                    Joint::RightKnee,
                    Joint::RightAnkle,
                ],
            ),
        ] {
            let names = [
                "Shoulder", "UpperArm", "LowerArm", hand, "UpperLeg", "LowerLeg", "Foot",
            ];
            for (j, n) in joints.into_iter().zip(names) {
                pairs.push((j, format!("{n}.{side}")));
            }
        }
        JointMap {
            name: "Quaternius".into(),
            pairs,
        }
    }

    /// MakeHuman's `cmu_mb` rig and the CMU MotionBuilder BVH conversions (cgspeed's):
    /// `Hips, LowerBack, Spine, Spine1, Neck, Head`, per side `LeftShoulder` (the collar),
    /// `LeftArm, LeftForeArm, LeftHand, LeftUpLeg, LeftLeg, LeftFoot, LeftToeBase`.
    pub fn cmu_mb() -> JointMap {
        JointMap::sided(
            "CMU MotionBuilder",
            &[
                (Joint::Pelvis, "Hips"),
                (Joint::Spine1, "LowerBack"),
                (Joint::Spine2, "Spine"),
                (Joint::Spine3, "Spine1"),
                (Joint::Neck, "Neck"),
                (Joint::Head, "Head"),
            ],
            |side, limb| {
                let s = if side == Side::Left { "Left" } else { "Right" };
                let n = match limb {
                    Limb::Collar => "Shoulder",
                    Limb::Shoulder => "Arm",
                    Limb::Elbow => "ForeArm",
                    Limb::Wrist => "Hand",
                    Limb::Hip => "UpLeg",
                    Limb::Knee => "Leg",
                    Limb::Ankle => "Foot",
                    Limb::Foot => "ToeBase",
                };
                format!("{s}{n}")
            },
        )
    }

    /// Mixamo's rig (`mixamorig:Hips, mixamorig:Spine, Spine1, Spine2, Neck, Head`, per side
    /// `LeftShoulder, LeftArm, LeftForeArm, LeftHand, LeftUpLeg, LeftLeg, LeftFoot,
    /// LeftToeBase`), its names after `prefix` (`mixamorig:`; exporters also write
    /// `mixamorig1:`, `mixamorig_` or nothing).
    pub fn mixamo(prefix: &str) -> JointMap {
        let cmu = JointMap::cmu_mb();
        let spine = [
            (Joint::Spine1, "Spine"),
            (Joint::Spine2, "Spine1"),
            (Joint::Spine3, "Spine2"),
        ];
        JointMap {
            name: "Mixamo".into(),
            pairs: cmu
                .pairs
                .into_iter()
                .map(|(j, n)| {
                    let n = spine
                        .iter()
                        .find(|(s, _)| *s == j)
                        .map_or(n, |(_, m)| m.to_string());
                    (j, format!("{prefix}{n}"))
                })
                .collect(),
        }
    }

    /// MakeHuman's `game_engine` rig, Unreal's mannequin names: `pelvis, spine_01, spine_02,
    /// spine_03, neck_01, head`, per side `clavicle_l, upperarm_l, lowerarm_l, hand_l,
    /// thigh_l, calf_l, foot_l, ball_l`.
    pub fn game_engine() -> JointMap {
        JointMap::sided(
            "game engine (Unreal)",
            &[
                (Joint::Pelvis, "pelvis"),
                (Joint::Spine1, "spine_01"),
                (Joint::Spine2, "spine_02"),
                (Joint::Spine3, "spine_03"),
                (Joint::Neck, "neck_01"),
                (Joint::Head, "head"),
            ],
            |side, limb| {
                let n = match limb {
                    Limb::Collar => "clavicle",
                    Limb::Shoulder => "upperarm",
                    Limb::Elbow => "lowerarm",
                    Limb::Wrist => "hand",
                    Limb::Hip => "thigh",
                    Limb::Knee => "calf",
                    Limb::Ankle => "foot",
                    Limb::Foot => "ball",
                };
                format!("{n}_{}", if side == Side::Left { "l" } else { "r" })
            },
        )
    }

    /// A map from its spine pairs and a name per side and limb joint.
    fn sided(name: &str, spine: &[(Joint, &str)], limb: impl Fn(Side, Limb) -> String) -> JointMap {
        let mut pairs: Vec<(Joint, String)> =
            spine.iter().map(|(j, n)| (*j, n.to_string())).collect();
        for side in [Side::Left, Side::Right] {
            for l in Limb::ALL {
                pairs.push((l.joint(side), limb(side, l)));
            }
        }
        JointMap {
            name: name.into(),
            pairs,
        }
    }

    /// The known maps for a rig with these joint names: CesiumMan's, Quaternius', CMU
    /// MotionBuilder's (MakeHuman `cmu_mb`), the game-engine one (MakeHuman `game_engine`,
    /// Unreal) and Mixamo's under every prefix the names use.
    pub fn known(names: &[&str]) -> Vec<JointMap> {
        let has = |n: &str| names.contains(&n);
        let mut maps = vec![
            JointMap::cesium_man(),
            JointMap::quaternius(has),
            JointMap::cmu_mb(),
            JointMap::game_engine(),
        ];
        let mut prefixes: Vec<&str> = names
            .iter()
            .filter_map(|n| n.strip_suffix("Hips"))
            .filter(|p| p.is_empty() || p.to_ascii_lowercase().starts_with("mixamo"))
            .collect();
        prefixes.sort_unstable();
        prefixes.dedup();
        maps.extend(prefixes.into_iter().map(JointMap::mixamo));
        maps
    }

    /// The first known map whose every joint the rig has; otherwise an error naming, for
    /// the map that comes closest, the stick joints it could not find, and the rig's joints.
    pub fn detect_names(names: &[&str]) -> Result<JointMap, String> {
        let maps = JointMap::known(names);
        let missing = |m: &JointMap| -> Vec<(Joint, String)> {
            m.pairs
                .iter()
                .filter(|(_, n)| !names.contains(&n.as_str()))
                .cloned()
                .collect()
        };
        if let Some(m) = maps.iter().find(|m| missing(m).is_empty()) {
            return Ok(m.clone());
        }
        let closest = maps
            .iter()
            .min_by_key(|m| missing(m).len())
            .expect("there are known maps");
        let lacks: Vec<String> = missing(closest)
            .iter()
            .map(|(j, n)| format!("{} ({n})", j.name()))
            .collect();
        Err(format!(
            "no known joint map fits this rig: the closest, {}, finds no joint for {}; \
             the rig's joints: {}",
            closest.name,
            lacks.join(", "),
            names.join(", ")
        ))
    }

    /// The first known map whose every joint the skin has.
    pub fn detect(skin: &ImportedSkin) -> Option<JointMap> {
        JointMap::detect_names(&joint_names(skin)).ok()
    }

    /// Per stick joint, the index of its rig joint in `skin`. Errors name what is missing.
    pub fn resolve(&self, skin: &ImportedSkin) -> Result<[Option<usize>; JOINT_COUNT], SynthError> {
        let mut of_stick = [None; JOINT_COUNT];
        for (joint, name) in &self.pairs {
            let k = skin
                .joints
                .iter()
                .position(|j| &j.name == name)
                .ok_or_else(|| {
                    SynthError::InvalidOption(format!(
                        "joint map {}: the rig has no joint {name:?} (for {})",
                        self.name,
                        joint.name()
                    ))
                })?;
            if of_stick[joint.index()].replace(k).is_some() {
                return Err(SynthError::InvalidOption(format!(
                    "joint map {}: {} is mapped twice",
                    self.name,
                    joint.name()
                )));
            }
        }
        if let Some(j) = REQUIRED_JOINTS
            .iter()
            .find(|j| of_stick[j.index()].is_none())
        {
            return Err(SynthError::InvalidOption(format!(
                "joint map {}: {} must be mapped",
                self.name,
                j.name()
            )));
        }
        Ok(of_stick)
    }
}

/// The joints' names, in the skin's order.
fn joint_names(skin: &ImportedSkin) -> Vec<&str> {
    skin.joints.iter().map(|j| j.name.as_str()).collect()
}

/// A side of the body, for maps that name both sides alike.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// The eight stick joints of each side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Limb {
    Collar,
    Shoulder,
    Elbow,
    Wrist,
    Hip,
    Knee,
    Ankle,
    Foot,
}

impl Limb {
    const ALL: [Limb; 8] = [
        Limb::Collar,
        Limb::Shoulder,
        Limb::Elbow,
        Limb::Wrist,
        Limb::Hip,
        Limb::Knee,
        Limb::Ankle,
        Limb::Foot,
    ];

    fn joint(self, side: Side) -> Joint {
        let left = side == Side::Left;
        match self {
            Limb::Collar if left => Joint::LeftCollar,
            Limb::Collar => Joint::RightCollar,
            Limb::Shoulder if left => Joint::LeftShoulder,
            Limb::Shoulder => Joint::RightShoulder,
            Limb::Elbow if left => Joint::LeftElbow,
            Limb::Elbow => Joint::RightElbow,
            Limb::Wrist if left => Joint::LeftWrist,
            Limb::Wrist => Joint::RightWrist,
            Limb::Hip if left => Joint::LeftHip,
            Limb::Hip => Joint::RightHip,
            Limb::Knee if left => Joint::LeftKnee,
            Limb::Knee => Joint::RightKnee,
            Limb::Ankle if left => Joint::LeftAnkle,
            Limb::Ankle => Joint::RightAnkle,
            Limb::Foot if left => Joint::LeftFoot,
            Limb::Foot => Joint::RightFoot,
        }
    }
}

/// Stick joints whose rig bone is not swung to the T-pose (the ankles).
const KEEP_ANGLE: [usize; 2] = [Joint::LeftAnkle as usize, Joint::RightAnkle as usize];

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

/// A rig turned to the stick figure's T-pose: per rig joint, its world swing and where it
/// lands.
pub(crate) struct TPose {
    /// World rotation of each rig joint from its bind pose to the T-pose.
    pub swing: Vec<DQuat>,
    /// Each rig joint's position in the T-pose.
    pub joints: Vec<DVec3>,
}

/// Turns a rig to the T-pose of `stick_rest` (any height: only directions count), `bind`
/// its joints' positions. Each mapped joint with a mapped joint further down its chain
/// swings its bone onto the stick figure's by the shortest rotation; the pelvis keeps its
/// orientation (facing is the normalisation's business) and the ankles their angle to the
/// shin (the stick figure's foot joint is the ball of the foot, an artist's toe joint need
/// not be). A mapped joint hangs off the nearest mapped joint above it in the stick figure,
/// turned by that one's swing, not off its parent in the rig: an IK foot parented to the
/// rig's root must still follow the shin. Unmapped joints follow their rig parent.
pub(crate) fn tpose(
    skin: &ImportedSkin,
    stick_of: &[Option<usize>; JOINT_COUNT],
    bind: &[DVec3],
    stick_rest: &[DVec3; JOINT_COUNT],
) -> Result<TPose, SynthError> {
    let n = skin.joints.len();
    let mut swing = vec![DQuat::IDENTITY; n];
    let mut joints = bind.to_vec();
    let mut placed = vec![false; n];
    // Stick parents come before their children in index order.
    for j in 0..JOINT_COUNT {
        let Some(k) = stick_of[j] else { continue };
        let mut up = PARENTS[j];
        while let Some(a) = up {
            if stick_of[a].is_some() {
                break;
            }
            up = PARENTS[a];
        }
        let above = up.and_then(|a| stick_of[a]);
        let inherited = above.map_or(DQuat::IDENTITY, |ka| swing[ka]);
        swing[k] = match mapped_descendant(j, stick_of) {
            _ if j == 0 => DQuat::IDENTITY,
            _ if KEEP_ANGLE.contains(&j) => inherited,
            Some((d, kd)) => {
                let from = bind[kd] - bind[k];
                let to = stick_rest[d] - stick_rest[j];
                if from.length() < 1e-9 || to.length() < 1e-9 {
                    inherited
                } else {
                    DQuat::from_rotation_arc(from.normalize(), to.normalize())
                }
            }
            None => inherited,
        };
        if let Some(ka) = above {
            joints[k] = joints[ka] + swing[ka] * (bind[k] - bind[ka]);
        }
        placed[k] = true;
    }
    for &k in &topological(skin)? {
        if placed[k] {
            continue;
        }
        if let Some(p) = skin.joints[k].parent {
            swing[k] = swing[p];
            joints[k] = joints[p] + swing[p] * (bind[k] - bind[p]);
        }
    }
    Ok(TPose { swing, joints })
}

/// The nearest stick joint below `j` along its primary chain that the map names, with its
/// rig joint.
fn mapped_descendant(j: usize, stick_of: &[Option<usize>; JOINT_COUNT]) -> Option<(usize, usize)> {
    let mut c = PRIMARY_CHILD[j];
    while let Some(d) = c {
        if let Some(k) = stick_of[d] {
            return Some((d, k));
        }
        c = PRIMARY_CHILD[d];
    }
    None
}

/// Joint indices with every parent before its children; an error for a cycle.
fn topological(skin: &ImportedSkin) -> Result<Vec<usize>, SynthError> {
    let n = skin.joints.len();
    let mut depth = vec![usize::MAX; n];
    for k in 0..n {
        let mut chain = vec![k];
        let mut up = skin.joints[k].parent;
        while let Some(p) = up {
            if chain.len() > n {
                return Err(SynthError::InvalidOption(
                    "the skin's joints form a cycle".into(),
                ));
            }
            chain.push(p);
            up = skin.joints[p].parent;
        }
        depth[k] = chain.len();
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&k| depth[k]);
    Ok(order)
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
