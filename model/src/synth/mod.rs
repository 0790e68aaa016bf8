//! Synthetic ground truth: parametric bodies, skinning, soft tissue and the dataset
//! (design notes, section 5: "Ground truth without AMASS").
//!
//! The pipeline, one module per step:
//!
//! - [`body`]: a parametric humanoid ([`Beta`], ten shape parameters, plus non-human
//!   [`Variant`]s) built as a smooth union of round cones and ellipsoids along its own T-pose
//!   rig, extracted with surface nets (`fast-surface-nets`) and decimated with meshoptimizer
//!   (`meshopt`) to a face budget. Every body is meshed on its own, so topologies differ.
//! - [`check`]: the topology and self-intersection checks every body must pass.
//! - [`skin`]: bone-heat skinning weights (a screened Poisson problem on the project's own
//!   cotangent Laplacian) and linear blend skinning.
//! - [`soft`]: secondary soft-tissue dynamics, per-vertex damped springs in the frame of the
//!   driving bones with a softness map.
//! - [`dangle`]: parts that swing on their own (a tail), chains of bones bent by a damped
//!   spring behind the motion of the bone they hang from.
//! - [`sequence`]: a body driven by a [`Motion`](crate::motion::Motion): in-place positions
//!   per frame, root motion kept apart, pose features, the safetensors file of one sequence
//!   and its ground-truth Jacobians.
//! - [`rigged`]: an artist-rigged character (CesiumMan) retargeted to the stick figure with
//!   its own weights, for ground truth on a real mesh.
//! - [`makehuman`]: MakeHuman's body model (real human shape from its macro targets, its
//!   rig and weights), driven as a rigged character with the generator's soft tissue.
//! - [`dataset`]: bodies x clips with fixed splits, written in parallel, and the manifest.
//! - [`preview`]: PNG contact sheets (bodies at rest, frames of a sequence).
//!
//! The rig exists only inside the generator; the method never sees it.
//!
//! # Dataset format (version 1)
//!
//! A dataset folder holds `manifest.json` and `sequences/<body>__<clip>.safetensors`, one
//! file per (body, clip) pair. Each file is a standard safetensors file (little-endian,
//! row-major). `T` = frames, `V` = vertices, `F` = faces, `B` = [`BETA_LEN`] = 10.
//!
//! | tensor | dtype | shape | meaning |
//! |---|---|---|---|
//! | `rest_positions` | F32 | `[V, 3]` | rest (T-pose) vertices, metres, Y up, facing +Z, feet on `y = 0` |
//! | `faces` | U32 | `[F, 3]` | triangles, counter-clockwise seen from outside |
//! | `positions` | F32 | `[T, V, 3]` | ground-truth vertices per frame, **in place**: root orientation and translation removed |
//! | `joint_positions` | F32 | `[T, 22, 3]` | the body's own stick figure per frame, in place |
//! | `rest_joints` | F32 | `[22, 3]` | the stick figure of the rest pose |
//! | `joint_rotations` | F32 | `[T, 22, 4]` | quaternions `(x, y, z, w)`: root orientation, then local joint rotations |
//! | `pose_features` | F32 | `[T, 63]` | `M_t`: Euler angles (Z, Y, X order, radians) of joints 1..22, root zeroed |
//! | `root_translation` | F32 | `[T, 3]` | pelvis position in the world, scaled to this body |
//! | `root_orientation` | F32 | `[T, 4]` | pelvis orientation in the world, `(x, y, z, w)` |
//! | `rest_root` | F32 | `[3]` | pelvis of the rest pose: the pivot of the root transform |
//! | `beta` | F32 | `[10]` | shape parameters in their own units (see [`Beta`]) |
//! | `beta_normalized` | F32 | `[10]` | the same mapped to `[-1, 1]` over the sampling ranges |
//! | `dynamic` (optional) | F32 | `[V]` | each vertex's skin weight on parts that swing on their own ([`dangle`]); only in sequences that have them |
//!
//! World positions are `root_orientation * (p - rest_root) + root_translation` for every
//! in-place point `p` (the same as [`RootTransform::apply`](crate::motion::RootTransform)).
//! The file's metadata (string map) holds `format_version`, `body_id`, `clip_id`,
//! `category`, `split`, `variant`, `fps` and `height`.
//!
//! Ground-truth Jacobians are not stored: they are a deterministic function of `positions`
//! ([`JacobianOperator`](crate::spatial::jacobians::JacobianOperator) on the rest mesh, the exact
//! quantity the loss uses) and storing them would take six times the disk.
//! [`Sequence::jacobians`] computes them; [`Sequence::poisson_error`] checks that they
//! integrate back to the positions.
//!
//! `manifest.json` (see [`Manifest`]): `format_version`, `seed`, `faces`, `fps`, `bodies`
//! (id, variant, split, beta, height, vertex and face counts), `characters` (the rigged
//! ones: id, source file, height, vertex and face counts), `clips` (id, category,
//! source file, frame range, split), `sequences` (file, body, clip, category, split,
//! frames, largest soft-tissue offset, Poisson round-trip error) and `splits`
//! (sequence counts). Splits: `train` = training bodies x training clips; `test` =
//! held-out human bodies x held-out clips; `test_variant` = non-human bodies x held-out
//! clips; `test_rigged` = artist-rigged characters ([`RiggedCharacter`]) x held-out
//! clips. Held-out clips differ from training clips in every category: categories with
//! clips of two or more captures hold one capture out (the MotionBuilder and DAZ files of
//! one CMU trial are one capture); a category with a single capture is cut in time (first
//! 70 % train, rest held out).

pub mod artist_clip;
pub mod body;
pub mod check;
pub mod dangle;
pub mod dataset;
pub mod makehuman;
pub mod preview;
pub mod rigged;
pub mod sequence;
pub mod skin;
pub mod soft;

pub use artist_clip::{ArtistCharacter, ArtistRig, clip_sequences};
pub use body::{BETA_LEN, Beta, Body, BodyOptions, Variant};
pub use dataset::{BodySource, Dataset, DatasetOptions, Manifest, Split};
pub use makehuman::{MacroParams, MakeHuman, MakeHumanBody};
pub use rigged::RiggedCharacter;
pub use sequence::{Driven, Sequence, SequenceOptions};
pub use skin::SkinWeights;
pub use soft::SoftTissue;

use std::path::PathBuf;

/// Version of the dataset format written by this module.
pub const FORMAT_VERSION: u32 = 1;

/// Everything that can go wrong while generating ground truth.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A shape parameter outside its range or not finite.
    #[error("invalid shape parameter {name} = {value} (expected {min} to {max})")]
    InvalidBeta {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// A face budget outside what the generator can mesh.
    #[error("invalid face count {0} (expected {min} to {max})", min = body::MIN_FACES, max = body::MAX_FACES)]
    InvalidFaces(usize),
    /// Some other option out of range.
    #[error("invalid option: {0}")]
    InvalidOption(String),
    /// The generator could not produce a clean surface for these parameters.
    #[error("could not mesh body: {0}")]
    Meshing(String),
    /// A linear solve (bone heat, Poisson check) failed.
    #[error("solver failed: {0}")]
    Solver(String),
    /// A motion error (bad height for the stick figure, empty clip...).
    #[error(transparent)]
    Motion(#[from] crate::motion::MotionError),
    /// The clip folder could not be read.
    #[error(transparent)]
    Library(#[from] crate::motion::library::LibraryError),
    /// A file could not be read or written. The OS's reason is the error's source, not part
    /// of its message, so a report that prints the chain (`{:#}`) gives it once.
    #[error("cannot access {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A safetensors or manifest file is malformed or does not match the format.
    #[error("{path}: {detail}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
}

/// A small deterministic random generator (SplitMix64).
///
/// The dataset must be bit-identical for a seed on every machine and across dependency
/// upgrades, which a generator defined here guarantees and `rand`'s `StdRng` does not.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// A generator for item `index` of stream `stream` under `seed`: independent of the
    /// order in which items are generated (so parallel generation stays deterministic).
    pub fn derive(seed: u64, stream: u64, index: u64) -> Self {
        let mut g = Self::new(seed ^ 0x5851_f42d_4c95_7f2d);
        let a = g.next_u64() ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let mut g = Self::new(a);
        let b = g.next_u64() ^ index.wrapping_mul(0xbf58_476d_1ce4_e5b9);
        Self::new(b)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Approximately normal (mean 0, variance 1): the sum of four uniforms, rescaled. Its
    /// tails are bounded (|x| < 3.5), which keeps sampled bodies inside plausible ranges.
    pub fn normalish(&mut self) -> f64 {
        let s: f64 = (0..4).map(|_| self.unit()).sum();
        (s - 2.0) * 3f64.sqrt()
    }
}

impl From<crate::motion::RigMapError> for SynthError {
    fn from(e: crate::motion::RigMapError) -> Self {
        SynthError::InvalidOption(e.0)
    }
}
