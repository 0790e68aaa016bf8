//! The animator component, its status and statistics, and the systems of each stage:
//! prepare (gather the meshes, prepare them on a worker), collect (take finished work back),
//! dispatch (queue the next window one window ahead of the playhead) and upload (copy the
//! frame at the playhead into the vertex buffers).

use crate::TemporalJacobianSettings;
use crate::assets::{DEFAULT_WEIGHTS, MotionClip, TrjWeights};
use crate::gather::{GatherInput, GatherState, gather, gather_shape};
use crate::live::{LiveFrame, LiveSkeletonStatus, SkeletonReader};
use crate::player::{MotionPlayer, RootMotion, timeline_frame};
use crate::worker::{Character, FrameData, Job, Outcome, WindowRequest, WorkerPool};
use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
use bevy::mesh::{Mesh3d, VertexAttributeValues};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use std::collections::VecDeque;
use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use trj::mesh::{AxisConvention, CANONICAL_HEIGHT, PrepareOptions};
use trj::motion::{RestEstimate, RestPose};

/// Makes the mesh (or every mesh of the glTF scene) on this entity follow a stick-figure
/// motion: add it next to `Mesh3d`, or on a glTF scene root (`WorldAssetRoot`).
#[derive(Component, Reflect, Clone, Debug)]
#[reflect(Component)]
#[require(AnimatorStatus)]
pub struct TemporalJacobianAnimator {
    /// The entity with the [`MotionPlayer`] to follow.
    pub source: Entity,
    /// Trained weights ([`DEFAULT_WEIGHTS`] unless you trained your own).
    pub model: Handle<TrjWeights>,
    /// How much of the clip's root motion the character follows.
    pub root_motion: RootMotion,
    /// Which of the mesh's axes are up and forward (glTF's Y up, +Z forward by default).
    #[reflect(ignore)]
    pub axes: AxisConvention,
    /// Motion frames over which a switch of motion (or a seek) blends from the pose shown.
    pub blend_frames: f32,
    /// The pose the mesh was modelled in. `None` measures it from the mesh's arms
    /// ([`RestPose::estimate`]: the networks then read an A-pose's arms turned back to the
    /// T-pose they were trained in, so the motion's bones end where it puts them; arms it
    /// cannot measure read the mesh as it is, with a warning, and
    /// [`AnimatorReady::rest_estimate`] says so); `Some(RestPose::T_POSE)` reads the mesh
    /// as it is.
    #[reflect(ignore)]
    pub rest_pose: Option<RestPose>,
}

impl TemporalJacobianAnimator {
    /// Follows the player on `source` with the shipped weights.
    pub fn new(source: Entity) -> Self {
        Self {
            source,
            model: DEFAULT_WEIGHTS,
            root_motion: RootMotion::Full,
            axes: AxisConvention::default(),
            blend_frames: 6.0,
            rest_pose: None,
        }
    }
}

/// Where a character is; kept up to date by the plugin.
#[derive(Component, Reflect, Clone, Debug, Default, PartialEq)]
#[reflect(Component, Default)]
pub enum AnimatorStatus {
    /// Waiting for the weights, the meshes or the scene to load.
    #[default]
    Waiting,
    /// Being prepared on a worker (weld, operators, factorisation, features); the rest pose
    /// shows meanwhile.
    Preparing,
    /// Animating.
    Ready,
    /// Holding its last pose because its source cannot be followed now (gone, or a live
    /// skeleton whose rig cannot be read or is still loading); it moves again when the
    /// source can be.
    Held(String),
    /// Stopped; the mesh keeps its last good pose.
    Failed(String),
}

/// Sent when a character has been prepared and starts to move.
#[derive(Message, Clone, Debug)]
pub struct AnimatorReady {
    /// The animator's entity.
    pub entity: Entity,
    /// Vertices of all its meshes.
    pub vertices: usize,
    /// Faces of the surface the model sees (a proxy's, when the character has more faces
    /// than [`TemporalJacobianSettings::face_budget`](crate::TemporalJacobianSettings)).
    pub faces: usize,
    /// Faces of the character's whole welded surface.
    pub surface_faces: usize,
    /// Time the preparation took on its worker.
    pub prepare_time: Duration,
    /// The pose the mesh is taken to be modelled in (measured or as given).
    pub rest_pose: RestPose,
    /// What measuring the mesh's arms found, also when a pose was given:
    /// [`RestEstimate::Unknown`] when it could not tell (the mesh is then read as it is,
    /// unless a pose was given).
    pub rest_estimate: RestEstimate,
}

/// Sent when a character stops for good; the rest of the app carries on.
#[derive(Message, Clone, Debug)]
pub struct AnimatorFailed {
    /// The animator's entity.
    pub entity: Entity,
    /// Why, for people.
    pub reason: String,
}

/// Sent when a character starts over on another motion (a new clip, looping switched, a
/// seek outside what was computed ahead).
#[derive(Message, Clone, Debug)]
pub struct MotionSwitched {
    /// The animator's entity.
    pub entity: Entity,
    /// The clip it now follows.
    pub clip: AssetId<MotionClip>,
}

/// Figures of one character.
#[derive(Clone, Debug, Default)]
pub struct CharacterStats {
    /// Its status.
    pub status: AnimatorStatus,
    /// Vertices of all its meshes.
    pub vertices: usize,
    /// Faces of the surface the model sees (a proxy's, when the character has more faces
    /// than [`TemporalJacobianSettings::face_budget`](crate::TemporalJacobianSettings)).
    pub faces: usize,
    /// Faces of the character's whole welded surface.
    pub surface_faces: usize,
    /// Time its preparation took on a worker.
    pub prepare_time: Duration,
    /// Windows computed and shown (results of a motion left behind are not counted).
    pub windows_computed: u64,
    /// Worker time of the last window.
    pub last_window_compute: Duration,
    /// From queueing the last window to taking its result back.
    pub last_window_latency: Duration,
    /// Mean worker time per window.
    pub mean_window_compute: Duration,
    /// Frames computed ahead of the playhead.
    pub frames_buffered: usize,
    /// Ticks on which the frame at the playhead was not ready, so the last pose was held.
    pub stalls: u64,
    /// Times the character fell so far behind that it jumped to the playhead.
    pub skips: u64,
    /// Motion switches and seeks.
    pub switches: u64,
    /// Following a live skeleton: from reading the pose last shown to showing it.
    pub source_latency: Duration,
    /// Following a live skeleton: the number of the pose shown, counted from the
    /// skeleton's first.
    pub source_frame: u64,
}

impl CharacterStats {
    /// Counts a job's result shown: its worker time and its time from queue to result.
    fn count_window(&mut self, elapsed: Duration, latency: Duration) {
        self.windows_computed += 1;
        self.last_window_compute = elapsed;
        self.last_window_latency = latency;
        let n = self.windows_computed as u32;
        self.mean_window_compute = (self.mean_window_compute * (n - 1) + elapsed) / n;
    }
}

/// Figures of every character, refreshed each tick (for overlays and benchmarks).
#[derive(Resource, Clone, Debug, Default)]
pub struct TemporalJacobianStats {
    /// Per animator entity.
    pub characters: HashMap<Entity, CharacterStats>,
    /// Windows computed since the app started, over all characters.
    pub windows_computed: u64,
    /// Stalls of the characters alive now.
    pub stalls: u64,
    /// Main-thread time of the plugin's systems in the last tick.
    pub main_thread: Duration,
    /// Surfaces prepared since the app started. Characters of the same mesh (equal by
    /// content, with the same weights and settings) share one preparation while any of them
    /// lives, and count once.
    pub preparations: u64,
}

/// The worker pool, as a resource.
#[derive(Resource)]
pub(crate) struct Workers(pub WorkerPool);

enum Phase {
    Gathering { seen: Option<(usize, usize)> },
    Preparing,
    Ready,
    Failed,
}

struct Target {
    entity: Entity,
    original: Handle<Mesh>,
    skinned: Option<SkinnedMesh>,
    mesh: Handle<Mesh>,
    range: Range<usize>,
}

struct Blend {
    from: FrameData,
    start: Option<f64>,
}

/// The plugin's state of one character (not public: read [`AnimatorStatus`] and
/// [`TemporalJacobianStats`]).
#[derive(Component)]
pub(crate) struct Runtime {
    id: u64,
    phase: Phase,
    targets: Vec<Target>,
    /// Home between windows; away while a job runs.
    character: Option<Box<Character>>,
    dispatched_at: Option<Instant>,
    /// Playhead frame when the window in flight was queued, and the last one seen.
    dispatched_playhead: u64,
    playhead: u64,
    /// Timeline frames that passed while the last window was computed.
    lag_frames: u64,
    /// Whether a window has come back yet (so `lag_frames` means something).
    lag_known: bool,
    /// After a restart ahead of the playhead: the playhead frame it was made at (the
    /// playhead is then expected before `buffer_start` for a while).
    leading_from: Option<u64>,
    /// Generation and timeline frames of the window being computed.
    in_flight: Option<(u64, Range<u64>)>,
    /// Frames per window of the model.
    window: u64,
    generation: u64,
    clip: Option<AssetId<MotionClip>>,
    looping: bool,
    buffer: VecDeque<FrameData>,
    buffer_start: u64,
    reset: bool,
    displayed: Option<FrameData>,
    scratch: FrameData,
    blend: Option<Blend>,
    /// Generation and playhead of the frame on screen (a paused character is not uploaded
    /// again).
    shown: Option<(u64, f64)>,
    /// Following a live skeleton: what of it.
    live: Option<Live>,
    stats: CharacterStats,
}

/// A character's state while it follows a live skeleton.
struct Live {
    /// The skeleton's entity.
    source: Entity,
    /// Number of the next pose to compute (the one after the last sent to a worker).
    next: u64,
    /// The newest frame computed, with its pose's number.
    latest: Option<(u64, FrameData)>,
    /// Number of the pose on screen.
    shown: Option<u64>,
    /// The first pose followed: root motion is relative to it.
    origin: trj::motion::Frame,
}

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

impl Runtime {
    fn new() -> Self {
        Self {
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            phase: Phase::Gathering { seen: None },
            targets: Vec::new(),
            character: None,
            dispatched_at: None,
            dispatched_playhead: 0,
            playhead: 0,
            lag_frames: 0,
            lag_known: false,
            leading_from: None,
            in_flight: None,
            window: 32,
            generation: 0,
            clip: None,
            looping: true,
            buffer: VecDeque::new(),
            buffer_start: 0,
            reset: true,
            displayed: None,
            scratch: FrameData::default(),
            blend: None,
            shown: None,
            live: None,
            stats: CharacterStats::default(),
        }
    }

    fn buffer_end(&self) -> u64 {
        self.buffer_start + self.buffer.len() as u64
    }

    fn frame(&self, k: u64) -> Option<&FrameData> {
        k.checked_sub(self.buffer_start)
            .and_then(|i| self.buffer.get(i as usize))
    }

    /// Drops what was computed ahead and starts over with a fresh residual state, blending
    /// from the pose on screen. The new frames start far enough ahead of playhead frame `k`
    /// to be ready when the playhead gets there (by the lag the last window had), but not
    /// past `last`.
    fn restart_at(&mut self, k: u64, last: u64) {
        let lead = if self.lag_known {
            self.lag_frames + self.lag_frames / 4 + 1
        } else {
            0
        };
        self.start_over();
        self.buffer_start = (k + lead).min(last.max(k));
        self.leading_from = (self.buffer_start > k).then_some(k);
    }

    /// Drops what was computed (results still on their way are of an older generation) and
    /// starts the residual state over, blending from the pose on screen.
    fn start_over(&mut self) {
        self.generation += 1;
        self.buffer.clear();
        self.reset = true;
        self.blend = self
            .displayed
            .clone()
            .map(|from| Blend { from, start: None });
    }

    fn fail(
        &mut self,
        entity: Entity,
        reason: String,
        status: &mut AnimatorStatus,
        failed: &mut MessageWriter<AnimatorFailed>,
    ) {
        warn!("character {entity} stopped: {reason}");
        self.phase = Phase::Failed;
        self.character = None;
        self.buffer.clear();
        *status = AnimatorStatus::Failed(reason.clone());
        failed.write(AnimatorFailed { entity, reason });
    }
}

/// Gives every new animator its runtime state.
pub(crate) fn start_characters(
    mut commands: Commands,
    new: Query<Entity, (With<TemporalJacobianAnimator>, Without<Runtime>)>,
) {
    for entity in &new {
        commands.entity(entity).insert(Runtime::new());
    }
}

/// Vertices gathered from the ECS into characters in one tick, at most (past the first
/// character): about a millisecond and a half of the main thread's, on 64 characters of 2,400
/// vertices spawned at once (`cargo bench -p bevy_trj --bench playback -- --swarm`).
const GATHER_VERTICES_PER_TICK: usize = 50_000;

/// Gathers the meshes of waiting characters once their assets have loaded and sends them
/// to a worker for preparation.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_characters(
    workers: Res<Workers>,
    settings: Res<crate::TemporalJacobianSettings>,
    weights: Res<Assets<TrjWeights>>,
    assets: Res<AssetServer>,
    meshes: Res<Assets<Mesh>>,
    bindposes: Option<Res<Assets<SkinnedMeshInverseBindposes>>>,
    children: Query<&'static Children>,
    nodes: Query<(
        Option<&'static Mesh3d>,
        &'static GlobalTransform,
        Option<&'static SkinnedMesh>,
    )>,
    mut characters: Query<(
        Entity,
        &TemporalJacobianAnimator,
        &mut Runtime,
        &mut AnimatorStatus,
    )>,
    mut failed: MessageWriter<AnimatorFailed>,
) {
    let input = GatherInput {
        children: &children,
        nodes: &nodes,
        meshes: &meshes,
        bindposes: bindposes.as_deref(),
        assets: &assets,
    };
    let mut gathered_now = 0;
    for (entity, animator, mut runtime, mut status) in &mut characters {
        let Phase::Gathering { seen } = runtime.phase else {
            continue;
        };
        let Some(model) = weights.get(&animator.model) else {
            if assets.load_state(&animator.model).is_failed() {
                let reason = match assets.load_state(&animator.model) {
                    bevy::asset::LoadState::Failed(e) => {
                        format!("weights did not load: {}", crate::assets::load_failure(&e))
                    }
                    _ => "weights did not load".into(),
                };
                runtime.fail(entity, reason, &mut status, &mut failed);
            }
            continue;
        };
        // Wait one tick with the same meshes, so a scene that just spawned has its
        // transforms propagated.
        let shape = match gather_shape(entity, &input) {
            Err(reason) => {
                runtime.fail(entity, reason, &mut status, &mut failed);
                continue;
            }
            Ok(None) => continue,
            Ok(Some(shape)) => shape,
        };
        if seen != Some(shape) {
            runtime.phase = Phase::Gathering { seen: Some(shape) };
            continue;
        }
        // Many characters spawned at once are gathered over several ticks.
        if gathered_now > 0 && gathered_now + shape.1 > GATHER_VERTICES_PER_TICK {
            continue;
        }
        gathered_now += shape.1;
        match gather(entity, &input) {
            Err(reason) => runtime.fail(entity, reason, &mut status, &mut failed),
            Ok(GatherState::NotYet) => {}
            Ok(GatherState::Ready(gathered)) => {
                runtime.targets = gathered
                    .targets
                    .iter()
                    .map(|t| Target {
                        entity: t.entity,
                        original: t.handle.clone(),
                        skinned: t.skinned.clone(),
                        mesh: t.handle.clone(),
                        range: t.space.range.clone(),
                    })
                    .collect();
                runtime.stats.vertices = gathered.mesh.positions.len();
                workers.0.submit(Job::Prepare {
                    id: runtime.id,
                    entity,
                    model: model.model.clone(),
                    mesh: gathered.mesh,
                    options: PrepareOptions {
                        convention: animator.axes,
                        ..default()
                    },
                    face_budget: settings.face_budget,
                    targets: gathered.targets.into_iter().map(|t| t.space).collect(),
                    rest_pose: animator.rest_pose,
                });
                runtime.phase = Phase::Preparing;
                *status = AnimatorStatus::Preparing;
            }
        }
    }
}

/// Takes finished preparations and windows back from the workers, without waiting.
#[allow(clippy::too_many_arguments)]
pub(crate) fn collect_results(
    mut commands: Commands,
    workers: Res<Workers>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut characters: Query<(&mut Runtime, &mut AnimatorStatus)>,
    mut ready: MessageWriter<AnimatorReady>,
    mut failed: MessageWriter<AnimatorFailed>,
    mut stats: ResMut<TemporalJacobianStats>,
) {
    for outcome in workers.0.results.try_iter() {
        let (entity, id) = match &outcome {
            Outcome::Prepared { entity, id, .. } | Outcome::Window { entity, id, .. } => {
                (*entity, *id)
            }
        };
        // A character despawned (or restarted) meanwhile: its work is dropped here.
        let Ok((mut runtime, mut status)) = characters.get_mut(entity) else {
            continue;
        };
        if runtime.id != id || matches!(runtime.phase, Phase::Failed) {
            continue;
        }
        match outcome {
            Outcome::Prepared {
                result, elapsed, ..
            } => match result.and_then(|c| {
                own_meshes(&mut commands, &mut meshes, &mut runtime.targets).map(|()| c)
            }) {
                Ok(character) => {
                    runtime.stats.faces = character.faces();
                    runtime.stats.surface_faces = character.surface_faces();
                    runtime.window = character.window() as u64;
                    runtime.stats.prepare_time = elapsed;
                    let rest_pose = *character.rest_pose();
                    let rest_estimate = character.rest_estimate();
                    if rest_estimate == RestEstimate::Unknown && !character.rest_pose_given() {
                        warn!(
                            "character {entity}: its rest pose could not be measured from the \
                             mesh, so it is read as the T-pose; if its arms are modelled down, \
                             set TemporalJacobianAnimator::rest_pose"
                        );
                    }
                    runtime.character = Some(character);
                    runtime.phase = Phase::Ready;
                    *status = AnimatorStatus::Ready;
                    ready.write(AnimatorReady {
                        entity,
                        vertices: runtime.stats.vertices,
                        faces: runtime.stats.faces,
                        surface_faces: runtime.stats.surface_faces,
                        prepare_time: elapsed,
                        rest_pose,
                        rest_estimate,
                    });
                }
                Err(reason) => runtime.fail(
                    entity,
                    format!("cannot prepare the mesh: {reason}"),
                    &mut status,
                    &mut failed,
                ),
            },
            Outcome::Window {
                character,
                generation,
                first_frame,
                result,
                elapsed,
                ..
            } => {
                let Some(character) = character else {
                    let reason = result.err().unwrap_or_default();
                    runtime.fail(entity, reason, &mut status, &mut failed);
                    continue;
                };
                runtime.character = Some(character);
                runtime.in_flight = None;
                runtime.lag_frames = runtime.playhead.saturating_sub(runtime.dispatched_playhead);
                runtime.lag_known = true;
                let latency = runtime
                    .dispatched_at
                    .take()
                    .map(|t| t.elapsed())
                    .unwrap_or_default();
                match result {
                    Err(reason) => runtime.fail(entity, reason, &mut status, &mut failed),
                    Ok(mut frames) if runtime.live.is_some() => {
                        if generation == runtime.generation {
                            runtime.stats.count_window(elapsed, latency);
                            stats.windows_computed += 1;
                            let live = runtime.live.as_mut().expect("matched above");
                            if let Some(newest) = frames.pop() {
                                live.latest = Some((live.next - 1, newest));
                            }
                        }
                    }
                    Ok(frames)
                        if generation == runtime.generation
                            && first_frame == runtime.buffer_end() =>
                    {
                        runtime.stats.count_window(elapsed, latency);
                        stats.windows_computed += 1;
                        runtime.buffer.extend(frames);
                    }
                    // Computed for a motion left behind.
                    Ok(_) => {}
                }
            }
        }
    }
}

/// Gives each target mesh entity its own copy of its mesh (glTF meshes are shared between
/// instances), without the skin.
fn own_meshes(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    targets: &mut [Target],
) -> Result<(), String> {
    for target in targets.iter_mut() {
        let Some(original) = meshes.get(&target.original) else {
            return Err(format!("the mesh of {} was unloaded", target.entity));
        };
        let mut mesh = original.clone();
        let _ = mesh.try_remove_attribute(Mesh::ATTRIBUTE_JOINT_INDEX);
        let _ = mesh.try_remove_attribute(Mesh::ATTRIBUTE_JOINT_WEIGHT);
        let n = target.range.len();
        if !matches!(
            mesh.try_attribute(Mesh::ATTRIBUTE_NORMAL),
            Ok(VertexAttributeValues::Float32x3(v)) if v.len() == n
        ) {
            mesh.try_insert_attribute(Mesh::ATTRIBUTE_NORMAL, vec![[0.0f32, 1.0, 0.0]; n])
                .map_err(|e| e.to_string())?;
        }
        target.mesh = meshes.add(mesh);
        let mut entity = commands.entity(target.entity);
        entity.try_insert(Mesh3d(target.mesh.clone()));
        if target.skinned.is_some() {
            entity.try_remove::<SkinnedMesh>();
        }
    }
    Ok(())
}

/// Notices motion switches and seeks, and queues the next window of every idle character
/// that has fewer frames computed ahead than the settings ask for.
#[allow(clippy::too_many_arguments)]
pub(crate) fn dispatch_windows(
    workers: Res<Workers>,
    settings: Res<TemporalJacobianSettings>,
    clips: Res<Assets<MotionClip>>,
    players: Query<&MotionPlayer>,
    readers: Query<&SkeletonReader>,
    skeletons: Query<&LiveSkeletonStatus>,
    entities: Query<()>,
    mut characters: Query<(
        Entity,
        &TemporalJacobianAnimator,
        &mut Runtime,
        &mut AnimatorStatus,
    )>,
    mut switched: MessageWriter<MotionSwitched>,
) {
    for (entity, animator, mut runtime, mut status) in &mut characters {
        if !matches!(runtime.phase, Phase::Ready) {
            continue;
        }
        if let Ok(reader) = readers.get(animator.source) {
            release(&mut status);
            dispatch_live(entity, animator, &mut runtime, reader, &workers);
            continue;
        }
        let Ok(player) = players.get(animator.source) else {
            let reason = match skeletons.get(animator.source) {
                Ok(LiveSkeletonStatus::Failed(r)) => {
                    format!("its live skeleton cannot be read: {r}")
                }
                Ok(_) => "waiting for its live skeleton's rig".to_string(),
                Err(_) if entities.contains(animator.source) => format!(
                    "its source {} has no MotionPlayer or LiveSkeleton",
                    animator.source
                ),
                Err(_) => format!("its source {} is gone", animator.source),
            };
            if !matches!(&*status, AnimatorStatus::Held(r) if *r == reason) {
                warn!("character {entity} holds its pose: {reason}");
                *status = AnimatorStatus::Held(reason);
                // The pose on screen is the one held: a live job still in flight is
                // dropped when it comes back.
                if runtime.live.is_some() {
                    runtime.generation += 1;
                }
            }
            continue;
        };
        release(&mut status);
        if runtime.live.take().is_some() {
            // Back from a live skeleton to a clip: start over on it.
            runtime.clip = None;
        }
        let Some(clip) = clips.get(&player.clip) else {
            continue;
        };
        let motion = clip.timeline(player.looping);
        let len = motion.len() as u64;
        let k = playhead(player, motion.as_ref()).floor() as u64;
        runtime.playhead = k;
        // The last frame a restart may start at.
        let last = if player.looping { u64::MAX } else { len - 1 };
        let clip_id = player.clip.id();
        if runtime.clip != Some(clip_id) || runtime.looping != player.looping {
            let first = runtime.clip.is_none();
            runtime.clip = Some(clip_id);
            runtime.looping = player.looping;
            runtime.restart_at(k, last);
            if !first {
                runtime.stats.switches += 1;
                switched.write(MotionSwitched {
                    entity,
                    clip: clip_id,
                });
            }
        }
        let window = runtime.window;
        let generation = runtime.generation;
        if runtime
            .leading_from
            .is_some_and(|f| k >= runtime.buffer_start || k < f)
        {
            runtime.leading_from = None;
        }
        let waiting = runtime.leading_from.is_some();
        let covered = waiting
            || runtime.frame(k).is_some()
            || runtime
                .in_flight
                .as_ref()
                .is_some_and(|(g, frames)| *g == generation && frames.contains(&k));
        if !covered {
            // A seek, or this character fell a window behind: go to the playhead. (After a
            // restart nothing is lost: the residual state starts over anyway.)
            if !runtime.reset {
                if k < runtime.buffer_start {
                    runtime.stats.switches += 1;
                } else {
                    runtime.stats.skips += 1;
                }
            }
            runtime.restart_at(k, last);
        }
        // Frames behind the playhead are no longer needed.
        while runtime.buffer_start < k && !runtime.buffer.is_empty() {
            runtime.buffer.pop_front();
            runtime.buffer_start += 1;
        }
        runtime.stats.frames_buffered =
            (runtime.buffer_end() - k.min(runtime.buffer_end())) as usize;
        let start = runtime.buffer_end();
        let ahead = start.saturating_sub(k.max(runtime.buffer_start));
        let end = if player.looping {
            start + window
        } else {
            (start + window).min(len)
        };
        if ahead >= settings.frames_ahead as u64 || end <= start {
            continue;
        }
        let Some(character) = runtime.character.take() else {
            continue;
        };
        let first = &motion.frames()[0];
        let (poses, roots) = (start..end)
            .map(|f| {
                let frame = timeline_frame(motion, player.looping, f);
                (
                    character.pose_features(&frame),
                    animator
                        .root_motion
                        .transform(motion, &frame, first, CANONICAL_HEIGHT),
                )
            })
            .unzip();
        let request = WindowRequest {
            generation: runtime.generation,
            first_frame: start,
            poses,
            roots,
            reset: std::mem::take(&mut runtime.reset),
            causal: false,
            phase: 0,
        };
        runtime.dispatched_at = Some(Instant::now());
        runtime.dispatched_playhead = k;
        runtime.in_flight = Some((runtime.generation, start..end));
        workers.0.submit(Job::Window {
            id: runtime.id,
            entity,
            character,
            request,
        });
    }
}

/// A held character whose source can be followed again is ready.
fn release(status: &mut Mut<AnimatorStatus>) {
    if matches!(**status, AnimatorStatus::Held(_)) {
        **status = AnimatorStatus::Ready;
    }
}

/// Poses a live follower computes in one job at most: one further behind skips the older
/// ones (its residual state goes on).
const LIVE_BATCH: usize = 4;

/// Queues the poses a live skeleton has read since the character's last job, to be
/// computed one by one in the causal mode; a character that starts following it (or
/// switches to it) starts over from its newest pose, blending from the pose on screen.
fn dispatch_live(
    entity: Entity,
    animator: &TemporalJacobianAnimator,
    runtime: &mut Runtime,
    reader: &SkeletonReader,
    workers: &Workers,
) {
    let Some(newest) = reader.frames.back() else {
        return;
    };
    if runtime
        .live
        .as_ref()
        .is_none_or(|l| l.source != animator.source)
    {
        if runtime.live.is_some() || runtime.clip.is_some() {
            runtime.stats.switches += 1;
        }
        runtime.start_over();
        runtime.clip = None;
        runtime.leading_from = None;
        runtime.live = Some(Live {
            source: animator.source,
            next: newest.index,
            latest: None,
            shown: None,
            origin: newest.frame,
        });
    }
    if runtime.character.is_none() {
        return;
    }
    let live = runtime.live.as_mut().expect("set above");
    let pending: Vec<&LiveFrame> = reader
        .frames
        .iter()
        .filter(|f| f.index >= live.next)
        .collect();
    let Some(last) = pending.last() else {
        return;
    };
    if pending.len() > LIVE_BATCH {
        runtime.stats.skips += 1;
    }
    let batch = &pending[pending.len().saturating_sub(LIVE_BATCH)..];
    let character = runtime.character.take().expect("checked above");
    let (poses, roots) = batch
        .iter()
        .map(|f| {
            (
                character.pose_features(&f.frame),
                animator.root_motion.transform_on(
                    reader.skeleton(),
                    &f.frame,
                    &live.origin,
                    CANONICAL_HEIGHT,
                ),
            )
        })
        .unzip();
    let first = batch[0].index;
    live.next = last.index + 1;
    let request = WindowRequest {
        generation: runtime.generation,
        first_frame: first,
        poses,
        roots,
        reset: std::mem::take(&mut runtime.reset),
        causal: true,
        // Spread over the window by the golden ratio, so that followers of one source do
        // not all start their windows (the costly frames) on the same frame.
        phase: ((runtime.id as f64 * 0.618_034).fract() * runtime.window as f64) as usize,
    };
    runtime.dispatched_at = Some(Instant::now());
    runtime.in_flight = Some((runtime.generation, first..last.index + 1));
    workers.0.submit(Job::Window {
        id: runtime.id,
        entity,
        character,
        request,
    });
}

/// The player's playhead as a frame position, clamped to the clip when not looping.
fn playhead(player: &MotionPlayer, motion: &trj::motion::Motion) -> f64 {
    let x = player.frame_position(motion);
    if player.looping {
        x
    } else {
        x.min((motion.len() - 1) as f64)
    }
}

fn lerp_into(out: &mut Vec<[f32; 3]>, a: &[[f32; 3]], b: &[[f32; 3]], t: f32) {
    out.clear();
    out.extend(
        a.iter()
            .zip(b)
            .map(|(a, b)| [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * t)),
    );
}

fn blend_in_place(out: &mut [[f32; 3]], from: &[[f32; 3]], w: f32) {
    for (o, f) in out.iter_mut().zip(from) {
        *o = [0, 1, 2].map(|i| f[i] + (o[i] - f[i]) * w);
    }
}

/// Copies the frame at each character's playhead (interpolated between motion frames, and
/// blended after a switch) into its meshes' position and normal attributes.
pub(crate) fn upload_frames(
    clips: Res<Assets<MotionClip>>,
    players: Query<&MotionPlayer>,
    readers: Query<&SkeletonReader>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut characters: Query<(
        Entity,
        &TemporalJacobianAnimator,
        &mut Runtime,
        &mut AnimatorStatus,
    )>,
    mut failed: MessageWriter<AnimatorFailed>,
) {
    for (entity, animator, mut runtime, mut status) in &mut characters {
        if !matches!(runtime.phase, Phase::Ready) {
            continue;
        }
        if runtime.live.is_some() {
            upload_live(
                entity,
                animator,
                &mut runtime,
                &readers,
                &mut meshes,
                &mut status,
                &mut failed,
            );
            continue;
        }
        let Some((player, clip)) = players
            .get(animator.source)
            .ok()
            .and_then(|p| Some((p, clips.get(&p.clip)?)))
        else {
            continue;
        };
        let x = playhead(player, clip.timeline(player.looping));
        let k = x.floor() as u64;
        let runtime = &mut *runtime;
        if runtime.blend.is_none() && runtime.shown == Some((runtime.generation, x)) {
            continue;
        }
        let mut out = std::mem::take(&mut runtime.scratch);
        let Some(a) = runtime.frame(k) else {
            if runtime.displayed.is_some() {
                runtime.stats.stalls += 1;
            }
            runtime.scratch = out;
            continue;
        };
        let b = runtime.frame(k + 1).unwrap_or(a);
        let t = (x - k as f64) as f32;
        lerp_into(&mut out.positions, &a.positions, &b.positions, t);
        lerp_into(&mut out.normals, &a.normals, &b.normals, t);
        runtime.blend_from_switch(&mut out, x, animator.blend_frames);
        if let Err(reason) = write_targets(&mut meshes, &runtime.targets, &out) {
            runtime.fail(entity, reason, &mut status, &mut failed);
            continue;
        }
        runtime.scratch = runtime.displayed.replace(out).unwrap_or_default();
        runtime.shown = Some((runtime.generation, x));
    }
}

/// Shows a live follower's newest frame, if it is not on screen yet.
fn upload_live(
    entity: Entity,
    animator: &TemporalJacobianAnimator,
    runtime: &mut Runtime,
    readers: &Query<&SkeletonReader>,
    meshes: &mut Assets<Mesh>,
    status: &mut AnimatorStatus,
    failed: &mut MessageWriter<AnimatorFailed>,
) {
    let live = runtime.live.as_ref().expect("called for live followers");
    let source = live.source;
    let Some((index, newest)) = &live.latest else {
        return;
    };
    let index = *index;
    if live.shown == Some(index) && runtime.blend.is_none() {
        return;
    }
    let mut out = std::mem::take(&mut runtime.scratch);
    out.positions.clone_from(&newest.positions);
    out.normals.clone_from(&newest.normals);
    runtime.blend_from_switch(&mut out, index as f64, animator.blend_frames);
    if let Err(reason) = write_targets(meshes, &runtime.targets, &out) {
        runtime.fail(entity, reason, status, failed);
        return;
    }
    runtime.scratch = runtime.displayed.replace(out).unwrap_or_default();
    if let Some(at) = readers
        .get(source)
        .ok()
        .and_then(|r| r.get(index))
        .map(|f| f.at)
    {
        runtime.stats.source_latency = at.elapsed();
    }
    runtime.stats.source_frame = index;
    if let Some(live) = &mut runtime.live {
        live.shown = Some(index);
    }
}

impl Runtime {
    /// After a switch, blends `out` (the frame at motion position `x`) from the pose shown
    /// before it, over `frames` motion frames.
    fn blend_from_switch(&mut self, out: &mut FrameData, x: f64, frames: f32) {
        let Some(blend) = &mut self.blend else {
            return;
        };
        let start = *blend.start.get_or_insert(x);
        let s = ((x - start) / frames.max(1e-3) as f64).clamp(0.0, 1.0) as f32;
        let w = s * s * (3.0 - 2.0 * s);
        if w >= 1.0 {
            self.blend = None;
        } else {
            blend_in_place(&mut out.positions, &blend.from.positions, w);
            blend_in_place(&mut out.normals, &blend.from.normals, w);
        }
    }
}

fn write_targets(
    meshes: &mut Assets<Mesh>,
    targets: &[Target],
    frame: &FrameData,
) -> Result<(), String> {
    for target in targets {
        let Some(mut mesh) = meshes.get_mut(&target.mesh) else {
            continue;
        };
        for (attribute, values) in [
            (Mesh::ATTRIBUTE_POSITION, &frame.positions),
            (Mesh::ATTRIBUTE_NORMAL, &frame.normals),
        ] {
            match mesh.try_attribute_mut(attribute) {
                Ok(VertexAttributeValues::Float32x3(v)) if v.len() == target.range.len() => {
                    v.copy_from_slice(&values[target.range.clone()])
                }
                _ => {
                    return Err(format!(
                        "the mesh of {} was changed under the animator",
                        target.entity
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Puts back the original meshes (and skins) of characters whose animator was removed.
pub(crate) fn restore_removed(
    mut commands: Commands,
    removed: Query<(Entity, &Runtime), Without<TemporalJacobianAnimator>>,
) {
    for (entity, runtime) in &removed {
        for target in &runtime.targets {
            let mut e = commands.entity(target.entity);
            e.try_insert(Mesh3d(target.original.clone()));
            if let Some(skin) = &target.skinned {
                e.try_insert(skin.clone());
            }
        }
        commands
            .entity(entity)
            .try_remove::<(Runtime, AnimatorStatus)>();
    }
}

/// Refreshes [`TemporalJacobianStats`].
pub(crate) fn publish_stats(
    mut stats: ResMut<TemporalJacobianStats>,
    workers: Res<Workers>,
    characters: Query<(Entity, &Runtime, &AnimatorStatus)>,
) {
    stats.preparations = workers.0.preparations.made();
    stats.characters.clear();
    let mut stalls = 0;
    for (entity, runtime, status) in &characters {
        let mut s = runtime.stats.clone();
        s.status = status.clone();
        stalls += s.stalls;
        stats.characters.insert(entity, s);
    }
    stats.stalls = stalls;
}
