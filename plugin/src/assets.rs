//! Assets: trained weights ([`TrjWeights`], `.safetensors`) and stick-figure motions
//! ([`MotionClip`], `.bvh`), each with its [`AssetLoader`]. The shipped weights are embedded
//! (in `trj`) and always available as [`DEFAULT_WEIGHTS`].

use bevy::asset::{AssetLoader, LoadContext, io::Reader, uuid_handle};
use bevy::prelude::*;
use candle_core::Device;
use std::sync::Arc;
use trj::motion::retarget::{ImportReport, POP_DEGREES, import_bvh_str};
use trj::motion::{ImportOptions, LoopOptions, Motion};
use trj::nn::model::{TrjModel, WeightsMetadata};

/// Trained TRJ (or NJF) weights, shared by every character that uses them.
#[derive(Asset, TypePath, Clone, Debug)]
pub struct TrjWeights {
    /// The networks, ready for inference on the CPU.
    pub model: Arc<TrjModel>,
    /// What the file says about itself (architecture, training record).
    pub metadata: Arc<WeightsMetadata>,
}

impl TrjWeights {
    /// Reads weights from the bytes of a `.safetensors` file written by `trj train`; `name`
    /// says where they came from in errors.
    pub fn from_bytes(bytes: Vec<u8>, name: &str) -> Result<Self, trj::nn::model::ModelError> {
        let (model, metadata) = TrjModel::from_bytes(bytes, name, &Device::Cpu)?;
        Ok(Self {
            model: Arc::new(model),
            metadata: Arc::new(metadata),
        })
    }

    /// The shipped TRJ weights (`model/weights/trj.safetensors`), embedded in `trj`
    /// ([`trj::weights::Shipped`]).
    pub fn shipped() -> Self {
        let (model, metadata) = trj::weights::Shipped::Trj
            .load(&Device::Cpu)
            .expect("the embedded weights are read by the test suite");
        Self {
            model: Arc::new(model),
            metadata: Arc::new(metadata),
        }
    }
}

/// The shipped weights, inserted by [`crate::TemporalJacobianPlugin`]; the default `model` of
/// every [`crate::TemporalJacobianAnimator`].
pub const DEFAULT_WEIGHTS: Handle<TrjWeights> =
    uuid_handle!("6a1f0d3e-93c4-4f57-9b7a-2c0e5d8b41a7");

/// Loads [`TrjWeights`] from `.safetensors` files.
#[derive(Default, TypePath)]
pub struct TrjWeightsLoader;

/// Why weights or a clip could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TrjAssetError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// Asset path.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The weights are not usable (wrong version, truncated, wrong architecture).
    #[error(transparent)]
    Weights(#[from] trj::nn::model::ModelError),
    /// The BVH could not be parsed or retargeted.
    #[error("{path}: {reason}")]
    Motion {
        /// Asset path.
        path: String,
        /// Why.
        reason: String,
    },
}

async fn read_all(
    reader: &mut dyn Reader,
    ctx: &LoadContext<'_>,
) -> Result<Vec<u8>, TrjAssetError> {
    let mut bytes = Vec::new();
    reader
        .read_to_end(&mut bytes)
        .await
        .map_err(|source| TrjAssetError::Io {
            path: ctx.path().to_string(),
            source,
        })?;
    Ok(bytes)
}

impl AssetLoader for TrjWeightsLoader {
    type Asset = TrjWeights;
    type Settings = ();
    type Error = TrjAssetError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        ctx: &mut LoadContext<'_>,
    ) -> Result<TrjWeights, TrjAssetError> {
        let bytes = read_all(reader, ctx).await?;
        Ok(TrjWeights::from_bytes(bytes, &ctx.path().to_string())?)
    }

    fn extensions(&self) -> &[&str] {
        &["safetensors"]
    }
}

/// A stick-figure motion: any supported BVH skeleton retargeted onto the 22-joint figure.
#[derive(Asset, TypePath, Clone, Debug)]
pub struct MotionClip {
    /// The motion as imported.
    motion: Arc<Motion>,
    /// The motion as a looping player plays it ([`MotionClip::timeline`]).
    looped: Arc<Motion>,
    /// What the import found and did (skeleton family, joint mapping, warnings); `None` for
    /// motions made in code.
    pub report: Option<Arc<ImportReport>>,
}

impl MotionClip {
    /// Imports BVH text; `name` says where it came from in errors. One-frame pops of the
    /// capture are mended ([`ImportOptions::repair_pops`]) and named in the report.
    pub fn from_bvh(text: &str, name: &str) -> Result<Self, TrjAssetError> {
        let options = ImportOptions {
            repair_pops: Some(POP_DEGREES),
            ..ImportOptions::default()
        };
        let imported = import_bvh_str(text, &options).map_err(|e| TrjAssetError::Motion {
            path: name.to_string(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            report: Some(Arc::new(imported.report)),
            ..Self::from_motion(imported.motion)
        })
    }

    /// Wraps a motion made in code.
    pub fn from_motion(motion: Motion) -> Self {
        Self {
            looped: Arc::new(motion.as_loop(LoopOptions::default().blend_frames)),
            motion: Arc::new(motion),
            report: None,
        }
    }

    /// The motion as imported (or made), what a player that does not loop plays.
    pub fn motion(&self) -> &Arc<Motion> {
        &self.motion
    }

    /// The motion a player plays: with `looping`, the clip as a seamless loop
    /// ([`Motion::as_loop`]: unless it was made into a loop already, its last frame stands
    /// for the next cycle's first, and the mismatch is blended away over the frames before
    /// it), so that playing on past the end neither snaps the pose back to the first frame
    /// nor, with the root followed, the character back to where it started; otherwise the
    /// motion itself.
    pub fn timeline(&self, looping: bool) -> &Arc<Motion> {
        if looping { &self.looped } else { &self.motion }
    }
}

/// Loads [`MotionClip`]s from `.bvh` files.
#[derive(Default, TypePath)]
pub struct BvhLoader;

impl AssetLoader for BvhLoader {
    type Asset = MotionClip;
    type Settings = ();
    type Error = TrjAssetError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        ctx: &mut LoadContext<'_>,
    ) -> Result<MotionClip, TrjAssetError> {
        let path = ctx.path().to_string();
        let bytes = read_all(reader, ctx).await?;
        let text = String::from_utf8(bytes).map_err(|_| TrjAssetError::Motion {
            path: path.clone(),
            reason: "not a text file, so not a BVH".into(),
        })?;
        MotionClip::from_bvh(&text, &path)
    }

    fn extensions(&self) -> &[&str] {
        &["bvh"]
    }
}
