//! A body driven by a motion: the ground truth of one (body, clip) pair, its safetensors
//! file, and its Jacobians.
//!
//! The body is posed in the world (root motion included, so soft tissue feels jumps and
//! landings), then brought back in place: `p = q0^-1 (x - root) + rest_root`, with `q0` the
//! root orientation and `root` the pelvis position on this body: the body's rest pelvis
//! plus the motion's pelvis displacement from its own rest, scaled by the ratio of pelvis
//! heights (so strides and jumps fit the legs). The networks see `p`; the world is
//! `q0 (p - rest_root) + root` again.

use std::collections::HashMap;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::body::{BETA_LEN, Beta, Body, Rig};
use super::dangle::{Dangle, DangleParams};
use super::skin::SkinWeights;
use super::soft::{SoftParams, SoftTissue};
use super::{FORMAT_VERSION, SynthError, skin};
use crate::mesh::{Components, TriMesh};
use crate::motion::features::{self, RootTransform, RotationEncoding};
use crate::motion::skeleton::JOINT_COUNT;
use crate::motion::{Frame, Motion};
use crate::spatial::jacobians::JacobianOperator;
use crate::spatial::poisson::PoissonSolver;

/// Length of one frame's pose features (Euler angles of joints 1..22).
pub const POSE_FEATURES: usize = 3 * (JOINT_COUNT - 1);

/// Options of [`Sequence::simulate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceOptions {
    /// Soft-tissue spring parameters.
    pub soft: SoftParams,
    /// Whether to add soft tissue at all (off gives plain skinning).
    pub soft_tissue: bool,
    /// Swing the rig's dangling bones (a tail) on these springs; `None` keeps them rigid.
    pub dangle: Option<DangleParams>,
}

impl Default for SequenceOptions {
    fn default() -> Self {
        SequenceOptions {
            soft: SoftParams::default(),
            soft_tissue: true,
            dangle: None,
        }
    }
}

/// Names of a sequence in its dataset.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SequenceIds {
    /// Body id, e.g. `body_003`.
    pub body: String,
    /// Clip id, e.g. `cmu_09_01_run_mb`.
    pub clip: String,
    /// Motion category, e.g. `run`.
    pub category: String,
    /// Split name (`train`, `test`, `test_variant`).
    pub split: String,
}

/// What [`Sequence::drive`] moves: a rest mesh skinned to a rig whose bones `0..22` are the
/// stick joints. [`Body::driven`] and
/// [`RiggedCharacter::driven`](super::RiggedCharacter::driven) make one.
#[derive(Debug, Clone, Copy)]
pub struct Driven<'a> {
    /// The rest mesh (the stick figure's T-pose).
    pub mesh: &'a TriMesh,
    /// The rig.
    pub rig: &'a Rig,
    /// Skinning weights over the rig's bones.
    pub weights: &'a SkinWeights,
    /// Softness per vertex and the overall scale of the soft tissue; `None` for none.
    pub softness: Option<(&'a [f64], f64)>,
    /// Variant name stored with the sequence (`human`, `four_arms`, `rigged`, ...).
    pub variant: &'a str,
    /// Height of the rest mesh, metres.
    pub height: f64,
    /// Shape parameters stored with the sequence.
    pub beta: Beta,
}

impl Body {
    /// The body as [`Sequence::drive`] moves it.
    pub fn driven(&self) -> Driven<'_> {
        Driven {
            mesh: &self.mesh,
            rig: &self.rig,
            weights: &self.weights,
            softness: Some((&self.softness, self.softness_scale())),
            variant: self.variant.name(),
            height: self.height(),
            beta: self.beta,
        }
    }
}

/// Ground truth of one body driven by one clip. Positions are frame-major flat arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// Names in the dataset.
    pub ids: SequenceIds,
    /// Body variant name (`human`, `four_arms`, ...).
    pub variant: String,
    /// Frames per second.
    pub fps: f64,
    /// Body height, metres.
    pub height: f64,
    /// Rest vertices `[V]`.
    pub rest_positions: Vec<[f32; 3]>,
    /// Triangles `[F]`.
    pub faces: Vec<[u32; 3]>,
    /// In-place vertices per frame `[T * V]`.
    pub positions: Vec<[f32; 3]>,
    /// In-place stick-figure joints per frame `[T * 22]`.
    pub joint_positions: Vec<[f32; 3]>,
    /// Rest stick figure `[22]`.
    pub rest_joints: Vec<[f32; 3]>,
    /// Root orientation then local joint rotations per frame, `(x, y, z, w)`, `[T * 22]`.
    pub joint_rotations: Vec<[f32; 4]>,
    /// Pose features `M_t` per frame `[T * 63]`.
    pub pose_features: Vec<f32>,
    /// Pelvis world position per frame `[T]`.
    pub root_translation: Vec<[f32; 3]>,
    /// Pelvis world orientation per frame `[T]`, `(x, y, z, w)`.
    pub root_orientation: Vec<[f32; 4]>,
    /// Rest pelvis: the pivot of the root transform.
    pub rest_root: [f32; 3],
    /// Shape parameters in their own units.
    pub beta: [f32; BETA_LEN],
    /// Shape parameters mapped to `[-1, 1]`.
    pub beta_normalized: [f32; BETA_LEN],
    /// Largest soft-tissue offset over the sequence, metres (not stored in the file).
    pub max_soft_offset: f64,
    /// How much each vertex belongs to a part that swings on its own (its skin weight on
    /// dangling bones, `[V]` in `[0, 1]`); empty when the sequence has none.
    pub dynamic: Vec<f32>,
    /// Largest displacement of a swinging chain's far end from its rigid place over the
    /// sequence, before the saturation, metres (not stored in the file; 0 without dangling
    /// parts).
    pub max_swing: f64,
}

fn f3(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn q4(q: DQuat) -> [f32; 4] {
    [q.x as f32, q.y as f32, q.z as f32, q.w as f32]
}

fn d3(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

impl Sequence {
    /// Drives `body` with `motion`. The motion's frames are used as they are (resample it to
    /// 30 fps first for the canonical rate).
    pub fn simulate(
        body: &Body,
        motion: &Motion,
        ids: SequenceIds,
        options: &SequenceOptions,
    ) -> Result<Sequence, SynthError> {
        Self::drive(&body.driven(), motion, ids, options)
    }

    /// Drives any skinned rest mesh with `motion` (what [`simulate`](Self::simulate) does
    /// for a generated body). Soft tissue needs `body.softness` and `options.soft_tissue`.
    pub fn drive(
        body: &Driven<'_>,
        motion: &Motion,
        ids: SequenceIds,
        options: &SequenceOptions,
    ) -> Result<Sequence, SynthError> {
        let frames = motion.frames();
        let t_count = frames.len();
        let dt = 1.0 / motion.fps();
        let rig = body.rig;
        if rig.len() < JOINT_COUNT || body.weights.influences.len() != body.mesh.positions.len() {
            return Err(SynthError::InvalidOption(format!(
                "a rig of {} bones and weights for {} vertices cannot drive a mesh of {}",
                rig.len(),
                body.weights.influences.len(),
                body.mesh.positions.len()
            )));
        }
        if body
            .softness
            .is_some_and(|(s, _)| s.len() != body.mesh.positions.len())
        {
            return Err(SynthError::InvalidOption(
                "the softness map does not match the mesh".into(),
            ));
        }
        let rest_root = rig.rest_root();
        let motion_pelvis = motion.skeleton().rest_root().y;
        if motion_pelvis.is_nan() || motion_pelvis <= 0.0 {
            return Err(SynthError::InvalidOption(
                "the motion's skeleton has no pelvis height".into(),
            ));
        }
        let root_scale = rest_root.y / motion_pelvis;
        // The pelvis' displacement from the motion's rest, scaled: the rest pose maps to the
        // body's rest pelvis exactly.
        let motion_rest = motion.skeleton().rest_root();
        let body_root = |f: &Frame| rest_root + (f.root - motion_rest) * root_scale;
        let rest = &body.mesh.positions;
        let n = rest.len();
        let skinned = |f: &Frame| {
            let pose = rig.pose(f, body_root(f));
            let x = skin::linear_blend(rest, body.weights, rig, &pose);
            (pose, x)
        };
        let soft_tissue = options.soft_tissue && body.softness.is_some();
        if soft_tissue {
            options.soft.check(motion.fps())?;
        }
        let (softness, scale) = body.softness.unwrap_or((&[], 0.0));
        let mut soft = SoftTissue::new(softness, scale, options.soft);
        let mut dangle = match options.dangle {
            Some(params) => {
                params.check(motion.fps())?;
                Some(Dangle::new(rig, params)).filter(|d| !d.is_empty())
            }
            None => None,
        };
        if let Some(d) = &mut dangle {
            let second = &frames[1.min(t_count - 1)];
            d.start(
                rig,
                (&frames[0], body_root(&frames[0])),
                (second, body_root(second)),
            );
        }
        let dynamic: Vec<f32> = match &dangle {
            Some(d) => (0..n)
                .map(|i| {
                    let w: f64 = d.bones().map(|b| body.weights.weight(i, b)).sum();
                    w.clamp(0.0, 1.0) as f32
                })
                .collect(),
            None => Vec::new(),
        };
        let mut max_swing = 0.0f64;

        let mut positions = Vec::with_capacity(t_count * n);
        let mut joint_positions = Vec::with_capacity(t_count * JOINT_COUNT);
        let mut joint_rotations = Vec::with_capacity(t_count * JOINT_COUNT);
        let mut root_translation = Vec::with_capacity(t_count);
        let mut root_orientation = Vec::with_capacity(t_count);
        let mut max_soft_offset = 0.0f64;

        // Before the clip the body is taken to move on at its first velocity, so the
        // springs start in equilibrium instead of being kicked by a start-up jerk.
        let (_, x0) = skinned(&frames[0]);
        let (_, x1) = skinned(&frames[1.min(t_count - 1)]);
        // (Written with the velocity so a still start gives exactly zero acceleration.)
        let velocity: Vec<DVec3> = x0.iter().zip(&x1).map(|(a, b)| *b - *a).collect();
        let mut prev1: Vec<DVec3> = x0.iter().zip(&velocity).map(|(x, v)| *x - *v).collect();
        let mut prev2: Vec<DVec3> = x0
            .iter()
            .zip(&velocity)
            .map(|(x, v)| *x - *v * 2.0)
            .collect();
        let mut accel = vec![DVec3::ZERO; n];
        let mut offsets = Vec::with_capacity(n);
        for f in frames {
            let (pose, x) = match &mut dangle {
                Some(d) => {
                    let pose = d.step(rig, f, body_root(f), dt);
                    max_swing = d.displacements().fold(max_swing, f64::max);
                    let x = skin::linear_blend(rest, body.weights, rig, &pose);
                    (pose, x)
                }
                None => skinned(f),
            };
            let root = RootTransform {
                translation: body_root(f),
                orientation: f.rotations[0],
                rest_translation: rest_root,
            };
            if soft_tissue {
                for i in 0..n {
                    accel[i] = (x[i] - prev1[i] * 2.0 + prev2[i]) / (dt * dt);
                }
                let vertex_frames = skin::blended_rotations(body.weights, &pose);
                soft.step(&accel, &vertex_frames, dt, &mut offsets);
            } else {
                offsets.clear();
                offsets.resize(n, DVec3::ZERO);
            }
            for (xi, oi) in x.iter().zip(&offsets) {
                max_soft_offset = max_soft_offset.max(oi.length());
                positions.push(f3(root.unapply(*xi + *oi)));
            }
            for j in 0..JOINT_COUNT {
                joint_positions.push(f3(root.unapply(pose.heads[j])));
                joint_rotations.push(q4(f.rotations[j]));
            }
            root_translation.push(f3(root.translation));
            root_orientation.push(q4(root.orientation));
            prev2 = std::mem::replace(&mut prev1, x);
        }
        let beta = body.beta.to_array();
        let beta_n = body.beta.normalized();
        Ok(Sequence {
            ids,
            variant: body.variant.to_string(),
            fps: motion.fps(),
            height: body.height,
            rest_positions: rest.iter().map(|&p| f3(p)).collect(),
            faces: body.mesh.triangles.clone(),
            positions,
            joint_positions,
            rest_joints: rig.rest_joints().iter().map(|&p| f3(p)).collect(),
            joint_rotations,
            pose_features: features::motion_features(motion, RotationEncoding::Euler),
            root_translation,
            root_orientation,
            rest_root: f3(rest_root),
            beta: beta.map(|b| b as f32),
            beta_normalized: beta_n.map(|b| b as f32),
            max_soft_offset,
            dynamic,
            max_swing,
        })
    }

    /// A mesh sequence made elsewhere (a skinned export, a capture, another tool) as ground
    /// truth: `rest` in its rest pose facing +Z (the stick figure's T-pose), `frames` its
    /// vertices per frame in the world of `motion`, which moves it frame for frame at the
    /// motion's rate (extra motion frames past the last mesh frame are left out). The frames
    /// are brought in place with the motion's own root, `p = q0^-1 (x - root) + rest_root`,
    /// so the networks see them as they see the generated bodies. Shape parameters are
    /// unknown: the average body's at the rest mesh's height, as for a rigged character.
    pub fn from_mesh_frames(
        rest: &TriMesh,
        frames: &[Vec<DVec3>],
        motion: &Motion,
        ids: SequenceIds,
    ) -> Result<Sequence, SynthError> {
        let n = rest.positions.len();
        let bad = |what: String| Err(SynthError::InvalidOption(what));
        if frames.is_empty() {
            return bad("a mesh sequence needs at least one frame".into());
        }
        if motion.len() < frames.len() {
            return bad(format!(
                "the motion has {} frames at {} fps for {} mesh frames: a frame rate or a \
                 range that does not match",
                motion.len(),
                motion.fps(),
                frames.len()
            ));
        }
        rest.validate()
            .map_err(|e| SynthError::InvalidOption(format!("the rest mesh: {e}")))?;
        let finite = |p: &DVec3| p.is_finite();
        for (t, f) in frames.iter().enumerate() {
            if f.len() != n {
                return bad(format!(
                    "mesh frame {t} has {} vertices where the rest mesh has {n}",
                    f.len()
                ));
            }
            if !f.iter().all(finite) {
                return bad(format!(
                    "mesh frame {t} has a vertex that is not a finite number"
                ));
            }
        }
        let motion = motion.trim_frames(0, frames.len())?;
        let skeleton = motion.skeleton();
        let rest_root = skeleton.rest_root();
        let t_count = frames.len();
        let mut positions = Vec::with_capacity(t_count * n);
        let mut joint_positions = Vec::with_capacity(t_count * JOINT_COUNT);
        let mut joint_rotations = Vec::with_capacity(t_count * JOINT_COUNT);
        let mut root_translation = Vec::with_capacity(t_count);
        let mut root_orientation = Vec::with_capacity(t_count);
        for (f, x) in motion.frames().iter().zip(frames) {
            let root = RootTransform {
                translation: f.root,
                orientation: f.rotations[0],
                rest_translation: rest_root,
            };
            positions.extend(x.iter().map(|&xi| f3(root.unapply(xi))));
            let pose = skeleton.forward_kinematics(f);
            for j in 0..JOINT_COUNT {
                joint_positions.push(f3(root.unapply(pose.positions[j])));
                joint_rotations.push(q4(f.rotations[j]));
            }
            root_translation.push(f3(f.root));
            root_orientation.push(q4(root.orientation));
        }
        let (lo, hi) = crate::mesh::bounds(&rest.positions)
            .ok_or_else(|| SynthError::InvalidOption("the rest mesh has no vertex".into()))?;
        let height = hi.y - lo.y;
        let beta = Beta {
            height,
            ..Beta::default()
        };
        Ok(Sequence {
            ids,
            variant: "mesh".to_string(),
            fps: motion.fps(),
            height,
            rest_positions: rest.positions.iter().map(|&p| f3(p)).collect(),
            faces: rest.triangles.clone(),
            positions,
            joint_positions,
            rest_joints: skeleton.rest_positions().iter().map(|&p| f3(p)).collect(),
            joint_rotations,
            pose_features: features::motion_features(&motion, RotationEncoding::Euler),
            root_translation,
            root_orientation,
            rest_root: f3(rest_root),
            beta: beta.to_array().map(|b| b as f32),
            beta_normalized: beta.normalized().map(|b| b as f32),
            max_soft_offset: 0.0,
            dynamic: Vec::new(),
            max_swing: 0.0,
        })
    }

    /// Number of frames `T`.
    pub fn frames(&self) -> usize {
        self.root_translation.len()
    }

    /// Number of vertices `V`.
    pub fn vertex_count(&self) -> usize {
        self.rest_positions.len()
    }

    /// Number of faces `F`.
    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// In-place positions of frame `t` (`V` entries); empty past the end.
    pub fn frame_positions(&self, t: usize) -> &[[f32; 3]] {
        let n = self.vertex_count();
        self.positions.get(t * n..(t + 1) * n).unwrap_or(&[])
    }

    /// In-place positions of frame `t` in double precision.
    pub fn frame_positions_f64(&self, t: usize) -> Vec<DVec3> {
        self.frame_positions(t).iter().map(|&p| d3(p)).collect()
    }

    /// Rest positions in double precision.
    pub fn rest_positions_f64(&self) -> Vec<DVec3> {
        self.rest_positions.iter().map(|&p| d3(p)).collect()
    }

    /// The source motion's frame `t` (root orientation and local joint rotations as stored,
    /// f32; pelvis at the stored root translation); `None` past the end.
    pub fn motion_frame(&self, t: usize) -> Option<Frame> {
        let q = self
            .joint_rotations
            .get(t * JOINT_COUNT..(t + 1) * JOINT_COUNT)?;
        let root = self.root_translation.get(t)?;
        let mut rotations = [DQuat::IDENTITY; JOINT_COUNT];
        for (r, q) in rotations.iter_mut().zip(q) {
            *r = DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64).normalize();
        }
        Some(Frame {
            root: d3(*root),
            rotations,
        })
    }

    /// In-place stick-figure joints of frame `t`.
    pub fn frame_joints(&self, t: usize) -> &[[f32; 3]] {
        self.joint_positions
            .get(t * JOINT_COUNT..(t + 1) * JOINT_COUNT)
            .unwrap_or(&[])
    }

    /// Pose features `M_t` of frame `t`.
    pub fn frame_features(&self, t: usize) -> &[f32] {
        self.pose_features
            .get(t * POSE_FEATURES..(t + 1) * POSE_FEATURES)
            .unwrap_or(&[])
    }

    /// The root transform of frame `t` (clamped to the last frame).
    pub fn root_transform(&self, t: usize) -> RootTransform {
        let t = t.min(self.frames().saturating_sub(1));
        let q = self.root_orientation[t];
        RootTransform {
            translation: d3(self.root_translation[t]),
            orientation: DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64)
                .normalize(),
            rest_translation: d3(self.rest_root),
        }
    }

    /// World positions of frame `t` (the root transform applied to the in-place ones).
    pub fn world_positions(&self, t: usize) -> Vec<DVec3> {
        let root = self.root_transform(t);
        self.frame_positions(t)
            .iter()
            .map(|&p| root.apply(d3(p)))
            .collect()
    }

    /// The Jacobian operator of the rest mesh (build once, then call
    /// [`JacobianOperator::jacobians`] per frame).
    pub fn jacobian_operator(&self) -> JacobianOperator {
        JacobianOperator::new(&self.rest_positions_f64(), &self.faces)
    }

    /// Ground-truth Jacobians of frame `t` (`F` matrices), in place.
    pub fn jacobians(&self, t: usize) -> Vec<DMat3> {
        self.jacobian_operator()
            .jacobians(&self.frame_positions_f64(t))
    }

    /// Integrates the ground-truth Jacobians of `frames` back through the Poisson solve
    /// (centroid from the ground truth) and returns the largest vertex error, metres.
    pub fn poisson_error(&self, frames: &[usize]) -> Result<f64, SynthError> {
        let (solver, op) = self.poisson()?;
        let mut worst = 0.0f64;
        for &t in frames {
            if t >= self.frames() {
                return Err(SynthError::InvalidOption(format!(
                    "frame {t} is past the sequence's {} frames",
                    self.frames()
                )));
            }
            let x = self.frame_positions_f64(t);
            let solved = solver.solve(&op.jacobians(&x), solver.centroid(&x));
            for (a, b) in solved.iter().zip(&x) {
                worst = worst.max(a.distance(*b));
            }
        }
        Ok(worst)
    }

    /// The oracle of every frame ([`crate::learn::eval::OracleError`]): the ground-truth Jacobians
    /// through the Poisson solve and the placement of parts, against the ground truth.
    pub fn oracle(&self) -> Result<crate::learn::eval::OracleError, SynthError> {
        let (solver, op) = self.poisson()?;
        let frames = (0..self.frames()).map(|t| {
            let x = self.frame_positions_f64(t);
            (op.jacobians(&x), x)
        });
        Ok(crate::learn::eval::oracle_frames(&solver, frames))
    }

    /// The Poisson solver and the Jacobian operator of the rest mesh.
    fn poisson(&self) -> Result<(PoissonSolver, JacobianOperator), SynthError> {
        let rest = self.rest_positions_f64();
        let components = components(&rest, &self.faces);
        let solver = PoissonSolver::new(&rest, &self.faces, &components)
            .map_err(|e| SynthError::Solver(format!("Poisson: {e}")))?;
        Ok((solver, JacobianOperator::new(&rest, &self.faces)))
    }

    /// Writes the sequence as one safetensors file (format in the module docs of
    /// [`synth`](super)).
    pub fn save(&self, path: &Path) -> Result<(), SynthError> {
        let (t, n, f) = (self.frames(), self.vertex_count(), self.face_count());
        let flat3 = |v: &[[f32; 3]]| -> Vec<u8> {
            v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect()
        };
        let flat4 = |v: &[[f32; 4]]| -> Vec<u8> {
            v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect()
        };
        let flat = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let faces: Vec<u8> = self
            .faces
            .iter()
            .flatten()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let j = JOINT_COUNT;
        let mut buffers: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
            (
                "rest_positions",
                Dtype::F32,
                vec![n, 3],
                flat3(&self.rest_positions),
            ),
            ("faces", Dtype::U32, vec![f, 3], faces),
            (
                "positions",
                Dtype::F32,
                vec![t, n, 3],
                flat3(&self.positions),
            ),
            (
                "joint_positions",
                Dtype::F32,
                vec![t, j, 3],
                flat3(&self.joint_positions),
            ),
            (
                "rest_joints",
                Dtype::F32,
                vec![j, 3],
                flat3(&self.rest_joints),
            ),
            (
                "joint_rotations",
                Dtype::F32,
                vec![t, j, 4],
                flat4(&self.joint_rotations),
            ),
            (
                "pose_features",
                Dtype::F32,
                vec![t, POSE_FEATURES],
                flat(&self.pose_features),
            ),
            (
                "root_translation",
                Dtype::F32,
                vec![t, 3],
                flat3(&self.root_translation),
            ),
            (
                "root_orientation",
                Dtype::F32,
                vec![t, 4],
                flat4(&self.root_orientation),
            ),
            ("rest_root", Dtype::F32, vec![3], flat(&self.rest_root)),
            ("beta", Dtype::F32, vec![BETA_LEN], flat(&self.beta)),
            (
                "beta_normalized",
                Dtype::F32,
                vec![BETA_LEN],
                flat(&self.beta_normalized),
            ),
        ];
        // Written only when there are dangling parts, so files without them stay as they
        // were byte for byte.
        if !self.dynamic.is_empty() {
            buffers.push(("dynamic", Dtype::F32, vec![n], flat(&self.dynamic)));
        }
        let format_error = |detail: String| SynthError::Format {
            path: path.to_path_buf(),
            detail,
        };
        let mut views = Vec::with_capacity(buffers.len());
        for (name, dtype, shape, data) in &buffers {
            let view = TensorView::new(*dtype, shape.clone(), data)
                .map_err(|e| format_error(format!("tensor {name}: {e}")))?;
            views.push((name.to_string(), view));
        }
        let metadata: HashMap<String, String> = [
            ("format_version", FORMAT_VERSION.to_string()),
            ("body_id", self.ids.body.clone()),
            ("clip_id", self.ids.clip.clone()),
            ("category", self.ids.category.clone()),
            ("split", self.ids.split.clone()),
            ("variant", self.variant.clone()),
            ("fps", self.fps.to_string()),
            ("height", self.height.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        // Write to a temporary name and rename, so an interrupted build leaves no file
        // that looks complete.
        let mut bytes = safetensors::serialize(views, Some(metadata))
            .map_err(|e| format_error(e.to_string()))?;
        canonical_header(&mut bytes).map_err(format_error)?;
        let tmp = path.with_extension("safetensors.tmp");
        let io = |source| SynthError::Io {
            path: path.to_path_buf(),
            source,
        };
        std::fs::write(&tmp, &bytes).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads a sequence written by [`Sequence::save`], checking every tensor's dtype and
    /// shape.
    pub fn load(path: &Path) -> Result<Sequence, SynthError> {
        let bytes = std::fs::read(path).map_err(|source| SynthError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let err = |detail: String| SynthError::Format {
            path: path.to_path_buf(),
            detail,
        };
        let (_, meta) =
            SafeTensors::read_metadata(&bytes).map_err(|e| err(format!("not safetensors: {e}")))?;
        let tensors =
            SafeTensors::deserialize(&bytes).map_err(|e| err(format!("not safetensors: {e}")))?;
        let info = meta.metadata().clone().unwrap_or_default();
        let text = |k: &str| -> Result<String, SynthError> {
            info.get(k)
                .cloned()
                .ok_or_else(|| err(format!("metadata {k} missing")))
        };
        let version = text("format_version")?;
        if version != FORMAT_VERSION.to_string() {
            return Err(err(format!(
                "format version {version}, this build reads {FORMAT_VERSION}"
            )));
        }
        let number = |k: &str| -> Result<f64, SynthError> {
            text(k)?
                .parse::<f64>()
                .map_err(|_| err(format!("metadata {k} is not a number")))
        };
        let get = |name: &str, dtype: Dtype, shape: &[Option<usize>]| {
            let view = tensors
                .tensor(name)
                .map_err(|_| err(format!("tensor {name} missing")))?;
            if view.dtype() != dtype {
                return Err(err(format!(
                    "tensor {name} is {:?}, expected {dtype:?}",
                    view.dtype()
                )));
            }
            let ok = view.shape().len() == shape.len()
                && view
                    .shape()
                    .iter()
                    .zip(shape)
                    .all(|(a, b)| b.is_none_or(|b| b == *a));
            if !ok {
                return Err(err(format!(
                    "tensor {name} has shape {:?}, expected {shape:?}",
                    view.shape()
                )));
            }
            Ok((view.shape().to_vec(), view.data()))
        };
        let f32s = |d: &[u8]| -> Vec<f32> {
            d.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let v3 = |d: &[u8]| -> Vec<[f32; 3]> {
            f32s(d)
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        };
        let v4 = |d: &[u8]| -> Vec<[f32; 4]> {
            f32s(d)
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect()
        };
        let (shape, rest) = get("rest_positions", Dtype::F32, &[None, Some(3)])?;
        let n = shape[0];
        let (shape, faces) = get("faces", Dtype::U32, &[None, Some(3)])?;
        let f = shape[0];
        let (shape, positions) = get("positions", Dtype::F32, &[None, Some(n), Some(3)])?;
        let t = shape[0];
        let j = Some(JOINT_COUNT);
        let (_, joints) = get("joint_positions", Dtype::F32, &[Some(t), j, Some(3)])?;
        let (_, rest_joints) = get("rest_joints", Dtype::F32, &[j, Some(3)])?;
        let (_, rotations) = get("joint_rotations", Dtype::F32, &[Some(t), j, Some(4)])?;
        let (_, features) = get("pose_features", Dtype::F32, &[Some(t), Some(POSE_FEATURES)])?;
        let (_, root_t) = get("root_translation", Dtype::F32, &[Some(t), Some(3)])?;
        let (_, root_q) = get("root_orientation", Dtype::F32, &[Some(t), Some(4)])?;
        let (_, rest_root) = get("rest_root", Dtype::F32, &[Some(3)])?;
        let (_, beta) = get("beta", Dtype::F32, &[Some(BETA_LEN)])?;
        let (_, beta_n) = get("beta_normalized", Dtype::F32, &[Some(BETA_LEN)])?;
        let dynamic = match tensors.tensor("dynamic") {
            Ok(_) => f32s(get("dynamic", Dtype::F32, &[Some(n)])?.1),
            Err(_) => Vec::new(),
        };
        if dynamic.iter().any(|w| !(0.0..=1.0).contains(w)) {
            return Err(err("tensor dynamic holds a weight outside [0, 1]".into()));
        }
        let faces: Vec<[u32; 3]> = faces
            .chunks_exact(12)
            .map(|c| {
                [0, 1, 2].map(|k| {
                    u32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]])
                })
            })
            .collect();
        if faces.len() != f || faces.iter().flatten().any(|&i| i as usize >= n) {
            return Err(err("a face indexes past the vertices".into()));
        }
        let arr = |d: &[u8]| -> [f32; BETA_LEN] {
            let v = f32s(d);
            std::array::from_fn(|i| v[i])
        };
        let rr = f32s(rest_root);
        let seq = Sequence {
            ids: SequenceIds {
                body: text("body_id")?,
                clip: text("clip_id")?,
                category: text("category")?,
                split: text("split")?,
            },
            variant: text("variant")?,
            fps: number("fps")?,
            height: number("height")?,
            rest_positions: v3(rest),
            faces,
            positions: v3(positions),
            joint_positions: v3(joints),
            rest_joints: v3(rest_joints),
            joint_rotations: v4(rotations),
            pose_features: f32s(features),
            root_translation: v3(root_t),
            root_orientation: v4(root_q),
            rest_root: [rr[0], rr[1], rr[2]],
            beta: arr(beta),
            beta_normalized: arr(beta_n),
            max_soft_offset: f64::NAN,
            dynamic,
            max_swing: f64::NAN,
        };
        if seq.positions.iter().flatten().any(|x| !x.is_finite()) {
            return Err(err("positions hold a non-finite value".into()));
        }
        Ok(seq)
    }
}

/// Rewrites a safetensors header with its JSON keys sorted. The metadata arrives as a
/// `HashMap`, whose order changes from run to run; sorted, the same sequence gives the same
/// bytes. Reordering keeps the header's length, so the data offsets stay valid.
fn canonical_header(bytes: &mut [u8]) -> Result<(), String> {
    fn write(value: &serde_json::Value, out: &mut String) {
        match value {
            serde_json::Value::Object(map) => {
                let mut keys: Vec<&String> = map.keys().collect();
                keys.sort();
                out.push('{');
                for (k, key) in keys.into_iter().enumerate() {
                    if k > 0 {
                        out.push(',');
                    }
                    out.push_str(&serde_json::Value::String(key.clone()).to_string());
                    out.push(':');
                    write(&map[key], out);
                }
                out.push('}');
            }
            serde_json::Value::Array(items) => {
                out.push('[');
                for (k, item) in items.iter().enumerate() {
                    if k > 0 {
                        out.push(',');
                    }
                    write(item, out);
                }
                out.push(']');
            }
            other => out.push_str(&other.to_string()),
        }
    }
    let n = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as usize)
        .ok_or("file shorter than its header length")?;
    let header = bytes
        .get(8..8 + n)
        .ok_or("header past the end of the file")?;
    let text = std::str::from_utf8(header).map_err(|e| e.to_string())?;
    let json = text.trim_end_matches(' ');
    let value: serde_json::Value = serde_json::from_str(json).map_err(|e| e.to_string())?;
    let mut sorted = String::with_capacity(json.len());
    write(&value, &mut sorted);
    if sorted.len() != json.len() {
        return Err(format!(
            "canonical header is {} bytes, the original {}",
            sorted.len(),
            json.len()
        ));
    }
    bytes[8..8 + sorted.len()].copy_from_slice(sorted.as_bytes());
    Ok(())
}

/// Connected components of a triangle mesh, numbered by decreasing area (component 0 is
/// the main one), as the Poisson solver expects.
pub fn components(positions: &[DVec3], faces: &[[u32; 3]]) -> Components {
    let vertices = positions.len();
    let mut parent: Vec<u32> = (0..vertices as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for t in faces {
        let r0 = find(&mut parent, t[0]);
        for &i in &t[1..] {
            let r = find(&mut parent, i);
            parent[r as usize] = r0;
        }
    }
    let roots: Vec<u32> = (0..vertices as u32).map(|v| find(&mut parent, v)).collect();
    let mut ids: HashMap<u32, usize> = HashMap::new();
    for &r in &roots {
        let next = ids.len();
        ids.entry(r).or_insert(next);
    }
    let mut counts = vec![0.0f64; ids.len()];
    for (t, a) in faces
        .iter()
        .zip(crate::spatial::geometry::face_areas(positions, faces))
    {
        counts[ids[&roots[t[0] as usize]]] += a;
    }
    let mut order: Vec<usize> = (0..ids.len()).collect();
    order.sort_by(|&a, &b| counts[b].total_cmp(&counts[a]).then(a.cmp(&b)));
    let mut rank = vec![0u32; ids.len()];
    for (k, &c) in order.iter().enumerate() {
        rank[c] = k as u32;
    }
    Components {
        of_vertex: roots.iter().map(|r| rank[ids[r]]).collect(),
        areas: order.iter().map(|&c| counts[c]).collect(),
    }
}
