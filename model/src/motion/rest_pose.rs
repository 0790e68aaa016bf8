//! The pose a character's mesh was modelled in, against the stick figure's T-pose.
//!
//! The networks were trained on bodies modelled in the T-pose: a frame's joint rotations
//! say how far each bone turns *from the T-pose*, and the per-face inputs (centroids,
//! normals, rest frames `J_0`) are a T-posed body's. Many characters are modelled otherwise,
//! most often in an A-pose with the arms some 45 degrees down, and given such a mesh the
//! networks turn its arms from where they are, so jumping jacks raise them only halfway.
//! [`RestPose::estimate`] measures the arms of a mesh in the canonical frame, with no rig
//! (or says it cannot tell, [`RestEstimate::Unknown`]), and [`RestPose::face_turns`] gives each face the rigid turn that takes it back to the
//! T-pose: the networks read the faces so turned, while the Poisson solve keeps the mesh's
//! own shape (see
//! [`CharacterGeometry::set_rest_pose`](crate::nn::model::CharacterGeometry::set_rest_pose)).
//! [`RestPose::retarget`] is the other way round, for a rig held in that pose: each bone's
//! world rotation `G_j` becomes `G_j A_j^-1`, `A_j` the bone's world rotation in the rest
//! pose, so the bone ends where the motion puts it.

use glam::{DQuat, DVec3};

use super::MotionError;
use super::clip::Frame;
use super::skeleton::{JOINT_COUNT, Joint, PARENTS, Skeleton};

mod slices;

/// Below this turn an estimated arm counts as the T-pose's: the estimate's own error on
/// T-posed bodies is a few degrees, and turning the arms back by it would only add noise.
pub const MIN_ARM_DEGREES: f64 = 8.0;

/// Blobs of an arm held out, in slices across X, are at most this fraction of the mesh's
/// height across (a forearm is some 5 percent; a hat's brim or the torso is more).
const HELD_OUT_THICKNESS: f64 = 0.12;

/// Blobs of an arm hanging, in horizontal slices, are at most this fraction of the height
/// across (wider than held out: a slice cuts an arm 60 degrees down at twice its width).
const HANGING_THICKNESS: f64 = 0.2;

/// An arm found in slices runs at least this fraction of the mesh's height along them
/// (a forearm alone, below a shoulder the slices cannot part from the body, is less).
const MIN_RUN_SPAN: f64 = 0.15;

/// The halves of an arm found in slices point down within this many degrees of each other
/// (more is a bent elbow or two limbs run together: the upper arm cannot be told).
const MAX_RUN_BEND_DEGREES: f64 = 12.0;

/// What measuring a mesh's arms found ([`RestPose::estimate`]).
// (Copy like the pose it holds, made once per character: boxing it would buy nothing.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RestEstimate {
    /// Both arms were found, held in this pose (the T-pose when they are out level).
    Measured(RestPose),
    /// No pair of arms the estimate can trust. Callers read the mesh as it is (as if
    /// modelled in the T-pose, [`RestEstimate::pose`]) and should say it was not measured,
    /// so that a pose can be given.
    Unknown,
}

impl RestEstimate {
    /// The measured pose, `None` when unknown.
    pub fn measured(&self) -> Option<RestPose> {
        match self {
            Self::Measured(pose) => Some(*pose),
            Self::Unknown => None,
        }
    }

    /// The pose to take the mesh to be modelled in: the measured one, or the T-pose (the
    /// mesh read as it is) when unknown.
    pub fn pose(&self) -> RestPose {
        self.measured().unwrap_or(RestPose::T_POSE)
    }
}

impl std::fmt::Display for RestEstimate {
    /// `the T-pose`, `arms 40 and 42 degrees down`, or `unknown`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Measured(pose) if pose.is_t_pose() => write!(f, "the T-pose"),
            Self::Measured(pose) => {
                let [l, r] = pose.arm_degrees();
                write!(f, "arms {l:.0} and {r:.0} degrees down")
            }
            Self::Unknown => write!(f, "unknown"),
        }
    }
}

/// A rigid turn about a point: `p -> pivot + rotation (p - pivot)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Turn {
    /// The point that stays.
    pub pivot: DVec3,
    /// The rotation about it.
    pub rotation: DQuat,
}

impl Turn {
    /// No turn at all.
    pub const IDENTITY: Self = Self {
        pivot: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
    };

    /// `point` turned.
    pub fn apply(&self, point: DVec3) -> DVec3 {
        self.pivot + self.rotation * (point - self.pivot)
    }
}

/// A rest pose as each joint's world rotation from the T-pose (the identity for all of them
/// is the T-pose itself).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestPose {
    world: [DQuat; JOINT_COUNT],
}

impl Default for RestPose {
    fn default() -> Self {
        Self::T_POSE
    }
}

impl RestPose {
    /// The stick figure's own rest pose: frames pass unchanged.
    pub const T_POSE: Self = Self {
        world: [DQuat::IDENTITY; JOINT_COUNT],
    };

    /// The rest pose of `frame`'s local rotations (its root orientation and position are
    /// ignored: a rest pose says how the limbs are held, not where the body faces).
    pub fn from_frame(frame: &Frame) -> Result<Self, MotionError> {
        if frame.rotations.iter().any(|q| !q.is_finite()) {
            return Err(MotionError::InvalidRestPose(
                "a joint rotation is not finite".into(),
            ));
        }
        let mut unturned = *frame;
        unturned.rotations[0] = DQuat::IDENTITY;
        Ok(Self {
            world: world_rotations(&unturned),
        })
    }

    /// The A-pose: both arms turned down from the horizontal by `degrees` at the shoulder,
    /// in the body's frontal plane.
    pub fn arms_down(degrees: f64) -> Result<Self, MotionError> {
        if !(degrees.is_finite() && (-90.0..=90.0).contains(&degrees)) {
            return Err(MotionError::InvalidRestPose(format!(
                "an arm angle takes -90 to 90 degrees, not {degrees}"
            )));
        }
        let a = degrees.to_radians();
        Self::with_arms(
            DVec3::new(a.cos(), -a.sin(), 0.0),
            DVec3::new(-a.cos(), -a.sin(), 0.0),
        )
    }

    /// The rest pose whose left and right arms point along `left` and `right` (body frame:
    /// Y up, facing +Z, the left arm along +X in the T-pose), turned at the shoulder by the
    /// shortest arc.
    fn with_arms(left: DVec3, right: DVec3) -> Result<Self, MotionError> {
        let mut frame = Frame::rest(&Skeleton::canonical());
        for (joint, t_pose, d) in [
            (Joint::LeftShoulder, DVec3::X, left),
            (Joint::RightShoulder, DVec3::NEG_X, right),
        ] {
            let d = d.try_normalize().ok_or_else(|| {
                MotionError::InvalidRestPose(format!("an arm direction {d} has no length"))
            })?;
            frame.rotations[joint as usize] = DQuat::from_rotation_arc(t_pose, d);
        }
        Self::from_frame(&frame)
    }

    /// The frame that holds this pose on `skeleton`: the local rotations of its world ones,
    /// the root unturned at its rest position.
    pub fn to_frame(&self, skeleton: &Skeleton) -> Frame {
        // (The root's world rotation is the identity: see `from_frame`.)
        Frame {
            rotations: local_rotations(&self.world),
            ..Frame::rest(skeleton)
        }
    }

    /// Whether this is the T-pose (frames pass unchanged).
    pub fn is_t_pose(&self) -> bool {
        self.world
            .iter()
            .all(|q| q.angle_between(DQuat::IDENTITY) < 1e-12)
    }

    /// How far each arm hangs below the horizontal, degrees: `[left, right]`.
    pub fn arm_degrees(&self) -> [f64; 2] {
        [
            (Joint::LeftShoulder, DVec3::X),
            (Joint::RightShoulder, DVec3::NEG_X),
        ]
        .map(|(j, t_pose)| {
            let d = self.world[j as usize] * t_pose;
            // (+ 0.0: the T-pose's arms are at 0, not -0.)
            (-d.y).atan2(d.x.hypot(d.z)).to_degrees() + 0.0
        })
    }

    /// Joint `j`'s world rotation from the T-pose in this rest pose.
    pub fn world_rotation(&self, joint: Joint) -> DQuat {
        self.world[joint as usize]
    }

    /// `frame` rewritten for a mesh in this rest pose: every bone's world rotation is the
    /// one `frame` gives it, taken from this pose instead of the T-pose. The root's
    /// position and orientation are kept.
    pub fn retarget(&self, frame: &Frame) -> Frame {
        if self.is_t_pose() {
            return *frame;
        }
        let world = world_rotations(frame);
        let rewritten: [DQuat; JOINT_COUNT] =
            std::array::from_fn(|j| (world[j] * self.world[j].inverse()).normalize());
        Frame {
            rotations: local_rotations(&rewritten),
            ..*frame
        }
    }

    /// For each face of a mesh in the canonical frame modelled in this pose, the turn that
    /// takes it back to the T-pose: an arm's faces turn about the stick figure's shoulder
    /// (scaled to the mesh's height) by the inverse of the arm's rest rotation, every other
    /// face stays. An arm's faces are those whose vertices lie further out than the
    /// shoulder and above the hips, or, for hands hanging lower, within a tenth of the
    /// height of the arm's line; a face with only some of its vertices there turns that
    /// fraction of the way. The whole arm turns with the shoulder: a rest pose's bent elbow
    /// is not turned back. In the T-pose, or for an empty mesh, every turn is the identity.
    pub fn face_turns(&self, positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<Turn> {
        let Some(StickFigure { height, rest, hips }) =
            StickFigure::fit(positions).filter(|_| !self.is_t_pose())
        else {
            return vec![Turn::IDENTITY; faces.len()];
        };
        let arms = [(Joint::LeftShoulder, 1.0), (Joint::RightShoulder, -1.0)].map(|(j, side)| {
            let rotation = self.world[j as usize];
            let axis = rotation * DVec3::new(side, 0.0, 0.0);
            (rest[j as usize], side, axis, rotation.inverse())
        });
        let on_arm = |p: DVec3, (pivot, side, axis, _): (DVec3, f64, DVec3, DQuat)| {
            side * p.x > side * pivot.x
                && (p.y > hips || (p - pivot).reject_from_normalized(axis).length() < 0.1 * height)
        };
        faces
            .iter()
            .map(|face| {
                let corners = face.map(|k| positions.get(k as usize).copied().unwrap_or_default());
                let arm = arms[usize::from(corners.iter().sum::<DVec3>().x < 0.0)];
                let share = corners.iter().filter(|&&p| on_arm(p, arm)).count() as f64 / 3.0;
                Turn {
                    pivot: arm.0,
                    rotation: DQuat::IDENTITY.slerp(arm.3, share).normalize(),
                }
            })
            .collect()
    }

    /// Measures the arms of a character in the canonical frame (Y up, facing +Z, feet on
    /// `y = 0`, centred; what [`Surface`](crate::mesh::Surface) prepares) and says the rest
    /// pose they are held in, or that it cannot tell.
    ///
    /// First against the stick figure scaled to the mesh: the vertices further out than its
    /// shoulder, above its hips, run from their inner quarter to their outer quarter, long
    /// and thin, both between [`MIN_ARM_DEGREES`] and 80 degrees down, within 20 degrees of
    /// each other. That fits people, not big heads or short bodies, and finding no arms
    /// there says nothing, so the surface is then cut into slices: arms held
    /// out level on both sides, in slices across X, are the T-pose; arms hanging beside the
    /// body on both sides, in horizontal slices, are measured along their axes. Anything
    /// else, or both at once, is [`RestEstimate::Unknown`]: a creature, a mesh without arms,
    /// arms against the body, bent, or lost among clothes and props.
    pub fn estimate(positions: &[DVec3], faces: &[[u32; 3]]) -> RestEstimate {
        if let Some(pose) =
            Self::estimate_arms(positions).and_then(|[l, r]| Self::with_arms(l, r).ok())
        {
            return RestEstimate::Measured(pose);
        }
        let Some(grid) = slices::Grid::of_surface(positions, faces) else {
            return RestEstimate::Unknown;
        };
        let [level, hanging] = [
            slices::held_out(&grid, HELD_OUT_THICKNESS * grid.height()),
            slices::hanging(&grid, HANGING_THICKNESS * grid.height()),
        ]
        .map(|sides| sides.map(|runs| Self::longest_arm(&grid, &runs)));
        let down = |d: DVec3| (-d.y).atan2(d.x.hypot(d.z)).to_degrees();
        let is_level = level
            .iter()
            .all(|a| a.is_some_and(|d| down(d).abs() < MIN_ARM_DEGREES));
        let hangs = match hanging {
            [Some(l), Some(r)] => {
                let [a, b] = [down(l), down(r)];
                a.min(b) >= MIN_ARM_DEGREES && (a - b).abs() <= 20.0
            }
            _ => false,
        };
        match (is_level, hangs, hanging) {
            (true, false, _) => RestEstimate::Measured(Self::T_POSE),
            (false, true, [Some(l), Some(r)]) => Self::with_arms(l, r)
                .map(RestEstimate::Measured)
                .unwrap_or(RestEstimate::Unknown),
            _ => RestEstimate::Unknown,
        }
    }

    /// The direction of the longest run of `runs` that is an arm: long
    /// ([`MIN_RUN_SPAN`] of the height along its slices at least), straight (its halves' angles
    /// down within [`MAX_RUN_BEND_DEGREES`] of each other), and, held out, ending against the body
    /// (not a free-floating prop); hanging, not reaching the floor (a leg).
    fn longest_arm(grid: &slices::Grid, runs: &[slices::Run]) -> Option<DVec3> {
        let height = grid.height();
        let down = |d: DVec3| (-d.y).atan2(d.x.hypot(d.z)).to_degrees();
        runs.iter()
            .filter_map(|run| {
                let (first, last) = (*run.path.first()?, *run.path.last()?);
                let along = run.along;
                let span = (last[along] - first[along]).abs();
                let arm = span >= MIN_RUN_SPAN * height
                    && match run.along {
                        0 => run.meets,
                        _ => run.path.iter().all(|p| p.y - grid.floor() > 0.03 * height),
                    };
                // Only the bend down matters: a held-out arm swings forward a little
                // along its length, and a hanging one's forward swing is ill-defined.
                let [direction, first, second] = run.axes()?;
                let bend = (down(first) - down(second)).abs();
                (arm && bend <= MAX_RUN_BEND_DEGREES).then_some((span, direction))
            })
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, d)| d)
    }

    /// The two arm directions of [`estimate`](Self::estimate), if it finds arms held down.
    fn estimate_arms(positions: &[DVec3]) -> Option<[DVec3; 2]> {
        let StickFigure { height, rest, hips } = StickFigure::fit(positions)?;
        let margin = 0.04 * height;
        // Degrees below the horizontal, in the frontal plane.
        let down = |d: DVec3| (-d.y).atan2(d.x.abs()).to_degrees();
        let mut arms = [DVec3::ZERO; 2];
        for (arm, (joint, side)) in arms
            .iter_mut()
            .zip([(Joint::LeftShoulder, 1.0), (Joint::RightShoulder, -1.0)])
        {
            let shoulder = rest[joint as usize];
            let mut out: Vec<DVec3> = positions
                .iter()
                .copied()
                .filter(|p| side * p.x > side * shoulder.x + margin && p.y > hips)
                .collect();
            if out.len() < 20.max(positions.len() / 100) {
                return None;
            }
            out.sort_by(|a, b| (side * a.x).total_cmp(&(side * b.x)));
            let quarter = out.len() / 4;
            let mean = |v: &[DVec3]| v.iter().copied().sum::<DVec3>() / v.len() as f64;
            let inner = mean(&out[..quarter]);
            let d = mean(&out[out.len() - quarter..]) - inner;
            let length = d.length();
            if length < 0.12 * height {
                return None;
            }
            let axis = d / length;
            let spread = (out
                .iter()
                .map(|p| (*p - inner).reject_from_normalized(axis).length_squared())
                .sum::<f64>()
                / out.len() as f64)
                .sqrt();
            let forward = axis.z.atan2(axis.x.abs()).to_degrees();
            if spread > 0.3 * length
                || !(-20.0..=80.0).contains(&down(axis))
                || forward.abs() > 60.0
            {
                return None;
            }
            *arm = axis;
        }
        let turn = |d: DVec3, t_pose: DVec3| d.angle_between(t_pose).to_degrees();
        let [l, r] = [turn(arms[0], DVec3::X), turn(arms[1], DVec3::NEG_X)];
        let held_down = down(arms[0]).min(down(arms[1])) >= MIN_ARM_DEGREES;
        (held_down && l.max(r) <= 80.0 && (l - r).abs() <= 20.0).then_some(arms)
    }
}

/// The stick figure in its T-pose, scaled to a mesh in the canonical frame: where the
/// estimate looks for arms and where they turn.
struct StickFigure {
    /// The mesh's height.
    height: f64,
    /// The joints' rest positions.
    rest: [DVec3; JOINT_COUNT],
    /// The height of the hips.
    hips: f64,
}

impl StickFigure {
    /// `None` for an empty mesh or one with no height.
    fn fit(positions: &[DVec3]) -> Option<Self> {
        let (lo, hi) = crate::mesh::bounds(positions)?;
        let height = hi.y - lo.y;
        let rest = Skeleton::with_height(height).ok()?.rest_positions();
        let hips = rest[Joint::Pelvis as usize].y;
        Some(Self { height, rest, hips })
    }
}

/// Every joint's world rotation in `frame` (the rotations of forward kinematics, which do
/// not depend on the skeleton's size).
fn world_rotations(frame: &Frame) -> [DQuat; JOINT_COUNT] {
    Skeleton::canonical().forward_kinematics(frame).rotations
}

/// Local rotations from world ones (the root's as it is): the inverse of
/// [`world_rotations`].
fn local_rotations(world: &[DQuat; JOINT_COUNT]) -> [DQuat; JOINT_COUNT] {
    std::array::from_fn(|j| match PARENTS[j] {
        None => world[j],
        Some(p) => (world[p].inverse() * world[j]).normalize(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn busy_frame() -> Frame {
        let mut f = Frame::rest(&Skeleton::canonical());
        for (j, q) in f.rotations.iter_mut().enumerate() {
            let a = 0.3 + 0.17 * j as f64;
            *q = DQuat::from_euler(glam::EulerRot::ZYX, a, -0.5 * a, 0.2 * a.sin());
        }
        f.root = DVec3::new(0.3, 0.9, -1.2);
        f
    }

    #[test]
    fn a_retargeted_frame_puts_every_bone_where_the_motion_does() {
        let frame = busy_frame();
        let rest = RestPose::arms_down(40.0).unwrap();
        let out = rest.retarget(&frame);
        assert_eq!(out.root, frame.root);
        let (g, w) = (world_rotations(&frame), world_rotations(&out));
        for j in 0..JOINT_COUNT {
            // Turned from the mesh's rest, each bone ends as the motion turns it from the
            // T-pose.
            let e = (w[j] * rest.world[j]).angle_between(g[j]);
            assert!(e < 1e-7, "joint {j}: {e}");
        }
        // Only the arms (shoulder, elbow, wrist) are held otherwise, so only they change.
        let held: Vec<usize> = (0..JOINT_COUNT)
            .filter(|&j| rest.world[j].angle_between(DQuat::IDENTITY) > 1e-9)
            .collect();
        assert_eq!(held.len(), 6, "{held:?}");
        for j in (0..JOINT_COUNT).filter(|j| !held.contains(j)) {
            assert!(out.rotations[j].angle_between(frame.rotations[j]) < 1e-7);
        }
        assert_eq!(RestPose::T_POSE.retarget(&frame), frame);
    }

    #[test]
    fn a_pose_and_its_frame_are_one() {
        let p = RestPose::arms_down(50.0).unwrap();
        let frame = p.to_frame(&Skeleton::canonical());
        let back = RestPose::from_frame(&frame).unwrap();
        for j in 0..JOINT_COUNT {
            assert!(back.world[j].angle_between(p.world[j]) < 1e-7, "joint {j}");
        }
        // The left arm turned down about the forward axis, the right one the other way.
        let left = frame.rotations[Joint::LeftShoulder as usize];
        assert!(left.angle_between(DQuat::from_rotation_z(-50f64.to_radians())) < 1e-7);
        assert_eq!(
            RestPose::T_POSE.to_frame(&Skeleton::canonical()),
            Frame::rest(&Skeleton::canonical())
        );
    }

    #[test]
    fn arms_down_says_its_angle_and_refuses_nonsense() {
        let p = RestPose::arms_down(35.0).unwrap();
        for d in p.arm_degrees() {
            assert!((d - 35.0).abs() < 1e-9, "{d}");
        }
        assert!(!p.is_t_pose());
        assert!(RestPose::arms_down(0.0).unwrap().is_t_pose());
        assert!(RestPose::default().is_t_pose());
        for bad in [f64::NAN, 91.0, -120.0] {
            assert!(matches!(
                RestPose::arms_down(bad),
                Err(MotionError::InvalidRestPose(_))
            ));
        }
        let mut f = Frame::rest(&Skeleton::canonical());
        f.rotations[3] = DQuat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0);
        assert!(RestPose::from_frame(&f).is_err());
    }

    #[test]
    fn a_mesh_without_arms_keeps_the_t_pose() {
        // No arms is not the T-pose measured, but the mesh is read as it is.
        let ball = crate::mesh::shapes::icosphere(3, 0.8);
        let estimate = RestPose::estimate(&ball.positions, &ball.triangles);
        assert_eq!(estimate, RestEstimate::Unknown);
        assert!(estimate.pose().is_t_pose());
        assert_eq!(RestPose::estimate(&[], &[]), RestEstimate::Unknown);
        // Faces that name vertices the mesh lacks are left out, not a panic.
        let bad = RestPose::estimate(&ball.positions, &[[0, 1, 100_000]]);
        assert_eq!(bad, RestEstimate::Unknown);
    }
}
