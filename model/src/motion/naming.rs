//! The generic skeleton mapper: joint names read as a side and a body part, whatever the
//! naming convention, and the 22 stick joints placed on a skeleton's tree by those parts.
//!
//! A name is read in four steps ([`parse_name`]):
//!
//! 1. a namespace (`mixamorig:`, `Character1:`, anything before the last `:` or `|`) and the
//!    known rig prefixes (`mixamorig`, `Bip01`/`Bip001` with `_` or a space, `joint_`,
//!    `DEF-`, `CC_Base_`, `b_`, `j_`, `jnt_`) are dropped;
//! 2. the rest is split into lower-case words at separators (`_`, space, `.`, `-`), at
//!    lower-to-upper case changes (`LeftUpLeg` -> `left up leg`) and between letters and
//!    digits (`upperarm01` -> `upperarm 01`);
//! 3. the side is a word `left`/`l` or `right`/`r` at the start, the end or in the middle
//!    (`Left`, `L_`, `_L`, `.L`, `_l`), or a leading `left`/`right`/`l`/`r` glued to a known
//!    part word (`leftupleg`, `lThighBend`, `lhip`, `rshoulder`); Xsens' vertebrae (`L5`, `L3`,
//!    `T12`, `T8`) are spine joints, not left-side ones;
//! 4. `bend`, `twist` and `roll` words mark the segments of a twist chain, and numbers are
//!    an index; what remains, joined, is the part word (`upleg`, `forearm`, `spine`).
//!
//! Part words fall into classes ([`Part`]) through synonym tables: a thigh is `upleg`,
//! `upperleg`, `thigh`, `femur` (or, failing those, a sided `hip`), a shin `leg`, `lowerleg`,
//! `lowleg`, `knee`, `shin`, `calf`, `tibia`, an upper arm `arm`, `upperarm`, `uparm`,
//! `shldr`, `humerus` (or, failing those, `shoulder`), a forearm `forearm`, `lowerarm`,
//! `lowarm`, `elbow`, `radius`, and so on.
//!
//! The tree decides what the names leave open ([`match_tree`]): per side the topmost thigh
//! drives the hip, the topmost shin below it the knee, the topmost foot below that the
//! ankle; the arm likewise, with a `shoulder` that sits above the upper arm taken as the
//! collar (Mixamo's, Unity's) and one that has the forearm right below it as the upper arm
//! (Biovision's, Perfume's). The pelvis is the topmost joint called hips or pelvis above
//! both thighs (else a `root`, else where the two legs meet), the neck and head the topmost
//! of their names, and the spine joints between pelvis and neck share out the stick's three
//! spine joints: the first, the middle one and the last. Joints between two drivers
//! (pivots such as `LHipJoint`, twist segments such as `lShldrTwist`) are folded into the
//! joint below them by the retargeting.

use super::skeleton::{JOINT_COUNT, Joint};

/// A side of the body as a name gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The character's left.
    Left,
    /// The character's right.
    Right,
    /// No side: the midline.
    Centre,
}

/// How a name wrote its side, for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SideStyle {
    /// No side in the name.
    None,
    /// A leading word, `Left`/`Right` or `L`/`R` (`LeftArm`, `L_Arm`, `Bip01_L_Thigh`).
    Prefix,
    /// A trailing word (`Arm_L`, `upperarm01.L`, `hand_l`).
    Suffix,
    /// A lower-case letter glued to the part (`lThighBend`, `lhip`).
    Glued,
}

/// Body-part classes of the generic matcher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    /// A root above the pelvis (`root`, `Bip01`, `joint_Root`, `reference`).
    Root,
    /// The pelvis (`Hips`, `pelvis`, a midline `hip`).
    Hips,
    /// A pivot between pelvis and thigh (`LHipJoint`, MakeHuman's `pelvis.L`, `lButtock`).
    HipPivot,
    /// A thigh (`UpLeg`, `UpperLeg`, `Thigh`, `femur`).
    Thigh,
    /// A sided `hip` (Biovision's `LeftHip`): a thigh when the skeleton has no other.
    HipWord,
    /// A shin (`Leg`, `LowerLeg`, `LowLeg`, `Knee`, `Shin`, `Calf`, `tibia`).
    Shin,
    /// An ankle (`Foot`, `Ankle`).
    Foot,
    /// The ball of the foot (`Toe`, `Toes`, `ToeBase`, `Ball`).
    Toe,
    /// A spine joint (`Spine`, `Chest`, `Abdomen`, `LowerBack`, `Torso`, Xsens' `L5`...).
    Spine,
    /// The neck.
    Neck,
    /// The head.
    Head,
    /// A collar bone (`Collar`, `Clavicle`).
    Collar,
    /// A `Shoulder`: the collar in Mixamo's and Unity's names, the upper arm in
    /// Biovision's and Perfume's; the tree decides.
    ShoulderWord,
    /// An upper arm (`Arm`, `UpperArm`, `UpArm`, `Shldr`, `humerus`).
    UpperArm,
    /// A forearm (`ForeArm`, `LowerArm`, `LowArm`, `Elbow`, `radius`).
    Forearm,
    /// A hand (`Hand`, `Wrist`, `Fist`).
    Hand,
    /// Anything else: fingers, toes' ends, eyes, jaw, props.
    Other,
}

/// A joint name read by the generic matcher.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParsedName {
    /// The side.
    pub side: Side,
    /// How the side was written.
    pub side_style: SideStyle,
    /// The part word: lower case, without side, numbers and twist words (`upleg`).
    pub word: String,
    /// The part class.
    pub part: Part,
    /// The first number in the name (`spine05` -> 5), if any.
    pub index: Option<u32>,
    /// Whether the name marks a twist-chain segment (`bend`, `twist`, `roll`).
    pub twist: bool,
    /// Whether a known rig prefix or a namespace was dropped.
    pub prefixed: bool,
}

/// Rig prefixes dropped before a name is read (lower case).
const PREFIXES: [&str; 11] = [
    "mixamorig",
    "bip001",
    "bip01",
    "bip02",
    "cc_base_",
    "joint_",
    "jnt_",
    "def-",
    "def_",
    "b_",
    "j_",
];

/// Which class a part word is in.
fn classify(word: &str, side: Side) -> Part {
    let centre = side == Side::Centre;
    match word {
        "root" | "reference" | "" => Part::Root,
        "hips" | "pelvis" | "hip" if centre => Part::Hips,
        "hipjoint" | "pelvis" | "buttock" | "hips" => Part::HipPivot,
        "hip" => Part::HipWord,
        "upleg" | "upperleg" | "thigh" | "femur" | "upperthigh" => Part::Thigh,
        "leg" | "lowerleg" | "lowleg" | "knee" | "shin" | "calf" | "tibia" => Part::Shin,
        "foot" | "ankle" | "heel" => Part::Foot,
        "toe" | "toes" | "toebase" | "ball" | "toe0" | "bigtoe" => Part::Toe,
        "neck" | "necklower" | "neckupper" | "lowerneck" | "upperneck" | "neckbase" => {
            if centre {
                Part::Neck
            } else {
                Part::Other
            }
        }
        "head" if centre => Part::Head,
        "collar" | "clavicle" | "clav" | "collarbone" | "clavical" => Part::Collar,
        "shoulder" => Part::ShoulderWord,
        "arm" | "upperarm" | "uparm" | "shldr" | "humerus" => Part::UpperArm,
        "forearm" | "lowerarm" | "lowarm" | "elbow" | "radius" | "ulna" => Part::Forearm,
        "hand" | "wrist" | "fist" => Part::Hand,
        w if centre && is_spine_word(w) => Part::Spine,
        _ => Part::Other,
    }
}

/// Spine words: a torso word alone or with `lower`/`upper`/`mid`/`top` around it
/// (`abdomenLower`, `UpperChest`, `LowerBack`).
fn is_spine_word(w: &str) -> bool {
    let mut core = w;
    for q in ["lower", "upper", "middle", "mid", "top", "bottom", "base"] {
        if let Some(r) = core.strip_prefix(q) {
            core = r;
        }
        if let Some(r) = core.strip_suffix(q) {
            core = r;
        }
    }
    matches!(
        core,
        "spine"
            | "chest"
            | "abdomen"
            | "back"
            | "torso"
            | "thorax"
            | "waist"
            | "belly"
            | "vertebra"
    )
}

/// Whether a word (after a glued side letter) names a body part the matcher knows, so that
/// `lhip` reads as left + hip while `leg` stays a leg.
fn is_part_word(w: &str) -> bool {
    let w = w.trim_end_matches(|c: char| c.is_ascii_digit());
    let sided = classify(w, Side::Left);
    !matches!(sided, Part::Other | Part::Root)
        || matches!(
            w,
            "thumb" | "index" | "mid" | "middle" | "ring" | "pinky" | "finger" | "fingers" | "eye"
        )
        || [
            "thigh", "shldr", "forearm", "shin", "foot", "hand", "toe", "collar",
        ]
        .iter()
        .any(|p| w.starts_with(p))
}

/// Splits a name into lower-case words: at non-alphanumerics, lower-to-upper case changes,
/// the last capital of a capital run followed by a lower-case letter (`RThigh` -> `r thigh`)
/// and letter/digit changes.
fn words(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    for piece in s.split(|c: char| !c.is_ascii_alphanumeric()) {
        let chars: Vec<char> = piece.chars().collect();
        let mut cur = String::new();
        for (i, &c) in chars.iter().enumerate() {
            if i > 0 {
                let p = chars[i - 1];
                let next_lower = chars.get(i + 1).is_some_and(|n| n.is_ascii_lowercase());
                let split = (p.is_ascii_lowercase() && c.is_ascii_uppercase())
                    || (p.is_ascii_uppercase() && c.is_ascii_uppercase() && next_lower)
                    || (p.is_ascii_digit() != c.is_ascii_digit());
                if split && !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
            cur.push(c.to_ascii_lowercase());
        }
        if !cur.is_empty() {
            out.push(cur);
        }
    }
    out
}

/// Reads a joint name as a side and a body part (see the module notes).
pub fn parse_name(name: &str) -> ParsedName {
    let mut base = name.rsplit([':', '|']).next().unwrap_or(name).trim();
    let mut prefixed = base.len() != name.trim().len();
    loop {
        let lower = base.to_ascii_lowercase();
        let Some(p) = PREFIXES.iter().find(|p| lower.starts_with(**p)) else {
            break;
        };
        let rest = &base[p.len()..];
        // A prefix that ends in a letter must end a word there (`bip01_`, `b_`), not start
        // a longer one (`bone`, `back`).
        let ends_word = p.ends_with(['_', '-'])
            || rest.is_empty()
            || rest.starts_with(|c: char| !c.is_ascii_alphabetic())
            || rest.starts_with(|c: char| c.is_ascii_uppercase());
        if !ends_word {
            break;
        }
        base = rest.trim_start_matches(|c: char| !c.is_ascii_alphanumeric() || c.is_ascii_digit());
        prefixed = true;
        if base.is_empty() {
            break;
        }
    }
    let mut w = words(base);
    // Xsens' vertebrae: L5, L3 (lumbar), T12, T8 (thoracic), C7 (cervical).
    if let [letter, number] = w.as_slice()
        && matches!(letter.as_str(), "l" | "t" | "c")
        && number.chars().all(|c| c.is_ascii_digit())
    {
        let index = number.parse().ok();
        let part = if letter == "c" {
            Part::Neck
        } else {
            Part::Spine
        };
        return ParsedName {
            side: Side::Centre,
            side_style: SideStyle::None,
            word: format!("{letter}{number}"),
            part,
            index,
            twist: false,
            prefixed,
        };
    }
    let side_of = |t: &str| match t {
        "left" | "l" | "lft" => Some(Side::Left),
        "right" | "r" | "rt" | "rgt" => Some(Side::Right),
        _ => None,
    };
    let mut side = Side::Centre;
    let mut style = SideStyle::None;
    if w.len() > 1 {
        if let Some(s) = side_of(&w[0]) {
            side = s;
            style = SideStyle::Prefix;
            w.remove(0);
        } else if let Some(s) = w.last().and_then(|t| side_of(t)) {
            side = s;
            style = SideStyle::Suffix;
            w.pop();
        } else if let Some(k) = (1..w.len()).find(|&k| side_of(&w[k]).is_some()) {
            side = side_of(&w[k]).unwrap_or(Side::Centre);
            style = SideStyle::Prefix;
            w.remove(k);
        }
    }
    if side == Side::Centre
        && let Some(first) = w.first().cloned()
    {
        for (glue, s, st) in [
            ("left", Side::Left, SideStyle::Prefix),
            ("right", Side::Right, SideStyle::Prefix),
            ("l", Side::Left, SideStyle::Glued),
            ("r", Side::Right, SideStyle::Glued),
        ] {
            if let Some(rest) = first.strip_prefix(glue)
                && !rest.is_empty()
                && !is_part_word(&first)
                && (glue.len() > 1 || is_part_word(rest))
            {
                side = s;
                style = st;
                w[0] = rest.to_string();
                break;
            }
        }
    }
    let mut index = None;
    let mut twist = false;
    let mut core = String::new();
    for t in &w {
        if t.chars().all(|c| c.is_ascii_digit()) {
            if index.is_none() {
                index = t.parse().ok();
            }
        } else if matches!(t.as_str(), "bend" | "twist" | "roll" | "share") {
            twist = true;
        } else {
            core.push_str(t);
        }
    }
    // A word that ends in digits glued by the split (`toe0`) keeps them only for `toe0`.
    let part = classify(&core, side);
    ParsedName {
        side,
        side_style: style,
        word: core,
        part,
        index,
        twist,
        prefixed,
    }
}

/// A skeleton's joints as the matcher sees them: names and parents (parents first).
#[derive(Debug, Clone, Copy)]
pub struct Tree<'a> {
    /// Joint names.
    pub names: &'a [&'a str],
    /// Each joint's parent index (`None` for roots). A parent must come before its child.
    pub parents: &'a [Option<usize>],
}

/// What the generic matcher found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TreeMatch {
    /// The source joint driving each stick joint, in stick index order.
    pub drivers: [Option<usize>; JOINT_COUNT],
    /// The naming convention the names look like (`Unity Humanoid`, `3ds Max Biped`...).
    pub convention: &'static str,
    /// Each joint's name as read.
    pub parsed: Vec<ParsedName>,
}

impl TreeMatch {
    /// Stick joints with a driver.
    pub fn mapped(&self) -> usize {
        self.drivers.iter().filter(|d| d.is_some()).count()
    }
}

/// Stick joints without which a clip would play a limb frozen: hips, knees, shoulders
/// (upper arms) and elbows.
pub const LIMB_JOINTS: [Joint; 8] = [
    Joint::LeftHip,
    Joint::RightHip,
    Joint::LeftKnee,
    Joint::RightKnee,
    Joint::LeftShoulder,
    Joint::RightShoulder,
    Joint::LeftElbow,
    Joint::RightElbow,
];

/// Maps a skeleton's joints onto the stick figure by names and tree (see the module notes).
/// Never panics: a parent index out of range or equal to the joint is no parent, and walks
/// up the tree stop after as many steps as there are joints (a cycle ends there).
pub fn match_tree(tree: Tree<'_>) -> TreeMatch {
    let n = tree.names.len().min(tree.parents.len());
    let parsed: Vec<ParsedName> = tree.names[..n].iter().map(|s| parse_name(s)).collect();
    let parent = |i: usize| -> Option<usize> { tree.parents[i].filter(|&p| p < n && p != i) };
    // The joints above `i`, nearest first, at most `n` of them.
    let ancestors = |i: usize| {
        let mut k = parent(i);
        std::iter::from_fn(move || {
            let p = k?;
            k = parent(p);
            Some(p)
        })
        .take(n)
    };
    let depth: Vec<usize> = (0..n).map(|i| ancestors(i).count()).collect();
    // Whether `a` is a proper ancestor of `b`.
    let above = |a: usize, b: usize| -> bool { ancestors(b).any(|p| p == a) };
    // The topmost joint (least depth, then file order) of these parts and side that passes
    // `keep`.
    let topmost = |parts: &[Part], side: Side, keep: &dyn Fn(usize) -> bool| -> Option<usize> {
        (0..n)
            .filter(|&i| parts.contains(&parsed[i].part) && parsed[i].side == side && keep(i))
            .min_by_key(|&i| (depth[i], i))
    };
    let any = |_: usize| true;
    // The topmost joint strictly between `a` and its descendant `b`.
    let between = |a: usize, b: usize| -> Option<usize> {
        let mut found = None;
        for p in ancestors(b) {
            if p == a {
                return found;
            }
            found = Some(p);
        }
        None
    };
    let mut d: [Option<usize>; JOINT_COUNT] = [None; JOINT_COUNT];

    for side in [Side::Left, Side::Right] {
        let left = side == Side::Left;
        let pick = |l: Joint, r: Joint| if left { l } else { r };
        // Leg.
        let thigh = topmost(&[Part::Thigh], side, &any).or_else(|| {
            topmost(&[Part::HipWord], side, &|i| {
                (0..n).any(|k| parsed[k].part == Part::Shin && above(i, k))
            })
        });
        let knee = match thigh {
            Some(t) => topmost(&[Part::Shin], side, &|i| above(t, i)),
            None => topmost(&[Part::Shin], side, &any),
        };
        let thigh = thigh.or_else(|| {
            // The tree decides: the shin's parent, unless that is a midline joint.
            knee.and_then(parent)
                .filter(|&p| parsed[p].side == side || parsed[p].part == Part::Other)
        });
        let mut knee = knee;
        let mut ankle = knee.and_then(|k| topmost(&[Part::Foot], side, &|i| above(k, i)));
        if knee.is_none()
            && let Some(t) = thigh
        {
            // No shin by name: the joint between thigh and foot, if there is one.
            ankle = topmost(&[Part::Foot], side, &|i| above(t, i));
            knee = ankle.and_then(|a| between(t, a));
        }
        let ball = ankle.and_then(|a| {
            topmost(&[Part::Toe], side, &|i| above(a, i))
                .or_else(|| topmost(&[Part::Foot], side, &|i| above(a, i)))
        });
        d[pick(Joint::LeftHip, Joint::RightHip).index()] = thigh;
        d[pick(Joint::LeftKnee, Joint::RightKnee).index()] = knee;
        d[pick(Joint::LeftAnkle, Joint::RightAnkle).index()] = ankle;
        d[pick(Joint::LeftFoot, Joint::RightFoot).index()] = ball;

        // Arm.
        let upper = topmost(&[Part::UpperArm], side, &any).or_else(|| {
            // A shoulder with a forearm below it and no other shoulder between: the upper
            // arm (Biovision, Perfume).
            let forearm = topmost(&[Part::Forearm], side, &any)?;
            (0..n)
                .filter(|&i| parsed[i].part == Part::ShoulderWord && parsed[i].side == side)
                .filter(|&i| above(i, forearm))
                .max_by_key(|&i| (depth[i], i))
        });
        let elbow = match upper {
            Some(u) => topmost(&[Part::Forearm], side, &|i| above(u, i)),
            None => topmost(&[Part::Forearm], side, &any),
        };
        let upper = upper.or_else(|| {
            elbow
                .and_then(parent)
                .filter(|&p| parsed[p].side == side || parsed[p].part == Part::Other)
        });
        let mut elbow = elbow;
        let mut wrist = elbow.and_then(|e| topmost(&[Part::Hand], side, &|i| above(e, i)));
        if elbow.is_none()
            && let Some(u) = upper
        {
            // No forearm by name: the joint between upper arm and hand, if there is one.
            wrist = topmost(&[Part::Hand], side, &|i| above(u, i));
            elbow = wrist.and_then(|w| between(u, w));
        }
        let collar = upper.and_then(|u| {
            topmost(&[Part::Collar], side, &|i| above(i, u))
                .or_else(|| topmost(&[Part::ShoulderWord], side, &|i| above(i, u)))
        });
        d[pick(Joint::LeftCollar, Joint::RightCollar).index()] = collar;
        d[pick(Joint::LeftShoulder, Joint::RightShoulder).index()] = upper;
        d[pick(Joint::LeftElbow, Joint::RightElbow).index()] = elbow;
        d[pick(Joint::LeftWrist, Joint::RightWrist).index()] = wrist;
    }

    // Pelvis: the topmost hips/pelvis above both thighs, else a root above them, else where
    // the legs meet, else the first joint.
    let thighs: Vec<usize> = [Joint::LeftHip, Joint::RightHip]
        .iter()
        .filter_map(|j| d[j.index()])
        .collect();
    let above_legs = |i: usize| thighs.iter().all(|&t| above(i, t));
    let pelvis = topmost(&[Part::Hips], Side::Centre, &above_legs)
        .or_else(|| {
            topmost(&[Part::Root], Side::Centre, &|i| {
                !thighs.is_empty() && above_legs(i)
            })
        })
        .or_else(|| {
            // The deepest joint above every thigh.
            let &t = thighs.first()?;
            ancestors(t).find(|&p| above_legs(p))
        })
        .or_else(|| topmost(&[Part::Hips], Side::Centre, &any))
        .or_else(|| (n > 0).then_some(0));
    d[Joint::Pelvis.index()] = pelvis;

    // Neck and head; the neck may be missing (the head's parent then).
    let below_pelvis = |i: usize| pelvis.is_some_and(|p| above(p, i));
    let mut neck = topmost(&[Part::Neck], Side::Centre, &below_pelvis);
    let head = match neck {
        Some(k) => topmost(&[Part::Head], Side::Centre, &|i| above(k, i)),
        None => topmost(&[Part::Head], Side::Centre, &below_pelvis),
    };
    if neck.is_none() {
        neck = head
            .and_then(parent)
            .filter(|&p| Some(p) != pelvis && parsed[p].side == Side::Centre);
    }
    d[Joint::Neck.index()] = neck;
    d[Joint::Head.index()] = head;

    // Spine: the joints strictly between pelvis and neck share out spine1..3.
    if let (Some(p), Some(k)) = (pelvis, neck)
        && above(p, k)
    {
        let mut chain: Vec<usize> = ancestors(k).take_while(|&i| i != p).collect();
        if !chain.is_empty() {
            chain.reverse();
            let m = chain.len();
            d[Joint::Spine1.index()] = Some(chain[0]);
            d[Joint::Spine2.index()] = Some(chain[(m - 1) / 2]);
            d[Joint::Spine3.index()] = Some(chain[m - 1]);
        }
    }
    let convention = convention(tree.names, &parsed);
    TreeMatch {
        drivers: d,
        convention,
        parsed,
    }
}

/// Which known naming convention the names look like, for reports.
fn convention(names: &[&str], parsed: &[ParsedName]) -> &'static str {
    let lower: Vec<String> = names.iter().map(|n| n.to_ascii_lowercase()).collect();
    let has_word = |w: &str| parsed.iter().any(|p| p.word == w);
    let sided_word = |w: &str| parsed.iter().any(|p| p.word == w && p.side != Side::Centre);
    let style = |s: SideStyle| parsed.iter().any(|p| p.side_style == s);
    let raw_ends = |suffix: &str| names.iter().any(|n| n.ends_with(suffix));
    if lower
        .iter()
        .any(|n| n.starts_with("bip0") && n[4..].starts_with(|c: char| c.is_ascii_digit()))
    {
        "3ds Max Biped"
    } else if lower.iter().any(|n| n.contains("mixamorig")) {
        "Mixamo"
    } else if parsed
        .iter()
        .any(|p| p.part == Part::Spine && matches!(p.word.as_str(), "l5" | "l3" | "t12" | "t8"))
    {
        "Xsens"
    } else if parsed
        .iter()
        .any(|p| p.twist && (p.word == "shldr" || p.word == "thigh"))
    {
        "DAZ Genesis"
    } else if (raw_ends(".L") || raw_ends(".l"))
        && parsed
            .iter()
            .any(|p| p.index.is_some() && matches!(p.word.as_str(), "upperarm" | "upperleg"))
    {
        "MakeHuman"
    } else if lower.iter().any(|n| n.starts_with("joint_"))
        || (style(SideStyle::Suffix) && sided_word("upperarm") && has_word("hips"))
    {
        "Bandai-Namco"
    } else if sided_word("collar")
        && sided_word("elbow")
        && parsed
            .iter()
            .any(|p| p.word == "chest" && p.index.is_some_and(|i| i >= 2))
    {
        "Perfume"
    } else if sided_word("upperleg") && sided_word("lowerleg") && sided_word("lowerarm") {
        "Unity Humanoid"
    } else if sided_word("upleg") && sided_word("forearm") && sided_word("arm") {
        if parsed
            .iter()
            .any(|p| p.word == "spine" && p.index == Some(3))
        {
            "Perception Neuron"
        } else {
            "Mixamo"
        }
    } else if style(SideStyle::Glued) && !style(SideStyle::Prefix) {
        "lower-case l/r (DAZ, ASF)"
    } else if (sided_word("hip") && sided_word("knee"))
        || sided_word("uparm")
        || sided_word("lowarm")
        || sided_word("lowleg")
    {
        "Biovision"
    } else {
        "unnamed (matched by body-part words)"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(name: &str) -> (Side, Part) {
        let p = parse_name(name);
        (p.side, p.part)
    }

    #[test]
    fn sides_and_parts_of_every_style() {
        use Part::*;
        use Side::*;
        for (name, want) in [
            ("LeftUpperLeg", (Left, Thigh)),
            ("RightLowerArm", (Right, Forearm)),
            ("mixamorig:L_UpLeg", (Left, Thigh)),
            ("Char:R_ForeArm", (Right, Forearm)),
            ("lhip", (Left, HipWord)),
            ("lknee", (Left, Shin)),
            ("rshoulder", (Right, ShoulderWord)),
            ("LeftUpArm", (Left, UpperArm)),
            ("LeftLowLeg", (Left, Shin)),
            ("upperarm01.L", (Left, UpperArm)),
            ("lowerleg01.R", (Right, Shin)),
            ("toe1-1.L", (Left, Toe)),
            ("pelvis.L", (Left, HipPivot)),
            ("spine05", (Centre, Spine)),
            ("Shoulder_L", (Left, ShoulderWord)),
            ("UpperArm_R", (Right, UpperArm)),
            ("joint_Root", (Centre, Root)),
            ("Bip01", (Centre, Root)),
            ("Bip01_Pelvis", (Centre, Hips)),
            ("Bip01 L Thigh", (Left, Thigh)),
            ("Bip01_R_Calf", (Right, Shin)),
            ("Bip01_L_Toe0", (Left, Toe)),
            ("L5", (Centre, Spine)),
            ("T12", (Centre, Spine)),
            ("RightCollar", (Right, Collar)),
            ("lThighBend", (Left, Thigh)),
            ("lShldrTwist", (Left, UpperArm)),
            ("abdomenLower", (Centre, Spine)),
            ("chestUpper", (Centre, Spine)),
            ("neckLower", (Centre, Neck)),
            ("hip", (Centre, Hips)),
            ("LHipJoint", (Left, HipPivot)),
            ("LeftHandIndex1", (Left, Other)),
            ("HeadTop_End", (Centre, Other)),
            ("leg", (Centre, Shin)),
            ("hand_l", (Left, Hand)),
            ("clavicle_r", (Right, Collar)),
            ("UpperChest", (Centre, Spine)),
            ("LowerBack", (Centre, Spine)),
        ] {
            assert_eq!(read(name), want, "{name}: {:?}", parse_name(name));
        }
    }
}
