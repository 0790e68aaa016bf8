//! Which of the networks' inputs break on a character made of pieces: the same generated
//! body, whole and cut into pieces at its joints (the pieces skinned, so the ground truth is
//! the same motion of the same surface), animated by the shipped TRJ. Centroids, normals and
//! rest frames are the same whole or cut; the WKS is not: it is intrinsic, so computed piece
//! by piece each piece gets a spectrum of its own. Columns: the whole body; the cut one with
//! the WKS per piece (as before the pieces were coupled); with the WKS of the pieces coupled
//! where they meet (what `CharacterGeometry` now does); with the whole body's WKS face for
//! face (the most a WKS can give back); and the oracle of the placement.
//!
//! `cargo run --release -p trj --example parts_features -- [MOCAP]` (default
//! `../shared/data/mocap`): the first clip of every category, at most 4 s at 30 fps, on a
//! body of the training generator's size (1500 faces) it never saw.

use candle_core::{Device, Tensor};
use trj::learn::eval::{metrics, oracle, rollout};
use trj::learn::train::{Sample, pose_tensor};
use trj::motion::library::{Library, LibraryOptions};
use trj::spatial::wks::{self, WksOptions};
use trj::synth::sequence::SequenceIds;
use trj::synth::skin::cut_at_joints;
use trj::synth::{Beta, Body, BodyOptions, Sequence, SequenceOptions};

fn main() -> anyhow::Result<()> {
    let mocap = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "../shared/data/mocap".into());
    let device = Device::Cpu;
    let (model, _) = trj::weights::Shipped::Trj.load(&device)?;
    let library = Library::load(&mocap, &LibraryOptions::default())?;
    let body = Body::generate(&BodyOptions {
        beta: Beta::default(),
        faces: 1500,
        ..Default::default()
    })?;
    // 2 mm apart along the cuts, so the pieces do not weld back into one.
    let cut = cut_at_joints(&body.mesh, &body.weights, false, 0.004);
    let whole = body.driven();
    let pieces = cut.driven(&body);
    let options = SequenceOptions {
        soft_tissue: false,
        ..Default::default()
    };
    println!(
        "{:<34} {:>7} {:>9} {:>9} {:>9} {:>7}",
        "clip (v2v cm)", "whole", "per piece", "coupled", "whole's", "oracle"
    );
    let mut sums = [0.0; 5];
    let mut n = 0.0;
    for c in library.categories() {
        let Some(clip) = library.in_category(c).next() else {
            continue;
        };
        let m = clip.motion.resample(30.0)?;
        let m = m.trim(0.0, m.duration().min(4.0))?;
        let ids = SequenceIds {
            body: "probe".into(),
            clip: clip.name.clone(),
            category: c.into(),
            split: "probe".into(),
        };
        let a = Sequence::drive(&whole, &m, ids.clone(), &options)?;
        let b = Sequence::drive(&pieces, &m, ids, &options)?;
        let sa = Sample::from_sequence(&a, &model.config, &device)?;
        let mut sb = Sample::from_sequence(&b, &model.config, &device)?;
        anyhow::ensure!(
            sb.geometry.surface.components.count() > 10
                && sa.geometry.face_count() == sb.geometry.face_count(),
            "the cut did not give pieces face for face"
        );
        let v2v = |s: &Sample| -> anyhow::Result<f64> {
            let poses = pose_tensor(&a, &model.config, &device)?;
            let pred = rollout(&model, s, &poses)?;
            Ok(metrics(s, &s.positions, &s.jacobians, &pred)?.v2v_cm)
        };
        let (w, coupled, o) = (v2v(&sa)?, v2v(&sb)?, oracle(&sb)?.v2v_cm);
        let g = &sb.geometry;
        let (pos, faces) = (&g.surface.positions, &g.surface.faces);
        let parts = g.surface.components.count();
        let options = WksOptions {
            eigenpairs: model.config.wks_eigenpairs.min(pos.len() - parts - 1),
            energies: model.config.wks_energies,
            ..Default::default()
        };
        let own = wks::wks_faces(pos, faces, parts, &options)?;
        let own: Vec<f32> = (0..own.nrows())
            .flat_map(|i| (0..own.ncols()).map(move |e| (i, e)))
            .map(|(i, e)| own[(i, e)] as f32)
            .collect();
        sb.geometry.wks = Tensor::from_vec(own, sb.geometry.wks.shape(), &device)?;
        let per_piece = v2v(&sb)?;
        sb.geometry.wks = sa.geometry.wks.clone();
        let whole_wks = v2v(&sb)?;
        let row = [w, per_piece, coupled, whole_wks, o];
        println!(
            "{:<34} {:>7.3} {:>9.3} {:>9.3} {:>9.3} {:>7.3}",
            clip.name, row[0], row[1], row[2], row[3], row[4]
        );
        for (s, x) in sums.iter_mut().zip(row) {
            *s += x;
        }
        n += 1.0;
    }
    let m = sums.map(|s| s / n);
    println!(
        "{:<34} {:>7.3} {:>9.3} {:>9.3} {:>9.3} {:>7.3}",
        "mean", m[0], m[1], m[2], m[3], m[4]
    );
    Ok(())
}
