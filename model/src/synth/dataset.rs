//! The dataset: bodies x clips with fixed splits, written in parallel, and its reader.
//!
//! Splits (fixed by the seed and the clip folder):
//! - `train`: training human bodies x training clips;
//! - `test`: held-out human bodies x held-out clips;
//! - `test_variant`: the non-human bodies x held-out clips;
//! - `test_rigged`: artist-rigged characters ([`RiggedCharacter`], e.g. CesiumMan) x
//!   held-out clips, when [`DatasetOptions::rigged`] names any;
//! - `test_makehuman`: held-out MakeHuman bodies ([`MakeHuman`]: those whose weight
//!   parameter lies in [`MAKEHUMAN_HELD_OUT_WEIGHT`]) x held-out clips, when
//!   [`DatasetOptions::makehuman`] is given.
//!
//! - `test_animated`: rigged, animated characters ([`DatasetOptions::animated`]) x their own
//!   clips, the artist's skinning as ground truth and the clip mapped to the stick figure
//!   as the source ([`clip_sequences`]); each clip is its own category
//!   (`<character>_<clip>`).
//!
//! Training may also take artist-rigged characters ([`DatasetOptions::rigged_train`]) and
//! MakeHuman bodies, each driven by the training clips like a generated body and brought to
//! the same face budget. They come after the generated bodies, so adding them changes no
//! other sequence.
//!
//! Every category holds out clips the training never sees: with clips of two or more
//! captures, one capture (drawn from the seed; conversions of the same CMU trial count as
//! one capture); with a single capture, the last 30 % of each clip (the first 70 % trains).
//! With [`DatasetOptions::mirror`] the training clips are also used mirrored left/right.
//! The format of the files is described in the [`synth`](super) module docs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::artist_clip::{clip_sequences, id_of};
use super::body::{Beta, Body, BodyOptions, Variant, sample_beta};
use super::dangle::DangleParams;
use super::makehuman::{MacroParams, MakeHuman, MakeHumanBody};
use super::rigged::RiggedCharacter;
use super::sequence::{Sequence, SequenceIds, SequenceOptions};
use super::soft::SoftParams;
use super::{FORMAT_VERSION, SplitMix64, SynthError};
use crate::motion::skeleton::JOINT_COUNT;
use crate::motion::{CANONICAL_FPS, Library, LibraryOptions, Motion};
use glam::{DQuat, DVec3};

/// Which part of the dataset a body, clip or sequence belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Training bodies x training clips.
    Train,
    /// Held-out human bodies x held-out clips.
    Test,
    /// Non-human bodies x held-out clips.
    TestVariant,
    /// Artist-rigged characters x held-out clips.
    TestRigged,
    /// Held-out MakeHuman bodies x held-out clips.
    #[serde(rename = "test_makehuman")]
    TestMakeHuman,
    /// Rigged, animated characters x their own clips.
    TestAnimated,
    /// Held-out bodies with swinging parts x held-out clips ([`DatasetOptions::dynamics`]).
    TestDynamics,
}

impl Split {
    /// Name in the manifest and file metadata.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
            Split::TestVariant => "test_variant",
            Split::TestRigged => "test_rigged",
            Split::TestMakeHuman => "test_makehuman",
            Split::TestAnimated => "test_animated",
            Split::TestDynamics => "test_dynamics",
        }
    }

    /// The split called `name`, if any.
    pub fn from_name(name: &str) -> Option<Split> {
        [
            Split::Train,
            Split::Test,
            Split::TestVariant,
            Split::TestRigged,
            Split::TestMakeHuman,
            Split::TestAnimated,
            Split::TestDynamics,
        ]
        .into_iter()
        .find(|s| s.name() == name)
    }
}

/// Options of [`build`].
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetOptions {
    /// Folder of BVH clips, one subfolder per category.
    pub clips: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Number of bodies, the non-human variants included.
    pub bodies: usize,
    /// How many of the bodies are non-human variants (cycling through
    /// [`Variant::NON_HUMAN`]).
    pub variants: usize,
    /// Seed of everything random.
    pub seed: u64,
    /// Face budget per body.
    pub faces: usize,
    /// Clips longer than this many seconds are cut (keeps the dataset small).
    pub max_clip_seconds: f64,
    /// Frames per sequence whose Jacobians are integrated back as a check.
    pub check_frames: usize,
    /// Show a progress bar on the terminal.
    pub progress: bool,
    /// Soft-tissue spring parameters.
    pub soft: SoftParams,
    /// Skinned glTF characters (CesiumMan) driven with their own weights into the
    /// `test_rigged` split.
    pub rigged: Vec<PathBuf>,
    /// Skinned glTF characters driven with their own weights by the training clips into
    /// the `train` split, decimated to [`DatasetOptions::faces`].
    pub rigged_train: Vec<PathBuf>,
    /// MakeHuman's data folder, for [`DatasetOptions::makehuman_bodies`] bodies of it.
    pub makehuman: Option<PathBuf>,
    /// How many MakeHuman bodies to sample ([`MacroParams::sample`]); those in the held-out
    /// region go to `test_makehuman`, the others train.
    pub makehuman_bodies: usize,
    /// How many training clips drive each training character that is not a generated body
    /// (rigged or MakeHuman), drawn from the seed per character; `None`: all of them. Many
    /// characters on a share of the clips each keep the training set's size in hand.
    pub clips_per_character: Option<usize>,
    /// Rigged glTF characters with animations of their own: every clip, sampled through
    /// the character's own skin, into the `test_animated` split.
    pub animated: Vec<PathBuf>,
    /// Also drive the training bodies with every training clip mirrored left/right
    /// ([`mirror_training_clips`]): twice the training poses from the same captures.
    /// Held-out clips are never mirrored.
    pub mirror: bool,
    /// Turn the joints of every training sequence by smooth random offsets of this standard
    /// deviation per axis, in degrees ([`perturb_joints`]), drawn anew for each body and
    /// clip: the bodies that share a clip then see different poses. 0: the clips as
    /// captured. Held-out sequences are never perturbed.
    pub pose_noise_degrees: f64,
    /// Mend the clips' one-frame pops over this many degrees before driving any body
    /// ([`ImportOptions::repair_pops`](crate::motion::ImportOptions::repair_pops)); `None`:
    /// the clips as captured, their pops only listed in [`Manifest::pops`].
    pub repair_pops: Option<f64>,
    /// Secondary motion that only time explains: every generated human gets a tail that
    /// swings on these springs behind the pelvis ([`Dangle`](super::dangle::Dangle)), the
    /// held-out ones going to `test_dynamics`. `None`: no swinging parts (the non-human
    /// tail variant's tail then stays rigid on the pelvis, as in datasets before this).
    pub dynamics: Option<DangleParams>,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        DatasetOptions {
            clips: PathBuf::new(),
            out: PathBuf::from("data/synth"),
            bodies: 20,
            variants: 4,
            seed: 0,
            faces: 4000,
            max_clip_seconds: 20.0,
            check_frames: 3,
            progress: false,
            soft: SoftParams::default(),
            rigged: Vec::new(),
            rigged_train: Vec::new(),
            makehuman: None,
            makehuman_bodies: 0,
            clips_per_character: None,
            animated: Vec::new(),
            mirror: false,
            pose_noise_degrees: 0.0,
            repair_pops: None,
            dynamics: None,
        }
    }
}

/// A body of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyEntry {
    /// Id, e.g. `body_007`.
    pub id: String,
    /// Human or a non-human variant.
    pub variant: Variant,
    /// Split.
    pub split: Split,
    /// Shape parameters.
    pub beta: Beta,
    /// Vertices of the rest mesh.
    pub vertices: usize,
    /// Faces of the rest mesh.
    pub faces: usize,
}

/// An artist-rigged character of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CharacterEntry {
    /// Id, e.g. `rigged_cesiumman`.
    pub id: String,
    /// The file it came from (its name only).
    pub source: String,
    /// Height of its T-posed mesh, metres.
    pub height: f64,
    /// Vertices of the rest (T-posed, welded) mesh.
    pub vertices: usize,
    /// Faces of the rest mesh.
    pub faces: usize,
    /// `test_rigged`, or `train` for one of [`DatasetOptions::rigged_train`].
    #[serde(default = "test_rigged")]
    pub split: Split,
}

fn test_rigged() -> Split {
    Split::TestRigged
}

/// A MakeHuman body of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MakeHumanEntry {
    /// Id, e.g. `makehuman_007`.
    pub id: String,
    /// `train` or `test_makehuman`.
    pub split: Split,
    /// Its macro parameters.
    pub params: MacroParams,
    /// Height of its T-posed mesh, metres.
    pub height: f64,
    /// Vertices of the rest mesh.
    pub vertices: usize,
    /// Faces of the rest mesh.
    pub faces: usize,
}

/// The `test_animated` sequences of one animated character: each of its clips through its
/// own skin, written to the dataset's folder.
fn animated_sequences(path: &Path, out: &Path) -> Result<Vec<SequenceEntry>, SynthError> {
    let clips = clip_sequences(path, CANONICAL_FPS)?;
    let mut entries = Vec::with_capacity(clips.len());
    for (_, mut seq) in clips {
        let body = format!("animated_{}", id_of(&seq.ids.body));
        seq.ids.body = body.clone();
        // Each clip its own category, named with its character (`cyberpunkcharacter_walk`):
        // the tables then report every clip.
        seq.ids.category = seq.ids.clip.clone();
        seq.ids.split = Split::TestAnimated.name().to_string();
        let check = check_frames(seq.frames(), 3);
        let poisson_error = seq.poisson_error(&check)?;
        let file = format!("sequences/{}__{}.safetensors", body, seq.ids.clip);
        seq.save(&out.join(&file))?;
        entries.push(SequenceEntry {
            file,
            body,
            clip: seq.ids.clip.clone(),
            category: seq.ids.category.clone(),
            split: Split::TestAnimated,
            frames: seq.frames(),
            vertices: seq.vertex_count(),
            faces: seq.face_count(),
            max_soft_offset: seq.max_soft_offset,
            max_swing: None,
            poisson_error,
        });
    }
    Ok(entries)
}

/// A training character whose own Jacobians, integrated back through the placement, land
/// further than this from its vertices (metres, worst vertex of the checked frames of one
/// clip) is left out: the networks could not match it even with perfect Jacobians.
pub const MAX_TRAINING_ORACLE: f64 = 0.05;

/// Stream of the clips each extra training character is driven by.
const CHARACTER_CLIPS_STREAM: u64 = 0x636c_6970;

/// The worst vertex error of `character`'s own Jacobians integrated back, on the checked
/// frames of the first training clip.
fn oracle_check(
    character: &RiggedCharacter,
    clips: &[(ClipEntry, Motion)],
    options: &DatasetOptions,
) -> Result<f64, SynthError> {
    let Some((clip, motion)) = clips.iter().find(|(c, _)| c.split == Split::Train) else {
        return Ok(0.0);
    };
    let ids = SequenceIds {
        body: character.name.clone(),
        clip: clip.id.clone(),
        category: clip.category.clone(),
        split: Split::Train.name().to_string(),
    };
    let seq = Sequence::drive(
        &character.driven(),
        motion,
        ids,
        &SequenceOptions::default(),
    )?;
    seq.poisson_error(&check_frames(seq.frames(), options.check_frames.max(3)))
}

/// MakeHuman bodies whose weight parameter lies in this range are held out (an inner band,
/// so the test asks the networks to interpolate shape, not to extrapolate it).
pub const MAKEHUMAN_HELD_OUT_WEIGHT: (f64, f64) = (0.65, 0.85);

/// Stream of the MakeHuman bodies' parameters.
const MAKEHUMAN_STREAM: u64 = 0x6d68;

/// The MakeHuman bodies of a dataset: `(id, split, parameters)`, drawn from the seed.
pub fn plan_makehuman(seed: u64, count: usize) -> Vec<(String, Split, MacroParams)> {
    (0..count)
        .map(|k| {
            let mut rng = SplitMix64::derive(seed, MAKEHUMAN_STREAM, k as u64);
            let params = MacroParams::sample(&mut rng);
            let (lo, hi) = MAKEHUMAN_HELD_OUT_WEIGHT;
            let split = if (lo..hi).contains(&params.weight) {
                Split::TestMakeHuman
            } else {
                Split::Train
            };
            (format!("makehuman_{k:03}"), split, params)
        })
        .collect()
}

/// A clip (or part of a clip) of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipEntry {
    /// Id: the file stem, with `_part1`/`_part2` for a clip cut in time.
    pub id: String,
    /// Category (subfolder).
    pub category: String,
    /// Source file relative to the clip folder.
    pub source: String,
    /// First frame (at 30 fps) taken from the imported clip.
    pub start_frame: usize,
    /// Frames taken.
    pub frames: usize,
    /// Split.
    pub split: Split,
    /// Whether the motion is the source clip mirrored left/right (id ending `_mirrored`).
    #[serde(default)]
    pub mirrored: bool,
}

/// A sequence of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceEntry {
    /// File relative to the dataset folder.
    pub file: String,
    /// Body id.
    pub body: String,
    /// Clip id.
    pub clip: String,
    /// Motion category.
    pub category: String,
    /// Split.
    pub split: Split,
    /// Frames `T`.
    pub frames: usize,
    /// Vertices `V`.
    pub vertices: usize,
    /// Faces `F`.
    pub faces: usize,
    /// Largest soft-tissue offset, metres.
    pub max_soft_offset: f64,
    /// Largest displacement of a swinging part's tip from its rigid place, metres (only
    /// with [`DatasetOptions::dynamics`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_swing: Option<f64>,
    /// Largest vertex error of the Jacobians integrated back (checked frames), metres.
    pub poisson_error: f64,
}

/// The dataset's `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// Seed the dataset was built with.
    pub seed: u64,
    /// Face budget per body.
    pub faces: usize,
    /// Frame rate of every sequence.
    pub fps: f64,
    /// Bodies.
    pub bodies: Vec<BodyEntry>,
    /// Artist-rigged characters (absent from datasets built without any).
    #[serde(default)]
    pub characters: Vec<CharacterEntry>,
    /// MakeHuman bodies (absent from datasets built without any).
    #[serde(default)]
    pub makehuman: Vec<MakeHumanEntry>,
    /// Clips.
    pub clips: Vec<ClipEntry>,
    /// Sequences.
    pub sequences: Vec<SequenceEntry>,
    /// Number of sequences per split.
    pub splits: BTreeMap<String, usize>,
    /// Frames over all sequences.
    pub total_frames: usize,
    /// Clip files that could not be imported and body shapes that had to be redrawn, with
    /// the reason.
    pub failures: Vec<String>,
    /// The soft-tissue springs every sequence was made with (datasets from before the field
    /// were made with the defaults).
    #[serde(default)]
    pub soft: SoftParams,
    /// Whether the training clips were also used mirrored ([`DatasetOptions::mirror`]).
    #[serde(default)]
    pub mirror: bool,
    /// Standard deviation of the training sequences' joint offsets, degrees
    /// ([`DatasetOptions::pose_noise_degrees`]); 0 for clips as captured.
    #[serde(default)]
    pub pose_noise_degrees: f64,
    /// The threshold the clips' pops were mended at ([`DatasetOptions::repair_pops`]);
    /// `None` for clips as captured.
    #[serde(default)]
    pub repair_pops_degrees: Option<f64>,
    /// The pops the import found in the clips, `source: description`, mended or kept as
    /// [`Manifest::repair_pops_degrees`] says (absent from datasets made before the field).
    #[serde(default)]
    pub pops: Vec<String>,
    /// The swinging parts' springs ([`DatasetOptions::dynamics`]); absent without them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<DangleParams>,
}

/// Where a body of the dataset came from: what a training run can be restricted to
/// (`trj train --sources`), to measure what each kind of body adds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodySource {
    /// A body of the procedural generator ([`Manifest::bodies`]).
    Generated,
    /// A MakeHuman body ([`Manifest::makehuman`]).
    MakeHuman,
    /// An artist's rigged character driven by the dataset's clips ([`Manifest::characters`]).
    Rigged,
    /// An animated character on its own clips (the `test_animated` split).
    Animated,
}

impl Manifest {
    /// Where the body `id` came from, if the manifest has it.
    pub fn source_of(&self, id: &str) -> Option<BodySource> {
        if self.bodies.iter().any(|b| b.id == id) {
            Some(BodySource::Generated)
        } else if self.makehuman.iter().any(|b| b.id == id) {
            Some(BodySource::MakeHuman)
        } else if self.characters.iter().any(|b| b.id == id) {
            Some(BodySource::Rigged)
        } else {
            self.sequences
                .iter()
                .any(|s| s.body == id && s.split == Split::TestAnimated)
                .then_some(BodySource::Animated)
        }
    }
}

/// A planned body: index, id, variant, split and shape.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyPlan {
    /// Id.
    pub id: String,
    /// Variant.
    pub variant: Variant,
    /// Split.
    pub split: Split,
    /// Shape parameters.
    pub beta: Beta,
    /// Position in the plan (names the body's random streams).
    pub index: usize,
}

/// Shapes tried per body: the planned one, then replacements.
pub const SHAPE_DRAWS: u64 = 4;

/// Meshes the planned bodies, in parallel, in plan order. A shape that cannot be meshed
/// cleanly (two parts fused into a handle, say) is replaced by a fresh draw from the body's
/// own stream ([`redraw_beta`](super::body::redraw_beta)), at most [`SHAPE_DRAWS`] in all:
/// the plan is updated and a note says why. Other errors, and a body whose every draw fails,
/// are errors.
pub fn generate_bodies(
    seed: u64,
    plans: &mut [BodyPlan],
    faces: usize,
) -> Result<(Vec<Body>, Vec<String>), SynthError> {
    let results: Vec<Result<(Body, Option<String>), SynthError>> = plans
        .par_iter()
        .map(|plan| {
            let mut notes = Vec::new();
            for draw in 0..SHAPE_DRAWS {
                let beta = if draw == 0 {
                    plan.beta
                } else {
                    super::body::redraw_beta(seed, plan.index as u64, draw)
                };
                let options = BodyOptions {
                    beta,
                    variant: plan.variant,
                    faces,
                };
                match Body::generate(&options) {
                    Ok(body) => {
                        let note = (!notes.is_empty()).then(|| {
                            format!(
                                "{}: shape redrawn {draw} time(s): {}",
                                plan.id,
                                notes.join("; ")
                            )
                        });
                        return Ok((body, note));
                    }
                    Err(SynthError::Meshing(e)) => notes.push(e),
                    Err(e) => return Err(e),
                }
            }
            Err(SynthError::Meshing(format!(
                "{}: no shape of {SHAPE_DRAWS} could be meshed: {}",
                plan.id,
                notes.join("; ")
            )))
        })
        .collect();
    let (mut bodies, mut notes) = (Vec::with_capacity(plans.len()), Vec::new());
    for (plan, result) in plans.iter_mut().zip(results) {
        let (body, note) = result?;
        plan.beta = body.beta;
        bodies.push(body);
        notes.extend(note);
    }
    Ok((bodies, notes))
}

/// The bodies of a dataset: `bodies - variants` humans (the last fifth of them held out,
/// at least one when there are two or more), then the variants.
pub fn plan_bodies(seed: u64, bodies: usize, variants: usize) -> Result<Vec<BodyPlan>, SynthError> {
    if bodies == 0 || variants > bodies {
        return Err(SynthError::InvalidOption(format!(
            "need at least one body and no more variants than bodies (bodies {bodies}, variants {variants})"
        )));
    }
    let humans = bodies - variants;
    let held_out = if humans >= 2 {
        ((humans as f64 * 0.2).round() as usize).max(1)
    } else {
        0
    };
    Ok((0..bodies)
        .map(|i| {
            let (variant, split) = if i < humans {
                let split = if i >= humans - held_out {
                    Split::Test
                } else {
                    Split::Train
                };
                (Variant::Human, split)
            } else {
                (
                    Variant::NON_HUMAN[(i - humans) % Variant::NON_HUMAN.len()],
                    Split::TestVariant,
                )
            };
            BodyPlan {
                id: format!("body_{i:03}"),
                index: i,
                variant,
                split,
                beta: sample_beta(seed, i as u64),
            }
        })
        .collect())
}

/// Splits a library's clips into training and held-out clips (see the module docs), each
/// cut to `max_seconds`. Returns the entries with their motions.
pub fn plan_clips(
    library: &Library,
    seed: u64,
    max_seconds: f64,
) -> Result<Vec<(ClipEntry, Motion)>, SynthError> {
    if !(max_seconds.is_finite() && max_seconds > 0.0) {
        return Err(SynthError::InvalidOption(format!(
            "maximum clip length {max_seconds} s must be positive"
        )));
    }
    let mut out = Vec::new();
    for (ci, category) in library.categories().into_iter().enumerate() {
        let clips: Vec<_> = library.in_category(category).collect();
        // Conversions of one capture (e.g. CMU 02_01 as MotionBuilder and DAZ files) are
        // one trial: hold out whole trials, or the held-out clip would be seen in training.
        let mut trials: Vec<String> = clips.iter().map(|c| trial_key(&c.name)).collect();
        trials.sort();
        trials.dedup();
        let held_trial =
            &trials[SplitMix64::derive(seed, 2, ci as u64).next_u64() as usize % trials.len()];
        for clip in clips.iter() {
            let motion = clip.motion.resample(CANONICAL_FPS)?;
            let limit = ((max_seconds * CANONICAL_FPS) as usize).max(2);
            let len = motion.len().min(limit);
            let entry = |id: String, start: usize, frames: usize, split: Split| ClipEntry {
                id,
                category: category.to_string(),
                source: clip.source.clone(),
                start_frame: start,
                frames,
                split,
                mirrored: false,
            };
            if trials.len() >= 2 {
                let split = if &trial_key(&clip.name) == held_trial {
                    Split::Test
                } else {
                    Split::Train
                };
                out.push((
                    entry(clip.name.clone(), 0, len, split),
                    motion.trim_frames(0, len)?,
                ));
            } else {
                // One clip: cut in time, unless a part would be shorter than a window.
                let cut = (len as f64 * 0.7).round() as usize;
                if cut >= 32 && len - cut >= 32 {
                    out.push((
                        entry(format!("{}_part1", clip.name), 0, cut, Split::Train),
                        motion.trim_frames(0, cut)?,
                    ));
                    out.push((
                        entry(format!("{}_part2", clip.name), cut, len - cut, Split::Test),
                        motion.trim_frames(cut, len)?,
                    ));
                } else {
                    out.push((
                        entry(clip.name.clone(), 0, len, Split::Train),
                        motion.trim_frames(0, len)?,
                    ));
                }
            }
        }
    }
    Ok(out)
}

/// The clips with, after them, every training clip mirrored left/right
/// ([`Motion::mirrored`]: the reflection `x -> -x` with left and right joints swapped),
/// named `<id>_mirrored`. A mirrored capture is still that capture, so it stays in training
/// and held-out clips are left as they are. Appending keeps every unmirrored sequence of a
/// dataset what it would be without the mirrors.
pub fn mirror_training_clips(mut clips: Vec<(ClipEntry, Motion)>) -> Vec<(ClipEntry, Motion)> {
    let mirrored: Vec<(ClipEntry, Motion)> = clips
        .iter()
        .filter(|(entry, _)| entry.split == Split::Train && !entry.mirrored)
        .map(|(entry, motion)| {
            let entry = ClipEntry {
                id: format!("{}_mirrored", entry.id),
                mirrored: true,
                ..entry.clone()
            };
            (entry, motion.mirrored())
        })
        .collect();
    clips.extend(mirrored);
    clips
}

/// Random stream of the joint offsets ([`perturb_joints`]); the other streams are the bodies'
/// shapes (1, 1000 and up) and the held-out trials (2).
const POSE_NOISE_STREAM: u64 = 3;

/// `motion` with every joint's local rotation (the root's orientation and path kept) turned
/// by a smooth random axis-angle offset ([`Motion::with_joint_offsets`]): per joint and
/// axis, a constant plus a sine of a period between 1.5 and 5 seconds at a random phase,
/// each of variance `degrees^2 / 2`, so that over time each axis' offset has the standard
/// deviation `degrees`. The poses stay near the captured ones and change as smoothly.
pub fn perturb_joints(
    motion: &Motion,
    degrees: f64,
    rng: &mut SplitMix64,
) -> Result<Motion, SynthError> {
    check_pose_noise(degrees)?;
    if degrees == 0.0 {
        return Ok(motion.clone());
    }
    let sigma = degrees.to_radians();
    // [constant, amplitude, angular frequency per frame, phase] per joint and axis.
    let terms: Vec<[[f64; 4]; 3]> = (0..JOINT_COUNT)
        .map(|_| {
            std::array::from_fn(|_| {
                let period = rng.uniform(1.5, 5.0) * motion.fps();
                [
                    sigma * std::f64::consts::FRAC_1_SQRT_2 * rng.normalish(),
                    sigma * rng.normalish(),
                    std::f64::consts::TAU / period,
                    rng.uniform(0.0, std::f64::consts::TAU),
                ]
            })
        })
        .collect();
    Ok(motion.with_joint_offsets(|t, j| {
        let axis = terms[j].map(|[c, a, w, phase]| c + a * (w * t as f64 + phase).sin());
        DQuat::from_scaled_axis(DVec3::from_array(axis))
    })?)
}

/// Refuses a pose-noise spread ([`perturb_joints`]) outside 0 to 45 degrees.
fn check_pose_noise(degrees: f64) -> Result<(), SynthError> {
    if degrees.is_finite() && (0.0..=45.0).contains(&degrees) {
        Ok(())
    } else {
        Err(SynthError::InvalidOption(format!(
            "the pose noise takes 0 to 45 degrees, not {degrees}"
        )))
    }
}

/// The capture a clip comes from: `cmu_SS_TT` for CMU files named after their subject and
/// trial, else the whole name.
pub fn trial_key(name: &str) -> String {
    let parts: Vec<&str> = name.split('_').collect();
    let digits = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_digit());
    if parts.len() >= 3 && parts[0] == "cmu" && digits(parts[1]) && digits(parts[2]) {
        parts[..3].join("_")
    } else {
        name.to_string()
    }
}

/// Library options for the shared mocap folder: the salsa clip's header says 120 fps but
/// it was captured at 60 (see the data's SOURCES.md).
pub fn library_options() -> LibraryOptions {
    let mut options = LibraryOptions::default();
    options
        .source_fps
        .insert("cmu_salsa_aclstm10_daz.bvh".to_string(), 60.0);
    options
}

/// Builds the dataset: generates the bodies, drives each with its split's clips, writes one
/// safetensors file per sequence and `manifest.json`. Deterministic for a seed.
pub fn build(options: &DatasetOptions) -> Result<Manifest, SynthError> {
    if !(super::body::MIN_FACES..=super::body::MAX_FACES).contains(&options.faces) {
        return Err(SynthError::InvalidFaces(options.faces));
    }
    options.soft.check(CANONICAL_FPS)?;
    check_pose_noise(options.pose_noise_degrees)?;
    if let Some(d) = options.repair_pops
        && !(d.is_finite() && d > 0.0)
    {
        return Err(SynthError::InvalidOption(format!(
            "the pops' turn takes a positive number of degrees, not {d}"
        )));
    }
    let mut plans = plan_bodies(options.seed, options.bodies, options.variants)?;
    if let Some(params) = &options.dynamics {
        params.check(CANONICAL_FPS)?;
        for p in plans.iter_mut().filter(|p| p.variant == Variant::Human) {
            p.variant = Variant::Tail;
            if p.split == Split::Test {
                p.split = Split::TestDynamics;
            }
        }
    }
    let mut import = library_options();
    import.import.repair_pops = options.repair_pops;
    let library = Library::load(&options.clips, &import)?;
    if library.clips.is_empty() {
        return Err(SynthError::InvalidOption(format!(
            "no clip could be imported from {}",
            options.clips.display()
        )));
    }
    let mut clips = plan_clips(&library, options.seed, options.max_clip_seconds)?;
    if options.mirror {
        clips = mirror_training_clips(clips);
    }
    let sequences_dir = options.out.join("sequences");
    std::fs::create_dir_all(&sequences_dir).map_err(|source| SynthError::Io {
        path: sequences_dir.clone(),
        source,
    })?;

    let (bodies, redrawn) = generate_bodies(options.seed, &mut plans, options.faces)?;
    let mut ids = std::collections::BTreeSet::new();
    let mut left_out = Vec::new();
    let characters: Vec<(String, Split, RiggedCharacter, &PathBuf)> = options
        .rigged
        .iter()
        .map(|p| (p, Split::TestRigged))
        .chain(options.rigged_train.iter().map(|p| (p, Split::Train)))
        .map(|(path, split)| {
            let mut character = RiggedCharacter::load(path, None)?;
            if split == Split::Train {
                character = character.decimated(options.faces)?;
            }
            let worst = if split == Split::Train {
                oracle_check(&character, &clips, options)?
            } else {
                0.0
            };
            // Two packs may both have a `Casual.glb`: the folder tells them apart.
            let mut id = format!("rigged_{}", character.name.to_lowercase());
            if !ids.insert(id.clone()) {
                let folder = path
                    .parent()
                    .and_then(Path::file_name)
                    .map(|f| f.to_string_lossy().to_lowercase())
                    .unwrap_or_default();
                id = format!("rigged_{folder}_{}", character.name.to_lowercase());
                if !ids.insert(id.clone()) {
                    return Err(SynthError::InvalidOption(format!(
                        "two rigged characters would both be {id}: {}",
                        path.display()
                    )));
                }
            }
            if worst > MAX_TRAINING_ORACLE {
                left_out.push(format!(
                    "{id}: not trained on: its own Jacobians put through the placement land up \
                     to {:.1} cm off (over {:.0} cm; pieces that touch nothing)",
                    worst * 100.0,
                    MAX_TRAINING_ORACLE * 100.0
                ));
                return Ok(None);
            }
            Ok(Some((id, split, character, path)))
        })
        .filter_map(Result::transpose)
        .collect::<Result<_, SynthError>>()?;
    let makehuman_plan = match (&options.makehuman, options.makehuman_bodies) {
        (Some(_), n) => plan_makehuman(options.seed, n),
        (None, 0) => Vec::new(),
        (None, n) => {
            return Err(SynthError::InvalidOption(format!(
                "{n} MakeHuman bodies asked for without MakeHuman's data folder"
            )));
        }
    };
    let humans: Vec<MakeHumanBody> = match &options.makehuman {
        Some(root) if !makehuman_plan.is_empty() => {
            let model = MakeHuman::load(root)?;
            let resolution = model.resolution(options.faces)?;
            makehuman_plan
                .par_iter()
                .map(|(id, _, params)| model.body(id, params, &resolution))
                .collect::<Result<_, SynthError>>()?
        }
        _ => Vec::new(),
    };

    // Everything driven, in a fixed order: the generated bodies, the rigged characters,
    // the MakeHuman bodies. Each comes after those before it (indices past them), so adding
    // one changes nothing else.
    let driven: Vec<(&String, Split, super::Driven)> = plans
        .iter()
        .zip(&bodies)
        .map(|(p, b)| (&p.id, p.split, b.driven()))
        .chain(
            characters
                .iter()
                .map(|(id, split, c, _)| (id, *split, c.driven())),
        )
        .chain(
            makehuman_plan
                .iter()
                .zip(&humans)
                .map(|((id, split, _), h)| (id, *split, h.driven())),
        )
        .collect();

    // Pairs in a fixed order; held-out bodies only see held-out clips.
    let mut pairs = Vec::new();
    let training_clips: Vec<usize> = (0..clips.len())
        .filter(|&c| clips[c].0.split == Split::Train)
        .collect();
    for (b, (_, split, _)) in driven.iter().enumerate() {
        let share = match options.clips_per_character {
            Some(n) if b >= plans.len() && *split == Split::Train => {
                let mut rng = SplitMix64::derive(options.seed, CHARACTER_CLIPS_STREAM, b as u64);
                let mut keyed: Vec<(u64, usize)> = training_clips
                    .iter()
                    .map(|&c| (rng.next_u64(), c))
                    .collect();
                keyed.sort_unstable();
                Some(keyed.iter().take(n).map(|&(_, c)| c).collect::<Vec<_>>())
            }
            _ => None,
        };
        for (c, (clip, _)) in clips.iter().enumerate() {
            if share.as_ref().is_some_and(|s| !s.contains(&c)) {
                continue;
            }
            let wanted = match split {
                Split::Train => Split::Train,
                _ => Split::Test,
            };
            if clip.split == wanted {
                pairs.push((b, c));
            }
        }
    }
    let total_frames: usize = pairs.iter().map(|&(_, c)| clips[c].0.frames).sum();
    let bar = if options.progress {
        let bar = indicatif::ProgressBar::new(total_frames as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} frames ({eta} left) {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    } else {
        indicatif::ProgressBar::hidden()
    };
    let done = AtomicUsize::new(0);
    let sequence_options = SequenceOptions {
        soft: options.soft,
        soft_tissue: true,
        dangle: options.dynamics,
    };
    let entries: Vec<SequenceEntry> = pairs
        .par_iter()
        .map(|&(b, c)| {
            let (clip, motion) = &clips[c];
            let (id, split, driven) = &driven[b];
            let split = *split;
            let ids = SequenceIds {
                body: id.to_string(),
                clip: clip.id.clone(),
                category: clip.category.clone(),
                split: split.name().to_string(),
            };
            let perturbed;
            let motion = if split == Split::Train && options.pose_noise_degrees > 0.0 {
                let pair = ((b as u64) << 32) | c as u64;
                let mut rng = SplitMix64::derive(options.seed, POSE_NOISE_STREAM, pair);
                perturbed = perturb_joints(motion, options.pose_noise_degrees, &mut rng)?;
                &perturbed
            } else {
                motion
            };
            let seq = Sequence::drive(&driven, motion, ids, &sequence_options)?;
            let check: Vec<usize> = check_frames(seq.frames(), options.check_frames);
            let poisson_error = seq.poisson_error(&check)?;
            let file = format!("sequences/{}__{}.safetensors", id, clip.id);
            seq.save(&options.out.join(&file))?;
            bar.inc(seq.frames() as u64);
            let k = done.fetch_add(1, Ordering::Relaxed) + 1;
            bar.set_message(format!("{k}/{} sequences", pairs.len()));
            Ok(SequenceEntry {
                file,
                body: id.to_string(),
                clip: clip.id.clone(),
                category: clip.category.clone(),
                split,
                frames: seq.frames(),
                vertices: seq.vertex_count(),
                faces: seq.face_count(),
                max_soft_offset: seq.max_soft_offset,
                max_swing: (!seq.dynamic.is_empty()).then_some(seq.max_swing),
                poisson_error,
            })
        })
        .collect::<Result<_, SynthError>>()?;
    bar.finish_and_clear();
    let mut entries = entries;
    let driven_count = entries.len();
    for path in &options.animated {
        entries.extend(animated_sequences(path, &options.out)?);
    }
    let total_frames = total_frames
        + entries[driven_count..]
            .iter()
            .map(|e| e.frames)
            .sum::<usize>();

    let mut splits = BTreeMap::new();
    for e in &entries {
        *splits.entry(e.split.name().to_string()).or_insert(0) += 1;
    }
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        seed: options.seed,
        soft: options.soft,
        mirror: options.mirror,
        pose_noise_degrees: options.pose_noise_degrees,
        repair_pops_degrees: options.repair_pops,
        dynamics: options.dynamics,
        pops: library
            .clips
            .iter()
            .flat_map(|c| {
                c.report
                    .pops
                    .iter()
                    .map(|p| format!("{}: {}", c.source, p.describe(c.fps())))
            })
            .collect(),
        faces: options.faces,
        fps: CANONICAL_FPS,
        bodies: plans
            .iter()
            .zip(&bodies)
            .map(|(p, b)| BodyEntry {
                id: p.id.clone(),
                variant: p.variant,
                split: p.split,
                beta: p.beta,
                vertices: b.mesh.positions.len(),
                faces: b.mesh.triangles.len(),
            })
            .collect(),
        characters: characters
            .iter()
            .map(|(id, split, c, path)| CharacterEntry {
                id: id.clone(),
                source: path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                height: c.height,
                vertices: c.mesh.positions.len(),
                faces: c.mesh.triangles.len(),
                split: *split,
            })
            .collect(),
        makehuman: makehuman_plan
            .iter()
            .zip(&humans)
            .map(|((id, split, params), h)| MakeHumanEntry {
                id: id.clone(),
                split: *split,
                params: *params,
                height: h.character.height,
                vertices: h.character.mesh.positions.len(),
                faces: h.character.mesh.triangles.len(),
            })
            .collect(),
        clips: clips.iter().map(|(c, _)| c.clone()).collect(),
        sequences: entries,
        splits,
        total_frames,
        failures: library
            .failures
            .iter()
            .map(|f| format!("{}: {}", f.path.display(), f.error))
            .chain(redrawn)
            .chain(left_out)
            .collect(),
    };
    let path = options.out.join("manifest.json");
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| SynthError::Format {
        path: path.clone(),
        detail: e.to_string(),
    })?;
    std::fs::write(&path, text).map_err(|source| SynthError::Io { path, source })?;
    Ok(manifest)
}

/// `count` frames spread over a sequence of `frames` (first, last and evenly between).
pub fn check_frames(frames: usize, count: usize) -> Vec<usize> {
    if frames == 0 || count == 0 {
        return Vec::new();
    }
    let count = count.min(frames);
    if count == 1 {
        return vec![frames / 2];
    }
    (0..count).map(|k| k * (frames - 1) / (count - 1)).collect()
}

/// A dataset on disk: its folder and manifest. Sequences are loaded one at a time, so
/// training never needs the whole dataset in memory.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset folder.
    pub root: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
}

impl Dataset {
    /// Opens the dataset in `root` (reads `manifest.json`).
    pub fn open(root: impl AsRef<Path>) -> Result<Dataset, SynthError> {
        let root = root.as_ref().to_path_buf();
        let path = root.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|source| SynthError::Io {
            path: path.clone(),
            source,
        })?;
        let manifest: Manifest = serde_json::from_str(&text).map_err(|e| SynthError::Format {
            path: path.clone(),
            detail: e.to_string(),
        })?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(SynthError::Format {
                path,
                detail: format!(
                    "format version {}, this build reads {FORMAT_VERSION}",
                    manifest.format_version
                ),
            });
        }
        Ok(Dataset { root, manifest })
    }

    /// The sequences of one split, in manifest order.
    pub fn sequences(&self, split: Split) -> impl Iterator<Item = &SequenceEntry> + '_ {
        self.manifest
            .sequences
            .iter()
            .filter(move |e| e.split == split)
    }

    /// The file of a sequence.
    pub fn path(&self, entry: &SequenceEntry) -> PathBuf {
        self.root.join(&entry.file)
    }

    /// Loads one sequence.
    pub fn load(&self, entry: &SequenceEntry) -> Result<Sequence, SynthError> {
        Sequence::load(&self.path(entry))
    }
}
