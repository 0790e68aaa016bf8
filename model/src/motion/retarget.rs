//! Retargeting BVH skeletons onto the 22-joint stick figure.
//!
//! Each known skeleton family (the converters found in real mocap, see the project's data
//! notes) has a table naming, for every stick joint, the source joint that drives it. The
//! conversion to the stick figure's T-pose rest works on world rotations, so it is
//! independent of what pose a file's zero rotations mean (T-pose, arms down, bones all along
//! +X, Z up...):
//!
//! 1. In the source's zero pose (all rotations zero, every joint frame aligned with the
//!    file's axes) each mapped joint has a rest bone direction `b`, from its driver to the
//!    driver of its child (or to an End Site for leaves). A constant rotation `A_j` maps the
//!    stick figure's T-pose frame onto the source's: `A_j d_j = b` for the stick's T-pose
//!    bone direction `d_j`, and the body's forward (or lateral) axis kept as the second
//!    reference so the twist is consistent between families.
//! 2. Per frame, with `G(t)` the source driver's world rotation and `C` the rotation that
//!    takes the file's up axis to +Y, the stick joint's world rotation is
//!    `R_j(t) = C G(t) A_j`. Hence `R_j(t) d_j = C G(t) b`: every stick bone points where the
//!    source bone points, frame by frame, whatever the source's rest pose was.
//! 3. Local rotations follow as `R_parent^-1 R_j`; unmapped joints stay at rest.
//!
//! Then units go to metres, the MotionBuilder reference frame 0 is dropped, the feet are put
//! on the ground, the clip starts at the origin facing +Z, and it is resampled to 30 fps.

use std::collections::HashMap;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3};

use super::MotionError;
use super::bvh::{Bvh, BvhError, BvhLimits};
use super::clip::{CANONICAL_FPS, Frame, Motion, Pop, heading};
use super::naming;
use super::skeleton::{
    CANONICAL_HEIGHT, JOINT_COUNT, JOINT_NAMES, Joint, PARENTS, PRIMARY_CHILD, Skeleton,
};

/// Known BVH skeleton families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Family {
    /// This project's own export (SMPL joint names, metres).
    Trj,
    /// CMU, cgspeed's "MotionBuilder-friendly" conversion (Hips, LHipJoint, LeftUpLeg...).
    MotionBuilder,
    /// CMU, cgspeed's "DAZ-friendly" conversion (hip, abdomen, chest, lThigh...).
    Daz,
    /// CMU, cgspeed's "3dsMax-friendly" conversion (Hips, LeftHip, Chest, LeftCollar...).
    Max,
    /// CMU ASF bone names (hip, lfemur, ltibia, lhumerus...).
    AmcNamed,
    /// Mixamo-style names (Hips, Spine, Spine1, Spine2, LeftUpLeg...), e.g. Rokoko exports.
    Mixamo,
    /// Meta/FAIR 27-joint skeleton (Hips, Spine..Spine3, LeftHandEnd...), Z up.
    Meta27,
    /// No family table fits: the joints were mapped by the generic matcher
    /// ([`crate::motion::naming`]) from their names' sides and body-part words and the tree;
    /// [`ImportReport::convention`] names the convention the names look like.
    Generic,
}

impl Family {
    /// Short human-readable name.
    pub fn name(self) -> &'static str {
        match self {
            Family::Trj => "TRJ/SMPL 22-joint",
            Family::MotionBuilder => "CMU MotionBuilder (cgspeed)",
            Family::Daz => "CMU DAZ (cgspeed)",
            Family::Max => "CMU 3dsMax (cgspeed)",
            Family::AmcNamed => "CMU ASF/AMC-named",
            Family::Mixamo => "Mixamo-named (e.g. Rokoko)",
            Family::Meta27 => "Meta/FAIR 27-joint",
            Family::Generic => "generic (body-part names and tree)",
        }
    }
}

impl std::fmt::Display for Family {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a stick joint's rest bone ends in the source skeleton.
#[derive(Debug, Clone, Copy)]
enum End {
    /// At the driver of the next stick joint along the bone (the default for inner joints).
    Child,
    /// At the driver's End Site, or its first descendant away from it (default for feet).
    Site,
    /// No bone of its own: the source's zero pose is taken as the T-pose of this joint
    /// relative to its parent (default for head and wrists, whose source bones lead to eyes
    /// or fingers and are not reliable directions).
    Inherit,
}

/// How file units become metres.
#[derive(Debug, Clone, Copy)]
enum Units {
    /// A fixed scale, metres per file unit.
    Scale(f64),
    /// Unknown units: scale so the legs are as long as the canonical body's.
    NormaliseLegs,
    /// Unknown units: the common unit (metre, decimetre, centimetre, millimetre, inch,
    /// foot, CMU's) that makes the legs a human's (see [`guess_units`]).
    FromProportions,
}

/// Units a skeleton may be in, metres per unit, with their names: the candidates of
/// [`Units::FromProportions`].
const UNIT_CANDIDATES: [(f64, &str); 7] = [
    (1.0, "metres"),
    (0.1, "decimetres"),
    (0.01, "centimetres"),
    (0.001, "millimetres"),
    (0.0254, "inches"),
    (0.3048, "feet"),
    (CMU_UNIT, "CMU units (1/0.45 inch)"),
];

/// Body heights (metres, from the legs) an import takes as a human's.
pub const PLAUSIBLE_HEIGHT: std::ops::RangeInclusive<f64> = 0.5..=2.5;

/// Header frame rates (fps) an import takes literally; outside them the header is refused
/// unless [`ImportOptions::source_fps`] gives the rate.
pub const PLAUSIBLE_FPS: std::ops::RangeInclusive<f64> = 10.0..=1000.0;

/// The unit that makes legs `leg_units` long (hip to ankle, file units) a body nearest
/// 1.7 m tall (on a log scale), with its name and the height; `None` when even that
/// body's height is outside [`PLAUSIBLE_HEIGHT`].
fn guess_units(leg_units: f64) -> Option<(f64, &'static str, f64)> {
    let canonical_leg = Skeleton::canonical().leg_length();
    UNIT_CANDIDATES
        .iter()
        .map(|&(m, name)| (m, name, leg_units * m * CANONICAL_HEIGHT / canonical_leg))
        .filter(|(_, _, h)| h.is_finite() && *h > 0.0)
        .min_by(|a, b| (a.2 / 1.7).ln().abs().total_cmp(&(b.2 / 1.7).ln().abs()))
        .filter(|(_, _, h)| PLAUSIBLE_HEIGHT.contains(h))
}

/// CMU's ASF length unit: 1/0.45 inch.
const CMU_UNIT: f64 = 0.0254 / 0.45;

struct Spec {
    family: Family,
    /// Normalised driver name per stick joint ("" = the family has none).
    drivers: [&'static str; JOINT_COUNT],
    /// Other joints the family is known to have (pivots, fingers, toes, eyes).
    extra: &'static [&'static str],
    units: Units,
    /// Whether frame 0 is a reference pose, not motion.
    reference_frame: bool,
}

#[rustfmt::skip]
const SPECS: &[Spec] = &[
    Spec {
        family: Family::Trj,
        drivers: [
            "pelvis", "lefthip", "righthip", "spine1", "leftknee", "rightknee", "spine2",
            "leftankle", "rightankle", "spine3", "leftfoot", "rightfoot", "neck",
            "leftcollar", "rightcollar", "head", "leftshoulder", "rightshoulder",
            "leftelbow", "rightelbow", "leftwrist", "rightwrist",
        ],
        extra: &[],
        units: Units::Scale(1.0),
        reference_frame: false,
    },
    Spec {
        family: Family::MotionBuilder,
        drivers: [
            "hips", "leftupleg", "rightupleg", "lowerback", "leftleg", "rightleg", "spine",
            "leftfoot", "rightfoot", "spine1", "lefttoebase", "righttoebase", "neck",
            "leftshoulder", "rightshoulder", "head", "leftarm", "rightarm", "leftforearm",
            "rightforearm", "lefthand", "righthand",
        ],
        extra: &[
            "lhipjoint", "rhipjoint", "neck1", "leftfingerbase", "lefthandindex1", "lthumb",
            "rightfingerbase", "righthandindex1", "rthumb",
        ],
        units: Units::Scale(CMU_UNIT),
        reference_frame: true,
    },
    Spec {
        family: Family::Daz,
        drivers: [
            "hip", "lthigh", "rthigh", "abdomen", "lshin", "rshin", "abdomen", "lfoot", "rfoot",
            "chest", "lfoot", "rfoot", "neck", "lcollar", "rcollar", "head", "lshldr",
            "rshldr", "lforearm", "rforearm", "lhand", "rhand",
        ],
        extra: &[
            "lbuttock", "rbuttock", "lefteye", "righteye", "lthumb1", "lthumb2", "lindex1",
            "lindex2", "lmid1", "lmid2", "lring1", "lring2", "lpinky1", "lpinky2", "rthumb1",
            "rthumb2", "rindex1", "rindex2", "rmid1", "rmid2", "rring1", "rring2", "rpinky1",
            "rpinky2",
        ],
        units: Units::Scale(0.01),
        reference_frame: false,
    },
    Spec {
        family: Family::Max,
        drivers: [
            "hips", "lefthip", "righthip", "lowerback", "leftknee", "rightknee", "chest",
            "leftankle", "rightankle", "chest2", "lefttoe", "righttoe", "lowerneck",
            "leftcollar", "rightcollar", "head", "leftshoulder", "rightshoulder", "leftelbow",
            "rightelbow", "leftwrist", "rightwrist",
        ],
        extra: &[
            "lhipjoint", "rhipjoint", "neck", "lhand", "lfingers", "lthumb", "rhand",
            "rfingers", "rthumb",
        ],
        units: Units::Scale(CMU_UNIT),
        reference_frame: false,
    },
    Spec {
        family: Family::AmcNamed,
        drivers: [
            "hip", "lfemur", "rfemur", "lowerback", "ltibia", "rtibia", "upperback", "lfoot",
            "rfoot", "thorax", "ltoes", "rtoes", "lowerneck", "lclavicle", "rclavicle",
            "head", "lhumerus", "rhumerus", "lradius", "rradius", "lwrist", "rwrist",
        ],
        extra: &[
            "lhipjoint", "rhipjoint", "upperneck", "lhand", "lfingers", "lthumb", "rhand",
            "rfingers", "rthumb",
        ],
        units: Units::Scale(CMU_UNIT),
        reference_frame: false,
    },
    Spec {
        family: Family::Meta27,
        drivers: [
            "hips", "leftupleg", "rightupleg", "spine", "leftleg", "rightleg", "spine1",
            "leftfoot", "rightfoot", "spine3", "lefttoebase", "righttoebase", "neck",
            "leftshoulder", "rightshoulder", "head", "leftarm", "rightarm", "leftforearm",
            "rightforearm", "lefthand", "righthand",
        ],
        extra: &[
            "spine2", "lefthandend", "lefthandthumb1", "righthandend", "righthandthumb1",
        ],
        units: Units::NormaliseLegs,
        reference_frame: false,
    },
    Spec {
        family: Family::Mixamo,
        drivers: [
            "hips", "leftupleg", "rightupleg", "spine", "leftleg", "rightleg", "spine1",
            "leftfoot", "rightfoot", "spine2", "lefttoebase", "righttoebase", "neck",
            "leftshoulder", "rightshoulder", "head", "leftarm", "rightarm", "leftforearm",
            "rightforearm", "lefthand", "righthand",
        ],
        extra: &[
            "lefttoeend", "righttoeend", "headtopend", "lefteye", "righteye",
            "leftinhandindex", "leftinhandmiddle", "leftinhandring", "leftinhandpinky",
            "lefthandthumb1", "lefthandthumb2", "lefthandthumb3", "lefthandthumb4",
            "lefthandindex1", "lefthandindex2", "lefthandindex3", "lefthandindex4",
            "lefthandmiddle1", "lefthandmiddle2", "lefthandmiddle3", "lefthandmiddle4",
            "lefthandring1", "lefthandring2", "lefthandring3", "lefthandring4",
            "lefthandpinky1", "lefthandpinky2", "lefthandpinky3", "lefthandpinky4",
            "rightinhandindex", "rightinhandmiddle", "rightinhandring", "rightinhandpinky",
            "righthandthumb1", "righthandthumb2", "righthandthumb3", "righthandthumb4",
            "righthandindex1", "righthandindex2", "righthandindex3", "righthandindex4",
            "righthandmiddle1", "righthandmiddle2", "righthandmiddle3", "righthandmiddle4",
            "righthandring1", "righthandring2", "righthandring3", "righthandring4",
            "righthandpinky1", "righthandpinky2", "righthandpinky3", "righthandpinky4",
        ],
        units: Units::Scale(0.01),
        reference_frame: false,
    },
];

/// Fewest stick joints (besides the pelvis) that must map for an import to go ahead.
const MIN_MAPPED: usize = 8;

/// Options of a BVH import.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// Output frame rate; `None` keeps the source rate. Default 30 fps.
    pub output_fps: Option<f64>,
    /// Source frame rate to use instead of the header's (for files whose `Frame Time` is
    /// wrong, such as the CMU salsa clip that really is 60 fps).
    pub source_fps: Option<f64>,
    /// Metres per file unit, instead of the family's known scale.
    pub metres_per_unit: Option<f64>,
    /// Drop frame 0 as a reference pose: `None` decides by family and content.
    pub drop_reference_frame: Option<bool>,
    /// Shift the root vertically so the feet touch `y = 0` when they are lowest.
    pub ground: bool,
    /// Move the clip so its first frame's pelvis is above the origin.
    pub recenter: bool,
    /// Turn the clip about the vertical so its first frame's pelvis faces +Z.
    pub face_forward: bool,
    /// Mend one-frame pops over this many degrees ([`Motion::without_pops`], after
    /// resampling), each named in the report's warnings; `None` keeps the capture as it is
    /// and only warns. A game that plays a clip wants the glitch gone, and so does a dataset
    /// whose ground truth should not twist a limb for one frame (`trj synth --repair-pops`).
    pub repair_pops: Option<f64>,
    /// Import a clip even though a hip, knee, shoulder or elbow has no source joint (those
    /// stay at rest, with a warning). Off by default: such a clip is refused with
    /// [`ImportError::UnmappedLimbs`], since it would play a limb frozen.
    pub allow_partial: bool,
    /// Parser limits.
    pub limits: BvhLimits,
}

/// A joint turning further than this for one frame and back is warned of as a pop.
pub const POP_DEGREES: f64 = 60.0;

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            output_fps: Some(CANONICAL_FPS),
            source_fps: None,
            metres_per_unit: None,
            drop_reference_frame: None,
            ground: true,
            recenter: true,
            face_forward: true,
            repair_pops: None,
            allow_partial: false,
            limits: BvhLimits::default(),
        }
    }
}

/// Why an import failed.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The file is not valid BVH.
    #[error(transparent)]
    Bvh(#[from] BvhError),
    /// The skeleton matches no known family well enough.
    #[error(
        "unknown skeleton: only {mapped} of the 22 stick-figure joints could be mapped \
         (best guess: {best}); stick joints without a source: {missing}; source joints \
         not recognised: {unrecognised}",
        missing = .unmapped.join(", "),
        unrecognised = if .unrecognised.is_empty() { "none".to_string() } else { .unrecognised.join(", ") }
    )]
    UnknownSkeleton {
        /// Family that matched best.
        best: Family,
        /// Stick joints that did map.
        mapped: usize,
        /// Stick joints with no source joint.
        unmapped: Vec<&'static str>,
        /// Source joints that no family table knows.
        unrecognised: Vec<String>,
    },
    /// A hip, knee, shoulder or elbow has no source joint: the clip would play that limb
    /// frozen at rest. [`ImportOptions::allow_partial`] imports it anyway.
    #[error(
        "no source joint for {missing} in this {convention} skeleton: the clip would play \
         them frozen at rest, so it is refused (allow_partial imports it anyway); the file's \
         joints: {joints}",
        missing = .missing.join(", "),
        joints = .joints.join(", ")
    )]
    UnmappedLimbs {
        /// The convention the names were read as (a family's name, or the generic
        /// matcher's guess).
        convention: String,
        /// The limb stick joints without a source (of hips, knees, shoulders, elbows).
        missing: Vec<&'static str>,
        /// Every joint name of the file.
        joints: Vec<String>,
    },
    /// The header's frame rate makes no sense for motion capture.
    #[error(
        "implausible frame rate: the header's Frame Time of {frame_time} s means \
         {header_fps:.3} fps, outside {lo}-{hi} fps; pass the real rate as source_fps \
         (--source-fps) to import it",
        lo = PLAUSIBLE_FPS.start(),
        hi = PLAUSIBLE_FPS.end()
    )]
    ImplausibleFrameRate {
        /// Frames per second the header declares.
        header_fps: f64,
        /// The header's `Frame Time`, seconds.
        frame_time: f64,
    },
    /// An option value is unusable.
    #[error("invalid import option: {0}")]
    InvalidOption(String),
    /// The motion could not be built (e.g. every frame dropped).
    #[error(transparent)]
    Motion(#[from] MotionError),
}

/// How one stick joint was mapped.
#[derive(Debug, Clone, PartialEq)]
pub struct JointMapping {
    /// The stick joint.
    pub joint: Joint,
    /// The source joint whose rotation drives it (`None`: held at rest).
    pub source: Option<String>,
    /// Source joints between the parent's driver and this one, whose rotations are folded
    /// into this joint (e.g. `LHipJoint` for MotionBuilder's left hip).
    pub merged: Vec<String>,
}

/// What an import did.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    /// Detected skeleton family.
    pub family: Family,
    /// The naming convention: the family's name, or for [`Family::Generic`] the
    /// convention the names look like (`Unity Humanoid`, `3ds Max Biped`...).
    pub convention: String,
    /// Mapping of all 22 stick joints, in index order.
    pub mapping: Vec<JointMapping>,
    /// Source joints known to the family but not used (fingers, toes, eyes).
    pub dropped: Vec<String>,
    /// Source joints not known to the family (ignored).
    pub unrecognised: Vec<String>,
    /// Things a person should know (partial mapping, guessed units, pops...).
    pub warnings: Vec<String>,
    /// Joints that turned away for one frame and back ([`Motion::pops`], frames of the
    /// imported motion): mended when [`ImportOptions::repair_pops`] is set, else kept.
    pub pops: Vec<Pop>,
    /// Frames in the file.
    pub source_frames: usize,
    /// Frame rate declared by the header.
    pub header_fps: f64,
    /// Frame rate used for the source (the header's or the override).
    pub source_fps: f64,
    /// Frame rate of the imported motion.
    pub output_fps: f64,
    /// Whether frame 0 was dropped as a reference pose.
    pub dropped_reference_frame: bool,
    /// Whether the source's T-pose was taken from that reference frame (otherwise it was
    /// built from the zero pose's bone directions).
    pub rest_from_reference_frame: bool,
    /// Metres per file unit used.
    pub metres_per_unit: f64,
    /// Estimated standing height of the source body, metres (the stick figure of the
    /// imported motion has this height).
    pub source_height: f64,
    /// The file's up axis, e.g. `+Y` or `+Z`.
    pub up_axis: String,
    /// Vertical shift applied to put the feet on the ground, metres (small when the file's
    /// floor is at zero and the units are right).
    pub ground_lift: f64,
}

/// An imported motion with its report.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The motion on the stick figure.
    pub motion: Motion,
    /// What was done.
    pub report: ImportReport,
}

/// Lower-case, drop any namespace (`mixamorig:`), keep only letters and digits.
fn normalise(name: &str) -> String {
    let base = name.rsplit(':').next().unwrap_or(name);
    let mut s: String = base
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .map(|c| c.to_ascii_lowercase())
        .collect();
    if let Some(rest) = s.strip_prefix("mixamorig") {
        s = rest.to_string();
    }
    s
}

/// Detects the family of a parsed BVH: the table that recognises most of its joints, and
/// between tables that recognise as many, the one that finds drivers for more stick joints
/// (see `ranked_specs`); [`Family::Generic`] when the generic matcher maps more of the
/// limbs, or more joints besides the spine (see `choose`). Returns the family and how many
/// source joints it recognised.
pub fn detect_family(bvh: &Bvh) -> (Family, usize) {
    let c = choose(bvh);
    (c.family, c.recognised)
}

/// The mapping an import goes with: a family table's, or the generic matcher's.
struct Choice {
    family: Family,
    convention: String,
    /// Source joint per stick joint (the pelvis may be `None`: the root is used then).
    driver: [Option<usize>; JOINT_COUNT],
    units: Units,
    reference_frame: bool,
    /// Source joints the mapping does not know.
    unrecognised: Vec<String>,
    /// Source joints the mapping knows.
    recognised: usize,
    /// Other family tables that fit as well as the one taken.
    tied: Vec<&'static str>,
}

/// Picks the mapping: the best family table, unless the generic matcher
/// ([`naming::match_tree`]) finds drivers for more of the limbs (hips, knees, shoulders,
/// elbows), or as many limbs and more stick joints in all, where those are not only spine
/// joints of a file whose every joint the table knows (a bare Mixamo skeleton without
/// `Spine2` stays a family file: the table's spine is the family's convention).
fn choose(bvh: &Bvh) -> Choice {
    let ranked = ranked_specs(bvh);
    let spec = ranked[0].0;
    let mut by_name: HashMap<String, usize> = HashMap::new();
    for (i, j) in bvh.joints.iter().enumerate() {
        by_name.entry(normalise(&j.name)).or_insert(i);
    }
    let mut exact: [Option<usize>; JOINT_COUNT] = [None; JOINT_COUNT];
    for j in 0..JOINT_COUNT {
        let n = spec.drivers[j];
        if !n.is_empty() {
            exact[j] = by_name.get(n).copied();
        }
    }
    let exact_unrecognised: Vec<String> = bvh
        .joints
        .iter()
        .filter(|j| {
            let n = normalise(&j.name);
            !spec.drivers.contains(&n.as_str()) && !spec.extra.contains(&n.as_str())
        })
        .map(|j| j.name.clone())
        .collect();

    let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    let generic = naming::match_tree(naming::Tree {
        names: &names,
        parents: &parents,
    });
    let limbs = |d: &[Option<usize>; JOINT_COUNT]| {
        naming::LIMB_JOINTS
            .iter()
            .filter(|j| d[j.index()].is_some())
            .count()
    };
    let total = |d: &[Option<usize>; JOINT_COUNT]| d.iter().skip(1).flatten().count();
    let spine_only_extra = (1..JOINT_COUNT).all(|j| {
        exact[j].is_some()
            || generic.drivers[j].is_none()
            || matches!(Joint::ALL[j], Joint::Spine1 | Joint::Spine2 | Joint::Spine3)
    });
    let use_generic = limbs(&generic.drivers) > limbs(&exact)
        || (limbs(&generic.drivers) == limbs(&exact)
            && total(&generic.drivers) > total(&exact)
            && !(spine_only_extra && exact_unrecognised.is_empty()));
    if !use_generic {
        let tied = ranked
            .iter()
            .filter(|(_, f)| *f == ranked[0].1 && f.recognised > 0)
            .map(|(s, _)| s.family.name())
            .collect();
        return Choice {
            family: spec.family,
            convention: spec.family.name().to_string(),
            driver: exact,
            units: spec.units,
            reference_frame: spec.reference_frame,
            unrecognised: exact_unrecognised,
            recognised: ranked[0].1.recognised,
            tied,
        };
    }
    // Joints the generic matcher does not read as a body part, other than those below a
    // mapped hand, foot or head (fingers, toe ends, eyes: dropped, not unknown).
    let ends: Vec<usize> = [
        Joint::Head,
        Joint::LeftWrist,
        Joint::RightWrist,
        Joint::LeftFoot,
        Joint::RightFoot,
        Joint::LeftAnkle,
        Joint::RightAnkle,
    ]
    .iter()
    .filter_map(|j| generic.drivers[j.index()])
    .collect();
    let below_end = |mut i: usize| -> bool {
        while let Some(p) = bvh.joints[i].parent {
            if ends.contains(&p) {
                return true;
            }
            i = p;
        }
        false
    };
    let used: Vec<usize> = generic.drivers.iter().flatten().copied().collect();
    let unknown: Vec<usize> = (0..bvh.joints.len())
        .filter(|&i| generic.parsed[i].part == naming::Part::Other)
        .filter(|&i| !used.contains(&i) && !below_end(i))
        .collect();
    Choice {
        family: Family::Generic,
        convention: generic.convention.to_string(),
        driver: generic.drivers,
        units: Units::FromProportions,
        reference_frame: false,
        unrecognised: unknown
            .iter()
            .map(|&i| bvh.joints[i].name.clone())
            .collect(),
        recognised: bvh.joints.len() - unknown.len(),
        tied: Vec::new(),
    }
}

/// How well one family's table fits a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Fit {
    /// Source joints the table knows (as a driver or an extra).
    recognised: usize,
    /// Stick joints whose driver the file has.
    mapped: usize,
}

fn fit(spec: &Spec, names: &[String]) -> Fit {
    let known = |n: &str| spec.drivers.contains(&n) || spec.extra.contains(&n);
    Fit {
        recognised: names.iter().filter(|n| known(n.as_str())).count(),
        mapped: spec
            .drivers
            .iter()
            .filter(|d| !d.is_empty() && names.iter().any(|n| n.as_str() == **d))
            .count(),
    }
}

/// Every family with its fit, best first. Tables that know as many of the file's joints are
/// told apart by the drivers found: Meta27's table knows every Mixamo name, so a bare
/// 22-joint Mixamo file is recognised as well by both, but it lacks Meta27's own Spine3
/// driver and maps one stick joint fewer there. The sort is stable: only a file that fits
/// two tables equally on both counts falls back to the table order.
fn ranked_specs(bvh: &Bvh) -> Vec<(&'static Spec, Fit)> {
    let names: Vec<String> = bvh.joints.iter().map(|j| normalise(&j.name)).collect();
    let mut ranked: Vec<(&'static Spec, Fit)> = SPECS.iter().map(|s| (s, fit(s, &names))).collect();
    ranked.sort_by_key(|(_, f)| std::cmp::Reverse(*f));
    ranked
}

/// Reads and imports a BVH file. A MOTION block with more values than the header's
/// `Frames:` declares is read up to the declared frames, with a warning (as most readers
/// do); fewer values than declared is an error.
pub fn import_bvh_file(
    path: impl AsRef<Path>,
    options: &ImportOptions,
) -> Result<Imported, ImportError> {
    let path = path.as_ref();
    match Bvh::from_file_with_limits(path, &options.limits) {
        Err(BvhError::FrameCountMismatch {
            declared,
            channels,
            expected,
            found,
        }) if found > expected => {
            let original = BvhError::FrameCountMismatch {
                declared,
                channels,
                expected,
                found,
            };
            let Ok(bytes) = std::fs::read(path) else {
                return Err(original.into());
            };
            let Ok(text) = std::str::from_utf8(&bytes) else {
                return Err(original.into());
            };
            let (bvh, notes) = parse_lenient(text, &options.limits)?;
            retarget_noted(&bvh, options, notes)
        }
        other => retarget(&other?, options),
    }
}

/// Parses and imports BVH text (extra frames past the header's count as for
/// [`import_bvh_file`]).
pub fn import_bvh_str(text: &str, options: &ImportOptions) -> Result<Imported, ImportError> {
    let (bvh, notes) = parse_lenient(text, &options.limits)?;
    retarget_noted(&bvh, options, notes)
}

/// Parses BVH text; when the MOTION block holds more values than the header declares,
/// parses the text cut after the declared frames and says so.
fn parse_lenient(text: &str, limits: &BvhLimits) -> Result<(Bvh, Vec<String>), ImportError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    match Bvh::parse_with_limits(text, limits) {
        Err(BvhError::FrameCountMismatch {
            declared,
            channels,
            expected,
            found,
        }) if found > expected => {
            let original = BvhError::FrameCountMismatch {
                declared,
                channels,
                expected,
                found,
            };
            let Some((cut, extra)) = cut_after_values(text, expected) else {
                return Err(original.into());
            };
            let Ok(bvh) = Bvh::parse_with_limits(&text[..cut], limits) else {
                return Err(original.into());
            };
            let frames = if channels > 0 {
                format!(
                    "{} more frame{}{}",
                    extra / channels,
                    if extra / channels == 1 { "" } else { "s" },
                    if extra % channels == 0 {
                        String::new()
                    } else {
                        format!(" and {} values", extra % channels)
                    }
                )
            } else {
                format!("{extra} more values")
            };
            let note = format!(
                "the MOTION block holds {frames} than the header's `Frames: {declared}`: \
                 the declared {declared} frames are imported, the rest ignored"
            );
            Ok((bvh, vec![note]))
        }
        other => Ok((other?, Vec::new())),
    }
}

/// Byte offset just after the `expected`-th value of the MOTION block, and how many
/// whitespace-separated tokens follow it; `None` if the block cannot be found.
fn cut_after_values(text: &str, expected: usize) -> Option<(usize, usize)> {
    let mut tokens = text
        .split(|c: char| c.is_ascii_whitespace())
        .scan(0usize, |pos, tok| {
            let start = *pos;
            *pos += tok.len() + 1;
            Some((start, tok))
        })
        .filter(|(_, t)| !t.is_empty());
    // The MOTION keyword followed by `Frames`.
    let mut prev_motion = false;
    loop {
        let (_, t) = tokens.next()?;
        if prev_motion && t.to_ascii_lowercase().starts_with("frames") {
            break;
        }
        prev_motion = t.eq_ignore_ascii_case("MOTION");
    }
    // Then `Frame Time:` and its value, the colon glued to either side or alone.
    loop {
        let (_, t) = tokens.next()?;
        let lower = t.to_ascii_lowercase();
        if let Some(i) = lower.find("time") {
            let after = &lower[i + 4..];
            if after.len() > 1 && after.starts_with(':') {
                break; // `Time:0.033`
            }
            if after != ":" {
                // `Time` then `:` or `:0.033`.
                let (_, t) = tokens.next()?;
                if t.len() > 1 && t.starts_with(':') {
                    break;
                }
            }
            tokens.next()?; // the value
            break;
        }
    }
    let mut end = None;
    for _ in 0..expected {
        let (start, t) = tokens.next()?;
        end = Some(start + t.len());
    }
    let end = end?;
    Some((end, tokens.count()))
}

/// Two-vector frame: columns `[p, s orthogonalised, p x s]`.
fn basis(p: DVec3, s: DVec3) -> DMat3 {
    let p = p.normalize();
    let mut s = s - p * p.dot(s);
    if s.length_squared() < 1e-12 {
        s = p.any_orthonormal_vector();
    }
    let s = s.normalize();
    DMat3::from_cols(p, s, p.cross(s))
}

fn axis_name(v: DVec3) -> String {
    let a = v.abs();
    let (c, x) = if a.x >= a.y && a.x >= a.z {
        ('X', v.x)
    } else if a.y >= a.z {
        ('Y', v.y)
    } else {
        ('Z', v.z)
    };
    format!("{}{c}", if x >= 0.0 { '+' } else { '-' })
}

fn snap_axis(v: DVec3) -> DVec3 {
    let a = v.abs();
    if a.x >= a.y && a.x >= a.z {
        DVec3::X * v.x.signum()
    } else if a.y >= a.z {
        DVec3::Y * v.y.signum()
    } else {
        DVec3::Z * v.z.signum()
    }
}

/// Retargets a parsed BVH onto the stick figure.
pub fn retarget(bvh: &Bvh, options: &ImportOptions) -> Result<Imported, ImportError> {
    retarget_noted(bvh, options, Vec::new())
}

/// [`retarget`], the report's warnings starting with `notes` (from the parsing).
fn retarget_noted(
    bvh: &Bvh,
    options: &ImportOptions,
    notes: Vec<String>,
) -> Result<Imported, ImportError> {
    for (what, v) in [
        ("output fps", options.output_fps),
        ("source fps", options.source_fps),
        ("metres per unit", options.metres_per_unit),
        ("the pops' turn", options.repair_pops),
    ] {
        if let Some(v) = v
            && !(v.is_finite() && v > 0.0)
        {
            return Err(ImportError::InvalidOption(format!(
                "{what} must be positive, got {v}"
            )));
        }
    }
    let mut warnings = notes;
    // The header's rate, checked for sense before anything else is done with it.
    let header_fps = bvh.fps();
    let plausible_fps = (PLAUSIBLE_FPS.start() * (1.0 - 1e-9)..=PLAUSIBLE_FPS.end() * (1.0 + 1e-9))
        .contains(&header_fps);
    match (plausible_fps, options.source_fps) {
        (true, _) => {}
        (false, None) => {
            return Err(ImportError::ImplausibleFrameRate {
                header_fps,
                frame_time: bvh.frame_time,
            });
        }
        (false, Some(given)) => warnings.push(format!(
            "the header's Frame Time of {} s ({header_fps:.3} fps) is implausible; \
             the given {given} fps is used",
            bvh.frame_time
        )),
    }
    let choice = choose(bvh);
    // Nothing in the names tells these families apart: say which was taken, since the
    // families differ in units and in which joint drives the chest.
    if let [first @ .., last] = choice.tied.as_slice()
        && !first.is_empty()
    {
        warnings.push(format!(
            "the joint names fit the {} and {last} tables equally well: imported as {}",
            first.join(", "),
            choice.family.name()
        ));
    }
    if choice.family == Family::Generic {
        warnings.push(format!(
            "no family table fits: joints matched by their names' sides and body parts and \
             the tree, read as {} names",
            choice.convention
        ));
    }

    let mut driver = choice.driver;
    if driver[0].is_none() {
        // The root is the pelvis in every mocap file we know of.
        driver[0] = Some(0);
        warnings.push(format!(
            "no pelvis joint by name; using the root `{}`",
            bvh.joints[0].name
        ));
    }
    let mapped = driver.iter().skip(1).filter(|d| d.is_some()).count();
    let unmapped: Vec<&'static str> = (0..JOINT_COUNT)
        .filter(|&j| driver[j].is_none())
        .map(|j| JOINT_NAMES[j])
        .collect();
    let unrecognised = choice.unrecognised.clone();
    if mapped < MIN_MAPPED {
        return Err(ImportError::UnknownSkeleton {
            best: choice.family,
            mapped: mapped + 1,
            unmapped,
            unrecognised,
        });
    }
    let missing_limbs: Vec<&'static str> = naming::LIMB_JOINTS
        .iter()
        .filter(|j| driver[j.index()].is_none())
        .map(|j| j.name())
        .collect();
    if !missing_limbs.is_empty() {
        if !options.allow_partial {
            return Err(ImportError::UnmappedLimbs {
                convention: choice.convention.clone(),
                missing: missing_limbs,
                joints: bvh.joints.iter().map(|j| j.name.clone()).collect(),
            });
        }
        warnings.push(format!(
            "allow_partial: {} have no source joint and stay frozen at rest",
            missing_limbs.join(", ")
        ));
    }
    if !unmapped.is_empty() {
        warnings.push(format!(
            "partial skeleton: held at rest: {}",
            unmapped.join(", ")
        ));
    }

    // Zero-pose geometry of the source (file axes and units).
    let rest: Vec<DVec3> = bvh.global_pose(None).iter().map(|g| g.0).collect();
    let children = bvh.children();
    let is_ancestor = |a: usize, mut b: usize| -> bool {
        while let Some(p) = bvh.joints[b].parent {
            if p == a {
                return true;
            }
            b = p;
        }
        false
    };
    let pos = |j: Joint| driver[j.index()].map(|d| rest[d]);

    // Units and body size from the legs (so stick legs match source legs: no foot skating).
    let mut legs = Vec::new();
    for (h, k, a) in [
        (Joint::LeftHip, Joint::LeftKnee, Joint::LeftAnkle),
        (Joint::RightHip, Joint::RightKnee, Joint::RightAnkle),
    ] {
        if let (Some(h), Some(k), Some(a)) = (pos(h), pos(k), pos(a)) {
            legs.push(h.distance(k) + k.distance(a));
        }
    }
    let leg_units = if legs.is_empty() {
        None
    } else {
        Some(legs.iter().sum::<f64>() / legs.len() as f64)
    }
    .filter(|l| *l > 0.0);
    let canonical = Skeleton::canonical();
    let normalise_legs = |l: f64, warnings: &mut Vec<String>| {
        warnings.push(format!(
            "file units unknown for the {} family: scaled to a {:.2} m body",
            choice.family.name(),
            CANONICAL_HEIGHT
        ));
        canonical.leg_length() / l
    };
    let leg_height = |l: f64, m: f64| l * m * CANONICAL_HEIGHT / canonical.leg_length();
    let metres_per_unit = match (options.metres_per_unit, choice.units, leg_units) {
        (Some(m), _, _) => m,
        (None, Units::Scale(m), Some(l)) if !(0.5..=2.6).contains(&leg_height(l, m)) => {
            // The family's units make no human of these legs: the file was written in
            // other units than the family's usual ones.
            match guess_units(l) {
                Some((g, name, h)) => {
                    warnings.push(format!(
                        "the {} family's units ({m} m per unit) make a {:.2} m body of \
                         these legs ({l:.3} units hip to ankle): read as {name} instead, a \
                         {h:.2} m body",
                        choice.family.name(),
                        leg_height(l, m)
                    ));
                    g
                }
                None => m,
            }
        }
        (None, Units::Scale(m), _) => m,
        (None, Units::NormaliseLegs, Some(l)) => normalise_legs(l, &mut warnings),
        (None, Units::FromProportions, Some(l)) => match guess_units(l) {
            Some((g, name, h)) => {
                warnings.push(format!(
                    "file units not fixed by the names: legs of {l:.3} units (hip to ankle) \
                     read as {name}, a {h:.2} m body"
                ));
                g
            }
            None => {
                let heights: Vec<String> = UNIT_CANDIDATES
                    .iter()
                    .map(|&(m, name)| format!("{:.2} m in {name}", leg_height(l, m)))
                    .collect();
                warnings.push(format!(
                    "legs of {l:.3} units (hip to ankle) make no {:.1}-{:.1} m body in any \
                     common unit ({})",
                    PLAUSIBLE_HEIGHT.start(),
                    PLAUSIBLE_HEIGHT.end(),
                    heights.join(", ")
                ));
                normalise_legs(l, &mut warnings)
            }
        },
        (None, Units::NormaliseLegs | Units::FromProportions, None) => {
            return Err(ImportError::InvalidOption(
                "file units unknown and no legs to measure: pass metres_per_unit".into(),
            ));
        }
    };
    let source_height = match leg_units {
        Some(l) => {
            let h = l * metres_per_unit * CANONICAL_HEIGHT / canonical.leg_length();
            if (0.5..=2.6).contains(&h) {
                h
            } else {
                warnings.push(format!(
                    "implausible body height {h:.2} m from the legs (check units); using {CANONICAL_HEIGHT} m"
                ));
                CANONICAL_HEIGHT
            }
        }
        None => {
            warnings.push(format!("no legs to measure; assuming {CANONICAL_HEIGHT} m"));
            CANONICAL_HEIGHT
        }
    };
    let skeleton = Skeleton::with_height(source_height)?;

    // Body axes in the zero pose: lateral (left) and up, for the pelvis and for twist.
    let lateral = match (pos(Joint::LeftHip), pos(Joint::RightHip)) {
        (Some(l), Some(r)) if l.distance(r) > 0.0 => (l - r).normalize(),
        _ => match (pos(Joint::LeftShoulder), pos(Joint::RightShoulder)) {
            (Some(l), Some(r)) if l.distance(r) > 0.0 => (l - r).normalize(),
            _ => DVec3::X,
        },
    };
    let leg_down = [
        (Joint::LeftHip, Joint::LeftKnee),
        (Joint::RightHip, Joint::RightKnee),
    ]
    .iter()
    .filter_map(|&(h, k)| Some((pos(k)? - pos(h)?).normalize_or_zero()))
    .fold(DVec3::ZERO, |a, b| a + b);
    let leg_down = leg_down - lateral * lateral.dot(leg_down);
    let top = [Joint::Neck, Joint::Spine3, Joint::Head]
        .iter()
        .find_map(|&j| pos(j))
        .map(|p| p - rest[driver[0].unwrap_or(0)]);
    let up = if leg_down.length() > 0.5 {
        -leg_down.normalize()
    } else if let Some(t) = top.filter(|t| (*t - lateral * lateral.dot(*t)).length() > 0.0) {
        (t - lateral * lateral.dot(t)).normalize()
    } else {
        lateral.any_orthonormal_vector()
    };
    let pelvis_frame = basis(lateral, up); // columns: lateral, up, forward
    let forward = pelvis_frame.z_axis;

    // Which frames, at what rate.
    let source_fps = options.source_fps.unwrap_or(header_fps);
    let drop_ref = bvh.frame_count > 1
        && options
            .drop_reference_frame
            .unwrap_or_else(|| choice.reference_frame || looks_like_reference(bvh));
    let first = usize::from(drop_ref);

    // The file's up axis, from where the head is relative to the feet over the clip.
    let top_j = [Joint::Head, Joint::Neck, Joint::Spine3]
        .iter()
        .find_map(|&j| driver[j.index()]);
    let bottom_j: Vec<usize> = [Joint::LeftAnkle, Joint::RightAnkle]
        .iter()
        .filter_map(|&j| driver[j.index()])
        .collect();
    let frames_used = bvh.frame_count - first;
    let step = (frames_used / 64).max(1);
    let mut up_sum = DVec3::ZERO;
    for f in (first..bvh.frame_count).step_by(step) {
        let g = bvh.global_pose(Some(f));
        if let Some(t) = top_j {
            let bottom = if bottom_j.is_empty() {
                g[driver[0].unwrap_or(0)].0
            } else {
                bottom_j.iter().map(|&b| g[b].0).sum::<DVec3>() / bottom_j.len() as f64
            };
            up_sum += (g[t].0 - bottom).normalize_or_zero();
        }
    }
    let up_axis = if up_sum.length() > 1e-6 {
        snap_axis(up_sum)
    } else {
        DVec3::Y
    };
    let to_y = DQuat::from_rotation_arc(up_axis, DVec3::Y);

    // Does the file carry a reference T-pose in frame 0 (cgspeed's MotionBuilder and DAZ
    // conversions do)? Then that frame defines the source's T-pose: its converters express
    // the motion as rotations from it, whatever the figure's bone geometry (the DAZ figure's
    // collars droop 27 degrees at its T-pose). Otherwise the T-pose is built from the
    // zero pose's bone directions.
    let ref_pose = drop_ref.then(|| bvh.global_pose(Some(0)));
    let rest_from_reference = ref_pose.as_ref().is_some_and(|g| {
        reference_is_tpose(g, &driver, &canonical, to_y).is_some_and(|worst| worst < 35.0)
    });
    if drop_ref && !rest_from_reference {
        warnings.push(
            "frame 0 looks like a reference frame but is not a T-pose; it is dropped and the \
             rest is taken from the bone directions instead"
                .to_string(),
        );
    }

    // Rest alignment A_j per stick joint.
    let mut align: [Option<DQuat>; JOINT_COUNT] = [None; JOINT_COUNT];
    align[0] = Some(DQuat::from_mat3(&pelvis_frame).normalize());
    let end_site_of = |d: usize| -> Option<DVec3> {
        if let Some(e) = bvh.joints[d].end_site
            && e.length() > 0.0
        {
            return Some(rest[d] + e);
        }
        // First descendant away from the joint, following the biggest subtree.
        let size = |i: usize| -> usize {
            let mut n = 0;
            let mut stack = vec![i];
            while let Some(k) = stack.pop() {
                n += 1;
                stack.extend(&children[k]);
            }
            n
        };
        let mut cur = d;
        loop {
            let next = *children[cur].iter().max_by_key(|&&c| size(c))?;
            if rest[next].distance(rest[d]) > 1e-9 {
                return Some(rest[next]);
            }
            if let Some(e) = bvh.joints[next].end_site
                && e.length() > 0.0
            {
                return Some(rest[next] + e);
            }
            cur = next;
        }
    };
    for j in 1..JOINT_COUNT {
        let Some(d) = driver[j] else { continue };
        let joint = Joint::ALL[j];
        let parent = PARENTS[j].unwrap_or(0);
        let inherit = || -> DQuat {
            let mut p = Some(parent);
            while let Some(k) = p {
                if let Some(a) = align[k] {
                    return a;
                }
                p = PARENTS[k];
            }
            align[0].unwrap_or(DQuat::IDENTITY)
        };
        let end = if joint.is_leaf() {
            if driver[parent] == Some(d)
                || matches!(joint, Joint::Head | Joint::LeftWrist | Joint::RightWrist)
            {
                End::Inherit
            } else {
                End::Site
            }
        } else {
            End::Child
        };
        let end_point = match end {
            End::Inherit => None,
            End::Child => {
                // Next stick joint down the bone with a different driver. A zero-length
                // bone (the child's driver sits on a pivot at this joint) has no direction:
                // then the joint keeps its parent's rest alignment.
                let mut c = PRIMARY_CHILD[j];
                let mut found = None;
                let mut degenerate = false;
                while let Some(k) = c {
                    if let Some(dk) = driver[k]
                        && dk != d
                    {
                        if rest[dk].distance(rest[d]) > 1e-9 {
                            found = Some(rest[dk]);
                        } else {
                            degenerate = true;
                        }
                        break;
                    }
                    c = PRIMARY_CHILD[k];
                }
                if degenerate {
                    None
                } else {
                    found.or_else(|| end_site_of(d))
                }
            }
            End::Site => end_site_of(d),
        };
        let a = match end_point {
            Some(e) => {
                let b = e - rest[d];
                let dir = canonical.rest_bone_direction(joint).unwrap_or(DVec3::Y);
                let (s_stick, s_src) = if dir.dot(DVec3::Z).abs() < 0.8 {
                    (DVec3::Z, forward)
                } else {
                    (DVec3::X, lateral)
                };
                let m = basis(b, s_src) * basis(dir, s_stick).transpose();
                DQuat::from_mat3(&m).normalize()
            }
            None => {
                if matches!(end, End::Site) {
                    warnings.push(format!(
                        "no bone direction for {} (source `{}`): its rest is taken from its parent",
                        joint.name(),
                        bvh.joints[d].name
                    ));
                }
                inherit()
            }
        };
        align[j] = Some(a);
    }

    // A leaf that takes its rest from its parent assumes the zero pose holds it in line
    // with the parent. Some rigs carry a constant offset there instead (Rokoko's head turns
    // its bone 90 degrees sideways in every frame): when the leaf's own bone points more
    // than 45 degrees away from its parent's bone on average, its rest becomes its mean
    // orientation relative to the parent over the clip.
    if !rest_from_reference {
        let samples: Vec<Vec<(DVec3, DQuat)>> = (first..bvh.frame_count)
            .step_by(step)
            .map(|f| bvh.global_pose(Some(f)))
            .collect();
        for leaf in [Joint::Head, Joint::LeftWrist, Joint::RightWrist] {
            let j = leaf.index();
            let p = PARENTS[j].unwrap_or(0);
            let (Some(d), Some(dp), Some(ap)) = (driver[j], driver[p], align[p]) else {
                continue;
            };
            if dp == d {
                continue;
            }
            // Mean rotation of the leaf relative to its parent's driver (sign-aligned sum).
            let mut sum = glam::DVec4::ZERO;
            let mut reference: Option<DQuat> = None;
            for g in &samples {
                let q = (g[dp].1.inverse() * g[d].1).normalize();
                let r = *reference.get_or_insert(q);
                sum += glam::DVec4::from(if q.dot(r) < 0.0 { -q } else { q });
            }
            let Some(mean) = sum.try_normalize().map(DQuat::from_vec4) else {
                continue;
            };
            let mean_angle = mean.angle_between(DQuat::IDENTITY).to_degrees();
            if mean_angle > 45.0 {
                {
                    align[j] = Some((mean.inverse() * ap).normalize());
                    warnings.push(format!(
                        "{}: the source's `{}` is turned {mean_angle:.0} degrees from its \
                         parent on average; its rest is its mean pose over the clip",
                        leaf.name(),
                        bvh.joints[d].name
                    ));
                }
            }
        }
    }

    if let (true, Some(g)) = (rest_from_reference, &ref_pose) {
        // R_j(t) = C G(t) G_ref^-1 C^-1: the stick is exactly in its T-pose at the reference.
        for j in 0..JOINT_COUNT {
            if let Some(d) = driver[j] {
                align[j] = Some((g[d].1.inverse() * to_y.inverse()).normalize());
            }
        }
    }

    // Per-frame conversion.
    let mut frames = Vec::with_capacity(frames_used);
    for f in first..bvh.frame_count {
        let g = bvh.global_pose(Some(f));
        let mut world = [DQuat::IDENTITY; JOINT_COUNT];
        let mut rotations = [DQuat::IDENTITY; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            world[j] = match (driver[j], align[j]) {
                (Some(d), Some(a)) => (to_y * g[d].1 * a).normalize(),
                _ => PARENTS[j].map(|p| world[p]).unwrap_or(to_y),
            };
            rotations[j] = match PARENTS[j] {
                None => world[j],
                Some(p) => (world[p].inverse() * world[j]).normalize(),
            };
        }
        let root = to_y * g[driver[0].unwrap_or(0)].0 * metres_per_unit;
        frames.push(Frame { root, rotations });
    }
    let mut motion = Motion::new(source_fps, skeleton, frames)?;

    // Placement: heading, origin, ground.
    if options.face_forward {
        let h = heading(motion.frames()[0].rotations[0]);
        motion = motion.rotated_y(-h);
    }
    if options.recenter {
        let r = motion.frames()[0].root;
        motion = motion.translated(DVec3::new(-r.x, 0.0, -r.z));
    }
    let mut ground_lift = 0.0;
    if options.ground {
        ground_lift = ground_offset(&motion);
        motion = motion.translated(DVec3::new(0.0, ground_lift, 0.0));
    }
    let output_fps = options.output_fps.unwrap_or(source_fps);
    let mut motion = motion.resample(output_fps)?;
    let pops = motion.pops(options.repair_pops.unwrap_or(POP_DEGREES));
    for p in &pops {
        warnings.push(format!(
            "{}, {}",
            p.describe(output_fps),
            if options.repair_pops.is_some() {
                "mended to the frames either side"
            } else {
                "kept as captured"
            }
        ));
    }
    if options.repair_pops.is_some() {
        motion = motion.without_pops(&pops);
    }

    // Report.
    let used: Vec<usize> = driver.iter().flatten().copied().collect();
    let mut merged_all = Vec::new();
    let mapping = (0..JOINT_COUNT)
        .map(|j| {
            let mut merged = Vec::new();
            if let (Some(d), Some(p)) = (driver[j], PARENTS[j].and_then(|p| driver[p])) {
                if p != d && is_ancestor(p, d) {
                    let mut k = bvh.joints[d].parent;
                    while let Some(i) = k {
                        if i == p {
                            break;
                        }
                        merged.push(bvh.joints[i].name.clone());
                        merged_all.push(i);
                        k = bvh.joints[i].parent;
                    }
                    merged.reverse();
                }
            }
            JointMapping {
                joint: Joint::ALL[j],
                source: driver[j].map(|d| bvh.joints[d].name.clone()),
                merged,
            }
        })
        .collect();
    let dropped = bvh
        .joints
        .iter()
        .enumerate()
        .filter(|(i, j)| {
            !used.contains(i) && !merged_all.contains(i) && !unrecognised.contains(&j.name)
        })
        .map(|(_, j)| j.name.clone())
        .collect();
    if !unrecognised.is_empty() {
        warnings.push(format!(
            "ignored joints the {} table does not know: {}",
            choice.family.name(),
            unrecognised.join(", ")
        ));
    }
    for w in &warnings {
        log::warn!("{w}");
    }
    Ok(Imported {
        motion,
        report: ImportReport {
            family: choice.family,
            convention: choice.convention,
            mapping,
            dropped,
            unrecognised,
            warnings,
            pops,
            source_frames: bvh.frame_count,
            header_fps,
            source_fps,
            output_fps,
            dropped_reference_frame: drop_ref,
            rest_from_reference_frame: rest_from_reference,
            metres_per_unit,
            source_height,
            up_axis: axis_name(up_axis),
            ground_lift,
        },
    })
}

/// Frame 0 is a reference pose when nearly all the rotation channels that move during the
/// clip are (within a degree) zero in it, and either most are not in frame 1 or the step
/// into frame 1 is far bigger than the clip's usual frame-to-frame step (the cgspeed
/// convention, in both its MotionBuilder and its DAZ conversions).
fn looks_like_reference(bvh: &Bvh) -> bool {
    if bvh.frame_count < 3 {
        return false;
    }
    let mut moving = Vec::new();
    for j in &bvh.joints {
        for (k, c) in j.channels.iter().enumerate() {
            let idx = j.channel_start + k;
            if c.is_rotation() {
                let v0 = bvh.frame(1)[idx];
                let varies = (2..bvh.frame_count).any(|f| (bvh.frame(f)[idx] - v0).abs() > 1e-6);
                if varies {
                    moving.push(idx);
                }
            }
        }
    }
    if moving.is_empty() {
        return false;
    }
    // "Zero" within a degree: cgspeed's DAZ reference frames hold values like 0.45 degrees.
    let zero_share = |f: usize| {
        let v = bvh.frame(f);
        moving.iter().filter(|&&i| v[i].abs() < 1.0).count() as f64 / moving.len() as f64
    };
    // A reference frame is also a jump: frame 0 -> 1 changes far more than frames do later.
    let step = |f: usize| -> f64 {
        let (a, b) = (bvh.frame(f), bvh.frame(f + 1));
        moving.iter().map(|&i| (b[i] - a[i]).abs()).sum::<f64>() / moving.len() as f64
    };
    let mut steps: Vec<f64> = (1..bvh.frame_count - 1).map(step).collect();
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    zero_share(0) > 0.8 && (zero_share(1) < 0.5 || step(0) > 10.0 * median.max(1e-3))
}

/// Worst angle (degrees) between a reference pose's limb and spine bones and the stick
/// figure's T-pose directions, in Y-up axes; `None` if no bone could be measured.
fn reference_is_tpose(
    pose: &[(DVec3, DQuat)],
    driver: &[Option<usize>; JOINT_COUNT],
    canonical: &Skeleton,
    to_y: DQuat,
) -> Option<f64> {
    let mut worst: Option<f64> = None;
    for j in [
        Joint::LeftHip,
        Joint::RightHip,
        Joint::LeftKnee,
        Joint::RightKnee,
        Joint::LeftShoulder,
        Joint::RightShoulder,
        Joint::LeftElbow,
        Joint::RightElbow,
        Joint::Spine1,
    ] {
        let (Some(d), Some(c)) = (
            driver[j.index()],
            PRIMARY_CHILD[j.index()].and_then(|c| driver[c]),
        ) else {
            continue;
        };
        let b = to_y * (pose[c].0 - pose[d].0);
        let Some(dir) = canonical.rest_bone_direction(j) else {
            continue;
        };
        if b.length() < 1e-9 {
            continue;
        }
        let angle = b.normalize().dot(dir).clamp(-1.0, 1.0).acos().to_degrees();
        worst = Some(worst.map_or(angle, |w: f64| w.max(angle)));
    }
    worst
}

/// Vertical shift that puts the feet on the ground: per frame, how far the lower of the
/// heels (ankles) and balls (foot joints) is above its rest height; the ground is where
/// those heights cluster most densely (a 4 cm window) among the lowest 30% of the frames.
/// Robust to jumps and runs (airborne frames are higher) and to noisy captures whose feet
/// dip through the floor now and then (a low percentile would follow the dips).
pub(crate) fn ground_offset(motion: &Motion) -> f64 {
    let sk = motion.skeleton();
    let rest = sk.rest_positions();
    let ankle_rest = rest[Joint::LeftAnkle.index()].y;
    let foot_rest = rest[Joint::LeftFoot.index()].y;
    let mut lows: Vec<f64> = (0..motion.len())
        .map(|i| {
            let p = motion.pose(i).positions;
            [
                p[Joint::LeftAnkle.index()].y - ankle_rest,
                p[Joint::RightAnkle.index()].y - ankle_rest,
                p[Joint::LeftFoot.index()].y - foot_rest,
                p[Joint::RightFoot.index()].y - foot_rest,
            ]
            .into_iter()
            .fold(f64::INFINITY, f64::min)
        })
        .collect();
    lows.sort_by(f64::total_cmp);
    let half = &lows[..(lows.len() * 3).div_ceil(10)];
    let (mut best, mut best_count, mut lo) = ((0, 0), 0, 0);
    for hi in 0..half.len() {
        while half[hi] - half[lo] > 0.04 {
            lo += 1;
        }
        if hi + 1 - lo > best_count {
            best_count = hi + 1 - lo;
            best = (lo, hi);
        }
    }
    -half[(best.0 + best.1) / 2]
}
