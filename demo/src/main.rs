//! The live demo: a stick figure plays BVH clips and unrigged characters (a human body,
//! CesiumMan, a fox, a cow, a duck, and whatever you drop on the window) move like it,
//! animated by the `bevy_trj` plugin.
//!
//! `cargo run --release -p trj-demo`; `--help` lists the options (import files, pick a
//! clip, seek, take a screenshot and exit). `--live` starts in the live scene: the
//! characters follow a rigged character that Bevy's AnimationGraph plays, keys 1-4 switching
//! its clip.

mod cli;
mod import;
mod live;
mod panel;
mod scene;
mod screenshot;

use bevy::diagnostic::FrameTimeDiagnosticsPlugin;
use bevy::prelude::*;
use bevy::window::{PresentMode, WindowResolution};
use bevy::winit::{UpdateMode, WinitSettings};
use bevy_egui::{EguiPlugin, EguiPrimaryContextPass, input::egui_wants_any_pointer_input};
use bevy_trj::prelude::*;
use clap::Parser;

// candle allocates every intermediate tensor; glibc hands large blocks back to the system and
// faults them in again on every window, which mimalloc avoids (about 1.3x per window, see
// BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> AppExit {
    let cli = cli::Cli::parse();
    let assets = cli.assets_dir();
    let mut app = App::new();
    // Before the AssetPlugin: the source for files outside the assets folder.
    import::register_file_source(&mut app);
    app.add_plugins(
        DefaultPlugins
            .set(AssetPlugin {
                file_path: assets.to_string_lossy().into_owned(),
                ..default()
            })
            .set(WindowPlugin {
                primary_window: Some(Window {
                    title: "TRJ: rig-free motion transfer".into(),
                    resolution: WindowResolution::new(cli.window.0, cli.window.1)
                        .with_scale_factor_override(1.0),
                    present_mode: PresentMode::AutoVsync,
                    ..default()
                }),
                ..default()
            }),
    )
    .add_plugins((
        EguiPlugin::default(),
        FrameTimeDiagnosticsPlugin::default(),
        TemporalJacobianPlugin::default(),
    ))
    // Animation runs whether or not the window has focus (and under Xvfb it never does).
    .insert_resource(WinitSettings {
        focused_mode: UpdateMode::Continuous,
        unfocused_mode: UpdateMode::Continuous,
    })
    .insert_resource(ClearColor(Color::srgb(0.55, 0.68, 0.82)))
    .insert_resource(scene::ViewOptions {
        stick_figure: !cli.hide_stick_figure,
        characters: !cli.hide_characters,
        rest_pose: cli.show_rest_pose,
        panel: !cli.hide_panel,
    })
    .insert_resource(live::LiveScene::new(cli.live.as_deref()))
    .init_resource::<scene::Library>()
    .init_resource::<import::Imports>()
    .init_resource::<panel::PanelState>()
    .init_resource::<panel::PanelWidth>()
    .add_message::<import::ImportRequest>()
    .add_message::<import::ImportFinished>()
    .add_systems(Startup, (scene::spawn_stage, scene::load_library))
    .add_systems(
        Update,
        (
            (
                import::start_imports,
                import::finish_imports,
                scene::take_imports,
            )
                .chain(),
            scene::watch_gltf_loads,
            (
                scene::layout_row,
                scene::sync_rest_ghosts,
                scene::apply_visibility,
            )
                .chain(),
            scene::fit_viewport,
            scene::orbit_camera.run_if(not(egui_wants_any_pointer_input)),
            scene::draw_stick_figure,
            (
                live::spawn_rig,
                live::start_rig,
                live::switch_rig_clip,
                live::follow_rig,
            )
                .chain(),
        ),
    )
    .add_systems(EguiPrimaryContextPass, panel::draw_panel);
    if let Some(path) = &cli.screenshot {
        screenshot::add_screenshot_mode(
            &mut app,
            screenshot::ScreenshotPlan::new(path.clone(), cli.after_frames, cli.screenshot_timeout),
        );
    }
    app.insert_resource(cli);
    app.run()
}
