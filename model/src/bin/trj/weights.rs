//! The `--weights` of every command: a `.safetensors` file, or one of the shipped models
//! embedded in the tool (the default), so that `trj` works from any folder.

use candle_core::Device;
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use trj::nn::model::{TrjModel, WeightsMetadata};
use trj::weights::Shipped;

/// Where a command's weights come from.
#[derive(Debug, Clone, PartialEq)]
pub enum WeightsArg {
    /// A file written by `trj train`.
    File(PathBuf),
    /// Weights embedded in the tool: `shipped:trj`, `shipped:njf` or `shipped:vertex_ode`.
    Shipped(Shipped),
}

impl WeightsArg {
    /// Loads the model for inference on `device`.
    pub fn load(&self, device: &Device) -> anyhow::Result<(TrjModel, WeightsMetadata)> {
        Ok(match self {
            WeightsArg::File(path) => TrjModel::load(path, device)?,
            WeightsArg::Shipped(s) => s.load(device)?,
        })
    }
}

impl FromStr for WeightsArg {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let Some(name) = s.strip_prefix("shipped:") else {
            return Ok(WeightsArg::File(PathBuf::from(s)));
        };
        Shipped::ALL
            .into_iter()
            .find(|m| m.file_name().strip_suffix(".safetensors") == Some(name))
            .map(WeightsArg::Shipped)
            .ok_or_else(|| {
                format!("no shipped model {name:?} (shipped:trj, shipped:njf, shipped:vertex_ode)")
            })
    }
}

impl fmt::Display for WeightsArg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WeightsArg::File(path) => write!(f, "{}", path.display()),
            WeightsArg::Shipped(s) => {
                let name = s.file_name().trim_end_matches(".safetensors");
                write!(f, "shipped:{name}")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_a_path_stays_a_path() {
        for s in [
            "shipped:trj",
            "shipped:njf",
            "shipped:vertex_ode",
            "w/x.safetensors",
        ] {
            assert_eq!(s.parse::<WeightsArg>().unwrap().to_string(), s);
        }
        assert_eq!(
            "shipped:njf".parse::<WeightsArg>(),
            Ok(WeightsArg::Shipped(Shipped::Njf))
        );
        assert!("shipped:nope".parse::<WeightsArg>().is_err());
    }
}
