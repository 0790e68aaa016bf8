//! The temporal residual (paper eq. 6-9): a neural ODE over time,
//! `dJ^R/dt = f_R(J_0, E^P_W, E^R_{W-1}, beta, PE(t))`, integrated with explicit Euler.
//!
//! `f_R` is a 3-layer MLP (two ReLU layers, linear last layer initialised to zero). Its inputs
//! other than time are fixed within a window, so the first layer is split into a per-face
//! part and a per-time part. Time runs over `[0, 1)` inside each window (`t_k = k / W`,
//! `dt = 1 / W`); the state `J^R` is zero at the start of a sequence and carries over window
//! boundaries: `J^R_k = carry + dt * sum_{i<k} f_R(t_i)` and the next window starts from
//! `carry + dt * sum_i f_R(t_i)`.
//!
//! A leak `lambda` (the model's `residual_leak`) turns the ODE into
//! `dJ^R/dt = f_R - lambda J^R`, so `J^R_{k+1} = (1 - lambda dt) J^R_k + dt f_R(t_k)`: the
//! state forgets on a time scale of `1 / lambda` windows and stays bounded over a sequence
//! of any length. Without it (`lambda = 0`, the paper's ODE) every window adds its integral
//! of `f_R` to the carried state, and a small bias of `f_R` grows without bound over the
//! minutes a game plays a character.

use crate::nn::layers::MatMul;
use crate::nn::layers::{Dense, outer_sum_mlp};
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
        let v = outer_sum_mlp(&face, &time, &[&self.hidden, &self.out])?;
        debug_assert_eq!(v.dims(), &[t, f, 9]);
        Ok(v)
    }
}

/// Explicit Euler over a window of `dJ^R/dt = v - leak J^R`: states `(T, F, 9)` before each
/// step and the carry into the next window `(F, 9)`. At inference one pass over the
/// velocities (`EulerSteps`); while gradients are tracked, candle's cumulative sum (no
/// leak) or the steps as one matrix product over time.
pub fn integrate(
    velocity: &Tensor,
    carry: &Tensor,
    dt: f64,
    leak: f64,
) -> Result<(Tensor, Tensor)> {
    let decay = 1.0 - leak * dt;
    if !(0.0..=1.0).contains(&decay) || !decay.is_finite() {
        candle_core::bail!("a residual leak of {leak} is unstable for steps of {dt}");
    }
    let t = velocity.dim(0)?;
    if !(velocity.track_op() || carry.track_op()) {
        let all = velocity.contiguous()?.apply_op2_no_bwd(
            &carry.contiguous()?,
            &EulerSteps {
                dt: dt as f32,
                decay: decay as f32,
            },
        )?;
        return Ok((all.narrow(0, 0, t)?, all.get(t)?));
    }
    if leak != 0.0 {
        // x_k = decay^k carry + dt sum_{i<k} decay^(k-1-i) v_i, for k = 0..=T.
        let (f, n) = carry.dims2()?;
        let mut steps = vec![0f32; (t + 1) * t];
        for k in 1..=t {
            for i in 0..k {
                steps[k * t + i] = (dt * decay.powi((k - 1 - i) as i32)) as f32;
            }
        }
        let powers: Vec<f32> = (0..=t).map(|k| decay.powi(k as i32) as f32).collect();
        let device = velocity.device();
        let steps = Tensor::from_vec(steps, (t + 1, t), device)?;
        let powers = Tensor::from_vec(powers, (t + 1, 1), device)?;
        let all = steps
            .mm(&velocity.reshape((t, f * n))?)?
            .broadcast_add(&powers.broadcast_mul(&carry.reshape((1, f * n))?)?)?
            .reshape((t + 1, f, n))?;
        return Ok((all.narrow(0, 0, t)?, all.get(t)?));
    }
    let inclusive = (velocity.cumsum(0)? * dt)?;
    let exclusive = (&inclusive - (velocity * dt)?)?;
    let states = exclusive.broadcast_add(&carry.unsqueeze(0)?)?;
    let last = inclusive.dim(0)? - 1;
    let next = (inclusive.get(last)? + carry)?;
    Ok((states, next))
}

/// `x_0 = carry`, `x_{k+1} = decay x_k + dt v_k`: inputs `v (T, F, n)` and `carry (F, n)`, output
/// `(T + 1, F, n)` (the `T` states before each step, then the carry into the next window).
/// Candle's cumulative sum is a triangular matrix product over time plus copies, ten times
/// slower at this shape.
struct EulerSteps {
    dt: f32,
    decay: f32,
}

impl candle_core::CustomOp2 for EulerSteps {
    fn name(&self) -> &'static str {
        "euler_steps"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let slice = |s, l| crate::nn::layers::contiguous_f32("euler_steps", s, l);
        let (t, f, n) = l1.shape().dims3()?;
        if l2.shape().dims2()? != (f, n) {
            candle_core::bail!(
                "euler_steps: a carry of {:?} for velocities of {:?}",
                l2.shape(),
                l1.shape()
            );
        }
        let v = slice(s1, l1)?;
        let mut out = Vec::with_capacity((t + 1) * f * n);
        out.extend_from_slice(slice(s2, l2)?);
        for k in 0..t {
            let (done, step) = (k * f * n, &v[k * f * n..(k + 1) * f * n]);
            for i in 0..f * n {
                let x = self.decay * out[done + i] + self.dt * step[i];
                out.push(x);
            }
        }
        Ok((candle_core::CpuStorage::F32(out), (t + 1, f, n).into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};

    #[test]
    fn the_one_pass_euler_steps_equal_the_cumulative_sum() {
        let d = Device::Cpu;
        let v = Tensor::randn(0f32, 1.0, (5, 7, 9), &d).unwrap();
        let carry = Tensor::randn(0f32, 1.0, (7, 9), &d).unwrap();
        let diff = crate::max_abs_diff;
        for leak in [0.0, 1.5] {
            let (states, next) = integrate(&v, &carry, 0.25, leak).unwrap();
            // A tracked carry takes candle's path.
            let tracked = Var::from_tensor(&carry).unwrap();
            let (want_states, want_next) = integrate(&v, tracked.as_tensor(), 0.25, leak).unwrap();
            assert_eq!(states.dims(), &[5, 7, 9]);
            assert!(diff(&states, &want_states) < 1e-5, "leak {leak}");
            assert!(diff(&next, &want_next) < 1e-5, "leak {leak}");
            // The first state is the carry: J^R restarts from it at a window boundary.
            assert!(diff(&states.get(0).unwrap(), &carry) == 0.0);
        }
    }

    #[test]
    fn a_leaky_state_steps_as_euler_does_and_settles_at_velocity_over_leak() {
        let d = Device::Cpu;
        let (dt, leak) = (0.125, 2.0);
        let v = (Tensor::ones((64, 1, 1), DType::F32, &d).unwrap() * 3.0).unwrap();
        let carry = Tensor::zeros((1, 1), DType::F32, &d).unwrap();
        let tracked = Var::from_tensor(&carry).unwrap();
        for c in [&carry, tracked.as_tensor()] {
            let (states, next) = integrate(&v, c, dt, leak).unwrap();
            let s: Vec<f32> = states.flatten_all().unwrap().to_vec1().unwrap();
            let mut x = 0.0f64;
            for (k, &got) in s.iter().enumerate() {
                assert!((got as f64 - x).abs() < 1e-5, "step {k}: {got} against {x}");
                x = (1.0 - leak * dt) * x + dt * 3.0;
            }
            let last = next.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0];
            assert!(
                (last as f64 - 3.0 / leak).abs() < 1e-3,
                "settles at v / leak: {last}"
            );
        }
        // A leak that would overshoot past zero in one step is refused.
        assert!(integrate(&v, &carry, dt, 9.0).is_err());
    }
}
