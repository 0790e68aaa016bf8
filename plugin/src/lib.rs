//! Rig-free motion transfer for Bevy with Temporal Residual Jacobians.
//!
//! Add [`TemporalJacobianPlugin`], spawn a [`MotionPlayer`] with a stick-figure clip, and put a
//! [`TemporalJacobianAnimator`] on any mesh entity (or a glTF scene root (`WorldAssetRoot`)): the mesh moves like
//! the clip, with no rig, no skinning weights and no template.
//!
//! ```no_run
//! use bevy::prelude::*;
//! use bevy_trj::prelude::*;
//!
//! fn setup(mut commands: Commands, assets: Res<AssetServer>) {
//!     let source = commands
//!         .spawn(MotionPlayer::new(assets.load("motions/walk/cmu_02_01_walk.bvh")))
//!         .id();
//!     commands.spawn((
//!         WorldAssetRoot(assets.load("avatars/CesiumMan.glb#Scene0")),
//!         TemporalJacobianAnimator::new(source),
//!     ));
//! }
//! ```
//!
//! Without a window (a server, a test), the same plugin runs in a headless app; here a
//! sphere follows a clip of the stick figure standing still, made in code:
//!
//! ```
//! use bevy::mesh::MeshPlugin;
//! use bevy::prelude::*;
//! use bevy_trj::prelude::*;
//! use trj::motion::{Motion, Skeleton};
//!
//! let mut app = App::new();
//! app.add_plugins((
//!     MinimalPlugins,
//!     AssetPlugin::default(),
//!     TransformPlugin,
//!     MeshPlugin,
//!     TemporalJacobianPlugin::default(),
//! ));
//! let motion = Motion::rest(Skeleton::canonical(), 30.0, 64)?;
//! let clip = app.world_mut().resource_mut::<Assets<MotionClip>>().add(MotionClip::from_motion(motion));
//! let player = app.world_mut().spawn(MotionPlayer::new(clip)).id();
//! let sphere = bevy_trj::mesh_from_trimesh(&trj::mesh::shapes::icosphere(2, 0.5));
//! let mesh = app.world_mut().resource_mut::<Assets<Mesh>>().add(sphere);
//! let character = app
//!     .world_mut()
//!     .spawn((Mesh3d(mesh), TemporalJacobianAnimator::new(player)))
//!     .id();
//! // Preparation runs on a worker thread; the app ticks on meanwhile.
//! let start = std::time::Instant::now();
//! while app.world().get::<AnimatorStatus>(character) != Some(&AnimatorStatus::Ready) {
//!     assert!(start.elapsed().as_secs() < 120, "still preparing");
//!     app.update();
//!     std::thread::sleep(std::time::Duration::from_millis(10));
//! }
//! # Ok::<(), trj::motion::MotionError>(())
//! ```
//!
//! Each character is prepared on a worker thread (weld, differential operators, Poisson
//! factorisation, shape features) while its rest pose shows. Then workers compute windows
//! of 32 motion frames ahead of the playhead, one character's windows in order and
//! different characters in parallel, and every tick the main thread copies the frame at the
//! playhead into the vertex buffer. Nothing on the main thread waits for a worker; a
//! character whose inference falls behind holds its pose (see [`TemporalJacobianStats`]).
//! A character that fails (a mesh that cannot be prepared, a worker panic, non-finite
//! output) stops in its last good pose and sends [`AnimatorFailed`]; the others go on.

mod animator;
mod assets;
mod gather;
mod live;
mod player;
mod worker;

pub use animator::{
    AnimatorFailed, AnimatorReady, AnimatorStatus, CharacterStats, MotionSwitched,
    TemporalJacobianAnimator, TemporalJacobianStats,
};
pub use assets::{
    BvhLoader, DEFAULT_WEIGHTS, GltfMotions, GltfMotionsLoader, MotionClip, TrjAssetError,
    TrjWeights, TrjWeightsLoader,
};
pub use gather::mesh_from_trimesh;
pub use live::{LiveSkeleton, LiveSkeletonStatus};
pub use player::{MotionPlayer, RootMotion, stick_figure_pose, timeline_frame};
pub use trj::motion::{RestEstimate, RestPose};
pub use worker::FrameData;

/// Everything a game needs, for `use bevy_trj::prelude::*`.
pub mod prelude {
    pub use crate::{
        AnimatorFailed, AnimatorReady, AnimatorStatus, DEFAULT_WEIGHTS, GltfMotions, LiveSkeleton,
        LiveSkeletonStatus, MotionClip, MotionPlayer, MotionSwitched, RestEstimate, RestPose,
        RootMotion, TemporalJacobianAnimator, TemporalJacobianPlugin, TemporalJacobianStats,
        TemporalJacobianSystems, TrjWeights,
    };
}

use bevy::prelude::*;

/// The stages of the plugin, in this order in `PostUpdate` (so what your `Update` systems
/// did to players and animators is seen in the same tick). Order your systems around them.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TemporalJacobianSystems {
    /// Advance every [`MotionPlayer`] and read every [`LiveSkeleton`].
    Play,
    /// Gather new characters' meshes and send them to be prepared.
    Prepare,
    /// Take finished preparations and windows back from the workers.
    Collect,
    /// Notice motion switches and queue the next windows.
    Dispatch,
    /// Copy the frame at the playhead into the meshes.
    Upload,
}

/// Adds rig-free animation with Temporal Residual Jacobians.
#[derive(Debug, Clone)]
pub struct TemporalJacobianPlugin {
    /// Worker threads for preparation and inference (default: one per core). They run below
    /// the game's threads, so they take only the time the game leaves.
    pub worker_threads: usize,
    /// Motion frames computed ahead of the playhead (default two windows, 64).
    pub frames_ahead: usize,
    /// Characters with more faces than this are animated through a decimated proxy of about
    /// this many faces, whose motion a wrap deformer carries to every vertex (default 5,000;
    /// inference cost grows with the faces the networks see).
    pub face_budget: usize,
}

impl Default for TemporalJacobianPlugin {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self {
            worker_threads: cores.max(1),
            frames_ahead: 64,
            face_budget: DEFAULT_FACE_BUDGET,
        }
    }
}

/// The plugin's settings, as a resource.
#[derive(Resource, Debug, Clone)]
pub struct TemporalJacobianSettings {
    /// Worker threads.
    pub worker_threads: usize,
    /// Motion frames computed ahead of the playhead.
    pub frames_ahead: usize,
    /// Faces above which characters are animated through a proxy (read when a character
    /// is prepared).
    pub face_budget: usize,
}

/// The default [`TemporalJacobianPlugin::face_budget`].
pub const DEFAULT_FACE_BUDGET: usize = 5_000;

#[derive(Resource, Default)]
struct TickStart(Option<std::time::Instant>);

fn start_tick(mut start: ResMut<TickStart>) {
    start.0 = Some(std::time::Instant::now());
}

fn end_tick(start: Res<TickStart>, mut stats: ResMut<TemporalJacobianStats>) {
    stats.main_thread = start.0.map(|t| t.elapsed()).unwrap_or_default();
}

impl Plugin for TemporalJacobianPlugin {
    fn build(&self, app: &mut App) {
        let pool = worker::WorkerPool::new(self.worker_threads)
            .expect("the operating system refused to start the TRJ worker threads");
        app.init_asset::<TrjWeights>()
            .init_asset::<MotionClip>()
            .init_asset::<GltfMotions>()
            .init_asset_loader::<GltfMotionsLoader>()
            .init_asset_loader::<TrjWeightsLoader>()
            .init_asset_loader::<BvhLoader>()
            .register_type::<TemporalJacobianAnimator>()
            .register_type::<AnimatorStatus>()
            .register_type::<MotionPlayer>()
            .register_type::<LiveSkeleton>()
            .register_type::<LiveSkeletonStatus>()
            .add_message::<AnimatorReady>()
            .add_message::<AnimatorFailed>()
            .add_message::<MotionSwitched>()
            .insert_resource(animator::Workers(pool))
            .insert_resource(TemporalJacobianSettings {
                worker_threads: self.worker_threads,
                frames_ahead: self.frames_ahead.max(1),
                face_budget: self.face_budget.max(4),
            })
            .init_resource::<TemporalJacobianStats>()
            .init_resource::<TickStart>()
            .configure_sets(
                PostUpdate,
                (
                    TemporalJacobianSystems::Play,
                    TemporalJacobianSystems::Prepare,
                    TemporalJacobianSystems::Collect,
                    TemporalJacobianSystems::Dispatch,
                    TemporalJacobianSystems::Upload,
                )
                    .chain()
                    .before(bevy::camera::visibility::VisibilitySystems::CalculateBounds),
            )
            .add_systems(
                PostUpdate,
                (
                    (
                        start_tick,
                        player::advance_players,
                        live::forget_skeletons,
                        live::find_skeletons,
                        live::read_skeletons,
                    )
                        .chain()
                        .in_set(TemporalJacobianSystems::Play),
                    (
                        animator::restore_removed,
                        animator::start_characters,
                        animator::prepare_characters,
                    )
                        .chain()
                        .in_set(TemporalJacobianSystems::Prepare),
                    animator::collect_results.in_set(TemporalJacobianSystems::Collect),
                    animator::dispatch_windows.in_set(TemporalJacobianSystems::Dispatch),
                    (animator::upload_frames, animator::publish_stats, end_tick)
                        .chain()
                        .in_set(TemporalJacobianSystems::Upload),
                ),
            );
        app.world_mut()
            .resource_mut::<Assets<TrjWeights>>()
            .insert(DEFAULT_WEIGHTS.id(), TrjWeights::shipped())
            .expect("UUID asset ids always insert");
    }
}

#[cfg(test)]
mod tests {
    use super::prelude::*;
    use super::{animator::Workers, mesh_from_trimesh, worker::Job};
    use bevy::mesh::{MeshPlugin, VertexAttributeValues};
    use bevy::prelude::*;
    use bevy::time::TimeUpdateStrategy;
    use glam::DVec3;
    use std::time::Duration;

    fn positions(app: &App, entity: Entity) -> Vec<[f32; 3]> {
        let handle = app.world().get::<Mesh3d>(entity).unwrap().0.clone();
        let mesh = app.world().resource::<Assets<Mesh>>().get(&handle).unwrap();
        match mesh.attribute(Mesh::ATTRIBUTE_POSITION).unwrap() {
            VertexAttributeValues::Float32x3(v) => v.clone(),
            _ => unreachable!(),
        }
    }

    fn stats(app: &App, entity: Entity) -> super::CharacterStats {
        app.world()
            .resource::<TemporalJacobianStats>()
            .characters
            .get(&entity)
            .cloned()
            .unwrap_or_default()
    }

    /// Ticks until `done`, letting the worker run between ticks; `None` if it never is (a
    /// guard against hanging, not a measure of speed).
    fn tick_until(app: &mut App, mut done: impl FnMut(&App) -> bool) -> Option<()> {
        for _ in 0..60_000 {
            if done(app) {
                return Some(());
            }
            app.update();
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    /// A headless app with one worker that ticks a thirtieth of a second of motion, and a
    /// paused player of the walk clip: with the player paused the frames ahead are all
    /// computed and none is in flight, so a test can hold the worker at a known point.
    fn one_worker_app(frames_ahead: usize) -> (App, Entity) {
        let mut app = App::new();
        app.add_plugins((
            MinimalPlugins,
            AssetPlugin::default(),
            TransformPlugin,
            MeshPlugin,
            TemporalJacobianPlugin {
                worker_threads: 1,
                frames_ahead,
                ..default()
            },
        ))
        .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(
            1.0 / 30.0,
        )));
        let bvh = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../assets/motions/walk/cmu_02_01_walk.bvh"
        );
        let clip = MotionClip::from_bvh(&std::fs::read_to_string(bvh).unwrap(), "walk").unwrap();
        let clip = app
            .world_mut()
            .resource_mut::<Assets<MotionClip>>()
            .add(clip);
        let player = app
            .world_mut()
            .spawn(MotionPlayer {
                paused: true,
                ..MotionPlayer::new(clip)
            })
            .id();
        (app, player)
    }

    /// A body-sized ellipsoid of 320 faces, `width` half-wide.
    fn body(width: f64) -> trj::mesh::TriMesh {
        let mut body = trj::mesh::shapes::icosphere(2, 1.0);
        for p in &mut body.positions {
            *p = DVec3::new(p.x * width, p.y * 0.85 + 0.85, p.z * 0.15);
        }
        body
    }

    /// The main thread never waits for a worker, shown without a clock: the only worker is
    /// held on a gate the test keeps shut while the app ticks through ten seconds of motion.
    /// A tick that waited for it would never return (the watchdog that opens the gate after
    /// two minutes would be caught having done so). The character plays what was computed,
    /// then holds its last pose (counted as stalls), and moves again once the gate opens.
    #[test]
    fn a_held_worker_never_holds_up_the_main_thread() {
        let (mut app, player) = one_worker_app(64);
        let mesh = app
            .world_mut()
            .resource_mut::<Assets<Mesh>>()
            .add(mesh_from_trimesh(&body(0.25)));
        let character = app
            .world_mut()
            .spawn((Mesh3d(mesh), TemporalJacobianAnimator::new(player)))
            .id();
        tick_until(&mut app, |app| {
            let s = stats(app, character);
            s.status == AnimatorStatus::Ready && s.frames_buffered >= 64 && s.windows_computed >= 2
        })
        .expect("the character is ready with its frames ahead");

        // The gate, and a watchdog that opens it if the test is stuck.
        let (open, gate) = crossbeam_channel::bounded::<()>(1);
        app.world().resource::<Workers>().0.submit(Job::Hold(gate));
        let (done, finished) = crossbeam_channel::bounded::<()>(1);
        let watchdog = {
            let open = open.clone();
            std::thread::spawn(move || {
                let stuck = finished.recv_timeout(Duration::from_secs(120)).is_err();
                if stuck {
                    let _ = open.send(());
                }
                stuck
            })
        };
        app.world_mut()
            .get_mut::<MotionPlayer>(player)
            .unwrap()
            .paused = false;
        let stalls_before = stats(&app, character).stalls;
        let computed = stats(&app, character).windows_computed;
        // The 64 frames ahead are left to play: after 300 ticks the character has held still
        // for the last 200 at least.
        let mut previous = positions(&app, character);
        let mut last_move = 0;
        for tick in 1..=300 {
            app.update();
            let now = positions(&app, character);
            if now != previous {
                last_move = tick;
            }
            previous = now;
        }
        done.send(()).unwrap();
        assert!(
            !watchdog.join().unwrap(),
            "a tick waited for the held worker"
        );
        let s = stats(&app, character);
        assert!(
            last_move > 0,
            "the computed frames play while the worker is held"
        );
        assert!(
            last_move <= 100,
            "the character moved at tick {last_move} of 300"
        );
        assert!(
            s.stalls > stalls_before,
            "running out of frames is a stall: {s:?}"
        );

        // Open the gate: windows come again, and the character moves on.
        open.send(()).unwrap();
        let held = positions(&app, character);
        tick_until(&mut app, |app| {
            stats(app, character).windows_computed > computed + 1
                && positions(app, character) != held
        })
        .expect("the character moves again once the worker is free");
    }
    /// An animator removed while its window is in flight loses nothing: the worker is held
    /// so the window is surely still to come back when the animator goes. The entity gets
    /// its own mesh back, untouched, the window that comes back later is dropped, and a
    /// character beside it plays on.
    #[test]
    fn an_animator_removed_mid_window_loses_nothing() {
        let (mut app, player) = one_worker_app(32);
        let spawn = |app: &mut App, width: f64| {
            let mesh = app
                .world_mut()
                .resource_mut::<Assets<Mesh>>()
                .add(mesh_from_trimesh(&body(width)));
            let e = app
                .world_mut()
                .spawn((Mesh3d(mesh.clone()), TemporalJacobianAnimator::new(player)))
                .id();
            (e, mesh)
        };
        let (removed, original) = spawn(&mut app, 0.25);
        let (beside, _) = spawn(&mut app, 0.3);
        let rest = app
            .world()
            .resource::<Assets<Mesh>>()
            .get(&original)
            .unwrap()
            .attribute(Mesh::ATTRIBUTE_POSITION)
            .cloned();
        tick_until(&mut app, |app| {
            [removed, beside].iter().all(|&e| {
                let s = stats(app, e);
                s.status == AnimatorStatus::Ready && s.frames_buffered >= 32
            })
        })
        .expect("both characters are ready with their frames ahead");

        // Hold the worker, and play until the removed character has a window queued.
        let (open, gate) = crossbeam_channel::bounded::<()>(1);
        app.world().resource::<Workers>().0.submit(Job::Hold(gate));
        app.world_mut()
            .get_mut::<MotionPlayer>(player)
            .unwrap()
            .paused = false;
        let computed = stats(&app, removed).windows_computed;
        let mut queued = false;
        for _ in 0..120 {
            app.update();
            let s = stats(&app, removed);
            if s.frames_buffered < 32 && s.windows_computed == computed {
                queued = true;
                break;
            }
        }
        assert!(queued, "the character's next window is in flight");
        app.world_mut()
            .entity_mut(removed)
            .remove::<TemporalJacobianAnimator>();
        app.update();
        open.send(()).unwrap();
        let beside_computed = stats(&app, beside).windows_computed;
        // One worker takes jobs in order, so the character beside has had windows back after
        // the removed one's came back.
        tick_until(&mut app, |app| {
            stats(app, beside).windows_computed >= beside_computed + 2
        })
        .expect("the character beside plays on");
        for _ in 0..10 {
            app.update();
        }
        assert_eq!(app.world().get::<Mesh3d>(removed).unwrap().0, original);
        let now = app
            .world()
            .resource::<Assets<Mesh>>()
            .get(&original)
            .unwrap()
            .attribute(Mesh::ATTRIBUTE_POSITION)
            .cloned();
        assert_eq!(now, rest, "the character's own mesh is untouched");
        let stats = app.world().resource::<TemporalJacobianStats>();
        assert!(!stats.characters.contains_key(&removed));
        assert_eq!(stats.characters[&beside].status, AnimatorStatus::Ready);
    }
}
