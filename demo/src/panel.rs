//! The egui panel: clips by category, playback, view toggles, per-character figures, and
//! importing files (path field, a small file browser, drag and drop).

use crate::import::{ImportRequest, Imports};
use crate::scene::{Character, Library, MainPlayer, ViewOptions};
use bevy::diagnostic::{DiagnosticsStore, FrameTimeDiagnosticsPlugin};
use bevy::prelude::*;
use bevy_egui::{EguiContexts, egui};
use bevy_trj::prelude::*;
use std::path::PathBuf;

/// Logical width the panel takes from the left of the window (0 when hidden).
#[derive(Resource, Default)]
pub struct PanelWidth(pub f32);

/// What the panel remembers between frames.
#[derive(Resource, Default)]
pub struct PanelState {
    /// Whose clip a click switches: everyone's (`None`) or one character's.
    pub target: Option<Entity>,
    /// The path field.
    pub path: String,
    /// The folder the file browser shows, while open.
    pub browsing: Option<PathBuf>,
}

/// The panel's view of one character.
struct Row {
    entity: Entity,
    label: String,
    player: Entity,
    path: PathBuf,
    status: AnimatorStatus,
}

/// Draws the panel and applies what was clicked.
#[allow(clippy::too_many_arguments)]
pub fn draw_panel(
    mut contexts: EguiContexts,
    mut state: ResMut<PanelState>,
    mut width: ResMut<PanelWidth>,
    mut options: ResMut<ViewOptions>,
    library: Res<Library>,
    clips: Res<Assets<MotionClip>>,
    stats: Res<TemporalJacobianStats>,
    diagnostics: Res<DiagnosticsStore>,
    mut imports: ResMut<Imports>,
    mut requests: MessageWriter<ImportRequest>,
    mut main: Query<(Entity, &mut MotionPlayer), With<MainPlayer>>,
    mut players: Query<&mut MotionPlayer, Without<MainPlayer>>,
    characters: Query<(Entity, &Character, Option<&AnimatorStatus>)>,
    mut live: ResMut<crate::live::LiveScene>,
    skeletons: Query<&LiveSkeletonStatus>,
    mut commands: Commands,
) -> Result {
    if !options.panel {
        width.0 = 0.0;
        return Ok(());
    }
    let ctx = contexts.ctx_mut()?;
    let Ok((_, mut main)) = main.single_mut() else {
        return Ok(());
    };
    let mut rows: Vec<Row> = characters
        .iter()
        .map(|(entity, c, status)| Row {
            entity,
            label: c.label.clone(),
            player: c.player,
            path: c.path.clone(),
            status: status.cloned().unwrap_or_default(),
        })
        .collect();
    rows.sort_by_key(|r| {
        characters
            .get(r.entity)
            .map(|(_, c, _)| c.order)
            .unwrap_or(0)
    });
    let mut ui = egui::Ui::new(
        ctx.clone(),
        "viewport".into(),
        egui::UiBuilder::new()
            .layer_id(egui::LayerId::background())
            .max_rect(ctx.viewport_rect()),
    );
    let response = egui::Panel::left("trj_panel")
        .resizable(true)
        .default_size(330.0)
        .show(&mut ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                header(ui, &diagnostics, &stats);
                recent_errors(ui, &mut imports);
                ui.separator();
                motions(ui, &mut state, &library, &rows, &mut main, &mut players);
                ui.separator();
                live_section(ui, &mut live, &skeletons, &stats);
                ui.separator();
                transport(ui, &clips, &mut main, &mut players);
                ui.separator();
                ui.checkbox(&mut options.stick_figure, "Stick figure");
                ui.checkbox(&mut options.characters, "Characters");
                ui.checkbox(&mut options.rest_pose, "Rest pose (behind each)");
                ui.separator();
                character_table(ui, &rows, &stats, &mut commands);
                ui.separator();
                import_section(ui, &mut state, &imports, &mut requests);
            });
        });
    width.0 = response.response.rect.width();
    Ok(())
}

/// The live scene: follow a rigged character that Bevy's AnimationGraph plays.
fn live_section(
    ui: &mut egui::Ui,
    live: &mut crate::live::LiveScene,
    skeletons: &Query<&LiveSkeletonStatus>,
    stats: &TemporalJacobianStats,
) {
    ui.checkbox(
        &mut live.on,
        "Live: follow a rigged character (AnimationGraph)",
    );
    if let Some(e) = &live.error {
        ui.colored_label(egui::Color32::LIGHT_RED, format!("⚠ {e}"));
    }
    if !live.on {
        return;
    }
    ui.horizontal_wrapped(|ui| {
        for (i, (label, _, _)) in crate::live::LIVE_CLIPS.iter().enumerate() {
            let text = format!("{} {label}", i + 1);
            if ui.selectable_label(live.current == i, text).clicked() {
                live.requested = Some(i);
            }
        }
    });
    let status = live
        .rig
        .and_then(|r| skeletons.get(r).ok())
        .cloned()
        .unwrap_or_default();
    let latency = stats
        .characters
        .values()
        .map(|s| s.source_latency)
        .max()
        .unwrap_or_default();
    ui.label(match status {
        LiveSkeletonStatus::Following(map) => format!(
            "rig read as {map}; newest pose on screen {:.0} ms after it was read",
            latency.as_secs_f64() * 1e3
        ),
        LiveSkeletonStatus::Searching => "loading the rig…".to_string(),
        LiveSkeletonStatus::Failed(e) => format!("the rig cannot be read: {e}"),
    });
}

fn header(ui: &mut egui::Ui, diagnostics: &DiagnosticsStore, stats: &TemporalJacobianStats) {
    ui.heading("Temporal Residual Jacobians");
    ui.label("Stick-figure clips drive unrigged characters: no rig, no skinning weights.");
    let fps = diagnostics
        .get(&FrameTimeDiagnosticsPlugin::FPS)
        .and_then(|d| d.smoothed())
        .unwrap_or(0.0);
    ui.label(format!(
        "{fps:.0} fps · plugin {:.2} ms/frame · {} windows computed",
        stats.main_thread.as_secs_f64() * 1e3,
        stats.windows_computed
    ));
}

/// The newest failures, at the top where they are seen (the full log is under Import).
fn recent_errors(ui: &mut egui::Ui, imports: &mut Imports) {
    let errors: Vec<String> = imports
        .log
        .iter()
        .filter(|l| l.error && !l.dismissed)
        .rev()
        .take(3)
        .map(|l| l.text.clone())
        .collect();
    if errors.is_empty() {
        return;
    }
    for text in &errors {
        ui.colored_label(egui::Color32::LIGHT_RED, format!("⚠ {text}"));
    }
    if ui.small_button("dismiss").clicked() {
        for line in &mut imports.log {
            line.dismissed = true;
        }
    }
}

fn motions(
    ui: &mut egui::Ui,
    state: &mut PanelState,
    library: &Library,
    rows: &[Row],
    main: &mut MotionPlayer,
    players: &mut Query<&mut MotionPlayer, Without<MainPlayer>>,
) {
    ui.strong("Motions");
    if state
        .target
        .is_some_and(|t| !rows.iter().any(|r| r.entity == t))
    {
        state.target = None;
    }
    let name_of = |t: Option<Entity>| {
        t.and_then(|t| rows.iter().find(|r| r.entity == t))
            .map_or("all characters".to_string(), |r| r.label.clone())
    };
    egui::ComboBox::from_label("switches")
        .selected_text(name_of(state.target))
        .show_ui(ui, |ui| {
            ui.selectable_value(&mut state.target, None, "all characters");
            for row in rows {
                ui.selectable_value(&mut state.target, Some(row.entity), row.label.as_str());
            }
        });
    let current = match state
        .target
        .and_then(|t| rows.iter().find(|r| r.entity == t))
    {
        Some(row) => players.get(row.player).map(|p| p.clip.id()).ok(),
        None => Some(main.clip.id()),
    };
    let mut chosen = None;
    let mut categories: Vec<&str> = library.clips.iter().map(|c| c.category.as_str()).collect();
    categories.dedup();
    for category in categories {
        egui::CollapsingHeader::new(category)
            .default_open(true)
            .show(ui, |ui| {
                ui.horizontal_wrapped(|ui| {
                    for clip in library.clips.iter().filter(|c| c.category == category) {
                        let selected = current == Some(clip.handle.id());
                        if ui.selectable_label(selected, clip.name.as_str()).clicked() {
                            chosen = Some(clip.handle.clone());
                        }
                    }
                });
            });
    }
    let Some(clip) = chosen else {
        return;
    };
    match state
        .target
        .and_then(|t| rows.iter().find(|r| r.entity == t))
    {
        Some(row) => {
            if let Ok(mut p) = players.get_mut(row.player) {
                p.switch(clip);
            }
        }
        None => {
            main.switch(clip.clone());
            for mut p in players.iter_mut() {
                p.switch(clip.clone());
            }
        }
    }
}

fn transport(
    ui: &mut egui::Ui,
    clips: &Assets<MotionClip>,
    main: &mut MotionPlayer,
    players: &mut Query<&mut MotionPlayer, Without<MainPlayer>>,
) {
    let before = (main.paused, main.speed, main.looping, main.time);
    ui.horizontal(|ui| {
        let label = if main.paused { "▶ Play" } else { "⏸ Pause" };
        if ui.button(label).clicked() {
            main.paused = !main.paused;
        }
        ui.checkbox(&mut main.looping, "Loop");
    });
    ui.add(egui::Slider::new(&mut main.speed, 0.0..=2.0).text("speed"));
    if let Some(clip) = clips.get(&main.clip) {
        let motion = clip.timeline(main.looping);
        let duration = motion.duration();
        let mut t = main.clip_time(motion);
        if ui
            .add(
                egui::Slider::new(&mut t, 0.0..=duration)
                    .text("s")
                    .fixed_decimals(2),
            )
            .changed()
        {
            main.time = t;
        }
    }
    // Every character's player follows the transport, so all stay on the same beat.
    if before != (main.paused, main.speed, main.looping, main.time) {
        for mut p in players.iter_mut() {
            p.paused = main.paused;
            p.speed = main.speed;
            p.looping = main.looping;
            if before.3 != main.time {
                p.time = main.time;
            }
        }
    }
}

fn status_text(status: &AnimatorStatus) -> (String, egui::Color32) {
    match status {
        AnimatorStatus::Waiting => ("loading".into(), egui::Color32::LIGHT_BLUE),
        AnimatorStatus::Preparing => ("preparing".into(), egui::Color32::LIGHT_BLUE),
        AnimatorStatus::Ready => ("ready".into(), egui::Color32::LIGHT_GREEN),
        AnimatorStatus::Held(_) => ("holding".into(), egui::Color32::YELLOW),
        AnimatorStatus::Failed(_) => ("failed".into(), egui::Color32::LIGHT_RED),
    }
}

fn character_table(
    ui: &mut egui::Ui,
    rows: &[Row],
    stats: &TemporalJacobianStats,
    commands: &mut Commands,
) {
    ui.strong("Characters");
    egui::Grid::new("characters").striped(true).show(ui, |ui| {
        for h in ["", "state", "latency", "ahead", "stalls", "faces", ""] {
            ui.label(h);
        }
        ui.end_row();
        for row in rows {
            let s = stats
                .characters
                .get(&row.entity)
                .cloned()
                .unwrap_or_default();
            ui.label(row.label.as_str())
                .on_hover_text(row.path.display().to_string());
            ui.horizontal(|ui| {
                let (text, color) = status_text(&row.status);
                if matches!(
                    row.status,
                    AnimatorStatus::Waiting | AnimatorStatus::Preparing
                ) {
                    ui.spinner();
                }
                ui.colored_label(color, text);
            });
            ui.label(format!(
                "{:.0} ms",
                s.last_window_latency.as_secs_f64() * 1e3
            ));
            ui.label(s.frames_buffered.to_string());
            ui.label(s.stalls.to_string());
            if s.faces == 0 {
                ui.label("-");
            } else if s.surface_faces > s.faces {
                ui.label(format!("{} (proxy {})", s.surface_faces, s.faces))
                    .on_hover_text(
                        "the networks run on a decimated proxy; a wrap deformer moves every vertex",
                    );
            } else {
                ui.label(s.faces.to_string());
            }
            if ui.small_button("✖").on_hover_text("remove").clicked() {
                commands.queue(crate::scene::RemoveCharacter(row.entity));
            }
            ui.end_row();
        }
    });
    for row in rows {
        if let AnimatorStatus::Failed(reason) = &row.status {
            ui.colored_label(egui::Color32::LIGHT_RED, format!("{}: {reason}", row.label));
        }
    }
}

fn import_section(
    ui: &mut egui::Ui,
    state: &mut PanelState,
    imports: &Imports,
    requests: &mut MessageWriter<ImportRequest>,
) {
    ui.strong("Import");
    ui.label("Drop a .glb, .gltf, .obj (avatar) or .bvh (clip) on the window, or:");
    ui.horizontal(|ui| {
        let field = ui.add(egui::TextEdit::singleline(&mut state.path).hint_text("path to a file"));
        let enter = field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
        if (ui.button("Import").clicked() || enter) && !state.path.trim().is_empty() {
            requests.write(ImportRequest(PathBuf::from(state.path.trim())));
        }
        if ui.button("Browse…").clicked() {
            state.browsing = match state.browsing {
                Some(_) => None,
                None => std::env::current_dir().ok(),
            };
        }
    });
    if let Some(dir) = state.browsing.clone() {
        file_browser(ui, state, &dir, requests);
    }
    for job in &imports.jobs {
        ui.horizontal(|ui| {
            ui.spinner();
            let name = job.path.file_name().unwrap_or_default().to_string_lossy();
            ui.label(format!(
                "reading {name} ({:.1} s)",
                job.started.elapsed().as_secs_f32()
            ));
        });
    }
    for line in imports.log.iter().rev().take(8) {
        let color = if line.error {
            egui::Color32::LIGHT_RED
        } else {
            egui::Color32::GRAY
        };
        ui.colored_label(color, line.text.as_str());
    }
}

/// A folder listing: click a folder to open it, a supported file to import it.
fn file_browser(
    ui: &mut egui::Ui,
    state: &mut PanelState,
    dir: &std::path::Path,
    requests: &mut MessageWriter<ImportRequest>,
) {
    const SUPPORTED: [&str; 4] = ["glb", "gltf", "obj", "bvh"];
    egui::Frame::group(ui.style()).show(ui, |ui| {
        ui.label(dir.display().to_string());
        let mut entries: Vec<(bool, PathBuf)> = match std::fs::read_dir(dir) {
            Ok(read) => read
                .flatten()
                .map(|e| (e.path().is_dir(), e.path()))
                .filter(|(is_dir, p)| {
                    let hidden = p
                        .file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with('.'));
                    let supported = p.extension().is_some_and(|x| {
                        SUPPORTED.contains(&x.to_string_lossy().to_lowercase().as_str())
                    });
                    !hidden && (*is_dir || supported)
                })
                .collect(),
            Err(e) => {
                ui.colored_label(
                    egui::Color32::LIGHT_RED,
                    format!("cannot list the folder: {e}"),
                );
                Vec::new()
            }
        };
        entries.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
        egui::ScrollArea::vertical()
            .id_salt("browser")
            .max_height(180.0)
            .show(ui, |ui| {
                if let Some(parent) = dir.parent()
                    && ui.selectable_label(false, "📁 ..").clicked()
                {
                    state.browsing = Some(parent.to_path_buf());
                }
                for (is_dir, path) in entries {
                    let name = path
                        .file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned();
                    if is_dir {
                        if ui.selectable_label(false, format!("📁 {name}")).clicked() {
                            state.browsing = Some(path);
                        }
                    } else if ui.selectable_label(false, format!("📄 {name}")).clicked() {
                        requests.write(ImportRequest(path.clone()));
                        state.path = path.display().to_string();
                    }
                }
            });
    });
}
