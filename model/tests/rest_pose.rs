//! The rest pose measured from a mesh alone ([`RestPose::estimate`]) on characters whose
//! proportions are not a person's: big heads, short bodies, arms hanging down. Against
//! the stick figure, their arms lie within the head's width, where the first measure finds
//! nothing and, before, the estimate took that for the T-pose (issue #31).

use glam::DVec3;
use trj::mesh::{ImportedSkin, PrepareOptions, Surface};
use trj::motion::JointMap;
use trj::motion::rest_pose::MIN_ARM_DEGREES;
use trj::motion::skeleton::Joint;
use trj::motion::{RestEstimate, RestPose, Skeleton};
use trj::synth::body::sample_beta;
use trj::synth::{Body, BodyOptions, Variant};

/// Degrees below the horizontal of a direction.
fn down(d: DVec3) -> f64 {
    (-d.y).atan2(d.x.hypot(d.z)).to_degrees()
}

/// A rigged character from the shared data, prepared as the engine prepares it, with its
/// rig's upper arms (shoulder joint to elbow joint) in degrees down, `[+X arm, -X arm]`.
/// `None`, with a printed reason, when the data is absent.
fn character(relative: &str) -> Option<(Surface, [f64; 2])> {
    let path = trj::learn::data::shared_file(relative)?;
    let imported = trj::mesh::load(&path).unwrap();
    let options = PrepareOptions {
        convention: imported.convention,
        ..PrepareOptions::default()
    };
    let surface = Surface::prepare(&imported.mesh, &options).unwrap();
    let skin = imported.skin.as_ref().expect("a rigged character");
    let arms = upper_arms(skin).unwrap_or_else(|| panic!("{relative}: no upper-arm joints"));
    let at = |k: usize| surface.normalization.apply_point(skin.joints[k].position);
    let mut truth = arms.map(|(s, e)| (down(at(e) - at(s)), at(s).x));
    if truth[0].1 < truth[1].1 {
        truth.swap(0, 1);
    }
    Some((surface, truth.map(|(d, _)| d)))
}

/// The shoulder and elbow joints of the rigs in the shared data, through the joint map
/// their names fit (`JointMap::detect`: Quaternius', CesiumMan's).
fn upper_arms(skin: &ImportedSkin) -> Option<[(usize, usize); 2]> {
    let of = JointMap::detect(skin)?.resolve(skin).ok()?;
    let arm = |s: Joint, e: Joint| Some((of[s.index()]?, of[e.index()]?));
    Some([
        arm(Joint::LeftShoulder, Joint::LeftElbow)?,
        arm(Joint::RightShoulder, Joint::RightElbow)?,
    ])
}

/// The estimate's largest error against `truth` on either arm, `None` when unknown.
fn error(estimate: RestEstimate, truth: [f64; 2]) -> Option<f64> {
    let measured = estimate.measured()?.arm_degrees();
    Some(
        (measured[0] - truth[0])
            .abs()
            .max((measured[1] - truth[1]).abs()),
    )
}

#[test]
fn arms_hanging_down_on_a_stylised_character_are_not_the_t_pose() {
    // A low-poly robot (arms hanging 57 and 51 degrees down, a sword in one hand) and a
    // big-headed platformer character (47 degrees, arms against its body): the estimate
    // measures them within 5 degrees or says it cannot tell, never the T-pose.
    for file in [
        "characters/quaternius/animated/CyberpunkCharacter.glb",
        "characters/quaternius/animated/PlatformerCharacter.glb",
    ] {
        let Some((surface, truth)) = character(file) else {
            continue;
        };
        assert!(
            truth.iter().all(|&d| d > 40.0),
            "{file}: the rig's arms {truth:?}"
        );
        let estimate = RestPose::estimate(&surface.positions, &surface.faces);
        eprintln!("{file}: arms {truth:.1?} degrees down, estimate {estimate}");
        assert_ne!(estimate, RestEstimate::Measured(RestPose::T_POSE), "{file}");
        if let Some(e) = error(estimate, truth) {
            assert!(e <= 5.0, "{file}: {estimate} against {truth:?}");
        }
    }
}

#[test]
fn every_rigged_humanoid_is_measured_within_5_degrees_or_unknown() {
    let Some(data) = trj::learn::data::shared_data_dir() else {
        eprintln!("SKIPPED: no shared data folder (set TRJ_SHARED_DATA)");
        return;
    };
    let mut files = vec!["characters/CesiumMan.glb".to_string()];
    for group in ["modular_men", "modular_women", "animated"] {
        let folder = format!("characters/quaternius/{group}");
        let Ok(entries) = std::fs::read_dir(data.join(&folder)) else {
            eprintln!("SKIPPED: {folder} not found");
            continue;
        };
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.ends_with(".glb"))
            .collect();
        names.sort();
        files.extend(names.into_iter().map(|n| format!("{folder}/{n}")));
    }
    let (mut level, mut unknown) = (0, 0);
    for file in &files {
        let Some((surface, truth)) = character(file) else {
            continue;
        };
        let estimate = RestPose::estimate(&surface.positions, &surface.faces);
        eprintln!("{file}: arms {truth:.1?} degrees down, estimate {estimate}");
        match error(estimate, truth) {
            Some(e) => assert!(e <= 5.0, "{file}: {estimate} against {truth:?}"),
            None => unknown += 1,
        }
        // Arms out level are found, not merely not found otherwise.
        if truth.iter().all(|d| d.abs() < MIN_ARM_DEGREES) {
            level += 1;
            assert_eq!(
                estimate,
                RestEstimate::Measured(RestPose::T_POSE),
                "{file}: its arms are out level"
            );
        }
    }
    eprintln!(
        "{} characters: {level} T-posed, {unknown} unknown",
        files.len()
    );
}

#[test]
fn a_big_headed_body_with_its_arms_hanging_is_measured() {
    // Generated bodies with a head 1.6 times a person's, skinned by their own rigs with
    // the arms well down: the stick figure's shoulder falls inside the head's width, and
    // the first measure finds no arms (it read these as the T-pose). In the T-pose they
    // are found level.
    let options = PrepareOptions::default();
    for seed in [3, 8, 21] {
        let body = Body::generate(&BodyOptions {
            beta: sample_beta(seed, 0),
            variant: Variant::BigHead,
            faces: 1500,
        })
        .unwrap();
        for degrees in [0.0, 60.0, 70.0, 80.0] {
            let pose = RestPose::arms_down(degrees).unwrap();
            let mesh = body.posed(&pose.to_frame(&Skeleton::canonical()));
            let surface = Surface::prepare(&mesh, &options).unwrap();
            let estimate = RestPose::estimate(&surface.positions, &surface.faces);
            let measured = estimate
                .measured()
                .unwrap_or_else(|| panic!("seed {seed}, {degrees} degrees: unknown"));
            assert_eq!(
                measured.is_t_pose(),
                degrees == 0.0,
                "seed {seed}: {estimate}"
            );
            for d in measured.arm_degrees() {
                assert!((d - degrees).abs() < 5.0, "seed {seed}, {degrees}: {d}");
            }
        }
    }
    // People too, with their arms hanging further down than the first measure reaches.
    let body = Body::generate(&BodyOptions {
        beta: sample_beta(8, 0),
        variant: Variant::Human,
        faces: 1500,
    })
    .unwrap();
    for degrees in [75.0, 85.0] {
        let pose = RestPose::arms_down(degrees).unwrap();
        let mesh = body.posed(&pose.to_frame(&Skeleton::canonical()));
        let surface = Surface::prepare(&mesh, &options).unwrap();
        let estimate = RestPose::estimate(&surface.positions, &surface.faces);
        let measured = estimate.measured().expect("measured");
        for d in measured.arm_degrees() {
            assert!((d - degrees).abs() < 5.0, "{degrees}: {d}");
        }
    }
}

#[test]
fn a_mesh_with_no_arms_to_find_is_unknown_not_the_t_pose() {
    // A person-sized column: no armpit to part arms at, nothing held out. Bad input (faces
    // naming vertices that are not there, no height, not finite) is unknown, not a panic.
    let column = trj::mesh::shapes::icosphere(3, 0.5);
    let tall: Vec<DVec3> = column
        .positions
        .iter()
        .map(|p| DVec3::new(p.x * 0.4, (p.y + 0.5) * 1.7, p.z * 0.3))
        .collect();
    let estimate = RestPose::estimate(&tall, &column.triangles);
    assert_eq!(estimate, RestEstimate::Unknown);
    assert!(estimate.pose().is_t_pose());
    assert_eq!(estimate.to_string(), "unknown");
    let dangling = [[0, 1, u32::MAX], [2, 3, 4]];
    assert_eq!(RestPose::estimate(&tall, &dangling), RestEstimate::Unknown);
    let flat = vec![DVec3::new(0.0, 1.0, 0.0); 10];
    assert_eq!(
        RestPose::estimate(&flat, &[[0, 1, 2]]),
        RestEstimate::Unknown
    );
    let nan = vec![DVec3::splat(f64::NAN); 3];
    assert_eq!(
        RestPose::estimate(&nan, &[[0, 1, 2]]),
        RestEstimate::Unknown
    );
}
