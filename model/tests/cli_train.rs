//! `trj synth` and `trj train` end to end on a tiny dataset: a resumed training carries the
//! earlier run's record on (history, time, the earlier command) and changes the weights.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use trj::model::TrjModel;

fn trj(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_trj"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "trj {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trj_cli_train_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The weights' tensors (by name, as bytes) and their training record.
fn weights(path: &Path) -> (Vec<(String, Vec<u8>)>, serde_json::Value) {
    let (_, meta) = TrjModel::load(path, &candle_core::Device::Cpu).unwrap();
    let bytes = std::fs::read(path).unwrap();
    let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<_> = file
        .tensors()
        .into_iter()
        .map(|(name, view)| (name, view.data().to_vec()))
        .collect();
    tensors.sort();
    (tensors, meta.training)
}

#[test]
fn a_resumed_training_keeps_the_record_and_goes_on() {
    let dir = temp_dir("resume");
    let clips = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/motions");
    let data = dir.join("data");
    let (first, second) = (
        dir.join("first.safetensors"),
        dir.join("second.safetensors"),
    );
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    trj(&[
        "synth",
        "--clips",
        &s(&clips),
        "--bodies",
        "2",
        "--variants",
        "0",
        "--faces",
        "500",
        "--max-seconds",
        "1",
        "--seed",
        "3",
        "--out",
        &s(&data),
    ]);
    let data = s(&data);
    let train = |out: &Path, extra: &[&str]| {
        let out = s(out);
        let mut args = vec![
            "train",
            "--njf",
            "--data",
            &data,
            "--max-sequences",
            "2",
            "--epochs",
            "1",
            "--out",
            &out,
        ];
        args.extend_from_slice(extra);
        trj(&args)
    };
    train(&first, &[]);
    let out = train(
        &second,
        &["--resume", &s(&first), "--seed", "2", "--lr", "1e-4"],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("epoch   2:"), "epochs count on:\n{text}");

    let (before, a) = weights(&first);
    let (after, b) = weights(&second);
    assert_eq!(a["epochs_done"], 1);
    assert_eq!(b["epochs_done"], 2);
    let history = |t: &serde_json::Value| t["loss_history"].as_array().unwrap().clone();
    assert_eq!(history(&b).len(), 2);
    assert_eq!(history(&b)[0], history(&a)[0], "the earlier epoch is kept");
    assert_eq!(b["resumed_from"], a, "the earlier record is kept whole");
    assert!(b["seconds"].as_f64().unwrap() > a["seconds"].as_f64().unwrap());
    let names = |w: &[(String, Vec<u8>)]| w.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&before), names(&after));
    assert!(before != after, "the resumed run trained");
    assert!(second.with_extension("loss.png").is_file());
    let _ = std::fs::remove_dir_all(dir);
}
