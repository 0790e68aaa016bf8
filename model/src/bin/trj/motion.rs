//! `trj motion FILE`: import a BVH clip, or a glTF/GLB character's animation, and report how
//! it mapped onto the stick figure.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args as ClapArgs;
use glam::DVec3;
use tiny_skia::{Color, LineCap, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};
use trj::mesh::{GltfAnimations, SampleRate};
use trj::motion::gltf_clip::ClipOptions;
use trj::motion::retarget::{ImportOptions, import_bvh_file};
use trj::motion::{JOINT_COUNT, Joint, Motion, PARENTS, export};
use trj::synth::ArtistRig;

/// Arguments of `trj motion`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The BVH file to import, or a skinned glTF/GLB with animations.
    pub file: PathBuf,
    /// The glTF animation to import (its name, the part after `|`, or its index); left out,
    /// the file's animations are listed.
    #[arg(long, value_name = "NAME")]
    pub animation: Option<String>,
    /// Source frame rate to use instead of the header's (for files whose Frame Time is wrong).
    #[arg(long, value_name = "FPS")]
    pub source_fps: Option<f64>,
    /// Output frame rate.
    #[arg(long, value_name = "FPS", default_value_t = 30.0)]
    pub fps: f64,
    /// Metres per file unit, instead of the detected family's scale.
    #[arg(long, value_name = "M")]
    pub units: Option<f64>,
    /// Write a PNG strip of the stick figure over time (front view above, side view below).
    #[arg(long, value_name = "OUT.png")]
    pub png: Option<PathBuf>,
    /// Number of snapshots in the PNG strip.
    #[arg(long, default_value_t = 10)]
    pub snapshots: usize,
    /// Write the imported motion as BVH on the 22-joint skeleton.
    #[arg(long, value_name = "OUT.bvh")]
    pub export: Option<PathBuf>,
    /// Mend joints that turn away for one frame and back (capture glitches) by more than
    /// this many degrees; without it they are only warned of (over 60 degrees).
    #[arg(long, value_name = "DEGREES")]
    pub repair_pops: Option<f64>,
    /// Keep only the part between two times (seconds) for the export and the strip.
    #[arg(long, num_args = 2, value_names = ["START", "END"])]
    pub trim: Option<Vec<f64>>,
}

/// Whether a path names a glTF or GLB file.
pub fn is_gltf(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("glb") || e.eq_ignore_ascii_case("gltf"))
}

/// Runs `trj motion`.
pub fn run(args: &Args) -> anyhow::Result<()> {
    if is_gltf(&args.file) {
        return run_gltf(args);
    }
    anyhow::ensure!(
        args.animation.is_none(),
        "--animation is for glTF/GLB files; {} is read as BVH",
        args.file.display()
    );
    let options = ImportOptions {
        output_fps: Some(args.fps),
        source_fps: args.source_fps,
        metres_per_unit: args.units,
        repair_pops: args.repair_pops,
        ..ImportOptions::default()
    };
    let imported = import_bvh_file(&args.file, &options)
        .with_context(|| format!("importing {}", args.file.display()))?;
    let (m, r) = (&imported.motion, &imported.report);
    println!("file:            {}", args.file.display());
    println!("skeleton family: {}", r.family);
    if r.convention != r.family.name() {
        println!("convention:      {}", r.convention);
    }
    println!("up axis:         {}", r.up_axis);
    println!(
        "units:           {:.6} m per file unit; body height {:.2} m",
        r.metres_per_unit, r.source_height
    );
    println!(
        "frames:          {} in the file{}, {} imported",
        r.source_frames,
        if r.dropped_reference_frame {
            " (frame 0 dropped as a reference pose)"
        } else {
            ""
        },
        m.len()
    );
    println!(
        "rest pose:       {}",
        if r.rest_from_reference_frame {
            "the file's reference frame 0"
        } else {
            "built from the zero pose's bone directions"
        }
    );
    println!(
        "fps:             header {:.3}, source {:.3}, output {:.3}",
        r.header_fps, r.source_fps, r.output_fps
    );
    println!("duration:        {:.2} s", m.duration());
    let first = m.frames()[0].root;
    let last = m.frames()[m.len() - 1].root;
    let net = ((last.x - first.x).powi(2) + (last.z - first.z).powi(2)).sqrt();
    println!(
        "root travel:     {:.2} m along the path, {:.2} m start to end ({:.2} m/s mean)",
        m.root_travel(),
        net,
        m.root_travel() / m.duration().max(1e-9)
    );
    println!("ground lift:     {:+.3} m", r.ground_lift);
    println!("joint mapping:");
    for j in &r.mapping {
        let src = j.source.as_deref().unwrap_or("(none: held at rest)");
        if j.merged.is_empty() {
            println!("  {:<15} <- {src}", j.joint.name());
        } else {
            println!(
                "  {:<15} <- {src} (merged: {})",
                j.joint.name(),
                j.merged.join(", ")
            );
        }
    }
    if !r.dropped.is_empty() {
        println!("dropped:         {}", r.dropped.join(", "));
    }
    for w in &r.warnings {
        println!("warning:         {w}");
    }
    finish(args, m)
}

/// `trj motion FILE.glb`: list the animations, or import one.
fn run_gltf(args: &Args) -> anyhow::Result<()> {
    let anims = GltfAnimations::load(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))?;
    println!("file:            {}", args.file.display());
    let Some(name) = &args.animation else {
        let list = anims.animations();
        if list.is_empty() {
            println!("animations:      none");
            return Ok(());
        }
        println!(
            "animations:      {} (pick one with --animation NAME)",
            list.len()
        );
        for a in list {
            println!(
                "  {:<36} {:>6.2} s  {:>4} keys  moves {} nodes ({} skin joints)",
                a.name,
                a.duration(),
                a.keys,
                a.nodes.len(),
                a.joints.len()
            );
        }
        match ArtistRig::new(&args.file, anims, None) {
            Ok(rig) => println!("joint map:       {}", rig.map.name),
            Err(e) => println!("joint map:       none fits ({e})"),
        }
        return Ok(());
    };
    let rig = ArtistRig::new(&args.file, anims, None)?;
    let a = rig.animation(name)?;
    let options = ClipOptions {
        rate: SampleRate::Fps(args.fps),
        ..ClipOptions::default()
    };
    let clip = rig.motion(a, &options)?;
    let m = &clip.motion;
    let skin = rig.anims.imported.skin.as_ref().context("no skin")?;
    println!(
        "animation:       {} ({} keys)",
        clip.animation.name, clip.animation.keys
    );
    println!("joint map:       {}", rig.map.name);
    println!(
        "body height:     {:.2} m (the stick figure's rest pelvis at the rig's)",
        m.skeleton().height()
    );
    println!(
        "frames:          {} at {:.3} fps, {:.2} s",
        m.len(),
        m.fps(),
        m.duration()
    );
    let first = m.frames()[0].root;
    let last = m.frames()[m.len() - 1].root;
    let net = ((last.x - first.x).powi(2) + (last.z - first.z).powi(2)).sqrt();
    println!(
        "root travel:     {:.2} m along the path, {:.2} m start to end",
        m.root_travel(),
        net
    );
    println!(
        "placement:       turned {:.1} deg, moved by ({:+.3}, {:+.3}, {:+.3}) m",
        clip.turn.to_degrees(),
        clip.shift.x,
        clip.shift.y,
        clip.shift.z
    );
    println!("joint mapping:");
    for j in 0..JOINT_COUNT {
        let src = clip.stick_of[j].map_or("(none: held at rest)", |k| skin.joints[k].name.as_str());
        println!("  {:<15} <- {src}", Joint::ALL[j].name());
    }
    finish(args, m)
}

/// Trim, export and the PNG strip, shared by both formats.
fn finish(args: &Args, m: &Motion) -> anyhow::Result<()> {
    let trimmed;
    let m = match args.trim.as_deref() {
        Some([a, b]) => {
            trimmed = m.trim(*a, *b)?;
            println!(
                "trimmed:         {a:.2} s to {b:.2} s, {} frames",
                trimmed.len()
            );
            &trimmed
        }
        _ => m,
    };
    if let Some(path) = &args.export {
        export::write_bvh(m, path)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.png {
        let png = render_strip(m, args.snapshots.clamp(1, 64))?;
        std::fs::write(path, png).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

const CELL_W: u32 = 180;
const CELL_H: u32 = 240;

/// A strip of `count` snapshots: front view (looking at the figure's face, its left on the
/// image's right) in the top row, side view (from its right, facing right) below. Each
/// snapshot is centred on the pelvis horizontally; heights are true, with the ground drawn.
fn render_strip(m: &Motion, count: usize) -> anyhow::Result<Vec<u8>> {
    let mut pix =
        Pixmap::new(CELL_W * count as u32, CELL_H * 2).context("cannot allocate the PNG strip")?;
    pix.fill(Color::from_rgba8(250, 250, 247, 255));
    let height = m.skeleton().height();
    let scale = (CELL_H as f64 - 30.0) / (height * 1.25);
    for k in 0..count {
        let i = if count == 1 {
            0
        } else {
            k * (m.len() - 1) / (count - 1)
        };
        let pose = m.pose(i);
        let pelvis = pose.positions[0];
        for (row, axis) in [(0u32, DVec3::X), (1u32, DVec3::Z)] {
            let ox = k as f64 * CELL_W as f64 + CELL_W as f64 / 2.0;
            let ground = (row + 1) as f64 * CELL_H as f64 - 14.0;
            let to_px = |p: DVec3| -> (f32, f32) {
                let h = (p - pelvis).dot(axis);
                ((ox + h * scale) as f32, (ground - p.y * scale) as f32)
            };
            // Cell background and ground line.
            let mut bg = Paint::default();
            bg.set_color_rgba8(
                if row == 0 { 240 } else { 232 },
                if row == 0 { 243 } else { 240 },
                248,
                255,
            );
            if let Some(rect) = Rect::from_xywh(
                k as f32 * CELL_W as f32 + 2.0,
                row as f32 * CELL_H as f32 + 2.0,
                CELL_W as f32 - 4.0,
                CELL_H as f32 - 4.0,
            ) {
                pix.fill_rect(rect, &bg, Transform::identity(), None);
            }
            line(
                &mut pix,
                (k as f32 * CELL_W as f32 + 8.0, ground as f32),
                ((k + 1) as f32 * CELL_W as f32 - 8.0, ground as f32),
                Color::from_rgba8(120, 110, 100, 255),
                2.0,
            );
            // Time marker: a bar whose length is the clip fraction.
            let frac = i as f32 / (m.len().max(2) - 1) as f32;
            line(
                &mut pix,
                (
                    k as f32 * CELL_W as f32 + 8.0,
                    row as f32 * CELL_H as f32 + 10.0,
                ),
                (
                    k as f32 * CELL_W as f32 + 8.0 + frac * (CELL_W as f32 - 16.0),
                    row as f32 * CELL_H as f32 + 10.0,
                ),
                Color::from_rgba8(160, 160, 170, 255),
                3.0,
            );
            // Bones, far side first so the near side is on top.
            let mut order: Vec<usize> = (1..JOINT_COUNT).collect();
            order.sort_by_key(|&j| side(j) * if row == 0 { 1 } else { -1 });
            for j in order {
                let p = PARENTS[j].unwrap_or(0);
                line(
                    &mut pix,
                    to_px(pose.positions[p]),
                    to_px(pose.positions[j]),
                    bone_color(j),
                    4.0,
                );
            }
            for leaf in [
                Joint::Head,
                Joint::LeftWrist,
                Joint::RightWrist,
                Joint::LeftFoot,
                Joint::RightFoot,
            ] {
                line(
                    &mut pix,
                    to_px(pose.positions[leaf.index()]),
                    to_px(pose.end_point(m.skeleton(), leaf)),
                    bone_color(leaf.index()),
                    if leaf == Joint::Head { 9.0 } else { 4.0 },
                );
            }
        }
    }
    pix.encode_png().context("encoding the PNG")
}

/// -1 for right-side joints, +1 for left-side ones, 0 on the midline.
fn side(j: usize) -> i32 {
    let name = trj::motion::JOINT_NAMES[j];
    if name.starts_with("left") {
        1
    } else if name.starts_with("right") {
        -1
    } else {
        0
    }
}

fn bone_color(j: usize) -> Color {
    match side(j) {
        1 => Color::from_rgba8(40, 90, 200, 255),
        -1 => Color::from_rgba8(210, 60, 50, 255),
        _ => Color::from_rgba8(60, 60, 60, 255),
    }
}

fn line(pix: &mut Pixmap, a: (f32, f32), b: (f32, f32), color: Color, width: f32) {
    let mut pb = PathBuilder::new();
    pb.move_to(a.0, a.1);
    pb.line_to(b.0, b.1);
    let Some(path) = pb.finish() else { return };
    let mut paint = Paint::default();
    paint.set_color(color);
    paint.anti_alias = true;
    let stroke = Stroke {
        width,
        line_cap: LineCap::Round,
        ..Stroke::default()
    };
    pix.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
}
