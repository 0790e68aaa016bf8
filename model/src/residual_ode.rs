//! The temporal residual (paper eq. 6-9): a neural ODE over time,
//! `dJ^R/dt = f_R(J_0, E^P_W, E^R_{W-1}, beta, PE(t))`, integrated with explicit Euler.
//!
//! `f_R` is a 3-layer MLP (two ReLU layers, linear last layer initialised to zero). Its inputs
//! other than time are fixed within a window, so the first layer is split into a per-face
//! part and a per-time part. Time runs over `[0, 1)` inside each window (`t_k = k / W`,
//! `dt = 1 / W`); the state `J^R` is zero at the start of a sequence and carries over window
//! boundaries: `J^R_k = carry + dt * sum_{i<k} f_R(t_i)` and the next window starts from
//! `carry + dt * sum_i f_R(t_i)`.

use crate::layers::{Dense, outer_sum_relu};
use candle_core::Module;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

/// The residual velocity network `f_R`.
#[derive(Debug, Clone)]
pub struct ResidualOde {
    face_in: Dense,
    time_in: Dense,
    hidden: Dense,
    out: Dense,
}

impl ResidualOde {
    /// `face_dim` = 9 + 2 * encoder width + |beta|, `time_dim` the time-encoding width.
    pub fn new(
        face_dim: usize,
        time_dim: usize,
        widths: [usize; 2],
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self {
            face_in: Dense::new(face_dim, widths[0], vb.pp("face_in"))?,
            time_in: Dense::no_bias(time_dim, widths[0], vb.pp("time_in"))?,
            hidden: Dense::new(widths[0], widths[1], vb.pp("h1"))?,
            out: Dense::zeros(widths[1], 9, vb.pp("out"))?,
        })
    }

    /// Velocities `(T, F, 9)` from per-face inputs `(F, face_dim)` and times `(T, time_dim)`.
    pub fn velocity(&self, face_inputs: &Tensor, times: &Tensor) -> Result<Tensor> {
        let (t, f) = (times.dim(0)?, face_inputs.dim(0)?);
        let face = self.face_in.forward(face_inputs)?;
        let time = self.time_in.forward(times)?;
        let h = outer_sum_relu(&face, &time)?.reshape((t * f, ()))?;
        let h = self.hidden.forward_relu(&h)?;
        self.out.forward(&h)?.reshape((t, f, 9))
    }
}

/// Explicit Euler over a window: states `(T, F, 9)` before each step and the carry into the
/// next window `(F, 9)`.
pub fn integrate(velocity: &Tensor, carry: &Tensor, dt: f64) -> Result<(Tensor, Tensor)> {
    let inclusive = (velocity.cumsum(0)? * dt)?;
    let exclusive = (&inclusive - (velocity * dt)?)?;
    let states = exclusive.broadcast_add(&carry.unsqueeze(0)?)?;
    let last = inclusive.dim(0)? - 1;
    let next = (inclusive.get(last)? + carry)?;
    Ok((states, next))
}
