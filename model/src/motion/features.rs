//! Network inputs from a motion: the pose features `M_t` and the root transform.
//!
//! `M_t` holds the rotations of joints 1..22 (the root is left out: its orientation is
//! zeroed so the body always faces front, design notes section 4). Three encodings: relative
//! rotations as Euler angles (the paper's choice) or in the continuous 6-D encoding (first
//! two columns of the rotation matrix, Zhou et al. 2019, no jump at +-pi), and the body-frame
//! rotations in 6-D: each joint's rotation composed down the tree from the (zeroed) root, so
//! a face needs only its own joint's entry instead of composing a chain of Euler angles.
//!
//! The root transform (pelvis position and orientation) is applied to the Poisson output
//! afterwards, with the translation scaled by target height / source height.

use glam::{DMat3, DQuat, DVec3, EulerRot};

use super::clip::{Frame, Motion};
use super::skeleton::{JOINT_COUNT, PARENTS};

/// Euler convention of the Euler encoding: intrinsic Z, then Y, then X (`Rz * Ry * Rx`), the
/// same as the exported BVH's `Zrotation Yrotation Xrotation` channels. Angles in radians,
/// in the order (z, y, x).
pub const EULER_ORDER: EulerRot = EulerRot::ZYX;

/// Joints whose rotations make up `M_t`: all but the root.
pub const FEATURE_JOINTS: usize = JOINT_COUNT - 1;

/// How joint rotations are encoded in `M_t`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum RotationEncoding {
    /// Three Euler angles per joint relative to its parent, [`EULER_ORDER`], radians.
    #[default]
    Euler,
    /// Six numbers per joint relative to its parent: the rotation matrix's first column then
    /// its second.
    SixD,
    /// Six numbers per joint, as [`SixD`](Self::SixD), of the joint's rotation in the body
    /// frame (the product of the local rotations from the root down, root zeroed).
    BodySixD,
}

impl RotationEncoding {
    /// Numbers per joint.
    pub fn width(self) -> usize {
        match self {
            RotationEncoding::Euler => 3,
            RotationEncoding::SixD | RotationEncoding::BodySixD => 6,
        }
    }

    /// Length of one frame's `M_t`.
    pub fn feature_len(self) -> usize {
        FEATURE_JOINTS * self.width()
    }
}

/// The 6-D encoding of a rotation: its matrix' first two columns.
pub fn rotation_to_6d(q: DQuat) -> [f64; 6] {
    let m = DMat3::from_quat(q);
    [
        m.x_axis.x, m.x_axis.y, m.x_axis.z, m.y_axis.x, m.y_axis.y, m.y_axis.z,
    ]
}

/// The rotation nearest to a 6-D code (Gram-Schmidt on the two columns). Degenerate codes
/// (zero or parallel columns) give the identity instead of NaN.
pub fn rotation_from_6d(v: [f64; 6]) -> DQuat {
    let a = DVec3::new(v[0], v[1], v[2]);
    let b = DVec3::new(v[3], v[4], v[5]);
    let Some(x) = a.try_normalize() else {
        return DQuat::IDENTITY;
    };
    let Some(y) = (b - x * x.dot(b)).try_normalize() else {
        return DQuat::IDENTITY;
    };
    DQuat::from_mat3(&DMat3::from_cols(x, y, x.cross(y))).normalize()
}

/// `M_t` of one frame: joints 1..22 in index order, `encoding.width()` numbers each.
pub fn pose_features(frame: &Frame, encoding: RotationEncoding) -> Vec<f32> {
    let mut out = Vec::with_capacity(encoding.feature_len());
    let body = body_rotations(frame);
    for (j, q) in frame.rotations.iter().enumerate().skip(1) {
        match encoding {
            RotationEncoding::Euler => {
                let (z, y, x) = q.to_euler(EULER_ORDER);
                out.extend([z as f32, y as f32, x as f32]);
            }
            RotationEncoding::SixD => out.extend(rotation_to_6d(*q).map(|v| v as f32)),
            RotationEncoding::BodySixD => out.extend(rotation_to_6d(body[j]).map(|v| v as f32)),
        }
    }
    out
}

/// Each joint's rotation in the body frame: the local rotations composed from the root down
/// with the root orientation zeroed (the root's own entry is the identity).
pub fn body_rotations(frame: &Frame) -> [DQuat; JOINT_COUNT] {
    let mut body = [DQuat::IDENTITY; JOINT_COUNT];
    // PARENTS lists every parent before its children.
    for j in 1..JOINT_COUNT {
        let parent = PARENTS[j].map_or(DQuat::IDENTITY, |p| body[p]);
        body[j] = (parent * frame.rotations[j]).normalize();
    }
    body
}

/// `M_t` of every frame, frame-major: `motion.len() * encoding.feature_len()` numbers.
pub fn motion_features(motion: &Motion, encoding: RotationEncoding) -> Vec<f32> {
    let mut out = Vec::with_capacity(motion.len() * encoding.feature_len());
    for f in motion.frames() {
        out.extend(pose_features(f, encoding));
    }
    out
}

/// Inverse of [`pose_features`]: the frame with root orientation zeroed and the pelvis at
/// `root`. Errors if `features` has the wrong length.
pub fn frame_from_features(
    features: &[f32],
    encoding: RotationEncoding,
    root: DVec3,
) -> Result<Frame, String> {
    if features.len() != encoding.feature_len() {
        return Err(format!(
            "expected {} pose features, got {}",
            encoding.feature_len(),
            features.len()
        ));
    }
    let mut rotations = [DQuat::IDENTITY; JOINT_COUNT];
    for (j, chunk) in features.chunks(encoding.width()).enumerate() {
        let c: Vec<f64> = chunk.iter().map(|&v| v as f64).collect();
        rotations[j + 1] = match encoding {
            RotationEncoding::Euler => DQuat::from_euler(EULER_ORDER, c[0], c[1], c[2]),
            RotationEncoding::SixD | RotationEncoding::BodySixD => {
                rotation_from_6d([c[0], c[1], c[2], c[3], c[4], c[5]])
            }
        };
    }
    if encoding == RotationEncoding::BodySixD {
        // Back from body-frame to local rotations, children before their parents change.
        let body = rotations;
        for j in 1..JOINT_COUNT {
            let parent = PARENTS[j].map_or(DQuat::IDENTITY, |p| body[p]);
            rotations[j] = (parent.inverse() * body[j]).normalize();
        }
    }
    Ok(Frame { root, rotations })
}

/// Frames back at which [`root_motion_features`] samples the pelvis' motion: the last 0.6 s
/// at 30 fps, about a swing of a 2 Hz tail and its decay.
pub const ROOT_LAGS: [usize; 7] = [0, 3, 6, 9, 12, 15, 18];

/// Width of [`root_motion_features`]: per lag, the acceleration and the angular velocity.
pub const ROOT_MOTION_FEATURES: usize = 6 * ROOT_LAGS.len();

/// What the pelvis' own motion does to what hangs from it, per frame: at each lag of
/// [`ROOT_LAGS`], the pelvis' acceleration (m/s^2, over 10) and angular velocity (rad/s,
/// over 3), each in the pelvis' frame at that time, which is how a spring riding on it
/// feels them. `M_t` zeroes the root, so without these no network can know that the body
/// is running, turning or stopping. Before the first frame the body is taken to move on at
/// its first velocity and turn rate (no acceleration), as the ground truth's springs start.
/// `translation` and `orientation` are the pelvis' per frame, at `fps`.
pub fn root_motion_features(
    translation: &[DVec3],
    orientation: &[DQuat],
    fps: f64,
) -> Vec<[f32; ROOT_MOTION_FEATURES]> {
    let n = translation.len().min(orientation.len());
    if n == 0 {
        return Vec::new();
    }
    let step = |i: usize| if n > 1 { translation[1] - translation[0] } else { DVec3::ZERO } * i as f64;
    // Positions with two extrapolated frames before the first.
    let p = |i: isize| match i {
        i if i < 0 => translation[0] - step(i.unsigned_abs()),
        i => translation[i as usize],
    };
    let turn = |a: DQuat, b: DQuat| {
        let d = (a.inverse() * b).normalize();
        let d = if d.w < 0.0 { -d } else { d };
        d.to_scaled_axis() * fps
    };
    let first_turn = if n > 1 {
        turn(orientation[0], orientation[1])
    } else {
        DVec3::ZERO
    };
    let acceleration: Vec<DVec3> = (0..n as isize)
        .map(|i| {
            let a = (p(i) - p(i - 1) * 2.0 + p(i - 2)) * fps * fps;
            orientation[i as usize].inverse() * a
        })
        .collect();
    let angular: Vec<DVec3> = (0..n)
        .map(|i| match i {
            0 => first_turn,
            i => turn(orientation[i - 1], orientation[i]),
        })
        .collect();
    (0..n)
        .map(|k| {
            let mut out = [0.0f32; ROOT_MOTION_FEATURES];
            for (l, &lag) in ROOT_LAGS.iter().enumerate() {
                let (a, w) = match k.checked_sub(lag) {
                    Some(j) => (acceleration[j] / 10.0, angular[j] / 3.0),
                    None => (DVec3::ZERO, first_turn / 3.0),
                };
                out[6 * l..6 * l + 6].copy_from_slice(&[
                    a.x as f32, a.y as f32, a.z as f32, w.x as f32, w.y as f32, w.z as f32,
                ]);
            }
            out
        })
        .collect()
}

/// The frame with its root orientation zeroed (identity), i.e. the pose the networks see.
pub fn zero_root(frame: &Frame) -> Frame {
    let mut f = *frame;
    f.rotations[0] = DQuat::IDENTITY;
    f
}

/// Where the body is in the world at one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RootTransform {
    /// Pelvis position, metres, scaled to the target's height.
    pub translation: DVec3,
    /// Root (pelvis) orientation.
    pub orientation: DQuat,
    /// Pelvis position of the target's rest pose (`skeleton.rest_root()` scaled): the point
    /// about which `orientation` turns the zero-root output.
    pub rest_translation: DVec3,
}

impl RootTransform {
    /// Maps a point of the zero-root (facing-front, rest-placed) body into the world.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.orientation * (p - self.rest_translation) + self.translation
    }

    /// Brings a world point back in place: the inverse of [`apply`](Self::apply).
    pub fn unapply(&self, p: DVec3) -> DVec3 {
        self.rest_translation + self.orientation.inverse() * (p - self.translation)
    }
}

/// Root transform of frame `i` (clamped to the last frame), scaled from the motion's body
/// height to `target_height` metres (non-positive or non-finite heights mean no scaling).
pub fn root_transform(motion: &Motion, i: usize, target_height: f64) -> RootTransform {
    let f = &motion.frames()[i.min(motion.len() - 1)];
    let s = height_ratio(motion, target_height);
    RootTransform {
        translation: f.root * s,
        orientation: f.rotations[0],
        rest_translation: motion.skeleton().rest_root() * s,
    }
}

/// Root transforms of every frame (see [`root_transform`]).
pub fn root_transforms(motion: &Motion, target_height: f64) -> Vec<RootTransform> {
    (0..motion.len())
        .map(|i| root_transform(motion, i, target_height))
        .collect()
}

fn height_ratio(motion: &Motion, target_height: f64) -> f64 {
    if target_height.is_finite() && target_height > 0.0 {
        target_height / motion.skeleton().height()
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn root_motion_of_known_accelerations_and_turns() {
        let fps = 30.0;
        let dt = 1.0 / fps;
        // Gliding at 1 m/s along x, then accelerating at 3 m/s^2 along x, the pelvis turned
        // 90 degrees about y.
        let turned = DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2);
        let n = 40;
        let translation: Vec<DVec3> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let pushed = (k as f64 - 20.0).max(0.0) * dt;
                DVec3::X * (t + 0.5 * 3.0 * pushed * pushed)
            })
            .collect();
        let f = root_motion_features(&translation, &vec![turned; n], fps);
        assert_eq!(f.len(), n);
        let at = |k: usize, lag: usize| {
            let l = ROOT_LAGS.iter().position(|&x| x == lag).unwrap();
            let v = &f[k][6 * l..6 * l + 6];
            (
                DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64),
                DVec3::new(v[3] as f64, v[4] as f64, v[5] as f64),
            )
        };
        // A start in motion is no push, and gliding is none.
        for k in 0..20 {
            assert!(at(k, 0).0.length() < 1e-5, "frame {k}: {:?}", at(k, 0));
        }
        // Pushed: 3 m/s^2 along world x, seen in the pelvis frame.
        let expected = turned.inverse() * DVec3::X * 3.0 / 10.0;
        assert!((at(30, 0).0 - expected).length() < 1e-4, "{:?}", at(30, 0));
        // The lags look back: 9 frames before frame 25 the body was still gliding.
        assert!(at(25, 9).0.length() < 1e-5);
        assert!((at(38, 9).0 - expected).length() < 1e-4);
        // No turn at all.
        assert!((0..n).all(|k| at(k, 0).1.length() < 1e-6));

        // Turning at 2 rad/s about the vertical, standing: the same turn rate at every
        // lag, before the first frame too.
        let orientation: Vec<DQuat> = (0..n)
            .map(|k| DQuat::from_rotation_y(2.0 * k as f64 * dt))
            .collect();
        let f = root_motion_features(&vec![DVec3::ZERO; n], &orientation, fps);
        for k in [0, 5, 39] {
            for l in 0..ROOT_LAGS.len() {
                let w = &f[k][6 * l + 3..6 * l + 6];
                assert!(
                    (w[1] as f64 - 2.0 / 3.0).abs() < 1e-5,
                    "frame {k} lag {l}: {w:?}"
                );
                assert!(w[0].abs() < 1e-6 && w[2].abs() < 1e-6);
            }
        }
        assert!(root_motion_features(&[], &[], fps).is_empty());
    }
}
