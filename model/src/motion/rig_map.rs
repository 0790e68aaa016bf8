//! The skeleton mapper: which joint of a character's rig plays each of the 22 stick joints
//! ([`JointMap`], by naming family: CesiumMan's, the CMU MotionBuilder names of MakeHuman's
//! `cmu_mb` rig, Mixamo's, MakeHuman's `game_engine` rig, the Quaternius family; for other
//! rigs [`JointMap::detect`] falls back to the generic matcher BVH import shares,
//! [`crate::motion::naming`]), and how a
//! rig modelled in any rest pose turns to the stick figure's T-pose ([`tpose`]). Ground truth
//! from rigged characters and motion from glTF clips both start here.

use glam::{DQuat, DVec3};

use crate::mesh::ImportedSkin;
use crate::motion::naming;
use crate::motion::skeleton::PRIMARY_CHILD;
use crate::motion::{JOINT_COUNT, Joint, PARENTS};

/// Why a rig could not be mapped to the stick figure: the map and the joint it could not
/// place, or a rig whose joints form a cycle.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct RigMapError(pub String);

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

    /// The generic matcher's map for a rig ([`crate::motion::naming::match_tree`], the one
    /// BVH import falls back to): its joints read by their names' sides and body-part words
    /// and placed by the tree. `None` unless it finds every one of [`REQUIRED_JOINTS`] and
    /// each chosen joint's name is unique in the rig (a map names joints). A rig joint that
    /// would drive two stick joints (one spine joint for three) drives the first; the others
    /// are left out, to be placed along their chain. The map is called `generic (...)`, the
    /// convention the names look like in the brackets.
    pub fn generic(names: &[&str], parents: &[Option<usize>]) -> Option<JointMap> {
        let m = naming::match_tree(naming::Tree { names, parents });
        if REQUIRED_JOINTS
            .iter()
            .any(|j| m.drivers[j.index()].is_none())
        {
            return None;
        }
        let mut used = Vec::new();
        let mut pairs = Vec::new();
        for j in Joint::ALL {
            let Some(k) = m.drivers[j.index()] else {
                continue;
            };
            if used.contains(&k) {
                continue;
            }
            if names.iter().position(|n| *n == names[k]) != Some(k) {
                return None;
            }
            used.push(k);
            pairs.push((j, names[k].to_string()));
        }
        Some(JointMap {
            name: format!("generic ({})", m.convention),
            pairs,
        })
    }

    /// [`JointMap::detect_names`], falling back to the generic matcher
    /// ([`JointMap::generic`]) when no known map fits; the known maps' error otherwise.
    pub fn detect_tree(names: &[&str], parents: &[Option<usize>]) -> Result<JointMap, String> {
        JointMap::detect_names(names).or_else(|e| JointMap::generic(names, parents).ok_or(e))
    }

    /// The first known map whose every joint the skin has, else the generic matcher's
    /// ([`JointMap::detect_tree`]).
    pub fn detect(skin: &ImportedSkin) -> Option<JointMap> {
        let parents: Vec<Option<usize>> = skin.joints.iter().map(|j| j.parent).collect();
        JointMap::detect_tree(&joint_names(skin), &parents).ok()
    }

    /// Per stick joint, the index of its rig joint in `skin`. Errors name what is missing.
    pub fn resolve(
        &self,
        skin: &ImportedSkin,
    ) -> Result<[Option<usize>; JOINT_COUNT], RigMapError> {
        let mut of_stick = [None; JOINT_COUNT];
        for (joint, name) in &self.pairs {
            let k = skin
                .joints
                .iter()
                .position(|j| &j.name == name)
                .ok_or_else(|| {
                    RigMapError(format!(
                        "joint map {}: the rig has no joint {name:?} (for {})",
                        self.name,
                        joint.name()
                    ))
                })?;
            if of_stick[joint.index()].replace(k).is_some() {
                return Err(RigMapError(format!(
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
            return Err(RigMapError(format!(
                "joint map {}: {} must be mapped",
                self.name,
                j.name()
            )));
        }
        Ok(of_stick)
    }
}

/// The joints' names, in the skin's order.
pub(crate) fn joint_names(skin: &ImportedSkin) -> Vec<&str> {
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

/// A rig turned to the stick figure's T-pose: per rig joint, its world swing and where it
/// lands.
pub struct TPose {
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
pub fn tpose(
    skin: &ImportedSkin,
    stick_of: &[Option<usize>; JOINT_COUNT],
    bind: &[DVec3],
    stick_rest: &[DVec3; JOINT_COUNT],
) -> Result<TPose, RigMapError> {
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
pub(crate) fn topological(skin: &ImportedSkin) -> Result<Vec<usize>, RigMapError> {
    let n = skin.joints.len();
    let mut depth = vec![usize::MAX; n];
    for k in 0..n {
        let mut chain = vec![k];
        let mut up = skin.joints[k].parent;
        while let Some(p) = up {
            if chain.len() > n {
                return Err(RigMapError("the skin's joints form a cycle".into()));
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
