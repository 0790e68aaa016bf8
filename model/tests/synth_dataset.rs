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
    let Some(dir) = trj::data::shared_file("mocap") else {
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
