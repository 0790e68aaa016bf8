//! A glTF animation clip as a stick-figure [`Motion`].
//!
//! The file's first skin plays the source skeleton: a map from the 22 stick joints to skin
//! joints (see [`JointMap`](super::JointMap), which finds one by the joints' names) says which
//! rig joint drives each stick joint. The conversion works on world rotations, as the BVH
//! import does ([`super::retarget`]): with `Q_k(t)` rig joint `k`'s world rotation at time
//! `t`, `Q_k` its rotation in the rig's own rest (the nodes' transforms, the pose the mesh
//! is imported in) and `C` the rotation into the motion's world, the stick joint it drives
//! turns in the world by
//!
//! `R_j(t) = C Q_k(t) Q_k^-1 C^-1 S_k^-1`,
//!
//! where `S_k` is the rig joint's swing to the stick T-pose: the shortest rotation that
//! turns its rest bone (to the next mapped joint down its chain) onto the stick figure's
//! T-pose bone, with the pelvis and the ankles kept as they are (their parents' swing), the
//! very swing with which [`RiggedCharacter`](crate::synth::RiggedCharacter) T-poses an
//! artist's character. So the rig in its T-pose gives zero rotations, the rig in its own rest
//! (an A-pose, say) gives the rotations that take the T-pose there, and each stick bone
//! points where its rig bone points, frame by frame: `R_j(t) d_j = C Q_k(t) Q_k^-1 b_k`
//! for the stick's T-pose bone direction `d_j` and the rig's rest bone `b_k`. Stick joints
//! without a rig joint keep their parent's world rotation (zero local rotation). Local
//! rotations follow as `R_parent^-1 R_j`; the root is the pelvis joint's world position.
//!
//! The stick figure has canonical proportions ([`Skeleton::with_height`]) at the height
//! whose rest pelvis stands as high above the floor as the rig's (the lowest vertex of the
//! mesh at rest): its legs about the rig's, so the feet neither float nor sink. glTF is in
//! metres, Y up, facing +Z; with placement on (the default, [`ClipOptions::place`]) the clip
//! is then turned to face +Z at its first frame, moved over the origin and put on the
//! ground as BVH imports are.

use std::path::{Path, PathBuf};

use glam::{DMat4, DQuat, DVec3};

use super::MotionError;
use super::clip::{CANONICAL_FPS, Frame, Motion, heading};
use super::skeleton::{JOINT_COUNT, PARENTS, Skeleton};
use crate::mesh::{AnimationInfo, GltfAnimations, MeshError, Normalization, SampleRate};

/// Why a glTF clip could not become a motion. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum GltfClipError {
    /// The file could not be read or parsed.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        source: MeshError,
    },
    /// The file has no skin (no skinned mesh), so nothing plays a skeleton.
    #[error("{}: the file has no skin: no skeleton to take a motion from", path.display())]
    NoSkin {
        /// The file.
        path: PathBuf,
    },
    /// The file has no animation.
    #[error("{}: the file has no animation", path.display())]
    NoAnimation {
        /// The file.
        path: PathBuf,
    },
    /// No animation of that name.
    #[error("{}: no animation {name:?}; the file's animations: {}", path.display(), available.join(", "))]
    UnknownAnimation {
        /// The file.
        path: PathBuf,
        /// The name asked for.
        name: String,
        /// The file's animations.
        available: Vec<String>,
    },
    /// The animation moves none of the joints that drive the stick figure.
    #[error(
        "{}: animation {animation:?} moves none of the mapped joints (it drives: {})",
        path.display(),
        if .moved.is_empty() { "nothing".to_string() } else { .moved.join(", ") }
    )]
    Still {
        /// The file.
        path: PathBuf,
        /// The animation.
        animation: String,
        /// The nodes it does drive.
        moved: Vec<String>,
    },
    /// No joint map fits the skin.
    #[error(
        "{}: no known joint map fits this rig (closest: {map}, which lacks {}); the rig's joints: {}",
        path.display(),
        missing.join(", "),
        joints.join(", ")
    )]
    UnmappableSkeleton {
        /// The file.
        path: PathBuf,
        /// The known map that came closest.
        map: String,
        /// Stick joints that map leaves without a rig joint (names of the stick figure, and
        /// in brackets the rig joint name it looked for).
        missing: Vec<String>,
        /// The skin's joint names.
        joints: Vec<String>,
    },
    /// A joint map given for the rig does not fit it.
    #[error("{}: {detail}", path.display())]
    BadMap {
        /// The file.
        path: PathBuf,
        /// What does not fit.
        detail: String,
    },
    /// The motion could not be built (an implausible height, a bad rate).
    #[error("{}: {source}", path.display())]
    Motion {
        /// The file.
        path: PathBuf,
        /// The motion error.
        source: MotionError,
    },
}

/// How to turn a clip into a motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipOptions {
    /// Where to sample the clip. Default [`CANONICAL_FPS`]. At [`SampleRate::Keys`] the
    /// motion's rate is the keys' mean rate (exact for the evenly spaced keys exporters
    /// write).
    pub rate: SampleRate,
    /// The map from the file's frame into the motion's world (a uniform scale, a rotation
    /// and a translation). Default the identity: glTF's own metres, Y up, facing +Z. A
    /// character's [`Surface::normalization`](crate::mesh::Surface) gives its canonical
    /// frame.
    pub frame: Normalization,
    /// Turn the clip to face +Z at its first frame, move its first pelvis over the origin
    /// and put the feet on the ground, as the BVH import does. Default on.
    pub place: bool,
}

impl Default for ClipOptions {
    fn default() -> Self {
        ClipOptions {
            rate: SampleRate::Fps(CANONICAL_FPS),
            frame: Normalization::IDENTITY,
            place: true,
        }
    }
}

/// A clip on the stick figure, with what was measured on the way.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipMotion {
    /// The motion.
    pub motion: Motion,
    /// The animation it came from.
    pub animation: AnimationInfo,
    /// The file times of the motion's frames, seconds.
    pub times: Vec<f64>,
    /// Per stick joint, the skin joint that drives it.
    pub stick_of: [Option<usize>; JOINT_COUNT],
    /// The mapped rig joints in the rig's T-pose (the stick T-pose directions, the rig's
    /// lengths), in the motion's world before placement; `None` for unmapped stick joints.
    pub tpose_joints: [Option<DVec3>; JOINT_COUNT],
    /// Per frame, the mapped rig joints' positions in the motion's world (placement
    /// applied); `None` for unmapped stick joints.
    pub rig_joints: Vec<[Option<DVec3>; JOINT_COUNT]>,
    /// The rig's local rotations at its own rest (its pose without animation) on the stick
    /// figure: all identity for a rig modelled in the T-pose.
    pub rest_frame: Frame,
    /// Turn about +Y applied by placement, radians.
    pub turn: f64,
    /// Translation applied by placement (after the turn).
    pub shift: DVec3,
}

/// The clip of `anims` named `name` (see [`GltfAnimations::find`]); errors list the names.
pub fn find_animation(
    anims: &GltfAnimations,
    name: &str,
    path: &Path,
) -> Result<usize, GltfClipError> {
    if anims.animations().is_empty() {
        return Err(GltfClipError::NoAnimation { path: path.into() });
    }
    anims
        .find(name)
        .ok_or_else(|| GltfClipError::UnknownAnimation {
            path: path.into(),
            name: name.to_string(),
            available: anims.animations().iter().map(|a| a.name.clone()).collect(),
        })
}

/// Animation `animation` of `anims` on the stick figure, the stick joints driven by the
/// skin joints `stick_of` names (indices into the first skin's joints; the pelvis must be
/// mapped). `path` names the file in errors. See the module notes for the method.
pub fn clip_motion(
    anims: &GltfAnimations,
    animation: usize,
    stick_of: &[Option<usize>; JOINT_COUNT],
    options: &ClipOptions,
    path: &Path,
) -> Result<ClipMotion, GltfClipError> {
    let skin = anims
        .imported
        .skin
        .as_ref()
        .ok_or_else(|| GltfClipError::NoSkin { path: path.into() })?;
    let info = anims
        .animations()
        .get(animation)
        .ok_or_else(|| GltfClipError::NoAnimation { path: path.into() })?
        .clone();
    let bad_map = |detail: String| GltfClipError::BadMap {
        path: path.into(),
        detail,
    };
    let n = skin.joints.len();
    if let Some(k) = stick_of.iter().flatten().find(|&&k| k >= n) {
        return Err(bad_map(format!(
            "the joint map names skin joint {k} of a {n}-joint skin"
        )));
    }
    if stick_of[0].is_none() {
        return Err(bad_map("the joint map leaves the pelvis out".into()));
    }
    let nodes = anims.skin_nodes();
    if !stick_of
        .iter()
        .flatten()
        .any(|&k| anims.moves(animation, nodes[k]))
    {
        return Err(GltfClipError::Still {
            path: path.into(),
            animation: info.name.clone(),
            moved: info
                .nodes
                .iter()
                .map(|&i| anims.node_name(i).to_string())
                .collect(),
        });
    }
    let motion_err = |source: MotionError| GltfClipError::Motion {
        path: path.into(),
        source,
    };
    let frame = options.frame;
    // Height: the rest pelvis as high above the floor as the rig's.
    let floor = anims
        .imported
        .mesh
        .positions
        .iter()
        .map(|&p| frame.apply_point(p).y)
        .fold(f64::INFINITY, f64::min);
    let rest_globals = anims.joints_of(&anims.rest_globals());
    let rig =
        RigRetarget::new(skin, stick_of, &rest_globals, floor, frame).map_err(|e| match e {
            RigRetargetError::BadMap(detail) => bad_map(detail),
            RigRetargetError::Motion(source) => motion_err(source),
        })?;
    let skeleton = rig.skeleton().clone();
    let tpose_joints = *rig.tpose_joints();

    // Frames.
    let times = anims
        .sample_times(animation, options.rate)
        .map_err(|source| GltfClipError::Read {
            path: path.into(),
            source,
        })?;
    let fps = match options.rate {
        SampleRate::Fps(f) => f,
        SampleRate::Keys if times.len() > 1 => {
            (times.len() - 1) as f64 / (times[times.len() - 1] - times[0])
        }
        SampleRate::Keys => CANONICAL_FPS,
    };
    let to_frame = |joints: &[DMat4]| (rig.frame(joints), rig.rig_joints(joints));
    let (rest_frame, _) = to_frame(&rest_globals);
    let mut frames = Vec::with_capacity(times.len());
    let mut rig_joints = Vec::with_capacity(times.len());
    for &t in &times {
        let (f, rig) = to_frame(&anims.joint_globals(animation, t));
        frames.push(f);
        rig_joints.push(rig);
    }
    let mut motion = Motion::new(fps, skeleton, frames).map_err(motion_err)?;

    // Placement.
    let (mut turn, mut shift) = (0.0, DVec3::ZERO);
    if options.place {
        turn = -heading(motion.frames()[0].rotations[0]);
        motion = motion.rotated_y(turn);
        let r = motion.frames()[0].root;
        shift = DVec3::new(-r.x, 0.0, -r.z);
        motion = motion.translated(shift);
        let lift = super::retarget::ground_offset(&motion);
        shift.y = lift;
        motion = motion.translated(DVec3::new(0.0, lift, 0.0));
        let turn_q = DQuat::from_rotation_y(turn);
        for rig in &mut rig_joints {
            for p in rig.iter_mut().flatten() {
                *p = turn_q * *p + shift;
            }
        }
    }
    Ok(ClipMotion {
        motion,
        animation: info,
        times,
        stick_of: *stick_of,
        tpose_joints,
        rig_joints,
        rest_frame,
        turn,
        shift,
    })
}

/// Why a rig cannot be read onto the stick figure.
#[derive(Debug, thiserror::Error)]
pub enum RigRetargetError {
    /// The joint map does not fit the rig.
    #[error("{0}")]
    BadMap(String),
    /// The stick figure cannot be built (an implausible height).
    #[error(transparent)]
    Motion(#[from] MotionError),
}

/// A rig's poses read onto the stick figure, one pose at a time (the module notes give the
/// method): what a glTF clip's frames and a live skeleton's ticks in the engine both go
/// through.
#[derive(Debug, Clone)]
pub struct RigRetarget {
    stick_of: [Option<usize>; JOINT_COUNT],
    pelvis: usize,
    frame: Normalization,
    /// `C`, the rotation into the motion's world.
    turn: DQuat,
    /// Per rig joint, its world rotation at rest in the motion's world, `C Q_k`.
    rest_rot: Vec<DQuat>,
    /// Per rig joint, its swing to the stick T-pose, `S_k`.
    swing: Vec<DQuat>,
    tpose_joints: [Option<DVec3>; JOINT_COUNT],
    skeleton: Skeleton,
}

impl RigRetarget {
    /// The rig `skin` (names, parents and rest positions of its joints in the file's frame),
    /// its stick joints driven by the skin joints `stick_of` names (the pelvis must be
    /// mapped), `rest_globals` each skin joint's world transform at rest, `floor` the
    /// height of the rig's lowest point at rest in the motion's world, and `frame` the map
    /// from the file's frame into the motion's world.
    pub fn new(
        skin: &crate::mesh::ImportedSkin,
        stick_of: &[Option<usize>; JOINT_COUNT],
        rest_globals: &[DMat4],
        floor: f64,
        frame: Normalization,
    ) -> Result<Self, RigRetargetError> {
        let n = skin.joints.len();
        if let Some(k) = stick_of.iter().flatten().find(|&&k| k >= n) {
            return Err(RigRetargetError::BadMap(format!(
                "the joint map names skin joint {k} of a {n}-joint skin"
            )));
        }
        let Some(pelvis) = stick_of[0] else {
            return Err(RigRetargetError::BadMap(
                "the joint map leaves the pelvis out".into(),
            ));
        };
        if rest_globals.len() != n {
            return Err(RigRetargetError::BadMap(format!(
                "{} rest transforms for a {n}-joint skin",
                rest_globals.len()
            )));
        }
        let turn = DQuat::from_mat3(&frame.rotation).normalize();
        let rest_pos: Vec<DVec3> = skin
            .joints
            .iter()
            .map(|j| frame.apply_point(j.position))
            .collect();
        let mut rig = Self {
            stick_of: *stick_of,
            pelvis,
            frame,
            turn,
            rest_rot: Vec::new(),
            swing: Vec::new(),
            tpose_joints: [None; JOINT_COUNT],
            skeleton: Skeleton::canonical(),
        };
        rig.rest_rot = rest_globals.iter().map(|m| rig.rotation_of(m)).collect();
        // The rig in the T-pose (RiggedCharacter's), its mapped joints hung off the stick
        // figure's chain.
        let tposed = tpose(skin, stick_of, &rest_pos);
        rig.tpose_joints = std::array::from_fn(|j| stick_of[j].map(|k| tposed.joints[k]));
        rig.swing = tposed.swing;
        let canonical = Skeleton::canonical();
        let height = (rest_pos[pelvis].y - floor) / canonical.rest_root().y * canonical.height();
        rig.skeleton = Skeleton::with_height(height)?;
        Ok(rig)
    }

    fn rotation_of(&self, m: &DMat4) -> DQuat {
        let (_, r, _) = m.to_scale_rotation_translation();
        (self.turn * r).normalize()
    }

    /// The stick figure: canonical proportions, its pelvis as high above the floor as the
    /// rig's.
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// The mapped rig joints in the rig's T-pose, in the motion's world; `None` for unmapped
    /// stick joints.
    pub fn tpose_joints(&self) -> &[Option<DVec3>; JOINT_COUNT] {
        &self.tpose_joints
    }

    /// The stick figure's frame for the rig posed with each skin joint's world transform
    /// `joints` (in the file's frame): local rotations as the module notes say, the root at
    /// the pelvis joint.
    pub fn frame(&self, joints: &[DMat4]) -> Frame {
        let mut world = [DQuat::IDENTITY; JOINT_COUNT];
        let mut rotations = [DQuat::IDENTITY; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            world[j] = match self.stick_of[j] {
                Some(k) => {
                    let q = self.rotation_of(&joints[k]);
                    (q * self.rest_rot[k].inverse() * self.swing[k].inverse()).normalize()
                }
                None => PARENTS[j].map_or(DQuat::IDENTITY, |p| world[p]),
            };
            rotations[j] = match PARENTS[j] {
                None => world[j],
                Some(p) => (world[p].inverse() * world[j]).normalize(),
            };
        }
        Frame {
            root: self
                .frame
                .apply_point(joints[self.pelvis].w_axis.truncate()),
            rotations,
        }
    }

    /// The mapped rig joints' positions in the motion's world for the pose `joints`; `None`
    /// for unmapped stick joints.
    pub fn rig_joints(&self, joints: &[DMat4]) -> [Option<DVec3>; JOINT_COUNT] {
        std::array::from_fn(|j| {
            self.stick_of[j].map(|k| self.frame.apply_point(joints[k].w_axis.truncate()))
        })
    }
}

/// The rig turned to the stick figure's T-pose exactly as [`RiggedCharacter`] turns it (in
/// the frame of `rest`).
///
/// [`RiggedCharacter`]: crate::synth::RiggedCharacter
fn tpose(
    skin: &crate::mesh::ImportedSkin,
    stick_of: &[Option<usize>; JOINT_COUNT],
    rest: &[DVec3],
) -> super::rig_map::TPose {
    let stick_rest = Skeleton::canonical().rest_positions();
    super::rig_map::tpose(skin, stick_of, rest, &stick_rest).unwrap_or_else(|_| {
        // Only a cycle in the joints, which a glTF node tree cannot hold.
        super::rig_map::TPose {
            swing: vec![DQuat::IDENTITY; skin.joints.len()],
            joints: rest.to_vec(),
        }
    })
}
