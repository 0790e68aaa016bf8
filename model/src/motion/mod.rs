//! The 22-joint stick figure, motions, BVH import and export, and the clip library.
//!
//! - [`skeleton`]: joint names, parents, the T-pose rest (scalable by height) and forward
//!   kinematics;
//! - [`clip`]: [`Motion`], frames of local joint rotations plus the root, with resampling,
//!   trimming, looping and mirroring;
//! - [`features`]: the pose features `M_t` for the networks (Euler angles or the 6-D
//!   encoding, root orientation zeroed) and the root transform, scaled between heights;
//! - [`bvh`]: a robust BVH reader and writer;
//! - [`retarget`]: mapping BVH skeletons of the known families onto the stick figure;
//! - [`gltf_clip`]: a glTF animation clip of a skinned character as a motion;
//! - [`export`]: writing a [`Motion`] as BVH on the 22-joint skeleton (opens in Blender);
//! - [`library`]: a folder of clips sorted into categories by subfolder;
//! - [`rest_pose`]: the pose a mesh was modelled in (an A-pose, say), measured without a
//!   rig, and frames rewritten for it.
//!
//! Everything is `f64` (glam's `DQuat`/`DVec3`): imports chain many rotations, and double
//! precision keeps export-then-import exact. Convert to `f32` at the network boundary.

pub mod bvh;
pub mod clip;
pub mod export;
pub mod features;
pub mod gltf_clip;
pub mod library;
pub mod naming;
pub mod rest_pose;
pub mod retarget;
pub mod rig_map;
pub mod skeleton;

pub use bvh::{Bvh, BvhError, BvhLimits};
pub use clip::{CANONICAL_FPS, Frame, LoopInfo, LoopOptions, Motion, Pop};
pub use features::{RootTransform, RotationEncoding};
pub use gltf_clip::{ClipMotion, ClipOptions, GltfClipError};
pub use library::{Clip, Library, LibraryOptions};
pub use rest_pose::{RestEstimate, RestPose, Turn};
pub use retarget::{Family, ImportError, ImportOptions, ImportReport, Imported};
pub use rig_map::{JointMap, REQUIRED_JOINTS, RigMapError};
pub use skeleton::{JOINT_COUNT, JOINT_NAMES, Joint, PARENTS, Pose, Skeleton};

/// Errors of motion editing operations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// A frame rate that is not positive and finite (or absurdly high).
    #[error("invalid frame rate {0} fps")]
    InvalidFps(f64),
    /// A body height outside 0.1 m to 10 m.
    #[error("invalid body height {0} m (expected 0.1 to 10)")]
    InvalidHeight(f64),
    /// A motion needs at least one frame.
    #[error("a motion needs at least one frame")]
    Empty,
    /// A frame holds NaN or infinity.
    #[error("frame {0} holds a non-finite value")]
    NonFinite(usize),
    /// A frame range outside the clip.
    #[error("frame range {start}..{end} is not inside the clip's {len} frames")]
    InvalidRange {
        /// First frame.
        start: usize,
        /// One past the last frame.
        end: usize,
        /// Frames in the clip.
        len: usize,
    },
    /// A time range that is empty, negative or not finite.
    #[error("invalid time range {start} s to {end} s")]
    InvalidTimeRange {
        /// Start, seconds.
        start: f64,
        /// End, seconds.
        end: f64,
    },
    /// The clip does not allow a seamless loop.
    #[error("cannot loop this clip: {0}")]
    NoLoop(String),
    /// A rest pose that cannot be: a non-finite rotation or an arm out of range.
    #[error("invalid rest pose: {0}")]
    InvalidRestPose(String),
}
