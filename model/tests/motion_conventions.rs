//! BVH import across naming conventions: for each convention a skeleton is written in the
//! test (the canonical body's rest positions under that convention's joint names, in its
//! units and up axis), with motion in which the left shoulder drops, the left elbow bends,
//! the right hip flexes and the right knee bends by known angles. Each import must detect
//! the convention, map every hip, knee, shoulder and elbow to the joint that moves it, turn
//! the stick figure by those angles, give a 1.4-2.0 m body and keep the feet on the floor.
//! Then: refusals (unknown skeletons, a missing elbow, absurd frame rates) and a MOTION
//! block longer than its header. The shared real clips' imports are pinned bit for bit.

mod motion_common;

use std::fmt::Write as _;

use glam::{DQuat, DVec3};
use motion_common::{angle_deg, mocap_files, shared_data, source_fps_override};
use trj::motion::retarget::{
    Family, ImportError, ImportOptions, Imported, import_bvh_file, import_bvh_str,
};
use trj::motion::{Joint, Motion, Skeleton};

/// Where a joint of a convention's skeleton sits.
#[derive(Clone, Copy)]
enum At {
    /// At the stick joint's rest position (and it is the joint that drives it).
    Stick(Joint),
    /// A fraction of the way from the previous joint of its chain to the next `Stick` one
    /// (pivots and twist segments).
    Between(f64),
}

/// One convention: names, units, up axis and the expected detection.
struct Conv {
    /// What the test calls it.
    label: &'static str,
    /// The family the import must report.
    family: Family,
    /// The convention the report must name.
    convention: &'static str,
    /// Body height, metres.
    height: f64,
    /// Metres per file unit.
    units: f64,
    /// Z up (otherwise Y up).
    z_up: bool,
    /// Where the file's floor is, metres (0: the feet stand at 0).
    floor: f64,
    /// A joint above the pelvis: its name and whether it stands on the floor (else at the
    /// pelvis).
    root: Option<(&'static str, bool)>,
    /// Joints at the pelvis, top down; the first drives the pelvis and carries the spine,
    /// the last carries the thighs.
    pelvis: &'static [&'static str],
    /// Spine joints bottom up (between pelvis and neck).
    spine: &'static [&'static str],
    /// Neck joints, then the head.
    neck: &'static [&'static str],
    head: &'static str,
    /// Thighs hang off the first spine joint (3ds Max Biped), not the last pelvis joint.
    thighs_under_spine: bool,
    /// Collars hang off the neck (3ds Max Biped), not the top spine joint.
    collars_under_neck: bool,
    /// Per side name of a part.
    side: fn(bool, &str) -> String,
    /// Leg chain, hip to toes.
    leg: &'static [(&'static str, At)],
    /// Arm chain, collar to hand.
    arm: &'static [(&'static str, At)],
}

use At::{Between, Stick};

const MIXAMO_LEG: &[(&str, At)] = &[
    ("UpLeg", Stick(Joint::LeftHip)),
    ("Leg", Stick(Joint::LeftKnee)),
    ("Foot", Stick(Joint::LeftAnkle)),
    ("ToeBase", Stick(Joint::LeftFoot)),
];
const MIXAMO_ARM: &[(&str, At)] = &[
    ("Shoulder", Stick(Joint::LeftCollar)),
    ("Arm", Stick(Joint::LeftShoulder)),
    ("ForeArm", Stick(Joint::LeftElbow)),
    ("Hand", Stick(Joint::LeftWrist)),
];
const UNITY_LEG: &[(&str, At)] = &[
    ("UpperLeg", Stick(Joint::LeftHip)),
    ("LowerLeg", Stick(Joint::LeftKnee)),
    ("Foot", Stick(Joint::LeftAnkle)),
    ("Toes", Stick(Joint::LeftFoot)),
];
const UNITY_ARM: &[(&str, At)] = &[
    ("Shoulder", Stick(Joint::LeftCollar)),
    ("UpperArm", Stick(Joint::LeftShoulder)),
    ("LowerArm", Stick(Joint::LeftElbow)),
    ("Hand", Stick(Joint::LeftWrist)),
];

fn left_right(left: bool, part: &str) -> String {
    format!("{}{part}", if left { "Left" } else { "Right" })
}

fn conventions() -> Vec<Conv> {
    vec![
        Conv {
            label: "Unity Humanoid",
            family: Family::Generic,
            convention: "Unity Humanoid",
            height: 1.70,
            units: 1.0,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["Hips"],
            spine: &["Spine", "Chest", "UpperChest"],
            neck: &["Neck"],
            head: "Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: left_right,
            leg: UNITY_LEG,
            arm: UNITY_ARM,
        },
        Conv {
            label: "Perception Neuron",
            family: Family::Meta27,
            convention: "Meta/FAIR 27-joint",
            height: 1.75,
            units: 0.01,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["Hips"],
            spine: &["Spine", "Spine1", "Spine2", "Spine3"],
            neck: &["Neck"],
            head: "Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: left_right,
            leg: &[
                ("UpLeg", Stick(Joint::LeftHip)),
                ("Leg", Stick(Joint::LeftKnee)),
                ("Foot", Stick(Joint::LeftAnkle)),
            ],
            arm: MIXAMO_ARM,
        },
        Conv {
            label: "Xsens",
            family: Family::Generic,
            convention: "Xsens",
            height: 1.82,
            units: 0.01,
            z_up: false,
            floor: 0.12,
            root: None,
            pelvis: &["Pelvis"],
            spine: &["L5", "L3", "T12", "T8"],
            neck: &["Neck"],
            head: "Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: left_right,
            leg: &[
                ("UpperLeg", Stick(Joint::LeftHip)),
                ("LowerLeg", Stick(Joint::LeftKnee)),
                ("Foot", Stick(Joint::LeftAnkle)),
                ("Toe", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("Shoulder", Stick(Joint::LeftCollar)),
                ("UpperArm", Stick(Joint::LeftShoulder)),
                ("ForeArm", Stick(Joint::LeftElbow)),
                ("Hand", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "Perfume",
            family: Family::Generic,
            convention: "Perfume",
            height: 1.58,
            units: 0.01,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["Hips"],
            spine: &["Chest", "Chest2", "Chest3", "Chest4"],
            neck: &["Neck"],
            head: "Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: left_right,
            leg: &[
                ("Hip", Stick(Joint::LeftHip)),
                ("Knee", Stick(Joint::LeftKnee)),
                ("Ankle", Stick(Joint::LeftAnkle)),
                ("Toe", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("Collar", Stick(Joint::LeftCollar)),
                ("Shoulder", Stick(Joint::LeftShoulder)),
                ("Elbow", Stick(Joint::LeftElbow)),
                ("Wrist", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "Biovision (Hip/Knee/Ankle)",
            family: Family::Generic,
            convention: "Biovision",
            height: 1.76,
            units: 0.0254,
            z_up: false,
            floor: -0.05,
            root: None,
            pelvis: &["Hips"],
            spine: &["Chest"],
            neck: &["Neck"],
            head: "Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: left_right,
            leg: &[
                ("Hip", Stick(Joint::LeftHip)),
                ("Knee", Stick(Joint::LeftKnee)),
                ("Ankle", Stick(Joint::LeftAnkle)),
            ],
            arm: &[
                ("Collar", Stick(Joint::LeftCollar)),
                ("Shoulder", Stick(Joint::LeftShoulder)),
                ("Elbow", Stick(Joint::LeftElbow)),
                ("Wrist", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "Biovision (UpArm/LowArm)",
            family: Family::Generic,
            convention: "Biovision",
            height: 1.66,
            units: 0.0254,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["Hips"],
            spine: &["Chest"],
            neck: &["Neck"],
            head: "Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: left_right,
            leg: &[
                ("UpLeg", Stick(Joint::LeftHip)),
                ("LowLeg", Stick(Joint::LeftKnee)),
                ("Foot", Stick(Joint::LeftAnkle)),
            ],
            arm: &[
                ("Collar", Stick(Joint::LeftCollar)),
                ("UpArm", Stick(Joint::LeftShoulder)),
                ("LowArm", Stick(Joint::LeftElbow)),
                ("Hand", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "DAZ Genesis",
            family: Family::Generic,
            convention: "DAZ Genesis",
            height: 1.73,
            units: 0.01,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["hip", "pelvis"],
            spine: &["abdomenLower", "abdomenUpper", "chestLower", "chestUpper"],
            neck: &["neckLower", "neckUpper"],
            head: "head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: |left, part| format!("{}{part}", if left { "l" } else { "r" }),
            leg: &[
                ("ThighBend", Stick(Joint::LeftHip)),
                ("ThighTwist", Between(0.5)),
                ("Shin", Stick(Joint::LeftKnee)),
                ("Foot", Stick(Joint::LeftAnkle)),
                ("Toe", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("Collar", Stick(Joint::LeftCollar)),
                ("ShldrBend", Stick(Joint::LeftShoulder)),
                ("ShldrTwist", Between(0.5)),
                ("ForearmBend", Stick(Joint::LeftElbow)),
                ("ForearmTwist", Between(0.5)),
                ("Hand", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "Mixamo, `Char1:` namespace, L_/R_ sides",
            family: Family::Generic,
            convention: "Mixamo",
            height: 1.80,
            units: 0.01,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["Char1:Hips"],
            spine: &["Char1:Spine", "Char1:Spine1", "Char1:Spine2"],
            neck: &["Char1:Neck"],
            head: "Char1:Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: |left, part| format!("Char1:{}_{part}", if left { "L" } else { "R" }),
            leg: MIXAMO_LEG,
            arm: MIXAMO_ARM,
        },
        Conv {
            label: "Mixamo, `mixamorig7:` namespace",
            family: Family::Mixamo,
            convention: "Mixamo-named (e.g. Rokoko)",
            height: 1.80,
            units: 0.01,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["mixamorig7:Hips"],
            spine: &["mixamorig7:Spine", "mixamorig7:Spine1", "mixamorig7:Spine2"],
            neck: &["mixamorig7:Neck"],
            head: "mixamorig7:Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: |left, part| format!("mixamorig7:{}", left_right(left, part)),
            leg: MIXAMO_LEG,
            arm: MIXAMO_ARM,
        },
        Conv {
            label: "lower-case DAZ/ASF (lhip, lknee, lshoulder)",
            family: Family::Generic,
            convention: "lower-case l/r (DAZ, ASF)",
            height: 1.69,
            units: 0.001,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["hips"],
            spine: &["lowerback", "chest"],
            neck: &["neck"],
            head: "head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: |left, part| format!("{}{part}", if left { "l" } else { "r" }),
            leg: &[
                ("hip", Stick(Joint::LeftHip)),
                ("knee", Stick(Joint::LeftKnee)),
                ("ankle", Stick(Joint::LeftAnkle)),
                ("toes", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("collar", Stick(Joint::LeftCollar)),
                ("shoulder", Stick(Joint::LeftShoulder)),
                ("elbow", Stick(Joint::LeftElbow)),
                ("wrist", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "MakeHuman default rig",
            family: Family::Generic,
            convention: "MakeHuman",
            height: 1.68,
            units: 0.1,
            z_up: false,
            floor: 0.0,
            root: None,
            pelvis: &["root"],
            spine: &["spine05", "spine04", "spine03", "spine02", "spine01"],
            neck: &["neck01", "neck02", "neck03"],
            head: "head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: |left, part| format!("{part}.{}", if left { "L" } else { "R" }),
            leg: &[
                ("pelvis", Between(0.6)),
                ("upperleg01", Stick(Joint::LeftHip)),
                ("upperleg02", Between(0.5)),
                ("lowerleg01", Stick(Joint::LeftKnee)),
                ("lowerleg02", Between(0.5)),
                ("foot", Stick(Joint::LeftAnkle)),
                ("toe1-1", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("clavicle", Stick(Joint::LeftCollar)),
                ("shoulder01", Between(0.7)),
                ("upperarm01", Stick(Joint::LeftShoulder)),
                ("upperarm02", Between(0.5)),
                ("lowerarm01", Stick(Joint::LeftElbow)),
                ("lowerarm02", Between(0.5)),
                ("wrist", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "Bandai-Namco",
            family: Family::Generic,
            convention: "Bandai-Namco",
            height: 1.77,
            units: 0.01,
            z_up: false,
            floor: 0.0,
            root: Some(("joint_Root", true)),
            pelvis: &["Hips"],
            spine: &["Spine", "Chest"],
            neck: &["Neck"],
            head: "Head",
            thighs_under_spine: false,
            collars_under_neck: false,
            side: |left, part| format!("{part}_{}", if left { "L" } else { "R" }),
            leg: &[
                ("UpperLeg", Stick(Joint::LeftHip)),
                ("LowerLeg", Stick(Joint::LeftKnee)),
                ("Foot", Stick(Joint::LeftAnkle)),
                ("Toes", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("Shoulder", Stick(Joint::LeftCollar)),
                ("UpperArm", Stick(Joint::LeftShoulder)),
                ("LowerArm", Stick(Joint::LeftElbow)),
                ("Hand", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "3ds Max Biped (Bip01_), Z up",
            family: Family::Generic,
            convention: "3ds Max Biped",
            height: 1.85,
            units: 0.0254,
            z_up: true,
            floor: 0.0,
            root: Some(("Bip01", false)),
            pelvis: &["Bip01_Pelvis"],
            spine: &["Bip01_Spine", "Bip01_Spine1"],
            neck: &["Bip01_Neck"],
            head: "Bip01_Head",
            thighs_under_spine: true,
            collars_under_neck: true,
            side: |left, part| format!("Bip01_{}_{part}", if left { "L" } else { "R" }),
            leg: &[
                ("Thigh", Stick(Joint::LeftHip)),
                ("Calf", Stick(Joint::LeftKnee)),
                ("Foot", Stick(Joint::LeftAnkle)),
                ("Toe0", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("Clavicle", Stick(Joint::LeftCollar)),
                ("UpperArm", Stick(Joint::LeftShoulder)),
                ("Forearm", Stick(Joint::LeftElbow)),
                ("Hand", Stick(Joint::LeftWrist)),
            ],
        },
        Conv {
            label: "3ds Max Biped (Bip01 with spaces), Z up",
            family: Family::Generic,
            convention: "3ds Max Biped",
            height: 1.62,
            units: 0.0254,
            z_up: true,
            floor: 0.0,
            root: Some(("Bip01", false)),
            pelvis: &["Bip01 Pelvis"],
            spine: &["Bip01 Spine", "Bip01 Spine1", "Bip01 Spine2"],
            neck: &["Bip01 Neck"],
            head: "Bip01 Head",
            thighs_under_spine: true,
            collars_under_neck: true,
            side: |left, part| format!("Bip01 {} {part}", if left { "L" } else { "R" }),
            leg: &[
                ("Thigh", Stick(Joint::LeftHip)),
                ("Calf", Stick(Joint::LeftKnee)),
                ("Foot", Stick(Joint::LeftAnkle)),
                ("Toe0", Stick(Joint::LeftFoot)),
            ],
            arm: &[
                ("Clavicle", Stick(Joint::LeftCollar)),
                ("UpperArm", Stick(Joint::LeftShoulder)),
                ("Forearm", Stick(Joint::LeftElbow)),
                ("Hand", Stick(Joint::LeftWrist)),
            ],
        },
    ]
}

/// Frames of the test motion and their rate.
const FRAMES: usize = 30;
const FPS: f64 = 30.0;

/// Known angles at frame `f` (degrees): left shoulder drop, left elbow bend, right hip
/// flexion, right knee bend. None is zero at frame 0 (a zero first frame would read as a
/// reference pose).
fn angles(f: usize) -> [f64; 4] {
    let t = f as f64 / (FRAMES - 1) as f64;
    [
        10.0 + 30.0 * t,
        20.0 + 50.0 * t,
        5.0 + 25.0 * t,
        10.0 + 60.0 * t,
    ]
}

/// A joint of the written skeleton.
struct SrcJoint {
    name: String,
    parent: Option<usize>,
    /// Rest position, metres, Y up.
    pos: DVec3,
    end: Option<DVec3>,
    /// The stick joint it drives, if any, and on which side.
    drives: Option<Joint>,
}

fn mirror_joint(j: Joint, left: bool) -> Joint {
    if left { j } else { j.mirror() }
}

/// The convention's skeleton at its height, Y up, metres.
fn skeleton(c: &Conv) -> Vec<SrcJoint> {
    let sk = Skeleton::with_height(c.height).unwrap();
    let p = sk.rest_positions();
    let at = |j: Joint| p[j.index()];
    let end_of = |j: Joint| sk.end_offset(j).unwrap_or(DVec3::ZERO);
    let mut out: Vec<SrcJoint> = Vec::new();
    let add = |out: &mut Vec<SrcJoint>, name: String, parent, pos, drives| -> usize {
        out.push(SrcJoint {
            name,
            parent,
            pos,
            end: None,
            drives,
        });
        out.len() - 1
    };
    let pelvis_pos = at(Joint::Pelvis);
    let mut parent = None;
    if let Some((name, on_floor)) = c.root {
        let pos = if on_floor {
            DVec3::new(pelvis_pos.x, 0.0, pelvis_pos.z)
        } else {
            pelvis_pos
        };
        parent = Some(add(&mut out, name.into(), None, pos, None));
    }
    let mut pelvis_chain = Vec::new();
    for (k, name) in c.pelvis.iter().enumerate() {
        let drives = (k == 0).then_some(Joint::Pelvis);
        parent = Some(add(&mut out, name.to_string(), parent, pelvis_pos, drives));
        pelvis_chain.push(parent.unwrap());
    }
    let pelvis_last = parent.unwrap();
    // The spine hangs off the first pelvis joint (DAZ Genesis: `hip` carries both
    // `abdomenLower` and `pelvis`, the thighs' parent).
    parent = Some(pelvis_chain[0]);
    // Spine joints spread from pelvis to neck; the stick's spine3 sits where the collars
    // and neck branch off.
    let neck_pos = at(Joint::Neck);
    let n = c.spine.len();
    let mut spine = Vec::new();
    for (k, name) in c.spine.iter().enumerate() {
        let pos = if k + 1 == n {
            at(Joint::Spine3)
        } else {
            pelvis_pos.lerp(at(Joint::Spine3), (k + 1) as f64 / n as f64)
        };
        parent = Some(add(&mut out, name.to_string(), parent, pos, None));
        spine.push(parent.unwrap());
    }
    let top = parent.unwrap();
    let mut neck_first = None;
    for (k, name) in c.neck.iter().enumerate() {
        let pos = neck_pos.lerp(at(Joint::Head), k as f64 / c.neck.len() as f64);
        let drives = (k == 0).then_some(Joint::Neck);
        parent = Some(add(&mut out, name.to_string(), parent, pos, drives));
        neck_first.get_or_insert(parent.unwrap());
    }
    let head = add(
        &mut out,
        c.head.into(),
        parent,
        at(Joint::Head),
        Some(Joint::Head),
    );
    out[head].end = Some(end_of(Joint::Head));

    for left in [true, false] {
        // Arm.
        let mut prev_pos = at(Joint::Spine3);
        let mut parent = Some(if c.collars_under_neck {
            neck_first.unwrap()
        } else {
            top
        });
        let chain = |list: &[(&str, At)], k: usize| -> Option<Joint> {
            list[k..].iter().find_map(|(_, a)| match a {
                Stick(j) => Some(*j),
                Between(_) => None,
            })
        };
        let mut last = 0;
        for (k, (part, a)) in c.arm.iter().enumerate() {
            let (pos, drives) = match a {
                Stick(j) => (at(mirror_joint(*j, left)), Some(mirror_joint(*j, left))),
                Between(f) => {
                    let next = chain(c.arm, k).map(|j| at(mirror_joint(j, left)));
                    (prev_pos.lerp(next.unwrap_or(prev_pos), *f), None)
                }
            };
            last = add(&mut out, (c.side)(left, part), parent, pos, drives);
            parent = Some(last);
            prev_pos = pos;
        }
        out[last].end = Some(end_of(mirror_joint(Joint::LeftWrist, left)));
        // Leg.
        let mut prev_pos = pelvis_pos;
        let mut parent = Some(if c.thighs_under_spine {
            spine[0]
        } else {
            pelvis_last
        });
        let mut last_stick = Joint::LeftHip;
        for (k, (part, a)) in c.leg.iter().enumerate() {
            let (pos, drives) = match a {
                Stick(j) => {
                    last_stick = *j;
                    (at(mirror_joint(*j, left)), Some(mirror_joint(*j, left)))
                }
                Between(f) => {
                    let next = chain(c.leg, k).map(|j| at(mirror_joint(j, left)));
                    (prev_pos.lerp(next.unwrap_or(prev_pos), *f), None)
                }
            };
            last = add(&mut out, (c.side)(left, part), parent, pos, drives);
            parent = Some(last);
            prev_pos = pos;
        }
        out[last].end = Some(if last_stick == Joint::LeftFoot {
            end_of(mirror_joint(Joint::LeftFoot, left))
        } else {
            // No toe joint: the ankle's bone ends at the ball.
            at(mirror_joint(Joint::LeftFoot, left)) - at(mirror_joint(Joint::LeftAnkle, left))
        });
    }
    out
}

/// Y-up metres to the file's axes and units (Z up: x, -z, y).
fn to_file(c: &Conv, v: DVec3) -> DVec3 {
    let v = v / c.units;
    if c.z_up {
        DVec3::new(v.x, -v.z, v.y)
    } else {
        v
    }
}

/// The rotation channel (in `Zrotation Xrotation Yrotation` order, 0-based) about a Y-up
/// axis: 0 = Z, 1 = X, 2 = Y, with the sign the file's axes give it.
fn channel(c: &Conv, axis: char) -> (usize, f64) {
    match (axis, c.z_up) {
        ('x', _) => (1, 1.0),
        ('y', false) => (2, 1.0),
        ('y', true) => (0, 1.0),
        ('z', false) => (0, 1.0),
        // Y-up z is file -y.
        ('z', true) => (2, -1.0),
        _ => unreachable!(),
    }
}

/// Writes the convention's BVH: `frames` frames of motion, `declared` in the header.
fn write_bvh(c: &Conv, frame_time: f64, frames: usize, declared: usize) -> String {
    let joints = skeleton(c);
    let mut children = vec![Vec::new(); joints.len()];
    for (i, j) in joints.iter().enumerate() {
        if let Some(p) = j.parent {
            children[p].push(i);
        }
    }
    let mut s = String::from("HIERARCHY\n");
    let mut order = Vec::new();
    fn write(
        s: &mut String,
        c: &Conv,
        joints: &[SrcJoint],
        children: &[Vec<usize>],
        i: usize,
        depth: usize,
        order: &mut Vec<usize>,
    ) {
        let ind = "  ".repeat(depth);
        let j = &joints[i];
        order.push(i);
        let off = match j.parent {
            None => to_file(c, j.pos + DVec3::Y * c.floor),
            Some(p) => to_file(c, j.pos - joints[p].pos),
        };
        let kw = if j.parent.is_none() { "ROOT" } else { "JOINT" };
        let _ = writeln!(s, "{ind}{kw} {}\n{ind}{{", j.name);
        let _ = writeln!(s, "{ind}  OFFSET {:.6} {:.6} {:.6}", off.x, off.y, off.z);
        if j.parent.is_none() {
            let _ = writeln!(
                s,
                "{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            );
        } else {
            let _ = writeln!(s, "{ind}  CHANNELS 3 Zrotation Xrotation Yrotation");
        }
        for &k in &children[i] {
            write(s, c, joints, children, k, depth + 1, order);
        }
        if let Some(e) = j.end {
            let e = to_file(c, e);
            let _ = writeln!(
                s,
                "{ind}  End Site\n{ind}  {{\n{ind}    OFFSET {:.6} {:.6} {:.6}\n{ind}  }}",
                e.x, e.y, e.z
            );
        }
        let _ = writeln!(s, "{ind}}}");
    }
    write(&mut s, c, &joints, &children, 0, 0, &mut order);
    let _ = write!(
        s,
        "MOTION\nFrames: {declared}\nFrame Time: {frame_time:.7}\n"
    );
    for f in 0..frames {
        let [drop, elbow, flex, knee] = angles(f);
        let mut values = Vec::new();
        for &i in &order {
            let j = &joints[i];
            let mut rot = [0.0; 3];
            let mut set = |axis: char, deg: f64| {
                let (k, sign) = channel(c, axis);
                rot[k] = sign * deg;
            };
            match j.drives {
                // The left upper arm (along +X) drops about the forward axis.
                Some(Joint::LeftShoulder) => set('z', -drop),
                // The left forearm swings forward about the vertical.
                Some(Joint::LeftElbow) => set('y', -elbow),
                // The right thigh swings forward about the lateral axis.
                Some(Joint::RightHip) => set('x', -flex),
                // The right shin swings back.
                Some(Joint::RightKnee) => set('x', knee),
                _ => {}
            }
            if j.parent.is_none() {
                let p = to_file(c, j.pos + DVec3::Y * c.floor);
                values.extend([p.x, p.y, p.z]);
            }
            values.extend(rot);
        }
        let line: Vec<String> = values.iter().map(|v| format!("{v:.6}")).collect();
        s += &line.join(" ");
        s += "\n";
    }
    s
}

fn options() -> ImportOptions {
    ImportOptions {
        output_fps: None,
        ..ImportOptions::default()
    }
}

/// The four measured angles of frame `f` of an imported motion (degrees).
fn measured(m: &Motion, f: usize) -> [f64; 4] {
    let p = m.pose(f).positions;
    let bone = |a: Joint, b: Joint| p[b.index()] - p[a.index()];
    let upper = bone(Joint::LeftShoulder, Joint::LeftElbow);
    let drop = angle_deg(upper, DVec3::new(upper.x, 0.0, upper.z));
    let elbow = angle_deg(upper, bone(Joint::LeftElbow, Joint::LeftWrist));
    let thigh = bone(Joint::RightHip, Joint::RightKnee);
    let flex = angle_deg(thigh, -DVec3::Y);
    let knee = angle_deg(thigh, bone(Joint::RightKnee, Joint::RightAnkle));
    [drop, elbow, flex, knee]
}

/// Per frame, the lowest of the left heel and ball above their rest heights (the planted
/// foot).
fn planted_height(m: &Motion, f: usize) -> f64 {
    let rest = m.skeleton().rest_positions();
    let p = m.pose(f).positions;
    [Joint::LeftAnkle, Joint::LeftFoot]
        .iter()
        .map(|j| p[j.index()].y - rest[j.index()].y)
        .fold(f64::INFINITY, f64::min)
}

/// What one convention imported as, for the docs' table.
struct Outcome {
    label: &'static str,
    family: Family,
    convention: String,
    metres_per_unit: f64,
    height: f64,
    worst_angle: f64,
    worst_floor: f64,
}

fn check(c: &Conv) -> Outcome {
    let text = write_bvh(c, 1.0 / FPS, FRAMES, FRAMES);
    let imp: Imported =
        import_bvh_str(&text, &options()).unwrap_or_else(|e| panic!("{}: {e}\n{text}", c.label));
    let (m, r) = (&imp.motion, &imp.report);
    assert_eq!(r.family, c.family, "{}: {:?}", c.label, r.warnings);
    assert_eq!(r.convention, c.convention, "{}", c.label);
    assert_eq!(m.len(), FRAMES, "{}", c.label);
    // Every limb joint driven by the joint that moves it, and every other joint but the
    // spine by the joint the convention means for it (none where it has none: the toes of
    // Biovision and Perception Neuron).
    let src = skeleton(c);
    let name_of = |k: usize| c.spine[k].to_string();
    assert_eq!(
        r.mapping[Joint::Spine1.index()].source,
        Some(name_of(0)),
        "{}",
        c.label
    );
    assert_eq!(
        r.mapping[Joint::Spine3.index()].source,
        Some(name_of(c.spine.len() - 1)),
        "{}",
        c.label
    );
    for j in Joint::ALL {
        if matches!(j, Joint::Spine1 | Joint::Spine2 | Joint::Spine3) {
            continue;
        }
        let want = src
            .iter()
            .find(|s| s.drives == Some(j))
            .map(|s| s.name.clone());
        assert_eq!(
            r.mapping[j.index()].source,
            want,
            "{}: {} mapped to {:?}",
            c.label,
            j.name(),
            r.mapping[j.index()].source
        );
    }
    assert!(!r.dropped_reference_frame, "{}", c.label);
    // The known angles, frame by frame.
    let mut worst_angle: f64 = 0.0;
    for f in 0..FRAMES {
        let want = angles(f);
        let got = measured(m, f);
        for k in 0..4 {
            let e = (got[k] - want[k]).abs();
            worst_angle = worst_angle.max(e);
            assert!(
                e < 3.0,
                "{} frame {f}: angle {k} is {:.2}, want {:.2} (all {got:.1?})",
                c.label,
                got[k],
                want[k]
            );
        }
    }
    // A human's height; when units are known or guessed, the body's own.
    assert!(
        (1.4..2.0).contains(&r.source_height),
        "{}: height {}",
        c.label,
        r.source_height
    );
    if c.family != Family::Meta27 {
        assert!(
            (r.source_height - c.height).abs() < 0.02,
            "{}: height {} for a {} m body",
            c.label,
            r.source_height,
            c.height
        );
        assert!(
            (r.metres_per_unit / c.units - 1.0).abs() < 1e-9,
            "{}: {} m per unit, want {}",
            c.label,
            r.metres_per_unit,
            c.units
        );
    }
    // The planted left foot on the floor in every frame, whatever the file's floor.
    let mut worst_floor: f64 = 0.0;
    for f in 0..FRAMES {
        let h = planted_height(m, f);
        worst_floor = worst_floor.max(h.abs());
        assert!(
            h.abs() < 0.01,
            "{} frame {f}: left foot at {h:.3} m",
            c.label
        );
    }
    Outcome {
        label: c.label,
        family: r.family,
        convention: r.convention.clone(),
        metres_per_unit: r.metres_per_unit,
        height: r.source_height,
        worst_angle,
        worst_floor,
    }
}

#[test]
fn every_convention_imports_with_every_limb_moving() {
    let mut rows = Vec::new();
    for c in conventions() {
        rows.push(check(&c));
    }
    println!(
        "| convention | family | read as | m per unit | height (m) | worst angle error (deg) | worst planted-foot height (m) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for o in rows {
        println!(
            "| {} | {:?} | {} | {} | {:.3} | {:.3} | {:.4} |",
            o.label,
            o.family,
            o.convention,
            o.metres_per_unit,
            o.height,
            o.worst_angle,
            o.worst_floor
        );
    }
}

fn unity() -> Conv {
    conventions().remove(0)
}

#[test]
fn a_nameless_joint_between_upper_arm_and_hand_is_the_elbow_by_the_tree() {
    let c = unity();
    let text = write_bvh(&c, 1.0 / FPS, FRAMES, FRAMES).replace("LeftLowerArm", "LeftGadget");
    let imp = import_bvh_str(&text, &options()).unwrap();
    let r = &imp.report;
    assert_eq!(r.family, Family::Generic);
    assert_eq!(
        r.mapping[Joint::LeftElbow.index()].source.as_deref(),
        Some("LeftGadget")
    );
    let got = measured(&imp.motion, FRAMES - 1);
    assert!((got[1] - angles(FRAMES - 1)[1]).abs() < 3.0, "{got:?}");
}

#[test]
fn a_skeleton_missing_an_elbow_is_refused_unless_partial_is_allowed() {
    // The left forearm removed: the hand hangs off the upper arm.
    let c = unity();
    let text = write_bvh(&c, 1.0 / FPS, FRAMES, FRAMES);
    let bvh = trj::motion::Bvh::parse(&text).unwrap();
    let cut = bvh.joint_index("LeftLowerArm").unwrap();
    let mut b = bvh.clone();
    let hand = b.joint_index("LeftHand").unwrap();
    b.joints[hand].parent = b.joints[cut].parent;
    let off = b.joints[cut].offset;
    b.joints[hand].offset += off;
    // Drop the joint and its channels.
    let start = b.joints[cut].channel_start;
    let width = b.joints[cut].channels.len();
    let mut values = Vec::new();
    for f in 0..b.frame_count {
        let v = b.frame(f);
        values.extend_from_slice(&v[..start]);
        values.extend_from_slice(&v[start + width..]);
    }
    b.values = values;
    b.channel_count -= width;
    b.joints.remove(cut);
    for j in b.joints.iter_mut() {
        if j.channel_start > start {
            j.channel_start -= width;
        }
        j.parent = j.parent.map(|p| if p > cut { p - 1 } else { p });
    }
    let text = b.to_bvh_string();
    let err = import_bvh_str(&text, &options()).unwrap_err();
    let msg = err.to_string();
    match &err {
        ImportError::UnmappedLimbs {
            convention,
            missing,
            joints,
        } => {
            assert_eq!(missing, &vec!["left_elbow"], "{msg}");
            assert_eq!(convention, "Unity Humanoid");
            assert!(joints.iter().any(|j| j == "LeftUpperArm"), "{msg}");
        }
        other => panic!("expected UnmappedLimbs, got {other:?}"),
    }
    assert!(
        msg.contains("left_elbow") && msg.contains("LeftHand"),
        "{msg}"
    );
    let partial = ImportOptions {
        allow_partial: true,
        ..options()
    };
    let imp = import_bvh_str(&text, &partial).unwrap();
    assert!(
        imp.report.mapping[Joint::LeftElbow.index()]
            .source
            .is_none()
    );
    assert!(
        imp.report
            .warnings
            .iter()
            .any(|w| w.contains("allow_partial") && w.contains("left_elbow")),
        "{:?}",
        imp.report.warnings
    );
}

#[test]
fn an_unknown_skeleton_is_refused_naming_the_unmapped_stick_joints() {
    let text = unity_text()
        .replace("Left", "Port")
        .replace("Right", "Starboard")
        .replace("Upper", "Fore")
        .replace("Lower", "Aft");
    let err = import_bvh_str(&text, &options()).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, ImportError::UnknownSkeleton { .. }),
        "{err:?}"
    );
    for j in ["left_hip", "right_knee", "left_shoulder", "right_elbow"] {
        assert!(msg.contains(j), "{msg}");
    }
    assert!(msg.contains("PortForeLeg"), "{msg}");
}

fn unity_text() -> String {
    write_bvh(&unity(), 1.0 / FPS, FRAMES, FRAMES)
}

#[test]
fn absurd_header_frame_rates_are_refused_unless_the_rate_is_given() {
    let c = unity();
    for frame_time in [1.0 / 7.0, 1.0, 1.0 / 2000.0] {
        let text = write_bvh(&c, frame_time, FRAMES, FRAMES);
        let err = import_bvh_str(&text, &options()).unwrap_err();
        match err {
            ImportError::ImplausibleFrameRate { header_fps, .. } => {
                assert!((header_fps * frame_time - 1.0).abs() < 1e-5, "{header_fps}")
            }
            ref other => panic!("expected ImplausibleFrameRate, got {other:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("Frame Time") && msg.contains("source_fps"),
            "{msg}"
        );
        let given = ImportOptions {
            source_fps: Some(30.0),
            ..options()
        };
        let imp = import_bvh_str(&text, &given).unwrap();
        assert_eq!(imp.report.source_fps, 30.0);
        assert_eq!(imp.motion.fps(), 30.0);
        assert!(
            imp.report
                .warnings
                .iter()
                .any(|w| w.contains("implausible")),
            "{:?}",
            imp.report.warnings
        );
    }
    // 10 and 1000 fps are taken as they are.
    for frame_time in [0.1, 0.001] {
        let text = write_bvh(&c, frame_time, FRAMES, FRAMES);
        let imp = import_bvh_str(&text, &options()).unwrap();
        assert!((imp.report.source_fps * frame_time - 1.0).abs() < 1e-5);
    }
}

#[test]
fn more_frames_than_declared_imports_the_declared_ones_with_a_warning() {
    let c = unity();
    let text = write_bvh(&c, 1.0 / FPS, FRAMES, 20);
    let imp = import_bvh_str(&text, &options()).unwrap();
    assert_eq!(imp.report.source_frames, 20);
    assert_eq!(imp.motion.len(), 20);
    let w = imp.report.warnings.join("; ");
    assert!(
        w.contains("10 more frames") && w.contains("Frames: 20"),
        "{w}"
    );
    // The 20 frames are the file's first 20.
    let full = import_bvh_str(&unity_text(), &options()).unwrap();
    for f in 0..20 {
        let (a, b) = (measured(&imp.motion, f), measured(&full.motion, f));
        assert!(
            (0..4).all(|k| (a[k] - b[k]).abs() < 1e-9),
            "frame {f}: {a:?} vs {b:?}"
        );
    }
    // The same through a file.
    let path = std::env::temp_dir().join(format!("trj_extra_frames_{}.bvh", std::process::id()));
    std::fs::write(&path, &text).unwrap();
    let from_file = import_bvh_file(&path, &options());
    let _ = std::fs::remove_file(&path);
    let from_file = from_file.unwrap();
    assert_eq!(from_file.motion, imp.motion);
    assert_eq!(from_file.report.warnings, imp.report.warnings);
    // Fewer frames than declared stays an error.
    let short = write_bvh(&c, 1.0 / FPS, 10, 20);
    assert!(matches!(
        import_bvh_str(&short, &options()),
        Err(ImportError::Bvh(_))
    ));
}

/// FNV-1a over the bits of every frame's root and rotations.
fn digest(m: &Motion) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: f64| {
        for b in x.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x100_0000_01b3);
        }
    };
    for f in m.frames() {
        for v in f.root.to_array() {
            eat(v);
        }
        for q in &f.rotations {
            for v in q.to_array() {
                eat(v);
            }
        }
    }
    h
}

#[test]
fn the_shared_clips_import_bit_for_bit_as_before_the_generic_matcher() {
    let Some(data) = shared_data() else { return };
    let mut got = Vec::new();
    for path in mocap_files(&data) {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let options = ImportOptions {
            source_fps: source_fps_override(&name),
            ..ImportOptions::default()
        };
        let imp = import_bvh_file(&path, &options).unwrap();
        assert_ne!(imp.report.family, Family::Generic, "{name}");
        got.push((name, digest(&imp.motion)));
    }
    for (name, d) in &got {
        println!("(\"{name}\", 0x{d:016x}),");
    }
    assert_eq!(got.len(), PINNED.len(), "one pinned digest per shared clip");
    for (name, want) in PINNED {
        let d = got
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("{name} missing"))
            .1;
        assert_eq!(d, *want, "{name}: the import changed");
    }
}

/// Digests of the shared clips' imports (default options, the salsa clip at 60 fps). The
/// importer before the generic matcher gave every one of these bit for bit (its imported
/// frames and reports were dumped before and after the change and compared).
const PINNED: &[(&str, u64)] = &[
    ("cmu_01_01_forward_jumps_mb.bvh", 0xbf30f47dee9284f2),
    ("cmu_02_01_walk_daz.bvh", 0xae5a21fe1c8aba48),
    ("cmu_02_01_walk_mb.bvh", 0x40513e3d895411d1),
    ("cmu_02_03_run_jog_mb.bvh", 0x88dd1d86808fcb3a),
    ("cmu_02_04_jump_balance_mb.bvh", 0xc818df6eb5ab84b0),
    ("cmu_02_05_punch_strike_mb.bvh", 0xfda1fca9ee6e9e53),
    ("cmu_05_01_walk_mb.bvh", 0xaf33d4cb0f98a66f),
    ("cmu_05_02_modern_dance_mb.bvh", 0x60d9e71420431253),
    ("cmu_05_11_pirouette_mb.bvh", 0xb4d65cea17f4820e),
    ("cmu_05_20_modern_dance_daz.bvh", 0x3b6cbc72c99ad09a),
    ("cmu_05_20_modern_dance_mb.bvh", 0x12029a7d14e0702a),
    ("cmu_07_01_walk_mb.bvh", 0x0d252aa7d1795428),
    ("cmu_09_01_run_mb.bvh", 0x10db1a0f548517f0),
    ("cmu_09_05_run_mb.bvh", 0xf84fefc7d521fac8),
    ("cmu_09_06_run_daz.bvh", 0x4d76739d15de8eec),
    ("cmu_131_01_start_walk_stop_max.bvh", 0xdc0803142674e464),
    ("cmu_131_03_start_hop_stop_max.bvh", 0xbebd811ad59d562f),
    ("cmu_135_09_oiduki_lunge_punch_daz.bvh", 0x91ef58c1fea5ff14),
    ("cmu_13_11_forward_jump_daz.bvh", 0x836161d0508ec407),
    ("cmu_16_01_jump_amc30.bvh", 0xd60dd966a4c59703),
    ("cmu_jumping_jacks_max30.bvh", 0xa131208085392823),
    ("cmu_salsa_aclstm10_daz.bvh", 0x33d6c0842fe04c3f),
    ("meta_fair1_jumping.bvh", 0x3b16167d6529411a),
    ("rokoko_jesse_dance.bvh", 0x178fc13843849974),
];

#[test]
fn rotations_of_untouched_joints_stay_at_rest() {
    // The right elbow never moves in the test motion: the import holds it straight.
    let imp = import_bvh_str(&unity_text(), &options()).unwrap();
    for f in 0..FRAMES {
        let q = imp.motion.frames()[f].rotations[Joint::RightElbow.index()];
        assert!(q.angle_between(DQuat::IDENTITY) < 1e-6, "frame {f}: {q:?}");
    }
}

#[test]
fn gltf_rigs_fall_back_to_the_same_matcher_and_known_rigs_keep_their_maps() {
    use trj::motion::JointMap;
    // A Unity Humanoid rig: no known map fits, the generic matcher does.
    let joints = skeleton(&unity());
    let names: Vec<&str> = joints.iter().map(|j| j.name.as_str()).collect();
    let parents: Vec<Option<usize>> = joints.iter().map(|j| j.parent).collect();
    assert!(JointMap::detect_names(&names).is_err());
    let map = JointMap::detect_tree(&names, &parents).unwrap();
    assert_eq!(map.name, "generic (Unity Humanoid)");
    for (joint, want) in [
        (Joint::LeftHip, "LeftUpperLeg"),
        (Joint::RightKnee, "RightLowerLeg"),
        (Joint::LeftShoulder, "LeftUpperArm"),
        (Joint::RightElbow, "RightLowerArm"),
        (Joint::LeftCollar, "LeftShoulder"),
        (Joint::Spine3, "UpperChest"),
    ] {
        let got = map
            .pairs
            .iter()
            .find(|(j, _)| *j == joint)
            .map(|(_, n)| n.as_str());
        assert_eq!(got, Some(want), "{}", joint.name());
    }
    // The skin's order need not put parents first: the same rig listed backwards.
    let n = names.len();
    let rev_names: Vec<&str> = names.iter().rev().copied().collect();
    let rev_parents: Vec<Option<usize>> =
        parents.iter().rev().map(|p| p.map(|p| n - 1 - p)).collect();
    let rev = JointMap::generic(&rev_names, &rev_parents).unwrap();
    let mut a = map.pairs.clone();
    let mut b = rev.pairs.clone();
    a.sort();
    b.sort();
    assert_eq!(a, b);
    // Known rigs keep their maps: the names alone decide before the generic matcher.
    let cesium = JointMap::cesium_man();
    let cesium_names: Vec<&str> = cesium.pairs.iter().map(|(_, n)| n.as_str()).collect();
    let no_parents = vec![None; cesium_names.len()];
    assert_eq!(
        JointMap::detect_tree(&cesium_names, &no_parents).unwrap(),
        cesium
    );
    let cmu = JointMap::cmu_mb();
    let cmu_names: Vec<&str> = cmu.pairs.iter().map(|(_, n)| n.as_str()).collect();
    assert_eq!(
        JointMap::detect_tree(&cmu_names, &vec![None; cmu_names.len()])
            .unwrap()
            .name,
        "CMU MotionBuilder"
    );
    // The Fox's quadruped rig (its skin's joints and parents) stays refused: its legs have
    // no thighs, and the known maps' error says what is missing.
    let fox: &[(&str, Option<usize>)] = &[
        ("_rootJoint", None),
        ("b_Root_00", Some(0)),
        ("b_Hip_01", Some(1)),
        ("b_Spine01_02", Some(2)),
        ("b_Spine02_03", Some(3)),
        ("b_Neck_04", Some(4)),
        ("b_Head_05", Some(5)),
        ("b_RightUpperArm_06", Some(4)),
        ("b_RightForeArm_07", Some(7)),
        ("b_RightHand_08", Some(8)),
        ("b_LeftUpperArm_09", Some(4)),
        ("b_LeftForeArm_010", Some(10)),
        ("b_LeftHand_011", Some(11)),
        ("b_Tail01_012", Some(2)),
        ("b_Tail02_013", Some(13)),
        ("b_Tail03_014", Some(14)),
        ("b_LeftLeg01_015", Some(2)),
        ("b_LeftLeg02_016", Some(16)),
        ("b_LeftFoot01_017", Some(17)),
        ("b_LeftFoot02_018", Some(18)),
        ("b_RightLeg01_019", Some(2)),
        ("b_RightLeg02_020", Some(20)),
        ("b_RightFoot01_021", Some(21)),
        ("b_RightFoot02_022", Some(22)),
    ];
    let fox_names: Vec<&str> = fox.iter().map(|(n, _)| *n).collect();
    let fox_parents: Vec<Option<usize>> = fox.iter().map(|(_, p)| *p).collect();
    let e = JointMap::detect_tree(&fox_names, &fox_parents).unwrap_err();
    assert!(
        e.contains("finds no joint for") && e.contains("left_hip"),
        "{e}"
    );
}

#[test]
fn units_come_from_the_proportions_when_a_family_or_the_names_do_not_fix_them() {
    // A family table whose fixed unit makes no human: this project's own export (metres)
    // written in centimetres is read in centimetres, with a warning giving both heights.
    let sk = Skeleton::with_height(1.7).unwrap();
    let m = Motion::new(30.0, sk, vec![trj::motion::Frame::rest(&sk); 10]).unwrap();
    let mut b = trj::motion::Bvh::parse(&trj::motion::export::to_bvh_string(&m)).unwrap();
    for j in b.joints.iter_mut() {
        j.offset *= 100.0;
        j.end_site = j.end_site.map(|e| e * 100.0);
    }
    for f in 0..b.frame_count {
        for k in 0..3 {
            b.values[f * b.channel_count + k] *= 100.0;
        }
    }
    let r = import_bvh_str(&b.to_bvh_string(), &options())
        .unwrap()
        .report;
    assert_eq!(r.family, Family::Trj);
    assert_eq!(r.metres_per_unit, 0.01);
    // The export writes 6 decimals.
    assert!((r.source_height - 1.7).abs() < 1e-4, "{}", r.source_height);
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("170.00 m body") && w.contains("centimetres")),
        "{:?}",
        r.warnings
    );
    // Names that fix nothing and legs no common unit makes human (a 0.3 m figure in
    // metres): the warning says what was measured, the legs are scaled to 1.75 m.
    let mut c = unity();
    c.height = 0.3;
    let r = import_bvh_str(&write_bvh(&c, 1.0 / FPS, FRAMES, FRAMES), &options())
        .unwrap()
        .report;
    assert_eq!(r.family, Family::Generic);
    assert!((r.source_height - 1.75).abs() < 1e-6, "{}", r.source_height);
    let w = r.warnings.join("; ");
    assert!(
        w.contains("make no 0.5-2.5 m body") && w.contains("0.30 m in metres"),
        "{w}"
    );
}
