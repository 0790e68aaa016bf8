//! MakeHuman's body model: real human shape for ground truth.
//!
//! The generated bodies of [`body`](super::body) share one generator; MakeHuman's CC0 base
//! mesh and shape targets are sculpted from people. A body is the base mesh plus a weighted
//! sum of targets, `x = x_base + sum_t w_t d_t` (design notes, section 10):
//!
//! - the **macro** targets (`targets/macrodetails/**`) are weighed from six parameters in
//!   `[0, 1]` ([`MacroParams`]: gender, age, muscle, weight, height, proportions) and three
//!   ethnic weights: each parameter becomes factors per level (neighbouring levels
//!   interpolated, so a body between "young" and "old" mixes the two), and a target's weight
//!   is the product of the factors its file name names ([`MacroParams::target_weight`]);
//! - the rig (`rigs/rig.cmu_mb.json`) places each bone's head at the mean of a `joint-*`
//!   helper cube or of listed vertices, which the targets move too, so joints follow the
//!   shape; its CC0 weights skin the body;
//! - the skin (the `body` group: closed, 13,380 vertices) is brought to training resolution
//!   once, on the average body, by decimating to a subset of its vertices ([`Subset`]), so
//!   targets and weights still apply vertex for vertex to every body;
//! - the modelled A-pose is turned to the stick figure's T-pose through the rig
//!   ([`RiggedCharacter::from_skin_prepared`], as for CesiumMan), and the generator's soft
//!   tissue moves on top, softness taken per stick bone from the weights.
//!
//! Local modifiers (the other `targets/` folders) are not used: the macro model spans the
//! shapes the dataset needs.

use std::collections::{BTreeMap, HashMap};
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use glam::DVec3;
use serde::Deserialize;

use super::body::Beta;
use super::rigged::RiggedCharacter;
use super::sequence::Driven;
use super::{SplitMix64, SynthError};
use crate::mesh::{ImportedSkin, PrepareOptions, SkinJoint, TriMesh};
use crate::motion::Joint;
use crate::motion::JointMap;
use crate::runtime::proxy::Subset;

/// MakeHuman's units, metres per decimetre.
const METRES_PER_UNIT: f64 = 0.1;

/// The group of `base.obj` that is the skin.
const SKIN_GROUP: &str = "body";

/// The rig whose bones carry the CMU MotionBuilder names ([`JointMap::cmu_mb`]).
const RIG: &str = "cmu_mb";

/// MakeHuman's macro parameters, each in `[0, 1]` (0.5 the average), and the ethnic mix.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MacroParams {
    /// 0 female, 1 male.
    pub gender: f64,
    /// 0 one year old, 0.1875 eleven, 0.5 twenty-five, 1 ninety.
    pub age: f64,
    /// 0 least to 1 most muscular.
    pub muscle: f64,
    /// 0 thinnest to 1 heaviest.
    pub weight: f64,
    /// 0 shortest to 1 tallest for the gender and age.
    pub height: f64,
    /// 0 uncommon to 1 ideal proportions.
    pub proportions: f64,
    /// African, Asian and Caucasian weights (non-negative, summing to 1).
    pub ethnic: [f64; 3],
}

impl Default for MacroParams {
    /// MakeHuman's default body: every parameter at 0.5, the three ethnic groups alike.
    fn default() -> Self {
        MacroParams {
            gender: 0.5,
            age: 0.5,
            muscle: 0.5,
            weight: 0.5,
            height: 0.5,
            proportions: 0.5,
            ethnic: [1.0 / 3.0; 3],
        }
    }
}

/// Ethnic groups in [`MacroParams::ethnic`] order, as the target files name them.
const ETHNIC: [&str; 3] = ["african", "asian", "caucasian"];

impl MacroParams {
    /// The six parameters by name, in a fixed order.
    pub fn named(&self) -> [(&'static str, f64); 6] {
        [
            ("gender", self.gender),
            ("age", self.age),
            ("muscle", self.muscle),
            ("weight", self.weight),
            ("height", self.height),
            ("proportions", self.proportions),
        ]
    }

    /// Errors on a parameter outside `[0, 1]` or an ethnic mix that is not one.
    pub fn validate(&self) -> Result<(), SynthError> {
        for (name, value) in self.named() {
            if !(0.0..=1.0).contains(&value) {
                return Err(SynthError::InvalidBeta {
                    name,
                    value,
                    min: 0.0,
                    max: 1.0,
                });
            }
        }
        let sum: f64 = self.ethnic.iter().sum();
        if self.ethnic.iter().any(|e| !(*e >= 0.0)) || (sum - 1.0).abs() > 1e-6 {
            return Err(SynthError::InvalidOption(format!(
                "the ethnic weights {:?} must be non-negative and sum to 1",
                self.ethnic
            )));
        }
        Ok(())
    }

    /// The factor of one level a macro file name names (`female`, `young`, `maxweight`,
    /// `african`...), `None` for a word that is not a level.
    pub fn factor(&self, level: &str) -> Option<f64> {
        // (high, low) levels of a three-level parameter; the middle is what is left.
        let high_low = |v: f64| ((2.0 * v - 1.0).max(0.0), (1.0 - 2.0 * v).max(0.0));
        let a = self.age;
        let (old, young, child, baby) = if a < 0.5 {
            let young = ((a - 0.1875) / 0.3125).max(0.0);
            let child = ((a / 0.1875).min(1.0) - young).max(0.0);
            (0.0, young, child, (1.0 - a / 0.1875).max(0.0))
        } else {
            (2.0 * a - 1.0, 2.0 - 2.0 * a, 0.0, 0.0)
        };
        let level3 = |v: f64, level: &str| {
            let (max, min) = high_low(v);
            match level {
                "max" => max,
                "min" => min,
                _ => 1.0 - max - min,
            }
        };
        Some(match level {
            "universal" => 1.0,
            "female" => 1.0 - self.gender,
            "male" => self.gender,
            "baby" => baby,
            "child" => child,
            "young" => young,
            "old" => old,
            "minmuscle" | "averagemuscle" | "maxmuscle" => {
                level3(self.muscle, level.trim_end_matches("muscle"))
            }
            "minweight" | "averageweight" | "maxweight" => {
                level3(self.weight, level.trim_end_matches("weight"))
            }
            "maxheight" => high_low(self.height).0,
            "minheight" => high_low(self.height).1,
            "idealproportions" => high_low(self.proportions).0,
            "uncommonproportions" => high_low(self.proportions).1,
            _ => {
                return ETHNIC
                    .iter()
                    .position(|e| *e == level)
                    .map(|k| self.ethnic[k]);
            }
        })
    }

    /// The weight of a macro target from its file stem
    /// (`universal-female-young-averagemuscle-maxweight`): the product of the factors of
    /// the levels it names. `None` when a word is not a level.
    pub fn target_weight(&self, stem: &str) -> Option<f64> {
        stem.split('-')
            .try_fold(1.0, |w, level| self.factor(level).map(|f| w * f))
    }

    /// Parameters drawn for an adult: age 0.4 to 1 (about 18 to 90), height 0.25 to 0.75
    /// (MakeHuman's extremes reach 1.2 and 2.5 m), gender, muscle, weight and proportions
    /// uniform, the ethnic mix from a flat Dirichlet.
    pub fn sample(rng: &mut SplitMix64) -> MacroParams {
        let mut ethnic = [0.0; 3];
        for e in &mut ethnic {
            *e = -(1.0 - rng.unit()).max(1e-12).ln();
        }
        let sum: f64 = ethnic.iter().sum();
        MacroParams {
            gender: rng.unit(),
            age: rng.uniform(0.4, 1.0),
            muscle: rng.unit(),
            weight: rng.unit(),
            height: rng.uniform(0.25, 0.75),
            proportions: rng.unit(),
            ethnic: ethnic.map(|e| e / sum),
        }
    }
}

/// One shape target: offsets of the vertices it moves, in MakeHuman's units.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// `(vertex, offset)` pairs.
    pub offsets: Vec<(u32, DVec3)>,
}

impl Target {
    /// Reads a `.target.gz` (or plain `.target`): one moved vertex a line, `index dx dy dz`;
    /// `#` comments and blank lines skipped. `vertices` bounds the indices.
    pub fn load(path: &Path, vertices: usize) -> Result<Target, SynthError> {
        let bytes = std::fs::read(path).map_err(|source| SynthError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let bad = |detail: String| SynthError::Format {
            path: path.to_path_buf(),
            detail,
        };
        let mut text = String::new();
        if path.extension().is_some_and(|e| e == "gz") {
            flate2::read::GzDecoder::new(&bytes[..])
                .read_to_string(&mut text)
                .map_err(|e| bad(format!("not gzipped text: {e}")))?;
        } else {
            text = String::from_utf8(bytes).map_err(|_| bad("not UTF-8 text".into()))?;
        }
        Target::parse(&text, vertices).map_err(bad)
    }

    /// Parses a target's text; the error names the line.
    pub fn parse(text: &str, vertices: usize) -> Result<Target, String> {
        let mut offsets = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut fields = line.split_whitespace();
            let wrong = || format!("line {}: expected `index dx dy dz`, found {line:?}", n + 1);
            let index: u32 = fields
                .next()
                .and_then(|f| f.parse().ok())
                .ok_or_else(wrong)?;
            let mut d = [0.0; 3];
            for x in &mut d {
                *x = fields
                    .next()
                    .and_then(|f| f.parse::<f64>().ok())
                    .filter(|x| x.is_finite())
                    .ok_or_else(wrong)?;
            }
            if fields.next().is_some() {
                return Err(wrong());
            }
            if index as usize >= vertices {
                return Err(format!(
                    "line {}: vertex {index} of a mesh of {vertices} vertices",
                    n + 1
                ));
            }
            offsets.push((index, DVec3::from_array(d)));
        }
        Ok(Target { offsets })
    }

    /// Adds `weight` times the target to `positions`.
    pub fn apply(&self, positions: &mut [DVec3], weight: f64) {
        for &(v, d) in &self.offsets {
            positions[v as usize] += d * weight;
        }
    }
}

/// Where a rig places a bone's head.
#[derive(Debug, Clone, PartialEq)]
enum Locator {
    /// The mean of these vertices (a `joint-*` cube's, or listed ones).
    Mean(Vec<u32>),
}

impl Locator {
    fn at(&self, positions: &[DVec3]) -> DVec3 {
        let Locator::Mean(vs) = self;
        vs.iter().map(|&v| positions[v as usize]).sum::<DVec3>() / vs.len() as f64
    }
}

#[derive(Deserialize)]
struct RigBoneFile {
    parent: String,
    head: LocatorFile,
}

#[derive(Deserialize)]
struct LocatorFile {
    strategy: String,
    cube_name: Option<String>,
    vertex_indices: Option<Vec<u32>>,
}

#[derive(Deserialize)]
struct WeightsFile {
    weights: BTreeMap<String, Vec<(u32, f64)>>,
}

/// One bone of the rig.
#[derive(Debug, Clone, PartialEq)]
struct Bone {
    name: String,
    parent: Option<usize>,
    head: Locator,
}

/// MakeHuman's body model, loaded from its data folder (`base.obj`, `targets/`, `rigs/`).
#[derive(Debug)]
pub struct MakeHuman {
    root: PathBuf,
    /// Every vertex of `base.obj` (skin, helpers, joint cubes), MakeHuman's units.
    base: Vec<DVec3>,
    /// The skin's triangles over `base` (its quads split along their first diagonal).
    skin: Vec<[u32; 3]>,
    /// Macro targets: file stem and path, in sorted path order.
    macros: Vec<(String, PathBuf)>,
    /// Macro targets read so far (each is read once).
    cache: Mutex<HashMap<PathBuf, Arc<Target>>>,
    bones: Vec<Bone>,
    /// Per vertex of `base`, `(bone, weight)` pairs summing to one.
    weights: Vec<Vec<(u16, f64)>>,
}

impl MakeHuman {
    /// Loads the model from MakeHuman's data folder. Errors name the file and the reason.
    pub fn load(root: impl AsRef<Path>) -> Result<MakeHuman, SynthError> {
        let root = root.as_ref().to_path_buf();
        let obj = root.join("base.obj");
        let (base, groups) = read_obj(&obj)?;
        let skin: Vec<[u32; 3]> = groups
            .get(SKIN_GROUP)
            .ok_or_else(|| SynthError::Format {
                path: obj.clone(),
                detail: format!("no group {SKIN_GROUP:?} (the skin)"),
            })?
            .iter()
            .flat_map(|f| (1..f.len() - 1).map(move |k| [f[0], f[k], f[k + 1]]))
            .collect();
        let cubes: HashMap<&str, Vec<u32>> = groups
            .iter()
            .filter(|(g, _)| g.starts_with("joint-"))
            .map(|(g, faces)| {
                let mut vs: Vec<u32> = faces.iter().flatten().copied().collect();
                vs.sort_unstable();
                vs.dedup();
                (g.as_str(), vs)
            })
            .collect();
        let bones = read_rig(
            &root.join(format!("rigs/rig.{RIG}.json")),
            &cubes,
            base.len(),
        )?;
        let weights = read_weights(
            &root.join(format!("rigs/weights.{RIG}.json")),
            &bones,
            base.len(),
        )?;
        let dir = root.join("targets/macrodetails");
        let mut macros = Vec::new();
        for sub in [dir.clone(), dir.join("height"), dir.join("proportions")] {
            let entries = std::fs::read_dir(&sub).map_err(|source| SynthError::Io {
                path: sub.clone(),
                source,
            })?;
            for entry in entries.flatten() {
                let path = entry.path();
                let name = entry.file_name().to_string_lossy().into_owned();
                if let Some(stem) = name.strip_suffix(".target.gz") {
                    macros.push((stem.to_string(), path));
                }
            }
        }
        macros.sort_by(|a, b| a.1.cmp(&b.1));
        let probe = MacroParams::default();
        if let Some((stem, _)) = macros
            .iter()
            .find(|(s, _)| probe.target_weight(s).is_none())
        {
            return Err(SynthError::Format {
                path: dir,
                detail: format!("the macro target {stem:?} names a level that is not known"),
            });
        }
        if macros.is_empty() {
            return Err(SynthError::Format {
                path: dir,
                detail: "no macro targets (*.target.gz)".into(),
            });
        }
        Ok(MakeHuman {
            root,
            base,
            skin,
            macros,
            cache: Mutex::new(HashMap::new()),
            bones,
            weights,
        })
    }

    /// Number of vertices of `base.obj` (what targets and weights index).
    pub fn vertex_count(&self) -> usize {
        self.base.len()
    }

    /// The skin of the base mesh, every vertex of `base.obj` kept (MakeHuman's units).
    pub fn base_skin(&self) -> TriMesh {
        TriMesh {
            positions: self.base.clone(),
            triangles: self.skin.clone(),
        }
    }

    /// The macro targets and their weights for `params`, those of weight zero left out.
    pub fn macro_weights(&self, params: &MacroParams) -> Vec<(&str, f64)> {
        self.macros
            .iter()
            .filter_map(|(stem, _)| {
                let w = params.target_weight(stem)?;
                (w > 0.0).then_some((stem.as_str(), w))
            })
            .collect()
    }

    /// Every vertex of the body for `params`, MakeHuman's units: the base plus the macro
    /// targets, each at its weight.
    pub fn mix(&self, params: &MacroParams) -> Result<Vec<DVec3>, SynthError> {
        params.validate()?;
        let mut positions = self.base.clone();
        for (stem, path) in &self.macros {
            let w = params.target_weight(stem).unwrap_or(0.0);
            if w > 0.0 {
                self.target(path)?.apply(&mut positions, w);
            }
        }
        Ok(positions)
    }

    fn target(&self, path: &Path) -> Result<Arc<Target>, SynthError> {
        if let Some(t) = self.cache.lock().map_err(poisoned)?.get(path) {
            return Ok(t.clone());
        }
        let target = Arc::new(Target::load(path, self.base.len())?);
        self.cache
            .lock()
            .map_err(poisoned)?
            .insert(path.to_path_buf(), target.clone());
        Ok(target)
    }

    /// The training resolution: the skin of the average body decimated to at most about
    /// `faces` triangles over a subset of its vertices.
    pub fn resolution(&self, faces: usize) -> Result<Subset, SynthError> {
        let mesh = TriMesh {
            positions: self.mix(&MacroParams::default())?,
            triangles: self.skin.clone(),
        };
        Subset::decimate(&mesh, faces).map_err(|e| SynthError::Meshing(e.to_string()))
    }

    /// The rig's joints for a mixed body (`positions` as [`MakeHuman::mix`] gives them),
    /// metres, in the order of the rig file.
    pub fn joints(&self, positions: &[DVec3]) -> Vec<SkinJoint> {
        self.bones
            .iter()
            .map(|b| SkinJoint {
                name: b.name.clone(),
                parent: b.parent,
                position: b.head.at(positions) * METRES_PER_UNIT,
            })
            .collect()
    }

    /// The body for `params` at `resolution`, turned to the T-pose and ready to drive.
    pub fn body(
        &self,
        name: &str,
        params: &MacroParams,
        resolution: &Subset,
    ) -> Result<MakeHumanBody, SynthError> {
        let mixed = self.mix(params)?;
        let joints = self.joints(&mixed);
        let mesh = TriMesh {
            positions: resolution
                .kept
                .iter()
                .map(|&v| mixed[v as usize] * METRES_PER_UNIT)
                .collect(),
            triangles: resolution.triangles.clone(),
        };
        let influences = resolution.restrict(&self.weights);
        if let Some(v) = influences.iter().position(Vec::is_empty) {
            return Err(SynthError::Format {
                path: self.root.join(format!("rigs/weights.{RIG}.json")),
                detail: format!(
                    "skin vertex {} has no weights (none, or all zero)",
                    resolution.kept[v]
                ),
            });
        }
        let skin = ImportedSkin { joints, influences };
        // Already metres, Y up and facing +Z: kept at its own height.
        let prepare = PrepareOptions {
            height: None,
            ..PrepareOptions::default()
        };
        let character = RiggedCharacter::from_skin_prepared(
            name.to_string(),
            &mesh,
            &skin,
            &JointMap::cmu_mb(),
            &prepare,
        )
        .map_err(|e| match e {
            SynthError::InvalidOption(d) => SynthError::Format {
                path: self.root.clone(),
                detail: d,
            },
            e => e,
        })?;
        if character.mesh.positions.len() != mesh.positions.len() {
            return Err(SynthError::Meshing(format!(
                "{name}: preparing the skin welded {} of its vertices",
                mesh.positions.len() - character.mesh.positions.len()
            )));
        }
        let softness = softness(&character);
        Ok(MakeHumanBody {
            params: *params,
            character,
            softness,
        })
    }
}

fn poisoned<T>(_: std::sync::PoisonError<T>) -> SynthError {
    SynthError::InvalidOption("a thread reading MakeHuman targets panicked".into())
}

/// Tissue softness per stick bone: the belly softest, then hips and chest, thighs and upper
/// arms; head, hands, shins and feet rigid (the generator's map, section 5).
fn bone_softness(joint: usize) -> f64 {
    use Joint as J;
    const TABLE: [(Joint, f64); 12] = [
        (J::Pelvis, 0.8),
        (J::Spine1, 1.0),
        (J::Spine2, 0.8),
        (J::Spine3, 0.6),
        (J::LeftHip, 0.6),
        (J::RightHip, 0.6),
        (J::LeftShoulder, 0.5),
        (J::RightShoulder, 0.5),
        (J::LeftCollar, 0.3),
        (J::RightCollar, 0.3),
        (J::LeftKnee, 0.15),
        (J::RightKnee, 0.15),
    ];
    TABLE
        .iter()
        .find(|(j, _)| j.index() == joint)
        .map_or(0.0, |(_, s)| *s)
}

fn softness(character: &RiggedCharacter) -> Vec<f64> {
    character
        .weights
        .influences
        .iter()
        .map(|inf| {
            inf.iter()
                .map(|&(b, w)| w * bone_softness(b as usize))
                .sum()
        })
        .collect()
}

/// A MakeHuman body ready to be driven: a [`RiggedCharacter`] (T-posed, the rig's weights)
/// with its parameters and a softness map.
#[derive(Debug, Clone)]
pub struct MakeHumanBody {
    /// Its macro parameters.
    pub params: MacroParams,
    /// The T-posed body, rig and weights.
    pub character: RiggedCharacter,
    /// Tissue softness per vertex, 0 to 1.
    pub softness: Vec<f64>,
}

impl MakeHumanBody {
    /// How soft the body is overall: heavier and less muscular bodies jiggle more.
    pub fn softness_scale(&self) -> f64 {
        0.35 + 0.5 * self.params.weight + 0.25 * (1.0 - self.params.muscle)
    }

    /// What [`Sequence::drive`](super::Sequence::drive) moves. Its `beta` is the average
    /// generated body's at its own height and weight: the generator's other parameters do
    /// not describe it.
    pub fn driven(&self) -> Driven<'_> {
        let c = &self.character;
        Driven {
            mesh: &c.mesh,
            rig: &c.rig,
            weights: &c.weights,
            softness: Some((&self.softness, self.softness_scale())),
            variant: "makehuman",
            height: c.height,
            beta: Beta {
                height: c.height,
                weight: self.params.weight,
                ..Beta::default()
            },
        }
    }
}

/// Vertices and faces per group of an OBJ (faces as written, 0-based, any polygon size).
type Groups = BTreeMap<String, Vec<Vec<u32>>>;

fn read_obj(path: &Path) -> Result<(Vec<DVec3>, Groups), SynthError> {
    let text = std::fs::read_to_string(path).map_err(|source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |n: usize, what: &str| SynthError::Format {
        path: path.to_path_buf(),
        detail: format!("line {}: {what}", n + 1),
    };
    let mut positions = Vec::new();
    let mut groups = Groups::new();
    let mut group = String::new();
    for (n, line) in text.lines().enumerate() {
        let mut fields = line.split_whitespace();
        match fields.next() {
            Some("v") => {
                let mut p = [0.0; 3];
                for x in &mut p {
                    *x = fields
                        .next()
                        .and_then(|f| f.parse::<f64>().ok())
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| bad(n, "a vertex needs three numbers"))?;
                }
                positions.push(DVec3::from_array(p));
            }
            Some("g") => group = fields.next().unwrap_or_default().to_string(),
            Some("f") => {
                let face = fields
                    .map(|f| {
                        let i: i64 = f.split('/').next()?.parse().ok()?;
                        let i = if i < 0 {
                            positions.len() as i64 + i
                        } else {
                            i - 1
                        };
                        (0..positions.len() as i64).contains(&i).then_some(i as u32)
                    })
                    .collect::<Option<Vec<u32>>>()
                    .filter(|f| f.len() >= 3)
                    .ok_or_else(|| bad(n, "a face needs three or more vertices of the file"))?;
                groups.entry(group.clone()).or_default().push(face);
            }
            _ => {}
        }
    }
    Ok((positions, groups))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, SynthError> {
    let text = std::fs::read_to_string(path).map_err(|source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| SynthError::Format {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

fn read_rig(
    path: &Path,
    cubes: &HashMap<&str, Vec<u32>>,
    vertices: usize,
) -> Result<Vec<Bone>, SynthError> {
    let file: BTreeMap<String, RigBoneFile> = read_json(path)?;
    let bad = |detail: String| SynthError::Format {
        path: path.to_path_buf(),
        detail,
    };
    let names: Vec<&String> = file.keys().collect();
    file.iter()
        .map(|(name, b)| {
            let parent =
                match b.parent.as_str() {
                    "" => None,
                    p => Some(names.iter().position(|n| *n == p).ok_or_else(|| {
                        bad(format!("bone {name}: its parent {p:?} is not a bone"))
                    })?),
                };
            let vs = match (
                b.head.strategy.as_str(),
                &b.head.cube_name,
                &b.head.vertex_indices,
            ) {
                ("CUBE", Some(cube), _) => cubes
                    .get(cube.as_str())
                    .cloned()
                    .ok_or_else(|| bad(format!("bone {name}: no helper cube {cube:?}")))?,
                ("MEAN" | "VERTEX", _, Some(vs)) => vs.clone(),
                (s, _, _) => {
                    return Err(bad(format!(
                        "bone {name}: head strategy {s:?} without its data"
                    )));
                }
            };
            if vs.is_empty() || vs.iter().any(|&v| v as usize >= vertices) {
                return Err(bad(format!(
                    "bone {name}: its head names vertices the mesh of {vertices} lacks"
                )));
            }
            Ok(Bone {
                name: name.clone(),
                parent,
                head: Locator::Mean(vs),
            })
        })
        .collect()
}

fn read_weights(
    path: &Path,
    bones: &[Bone],
    vertices: usize,
) -> Result<Vec<Vec<(u16, f64)>>, SynthError> {
    let file: WeightsFile = read_json(path)?;
    let bad = |detail: String| SynthError::Format {
        path: path.to_path_buf(),
        detail,
    };
    let mut per_vertex = vec![Vec::new(); vertices];
    for (bone, pairs) in &file.weights {
        let b = bones
            .iter()
            .position(|x| &x.name == bone)
            .ok_or_else(|| bad(format!("weights for {bone:?}, which the rig lacks")))?;
        for &(v, w) in pairs {
            if v as usize >= vertices {
                return Err(bad(format!(
                    "bone {bone}: vertex {v} of a mesh of {vertices} vertices"
                )));
            }
            if !(w.is_finite() && w >= 0.0) {
                return Err(bad(format!("bone {bone}: vertex {v} has weight {w}")));
            }
            if w > 0.0 {
                per_vertex[v as usize].push((b as u16, w));
            }
        }
    }
    for (v, inf) in per_vertex.iter_mut().enumerate() {
        let sum: f64 = inf.iter().map(|(_, w)| w).sum();
        if inf.is_empty() || !(sum > 0.0) {
            // Only helper geometry may go unweighted; the skin is checked when it is used.
            continue;
        }
        if (sum - 1.0).abs() > 1e-3 {
            return Err(bad(format!("vertex {v}: its weights sum to {sum}, not 1")));
        }
        for (_, w) in inf.iter_mut() {
            *w /= sum;
        }
        inf.sort_by_key(|(b, _)| *b);
    }
    Ok(per_vertex)
}
