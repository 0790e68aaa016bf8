//! The BVH parser and writer: accepted variants, the malformed corpus, and a no-panic fuzz.

use std::path::PathBuf;

use glam::{DQuat, DVec3};
use proptest::prelude::*;
use trj::motion::bvh::{Bvh, BvhError, BvhLimits, Channel};

const GOOD: &str = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
\tJOINT Leg
\t{
\t\tOFFSET 2 -1 0
\t\tCHANNELS 6 Yrotation Xposition Xrotation Yposition Zrotation Zposition
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -8 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 90 0 0 0 0 0 0 0 0 0 0 0
1.5e0 2 3 0 0 0 10 20 30 45 4 0 5 0 6
";

fn bad_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/bvh_bad")
}

#[test]
fn parses_hierarchy_channels_and_values() {
    let b = Bvh::parse(GOOD).unwrap();
    assert_eq!(b.joints.len(), 3);
    assert_eq!(b.joints[1].name, "Spine");
    assert_eq!(b.joints[2].parent, Some(0));
    assert_eq!(b.joints[1].end_site, Some(DVec3::new(0.0, 5.0, 0.0)));
    assert_eq!(b.channel_count, 15);
    assert_eq!(b.joints[2].channel_start, 9);
    assert_eq!(b.joints[2].channels[0], Channel::Yrotation);
    assert_eq!(b.frame_count, 2);
    assert!((b.fps() - 30.0).abs() < 1e-3);
    assert_eq!(b.frame(1)[0], 1.5);
    // Root: position channels give the position; Zrotation 90 turns the spine's +Y to -X.
    let g = b.global_pose(Some(0));
    assert!(g[0].0.distance(DVec3::new(1.0, 2.0, 3.0)) < 1e-12);
    assert!(g[1].0.distance(DVec3::new(1.0 - 10.0, 2.0, 3.0)) < 1e-9);
    // Channel order is respected: Zrotation Xrotation Yrotation means Rz * Rx * Ry.
    let (_, r) = b.local_transform(1, Some(1));
    let expect = DQuat::from_rotation_z(10f64.to_radians())
        * DQuat::from_rotation_x(20f64.to_radians())
        * DQuat::from_rotation_y(30f64.to_radians());
    assert!(r.angle_between(expect) < 1e-7);
    // A 6-channel non-root joint: interleaved positions replace the offset per axis.
    let (t, r) = b.local_transform(2, Some(1));
    assert_eq!(t, DVec3::new(4.0, 5.0, 6.0));
    assert!(r.angle_between(DQuat::from_rotation_y(45f64.to_radians())) < 1e-7);
    // The rest pose uses the offsets.
    assert_eq!(b.local_transform(2, None).0, DVec3::new(2.0, -1.0, 0.0));
}

#[test]
fn accepts_crlf_tabs_spaces_scientific_and_glued_tokens() {
    let crlf = GOOD.replace('\n', "\r\n");
    let spaced = GOOD.replace('\t', "   ");
    let sci = GOOD.replace("1.5e0 2 3", "15E-1 2.0e+0 +3");
    let glued = GOOD
        .replace("Frames: 2", "Frames:2")
        .replace("Frame Time: 0.0333333", "Frame Time : 0.0333333")
        .replace("ROOT Hips\n{", "ROOT Hips {");
    let bom = format!("\u{feff}{GOOD}");
    let reference = Bvh::parse(GOOD).unwrap();
    for (what, text) in [
        ("crlf", crlf),
        ("spaces", spaced),
        ("sci", sci),
        ("glued", glued),
        ("bom", bom),
    ] {
        let b = Bvh::parse(&text).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(b.joints, reference.joints, "{what}");
        assert_eq!(b.values, reference.values, "{what}");
    }
    // Lower-case keywords and channel names, names with spaces and namespaces.
    let lower = GOOD
        .replace("HIERARCHY", "hierarchy")
        .replace("Zrotation", "ZROTATION")
        .replace("ROOT Hips", "ROOT mixamorig:Hips")
        .replace("JOINT Spine", "JOINT Upper Spine");
    let b = Bvh::parse(&lower).unwrap();
    assert_eq!(b.joints[0].name, "mixamorig:Hips");
    assert_eq!(b.joints[1].name, "Upper Spine");
}

#[test]
fn writer_round_trips() {
    let b = Bvh::parse(GOOD).unwrap();
    let text = b.to_bvh_string();
    let c = Bvh::parse(&text).unwrap();
    assert_eq!(c.joints, b.joints);
    assert_eq!(c.frame_count, b.frame_count);
    for (x, y) in c.values.iter().zip(&b.values) {
        assert!((x - y).abs() < 1e-6);
    }
    assert!((c.frame_time - b.frame_time).abs() < 1e-8);
}

/// Every file of the malformed corpus, with a fragment its error message must contain.
const CORPUS: &[(&str, &str)] = &[
    ("bad_channel.bvh", "unknown channel `Qrotation`"),
    ("bad_number.bvh", "expected a number, found `abc`"),
    ("channels_in_end_site.bvh", "CHANNELS outside a joint"),
    ("duplicate_channel.bvh", "Zrotation listed twice"),
    ("empty.bvh", "unexpected end of file: expected HIERARCHY"),
    ("fractional_frames.bvh", "invalid frame count: 2.5"),
    (
        "frames_too_few.bvh",
        "declares 3 frames x 9 channels = 27 values, but the MOTION block has 18",
    ),
    (
        "frames_too_many.bvh",
        "declares 1 frames x 9 channels = 9 values, but the MOTION block has 10 or more",
    ),
    (
        "huge_frame_count.bvh",
        "declared frame count is 99999999999999, more than the limit",
    ),
    (
        "huge_value_count.bvh",
        "value count (frames x channels) is 81000000, more than the limit",
    ),
    ("inf_offset.bvh", "non-finite number `inf`"),
    (
        "missing_brace.bvh",
        "line 3: expected `{` after the joint or End Site named on line 2",
    ),
    (
        "missing_frame_time.bvh",
        "expected `Frame Time:`, found `0`",
    ),
    ("misspelt_frames.bvh", "expected `Frames:`, found `Frame:`"),
    ("nan_value.bvh", "non-finite number `NaN`"),
    ("negative_frames.bvh", "invalid frame count: -4"),
    (
        "no_frames.bvh",
        "invalid frame count: 0 (the file has no motion)",
    ),
    (
        "no_hierarchy.bvh",
        "line 1: expected HIERARCHY, found `MOTION`",
    ),
    ("no_motion.bvh", "unexpected end of file: expected MOTION"),
    ("not_utf8.bvh", "not a text file"),
    (
        "partial_frame.bvh",
        "= 18 values, but the MOTION block has 13",
    ),
    ("short_offset.bvh", "expected a number, found `CHANNELS`"),
    (
        "too_many_channels.bvh",
        "channel count must be 0 to 6, found 7",
    ),
    ("two_roots.bvh", "more than one ROOT is not supported"),
    ("unclosed_hierarchy.bvh", "unexpected end of file"),
    (
        "unknown_keyword.bvh",
        "line 6: unexpected `BANANA` in the hierarchy",
    ),
    ("unnamed_joint.bvh", "JOINT has no name"),
    ("zero_frame_time.bvh", "invalid frame time: 0 s"),
];

#[test]
fn malformed_corpus_gives_clear_errors() {
    let mut files: Vec<String> = std::fs::read_dir(bad_dir())
        .expect("corpus folder")
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let listed: Vec<&str> = CORPUS.iter().map(|c| c.0).collect();
    assert_eq!(
        files, listed,
        "every corpus file needs an expected error here"
    );
    for (file, fragment) in CORPUS {
        let err = Bvh::from_file(bad_dir().join(file)).expect_err(file);
        let msg = err.to_string();
        assert!(
            msg.contains(fragment),
            "{file}: error `{msg}` lacks `{fragment}`"
        );
    }
}

#[test]
fn limits_stop_big_files_before_allocating() {
    let tight = BvhLimits {
        max_file_bytes: 100,
        ..BvhLimits::default()
    };
    assert!(matches!(
        Bvh::parse_bytes(GOOD.as_bytes(), &tight),
        Err(BvhError::TooLarge { .. })
    ));
    let joints = BvhLimits {
        max_joints: 2,
        ..BvhLimits::default()
    };
    assert!(matches!(
        Bvh::parse_with_limits(GOOD, &joints),
        Err(BvhError::TooLarge {
            what: "joint count",
            ..
        })
    ));
    // A header claiming millions of values with the data absent fails fast on the count.
    let huge = GOOD.replace("Frames: 2", "Frames: 500000");
    match Bvh::parse(&huge) {
        Err(BvhError::FrameCountMismatch {
            declared, found, ..
        }) => assert_eq!((declared, found), (500_000, 30)),
        other => panic!("expected a mismatch, got {other:?}"),
    }
    // Deep nesting is handled without recursion.
    let mut deep = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 0\n");
    for i in 0..3000 {
        deep.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n"));
    }
    deep.push_str(&"}\n".repeat(3001));
    deep.push_str("MOTION\nFrames: 1\nFrame Time: 1\n");
    let b = Bvh::parse(&deep).unwrap();
    assert_eq!(b.joints.len(), 3001);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, .. ProptestConfig::default() })]

    /// Random edits of a valid file never panic: they parse or give an error.
    #[test]
    fn mutated_files_never_panic(
        edits in proptest::collection::vec((0usize..2000, any::<u8>(), 0u8..3), 1..8),
        cut in 0usize..2000,
    ) {
        let mut bytes = GOOD.as_bytes().to_vec();
        for (pos, byte, kind) in edits {
            let p = pos % (bytes.len() + 1);
            match kind {
                0 if p < bytes.len() => bytes[p] = byte,
                1 => bytes.insert(p, byte),
                _ if p < bytes.len() => { bytes.remove(p); }
                _ => {}
            }
        }
        let _ = Bvh::parse_bytes(&bytes, &BvhLimits::default());
        let c = cut % (bytes.len() + 1);
        let _ = Bvh::parse_bytes(&bytes[..c], &BvhLimits::default());
    }
}
