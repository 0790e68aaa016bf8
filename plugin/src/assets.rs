//! Assets: trained weights ([`TrjWeights`], `.safetensors`), stick-figure motions
//! ([`MotionClip`], `.bvh`) and the animations of a rigged glTF as motions
//! ([`GltfMotions`]), each with its [`AssetLoader`]. The shipped weights are embedded (in
//! `trj`) and always available as [`DEFAULT_WEIGHTS`].

use bevy::asset::{AssetLoader, LoadContext, io::Reader, uuid_handle};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use candle_core::Device;
use std::sync::Arc;
use trj::mesh::GltfAnimations;
use trj::motion::gltf_clip::{ClipOptions, GltfClipError, clip_motion};
use trj::motion::retarget::{ImportReport, POP_DEGREES, import_bvh_str};
use trj::motion::{ImportOptions, JointMap, LoopOptions, Motion};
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

/// Why an asset failed to load, in one line for people: our loaders' own message, without
/// the backtrace Bevy captured with it (resolving one reads the executable's debug
/// information: about 400 MB of memory kept for the rest of the run, measured on this
/// project's bench binary).
pub(crate) fn load_failure(error: &bevy::asset::AssetLoadError) -> String {
    match error {
        bevy::asset::AssetLoadError::AssetLoaderError(e) => {
            match e.error().downcast_ref::<TrjAssetError>() {
                Some(ours) => ours.to_string(),
                None => format!("{} could not be loaded by its loader", e.path()),
            }
        }
        other => other.to_string(),
    }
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

/// Every animation of a rigged glTF (`.glb` or `.gltf`) as a stick-figure [`MotionClip`]:
/// load it by type, `assets.load::<GltfMotions>("hero.glb")`, beside Bevy's own `Gltf` of
/// the same file. The rig is recognised by its joint names (CesiumMan's, Quaternius',
/// MakeHuman's, Mixamo's, or any the generic matcher reads: [`JointMap::detect_tree`]) and the clips are taken relative to its own rest,
/// so a rig modelled in an A-pose gives T-pose-relative motion (`trj::motion::gltf_clip`).
/// The clips are also labelled sub-assets, `Motion0`, `Motion1`... in the file's order.
#[derive(Asset, TypePath, Clone, Debug)]
pub struct GltfMotions {
    /// The clips in the file's order of animations (those that became clips).
    pub clips: Vec<Handle<MotionClip>>,
    /// The clips by their animations' names.
    pub named: HashMap<String, Handle<MotionClip>>,
    /// The joint map that read the rig (`CesiumMan`, `Mixamo`...).
    pub rig: String,
    /// Animations that could not become clips, each with why (one that moves none of the
    /// joints the stick figure follows, say).
    pub skipped: Vec<String>,
}

impl MotionClip {
    /// The animation `animation` (its name, or its index as text) of the rigged glTF in
    /// `bytes` on the stick figure, sampled at 30 fps; `name` says where it came from in
    /// errors.
    pub fn from_gltf(bytes: &[u8], animation: &str, name: &str) -> Result<Self, TrjAssetError> {
        let rig = GltfRig::read(bytes, name)?;
        let index = trj::motion::gltf_clip::find_animation(
            &rig.anims,
            animation,
            std::path::Path::new(name),
        )
        .map_err(|e| motion_error(name, e))?;
        rig.clip(index, name)
    }
}

fn motion_error(path: &str, e: impl std::fmt::Display) -> TrjAssetError {
    TrjAssetError::Motion {
        path: path.to_string(),
        reason: e.to_string(),
    }
}

/// A glTF's animations and its rig mapped onto the stick figure.
struct GltfRig {
    anims: GltfAnimations,
    map: JointMap,
    stick_of: [Option<usize>; trj::motion::JOINT_COUNT],
}

impl GltfRig {
    fn read(bytes: &[u8], path: &str) -> Result<Self, TrjAssetError> {
        let anims = GltfAnimations::from_bytes(bytes, None).map_err(|e| motion_error(path, e))?;
        let skin = anims.imported.skin.as_ref().ok_or_else(|| {
            motion_error(
                path,
                "the file has no skin: no skeleton to take a motion from",
            )
        })?;
        let names: Vec<&str> = skin.joints.iter().map(|j| j.name.as_str()).collect();
        let parents: Vec<Option<usize>> = skin.joints.iter().map(|j| j.parent).collect();
        let map = JointMap::detect_tree(&names, &parents).map_err(|e| motion_error(path, e))?;
        let stick_of = map.resolve(skin).map_err(|e| motion_error(path, e))?;
        if anims.animations().is_empty() {
            return Err(motion_error(path, "the file has no animation"));
        }
        Ok(Self {
            anims,
            map,
            stick_of,
        })
    }

    fn clip(&self, animation: usize, path: &str) -> Result<MotionClip, TrjAssetError> {
        let clip = clip_motion(
            &self.anims,
            animation,
            &self.stick_of,
            &ClipOptions::default(),
            std::path::Path::new(path),
        )
        .map_err(|e: GltfClipError| motion_error(path, e))?;
        Ok(MotionClip::from_motion(clip.motion))
    }
}

/// Loads [`GltfMotions`] from a rigged `.glb` or `.gltf` (with its buffers embedded; a
/// `.gltf` that names outside `.bin` files is refused). It claims no file extension, so that
/// Bevy's own glTF loader keeps them: ask for the type, `assets.load::<GltfMotions>(path)`.
#[derive(Default, TypePath)]
pub struct GltfMotionsLoader;

impl AssetLoader for GltfMotionsLoader {
    type Asset = GltfMotions;
    type Settings = ();
    type Error = TrjAssetError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        ctx: &mut LoadContext<'_>,
    ) -> Result<GltfMotions, TrjAssetError> {
        let path = ctx.path().to_string();
        let bytes = read_all(reader, ctx).await?;
        let rig = GltfRig::read(&bytes, &path)?;
        let mut motions = GltfMotions {
            clips: Vec::new(),
            named: HashMap::default(),
            rig: rig.map.name.clone(),
            skipped: Vec::new(),
        };
        for (i, info) in rig.anims.animations().iter().enumerate() {
            match rig.clip(i, &path) {
                Ok(clip) => {
                    let handle = ctx.add_labeled_asset(format!("Motion{i}"), clip);
                    motions.named.insert(info.name.clone(), handle.clone());
                    motions.clips.push(handle);
                }
                Err(e) => motions.skipped.push(e.to_string()),
            }
        }
        if motions.clips.is_empty() {
            return Err(motion_error(
                &path,
                format!("no animation became a clip: {}", motions.skipped.join("; ")),
            ));
        }
        Ok(motions)
    }

    fn extensions(&self) -> &[&str] {
        &[]
    }
}
