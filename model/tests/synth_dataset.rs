//! The clip split on the real mocap library: every category trains and tests, and no
//! held-out clip is another conversion of a training capture.

use trj::motion::Library;
use trj::synth::dataset::{self, Split, trial_key};

#[test]
fn trial_keys_group_conversions_of_one_capture() {
    assert_eq!(trial_key("cmu_02_01_walk_mb"), "cmu_02_01");
    assert_eq!(trial_key("cmu_02_01_walk_daz"), "cmu_02_01");
    assert_eq!(trial_key("cmu_131_03_start_hop_stop_max"), "cmu_131_03");
    assert_eq!(
        trial_key("cmu_salsa_aclstm10_daz"),
        "cmu_salsa_aclstm10_daz"
    );
    assert_eq!(trial_key("meta_fair1_jumping"), "meta_fair1_jumping");
}

#[test]
fn held_out_clips_are_unseen_captures_in_every_category() {
    let Some(dir) = trj::learn::data::shared_file("mocap") else {
        return;
    };
    let library = Library::load(&dir, &dataset::library_options()).unwrap();
    assert!(library.failures.is_empty(), "{:?}", library.failures);
    for seed in [0, 1] {
        let clips = dataset::plan_clips(&library, seed, 20.0).unwrap();
        for category in library.categories() {
            let of = |split: Split| -> Vec<_> {
                clips
                    .iter()
                    .filter(|(c, _)| c.category == category && c.split == split)
                    .map(|(c, _)| c)
                    .collect()
            };
            let (train, test) = (of(Split::Train), of(Split::Test));
            assert!(!train.is_empty() && !test.is_empty(), "{category}");
            for t in &test {
                for r in &train {
                    let same_capture = trial_key(&t.id) == trial_key(&r.id);
                    // A capture may be shared only when it is cut in time (disjoint frames).
                    let disjoint = t.source == r.source
                        && (t.start_frame >= r.start_frame + r.frames
                            || r.start_frame >= t.start_frame + t.frames);
                    assert!(
                        !same_capture || disjoint,
                        "seed {seed}: held-out {} overlaps training {}",
                        t.id,
                        r.id
                    );
                }
            }
        }
        for (c, motion) in &clips {
            assert_eq!(motion.len(), c.frames);
            assert!(c.frames <= 600, "cut to 20 s");
            assert_eq!(motion.fps(), 30.0);
        }
    }
}

#[test]
fn a_shape_that_cannot_be_meshed_is_redrawn_from_its_own_stream() {
    // Seed 7's body_006 fuses into a handle (genus 1) at 1,500 faces on every grid tried.
    let plans = dataset::plan_bodies(7, 12, 2).unwrap();
    let planned = plans[6].clone();
    let mut one = vec![planned.clone()];
    let (bodies, notes) = dataset::generate_bodies(7, &mut one, 1500).unwrap();
    assert_eq!(bodies.len(), 1);
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(notes[0].starts_with("body_006: shape redrawn") && notes[0].contains("genus 1"));
    // The plan now records the shape that was meshed, drawn from the body's own stream.
    assert_ne!(one[0].beta, planned.beta);
    assert_eq!(one[0].beta, bodies[0].beta);
    assert_eq!(
        one[0].beta,
        trj::synth::body::redraw_beta(7, 6, 1),
        "the first redraw of body 6"
    );
    trj::synth::check::validate_closed_surface(&bodies[0].mesh).unwrap();
}
