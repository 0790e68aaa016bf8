//! `trj synth` and `trj train` end to end on a tiny dataset: a resumed training carries the
//! earlier run's record on (history, time, the earlier command) and changes the weights, and
//! a TRJ training warm-started from NJF weights starts from their primary network.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use trj::nn::model::TrjModel;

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

/// A tiny dataset of two bodies and one-second clips under `dir`.
fn tiny_dataset(dir: &Path) -> String {
    let data = dir.join("data");
    let out = synth(&data, &[]);
    assert!(
        out.status.success(),
        "trj synth failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    s(&data)
}

/// `trj synth` of two bodies and one-second clips into `data`, plus `extra` arguments.
fn synth(data: &Path, extra: &[&str]) -> Output {
    let clips = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/motions");
    let (clips, data) = (s(&clips), s(data));
    let mut args = vec![
        "synth",
        "--clips",
        &clips,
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
        &data,
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_trj"))
        .args(&args)
        .output()
        .unwrap()
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_owned()
}

/// `trj train` for one epoch on two sequences of `data`, plus `extra` arguments.
fn train(data: &str, out: &Path, extra: &[&str]) -> Output {
    let out = s(out);
    let mut args = vec![
        "train",
        "--data",
        data,
        "--max-sequences",
        "2",
        "--epochs",
        "1",
        "--out",
        &out,
    ];
    args.extend_from_slice(extra);
    trj(&args)
}

#[test]
fn a_resumed_training_keeps_the_record_and_goes_on() {
    let dir = temp_dir("resume");
    let data = tiny_dataset(&dir);
    let (first, second) = (
        dir.join("first.safetensors"),
        dir.join("second.safetensors"),
    );
    train(&data, &first, &["--njf"]);
    let out = train(
        &data,
        &second,
        &[
            "--njf",
            "--resume",
            &s(&first),
            "--seed",
            "2",
            "--lr",
            "1e-4",
        ],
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

#[test]
fn a_trj_training_starts_its_primary_network_from_njf_weights() {
    let dir = temp_dir("primary_from");
    let data = tiny_dataset(&dir);
    let (njf, trj_out) = (dir.join("njf.safetensors"), dir.join("trj.safetensors"));
    train(&data, &njf, &["--njf"]);
    // A zero learning rate keeps the variables where the warm start put them.
    let out = train(
        &data,
        &trj_out,
        &["--primary-from", &s(&njf), "--seed", "2", "--lr", "0"],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("variables of the primary network from"),
        "{text}"
    );
    assert!(text.contains("epoch   2:"), "epochs count on:\n{text}");

    let (a_tensors, a) = weights(&njf);
    let (b_tensors, b) = weights(&trj_out);
    let (_, meta) = TrjModel::load(&trj_out, &candle_core::Device::Cpu).unwrap();
    assert_eq!(meta.config.kind, trj::nn::model::ModelKind::Trj);
    assert_eq!(b["epochs_done"], 2);
    assert_eq!(b["primary_from"], a, "the NJF run's record is kept whole");
    assert!(b["resumed_from"].is_null());
    for (name, value) in &a_tensors {
        let copied = b_tensors.iter().find(|(n, _)| n == name);
        assert_eq!(copied.map(|(_, v)| v), Some(value), "{name} comes from NJF");
    }
    assert!(b_tensors.iter().any(|(n, _)| n.starts_with("residual.")));

    // A VertexODE model has no primary network to start from.
    train(&data, &dir.join("vode.safetensors"), &["--vertex-ode"]);
    let refused = Command::new(env!("CARGO_BIN_EXE_trj"))
        .args(["train", "--data", &data, "--epochs", "1", "--out"])
        .arg(dir.join("x.safetensors"))
        .arg("--primary-from")
        .arg(dir.join("vode.safetensors"))
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("no primary network"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn synth_records_its_springs_and_mirrors_and_train_its_crop() {
    let dir = temp_dir("springs");
    let data = dir.join("data");
    let refused = synth(&data, &["--soft-hz", "0"]);
    assert!(!refused.status.success());
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(message.contains("--soft-hz"), "{message}");
    assert!(!message.contains("panicked"), "{message}");

    let made = synth(
        &data,
        &[
            "--soft-hz",
            "1.5",
            "--soft-damping",
            "0.1",
            "--soft-max-offset",
            "0.01",
            "--mirror",
        ],
    );
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("manifest.json")).unwrap()).unwrap();
    let soft = &manifest["soft"];
    assert_eq!(soft["soft_hz"], 1.5);
    assert_eq!(soft["firm_hz"], 6.0, "the default");
    assert_eq!(soft["damping"], 0.1);
    assert_eq!(soft["max_offset"], 0.01);
    // `--mirror` adds each training clip reflected, and only those.
    assert_eq!(manifest["mirror"], true);
    let clips = manifest["clips"].as_array().unwrap();
    let copies: Vec<&serde_json::Value> = clips.iter().filter(|c| c["mirrored"] == true).collect();
    let training = clips
        .iter()
        .filter(|c| c["split"] == "train" && c["mirrored"] == false)
        .count();
    assert!(!copies.is_empty());
    assert_eq!(copies.len(), training);
    assert!(copies.iter().all(|c| c["split"] == "train"));
    for seq in manifest["sequences"].as_array().unwrap() {
        let offset = seq["max_soft_offset"].as_f64().unwrap();
        // Softness 1 times the heaviest body's scale (at most 0.35 + 0.5 + 0.35).
        assert!(offset <= 0.01 * 1.2 + 1e-12, "{}: {offset}", seq["file"]);
    }

    let out = dir.join("crop.safetensors");
    train(&s(&data), &out, &["--njf", "--crop-frames", "16"]);
    let (_, record) = weights(&out);
    assert_eq!(record["options"]["crop_frames"], 16);
    let _ = std::fs::remove_dir_all(dir);
}
