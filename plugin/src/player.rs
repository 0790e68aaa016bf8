//! The stick-figure motion source: a clip player that animators reference.

use crate::assets::MotionClip;
use bevy::prelude::*;
use trj::motion::features::RootTransform;
use trj::motion::{Frame, Motion, Pose, Skeleton};

/// Plays a [`MotionClip`]: the stick figure every [`crate::TemporalJacobianAnimator`] that
/// names this entity as its `source` follows.
///
/// `time` runs on without wrapping while looping, so a character can tell a loop from a
/// seek; [`MotionPlayer::clip_time`] is the time within the clip.
#[derive(Component, Reflect, Clone, Debug)]
#[reflect(Component, Default)]
pub struct MotionPlayer {
    /// The clip.
    pub clip: Handle<MotionClip>,
    /// Playhead in seconds since the clip's start (not wrapped when looping).
    pub time: f64,
    /// Playback rate (1 = real time; negative is clamped to 0).
    pub speed: f64,
    /// Play on past the end: the clip as a seamless loop ([`MotionClip::timeline`]), which
    /// carries the root's travel and turn on from cycle to cycle.
    pub looping: bool,
    /// Hold the playhead.
    pub paused: bool,
}

impl Default for MotionPlayer {
    fn default() -> Self {
        Self {
            clip: Handle::default(),
            time: 0.0,
            speed: 1.0,
            looping: true,
            paused: false,
        }
    }
}

impl MotionPlayer {
    /// A looping player of `clip` from its start.
    pub fn new(clip: Handle<MotionClip>) -> Self {
        Self { clip, ..default() }
    }

    /// Switches to another clip from its start.
    pub fn switch(&mut self, clip: Handle<MotionClip>) {
        self.clip = clip;
        self.time = 0.0;
    }

    /// The playhead within the clip (wrapped when looping), seconds.
    pub fn clip_time(&self, motion: &Motion) -> f64 {
        let d = motion.duration();
        if self.looping && d > 0.0 {
            self.time.rem_euclid(d)
        } else {
            self.time.clamp(0.0, d)
        }
    }

    /// The playhead as a (fractional) frame number of the unwrapped timeline.
    pub fn frame_position(&self, motion: &Motion) -> f64 {
        self.time.max(0.0) * motion.fps()
    }
}

/// Frame `k` of the unwrapped timeline of a player of `motion` (what
/// [`MotionClip::timeline`] gives it): wrapped (with the root's per-cycle travel for loopable
/// clips) when looping, clamped to the last frame otherwise.
pub fn timeline_frame(motion: &Motion, looping: bool, k: u64) -> Frame {
    let n = motion.len() as u64;
    match (looping, motion.looping()) {
        (true, Some(_)) => motion.sample(k as f64 / motion.fps()),
        (true, None) => motion.frames()[(k % n) as usize],
        (false, _) => motion.frames()[k.min(n - 1) as usize],
    }
}

/// What of the clip's root motion a character follows.
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RootMotion {
    /// Travel, bob and turns, scaled to the character's height; the clip's first frame is
    /// placed at the character's origin.
    #[default]
    Full,
    /// Bob and turns, but no horizontal travel: the character stays where it was placed.
    InPlace,
    /// The body's pose only, facing the character's front, feet where they were.
    Off,
}

impl RootMotion {
    /// The root transform of `frame` for a body `height` metres tall (the canonical frame's
    /// units), relative to the timeline's first frame `start`.
    pub fn transform(
        self,
        motion: &Motion,
        frame: &Frame,
        start: &Frame,
        height: f64,
    ) -> Option<RootTransform> {
        self.transform_on(motion.skeleton(), frame, start, height)
    }

    /// [`transform`](Self::transform) of a frame of the stick figure `skeleton` (a live
    /// source has a skeleton and no motion).
    pub fn transform_on(
        self,
        skeleton: &Skeleton,
        frame: &Frame,
        start: &Frame,
        height: f64,
    ) -> Option<RootTransform> {
        let s = height / skeleton.height();
        let rest = skeleton.rest_root() * s;
        let mut translation = frame.root * s;
        let origin = start.root * s;
        translation.x -= origin.x;
        translation.z -= origin.z;
        match self {
            RootMotion::Full => {}
            RootMotion::InPlace => {
                translation.x = 0.0;
                translation.z = 0.0;
            }
            RootMotion::Off => return None,
        }
        translation.x += rest.x;
        translation.z += rest.z;
        Some(RootTransform {
            translation,
            orientation: frame.rotations[0],
            rest_translation: rest,
        })
    }
}

/// Advances every unpaused player by the frame's virtual time.
pub fn advance_players(
    time: Res<Time>,
    clips: Res<Assets<MotionClip>>,
    mut players: Query<&mut MotionPlayer>,
) {
    let dt = time.delta_secs_f64();
    for mut player in &mut players {
        if player.paused || dt == 0.0 {
            continue;
        }
        let step = dt * player.speed.max(0.0);
        let Some(clip) = clips.get(&player.clip) else {
            continue;
        };
        let end = clip.motion().duration();
        let next = player.time + step;
        player.time = if player.looping { next } else { next.min(end) };
    }
}

/// World-space joints of a player's current frame (for drawing the stick figure), in metres
/// with the clip's first frame at the origin horizontally.
pub fn stick_figure_pose(player: &MotionPlayer, clip: &MotionClip) -> Pose {
    let motion = clip.timeline(player.looping);
    let x = player.frame_position(motion);
    let k = x.floor() as u64;
    let a = timeline_frame(motion, player.looping, k);
    let b = timeline_frame(motion, player.looping, k + 1);
    let mut frame = a.interpolate(&b, x - k as f64);
    let start = motion.frames()[0].root;
    frame.root.x -= start.x;
    frame.root.z -= start.z;
    motion.skeleton().forward_kinematics(&frame)
}
