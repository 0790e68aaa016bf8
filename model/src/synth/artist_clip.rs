//! An artist's own animation as ground truth: a rigged character's clips, its mesh skinned
//! by its own rig frame by frame, with the clip on the stick figure as the source motion.
//!
//! [`RiggedCharacter`] gives the rest mesh: the character's welded surface T-posed through
//! its rig, in the canonical frame. The frames are simply the character's own skinning of
//! each clip (linear blend skinning with the file's inverse bind matrices, at the nodes'
//! sampled transforms, [`GltfAnimations`]), taken into the same canonical frame and onto the
//! same welded vertices. The source motion is the clip on the stick figure
//! ([`crate::motion::gltf_clip`]) in that frame, its world rotations relative to
//! the very T-pose the rest mesh is in; its root is offset by the rest pelvis so that the
//! in-place frames [`Sequence::from_mesh_frames`] makes line up with the rest mesh.

use std::path::{Path, PathBuf};

use glam::DVec3;

use super::sequence::SequenceIds;
use super::{RiggedCharacter, Sequence, SynthError};
use crate::mesh::{GltfAnimations, PrepareOptions, SampleRate, Surface};
use crate::motion::gltf_clip::{self, ClipMotion, ClipOptions, GltfClipError};
use crate::motion::{Frame, JOINT_COUNT, Motion};
use crate::motion::{JointMap, REQUIRED_JOINTS};

/// A skinned, animated glTF character with the map of its rig onto the stick figure.
#[derive(Debug, Clone)]
pub struct ArtistRig {
    /// The file (for messages).
    pub path: PathBuf,
    /// Its mesh, skin and animations.
    pub anims: GltfAnimations,
    /// The joint map used.
    pub map: JointMap,
    /// Per stick joint, the skin joint that drives it.
    pub stick_of: [Option<usize>; JOINT_COUNT],
}

impl ArtistRig {
    /// Reads a glTF/GLB and maps its first skin with `map`, or with the known map its
    /// joints match ([`JointMap::detect`]) when `map` is `None`.
    pub fn load(path: impl AsRef<Path>, map: Option<&JointMap>) -> Result<Self, GltfClipError> {
        let path = path.as_ref();
        let anims = GltfAnimations::load(path).map_err(|source| GltfClipError::Read {
            path: path.into(),
            source,
        })?;
        Self::new(path, anims, map)
    }

    /// The same from a file already read; `path` names it in messages.
    pub fn new(
        path: &Path,
        anims: GltfAnimations,
        map: Option<&JointMap>,
    ) -> Result<Self, GltfClipError> {
        let skin = anims
            .imported
            .skin
            .as_ref()
            .ok_or_else(|| GltfClipError::NoSkin { path: path.into() })?;
        let map = match map {
            Some(m) => m.clone(),
            None => JointMap::detect(skin).ok_or_else(|| unmappable(path, skin))?,
        };
        let stick_of = map.resolve(skin).map_err(|e| GltfClipError::BadMap {
            path: path.into(),
            detail: e.to_string(),
        })?;
        Ok(ArtistRig {
            path: path.into(),
            anims,
            map,
            stick_of,
        })
    }

    /// The animation called `name` ([`GltfAnimations::find`]: its name, the part after
    /// `|`, or its index); the error lists the file's animations.
    pub fn animation(&self, name: &str) -> Result<usize, GltfClipError> {
        gltf_clip::find_animation(&self.anims, name, &self.path)
    }

    /// Whether `animation` moves any joint that drives the stick figure.
    pub fn moves_mapped(&self, animation: usize) -> bool {
        let nodes = self.anims.skin_nodes();
        self.stick_of
            .iter()
            .flatten()
            .any(|&k| self.anims.moves(animation, nodes[k]))
    }

    /// Animation `animation` on the stick figure ([`gltf_clip::clip_motion`]).
    pub fn motion(
        &self,
        animation: usize,
        options: &ClipOptions,
    ) -> Result<ClipMotion, GltfClipError> {
        gltf_clip::clip_motion(&self.anims, animation, &self.stick_of, options, &self.path)
    }
}

/// The error for a skin no known map fits: the closest map, what it lacks, the rig's names.
fn unmappable(path: &Path, skin: &crate::mesh::ImportedSkin) -> GltfClipError {
    let names: Vec<&str> = skin.joints.iter().map(|j| j.name.as_str()).collect();
    let has = |n: &str| names.contains(&n);
    let missing_of = |m: &JointMap| -> Vec<String> {
        let mut out: Vec<String> = m
            .pairs
            .iter()
            .filter(|(_, n)| !has(n))
            .map(|(j, n)| format!("{} ({n})", j.name()))
            .collect();
        out.extend(
            REQUIRED_JOINTS
                .iter()
                .filter(|j| !m.pairs.iter().any(|(pj, _)| pj == *j))
                .map(|j| j.name().to_string()),
        );
        out
    };
    let best = JointMap::known(&names)
        .into_iter()
        .map(|m| {
            let missing = missing_of(&m);
            (m.name, missing)
        })
        .min_by_key(|(_, missing)| missing.len());
    let (map, missing) = best.unwrap_or_else(|| ("none".into(), Vec::new()));
    GltfClipError::UnmappableSkeleton {
        path: path.into(),
        map,
        missing,
        joints: skin.joints.iter().map(|j| j.name.clone()).collect(),
    }
}

/// Clip `animation` (a name as [`ArtistRig::animation`] takes it) of the file at `path` on
/// the stick figure, the rig mapped by `map` or the map detected.
pub fn clip_motion(
    path: impl AsRef<Path>,
    animation: &str,
    map: Option<&JointMap>,
    options: &ClipOptions,
) -> Result<ClipMotion, GltfClipError> {
    let rig = ArtistRig::load(path, map)?;
    let a = rig.animation(animation)?;
    rig.motion(a, options)
}

/// A character ready to give ground truth for its clips: the [`RiggedCharacter`] (the rest
/// mesh), its rig and animations, and its welded surface (the canonical frame and the map
/// from imported to welded vertices).
#[derive(Debug, Clone)]
pub struct ArtistCharacter {
    /// The T-posed character (rest mesh, stick rig).
    pub character: RiggedCharacter,
    /// The rig and its clips.
    pub rig: ArtistRig,
    /// The welded surface of the imported mesh (as [`RiggedCharacter`] welds it).
    pub surface: Surface,
}

fn format_error(path: &Path, e: impl std::fmt::Display) -> SynthError {
    SynthError::Format {
        path: path.into(),
        detail: e.to_string(),
    }
}

impl ArtistCharacter {
    /// Reads a rigged, animated glTF/GLB: the T-posed character, its rig mapped with `map`
    /// (or the detected map), its clips.
    pub fn load(path: impl AsRef<Path>, map: Option<&JointMap>) -> Result<Self, SynthError> {
        let path = path.as_ref();
        let rig = ArtistRig::load(path, map).map_err(|e| format_error(path, e))?;
        let name = path.file_stem().map_or_else(
            || "character".to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        let mesh = &rig.anims.imported.mesh;
        let skin = rig
            .anims
            .imported
            .skin
            .as_ref()
            .ok_or_else(|| format_error(path, "the file has no skin"))?;
        let character = RiggedCharacter::from_skin(name, mesh, skin, &rig.map)?;
        let surface = Surface::prepare(mesh, &PrepareOptions::default())
            .map_err(|e| SynthError::Meshing(e.to_string()))?;
        if surface.positions.len() != character.mesh.positions.len() {
            return Err(SynthError::Meshing(format!(
                "{}: the welded surface has {} vertices, the character {}",
                path.display(),
                surface.positions.len(),
                character.mesh.positions.len()
            )));
        }
        Ok(ArtistCharacter {
            character,
            rig,
            surface,
        })
    }

    /// The clip's stick motion in the character's canonical frame, sampled at `fps`, its
    /// root offset so that the stick figure's rest pelvis stands for the character's (see
    /// the module notes); not placed (the canonical frame already faces +Z with the feet on
    /// the ground).
    pub fn motion(&self, animation: usize, fps: f64) -> Result<ClipMotion, SynthError> {
        let options = ClipOptions {
            rate: SampleRate::Fps(fps),
            frame: self.surface.normalization,
            place: false,
        };
        let mut clip = self
            .rig
            .motion(animation, &options)
            .map_err(|e| format_error(&self.rig.path, e))?;
        let skeleton = *clip.motion.skeleton();
        let offset = skeleton.rest_root() - self.character.rig.rest_root();
        let frames: Vec<Frame> = clip
            .motion
            .frames()
            .iter()
            .map(|f| Frame {
                root: f.root + f.rotations[0] * offset,
                rotations: f.rotations,
            })
            .collect();
        clip.motion = Motion::new(clip.motion.fps(), skeleton, frames)?;
        Ok(clip)
    }

    /// The character's own skinning at the file times `times`: per time, the welded
    /// surface's vertices in the canonical frame.
    pub fn frames(&self, animation: usize, times: &[f64]) -> Vec<Vec<DVec3>> {
        let norm = &self.surface.normalization;
        times
            .iter()
            .map(|&t| {
                let globals = self.rig.anims.sample_globals(animation, t);
                let posed: Vec<DVec3> = self
                    .rig
                    .anims
                    .pose_mesh(&globals)
                    .into_iter()
                    .map(|p| norm.apply_point(p))
                    .collect();
                self.surface.gather(&posed)
            })
            .collect()
    }

    /// Clip `animation` as a ground-truth sequence at `fps`: the T-posed rest mesh, the
    /// character's own skinning per frame, the clip's stick motion as the source. Ids: the
    /// character's name, `<name>_<clip>` (lower case, the clip's name after any `|`),
    /// category `artist`, split `test_rigged`; the caller may rename them.
    pub fn sequence(
        &self,
        animation: usize,
        fps: f64,
    ) -> Result<(ClipMotion, Sequence), SynthError> {
        let clip = self.motion(animation, fps)?;
        let frames = self.frames(animation, &clip.times);
        let short = clip.animation.name.rsplit('|').next().unwrap_or_default();
        let clip_id = id_of(&format!("{}_{short}", self.character.name));
        let ids = SequenceIds {
            body: self.character.name.clone(),
            clip: clip_id,
            category: "artist".into(),
            split: "test_rigged".into(),
        };
        let seq = Sequence::from_mesh_frames(&self.character.mesh, &frames, &clip.motion, ids)?;
        Ok((clip, seq))
    }
}

/// `text` as a dataset id: lower case, every character but ASCII letters and digits `_`.
pub(crate) fn id_of(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect()
}

/// Every clip of a rigged, animated character as a ground-truth sequence at `fps` (see
/// [`ArtistCharacter::sequence`]), with the clip's name in the file. Clips that move none
/// of the mapped joints are left out (with a log warning); a file without animations gives
/// an error.
pub fn clip_sequences(path: &Path, fps: f64) -> Result<Vec<(String, Sequence)>, SynthError> {
    let c = ArtistCharacter::load(path, None)?;
    if c.rig.anims.animations().is_empty() {
        return Err(format_error(
            path,
            GltfClipError::NoAnimation { path: path.into() },
        ));
    }
    let mut out = Vec::new();
    for a in 0..c.rig.anims.animations().len() {
        let name = c.rig.anims.animations()[a].name.clone();
        if !c.rig.moves_mapped(a) {
            log::warn!(
                "{}: {name} left out: it moves none of the mapped joints",
                path.display()
            );
            continue;
        }
        out.push((name, c.sequence(a, fps)?.1));
    }
    Ok(out)
}
