//! `--screenshot OUT.png`: render until every character is ready and every render pipeline
//! is compiled, then a few frames more, save the window and exit. A capture that comes out
//! blank (a pipeline still missing) is retaken rather than saved.

use crate::import::Imports;
use crate::scene::Character;
use bevy::prelude::*;
use bevy::render::render_resource::PipelineCache;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::render::{Render, RenderApp, RenderSystems};
use bevy_trj::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Pipelines the render world is still compiling, shared with the main world.
#[derive(Resource, Clone, Default)]
pub struct PipelinesPending(pub Arc<AtomicUsize>);

/// The screenshot to take.
#[derive(Resource)]
pub struct ScreenshotPlan {
    /// Where to save it.
    pub path: PathBuf,
    /// Frames to render once everything is ready.
    pub after_frames: u32,
    /// Give up after this long.
    pub timeout: f64,
    started: Instant,
    ready_frames: u32,
    phase: Phase,
    retakes: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Waiting,
    Capturing,
    Saved,
    Failed,
}

impl ScreenshotPlan {
    /// A plan to save `path` after `after_frames` ready frames.
    pub fn new(path: PathBuf, after_frames: u32, timeout: f64) -> Self {
        Self {
            path,
            after_frames,
            timeout,
            started: Instant::now(),
            ready_frames: 0,
            phase: Phase::Waiting,
            retakes: 0,
        }
    }
}

/// Adds the screenshot mode.
pub fn add_screenshot_mode(app: &mut App, plan: ScreenshotPlan) {
    let pending = PipelinesPending::default();
    app.insert_resource(plan)
        .insert_resource(pending.clone())
        .add_systems(Last, drive_screenshot);
    if let Some(render) = app.get_sub_app_mut(RenderApp) {
        render.insert_resource(pending).add_systems(
            Render,
            count_pending_pipelines.in_set(RenderSystems::Cleanup),
        );
    }
}

fn count_pending_pipelines(cache: Res<PipelineCache>, pending: Res<PipelinesPending>) {
    pending
        .0
        .store(cache.waiting_pipelines().count(), Ordering::Relaxed);
}

/// Whether the scene is complete: imports read, every character prepared (or failed) with
/// its current frame computed, no pipeline compiling, no asset loading.
fn scene_ready(
    imports: &Imports,
    characters: &Query<(Entity, &Character, Option<&AnimatorStatus>)>,
    stats: &TemporalJacobianStats,
    pending: &PipelinesPending,
) -> bool {
    imports.idle()
        && pending.0.load(Ordering::Relaxed) == 0
        && characters.iter().all(|(entity, c, status)| {
            c.gltf.is_none()
                && match status {
                    Some(AnimatorStatus::Ready) => stats
                        .characters
                        .get(&entity)
                        .is_some_and(|s| s.frames_buffered > 0 || s.source_frame > 0),
                    Some(AnimatorStatus::Failed(_)) => true,
                    _ => false,
                }
        })
}

/// Counts ready frames, asks for the capture, and exits when it is saved (or on timeout).
fn drive_screenshot(
    mut commands: Commands,
    mut plan: ResMut<ScreenshotPlan>,
    imports: Res<Imports>,
    characters: Query<(Entity, &Character, Option<&AnimatorStatus>)>,
    stats: Res<TemporalJacobianStats>,
    pending: Res<PipelinesPending>,
    mut exit: MessageWriter<AppExit>,
) {
    match plan.phase {
        Phase::Saved => {
            exit.write(AppExit::Success);
            return;
        }
        Phase::Failed => {
            exit.write(AppExit::error());
            return;
        }
        Phase::Capturing => return,
        Phase::Waiting => {}
    }
    if plan.started.elapsed().as_secs_f64() > plan.timeout {
        let states: Vec<String> = characters
            .iter()
            .map(|(_, c, s)| format!("{}: {:?}", c.label, s.cloned().unwrap_or_default()))
            .collect();
        error!(
            "screenshot: gave up after {:.0} s (imports running: {}, pipelines compiling: {}, characters: {})",
            plan.timeout,
            imports.jobs.len(),
            pending.0.load(Ordering::Relaxed),
            states.join(", ")
        );
        exit.write(AppExit::error());
        return;
    }
    if !scene_ready(&imports, &characters, &stats, &pending) {
        plan.ready_frames = 0;
        return;
    }
    plan.ready_frames += 1;
    if plan.ready_frames < plan.after_frames.max(1) {
        return;
    }
    plan.phase = Phase::Capturing;
    commands
        .spawn(Screenshot::primary_window())
        .observe(save_unless_blank);
}

/// Saves the capture, or goes back to waiting when it is blank (nothing drawn yet).
fn save_unless_blank(captured: On<ScreenshotCaptured>, mut plan: ResMut<ScreenshotPlan>) {
    let spread = spread(captured.image.data.as_deref().unwrap_or_default());
    if spread < 4.0 && plan.retakes < 30 {
        plan.retakes += 1;
        warn!("screenshot: the capture is blank (spread {spread:.1}); retaking");
        plan.phase = Phase::Waiting;
        plan.ready_frames = 0;
        return;
    }
    let saved = captured
        .image
        .clone()
        .try_into_dynamic()
        .map_err(|e| e.to_string())
        .and_then(|img| img.to_rgb8().save(&plan.path).map_err(|e| e.to_string()));
    match saved {
        Ok(()) => {
            info!("screenshot: saved {}", plan.path.display());
            plan.phase = Phase::Saved;
        }
        Err(e) => {
            error!("screenshot: cannot save {}: {e}", plan.path.display());
            plan.phase = Phase::Failed;
        }
    }
}

/// Standard deviation of the colour bytes (alpha skipped): near 0 for a blank image.
fn spread(rgba: &[u8]) -> f64 {
    let values = rgba
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .map(f64::from);
    let (mut n, mut sum, mut sq) = (0.0, 0.0, 0.0);
    for v in values {
        n += 1.0;
        sum += v;
        sq += v * v;
    }
    if n == 0.0 {
        return 0.0;
    }
    let mean = sum / n;
    (sq / n - mean * mean).max(0.0).sqrt()
}
