//! PNG contact sheets: a grid of bodies at rest and a strip of frames of a sequence with the
//! stick figure overlaid.
//!
//! A small orthographic rasteriser: the view turns the body about the vertical, faces are
//! back-face culled, sorted far to near (painter's algorithm, enough for one closed body)
//! and filled flat-shaded at twice the output size, then downsampled so edges are smooth
//! without anti-aliasing seams between triangles.

use std::path::Path;

use glam::{DQuat, DVec3};
use tiny_skia::{
    Color, FillRule, FilterQuality, Paint, PathBuilder, Pixmap, PixmapPaint, Stroke, Transform,
};

use super::SynthError;
use super::body::Body;
use super::sequence::Sequence;
use crate::motion::skeleton::PARENTS;

/// Supersampling factor of the rasteriser.
const SUPER: f32 = 2.0;

/// How a cell of a sheet looks at the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Turn about the vertical, radians (0 looks at the body's front).
    pub yaw: f64,
    /// Pixels per metre.
    pub scale: f64,
    /// Cell width and height, pixels.
    pub cell: (u32, u32),
}

impl Default for View {
    fn default() -> Self {
        View {
            yaw: 0.6,
            scale: 130.0,
            cell: (270, 270),
        }
    }
}

fn pixmap(width: u32, height: u32) -> Result<Pixmap, SynthError> {
    Pixmap::new(width.max(1), height.max(1))
        .ok_or_else(|| SynthError::InvalidOption(format!("cannot make a {width} x {height} image")))
}

/// Draws a mesh into a supersampled cell whose origin (ground, centre) is at `anchor`.
fn draw_mesh(
    canvas: &mut Pixmap,
    positions: &[DVec3],
    faces: &[[u32; 3]],
    view: &View,
    anchor: (f32, f32),
    base: [f32; 3],
) {
    let turn = DQuat::from_rotation_y(-view.yaw);
    let s = view.scale * SUPER as f64;
    let projected: Vec<DVec3> = positions.iter().map(|&p| turn * p).collect();
    let light = DVec3::new(-0.35, 0.55, 0.75).normalize();
    let mut order: Vec<(f64, usize)> = faces
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let [a, b, c] = f.map(|k| projected[k as usize]);
            let n = (b - a).cross(c - a);
            (n.z > 0.0).then(|| ((a.z + b.z + c.z) / 3.0, i))
        })
        .collect();
    order.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut paint = Paint {
        anti_alias: false,
        ..Paint::default()
    };
    for (_, i) in order {
        let [a, b, c] = faces[i].map(|k| projected[k as usize]);
        let n = (b - a).cross(c - a).normalize_or_zero();
        let shade = (0.3 + 0.7 * n.dot(light).max(0.0)) as f32;
        paint.set_color(
            Color::from_rgba(base[0] * shade, base[1] * shade, base[2] * shade, 1.0)
                .unwrap_or(Color::BLACK),
        );
        let mut pb = PathBuilder::new();
        let pt = |p: DVec3| (anchor.0 + (p.x * s) as f32, anchor.1 - (p.y * s) as f32);
        let (p0, p1, p2) = (pt(a), pt(b), pt(c));
        pb.move_to(p0.0, p0.1);
        pb.line_to(p1.0, p1.1);
        pb.line_to(p2.0, p2.1);
        pb.close();
        if let Some(path) = pb.finish() {
            canvas.fill_path(
                &path,
                &paint,
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }
}

/// Draws the stick figure (bones and joints) on top.
fn draw_stick(canvas: &mut Pixmap, joints: &[DVec3], view: &View, anchor: (f32, f32)) {
    let turn = DQuat::from_rotation_y(-view.yaw);
    let s = view.scale * SUPER as f64;
    let pt = |p: DVec3| {
        let q = turn * p;
        (anchor.0 + (q.x * s) as f32, anchor.1 - (q.y * s) as f32)
    };
    let mut paint = Paint::default();
    paint.set_color_rgba8(230, 60, 30, 255);
    let stroke = Stroke {
        width: 1.6 * SUPER,
        ..Stroke::default()
    };
    for (j, parent) in PARENTS.iter().enumerate() {
        if let (Some(p), true) = (parent, j < joints.len()) {
            let (a, b) = (pt(joints[*p]), pt(joints[j]));
            let mut pb = PathBuilder::new();
            pb.move_to(a.0, a.1);
            pb.line_to(b.0, b.1);
            if let Some(path) = pb.finish() {
                canvas.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
            }
        }
    }
    paint.set_color_rgba8(255, 220, 40, 255);
    for &j in joints {
        let c = pt(j);
        if let Some(path) = PathBuilder::from_circle(c.0, c.1, 2.0 * SUPER) {
            canvas.fill_path(
                &path,
                &paint,
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }
}

fn draw_ground(canvas: &mut Pixmap, y: f32, x0: f32, x1: f32) {
    let mut paint = Paint::default();
    paint.set_color_rgba8(150, 150, 160, 255);
    let mut pb = PathBuilder::new();
    pb.move_to(x0, y);
    pb.line_to(x1, y);
    if let Some(path) = pb.finish() {
        let stroke = Stroke {
            width: SUPER,
            ..Stroke::default()
        };
        canvas.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
    }
}

/// Downsamples the supersampled canvas onto a white image.
/// Draws the ground of grid cell (`col`, `row`) of supersampled size `size` and returns the
/// cell's anchor (ground, centre) where a body stands.
fn cell(canvas: &mut Pixmap, col: usize, row: usize, size: (f32, f32)) -> (f32, f32) {
    let (col, row, (cw, ch)) = (col as f32, row as f32, size);
    let anchor = (col * cw + cw / 2.0, row * ch + ch - 8.0 * SUPER);
    draw_ground(canvas, anchor.1, col * cw + 6.0, (col + 1.0) * cw - 6.0);
    anchor
}

fn finish(canvas: &Pixmap) -> Result<Pixmap, SynthError> {
    let w = (canvas.width() as f32 / SUPER) as u32;
    let h = (canvas.height() as f32 / SUPER) as u32;
    let mut out = pixmap(w, h)?;
    out.fill(Color::WHITE);
    let paint = PixmapPaint {
        quality: FilterQuality::Bilinear,
        ..PixmapPaint::default()
    };
    out.draw_pixmap(
        0,
        0,
        canvas.as_ref(),
        &paint,
        Transform::from_scale(1.0 / SUPER, 1.0 / SUPER),
        None,
    );
    Ok(out)
}

fn body_color(k: usize) -> [f32; 3] {
    const SKIN: [[f32; 3]; 5] = [
        [0.93, 0.78, 0.66],
        [0.80, 0.62, 0.48],
        [0.62, 0.45, 0.33],
        [0.88, 0.72, 0.58],
        [0.74, 0.56, 0.42],
    ];
    SKIN[k % SKIN.len()]
}

/// A grid of bodies at rest, `columns` per row, all at the same scale.
pub fn bodies_sheet(bodies: &[&Body], columns: usize, view: &View) -> Result<Pixmap, SynthError> {
    let columns = columns.max(1);
    let rows = bodies.len().div_ceil(columns).max(1);
    let (cw, ch) = (view.cell.0 as f32 * SUPER, view.cell.1 as f32 * SUPER);
    let mut canvas = pixmap((cw * columns as f32) as u32, (ch * rows as f32) as u32)?;
    for (k, body) in bodies.iter().enumerate() {
        let anchor = cell(&mut canvas, k % columns, k / columns, (cw, ch));
        let color = if body.variant == super::Variant::Human {
            body_color(k)
        } else {
            [0.55, 0.78, 0.6]
        };
        draw_mesh(
            &mut canvas,
            &body.mesh.positions,
            &body.mesh.triangles,
            view,
            anchor,
            color,
        );
    }
    finish(&canvas)
}

/// A strip of frames of a sequence in the world (orientation and height of the root kept,
/// its horizontal travel removed so every frame stays in its cell), the body's stick figure
/// overlaid.
pub fn sequence_strip(
    sequence: &Sequence,
    frames: &[usize],
    columns: usize,
    view: &View,
) -> Result<Pixmap, SynthError> {
    let columns = columns.max(1);
    let rows = frames.len().div_ceil(columns).max(1);
    let (cw, ch) = (view.cell.0 as f32 * SUPER, view.cell.1 as f32 * SUPER);
    let mut canvas = pixmap((cw * columns as f32) as u32, (ch * rows as f32) as u32)?;
    for (k, &t) in frames.iter().enumerate() {
        if t >= sequence.frames() {
            return Err(SynthError::InvalidOption(format!(
                "frame {t} is past the sequence's {} frames",
                sequence.frames()
            )));
        }
        let anchor = cell(&mut canvas, k % columns, k / columns, (cw, ch));
        let root = sequence.root_transform(t);
        let shift = DVec3::new(root.translation.x, 0.0, root.translation.z);
        let world: Vec<DVec3> = sequence
            .world_positions(t)
            .into_iter()
            .map(|p| p - shift)
            .collect();
        draw_mesh(
            &mut canvas,
            &world,
            &sequence.faces,
            view,
            anchor,
            body_color(0),
        );
        let joints: Vec<DVec3> = sequence
            .frame_joints(t)
            .iter()
            .map(|j| root.apply(DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64)) - shift)
            .collect();
        draw_stick(&mut canvas, &joints, view, anchor);
    }
    finish(&canvas)
}

/// A strip of meshes (one cell each, same faces), e.g. frames of a baked animation; each
/// frame is shifted so its lowest point and horizontal centre sit on the cell's ground.
/// `rows` lists the strips to stack (e.g. ground truth above, prediction below).
pub fn mesh_strip(
    rows: &[(&[Vec<DVec3>], [f32; 3])],
    faces: &[[u32; 3]],
    view: &View,
) -> Result<Pixmap, SynthError> {
    let columns = rows.iter().map(|r| r.0.len()).max().unwrap_or(0).max(1);
    let (cw, ch) = (view.cell.0 as f32 * SUPER, view.cell.1 as f32 * SUPER);
    let mut canvas = pixmap(
        (cw * columns as f32) as u32,
        (ch * rows.len().max(1) as f32) as u32,
    )?;
    for (r, (frames, color)) in rows.iter().enumerate() {
        for (k, frame) in frames.iter().enumerate() {
            let anchor = cell(&mut canvas, k, r, (cw, ch));
            let lo = frame
                .iter()
                .fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p));
            let hi = frame
                .iter()
                .fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
            let shift = DVec3::new((lo.x + hi.x) / 2.0, lo.y, (lo.z + hi.z) / 2.0);
            let placed: Vec<DVec3> = frame.iter().map(|&p| p - shift).collect();
            draw_mesh(&mut canvas, &placed, faces, view, anchor, *color);
        }
    }
    finish(&canvas)
}

/// Writes an image as PNG.
pub fn save_png(image: &Pixmap, path: &Path) -> Result<(), SynthError> {
    image.save_png(path).map_err(|e| SynthError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })
}
