//! Soft tissue: zero at rest, bounded on the fastest clips, heavier bodies jiggle more,
//! it decays once motion stops, and the springs lag the way inertia says.

use glam::{DQuat, DVec3};
use trj::motion::retarget::import_bvh_file;
use trj::motion::{ImportOptions, Motion, Skeleton};
use trj::synth::sequence::{SequenceIds, SequenceOptions};
use trj::synth::soft::{SoftParams, SoftTissue};
use trj::synth::{Beta, Body, BodyOptions, Sequence, Variant};

fn body(weight: f64, belly: f64) -> Body {
    Body::generate(&BodyOptions {
        beta: Beta {
            weight,
            belly,
            ..Beta::default()
        },
        variant: Variant::Human,
        faces: 900,
    })
    .unwrap()
}

fn simulate(body: &Body, motion: &Motion, soft_tissue: bool) -> Sequence {
    Sequence::simulate(
        body,
        motion,
        SequenceIds::default(),
        &SequenceOptions {
            soft_tissue,
            ..SequenceOptions::default()
        },
    )
    .unwrap()
}

/// Per frame, the largest distance between the soft and the plain skinned positions.
fn offsets(a: &Sequence, b: &Sequence) -> Vec<f64> {
    (0..a.frames())
        .map(|t| {
            a.frame_positions(t)
                .iter()
                .zip(b.frame_positions(t))
                .map(|(p, q)| {
                    let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                    ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt()
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

fn clip(relative: &str) -> Option<Motion> {
    let path = trj::learn::data::shared_file(relative)?;
    Some(
        import_bvh_file(&path, &ImportOptions::default())
            .unwrap()
            .motion,
    )
}

#[test]
fn zero_at_rest() {
    let b = body(1.0, 1.0);
    let rest = Motion::rest(Skeleton::canonical(), 30.0, 90).unwrap();
    let seq = simulate(&b, &rest, true);
    assert_eq!(seq.max_soft_offset, 0.0);
    for t in 0..seq.frames() {
        for (p, q) in seq.frame_positions(t).iter().zip(&b.mesh.positions) {
            assert_eq!(*p, [q.x as f32, q.y as f32, q.z as f32], "frame {t}");
        }
    }
}

#[test]
fn bounded_on_the_fastest_clips_and_heavier_bodies_jiggle_more() {
    let clips: Vec<Motion> = [
        "mocap/run/cmu_09_01_run_mb.bvh",
        "mocap/jumping_jacks/cmu_jumping_jacks_max30.bvh",
        "mocap/jump/cmu_02_04_jump_balance_mb.bvh",
    ]
    .iter()
    .filter_map(|c| clip(c))
    .collect();
    if clips.is_empty() {
        return;
    }
    let heavy = body(1.0, 1.0);
    let slim = body(0.0, 0.0);
    let params = SoftParams::default();
    for motion in &clips {
        let mut peak = [0.0f64; 2];
        for (k, b) in [&heavy, &slim].into_iter().enumerate() {
            let soft = simulate(b, motion, true);
            let plain = simulate(b, motion, false);
            let d = offsets(&soft, &plain);
            peak[k] = d.iter().copied().fold(0.0, f64::max);
            let bound = SoftTissue::new(&b.softness, b.softness_scale(), params).max_offset();
            assert!(bound <= 0.05, "documented bound {bound}");
            // f32 storage adds a few micrometres.
            assert!(
                peak[k] <= bound + 1e-5,
                "offset {} above bound {bound}",
                peak[k]
            );
            assert!(soft.max_soft_offset <= bound + 1e-12);
            assert!(soft.positions.iter().flatten().all(|x| x.is_finite()));
        }
        assert!(peak[0] > 0.004, "heavy body barely moves: {}", peak[0]);
        assert!(
            peak[0] > 1.5 * peak[1],
            "heavy {} vs slim {}",
            peak[0],
            peak[1]
        );
    }
}

#[test]
fn decays_after_motion_stops() {
    let Some(run) = clip("mocap/run/cmu_09_01_run_mb.bvh") else {
        return;
    };
    // The run, then its last frame held for three seconds.
    let mut frames = run.frames().to_vec();
    let last = *frames.last().unwrap();
    frames.extend(std::iter::repeat_n(last, 90));
    let motion = Motion::new(run.fps(), *run.skeleton(), frames).unwrap();
    let b = body(1.0, 1.0);
    let d = offsets(&simulate(&b, &motion, true), &simulate(&b, &motion, false));
    let peak = d[..run.len()].iter().copied().fold(0.0, f64::max);
    let tail = d[d.len() - 10..].iter().copied().fold(0.0, f64::max);
    assert!(peak > 0.003);
    assert!(tail < 0.01 * peak, "after 3 s still {tail} of peak {peak}");
}

#[test]
fn springs_lag_behind_acceleration() {
    // One fully soft vertex in a frame turned 90 degrees about y; the body accelerates
    // along world +x at 3 m/s^2 for long enough to settle: the tissue sags to -a / w^2.
    let params = SoftParams::default();
    let mut soft = SoftTissue::new(&[1.0], 1.0, params);
    let frame = DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2);
    let a = DVec3::new(3.0, 0.0, 0.0);
    let mut out = Vec::new();
    for _ in 0..600 {
        soft.step(&[a], &[frame], 1.0 / 30.0, &mut out);
    }
    let saturated = settled(&params, a);
    assert!(
        out[0].distance(saturated) < 1e-6,
        "{} vs {}",
        out[0],
        saturated
    );
    // A rigid vertex never moves.
    let mut rigid = SoftTissue::new(&[0.0], 1.0, params);
    rigid.step(&[a * 100.0], &[frame], 1.0 / 30.0, &mut out);
    assert_eq!(out[0], DVec3::ZERO);
}

/// Where a fully soft spring settles under a constant acceleration `a`: `-a / w^2`,
/// smoothly saturated.
fn settled(params: &SoftParams, a: DVec3) -> DVec3 {
    let w = 2.0 * std::f64::consts::PI * params.soft_hz;
    let expected = -a / (w * w);
    let limit = params.max_offset;
    expected.normalize() * limit * (expected.length() / limit).tanh()
}

#[test]
fn the_check_refuses_springs_that_would_ring_up() {
    assert!(SoftParams::default().check(30.0).is_ok());
    for (params, field) in [
        (
            SoftParams {
                soft_hz: 0.0,
                ..SoftParams::default()
            },
            "soft_hz",
        ),
        (
            SoftParams {
                firm_hz: f64::NAN,
                ..SoftParams::default()
            },
            "firm_hz",
        ),
        (
            SoftParams {
                damping: -0.1,
                ..SoftParams::default()
            },
            "damping",
        ),
        (
            SoftParams {
                max_offset: -1.0,
                ..SoftParams::default()
            },
            "max_offset",
        ),
        (
            SoftParams {
                substeps: 0,
                ..SoftParams::default()
            },
            "substeps",
        ),
    ] {
        let err = params.check(30.0).unwrap_err().to_string();
        assert!(err.contains(field), "{err}");
    }
    // Find the stiffest soft spring the check accepts at 30 fps, then step one fully soft
    // vertex just below and just above it: below, it settles where statics says; above,
    // it never does.
    let accepted = |hz: f64| {
        SoftParams {
            soft_hz: hz,
            ..SoftParams::default()
        }
        .check(30.0)
        .is_ok()
    };
    let (mut lo, mut hi) = (1.0, 1000.0);
    assert!(accepted(lo) && !accepted(hi));
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if accepted(mid) { lo = mid } else { hi = mid }
    }
    let a = DVec3::new(3.0, 0.0, 0.0);
    let run = |hz: f64| {
        let params = SoftParams {
            soft_hz: hz,
            ..SoftParams::default()
        };
        let mut soft = SoftTissue::new(&[1.0], 1.0, params);
        let mut out = Vec::new();
        for _ in 0..3000 {
            soft.step(&[a], &[DQuat::IDENTITY], 1.0 / 30.0, &mut out);
        }
        (out[0], settled(&params, a))
    };
    let (below, expected) = run(lo * 0.97);
    assert!(below.distance(expected) < 1e-6, "{below} vs {expected}");
    let (above, expected) = run(lo * 1.03);
    assert!(
        !(above.distance(expected) < 1e-3),
        "{above} settled although the check refuses {} Hz",
        lo * 1.03
    );
    let err = SoftParams {
        soft_hz: lo * 1.03,
        ..SoftParams::default()
    }
    .check(30.0)
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("soft_hz") && err.contains("sub-steps"),
        "{err}"
    );
    // More sub-steps make the same spring stable.
    let finer = SoftParams {
        soft_hz: lo * 1.03,
        substeps: 8,
        ..SoftParams::default()
    };
    assert!(finer.check(30.0).is_ok());
    // A sequence refuses springs the check refuses, with an error, not a panic.
    let b = body(1.0, 1.0);
    let rest = Motion::rest(Skeleton::canonical(), 30.0, 4).unwrap();
    let refused = Sequence::simulate(
        &b,
        &rest,
        SequenceIds::default(),
        &SequenceOptions {
            soft: SoftParams {
                soft_hz: 1000.0,
                ..SoftParams::default()
            },
            soft_tissue: true,
            dangle: None,
        },
    );
    assert!(refused.is_err());
}
