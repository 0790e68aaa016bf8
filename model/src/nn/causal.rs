//! The causal mode: one frame at a time, with nothing of the motion's future known (a live
//! skeleton that a game animates as it goes).
//!
//! The clip mode ([`TrjModel::forward_window`]) reads a whole 32-frame window before it
//! gives its first frame: `E^P_W` encodes the primary Jacobians of every frame of window `W`
//! (paper eq. 8), the future ones included, so a change of the source shows a window late.
//! The residual ODE itself is causal already: its velocity reads `J_0`, the two encodings,
//! the shape code and the time within the window, never the state, so `J^R` at a frame
//! depends only on what the encodings saw and on the steps before it. The causal mode keeps
//! everything of the clip mode (the 32-frame windows, the time within them, the state
//! carried from window to window, `E^R_{W-1}` of the previous window's residuals) and
//! changes one input: at the first frame of each window, `E^P` encodes the primary
//! Jacobians of the last 32 frames seen (that first frame and the 31 before it; at the start
//! of a sequence, the first frame repeated) instead of the window's own. The whole window's
//! residual trajectory follows there and then, and each frame costs `f_P` on that frame, one
//! addition and one Poisson solve: the frame is ready as soon as its pose is known. `E^R`,
//! which reads only the residuals of the window before, is made at that window's middle
//! frame, so the two encoders fall on different frames (the same numbers either way).
//!
//! Weights without a residual (NJF) give exactly the clip mode's frames. What the causal
//! `E^P` costs TRJ is measured by `trj eval --causal`.

use crate::nn::model::{
    CharacterGeometry, CharacterTensors, ModelError, ModelKind, TrjModel, WindowState,
};
use candle_core::Tensor;
use std::collections::VecDeque;

/// What a causal rollout carries from frame to frame.
#[derive(Debug, Clone)]
pub struct CausalState {
    /// The clip mode's state at the start of the current window.
    window: WindowState,
    /// `J^R` of every frame of the current window `(W, F, 9)`, made at its first frame, and
    /// the state at the start of the next window; `None` between windows.
    current: Option<(Tensor, WindowState)>,
    /// Frames of the current window given so far.
    phase: usize,
    /// The primary Jacobians `(F, 9)` of the last frames seen, at most a window of them.
    recent: VecDeque<Tensor>,
    /// `E^R` of the residuals the current window carries into the next, made at its middle
    /// frame; `None` until then.
    next_encoding: Option<Tensor>,
}

impl CausalState {
    /// The state at the start of a sequence (or after a motion switch).
    pub fn start(model: &TrjModel, geometry: &CharacterGeometry) -> Result<Self, ModelError> {
        Ok(Self {
            window: model.start_state(geometry)?,
            current: None,
            phase: 0,
            recent: VecDeque::new(),
            next_encoding: None,
        })
    }

    /// The state at the start of a sequence whose first window is entered `phase` frames in
    /// (modulo the window): it then has `window - phase` frames, and later windows are whole.
    /// Characters that follow one source from the same frame, started at different phases,
    /// do their windows' first frames (the costly ones: the encoders and the window's whole
    /// residual trajectory) on different frames instead of all on the same one.
    pub fn start_at(
        model: &TrjModel,
        geometry: &CharacterGeometry,
        phase: usize,
    ) -> Result<Self, ModelError> {
        let mut state = Self::start(model, geometry)?;
        state.phase = phase % model.config.window.max(1);
        Ok(state)
    }

    /// Frames given in the current window (0 at a window's start).
    pub fn phase(&self) -> usize {
        self.phase
    }
}

/// One frame of a causal rollout.
#[derive(Debug, Clone)]
pub struct CausalFrame {
    /// `J = J^P + J^R`, `(F, 9)`.
    pub jacobians: Tensor,
    /// Poisson positions, centroid at the origin, `(V, 3)`.
    pub positions: Tensor,
}

impl TrjModel {
    /// The next frame of a causal rollout from its pose features `pose (pose_dim)`: see the
    /// module notes. The VertexODE baseline and weights whose residual reads the root's
    /// motion have no causal mode and are refused.
    pub fn causal_frame(
        &self,
        geometry: &CharacterGeometry,
        character: &CharacterTensors,
        pose: &Tensor,
        state: &mut CausalState,
    ) -> Result<CausalFrame, ModelError> {
        if self.config.root_motion_dim() > 0 || self.config.kind == ModelKind::VertexOde {
            return Err(ModelError::Input(
                "the causal mode needs a primary network and a residual that reads the pose \
                 alone (TRJ or NJF weights trained without --root-motion)"
                    .into(),
            ));
        }
        let pose = pose.reshape((1, self.config.pose_dim)).map_err(|_| {
            ModelError::Input(format!(
                "a pose of {} values; the model takes {}",
                pose.elem_count(),
                self.config.pose_dim
            ))
        })?;
        let primary = self
            .primary_jacobians(geometry, character, &pose)?
            .squeeze(0)?;
        let w = self.config.window;
        state.recent.push_back(primary.clone());
        while state.recent.len() > w {
            state.recent.pop_front();
        }
        if state.current.is_none() {
            // The encoder reads a whole window: the frames seen, the oldest repeated before
            // them while fewer than a window have been.
            let oldest = state.recent.front().expect("a frame was just pushed");
            let seen: Vec<&Tensor> = std::iter::repeat_n(oldest, w - state.recent.len())
                .chain(state.recent.iter())
                .collect();
            let past = Tensor::stack(&seen, 0)?;
            let encoded = state.next_encoding.take();
            let (residual, next) = self.residual_jacobians_encoded(
                geometry,
                character,
                &past,
                None,
                &state.window,
                encoded.as_ref(),
            )?;
            state.current = Some((residual, next));
        }
        let (residual, _) = state.current.as_ref().expect("made above");
        let jacobians = (&primary + residual.get(state.phase)?)?;
        let positions = self
            .poisson_positions(geometry, &jacobians.unsqueeze(0)?)?
            .squeeze(0)?;
        state.phase += 1;
        // The next window's `E^R` reads only this window's residuals, made at its start: it
        // is made half a window later, so the window's first frame pays for one encoder.
        if state.phase == w / 2
            && let Some((_, next)) = &state.current
        {
            state.next_encoding = self.encode_previous(geometry, next)?;
        }
        if state.phase == w {
            let (_, next) = state.current.take().expect("made above");
            state.window = next;
            state.phase = 0;
        }
        Ok(CausalFrame {
            jacobians,
            positions,
        })
    }
}
