//! The 22-joint stick figure: joint names, parents, the T-pose rest and forward kinematics.
//!
//! The tree is SMPL's body tree (design notes, section 4). Conventions: metres, Y up, the
//! figure faces +Z, its left side is +X, feet on `y = 0` in the rest pose. The rest pose is a
//! T-pose: legs straight down, arms straight out along +-X, spine and neck up.
//!
//! All maths is in `f64` (glam's `DVec3`/`DQuat`): BVH import composes many rotations and
//! the extra precision makes export-then-import round trips exact to ~1e-9.

use glam::{DQuat, DVec3};

use super::MotionError;
use super::clip::Frame;

/// Number of joints of the stick figure.
pub const JOINT_COUNT: usize = 22;

/// Height of the canonical body in metres (ground to the top of the head).
pub const CANONICAL_HEIGHT: f64 = 1.75;

/// Height of the foot joints (balls of the feet) above the ground in the canonical rest pose.
pub const CANONICAL_FOOT_HEIGHT: f64 = 0.025;

/// One joint of the stick figure. The discriminant is the joint's index everywhere in the
/// crate (rotation arrays, feature layouts, exported BVH order).
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(usize)]
pub enum Joint {
    Pelvis = 0,
    LeftHip,
    RightHip,
    Spine1,
    LeftKnee,
    RightKnee,
    Spine2,
    LeftAnkle,
    RightAnkle,
    Spine3,
    LeftFoot,
    RightFoot,
    Neck,
    LeftCollar,
    RightCollar,
    Head,
    LeftShoulder,
    RightShoulder,
    LeftElbow,
    RightElbow,
    LeftWrist,
    RightWrist,
}

/// Joint names in index order (SMPL's spelling).
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
];

/// Parent index of every joint (`None` for the pelvis, the root). Parents precede children.
pub const PARENTS: [Option<usize>; JOINT_COUNT] = [
    None,
    Some(0),
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(9),
    Some(9),
    Some(12),
    Some(13),
    Some(14),
    Some(16),
    Some(17),
    Some(18),
    Some(19),
];

/// The child that a joint's bone points at in the rest pose (`None` for the pelvis, whose
/// frame is defined by the hips and spine, and for leaves, whose bone ends at an end point).
pub const PRIMARY_CHILD: [Option<usize>; JOINT_COUNT] = [
    None,
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(10),
    Some(11),
    Some(12),
    None,
    None,
    Some(15),
    Some(16),
    Some(17),
    None,
    Some(18),
    Some(19),
    Some(20),
    Some(21),
    None,
    None,
];

/// Left/right counterpart of every joint (itself for joints on the midline).
pub const MIRROR: [usize; JOINT_COUNT] = [
    0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20,
];

/// Canonical rest offsets (joint relative to parent, metres, height 1.75 m).
const CANONICAL_OFFSETS: [[f64; 3]; JOINT_COUNT] = [
    [0.0, 0.0, 0.0],     // pelvis: placed by `rest_root`
    [0.09, -0.08, 0.0],  // left_hip
    [-0.09, -0.08, 0.0], // right_hip
    [0.0, 0.10, -0.01],  // spine1
    [0.0, -0.40, 0.0],   // left_knee
    [0.0, -0.40, 0.0],   // right_knee
    [0.0, 0.13, 0.01],   // spine2
    [0.0, -0.40, 0.0],   // left_ankle
    [0.0, -0.40, 0.0],   // right_ankle
    [0.0, 0.06, 0.0],    // spine3
    [0.0, -0.06, 0.12],  // left_foot (ball of the foot)
    [0.0, -0.06, 0.12],  // right_foot
    [0.0, 0.20, -0.02],  // neck
    [0.07, 0.12, -0.02], // left_collar
    [-0.07, 0.12, -0.02],
    [0.0, 0.10, 0.03],  // head
    [0.12, 0.03, 0.0],  // left_shoulder
    [-0.12, 0.03, 0.0], // right_shoulder
    [0.26, 0.0, 0.0],   // left_elbow
    [-0.26, 0.0, 0.0],  // right_elbow
    [0.25, 0.0, 0.0],   // left_wrist
    [-0.25, 0.0, 0.0],  // right_wrist
];

/// Canonical end points of the leaves (toe tips, top of the head, finger tips), relative to
/// the leaf joint. Zero for non-leaves.
const CANONICAL_ENDS: [[f64; 3]; JOINT_COUNT] = {
    let mut e = [[0.0; 3]; JOINT_COUNT];
    e[Joint::LeftFoot as usize] = [0.0, 0.0, 0.07];
    e[Joint::RightFoot as usize] = [0.0, 0.0, 0.07];
    e[Joint::Head as usize] = [0.0, 0.195, 0.0];
    e[Joint::LeftWrist as usize] = [0.18, 0.0, 0.0];
    e[Joint::RightWrist as usize] = [-0.18, 0.0, 0.0];
    e
};

/// Canonical pelvis height: foot height + ankle, shin and thigh drop + hip drop.
const CANONICAL_PELVIS_HEIGHT: f64 = CANONICAL_FOOT_HEIGHT + 0.06 + 0.40 + 0.40 + 0.08;

impl Joint {
    /// All joints in index order.
    pub const ALL: [Joint; JOINT_COUNT] = [
        Joint::Pelvis,
        Joint::LeftHip,
        Joint::RightHip,
        Joint::Spine1,
        Joint::LeftKnee,
        Joint::RightKnee,
        Joint::Spine2,
        Joint::LeftAnkle,
        Joint::RightAnkle,
        Joint::Spine3,
        Joint::LeftFoot,
        Joint::RightFoot,
        Joint::Neck,
        Joint::LeftCollar,
        Joint::RightCollar,
        Joint::Head,
        Joint::LeftShoulder,
        Joint::RightShoulder,
        Joint::LeftElbow,
        Joint::RightElbow,
        Joint::LeftWrist,
        Joint::RightWrist,
    ];

    /// Index of the joint in every per-joint array.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The joint with index `i`, if any.
    pub fn from_index(i: usize) -> Option<Joint> {
        Joint::ALL.get(i).copied()
    }

    /// The joint called `name` (SMPL spelling, e.g. `left_knee`), if any.
    pub fn from_name(name: &str) -> Option<Joint> {
        JOINT_NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| Joint::ALL[i])
    }

    /// SMPL name of the joint.
    pub fn name(self) -> &'static str {
        JOINT_NAMES[self.index()]
    }

    /// Parent joint (`None` for the pelvis).
    pub fn parent(self) -> Option<Joint> {
        PARENTS[self.index()].map(|p| Joint::ALL[p])
    }

    /// Left/right counterpart (the joint itself on the midline).
    pub fn mirror(self) -> Joint {
        Joint::ALL[MIRROR[self.index()]]
    }

    /// Whether the joint has no children.
    pub fn is_leaf(self) -> bool {
        !PARENTS.contains(&Some(self.index()))
    }
}

/// World-space result of forward kinematics for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Joint positions, metres.
    pub positions: [DVec3; JOINT_COUNT],
    /// Joint orientations relative to the world (identity everywhere in the rest pose).
    pub rotations: [DQuat; JOINT_COUNT],
}

impl Pose {
    /// World position of a leaf's end point (toe tip, top of head, finger tip); for other
    /// joints, the joint position.
    pub fn end_point(&self, skeleton: &Skeleton, joint: Joint) -> DVec3 {
        let j = joint.index();
        self.positions[j] + self.rotations[j] * skeleton.ends[j]
    }
}

/// The stick figure at one body height: rest offsets of every joint and the pelvis rest
/// position. Scaling is uniform: every offset is the canonical one times
/// `height / CANONICAL_HEIGHT`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Skeleton {
    height: f64,
    offsets: [DVec3; JOINT_COUNT],
    ends: [DVec3; JOINT_COUNT],
}

impl Default for Skeleton {
    fn default() -> Self {
        Skeleton::canonical()
    }
}

impl Skeleton {
    /// The canonical body, 1.75 m tall.
    pub fn canonical() -> Skeleton {
        let v = |a: [f64; 3]| DVec3::new(a[0], a[1], a[2]);
        Skeleton {
            height: CANONICAL_HEIGHT,
            offsets: CANONICAL_OFFSETS.map(v),
            ends: CANONICAL_ENDS.map(v),
        }
    }

    /// The canonical body scaled to `height` metres. Errors unless the height is finite and
    /// within 0.1 m to 10 m (anything else is a units mistake upstream).
    pub fn with_height(height: f64) -> Result<Skeleton, MotionError> {
        if !height.is_finite() || !(0.1..=10.0).contains(&height) {
            return Err(MotionError::InvalidHeight(height));
        }
        let s = height / CANONICAL_HEIGHT;
        let c = Skeleton::canonical();
        Ok(Skeleton {
            height,
            offsets: c.offsets.map(|o| o * s),
            ends: c.ends.map(|o| o * s),
        })
    }

    /// Height in metres (ground to the top of the head in the rest pose).
    pub fn height(&self) -> f64 {
        self.height
    }

    /// Rest offset of `joint` from its parent, in the parent's frame (zero for the pelvis).
    pub fn offset(&self, joint: Joint) -> DVec3 {
        self.offsets[joint.index()]
    }

    /// All rest offsets in index order.
    pub fn offsets(&self) -> &[DVec3; JOINT_COUNT] {
        &self.offsets
    }

    /// End point of a leaf relative to the leaf joint (`None` for non-leaves).
    pub fn end_offset(&self, joint: Joint) -> Option<DVec3> {
        joint.is_leaf().then(|| self.ends[joint.index()])
    }

    /// Pelvis position in the rest pose: centred in x/z, at the height that puts the balls of
    /// the feet `CANONICAL_FOOT_HEIGHT` (scaled) above the ground.
    pub fn rest_root(&self) -> DVec3 {
        DVec3::new(0.0, CANONICAL_PELVIS_HEIGHT * self.scale(), 0.0)
    }

    /// Height of the foot joints above the ground in the rest pose.
    pub fn rest_foot_height(&self) -> f64 {
        CANONICAL_FOOT_HEIGHT * self.scale()
    }

    /// Hip-to-ankle length of one leg (thigh plus shin).
    pub fn leg_length(&self) -> f64 {
        self.offset(Joint::LeftKnee).length() + self.offset(Joint::LeftAnkle).length()
    }

    /// Unit direction of a joint's bone in the T-pose, in world axes: towards its primary
    /// child, or towards its end point for leaves. `None` for the pelvis.
    pub fn rest_bone_direction(&self, joint: Joint) -> Option<DVec3> {
        let j = joint.index();
        match PRIMARY_CHILD[j] {
            Some(c) => Some(self.offsets[c].normalize()),
            None if joint.is_leaf() => Some(self.ends[j].normalize()),
            None => None,
        }
    }

    /// Joint positions of the rest pose (the T-pose standing on `y = 0`).
    pub fn rest_positions(&self) -> [DVec3; JOINT_COUNT] {
        self.forward_kinematics(&Frame::rest(self)).positions
    }

    /// Forward kinematics: world positions and orientations of all joints for `frame`
    /// (`frame.rotations[0]` is the root orientation, the others are local to the parent).
    pub fn forward_kinematics(&self, frame: &Frame) -> Pose {
        let mut positions = [DVec3::ZERO; JOINT_COUNT];
        let mut rotations = [DQuat::IDENTITY; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            match PARENTS[j] {
                None => {
                    positions[j] = frame.root;
                    rotations[j] = frame.rotations[j];
                }
                Some(p) => {
                    positions[j] = positions[p] + rotations[p] * self.offsets[j];
                    // Renormalise: long chains of products drift off the unit sphere.
                    rotations[j] = (rotations[p] * frame.rotations[j]).normalize();
                }
            }
        }
        Pose {
            positions,
            rotations,
        }
    }

    fn scale(&self) -> f64 {
        self.height / CANONICAL_HEIGHT
    }
}
