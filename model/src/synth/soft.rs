//! Secondary soft-tissue dynamics: a damped spring per vertex, in the frame of the bones
//! that drive it.
//!
//! Each vertex carries an offset `u` from its skinned position, expressed in its blended
//! bone frame `R` (see [`blended_rotations`](super::skin::blended_rotations)). The skinned
//! point accelerates with `a` (world); in the moving frame the tissue feels the opposite,
//! so
//!
//! `u'' = -w^2 u - 2 z w u' - R^T a`,
//!
//! integrated with semi-implicit Euler in sub-steps (fictitious forces of the frame's own
//! rotation are left out: they are small next to the accelerations of mocap). The world
//! offset is `s * R * clamp(u)`, with `s` the vertex softness times the body's scale and
//! `clamp` a smooth saturation at `max_offset`, so the offset is bounded on any clip.
//! Offsets start at zero and a body at rest stays at zero; damping makes them decay once
//! motion stops. Softer tissue also oscillates slower (lower `w`) and rings longer.

use glam::{DQuat, DVec3};

use super::SynthError;

/// Spring parameters shared by all vertices of a body.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SoftParams {
    /// Natural frequency of the softest tissue, Hz.
    pub soft_hz: f64,
    /// Natural frequency of the firmest tissue that still moves, Hz.
    pub firm_hz: f64,
    /// Damping ratio of the softest tissue (firmer tissue is damped more).
    pub damping: f64,
    /// Largest offset of a vertex with softness 1, metres (smooth saturation).
    pub max_offset: f64,
    /// Integration sub-steps per frame.
    pub substeps: usize,
}

impl Default for SoftParams {
    fn default() -> Self {
        SoftParams {
            soft_hz: 2.6,
            firm_hz: 6.0,
            damping: 0.16,
            max_offset: 0.035,
            substeps: 4,
        }
    }
}

impl SoftParams {
    /// Checks the springs can be simulated at `fps`: positive frequencies, damping and
    /// saturation not negative, at least one sub-step, and every spring stable under the
    /// semi-implicit Euler sub-step, which would otherwise ring up without
    /// bound. The error names the offending field.
    pub fn check(&self, fps: f64) -> Result<(), SynthError> {
        let invalid = |what: String| Err(SynthError::InvalidOption(what));
        for (name, hz) in [("soft_hz", self.soft_hz), ("firm_hz", self.firm_hz)] {
            if !(hz.is_finite() && hz > 0.0) {
                return invalid(format!(
                    "soft-tissue {name} = {hz} must be a positive frequency"
                ));
            }
        }
        for (name, value) in [("damping", self.damping), ("max_offset", self.max_offset)] {
            if !(value.is_finite() && value >= 0.0) {
                return invalid(format!(
                    "soft-tissue {name} = {value} must be finite and not negative"
                ));
            }
        }
        if self.substeps == 0 {
            return invalid("soft-tissue substeps must be at least 1".into());
        }
        if !(fps.is_finite() && fps > 0.0) {
            return invalid(format!("frame rate {fps} must be positive"));
        }
        // The sub-step `v += (-w^2 u - 2 z w v - a) h; u += v h` is stable iff
        // (w h)^2 + 4 z (w h) < 4; w and z vary with the softness, so check across it.
        let h = 1.0 / (fps * self.substeps as f64);
        let worst = (0..=100)
            .map(|k| {
                let (w, z) = self.spring(k as f64 / 100.0);
                let x = w * h;
                (x * x + 4.0 * z * x, k)
            })
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap_or((0.0, 0));
        if worst.0 >= 4.0 {
            // Name the end of the range the least stable spring is nearer: softness 1 is
            // `soft_hz`'s, softness 0 `firm_hz`'s.
            let (name, hz) = if worst.1 >= 50 {
                ("soft_hz", self.soft_hz)
            } else {
                ("firm_hz", self.firm_hz)
            };
            return invalid(format!(
                "soft-tissue {name} = {hz} Hz is too stiff for {} sub-steps at {fps} fps: \
                 the springs would ring up without bound",
                self.substeps
            ));
        }
        Ok(())
    }

    /// Angular frequency (rad/s) and damping ratio of a vertex of softness `s` in `[0, 1]`:
    /// softer tissue oscillates slower and rings longer.
    pub fn spring(&self, s: f64) -> (f64, f64) {
        let hz = self.firm_hz + (self.soft_hz - self.firm_hz) * s;
        (
            2.0 * std::f64::consts::PI * hz,
            self.damping + 0.25 * (1.0 - s),
        )
    }
}

/// Per-vertex damped springs.
#[derive(Debug, Clone)]
pub struct SoftTissue {
    /// Effective softness per vertex (map times body scale), 0 = rigid.
    softness: Vec<f64>,
    /// Angular frequency per vertex, rad/s.
    omega: Vec<f64>,
    /// Damping ratio per vertex.
    zeta: Vec<f64>,
    /// Offset in the vertex frame.
    u: Vec<DVec3>,
    /// Offset velocity in the vertex frame.
    v: Vec<DVec3>,
    params: SoftParams,
}

impl SoftTissue {
    /// Springs for a softness map (per vertex, clamped to `[0, 1]`) scaled by `scale`.
    pub fn new(softness_map: &[f64], scale: f64, params: SoftParams) -> SoftTissue {
        let map: Vec<f64> = softness_map.iter().map(|s| s.clamp(0.0, 1.0)).collect();
        let (omega, zeta) = map.iter().map(|&s| params.spring(s)).unzip();
        let n = map.len();
        SoftTissue {
            softness: map.iter().map(|s| s * scale.max(0.0)).collect(),
            omega,
            zeta,
            u: vec![DVec3::ZERO; n],
            v: vec![DVec3::ZERO; n],
            params,
        }
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.u.len()
    }

    /// Whether there are no vertices.
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// Upper bound of any vertex's offset length, metres.
    pub fn max_offset(&self) -> f64 {
        self.softness.iter().copied().fold(0.0, f64::max) * self.params.max_offset
    }

    /// Back to rest (zero offsets and velocities).
    pub fn reset(&mut self) {
        self.u.fill(DVec3::ZERO);
        self.v.fill(DVec3::ZERO);
    }

    /// Advances one frame of `dt` seconds under the skinned points' world accelerations
    /// `acceleration` with vertex frames `frames`, and writes the world offsets to add to
    /// the skinned positions into `offsets`.
    pub fn step(
        &mut self,
        acceleration: &[DVec3],
        frames: &[DQuat],
        dt: f64,
        offsets: &mut Vec<DVec3>,
    ) {
        let steps = self.params.substeps.max(1);
        let h = dt / steps as f64;
        let limit = self.params.max_offset;
        offsets.clear();
        for i in 0..self.u.len() {
            if self.softness[i] == 0.0 {
                offsets.push(DVec3::ZERO);
                continue;
            }
            let a = frames[i].inverse() * acceleration[i];
            let (w, z) = (self.omega[i], self.zeta[i]);
            let (mut u, mut v) = (self.u[i], self.v[i]);
            for _ in 0..steps {
                v += (-(w * w) * u - 2.0 * z * w * v - a) * h;
                u += v * h;
            }
            self.u[i] = u;
            self.v[i] = v;
            // Smooth saturation: |clamped| = limit * tanh(|u| / limit) < limit.
            let len = u.length();
            let clamped = if len > 1e-15 {
                u * (limit * (len / limit).tanh() / len)
            } else {
                u
            };
            offsets.push(frames[i] * clamped * self.softness[i]);
        }
    }
}
