//! Dangling parts (tails, ponytails): chains of rig bones that swing on damped angular
//! springs behind the bones they hang from, driven by the world motion of their pivots.
//!
//! A chain of dangling bones (a tail: bones whose driver is [`Driver::Dangle`], hanging from
//! a bone that is not) swings as one spring. Its far end, at distance `L` from the chain's
//! pivot along the rest direction `d`, carries the displacement `u` from where it would be
//! were the chain rigid on the bone it hangs from, in that bone's frame `R` and across `d`.
//! The rigid end accelerates with `a` (world); in the moving frame the end feels the
//! opposite, so
//!
//! `u'' = -w^2 u - 2 z w u' - P R^T a`,
//!
//! with `P` dropping the part along `d` (a tail turns, it does not stretch), integrated with
//! semi-implicit Euler in sub-steps as the soft tissue is ([`soft`](super::soft)). The chain
//! then bends towards `u` by `m tanh(|u| / (L m))` in all (a smooth saturation at the
//! largest angle `m`), each of its bones turning by an equal share about the same axis, so it
//! curls into an arc. The rigid end does not depend on the swing, so each chain is one
//! linear damped oscillator under a given forcing: stable wherever the sub-step is, bounded
//! for any damping. (Springs per bone, each driven by its parent's swing, were tried first:
//! with equal frequencies every bone drives the next at resonance and the chain rings up.)
//! Gravity and the frame's own fictitious forces are left out, as for the tissue: a body at
//! rest keeps its rest shape exactly, and the swing is what its motion excites. Unlike the
//! tissue, nothing here is visible in a single frame's pose: the tail's bend is a function of
//! the pivot's past motion alone, which a temporal model can learn and a per-frame one
//! cannot.

use glam::{DQuat, DVec3};

use super::SynthError;
use super::body::{Driver, Rig, RigPose};
use crate::motion::Frame;

/// Spring parameters of every dangling bone.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DangleParams {
    /// Natural frequency of the swing, Hz.
    pub hz: f64,
    /// Damping ratio (1 is critical: no overshoot).
    pub damping: f64,
    /// Largest turn of a bone from its rigid direction, degrees (smooth saturation).
    pub max_angle_deg: f64,
    /// Integration sub-steps per frame.
    pub substeps: usize,
}

impl Default for DangleParams {
    /// A tail that swings twice a second and rings on for about half a second (its decay
    /// time `1 / (z w)`) once the body stops: on the CMU clips its far end lags its rigid
    /// place by up to 17 cm in the median sequence.
    fn default() -> Self {
        DangleParams {
            hz: 2.0,
            damping: 0.15,
            max_angle_deg: 70.0,
            substeps: 4,
        }
    }
}

impl DangleParams {
    /// Checks the springs can be simulated at `fps`: a positive frequency, damping not
    /// negative, an angle in `(0, 180)`, at least one sub-step, and the semi-implicit Euler
    /// sub-step stable. The error names the offending field.
    pub fn check(&self, fps: f64) -> Result<(), SynthError> {
        let invalid = |what: String| Err(SynthError::InvalidOption(what));
        if !(self.hz.is_finite() && self.hz > 0.0) {
            return invalid(format!(
                "dangling-part hz = {} must be a positive frequency",
                self.hz
            ));
        }
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return invalid(format!(
                "dangling-part damping = {} must be finite and not negative",
                self.damping
            ));
        }
        if !(self.max_angle_deg > 0.0 && self.max_angle_deg < 180.0) {
            return invalid(format!(
                "dangling-part max_angle_deg = {} must lie between 0 and 180",
                self.max_angle_deg
            ));
        }
        if self.substeps == 0 {
            return invalid("dangling-part substeps must be at least 1".into());
        }
        if !(fps.is_finite() && fps > 0.0) {
            return invalid(format!("frame rate {fps} must be positive"));
        }
        // The sub-step `v += (-w^2 u - 2 z w v - a) h; u += v h` is stable iff
        // (w h)^2 + 4 z (w h) < 4.
        let x = self.omega() / (fps * self.substeps as f64);
        if x * x + 4.0 * self.damping * x >= 4.0 {
            return invalid(format!(
                "dangling-part hz = {} is too stiff for {} sub-steps at {fps} fps: the swing \
                 would ring up without bound",
                self.hz, self.substeps
            ));
        }
        Ok(())
    }

    /// Angular frequency, rad/s.
    pub fn omega(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.hz
    }
}

/// One chain of dangling bones and its spring.
#[derive(Debug, Clone)]
struct Chain {
    /// Its bones, parents first (each the parent of the next).
    bones: Vec<usize>,
    /// The bone it hangs from.
    anchor: usize,
    /// Rest vector from the chain's pivot to its far end.
    reach: DVec3,
    /// Displacement of the far end, in the anchor's frame.
    u: DVec3,
    /// Its velocity.
    v: DVec3,
    /// The rigid far end at the last two frames (world).
    previous: [DVec3; 2],
}

/// The swing state of a rig's dangling bones over a sequence.
#[derive(Debug, Clone)]
pub struct Dangle {
    params: DangleParams,
    chains: Vec<Chain>,
    /// Local rotation of every rig bone: the swing of the dangling ones, identity elsewhere.
    locals: Vec<DQuat>,
    /// Whether the chains' past frames are set.
    started: bool,
}

impl Dangle {
    /// The swing of `rig`'s bones driven by [`Driver::Dangle`], at rest. A rig without any
    /// gives an empty one ([`is_empty`](Self::is_empty)), which poses as [`Rig::pose`]. A
    /// dangling bone with several dangling children continues its chain through the first.
    pub fn new(rig: &Rig, params: DangleParams) -> Dangle {
        let dangling = |b: usize| rig.bones[b].driver == Driver::Dangle;
        let mut chains = Vec::new();
        for (b, bone) in rig.bones.iter().enumerate() {
            let Some(anchor) = bone.parent else { continue };
            if !dangling(b) || dangling(anchor) {
                continue;
            }
            let mut bones = vec![b];
            while let Some(next) = (0..rig.len())
                .find(|&c| rig.bones[c].parent == bones.last().copied() && dangling(c))
            {
                bones.push(next);
            }
            let far = rig.bones[*bones.last().expect("one bone at least")].tail;
            let reach = far - bone.head;
            if reach.length() > 1e-9 {
                chains.push(Chain {
                    bones,
                    anchor,
                    reach,
                    u: DVec3::ZERO,
                    v: DVec3::ZERO,
                    previous: [DVec3::ZERO; 2],
                });
            }
        }
        Dangle {
            params,
            chains,
            locals: vec![DQuat::IDENTITY; rig.len()],
            started: false,
        }
    }

    /// Whether the rig has no dangling bone.
    pub fn is_empty(&self) -> bool {
        self.chains.is_empty()
    }

    /// The dangling bones that swing, chain after chain, parents first.
    pub fn bones(&self) -> impl Iterator<Item = usize> + '_ {
        self.chains.iter().flat_map(|c| c.bones.iter().copied())
    }

    /// The rigid far end of `chain` in `pose` (world), and its anchor's orientation.
    fn rigid_end(pose: &RigPose, chain: &Chain) -> (DVec3, DQuat) {
        let r = pose.rotations[chain.anchor];
        (pose.heads[chain.bones[0]] + r * chain.reach, r)
    }

    /// Starts the swing at rest at the first frame, the body taken to have moved on at its
    /// first velocity before it (as the soft tissue starts), so a clip that starts in motion
    /// does not kick the tail. `first` and `second` are the clip's first two frames with
    /// their pelvis positions.
    pub fn start(&mut self, rig: &Rig, first: (&Frame, DVec3), second: (&Frame, DVec3)) {
        self.locals.fill(DQuat::IDENTITY);
        let p0 = rig.pose(first.0, first.1);
        let p1 = rig.pose(second.0, second.1);
        for chain in &mut self.chains {
            let x0 = Self::rigid_end(&p0, chain).0;
            let x1 = Self::rigid_end(&p1, chain).0;
            // The frame before the first is one velocity back, and the one before that two;
            // the first step's acceleration is then exactly zero.
            chain.previous = [x0 - (x1 - x0), x0 - (x1 - x0) * 2.0];
            chain.u = DVec3::ZERO;
            chain.v = DVec3::ZERO;
        }
        self.started = true;
    }

    /// Advances the swing by one frame of `dt` seconds to `frame` with the pelvis at `root`,
    /// and returns the rig's pose with the dangling bones turned. [`start`](Self::start)
    /// sets the state before the first frame (without it the first frame starts at rest).
    pub fn step(&mut self, rig: &Rig, frame: &Frame, root: DVec3, dt: f64) -> RigPose {
        if !self.started {
            self.start(rig, (frame, root), (frame, root));
        }
        let rigid = rig.pose(frame, root);
        let steps = self.params.substeps.max(1);
        let h = dt / steps as f64;
        let (w, z) = (self.params.omega(), self.params.damping);
        let max_angle = self.params.max_angle_deg.to_radians();
        for chain in &mut self.chains {
            let (end, r) = Self::rigid_end(&rigid, chain);
            let [last, before] = chain.previous;
            let a = (end - last * 2.0 + before) / (dt * dt);
            chain.previous = [end, last];
            let length = chain.reach.length();
            let axis = chain.reach / length;
            let across = |x: DVec3| x - axis * axis.dot(x);
            let a = across(r.inverse() * a);
            let (mut u, mut v) = (chain.u, chain.v);
            for _ in 0..steps {
                v += (-(w * w) * u - 2.0 * z * w * v - a) * h;
                u += v * h;
            }
            (chain.u, chain.v) = (across(u), across(v));
            let reach = chain.u.length();
            let turn = if reach > 1e-12 {
                let angle = max_angle * (reach / length / max_angle).tanh();
                let turn_axis = axis.cross(chain.u / reach).normalize();
                DQuat::from_axis_angle(turn_axis, angle / chain.bones.len() as f64)
            } else {
                DQuat::IDENTITY
            };
            for &b in &chain.bones {
                // Each bone's frame is its parent's turned by the same axis, which the turn
                // leaves fixed: the same local turn bends every bone alike.
                self.locals[b] = turn;
            }
        }
        rig.pose_with(frame, root, &self.locals)
    }

    /// How far each chain's far end is displaced from its rigid place, metres (before the
    /// saturation).
    pub fn displacements(&self) -> impl Iterator<Item = f64> + '_ {
        self.chains.iter().map(|c| c.u.length())
    }
}
