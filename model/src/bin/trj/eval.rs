//! `trj eval`: TRJ against its baselines on held-out bodies and clips, the paper's Table 1
//! per motion category, as markdown and PNG charts.

use anyhow::Context;
use candle_core::{Device, Tensor};
use clap::Args as ClapArgs;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use trj::learn::eval::{
    Metrics, OracleError, REGIONS, Rollout, Summary, causal_rollout, check_targets, drift_sequence,
    metrics, oracle, region_v2v, rollout, vertex_regions,
};
use trj::learn::train::{Sample, pose_tensor};
use trj::nn::model::ModelKind;
use trj::synth::dataset::SequenceEntry;
use trj::synth::{Dataset, Sequence, Split};

/// Arguments of `trj eval`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The dataset folder (from `trj synth`).
    #[arg(long, default_value = "data/synth")]
    pub data: PathBuf,
    /// Models to compare, as NAME=WEIGHTS (the first is the method).
    #[arg(long, num_args = 1.., default_values = [
        "TRJ=shipped:trj",
        "NJF=shipped:njf",
        "VertexODE=shipped:vertex_ode",
    ])]
    pub models: Vec<String>,
    /// Which split to measure (test, test_variant, test_rigged or test_makehuman).
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Folder for the table and charts.
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
    /// Length of the drift sequence (the start of a held-out clip played back and forth, so
    /// that its last tenth replays the frames of its first tenth).
    #[arg(long, default_value_t = 2000)]
    pub drift_frames: usize,
    /// Use at most this many sequences.
    #[arg(long)]
    pub max_sequences: Option<usize>,
    /// Leave out the reference column of the rest pose held still (what doing nothing
    /// scores).
    #[arg(long)]
    pub no_rest: bool,
    /// Also measure the method with its temporal residual removed (`J^R = 0`), as a column
    /// beside it: what the residual adds over its own primary network.
    #[arg(long)]
    pub ablate_residual: bool,
    /// Also play every model that has a primary network (TRJ, NJF) in the causal mode, one
    /// frame at a time with no frame reading a later pose (how the engine follows a live
    /// skeleton), as columns after the others; and measure how the vertices move across
    /// the seams where windows meet.
    #[arg(long)]
    pub causal: bool,
    /// Also break v2v down by body region (head, torso, arms, thighs, shins and feet; each
    /// vertex goes with its nearest rest joint), one table per model.
    #[arg(long)]
    pub regions: bool,
    /// Measure these ground-truth sequence files instead of a dataset's split: mesh sequences
    /// made elsewhere (`trj sequence`) or any file in the dataset's format. The table is
    /// `eval_sequences.md`, by the category each file names.
    #[arg(long, num_args = 1.., conflicts_with_all = ["data", "split"])]
    pub sequences: Vec<PathBuf>,
    /// Rows of the tables: one per motion category, or one per body (character).
    #[arg(long, value_enum, default_value_t = GroupBy::Category)]
    pub by: GroupBy,
    /// Also draw the first sequence whose name (`body__clip`) contains this text as a PNG
    /// strip: the ground truth above, each model below it in the order given.
    #[arg(long, value_name = "NAME")]
    pub strip: Option<String>,
    /// Frames of the strip: `START:STEP:COUNT` (e.g. `60:4:10`).
    #[arg(long, default_value = "0:6:10")]
    pub strip_frames: String,
    /// The strip's view: turn about the vertical, degrees (0 looks at the front, 180 from
    /// behind).
    #[arg(long, default_value_t = 135.0)]
    pub strip_yaw: f64,
}

/// What a row of the tables gathers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GroupBy {
    /// The motion category of the clip.
    Category,
    /// The body or character driven.
    Body,
}

impl GroupBy {
    fn key(self, sample: &Sample) -> String {
        match self {
            GroupBy::Category => sample.category.clone(),
            GroupBy::Body => sample
                .name
                .split_once("__")
                .map_or(sample.name.as_str(), |(b, _)| b)
                .to_string(),
        }
    }

    fn label(self) -> &'static str {
        match self {
            GroupBy::Category => "category",
            GroupBy::Body => "body",
        }
    }
}

/// Where the measured sequences come from.
enum Source {
    /// A dataset's split.
    Split(Box<Dataset>, Vec<SequenceEntry>),
    /// Sequence files given one by one.
    Files(Vec<PathBuf>),
}

impl Source {
    fn len(&self) -> usize {
        match self {
            Source::Split(_, entries) => entries.len(),
            Source::Files(files) => files.len(),
        }
    }

    fn truncate(&mut self, n: usize) {
        match self {
            Source::Split(_, entries) => entries.truncate(n),
            Source::Files(files) => files.truncate(n),
        }
    }

    fn load(&self, i: usize) -> anyhow::Result<Sequence> {
        Ok(match self {
            Source::Split(dataset, entries) => dataset.load(&entries[i])?,
            Source::Files(files) => Sequence::load(&files[i])?,
        })
    }
}

/// Runs `trj eval`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let device = Device::Cpu;
    let (label, mut source) = if args.sequences.is_empty() {
        let dataset = Dataset::open(&args.data)
            .with_context(|| format!("opening {}", args.data.display()))?;
        let split = Split::from_name(&args.split).with_context(|| {
            format!(
                "unknown split {:?} (test, test_variant, test_rigged, test_makehuman or train)",
                args.split
            )
        })?;
        let entries = dataset.sequences(split).cloned().collect();
        (
            args.split.clone(),
            Source::Split(Box::new(dataset), entries),
        )
    } else {
        // A mistyped name fails now, not after the models load and the files before it run.
        for path in &args.sequences {
            std::fs::File::open(path)
                .with_context(|| format!("cannot read the sequence file {}", path.display()))?;
        }
        (
            "sequences".to_string(),
            Source::Files(args.sequences.clone()),
        )
    };
    let mut models = Vec::new();
    for spec in &args.models {
        let (name, path) = spec
            .split_once('=')
            .with_context(|| format!("{spec:?} is not NAME=WEIGHTS"))?;
        let weights: crate::weights::WeightsArg =
            path.parse().map_err(|e: String| anyhow::anyhow!(e))?;
        match weights.load(&device) {
            Ok((m, _)) if models.is_empty() && args.ablate_residual => {
                anyhow::ensure!(
                    m.config.kind == ModelKind::Trj,
                    "--ablate-residual: {name} has no temporal residual"
                );
                models.push((name.to_string(), m.clone()));
                models.push((format!("{name}, J^R = 0"), m.without_residual()));
            }
            Ok((m, _)) => models.push((name.to_string(), m)),
            Err(e) if models.is_empty() => return Err(e.into()),
            Err(e) => eprintln!("skipping {name}: {e}"),
        }
    }
    // Which columns play causally: copies of the models that can, after the others.
    let mut causal = vec![false; models.len()];
    if args.causal {
        let live: Vec<(String, trj::nn::model::TrjModel)> = models
            .iter()
            .filter(|(_, m)| {
                m.config.kind != ModelKind::VertexOde && m.config.root_motion_dim() == 0
            })
            .map(|(n, m)| (format!("{n}, causal"), m.clone()))
            .collect();
        anyhow::ensure!(
            !live.is_empty(),
            "--causal: no model here has a causal mode"
        );
        causal.extend(std::iter::repeat_n(true, live.len()));
        models.extend(live);
    }
    if let Some(n) = args.max_sequences {
        source.truncate(n);
    }
    anyhow::ensure!(source.len() > 0, "no sequences in split {label}");
    // Per model (and the rest pose last), per category: the metrics of each sequence.
    let columns_n = models.len() + usize::from(!args.no_rest);
    let mut table: Vec<BTreeMap<String, Vec<Metrics>>> = vec![BTreeMap::new(); columns_n];
    let mut drift: Vec<f64> = vec![f64::NAN; models.len()];
    type RegionTable = BTreeMap<String, Vec<[f64; REGIONS.len()]>>;
    let mut by_region: Vec<RegionTable> = vec![BTreeMap::new(); models.len()];
    let mut oracles: BTreeMap<String, Vec<OracleError>> = BTreeMap::new();
    let strip_picks = parse_strip_frames(&args.strip_frames)?;
    let mut strip: Option<(String, Vec<Vec<Vec<glam::DVec3>>>)> = None;
    let mut strip_faces = Vec::new();
    for n in 0..source.len() {
        let seq = source.load(n)?;
        let sample = Sample::from_sequence(&seq, &models[0].1.config, &device)?;
        let o = oracle(&sample)?;
        println!(
            "oracle {:<40} v2v {:6.3} cm  worst frame {:.3} cm ({} pieces)",
            sample.name, o.v2v_cm, o.worst_frame_cm, o.pieces
        );
        let group = args.by.key(&sample);
        oracles.entry(group.clone()).or_default().push(o);
        let regions = args
            .regions
            .then(|| {
                let d3 = |p: &[f32; 3]| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let joints: Vec<_> = seq.rest_joints.iter().map(d3).collect();
                vertex_regions(
                    &sample.geometry.surface.gather(&seq.rest_positions_f64()),
                    &joints,
                )
            })
            .transpose()?;
        for (m, (name, model)) in models.iter().enumerate() {
            let poses = pose_tensor(&seq, &model.config, &device)?;
            let play = |poses: &Tensor| match causal[m] {
                true => causal_rollout(model, &sample, poses),
                false => rollout(model, &sample, poses),
            };
            let pred = play(&poses)?;
            let r = metrics(&sample, &sample.positions, &sample.jacobians, &pred)?;
            let wanted = args
                .strip
                .as_ref()
                .is_some_and(|s| sample.name.contains(s.as_str()));
            if wanted && strip.as_ref().is_none_or(|(name, _)| *name == sample.name) {
                let entry = strip.get_or_insert_with(|| {
                    strip_faces = sample.geometry.surface.faces.clone();
                    (sample.name.clone(), Vec::new())
                });
                if entry.1.is_empty() {
                    entry.1.push(frames_of(&sample.positions, &strip_picks)?);
                }
                entry.1.push(frames_of(&pred.positions, &strip_picks)?);
            }
            if let Some(regions) = &regions {
                let per = region_v2v(&sample.positions, &pred.positions, regions)?;
                by_region[m].entry(group.clone()).or_default().push(per);
            }
            let swinging = match r.dynamic_v2v_cm.is_nan() {
                true => String::new(),
                false => format!(
                    "  swinging parts v2v {:.2} cm, velocity {:.3} cm/frame",
                    r.dynamic_v2v_cm, r.dynamic_velocity_cm
                ),
            };
            let seams = match args.causal {
                true => format!("  seams {:.2}", r.seam_move_ratio),
                false => String::new(),
            };
            println!(
                "{name:>5} {:<40} v2v {:6.2} cm  normal {:5.2} deg  jitter {:.3}  \
                 velocity {:.3}  inverted {:.2} ({:.2} where the GT is not folded){swinging}{seams}",
                sample.name,
                r.v2v_cm,
                r.normal_deg,
                r.jitter,
                r.velocity_cm,
                r.inverted_faces,
                r.inverted_unfolded_faces
            );
            table[m].entry(group.clone()).or_default().push(r);
            if n == 0 {
                let idx: Vec<u32> = drift_sequence(sample.frames(), args.drift_frames)
                    .iter()
                    .map(|&i| i as u32)
                    .collect();
                let idx = Tensor::from_vec(idx, args.drift_frames, &device)?;
                let poses = poses.index_select(&idx, 0)?;
                let long = play(&poses)?;
                let r = metrics(
                    &sample,
                    &sample.positions.index_select(&idx, 0)?,
                    &sample.jacobians.index_select(&idx, 0)?,
                    &long,
                )?;
                println!(
                    "{name:>5} drift over {} frames: last/first 10% v2v = {:.3}",
                    args.drift_frames, r.drift_ratio
                );
                drift[m] = r.drift_ratio;
            }
        }
        if !args.no_rest {
            let r = metrics(
                &sample,
                &sample.positions,
                &sample.jacobians,
                &rest_pose(&sample)?,
            )?;
            table[models.len()]
                .entry(group.clone())
                .or_default()
                .push(r);
        }
    }
    std::fs::create_dir_all(&args.out)?;
    let mut names: Vec<&str> = models.iter().map(|(n, _)| n.as_str()).collect();
    if !args.no_rest {
        names.push(crate::plot::REST_POSE);
    }
    let categories: Vec<String> = table[0].keys().cloned().collect();
    let mean =
        |v: &[Metrics], f: fn(&Metrics) -> f64| v.iter().map(f).sum::<f64>() / v.len() as f64;
    type Column = (&'static str, fn(&Metrics) -> f64);
    let mut columns: Vec<Column> = vec![
        ("v2v (cm)", |m| m.v2v_cm),
        ("Jacobian L2", |m| m.jacobian_l2),
        ("normal (deg)", |m| m.normal_deg),
        ("jitter (cm/frame^2)", |m| m.jitter),
        ("GT acceleration (cm/frame^2)", |m| m.gt_acceleration),
        ("inverted faces/frame", |m| m.inverted_faces),
        ("inverted faces/frame where the GT is not folded", |m| {
            m.inverted_unfolded_faces
        }),
        ("folded faces/frame", |m| m.folded_faces),
        ("GT folded faces/frame", |m| m.gt_folded_faces),
        ("velocity error (cm/frame)", |m| m.velocity_cm),
    ];
    if args.causal {
        columns.push((
            "vertex move across window seams / the ground truth's",
            |m| m.seam_move_ratio,
        ));
    }
    // Only data with parts that swing on their own (a `--dynamics` dataset) has these.
    if table[0]
        .values()
        .flatten()
        .any(|m| !m.dynamic_v2v_cm.is_nan())
    {
        columns.push(("v2v on the swinging parts (cm)", |m| m.dynamic_v2v_cm));
        columns.push(("velocity error on the swinging parts (cm/frame)", |m| {
            m.dynamic_velocity_cm
        }));
    }
    let mut md = String::new();
    if args.sequences.is_empty() {
        writeln!(md, "# Evaluation on split `{label}`\n")?;
    } else {
        writeln!(md, "# Evaluation on sequence files\n")?;
    }
    writeln!(md, "Produced by `{}`.\n", crate::command_line())?;
    writeln!(
        md,
        "Inverted faces: normals more than 90 degrees from the ground truth's; the second \
         count leaves out the faces the ground truth itself folds. Folded faces: \
         normals against the sum of their edge neighbours' (`geometry::folded_faces`), which \
         needs no reference; the ground truth's own count is the last table.\n"
    )?;
    // The targets: the method against the models named after it (not its own ablation).
    let summary = |m: usize| Summary::of(&category_rows(&table[m], "all"), drift[m]);
    let first_baseline = 1 + usize::from(args.ablate_residual);
    let baselines: Vec<(&str, Summary)> = (first_baseline..models.len())
        .filter(|&m| !causal[m])
        .map(|m| (names[m], summary(m)))
        .collect();
    writeln!(
        md,
        "## Targets\n\n{} on this data, from the tables below (the inverted faces are the issue's \
         count; the drift is the long sequence's).\n\n| target | measured | met |\n|---|---|---|",
        names[0]
    )?;
    for check in check_targets(&summary(0), &baselines) {
        let (met, said) = match check.met {
            true => ("yes", "met"),
            false => ("**no**", "not met"),
        };
        writeln!(md, "| {} | {} | {met} |", check.target, check.measured)?;
        println!("target {said}: {} ({})", check.target, check.measured);
    }
    writeln!(md)?;
    for (title, f) in &columns {
        writeln!(
            md,
            "## {title}\n\n| {} | {} |\n|---|{}",
            args.by.label(),
            names.join(" | "),
            "---|".repeat(names.len())
        )?;
        for c in categories.iter().chain(std::iter::once(&"all".to_string())) {
            let cells: Vec<String> = (0..names.len())
                .map(|m| {
                    let v = category_rows(&table[m], c);
                    if v.is_empty() {
                        "-".into()
                    } else {
                        format!("{:.3}", mean(&v, *f))
                    }
                })
                .collect();
            writeln!(md, "| {c} | {} |", cells.join(" | "))?;
        }
        writeln!(md)?;
    }
    write_oracle_table(&mut md, args.by.label(), &categories, &oracles)?;
    if args.regions {
        write_region_tables(
            &mut md,
            args.by.label(),
            &names[..models.len()],
            &categories,
            &by_region,
        )?;
    }
    writeln!(
        md,
        "## Drift\n\nv2v over the last 10% of a {}-frame sequence (the start of a held-out clip played forwards and backwards, so that the last 10% replays the frames of the first 10% and a model without state scores 1) over the first 10%:\n",
        args.drift_frames
    )?;
    for (m, name) in names.iter().take(models.len()).enumerate() {
        writeln!(md, "- {name}: {:.3}", drift[m])?;
    }
    let label = match args.by {
        GroupBy::Category => label,
        GroupBy::Body => format!("{label}_by_body"),
    };
    let md_path = args.out.join(format!("eval_{label}.md"));
    std::fs::write(&md_path, md)?;
    for (title, f) in &columns[..4] {
        let values: Vec<Vec<f64>> = (0..names.len())
            .map(|m| {
                categories
                    .iter()
                    .map(|c| table[m].get(c).map_or(f64::NAN, |v| mean(v, *f)))
                    .collect()
            })
            .collect();
        let slug: String = title.split(' ').next().unwrap_or("metric").to_lowercase();
        crate::plot::grouped_bars(
            &format!("{title} per {} ({label})", args.by.label()),
            title,
            &categories,
            &names,
            &values,
            &args.out.join(format!("eval_{label}_{slug}.png")),
        )?;
    }
    println!("wrote {} and charts", md_path.display());
    match (&args.strip, strip) {
        (Some(_), Some((name, rows))) => {
            let palette = [
                [0.55, 0.55, 0.58],
                [0.85, 0.45, 0.25],
                [0.30, 0.55, 0.85],
                [0.35, 0.70, 0.40],
                [0.70, 0.40, 0.75],
            ];
            let rows: Vec<(&[Vec<glam::DVec3>], [f32; 3])> = rows
                .iter()
                .enumerate()
                .map(|(k, r)| (r.as_slice(), palette[k % palette.len()]))
                .collect();
            let view = trj::synth::preview::View {
                yaw: args.strip_yaw.to_radians(),
                ..Default::default()
            };
            let image = trj::synth::preview::mesh_strip(&rows, &strip_faces, &view)?;
            let path = args.out.join(format!("strip_{label}.png"));
            trj::synth::preview::save_png(&image, &path)?;
            let order: Vec<&str> = std::iter::once("ground truth")
                .chain(models.iter().map(|(n, _)| n.as_str()))
                .collect();
            println!(
                "wrote {} ({name}; rows from the top: {})",
                path.display(),
                order.join(", ")
            );
        }
        (Some(s), None) => eprintln!("no sequence's name contains {s:?}: no strip drawn"),
        _ => {}
    }
    Ok(())
}

/// `START:STEP:COUNT` as frame indices.
fn parse_strip_frames(spec: &str) -> anyhow::Result<Vec<usize>> {
    let parts: Vec<usize> = spec
        .split(':')
        .map(|p| p.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--strip-frames {spec:?} is not START:STEP:COUNT"))?;
    let [start, step, count] = parts[..] else {
        anyhow::bail!("--strip-frames {spec:?} is not START:STEP:COUNT");
    };
    anyhow::ensure!(
        step > 0 && count > 0,
        "--strip-frames needs a step and a count"
    );
    Ok((0..count).map(|k| start + k * step).collect())
}

/// The frames `picks` (those inside it) of positions `(T, V, 3)`.
fn frames_of(positions: &Tensor, picks: &[usize]) -> anyhow::Result<Vec<Vec<glam::DVec3>>> {
    let (t, v, _) = positions.dims3()?;
    let flat: Vec<f32> = positions.flatten_all()?.to_vec1()?;
    Ok(picks
        .iter()
        .filter(|&&k| k < t)
        .map(|&k| {
            flat[k * v * 3..(k + 1) * v * 3]
                .chunks_exact(3)
                .map(|c| glam::DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64))
                .collect()
        })
        .collect())
}

/// The sequences' rows of one category, or of all of them for `"all"`.
fn category_rows<T: Clone>(table: &BTreeMap<String, Vec<T>>, category: &str) -> Vec<T> {
    if category == "all" {
        table.values().flatten().cloned().collect()
    } else {
        table.get(category).cloned().unwrap_or_default()
    }
}

/// The oracle per category: the ground truth's own Jacobians through the Poisson solve and
/// the placement of parts, what those alone cost before any network.
fn write_oracle_table(
    md: &mut String,
    by: &str,
    categories: &[String],
    oracles: &BTreeMap<String, Vec<OracleError>>,
) -> std::fmt::Result {
    writeln!(
        md,
        "## Oracle: the solve and the placement of parts alone

The ground truth's own \
         Jacobians through the Poisson solve and the placement of separate pieces, against the \
         ground truth (cm): what no network can win back. Round-off on one closed skin.\n\n\
         | {by} | v2v (cm) | worst frame (cm) | worst vertex (cm) |\n|---|---|---|---|"
    )?;
    for c in categories.iter().chain(std::iter::once(&"all".to_string())) {
        let rows = category_rows(oracles, c);
        if rows.is_empty() {
            continue;
        }
        let frames: usize = rows.iter().map(|o| o.frames).sum();
        let mean = rows.iter().map(|o| o.v2v_cm * o.frames as f64).sum::<f64>() / frames as f64;
        let worst = |f: fn(&OracleError) -> f64| rows.iter().map(f).fold(0.0, f64::max);
        writeln!(
            md,
            "| {c} | {mean:.3} | {:.3} | {:.3} |",
            worst(|o| o.worst_frame_cm),
            worst(|o| o.worst_vertex_cm)
        )?;
    }
    writeln!(md)
}

/// One table per model of v2v per body region and category: the mean over sequences of
/// each sequence's mean, like the other tables, leaving out sequences without the region.
fn write_region_tables(
    md: &mut String,
    by: &str,
    names: &[&str],
    categories: &[String],
    by_region: &[BTreeMap<String, Vec<[f64; REGIONS.len()]>>],
) -> std::fmt::Result {
    for (name, table) in names.iter().zip(by_region) {
        writeln!(
            md,
            "## v2v by body region (cm): {name}\n\nEach vertex belongs to the region of its nearest rest joint.\n\n| {by} | {} |\n|---|{}",
            REGIONS.join(" | "),
            "---|".repeat(REGIONS.len())
        )?;
        for c in categories.iter().chain(std::iter::once(&"all".to_string())) {
            let rows = category_rows(table, c);
            let cells: Vec<String> = (0..REGIONS.len())
                .map(|r| {
                    let v: Vec<f64> = rows.iter().map(|x| x[r]).filter(|x| !x.is_nan()).collect();
                    if v.is_empty() {
                        "-".into()
                    } else {
                        format!("{:.3}", v.iter().sum::<f64>() / v.len() as f64)
                    }
                })
                .collect();
            writeln!(md, "| {c} | {} |", cells.join(" | "))?;
        }
        writeln!(md)?;
    }
    Ok(())
}

/// The rest pose held still for every frame (positions centred like the models' output):
/// the score of doing nothing.
fn rest_pose(sample: &Sample) -> anyhow::Result<Rollout> {
    let g = &sample.geometry;
    let t = sample.frames();
    let (v, f) = (g.rest.dim(0)?, g.face_count());
    Ok(Rollout {
        positions: g.rest.unsqueeze(0)?.broadcast_as((t, v, 3))?.contiguous()?,
        jacobians: g.j0.unsqueeze(0)?.broadcast_as((t, f, 9))?.contiguous()?,
        window: 0,
    })
}
