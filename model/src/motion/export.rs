//! BVH export of a [`Motion`] on the 22-joint skeleton.
//!
//! The file's rest pose (all rotations zero) is the stick figure's T-pose, in metres, Y up,
//! facing +Z, so the motion's local rotations are written as they are: no conversion. Joint
//! names are the SMPL names; the root has six channels, the others `Zrotation Yrotation
//! Xrotation`. Leaves get End Sites at the toe tips, top of the head and finger tips.
//! Blender's BVH importer reads it directly (Y up, forward -Z or +Z as the user likes).

use std::path::Path;

use glam::{DQuat, EulerRot};

use super::bvh::{Bvh, BvhJoint, Channel};
use super::clip::Motion;
use super::skeleton::{JOINT_COUNT, JOINT_NAMES, Joint, PARENTS};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The file could not be written.
    #[error("cannot write {path}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// The motion as a [`Bvh`] on the 22-joint skeleton.
pub fn motion_to_bvh(motion: &Motion) -> Bvh {
    let sk = motion.skeleton();
    let mut joints = Vec::with_capacity(JOINT_COUNT);
    let mut start = 0;
    for j in 0..JOINT_COUNT {
        let joint = Joint::ALL[j];
        let channels = if j == 0 {
            vec![
                Channel::Xposition,
                Channel::Yposition,
                Channel::Zposition,
                Channel::Zrotation,
                Channel::Yrotation,
                Channel::Xrotation,
            ]
        } else {
            vec![Channel::Zrotation, Channel::Yrotation, Channel::Xrotation]
        };
        let n = channels.len();
        joints.push(BvhJoint {
            name: JOINT_NAMES[j].to_string(),
            parent: PARENTS[j],
            // The root's OFFSET is its rest position, which position channels override.
            offset: if j == 0 {
                sk.rest_root()
            } else {
                sk.offset(joint)
            },
            channels,
            channel_start: start,
            end_site: sk.end_offset(joint),
        });
        start += n;
    }
    let channel_count = start;
    let mut values = Vec::with_capacity(motion.len() * channel_count);
    for f in motion.frames() {
        values.extend([f.root.x, f.root.y, f.root.z]);
        for q in &f.rotations {
            let (z, y, x) = euler_zyx(*q);
            values.extend([z.to_degrees(), y.to_degrees(), x.to_degrees()]);
        }
    }
    Bvh {
        joints,
        frame_time: 1.0 / motion.fps(),
        frame_count: motion.len(),
        channel_count,
        values,
    }
}

/// `Rz * Ry * Rx` angles of a rotation, radians, in (z, y, x) order.
fn euler_zyx(q: DQuat) -> (f64, f64, f64) {
    let (z, y, x) = q.normalize().to_euler(EulerRot::ZYX);
    // Canonicalise tiny values so unchanged joints print as exact zeros.
    let c = |v: f64| if v.abs() < 1e-12 { 0.0 } else { v };
    (c(z), c(y), c(x))
}

/// The motion as BVH text.
pub fn to_bvh_string(motion: &Motion) -> String {
    motion_to_bvh(motion).to_bvh_string()
}

/// Writes the motion as a BVH file.
pub fn write_bvh(motion: &Motion, path: impl AsRef<Path>) -> Result<(), ExportError> {
    let path = path.as_ref();
    std::fs::write(path, to_bvh_string(motion)).map_err(|source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    })
}
