//! `trj synth`: build the synthetic ground-truth dataset and its preview sheets.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args as ClapArgs;
use trj::synth::dangle::DangleParams;
use trj::synth::dataset::{self, DatasetOptions, Split};
use trj::synth::preview::{self, View};
use trj::synth::sequence::{SequenceIds, SequenceOptions};
use trj::synth::soft::SoftParams;
use trj::synth::{Body, RiggedCharacter, Sequence};

/// Arguments of `trj synth`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Folder of BVH clips, one subfolder per category (default: the shared mocap folder).
    #[arg(long)]
    pub clips: Option<PathBuf>,
    /// Number of bodies, the non-human variants included.
    #[arg(long, default_value_t = 20)]
    pub bodies: usize,
    /// How many of the bodies are non-human variants (four arms, tail, big head, stubby).
    #[arg(long, default_value_t = 4)]
    pub variants: usize,
    /// Output folder.
    #[arg(long, default_value = "data/synth")]
    pub out: PathBuf,
    /// Seed of everything random.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Face budget per body.
    #[arg(long, default_value_t = 4000)]
    pub faces: usize,
    /// Clips longer than this are cut, seconds.
    #[arg(long, default_value_t = 20.0)]
    pub max_seconds: f64,
    /// Also write preview sheets (bodies at rest, frames of one sequence) to the output.
    #[arg(long)]
    pub preview: bool,
    /// Only write the preview sheets, not the dataset.
    #[arg(long)]
    pub preview_only: bool,
    /// Clip (file stem) of the sequence preview.
    #[arg(long, default_value = "cmu_jumping_jacks_max30")]
    pub preview_clip: String,
    /// Skinned glTF characters (such as `assets/avatars/CesiumMan.glb`) to drive with their
    /// own weights into the `test_rigged` split: files, or folders whose `.glb` and `.gltf`
    /// files are all taken (in name order).
    #[arg(long, num_args = 1..)]
    pub rigged: Vec<PathBuf>,
    /// Skinned glTF characters (files or folders, as `--rigged`) to drive with their own
    /// weights by the training clips into the `train` split, decimated to `--faces`.
    #[arg(long, num_args = 1..)]
    pub rigged_train: Vec<PathBuf>,
    /// How many MakeHuman bodies to sample (real human shape from MakeHuman's macro model):
    /// those of weight parameter 0.65 to 0.85 go to `test_makehuman`, the others train.
    #[arg(long, default_value_t = 0)]
    pub makehuman_bodies: usize,
    /// MakeHuman's data folder (default: the shared one).
    #[arg(long)]
    pub makehuman: Option<PathBuf>,
    /// Rigged glTF characters with animations of their own (files or folders): every clip,
    /// through the character's own skin, into the `test_animated` split.
    #[arg(long, num_args = 1..)]
    pub animated: Vec<PathBuf>,
    /// Drive each training character that is not a generated body (`--rigged-train`,
    /// MakeHuman) by this many of the training clips, drawn per character (default: all).
    #[arg(long)]
    pub clips_per_character: Option<usize>,
    /// Natural frequency of the softest tissue (belly), Hz; lower is slower and floppier.
    #[arg(long, default_value_t = SoftParams::default().soft_hz)]
    pub soft_hz: f64,
    /// Natural frequency of the firmest tissue that still moves, Hz.
    #[arg(long, default_value_t = SoftParams::default().firm_hz)]
    pub firm_hz: f64,
    /// Damping ratio of the softest tissue (firmer tissue is damped more).
    #[arg(long, default_value_t = SoftParams::default().damping)]
    pub soft_damping: f64,
    /// Largest soft-tissue offset of the softest vertex, metres (smooth saturation).
    #[arg(long, default_value_t = SoftParams::default().max_offset)]
    pub soft_max_offset: f64,
    /// Also drive the training bodies with every training clip mirrored left/right
    /// (augmentation; held-out clips are never mirrored).
    #[arg(long)]
    pub mirror: bool,
    /// Turn the joints of every training sequence by smooth random offsets of this standard
    /// deviation per axis, degrees, drawn anew for each body and clip (augmentation;
    /// held-out sequences are never perturbed). 0: the clips as captured.
    #[arg(long, default_value_t = 0.0)]
    pub pose_noise: f64,
    /// Mend the clips' joints that turn away for one frame and back (capture glitches) by
    /// more than this many degrees, before any body is driven; without it the clips are
    /// kept as captured and their pops (over 60 degrees) are only listed.
    #[arg(long, value_name = "DEGREES")]
    pub repair_pops: Option<f64>,
    /// Secondary motion only time explains: give every generated human a tail that swings
    /// behind the pelvis on damped springs, the held-out bodies going to `test_dynamics`.
    #[arg(long)]
    pub dynamics: bool,
    /// Natural frequency of the swinging tail, Hz (with `--dynamics`).
    #[arg(long, default_value_t = DangleParams::default().hz)]
    pub swing_hz: f64,
    /// Damping ratio of the swinging tail (with `--dynamics`; 1 is critical).
    #[arg(long, default_value_t = DangleParams::default().damping)]
    pub swing_damping: f64,
}

/// Runs `trj synth`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let clips = match &args.clips {
        Some(c) => c.clone(),
        None => trj::learn::data::shared_data_dir()
            .map(|d| d.join("mocap"))
            .context("no --clips given and the shared data folder was not found")?,
    };
    let options = DatasetOptions {
        clips: clips.clone(),
        out: args.out.clone(),
        bodies: args.bodies,
        variants: args.variants,
        seed: args.seed,
        faces: args.faces,
        max_clip_seconds: args.max_seconds,
        progress: true,
        rigged: rigged_files(&args.rigged)?,
        rigged_train: rigged_files(&args.rigged_train)?,
        makehuman: makehuman_dir(args)?,
        makehuman_bodies: args.makehuman_bodies,
        clips_per_character: args.clips_per_character,
        animated: rigged_files(&args.animated)?,
        mirror: args.mirror,
        pose_noise_degrees: args.pose_noise,
        repair_pops: args.repair_pops,
        dynamics: args.dynamics.then_some(DangleParams {
            hz: args.swing_hz,
            damping: args.swing_damping,
            ..DangleParams::default()
        }),
        soft: SoftParams {
            soft_hz: args.soft_hz,
            firm_hz: args.firm_hz,
            damping: args.soft_damping,
            max_offset: args.soft_max_offset,
            ..SoftParams::default()
        },
        ..DatasetOptions::default()
    };
    options.soft.check(trj::motion::CANONICAL_FPS).context(
        "the soft-tissue springs (--soft-hz, --firm-hz, --soft-damping, --soft-max-offset)",
    )?;
    if !args.preview_only {
        let start = Instant::now();
        let manifest = dataset::build(&options)
            .with_context(|| format!("building the dataset in {}", args.out.display()))?;
        let bytes = dir_size(&args.out.join("sequences"));
        println!(
            "wrote {} sequences ({} frames, {:.2} GB) for {} bodies x {} clips to {} in {:.1} s",
            manifest.sequences.len(),
            manifest.total_frames,
            bytes as f64 / 1e9,
            manifest.bodies.len(),
            manifest.clips.len(),
            args.out.display(),
            start.elapsed().as_secs_f64()
        );
        for (split, n) in &manifest.splits {
            println!("  {split}: {n} sequences");
        }
        let worst = manifest
            .sequences
            .iter()
            .map(|s| s.poisson_error)
            .fold(0.0, f64::max);
        let soft = manifest
            .sequences
            .iter()
            .map(|s| s.max_soft_offset)
            .fold(0.0, f64::max);
        println!(
            "  Jacobians integrate back to within {:.2e} m; largest soft-tissue offset {:.1} cm",
            worst,
            soft * 100.0
        );
        let mut swings: Vec<f64> = manifest
            .sequences
            .iter()
            .filter_map(|s| s.max_swing)
            .collect();
        if !swings.is_empty() {
            swings.sort_by(f64::total_cmp);
            println!(
                "  swinging tails: largest tip displacement {:.1} cm (median over sequences {:.1})",
                100.0 * swings[swings.len() - 1],
                100.0 * swings[swings.len() / 2],
            );
        }
        for f in &manifest.failures {
            println!("  {f}");
        }
        let fate = if manifest.repair_pops_degrees.is_some() {
            "mended"
        } else {
            "kept as captured (--repair-pops mends them)"
        };
        for p in &manifest.pops {
            println!("  pop, {fate}: {p}");
        }
    }
    if args.preview || args.preview_only {
        write_previews(args, &options)?;
    }
    Ok(())
}

/// MakeHuman's folder when bodies of it are asked for: `--makehuman`, or the shared one.
fn makehuman_dir(args: &Args) -> anyhow::Result<Option<PathBuf>> {
    if args.makehuman_bodies == 0 {
        return Ok(args.makehuman.clone());
    }
    match &args.makehuman {
        Some(d) => Ok(Some(d.clone())),
        None => trj::learn::data::shared_data_dir()
            .map(|d| Some(d.join("makehuman")))
            .context(
                "--makehuman-bodies without --makehuman, and the shared data folder was not found",
            ),
    }
}

fn write_previews(args: &Args, options: &DatasetOptions) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut plans = dataset::plan_bodies(options.seed, options.bodies, options.variants)?;
    let (bodies, _) = dataset::generate_bodies(options.seed, &mut plans, options.faces)?;
    let refs: Vec<&Body> = bodies.iter().collect();
    let sheet = preview::bodies_sheet(&refs, 6, &View::default())?;
    let path = args.out.join("preview_bodies.png");
    preview::save_png(&sheet, &path)?;
    println!("wrote {}", path.display());

    let library = trj::motion::Library::load(&options.clips, &dataset::library_options())?;
    let clips = dataset::plan_clips(&library, options.seed, options.max_clip_seconds)?;
    let (clip, motion) = clips
        .iter()
        .find(|(c, _)| c.id.starts_with(&args.preview_clip))
        .or_else(|| clips.first())
        .context("no clip to preview")?;
    let body_index = plans
        .iter()
        .position(|p| p.split == Split::Train)
        .unwrap_or(0);
    let sequence_options = SequenceOptions {
        soft: options.soft,
        ..SequenceOptions::default()
    };
    let sequence = Sequence::simulate(
        &bodies[body_index],
        motion,
        SequenceIds {
            body: plans[body_index].id.clone(),
            clip: clip.id.clone(),
            category: clip.category.clone(),
            split: "preview".into(),
        },
        &sequence_options,
    )?;
    let n = 8usize;
    let frames: Vec<usize> = (0..n)
        .map(|k| k * (sequence.frames() - 1) / (n - 1).max(1))
        .collect();
    // Closer than the body sheet: one body, arms raised above the head.
    let view = View {
        scale: 165.0,
        cell: (250, 390),
        ..View::default()
    };
    let strip = preview::sequence_strip(&sequence, &frames, n, &view)?;
    let path = args.out.join("preview_sequence.png");
    preview::save_png(&strip, &path)?;
    println!(
        "wrote {} ({} on {}, frames {:?})",
        path.display(),
        clip.id,
        plans[body_index].id,
        frames
    );

    if let (Some(root), n) = (&options.makehuman, options.makehuman_bodies)
        && n > 0
    {
        let model = trj::synth::MakeHuman::load(root)?;
        let resolution = model.resolution(options.faces)?;
        let bodies = dataset::plan_makehuman(options.seed, n.min(8))
            .iter()
            .map(|(id, _, params)| model.body(id, params, &resolution))
            .collect::<Result<Vec<_>, _>>()?;
        // One connectivity for every body: a strip of them, side by side.
        let poses: Vec<_> = bodies
            .iter()
            .map(|b| b.character.mesh.positions.clone())
            .collect();
        let image = preview::mesh_strip(
            &[(&poses[..], [0.86, 0.72, 0.58])],
            &bodies[0].character.mesh.triangles,
            &view,
        )?;
        let path = args.out.join("preview_makehuman.png");
        preview::save_png(&image, &path)?;
        println!("wrote {}", path.display());
        // Their T-posed rest meshes, for `trj bake` and viewers.
        for body in &bodies {
            let path = args
                .out
                .join(format!("preview_{}.obj", body.character.name));
            std::fs::write(&path, body.character.mesh.to_obj())
                .with_context(|| format!("writing {}", path.display()))?;
            println!("wrote {}", path.display());
        }
    }

    for file in &rigged_files(&args.rigged)? {
        let character = RiggedCharacter::load(file, None)
            .with_context(|| format!("preparing {}", file.display()))?;
        let sequence = Sequence::drive(
            &character.driven(),
            motion,
            SequenceIds {
                body: character.name.clone(),
                clip: clip.id.clone(),
                category: clip.category.clone(),
                split: "preview".into(),
            },
            &sequence_options,
        )?;
        // The file's bind pose, the T-pose made from it, then frames of the clip.
        let poses = [character.bind.clone(), character.mesh.positions.clone()];
        let bind = preview::mesh_strip(
            &[(&poses[..], [0.86, 0.72, 0.58])],
            &character.mesh.triangles,
            &view,
        )?;
        let strip = preview::sequence_strip(&sequence, &frames, n, &view)?;
        let name = character.name.to_lowercase();
        for (image, what) in [(bind, "rest"), (strip, "sequence")] {
            let path = args.out.join(format!("preview_{name}_{what}.png"));
            preview::save_png(&image, &path)?;
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}

fn dir_size(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// The characters `--rigged` names: files as given, folders as their glTF files in name order.
fn rigged_files(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for path in paths {
        if !path.is_dir() {
            files.push(path.clone());
            continue;
        }
        let mut found: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("reading {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    e.eq_ignore_ascii_case("glb") || e.eq_ignore_ascii_case("gltf")
                })
            })
            .collect();
        anyhow::ensure!(!found.is_empty(), "{} holds no glTF file", path.display());
        found.sort();
        files.extend(found);
    }
    Ok(files)
}
