//! The inference API the engine uses (no Bevy here): prepare a character once, then produce
//! the next window of vertex positions from the next motion frames, carrying the residual
//! state. Training and evaluation run the same [`TrjModel::forward_window`].

use crate::mesh::Surface;
use crate::motion::{RestEstimate, RestPose, RootTransform};
use crate::nn::causal::CausalState;
use crate::nn::model::{CharacterGeometry, CharacterTensors, ModelError, TrjModel, WindowState};
use crate::runtime::proxy::Proxy;
use candle_core::Tensor;
use glam::DVec3;
use std::sync::Arc;

/// One animated character: its prepared geometry, the model's per-character tensors and the
/// state carried between windows.
#[derive(Debug, Clone)]
pub struct Animator {
    model: Arc<TrjModel>,
    geometry: CharacterGeometry,
    tensors: CharacterTensors,
    state: WindowState,
    causal: CausalState,
    rest_centroid: DVec3,
    rest_pose: RestPose,
    measured: RestEstimate,
    full: Option<Box<FullSurface>>,
}

/// The surface the caller gave, when the networks run on a proxy of it.
#[derive(Debug, Clone)]
struct FullSurface {
    surface: Surface,
    proxy: Proxy,
}

impl Animator {
    /// Prepares a surface (operators, factorisation, features): the expensive step, done once.
    /// The pose the mesh was modelled in is measured from its arms ([`RestPose::estimate`])
    /// and the networks read the mesh turned back to the T-pose
    /// ([`CharacterGeometry::set_rest_pose`]); [`set_rest_pose`](Self::set_rest_pose)
    /// overrides it. A pose that cannot be measured reads the mesh as it is, and
    /// [`rest_estimate`](Self::rest_estimate) says so.
    pub fn new(model: Arc<TrjModel>, surface: Surface) -> Result<Self, ModelError> {
        if model.config.root_motion_dim() > 0 {
            return Err(ModelError::Input(
                "these weights' residual reads the root's motion (`trj train --root-motion`), \
                 which the engine does not feed yet: use weights trained without it"
                    .into(),
            ));
        }
        let measured = RestPose::estimate(&surface.positions, &surface.faces);
        let rest_pose = measured.pose();
        let mut geometry = CharacterGeometry::new(surface, &model.config, model.device())?;
        if !rest_pose.is_t_pose() {
            geometry.set_rest_pose(&rest_pose)?;
        }
        let tensors = model.character(&geometry)?;
        let state = model.start_state(&geometry)?;
        let causal = CausalState::start(&model, &geometry)?;
        let rest_centroid = geometry.solver.centroid(&geometry.surface.positions);
        Ok(Self {
            model,
            geometry,
            tensors,
            state,
            causal,
            rest_centroid,
            rest_pose,
            measured,
            full: None,
        })
    }

    /// Like [`new`](Self::new), but a surface with more than `face_budget` faces is animated
    /// through a decimated proxy of about that many faces, its motion carried back to every
    /// vertex by a wrap deformer ([`crate::runtime::proxy`]). Positions still come back for the whole
    /// surface.
    pub fn with_face_budget(
        model: Arc<TrjModel>,
        surface: Surface,
        face_budget: usize,
    ) -> Result<Self, ModelError> {
        if surface.faces.len() <= face_budget {
            return Self::new(model, surface);
        }
        let proxy = Proxy::build(&surface, face_budget)?;
        let mut animator = Self::new(model, proxy.surface.clone())?;
        animator.full = Some(Box::new(FullSurface { surface, proxy }));
        Ok(animator)
    }

    /// The surface whose positions [`next_window`](Self::next_window) returns: the one given
    /// at creation, even when the networks run on a proxy.
    pub fn surface(&self) -> &Surface {
        match &self.full {
            Some(full) => &full.surface,
            None => &self.geometry.surface,
        }
    }

    /// The proxy the networks run on, if the surface was over the face budget.
    pub fn proxy(&self) -> Option<&Proxy> {
        self.full.as_ref().map(|f| &f.proxy)
    }

    /// The prepared geometry the networks run on (the proxy's, if there is one).
    pub fn geometry(&self) -> &CharacterGeometry {
        &self.geometry
    }

    /// Frames per window.
    pub fn window(&self) -> usize {
        self.model.config.window
    }

    /// Length of the pose features of one frame.
    pub fn pose_dim(&self) -> usize {
        self.model.config.pose_dim
    }

    /// `M_t` of one motion frame, in the encoding these weights were trained with. The
    /// frame is the motion's as it is, turning bones from the T-pose: the mesh's own rest
    /// pose is taken out of the networks' inputs instead (see [`Animator::new`]).
    pub fn pose_features(&self, frame: &crate::motion::Frame) -> Vec<f32> {
        self.model.config.pose_features(frame)
    }

    /// The pose the mesh is taken to be modelled in (measured when prepared, or set).
    pub fn rest_pose(&self) -> &RestPose {
        &self.rest_pose
    }

    /// What measuring the mesh's arms found when it was prepared (on the proxy, if there is
    /// one), whatever [`set_rest_pose`](Self::set_rest_pose) gave since.
    pub fn rest_estimate(&self) -> RestEstimate {
        self.measured
    }

    /// Takes the mesh to be modelled in `rest_pose` from now on ([`RestPose::T_POSE`]: read
    /// the mesh as it is). The per-face inputs and the weight-dependent tensors are made
    /// again (cheap: the factorisation stays); a window already computed keeps the pose it
    /// was computed with. The pose it already holds changes nothing.
    pub fn set_rest_pose(&mut self, rest_pose: RestPose) -> Result<(), ModelError> {
        // (The plugin and `trj bake` pass an override after `new` measured one; a T-posed
        // mesh given the T-pose need not make its inputs again.)
        if rest_pose == self.rest_pose {
            return Ok(());
        }
        self.geometry.set_rest_pose(&rest_pose)?;
        self.tensors = self.model.character(&self.geometry)?;
        self.rest_pose = rest_pose;
        Ok(())
    }

    /// Another animator of the same character, sharing everything prepared (the surface, the
    /// factorisation, the features and the networks' per-character tensors) and starting its
    /// own motion from no residual state: instances of one mesh in a crowd are prepared once.
    pub fn instance(&self) -> Result<Self, ModelError> {
        let mut other = self.clone();
        other.reset()?;
        Ok(other)
    }

    /// Forgets the residual state, of windows and of single frames alike (a new sequence or
    /// a motion switch starts from the pose prediction alone).
    pub fn reset(&mut self) -> Result<(), ModelError> {
        self.reset_frames_at(0)
    }

    /// Every frame of `frames`, window after window from the state carried so far: their
    /// pose features ([`pose_features`](Self::pose_features)) through
    /// [`next_window`](Self::next_window), one set of positions per frame.
    pub fn animate(
        &mut self,
        frames: &[crate::motion::Frame],
    ) -> Result<Vec<Vec<DVec3>>, ModelError> {
        let poses: Vec<Vec<f32>> = frames.iter().map(|f| self.pose_features(f)).collect();
        let mut out = Vec::with_capacity(frames.len());
        for chunk in poses.chunks(self.window()) {
            out.extend(self.next_window(chunk)?);
        }
        Ok(out)
    }

    /// The next window: `poses` holds `T <= window` frames of pose features (each
    /// `pose_dim` long). Returns, per frame, the positions of [`surface`](Self::surface) in
    /// the canonical frame, in place (the root transform not applied), placed at the rest
    /// pose's centroid.
    pub fn next_window(&mut self, poses: &[Vec<f32>]) -> Result<Vec<Vec<DVec3>>, ModelError> {
        self.check_poses(poses.iter().map(Vec::as_slice))?;
        let p = self.model.config.pose_dim;
        let flat: Vec<f32> = poses.iter().flatten().copied().collect();
        let poses = Tensor::from_vec(flat, (poses.len(), p), self.model.device())?;
        let (out, next) =
            self.model
                .forward_window(&self.geometry, &self.tensors, &poses, &self.state)?;
        let frames = self.surface_frames(&out.positions, "window")?;
        self.state = next;
        Ok(frames)
    }

    /// Refuses poses of the wrong length or with non-finite values.
    fn check_poses<'a>(
        &self,
        mut poses: impl Iterator<Item = &'a [f32]>,
    ) -> Result<(), ModelError> {
        let p = self.model.config.pose_dim;
        match poses.find(|f| f.len() != p || f.iter().any(|x| !x.is_finite())) {
            Some(bad) => Err(ModelError::Input(format!(
                "a pose has {} values or non-finite ones; the model takes {p}",
                bad.len()
            ))),
            None => Ok(()),
        }
    }

    /// The networks' positions `(T, V, 3)` (centroid at the origin) as positions of
    /// [`surface`](Self::surface) per frame, placed at the rest pose's centroid; non-finite
    /// ones are refused, naming what produced them.
    fn surface_frames(
        &self,
        positions: &Tensor,
        what: &str,
    ) -> Result<Vec<Vec<DVec3>>, ModelError> {
        let x: Vec<f32> = positions.flatten_all()?.to_vec1()?;
        if x.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::Input(format!(
                "the {what} produced non-finite positions"
            )));
        }
        let v = self.geometry.surface.positions.len();
        Ok(x.chunks_exact(3 * v)
            .map(|frame| {
                let model: Vec<DVec3> = frame
                    .chunks_exact(3)
                    .map(|c| DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) + self.rest_centroid)
                    .collect();
                match &self.full {
                    Some(full) => full.proxy.transfer(&model),
                    None => model,
                }
            })
            .collect())
    }

    /// Forgets the residual state, of windows and of single frames alike, and enters the
    /// first window of frames `phase` frames in ([`CausalState::start_at`]): characters that
    /// start following one live source on the same frame then spread their costly window
    /// starts over different frames.
    pub fn reset_frames_at(&mut self, phase: usize) -> Result<(), ModelError> {
        self.state = self.model.start_state(&self.geometry)?;
        self.causal = CausalState::start_at(&self.model, &self.geometry, phase)?;
        Ok(())
    }

    /// The next frame of a live source, from its pose features alone, in the causal mode
    /// ([`crate::nn::causal`]: nothing of the motion's future is read, so the frame is
    /// ready as soon as its pose is known). Positions as [`next_window`](Self::next_window)
    /// gives them. A character plays either windows or frames: [`reset`](Self::reset)
    /// between the two.
    pub fn next_frame(&mut self, pose: &[f32]) -> Result<Vec<DVec3>, ModelError> {
        self.check_poses(std::iter::once(pose))?;
        let pose = Tensor::from_slice(pose, self.model.config.pose_dim, self.model.device())?;
        let out =
            self.model
                .causal_frame(&self.geometry, &self.tensors, &pose, &mut self.causal)?;
        let mut frames = self.surface_frames(&out.positions, "frame")?;
        Ok(frames.pop().expect("one frame's positions"))
    }

    /// Surface positions of one frame taken to the imported vertex buffer in the avatar's own
    /// frame and units, after the root transform (in the canonical frame) is applied.
    pub fn to_imported(&self, positions: &[DVec3], root: Option<&RootTransform>) -> Vec<DVec3> {
        let surface = self.surface();
        surface
            .expand(positions)
            .into_iter()
            .map(|p| {
                surface
                    .normalization
                    .inverse_point(root.map_or(p, |r| r.apply(p)))
            })
            .collect()
    }
}
