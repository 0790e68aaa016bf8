//! The shipped weights, embedded in the crate so that nothing is downloaded and the `trj`
//! tool and the plugin work from any folder: TRJ (the method), and the NJF and VertexODE
//! baselines it is measured against. Each is a `.safetensors` file of
//! [`save_weights`](crate::nn::model::save_weights), about 100 kB.

use crate::nn::model::{ModelError, TrjModel, WeightsMetadata};
use candle_core::Device;

/// One of the shipped models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Shipped {
    /// Temporal Residual Jacobians: `model/weights/trj.safetensors`.
    Trj,
    /// The NJF baseline (primary network alone): `model/weights/njf.safetensors`.
    Njf,
    /// The VertexODE baseline: `model/weights/vertex_ode.safetensors`.
    VertexOde,
}

impl Shipped {
    /// Every shipped model, the method first.
    pub const ALL: [Shipped; 3] = [Shipped::Trj, Shipped::Njf, Shipped::VertexOde];

    /// The file's name in `model/weights/`, which errors and records name it by.
    pub fn file_name(self) -> &'static str {
        match self {
            Shipped::Trj => "trj.safetensors",
            Shipped::Njf => "njf.safetensors",
            Shipped::VertexOde => "vertex_ode.safetensors",
        }
    }

    /// The embedded file's bytes.
    pub fn bytes(self) -> &'static [u8] {
        match self {
            Shipped::Trj => include_bytes!("../weights/trj.safetensors"),
            Shipped::Njf => include_bytes!("../weights/njf.safetensors"),
            Shipped::VertexOde => include_bytes!("../weights/vertex_ode.safetensors"),
        }
    }

    /// The model, ready for inference on `device`.
    pub fn load(self, device: &Device) -> Result<(TrjModel, WeightsMetadata), ModelError> {
        TrjModel::from_bytes(
            self.bytes().to_vec(),
            &format!("embedded {}", self.file_name()),
            device,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::model::{ModelKind, WEIGHTS_FORMAT_VERSION};

    #[test]
    fn every_shipped_model_loads_as_its_kind() {
        for shipped in Shipped::ALL {
            let (_, meta) = shipped.load(&Device::Cpu).unwrap();
            assert_eq!(meta.format_version, WEIGHTS_FORMAT_VERSION);
            let kind = match shipped {
                Shipped::Trj => ModelKind::Trj,
                Shipped::Njf => ModelKind::Njf,
                Shipped::VertexOde => ModelKind::VertexOde,
            };
            assert_eq!(meta.config.kind, kind, "{}", shipped.file_name());
        }
    }
}
