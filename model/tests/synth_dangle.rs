//! Swinging parts (a tail on damped springs): the rest shape is kept when still, the swing
//! lags the pelvis' acceleration and rings on for the spring's decay time once the body
//! stops, it is stable at the stiffest springs the check accepts, deterministic, and a
//! body without dangling bones is left exactly as it was.

use glam::DVec3;
use trj::motion::{Frame, Motion, Skeleton};
use trj::synth::dangle::DangleParams;
use trj::synth::sequence::{SequenceIds, SequenceOptions};
use trj::synth::{Beta, Body, BodyOptions, Sequence, Variant};

fn body(variant: Variant) -> Body {
    Body::generate(&BodyOptions {
        beta: Beta::default(),
        variant,
        faces: 900,
    })
    .unwrap()
}

fn simulate(body: &Body, motion: &Motion, dangle: Option<DangleParams>) -> Sequence {
    Sequence::simulate(
        body,
        motion,
        SequenceIds::default(),
        &SequenceOptions {
            soft_tissue: false,
            dangle,
            ..SequenceOptions::default()
        },
    )
    .unwrap()
}

const ACCEL: f64 = 2.0;
const STILL: usize = 20;
const PUSH: usize = 15;
const CRUISE: usize = 10;
const HOLD: usize = 150;

/// Standing still, then the pelvis accelerating along world +x at `ACCEL` for half a
/// second (to a walking 1 m/s), gliding on for a third of one, braking as hard to a stop,
/// and standing still for five seconds.
fn push_and_stop() -> Motion {
    let skeleton = Skeleton::canonical();
    let rest = Frame::rest(&skeleton);
    let dt = 1.0 / 30.0;
    let mut velocity = vec![0.0; STILL];
    velocity.extend((1..=PUSH).map(|k| ACCEL * k as f64 * dt));
    velocity.extend(std::iter::repeat_n(ACCEL * PUSH as f64 * dt, CRUISE));
    velocity.extend((1..=PUSH).rev().map(|k| ACCEL * (k - 1) as f64 * dt));
    velocity.extend(std::iter::repeat_n(0.0, HOLD));
    let mut x = 0.0;
    let frames = velocity
        .into_iter()
        .map(|v| {
            x += v * dt;
            Frame {
                root: rest.root + DVec3::X * x,
                rotations: rest.rotations,
            }
        })
        .collect();
    Motion::new(30.0, skeleton, frames).unwrap()
}

/// Per frame, the mean of the tail's vertices (dynamic weight over 0.9 in `marked`), in
/// place.
fn tail_centre(seq: &Sequence, marked: &Sequence) -> Vec<DVec3> {
    let tail: Vec<usize> = (0..seq.vertex_count())
        .filter(|&i| marked.dynamic[i] > 0.9)
        .collect();
    assert!(tail.len() > 10, "only {} tail vertices", tail.len());
    (0..seq.frames())
        .map(|t| {
            let p = seq.frame_positions_f64(t);
            tail.iter().map(|&i| p[i]).sum::<DVec3>() / tail.len() as f64
        })
        .collect()
}

#[test]
fn a_still_body_keeps_its_rest_shape_and_the_tail_is_marked() {
    let b = body(Variant::Tail);
    let rest = Motion::rest(Skeleton::canonical(), 30.0, 60).unwrap();
    let swung = simulate(&b, &rest, Some(DangleParams::default()));
    let rigid = simulate(&b, &rest, None);
    assert_eq!(swung.positions, rigid.positions);
    assert_eq!(swung.max_swing, 0.0);
    assert!(rigid.dynamic.is_empty());
    assert_eq!(swung.dynamic.len(), swung.vertex_count());
    // The tail hangs behind the pelvis: its vertices lie behind the body's back.
    let behind = (0..swung.vertex_count())
        .filter(|&i| swung.dynamic[i] > 0.9)
        .all(|i| swung.rest_positions[i][2] < -0.05);
    assert!(
        behind,
        "a vertex weighted on the tail is not behind the pelvis"
    );
}

#[test]
fn a_body_without_dangling_bones_is_left_as_it_was() {
    let b = body(Variant::Human);
    let motion = push_and_stop();
    let swung = simulate(&b, &motion, Some(DangleParams::default()));
    let plain = simulate(&b, &motion, None);
    assert_eq!(swung, plain);
    assert!(swung.dynamic.is_empty());
}

#[test]
fn the_tail_lags_the_push_and_rings_on_after_the_stop() {
    let b = body(Variant::Tail);
    let motion = push_and_stop();
    let params = DangleParams::default();
    let swung_seq = simulate(&b, &motion, Some(params));
    let swung = tail_centre(&swung_seq, &swung_seq);
    let rigid = tail_centre(&simulate(&b, &motion, None), &swung_seq);
    let lag: Vec<DVec3> = swung.iter().zip(&rigid).map(|(s, r)| *s - *r).collect();
    // Still: no swing at all.
    assert!(lag[..STILL].iter().all(|d| d.length() == 0.0));
    // Pushed along +x (the body faces +z, so +x is sideways), the tail is left behind
    // along -x: its far end by up to 2 a / w^2 = 2.5 cm at a = 2 m/s^2 and 2 Hz, its
    // vertices on average by less.
    let pushed = lag[STILL + PUSH / 2..STILL + PUSH]
        .iter()
        .map(|d| d.x)
        .fold(f64::INFINITY, f64::min);
    assert!(pushed < -0.005, "the tail does not lag the push: {pushed}");
    assert!(
        pushed > -0.025,
        "the tail lags more than the spring allows: {pushed}"
    );
    // After the stop the body is still, yet the tail keeps moving for about the decay
    // time 1 / (zeta w) = 0.53 s, and has died down after a few of them.
    let stop = STILL + 2 * PUSH + CRUISE;
    let moving = |k: usize| (swung[k] - swung[k - 1]).length();
    let decay = 1.0 / (params.damping * params.omega());
    let ringing = stop + (decay * 30.0) as usize;
    let peak = (stop..stop + 30).map(moving).fold(0.0, f64::max);
    assert!(
        peak > 0.0005,
        "the tail stops with the body: {peak} m/frame"
    );
    let late = (ringing..ringing + 10).map(moving).fold(0.0, f64::max);
    assert!(
        late > 0.05 * peak,
        "after one decay time the tail is still: {late} against {peak}"
    );
    let end = lag[lag.len() - 10..]
        .iter()
        .map(|d| d.length())
        .fold(0.0, f64::max);
    let most = lag.iter().map(|d| d.length()).fold(0.0, f64::max);
    assert!(
        end < 0.02 * most,
        "still swinging after 5 s: {end} of {most}"
    );
}

#[test]
fn stable_at_the_stiffest_springs_the_check_accepts() {
    // At 30 fps and one sub-step, undamped: w h < 2 is the bound, w < 60 rad/s, 9.55 Hz.
    let edge = DangleParams {
        hz: 9.4,
        damping: 0.0,
        substeps: 1,
        ..DangleParams::default()
    };
    assert!(edge.check(30.0).is_ok());
    let over = DangleParams { hz: 9.7, ..edge };
    let refused = over.check(30.0).unwrap_err().to_string();
    assert!(refused.contains("too stiff"), "{refused}");
    let b = body(Variant::Tail);
    let motion = push_and_stop();
    let rigid = simulate(&b, &motion, None);
    for params in [edge, DangleParams::default()] {
        let seq = simulate(&b, &motion, Some(params));
        assert!(seq.positions.iter().flatten().all(|x| x.is_finite()));
        // Each of the four steps of the acceleration (push on and off, brake on and off)
        // adds about 2 a / w^2 at most; twice that allows for the sub-step's own
        // frequency near the stability bound, where a swing that rang up would not stay.
        let bound = 16.0 * ACCEL / (params.omega() * params.omega());
        assert!(
            seq.max_swing < bound,
            "{params:?}: swing {} over {bound}",
            seq.max_swing
        );
        // Still after the stop, undamped: the swing's envelope does not grow.
        let swung = tail_centre(&seq, &seq);
        let fixed = tail_centre(&rigid, &seq);
        let lag: Vec<f64> = swung
            .iter()
            .zip(&fixed)
            .map(|(s, r)| s.distance(*r))
            .collect();
        let stop = STILL + 2 * PUSH + CRUISE;
        let envelope = |r: std::ops::Range<usize>| lag[r].iter().copied().fold(0.0, f64::max);
        let (first, last) = (
            envelope(stop..stop + 30),
            envelope(lag.len() - 30..lag.len()),
        );
        assert!(first > 0.0);
        assert!(
            last <= 1.05 * first,
            "{params:?}: the swing grows from {first} to {last}"
        );
    }
    // A sequence refuses springs the check refuses, with an error, not a panic.
    let refused = Sequence::simulate(
        &b,
        &motion,
        SequenceIds::default(),
        &SequenceOptions {
            dangle: Some(over),
            ..SequenceOptions::default()
        },
    );
    assert!(refused.is_err());
}

#[test]
fn deterministic_and_kept_by_the_file() {
    let b = body(Variant::Tail);
    let motion = push_and_stop();
    let a = simulate(&b, &motion, Some(DangleParams::default()));
    let again = simulate(&b, &motion, Some(DangleParams::default()));
    assert_eq!(a, again);
    let dir = std::env::temp_dir().join(format!("trj_dangle_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tail.safetensors");
    a.save(&path).unwrap();
    let back = Sequence::load(&path).unwrap();
    assert_eq!(back.dynamic, a.dynamic);
    assert_eq!(back.positions, a.positions);
    // Without swinging parts the file has no `dynamic` tensor and reads back empty.
    let plain = simulate(&b, &motion, None);
    plain.save(&path).unwrap();
    assert!(Sequence::load(&path).unwrap().dynamic.is_empty());
    std::fs::remove_dir_all(&dir).ok();
}
