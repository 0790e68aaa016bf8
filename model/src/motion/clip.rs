//! Motions on the stick figure: frames of joint rotations at a fixed rate, and the editing
//! operations a clip library needs (resampling, trimming, looping, mirroring).

use glam::{DMat2, DQuat, DVec2, DVec3};

use super::MotionError;
use super::skeleton::{JOINT_COUNT, Joint, MIRROR, Pose, Skeleton};

/// Canonical frame rate of motions fed to the networks.
pub const CANONICAL_FPS: f64 = 30.0;

/// One frame of a motion.
///
/// `rotations[0]` is the root (pelvis) orientation relative to the world; every other entry
/// is the joint's rotation relative to its parent, measured from the T-pose rest (identity
/// everywhere is the T-pose). `root` is the pelvis position in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Pelvis position, metres, world axes.
    pub root: DVec3,
    /// Root orientation followed by the 21 local joint rotations, in joint index order.
    pub rotations: [DQuat; JOINT_COUNT],
}

impl Frame {
    /// The T-pose of `skeleton`, standing at its rest position.
    pub fn rest(skeleton: &Skeleton) -> Frame {
        Frame {
            root: skeleton.rest_root(),
            rotations: [DQuat::IDENTITY; JOINT_COUNT],
        }
    }

    /// Root (pelvis) orientation relative to the world.
    pub fn root_orientation(&self) -> DQuat {
        self.rotations[0]
    }

    /// Interpolates two frames: slerp for rotations (shortest arc), lerp for the root.
    pub fn interpolate(&self, other: &Frame, t: f64) -> Frame {
        let mut rotations = [DQuat::IDENTITY; JOINT_COUNT];
        for (j, r) in rotations.iter_mut().enumerate() {
            *r = slerp(self.rotations[j], other.rotations[j], t);
        }
        Frame {
            root: self.root.lerp(other.root, t),
            rotations,
        }
    }

    /// The frame reflected through the body's sagittal plane (`x -> -x`), with left and
    /// right joints swapped.
    pub fn mirrored(&self) -> Frame {
        let mut rotations = [DQuat::IDENTITY; JOINT_COUNT];
        for (j, r) in rotations.iter_mut().enumerate() {
            *r = mirror_rotation(self.rotations[MIRROR[j]]);
        }
        Frame {
            root: DVec3::new(-self.root.x, self.root.y, self.root.z),
            rotations,
        }
    }

    /// Whether every number in the frame is finite.
    pub fn is_finite(&self) -> bool {
        self.root.is_finite() && self.rotations.iter().all(|q| q.is_finite())
    }
}

/// Shortest-arc slerp that stays well defined for nearly equal quaternions.
pub(crate) fn slerp(a: DQuat, b: DQuat, t: f64) -> DQuat {
    let b = if a.dot(b) < 0.0 { -b } else { b };
    a.slerp(b, t).normalize()
}

/// Conjugates a rotation by the reflection `x -> -x`: the axis' y and z flip sign.
fn mirror_rotation(q: DQuat) -> DQuat {
    DQuat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

/// Heading of a rotation: the yaw about +Y of its forward (+Z) axis, radians.
pub(crate) fn heading(q: DQuat) -> f64 {
    let f = q * DVec3::Z;
    f.x.atan2(f.z)
}

/// How a looped clip continues past its last frame: the frame after the last one is the
/// first frame moved by this rigid transform about the vertical axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopInfo {
    /// Turn about +Y per cycle, radians.
    pub turn: f64,
    /// Horizontal root displacement per cycle (y is always 0), metres, applied after `turn`
    /// (which rotates about the world origin).
    pub advance: DVec3,
    /// Mean joint-position mismatch (metres, root-relative) at the chosen wrap before
    /// blending: small means the loop is seamless without much blending.
    pub seam_error: f64,
}

impl LoopInfo {
    /// The cycle transform applied `cycles` times (negative: backwards) to a frame, in
    /// closed form so long playback costs the same as short.
    fn apply(&self, frame: &Frame, cycles: i64) -> Frame {
        let n = cycles.unsigned_abs() as f64;
        let rot = |a: f64| {
            let (s, c) = a.sin_cos();
            // Action of `DQuat::from_rotation_y(a)` on (x, z).
            DMat2::from_cols(DVec2::new(c, -s), DVec2::new(s, c))
        };
        // Sum of R^k for k < n: (I - R^n)(I - R)^-1, or n I when the turn is (nearly) zero.
        let sum = if self.turn.abs() < 1e-9 {
            DMat2::IDENTITY * n
        } else {
            (DMat2::IDENTITY - rot(self.turn * n)) * (DMat2::IDENTITY - rot(self.turn)).inverse()
        };
        let adv = sum * DVec2::new(self.advance.x, self.advance.z);
        let p = DVec2::new(frame.root.x, frame.root.z);
        let mut out = *frame;
        let (q, p2) = if cycles >= 0 {
            (
                DQuat::from_rotation_y(self.turn * n),
                rot(self.turn * n) * p + adv,
            )
        } else {
            (
                DQuat::from_rotation_y(-self.turn * n),
                rot(-self.turn * n) * (p - adv),
            )
        };
        out.root = DVec3::new(p2.x, frame.root.y, p2.y);
        out.rotations[0] = (q * frame.rotations[0]).normalize();
        out
    }
}

/// Options of [`Motion::make_loop`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopOptions {
    /// Shortest acceptable cycle, seconds.
    pub min_period: f64,
    /// Frames before the wrap over which the remaining mismatch is blended away.
    pub blend_frames: usize,
    /// Largest acceptable mean joint mismatch at the wrap (metres) before blending; above
    /// it the clip does not allow a seamless loop and `make_loop` errors.
    pub max_seam_error: f64,
}

impl Default for LoopOptions {
    fn default() -> Self {
        LoopOptions {
            min_period: 0.5,
            blend_frames: 6,
            max_seam_error: 0.06,
        }
    }
}

/// A joint that turns away for one frame and back ([`Motion::pops`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pop {
    /// The frame.
    pub frame: usize,
    /// The joint, in [`JOINT_NAMES`](super::JOINT_NAMES) order (0: the root orientation).
    pub joint: usize,
    /// Its turn from the frame before and to the frame after, degrees.
    pub degrees: [f64; 2],
}

impl Pop {
    /// The pop in words, for a motion at `fps`: frame, time, joint and both turns.
    pub fn describe(&self, fps: f64) -> String {
        format!(
            "frame {} ({:.2} s): {} turns {:.0} degrees away for one frame and {:.0} back",
            self.frame,
            self.frame as f64 / fps,
            super::JOINT_NAMES[self.joint],
            self.degrees[0],
            self.degrees[1],
        )
    }
}

/// A motion on the stick figure: frames at a fixed rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    fps: f64,
    skeleton: Skeleton,
    frames: Vec<Frame>,
    looping: Option<LoopInfo>,
}

impl Motion {
    /// A motion from frames. Errors when the rate is not positive and finite, there are no
    /// frames, or a frame holds a non-finite number.
    pub fn new(fps: f64, skeleton: Skeleton, frames: Vec<Frame>) -> Result<Motion, MotionError> {
        if !fps.is_finite() || fps <= 0.0 || fps > 10_000.0 {
            return Err(MotionError::InvalidFps(fps));
        }
        if frames.is_empty() {
            return Err(MotionError::Empty);
        }
        if let Some(i) = frames.iter().position(|f| !f.is_finite()) {
            return Err(MotionError::NonFinite(i));
        }
        let frames = frames
            .into_iter()
            .map(|mut f| {
                for q in &mut f.rotations {
                    *q = q.normalize();
                }
                f
            })
            .collect();
        Ok(Motion {
            fps,
            skeleton,
            frames,
            looping: None,
        })
    }

    /// `count` frames of the T-pose.
    pub fn rest(skeleton: Skeleton, fps: f64, count: usize) -> Result<Motion, MotionError> {
        Motion::new(fps, skeleton, vec![Frame::rest(&skeleton); count])
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// The stick figure the motion is expressed on (its height sets the root scale).
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// All frames.
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// Number of frames (never zero).
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Always false: a motion has at least one frame. Present for API symmetry with `len`.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Frame `i`, if it exists.
    pub fn frame(&self, i: usize) -> Option<&Frame> {
        self.frames.get(i)
    }

    /// Loop information when the clip has been made into a loop.
    pub fn looping(&self) -> Option<&LoopInfo> {
        self.looping.as_ref()
    }

    /// Duration in seconds: `(len - 1) / fps` for a one-shot clip, `len / fps` (one cycle)
    /// for a looped one.
    pub fn duration(&self) -> f64 {
        if self.looping.is_some() {
            self.len() as f64 / self.fps
        } else {
            (self.len() - 1) as f64 / self.fps
        }
    }

    /// Forward kinematics of frame `i` (clamped to the last frame).
    pub fn pose(&self, i: usize) -> Pose {
        let i = i.min(self.len() - 1);
        self.skeleton.forward_kinematics(&self.frames[i])
    }

    /// The motion at time `t` seconds, interpolated between frames. One-shot clips clamp to
    /// their ends; looped clips wrap and accumulate the root's per-cycle turn and advance.
    pub fn sample(&self, t: f64) -> Frame {
        let t = if t.is_finite() { t } else { 0.0 };
        let x = t * self.fps;
        match &self.looping {
            None => {
                let x = x.clamp(0.0, (self.len() - 1) as f64);
                let i = (x.floor() as usize).min(self.len() - 1);
                let j = (i + 1).min(self.len() - 1);
                self.frames[i].interpolate(&self.frames[j], x - i as f64)
            }
            Some(info) => {
                let n = self.len() as f64;
                let cycles = (x / n).floor();
                let local = x - cycles * n;
                let i = (local.floor() as usize).min(self.len() - 1);
                let a = self.frames[i];
                let b = if i + 1 < self.len() {
                    self.frames[i + 1]
                } else {
                    info.apply(&self.frames[0], 1)
                };
                let f = a.interpolate(&b, local - i as f64);
                info.apply(&f, cycles as i64)
            }
        }
    }

    /// The motion resampled to `fps` (slerp for rotations, lerp for the root). The first
    /// frame is kept; the last sample is the last one not past the end of the clip.
    pub fn resample(&self, fps: f64) -> Result<Motion, MotionError> {
        if !fps.is_finite() || fps <= 0.0 || fps > 10_000.0 {
            return Err(MotionError::InvalidFps(fps));
        }
        // Rates equal to a millionth (e.g. a file's rounded Frame Time) count as equal: relabel.
        if (fps - self.fps).abs() <= 1e-6 * fps {
            let mut same = self.clone();
            same.fps = fps;
            return Ok(same);
        }
        let count = if self.looping.is_some() {
            ((self.duration() * fps).round() as usize).max(1)
        } else {
            (self.duration() * fps + 1e-3).floor() as usize + 1
        };
        let mut frames = Vec::with_capacity(count);
        for k in 0..count {
            frames.push(self.sample(k as f64 / fps));
        }
        let mut out = Motion::new(fps, self.skeleton, frames)?;
        out.looping = self.looping;
        Ok(out)
    }

    /// Frames `start..end` (end exclusive) as a new one-shot motion.
    pub fn trim_frames(&self, start: usize, end: usize) -> Result<Motion, MotionError> {
        if start >= end || end > self.len() {
            return Err(MotionError::InvalidRange {
                start,
                end,
                len: self.len(),
            });
        }
        Motion::new(self.fps, self.skeleton, self.frames[start..end].to_vec())
    }

    /// The part between `start` and `end` seconds (frames whose time lies in the range).
    pub fn trim(&self, start: f64, end: f64) -> Result<Motion, MotionError> {
        if !(start.is_finite() && end.is_finite()) || start > end || start < 0.0 {
            return Err(MotionError::InvalidTimeRange { start, end });
        }
        let a = (start * self.fps - 1e-6).ceil().max(0.0) as usize;
        let b = ((end * self.fps + 1e-6).floor() as usize + 1).min(self.len());
        self.trim_frames(a, b)
    }

    /// The motion mirrored left/right (reflection `x -> -x`, left and right joints swapped).
    pub fn mirrored(&self) -> Motion {
        let mut out = self.clone();
        for f in &mut out.frames {
            *f = f.mirrored();
        }
        out.looping = self.looping.map(|l| LoopInfo {
            turn: -l.turn,
            advance: DVec3::new(-l.advance.x, 0.0, l.advance.z),
            seam_error: l.seam_error,
        });
        out
    }

    /// The motion with each joint's local rotation (the root's orientation and path kept)
    /// turned in the joint's own frame by `offset(frame, joint)`, `r_j -> r_j * offset`, for
    /// the joints `1..JOINT_COUNT`. Offsets change the poses, so the result does not loop.
    /// Errors when an offset is not a finite rotation.
    pub fn with_joint_offsets(
        &self,
        mut offset: impl FnMut(usize, usize) -> DQuat,
    ) -> Result<Motion, MotionError> {
        let frames = self
            .frames
            .iter()
            .enumerate()
            .map(|(t, f)| {
                let mut f = *f;
                for (j, r) in f.rotations.iter_mut().enumerate().skip(1) {
                    *r *= offset(t, j);
                }
                f
            })
            .collect();
        Motion::new(self.fps, self.skeleton, frames)
    }

    /// The motion with the root moved by `delta` in every frame.
    pub fn translated(&self, delta: DVec3) -> Motion {
        let mut out = self.clone();
        for f in &mut out.frames {
            f.root += delta;
        }
        out
    }

    /// The motion turned by `angle` radians about the vertical axis through the origin.
    pub fn rotated_y(&self, angle: f64) -> Motion {
        let r = DQuat::from_rotation_y(angle);
        let mut out = self.clone();
        for f in &mut out.frames {
            f.root = r * f.root;
            f.rotations[0] = (r * f.rotations[0]).normalize();
        }
        if let Some(l) = &mut out.looping {
            l.advance = r * l.advance;
        }
        out
    }

    /// Frames where a joint turns more than `min_degrees` away from the frame before and
    /// again to the frame after, while those two frames lie within half the smaller turn
    /// of each other: a capture glitch (another solution held for a frame) rather than a
    /// fast motion, which goes on turning the same way. Joint 0 is the root orientation.
    pub fn pops(&self, min_degrees: f64) -> Vec<Pop> {
        let mut pops = Vec::new();
        for (k, w) in self.frames.windows(3).enumerate() {
            for j in 0..JOINT_COUNT {
                let [a, b, c] = [w[0].rotations[j], w[1].rotations[j], w[2].rotations[j]];
                let degrees = [
                    a.angle_between(b).to_degrees(),
                    b.angle_between(c).to_degrees(),
                ];
                let smaller = degrees[0].min(degrees[1]);
                if smaller > min_degrees && a.angle_between(c).to_degrees() < 0.5 * smaller {
                    pops.push(Pop {
                        frame: k + 1,
                        joint: j,
                        degrees,
                    });
                }
            }
        }
        pops
    }

    /// The motion with `pops` (of [`pops`](Self::pops)) mended: each joint's rotation on its
    /// frame becomes the halfway slerp of its rotations on the frames either side.
    pub fn without_pops(&self, pops: &[Pop]) -> Motion {
        let mut out = self.clone();
        // Only pops inside the clip: the frames either side must exist.
        let inside = |p: &&Pop| p.frame > 0 && p.frame + 1 < self.len() && p.joint < JOINT_COUNT;
        for p in pops.iter().filter(inside) {
            let (a, b) = (
                self.frames[p.frame - 1].rotations[p.joint],
                self.frames[p.frame + 1].rotations[p.joint],
            );
            out.frames[p.frame].rotations[p.joint] = a.slerp(b, 0.5);
        }
        out
    }

    /// Total horizontal distance travelled by the root (sum of per-frame steps), metres.
    pub fn root_travel(&self) -> f64 {
        self.frames
            .windows(2)
            .map(|w| {
                let d = w[1].root - w[0].root;
                (d.x * d.x + d.z * d.z).sqrt()
            })
            .sum()
    }

    /// Finds the best wrap point for a loop: frames `start < end` with `end - start` at
    /// least `min_period` seconds whose root-relative poses and velocities match best.
    /// Returns `(start, end, mean joint mismatch in metres)`, or `None` if the clip is too
    /// short for the period.
    pub fn find_loop(&self, min_period: f64) -> Option<(usize, usize, f64)> {
        let min_frames = (min_period * self.fps).ceil().max(2.0) as usize;
        if self.len() < min_frames + 2 {
            return None;
        }
        let desc: Vec<[DVec3; JOINT_COUNT]> =
            (0..self.len()).map(|i| self.root_relative(i)).collect();
        // Velocity in the same heading-free frame, so direction of travel does not matter.
        let vel = |i: usize| -> [DVec3; JOINT_COUNT] {
            let a = &desc[i.saturating_sub(1)];
            let b = &desc[(i + 1).min(self.len() - 1)];
            let mut v = [DVec3::ZERO; JOINT_COUNT];
            for j in 0..JOINT_COUNT {
                v[j] = (b[j] - a[j]) * (self.fps / 2.0);
            }
            v
        };
        // Only consider starts in the first half so the loop keeps most of the clip.
        let last_start = (self.len() - 1 - min_frames).min(self.len() / 2);
        let mut best: Option<(usize, usize, f64, f64)> = None;
        for s in 1..=last_start.max(1) {
            let vs = vel(s);
            for e in (s + min_frames)..self.len() - 1 {
                let mut pos_err = 0.0;
                let mut vel_err = 0.0;
                for j in 0..JOINT_COUNT {
                    pos_err += desc[s][j].distance(desc[e][j]);
                }
                let ve = vel(e);
                for j in 0..JOINT_COUNT {
                    vel_err += vs[j].distance(ve[j]);
                }
                pos_err /= JOINT_COUNT as f64;
                vel_err /= JOINT_COUNT as f64;
                // Prefer long loops slightly, so a clean long cycle beats a short one.
                // Velocity mismatch counts as the position error it makes over one frame.
                let cost = pos_err + vel_err / self.fps - 1e-4 * (e - s) as f64 / self.fps;
                if best.is_none_or(|b| cost < b.3) {
                    best = Some((s, e, pos_err, cost));
                }
            }
        }
        best.map(|(s, e, err, _)| (s, e, err))
    }

    /// The clip turned into a seamless loop: trimmed at the best wrap found by
    /// [`Motion::find_loop`] and the remaining mismatch blended away over the last
    /// `blend_frames` frames. Errors if the clip does not allow a loop within
    /// `max_seam_error`.
    pub fn make_loop(&self, options: &LoopOptions) -> Result<Motion, MotionError> {
        let (start, end, err) = self
            .find_loop(options.min_period)
            .ok_or(MotionError::NoLoop(format!(
                "the clip ({:.2} s) is shorter than the minimum period of {:.2} s",
                self.duration(),
                options.min_period
            )))?;
        if err > options.max_seam_error {
            return Err(MotionError::NoLoop(format!(
                "best wrap (frames {start}..{end}) leaves a mean joint mismatch of {:.1} cm, \
                 above the {:.1} cm allowed",
                err * 100.0,
                options.max_seam_error * 100.0
            )));
        }
        Ok(self.looped(start, end, err, options.blend_frames))
    }

    /// The whole clip as a loop, for a clip not made into one that is played over and over:
    /// its last frame stands for the first frame of the next cycle, placed by the clip's own
    /// turn and travel from its first frame to its last, and the mismatch there is blended
    /// away over the `blend_frames` frames before it, as
    /// [`make_loop`](Self::make_loop) does at the wrap it finds. Playing on past the end
    /// then neither snaps back to the first pose nor, with the root followed, to the first
    /// place. A clip that already loops, or has fewer than three frames, is returned as it
    /// is.
    pub fn as_loop(&self, blend_frames: usize) -> Motion {
        let n = self.len();
        if self.looping.is_some() || n < 3 {
            return self.clone();
        }
        let (first, last) = (self.root_relative(0), self.root_relative(n - 1));
        let err = first
            .iter()
            .zip(&last)
            .map(|(a, b)| a.distance(*b))
            .sum::<f64>()
            / JOINT_COUNT as f64;
        self.looped(0, n - 1, err, blend_frames)
    }

    /// Frames `start..end` as a loop whose next cycle begins where frame `end` is, the
    /// mismatch (`seam_error`, metres) blended away over the last `blend_frames` frames.
    fn looped(&self, start: usize, end: usize, seam_error: f64, blend_frames: usize) -> Motion {
        let a = self.frames[start];
        let b = self.frames[end];
        let turn = heading(b.rotations[0]) - heading(a.rotations[0]);
        let r = DQuat::from_rotation_y(turn);
        let mut advance = b.root - r * a.root;
        advance.y = 0.0;
        let info = LoopInfo {
            turn,
            advance,
            seam_error,
        };
        let mut frames = self.frames[start..end].to_vec();
        // What frame `end` should be for a seamless wrap, versus what it is.
        let target = info.apply(&a, 1);
        let n = frames.len();
        let blend = blend_frames.min(n.saturating_sub(1));
        for k in 0..blend {
            let idx = n - blend + k;
            let w = (k + 1) as f64 / (blend + 1) as f64;
            let f = &mut frames[idx];
            for j in 0..JOINT_COUNT {
                let delta = target.rotations[j] * b.rotations[j].inverse();
                f.rotations[j] = (slerp(DQuat::IDENTITY, delta, w) * f.rotations[j]).normalize();
            }
            f.root += (target.root - b.root) * w;
        }
        Motion {
            frames,
            looping: Some(info),
            ..self.clone()
        }
    }

    /// Joint positions relative to the pelvis, with the pelvis heading removed.
    fn root_relative(&self, i: usize) -> [DVec3; JOINT_COUNT] {
        let f = &self.frames[i];
        let pose = self.skeleton.forward_kinematics(f);
        let unturn = DQuat::from_rotation_y(-heading(f.rotations[0]));
        let mut out = [DVec3::ZERO; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            let mut p = pose.positions[j] - f.root;
            if j == Joint::Pelvis.index() {
                p.y = f.root.y;
            }
            out[j] = unturn * p;
        }
        out
    }
}
