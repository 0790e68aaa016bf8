//! Playback cost in a headless app with the shipped weights:
//! 1. main-thread time per character per tick (the plugin's systems: copy, interpolate,
//!    upload) for 5k-vertex characters, against the 0.1 ms target;
//! 2. how many 5k-face characters play in real time at 30 motion fps on this machine,
//!    against the target of 8;
//! 3. (first) the time to get 8 instances of one mesh ready against one, which share one
//!    preparation;
//! 4. (with `-- --swarm`, alone) 64 characters of distinct 4,800-face meshes spawned in one
//!    tick: the main thread's tick at the 99th percentile while they are prepared, against
//!    the 4 ms target, and resident memory per character, on one worker and on the plugin's
//!    default of one per core.
//! 5. (with `-- --live`, alone) 4 characters of 4,800 faces following a live skeleton that a
//!    system animates every tick: from a pose being read to its frame on screen, at the
//!    95th percentile, against the 100 ms target (the skeleton is read at 30 fps, so a pose
//!    waits up to a thirtieth of a second more to be read), on one worker and on the
//!    plugin's default of one per core.
//! 6. (with `-- --soak [MINUTES]`, alone; 30 by default) a game's session: 8 characters on
//!    one player that switches clip every 5 s, a character spawned and the oldest despawned
//!    every 10 s, the avatar `assets/avatars/PlatformerCharacter.glb` imported again every
//!    minute and its character replaced, and every 2 minutes a corrupt file dropped (a
//!    truncated weights file a character is given, and a truncated GLB imported). Every 30 s:
//!    resident memory, windows computed, stalls (apart from the wait for each switch's first
//!    frame, which a switch holds the pose for by design), characters failed; at the end
//!    whether memory stayed within 5 % after the warm-up and only the corrupt ones failed.
//!
//! `cargo bench -p bevy_trj --bench playback` (add `-- --quick` for fewer characters).

use bevy::mesh::MeshPlugin;
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_trj::mesh_from_trimesh;
use bevy_trj::prelude::*;
use std::time::{Duration, Instant};
use trj::mesh::shapes;

// candle allocates every intermediate tensor; glibc hands large blocks back to the system and
// faults them in again on every window, which mimalloc avoids (about 1.3x per window, see
// BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn app(workers: usize, manual: bool) -> App {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin::default(),
        TransformPlugin,
        MeshPlugin,
        TemporalJacobianPlugin {
            worker_threads: workers,
            frames_ahead: 64,
            ..default()
        },
    ));
    if manual {
        app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(
            1.0 / 30.0,
        )));
    }
    app
}

fn clip() -> MotionClip {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/motions/walk/cmu_02_01_walk.bvh"
    );
    MotionClip::from_bvh(&std::fs::read_to_string(path).unwrap(), "walk").unwrap()
}

/// Spawns `n` characters of `mesh` following one player; returns the player.
fn spawn(app: &mut App, mesh: &trj::mesh::TriMesh, n: usize, paused: bool) -> Entity {
    let handle = app
        .world_mut()
        .resource_mut::<Assets<MotionClip>>()
        .add(clip());
    let player = app
        .world_mut()
        .spawn(MotionPlayer {
            paused,
            ..MotionPlayer::new(handle)
        })
        .id();
    for i in 0..n {
        spawn_character(app, mesh, player, i as f32);
    }
    player
}

/// A character of its own copy of `mesh` at `x`, following `player`.
fn spawn_character(app: &mut App, mesh: &trj::mesh::TriMesh, player: Entity, x: f32) -> Entity {
    let m = app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .add(mesh_from_trimesh(mesh));
    app.world_mut()
        .spawn((
            Mesh3d(m),
            Transform::from_xyz(x, 0.0, 0.0),
            TemporalJacobianAnimator::new(player),
        ))
        .id()
}

fn all(app: &App, n: usize, f: impl Fn(&bevy_trj::CharacterStats) -> bool) -> bool {
    let stats = app.world().resource::<TemporalJacobianStats>();
    stats.characters.len() == n && stats.characters.values().all(f)
}

fn tick_until(app: &mut App, limit: Duration, mut done: impl FnMut(&App) -> bool) -> bool {
    let start = Instant::now();
    while !done(app) {
        if start.elapsed() > limit {
            return false;
        }
        app.update();
        std::thread::sleep(Duration::from_millis(5));
    }
    true
}

fn main_thread_cost(characters: usize) {
    // 6 * 29^2 = 5046 vertices (seams included), 9408 faces.
    let mesh = shapes::cube_sphere(28, 0.5);
    let mut app = app(2, true);
    let player = spawn(&mut app, &mesh, characters, true);
    let prepared = Instant::now();
    assert!(
        tick_until(&mut app, Duration::from_secs(600), |app| all(
            app,
            characters,
            |s| { s.frames_buffered >= 64 }
        )),
        "characters did not get ready"
    );
    let prepare = prepared.elapsed();
    app.world_mut()
        .get_mut::<MotionPlayer>(player)
        .unwrap()
        .paused = false;
    // 60 ticks = 60 frames: all inside what was computed ahead, so every tick uploads.
    let mut total = Duration::ZERO;
    let ticks = 60;
    for _ in 0..ticks {
        app.update();
        total += app.world().resource::<TemporalJacobianStats>().main_thread;
    }
    let stalls = app.world().resource::<TemporalJacobianStats>().stalls;
    let per = total.as_secs_f64() * 1e3 / ticks as f64 / characters as f64;
    println!(
        "main thread: {characters} characters of {} vertices: {per:.4} ms per character per tick \
         (target 0.1 ms: {:.2}x the target; {stalls} stalls; ready after {prepare:.1?})",
        mesh.positions.len(),
        per / 0.1,
    );
}

/// Stalls and skips over all characters so far.
fn count_stalls(app: &App) -> (u64, u64) {
    app.world()
        .resource::<TemporalJacobianStats>()
        .characters
        .values()
        .fold((0, 0), |a, s| (a.0 + s.stalls, a.1 + s.skips))
}

fn real_time(characters: usize, workers: usize) -> (bool, String) {
    // 12 * 20^2 = 4800 faces.
    let mesh = shapes::cube_sphere(20, 0.5);
    let mut app = app(workers, false);
    spawn(&mut app, &mesh, characters, false);
    if !tick_until(&mut app, Duration::from_secs(600), |app| {
        all(app, characters, |s| s.windows_computed >= 1)
    }) {
        return (false, "not ready".into());
    }
    // Settle first: the characters got their first windows one after another, so the last
    // ones start with little buffered; stalls while they catch up are counted apart.
    let warm = count_stalls(&app);
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_secs(5) {
        let t = Instant::now();
        app.update();
        std::thread::sleep(Duration::from_secs_f64(1.0 / 60.0).saturating_sub(t.elapsed()));
    }
    let settling = count_stalls(&app).0 - warm.0;
    let before: Vec<(u64, u64)> = {
        let stats = app.world().resource::<TemporalJacobianStats>();
        stats
            .characters
            .values()
            .map(|s| (s.stalls, s.skips))
            .collect()
    };
    let start = Instant::now();
    let mut ticks = 0u64;
    while start.elapsed() < Duration::from_secs(15) {
        let t = Instant::now();
        app.update();
        ticks += 1;
        // Render-loop pacing at 60 Hz.
        std::thread::sleep(Duration::from_secs_f64(1.0 / 60.0).saturating_sub(t.elapsed()));
    }
    let stats = app.world().resource::<TemporalJacobianStats>();
    let (stalls, skips) = stats
        .characters
        .values()
        .map(|s| (s.stalls, s.skips))
        .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    let (s0, k0) = before.iter().fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    let (stalls, skips) = (stalls - s0, skips - k0);
    let compute = stats
        .characters
        .values()
        .map(|s| s.mean_window_compute.as_secs_f64())
        .sum::<f64>()
        / characters as f64;
    let rate = stalls as f64 / (ticks * characters as u64) as f64;
    let ok = rate < 0.02 && skips == 0;
    (
        ok,
        format!(
            "{characters} x {} faces, {workers} workers: {settling} stalls while settling (5 s), \
             then {ticks} ticks in 15 s, stall rate {:.1}%, {skips} skips, {:.0} ms per 32-frame \
             window (real time needs under {:.0} ms per window per worker share)",
            mesh.triangles.len(),
            100.0 * rate,
            compute * 1e3,
            32.0 / 30.0 * 1e3 * workers as f64 / characters as f64,
        ),
    )
}

/// Seconds from spawning `characters` instances of one 4,800-face mesh (each its own Bevy
/// mesh asset, equal by content) until all are ready, and the preparations made.
fn prepare_instances(characters: usize, workers: usize) -> (f64, u64) {
    let mesh = shapes::cube_sphere(20, 0.5);
    let mut app = app(workers, true);
    let start = Instant::now();
    spawn(&mut app, &mesh, characters, true);
    assert!(
        tick_until(&mut app, Duration::from_secs(600), |app| {
            all(app, characters, |s| s.status == AnimatorStatus::Ready)
        }),
        "the characters did not get ready"
    );
    let made = app.world().resource::<TemporalJacobianStats>().preparations;
    (start.elapsed().as_secs_f64(), made)
}

/// Resident memory of this process, bytes (Linux; 0 elsewhere).
fn resident() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1)?.parse::<u64>().ok())
        .map_or(0, |pages| pages * 4096)
}

/// `characters` distinct 4,800-face meshes (each bent its own way, so none shares a
/// preparation) spawned in one tick on a playing clip, ticked at 60 Hz: each tick's wall time
/// and the plugin's own main-thread time until all are ready, their 99th percentiles and
/// worst, and resident memory per character once they have played 3 s.
fn swarm(characters: usize, workers: usize) {
    let mut app = app(workers, false);
    let clip = app
        .world_mut()
        .resource_mut::<Assets<MotionClip>>()
        .add(clip());
    let player = app.world_mut().spawn(MotionPlayer::new(clip)).id();
    app.update();
    let before = resident();
    for i in 0..characters {
        let mut mesh = shapes::cube_sphere(20, 0.5);
        let k = 1.0 + 0.02 * i as f64;
        for p in &mut mesh.positions {
            *p = glam::DVec3::new(p.x * 0.5, p.y * k + 0.9, p.z * 0.3);
        }
        spawn_character(&mut app, &mesh, player, i as f32);
    }
    let start = Instant::now();
    let (mut wall, mut plugin) = (Vec::new(), Vec::new());
    while !all(&app, characters, |s| s.status == AnimatorStatus::Ready) {
        assert!(
            start.elapsed() < Duration::from_secs(900),
            "the swarm did not get ready"
        );
        let t = Instant::now();
        app.update();
        wall.push(t.elapsed().as_secs_f64() * 1e3);
        plugin.push(
            app.world()
                .resource::<TemporalJacobianStats>()
                .main_thread
                .as_secs_f64()
                * 1e3,
        );
        std::thread::sleep(Duration::from_secs_f64(1.0 / 60.0).saturating_sub(t.elapsed()));
    }
    let ready = start.elapsed();
    let played = Instant::now();
    while played.elapsed() < Duration::from_secs(3) {
        let t = Instant::now();
        app.update();
        std::thread::sleep(Duration::from_secs_f64(1.0 / 60.0).saturating_sub(t.elapsed()));
    }
    let after = resident();
    let p99 = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let k = ((v.len() as f64 * 0.99).ceil() as usize).clamp(1, v.len()) - 1;
        (v[k], v[v.len() - 1])
    };
    let made = app.world().resource::<TemporalJacobianStats>().preparations;
    let ticks = wall.len();
    let ((w99, wmax), (p99p, pmax)) = (p99(&mut wall), p99(&mut plugin));
    println!(
        "swarm: {characters} distinct 4800-face characters spawned in one tick, {workers} \
         workers, {made} \
         preparations, all ready after {ready:.1?} ({ticks} ticks): tick p99 {w99:.2} ms (worst \
         {wmax:.2}), the plugin's main-thread share p99 {p99p:.2} ms (worst {pmax:.2}), target \
         4 ms: {:.2}x; resident memory {:.1} MB more after 3 s of play, {:.2} MB per character",
        4.0 / w99,
        after.saturating_sub(before) as f64 / 1e6,
        after.saturating_sub(before) as f64 / 1e6 / characters as f64,
    );
}

/// A 2,352-face mesh of its own for soak character `i` (none shares a preparation).
fn soak_mesh(i: usize) -> trj::mesh::TriMesh {
    let mut mesh = shapes::cube_sphere(14, 0.5);
    let k = 1.0 + 0.01 * (i % 50) as f64;
    for p in &mut mesh.positions {
        *p = glam::DVec3::new(p.x * 0.5 * k, p.y * 1.6 + 0.8, p.z * 0.3);
    }
    mesh
}

/// See the module notes (6).
fn soak(minutes: f64, workers: usize) {
    use std::collections::{HashMap, HashSet, VecDeque};
    let root = std::env::temp_dir().join(format!("trj_soak_{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let repo = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let weights = std::fs::read(format!("{repo}/model/weights/trj.safetensors")).unwrap();
    let avatar = format!("{repo}/assets/avatars/PlatformerCharacter.glb");
    let avatar_bytes = std::fs::read(&avatar).unwrap();
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin {
            file_path: root.to_string_lossy().into_owned(),
            ..default()
        },
        TransformPlugin,
        MeshPlugin,
        TemporalJacobianPlugin {
            worker_threads: workers,
            ..default()
        },
    ));
    let clips: Vec<Handle<MotionClip>> = ["walk", "run", "jump", "punch", "hop", "dance"]
        .iter()
        .map(|name| {
            let dir = format!("{repo}/assets/motions/{name}");
            let file = std::fs::read_dir(&dir)
                .unwrap()
                .next()
                .unwrap()
                .unwrap()
                .path();
            let clip = MotionClip::from_bvh(&std::fs::read_to_string(file).unwrap(), name).unwrap();
            app.world_mut()
                .resource_mut::<Assets<MotionClip>>()
                .add(clip)
        })
        .collect();
    let player = app
        .world_mut()
        .spawn(MotionPlayer::new(clips[0].clone()))
        .id();
    let spawn_mesh =
        |app: &mut App, mesh: &trj::mesh::TriMesh, x: f32| spawn_character(app, mesh, player, x);
    let mut next = 0usize;
    let mut alive: VecDeque<Entity> = VecDeque::new();
    for _ in 0..8 {
        alive.push_back(spawn_mesh(&mut app, &soak_mesh(next), next as f32));
        next += 1;
    }
    let mut avatar_entity: Option<Entity> = None;
    let mut corrupt: HashSet<Entity> = HashSet::new();
    let (mut corrupt_files, mut imports_refused, mut reimports) = (0, 0, 0);
    let mut failed: HashMap<Entity, String> = HashMap::new();
    let mut cursor = app
        .world()
        .resource::<Messages<AnimatorFailed>>()
        .get_cursor();
    let mut seen_stalls: HashMap<Entity, u64> = HashMap::new();
    // The characters still waiting for their first frame of the motion last switched to:
    // until a tick passes without a stall, they hold their pose by design (the new motion's
    // first window, and the frames it starts ahead of the playhead).
    let mut waiting: HashSet<Entity> = HashSet::new();
    let (mut steady_stalls, mut switch_stalls, mut switches) = (0u64, 0u64, 0usize);
    let warm_up = Duration::from_secs(120).min(Duration::from_secs_f64(minutes * 60.0 / 4.0));
    let mut samples: Vec<(f64, u64, u64, usize, usize)> = Vec::new();
    let mut warm_memory = 0u64;
    let start = Instant::now();
    let end = Duration::from_secs_f64(minutes * 60.0);
    let every =
        |t: Duration, last: Duration, period: u64| t.as_secs() / period != last.as_secs() / period;
    let mut previous = Duration::ZERO;
    println!(
        "soak: {minutes} min, {workers} worker(s); min | resident MB | windows | ready | failed | \
         stalls (after each switch's first frame) | switch waits"
    );
    while previous < end {
        let tick = Instant::now();
        let t = start.elapsed();
        if every(t, previous, 5) {
            let k = (t.as_secs() / 5) as usize % clips.len();
            app.world_mut()
                .get_mut::<MotionPlayer>(player)
                .unwrap()
                .switch(clips[k].clone());
            switches += 1;
            let stats = app.world().resource::<TemporalJacobianStats>();
            waiting = stats.characters.keys().copied().collect();
        }
        if every(t, previous, 10) {
            if let Some(old) = alive.pop_front() {
                app.world_mut().despawn(old);
                seen_stalls.remove(&old);
            }
            alive.push_back(spawn_mesh(&mut app, &soak_mesh(next), (next % 8) as f32));
            next += 1;
        }
        if every(t, previous, 60) {
            // The avatar read from its file again, as a game does when a player picks it.
            let imported = trj::mesh::load(&avatar).expect("the shipped avatar imports");
            if let Some(old) = avatar_entity.take() {
                app.world_mut().despawn(old);
                seen_stalls.remove(&old);
            }
            avatar_entity = Some(spawn_mesh(&mut app, &imported.mesh, -2.0));
            reimports += 1;
        }
        if every(t, previous, 120) {
            corrupt_files += 1;
            let name = format!("corrupt_{corrupt_files}.safetensors");
            std::fs::write(root.join(&name), &weights[..weights.len() / 3]).unwrap();
            let handle: Handle<TrjWeights> = app.world().resource::<AssetServer>().load(name);
            let e = spawn_mesh(&mut app, &soak_mesh(next), -4.0);
            next += 1;
            app.world_mut()
                .get_mut::<TemporalJacobianAnimator>(e)
                .unwrap()
                .model = handle;
            corrupt.insert(e);
            let glb = root.join(format!("corrupt_{corrupt_files}.glb"));
            std::fs::write(&glb, &avatar_bytes[..avatar_bytes.len() / 2]).unwrap();
            if trj::mesh::load(&glb).is_err() {
                imports_refused += 1;
            }
        }
        app.update();
        let messages = app.world().resource::<Messages<AnimatorFailed>>();
        for m in cursor.read(messages) {
            failed.insert(m.entity, m.reason.clone());
        }
        let stats = app.world().resource::<TemporalJacobianStats>();
        for (e, s) in &stats.characters {
            let was = seen_stalls.insert(*e, s.stalls).unwrap_or(s.stalls);
            let new = s.stalls.saturating_sub(was);
            // A switch waits for the new motion's first frame: those ticks count apart.
            if waiting.contains(e) {
                if new > 0 {
                    switch_stalls += new;
                } else if s.status == AnimatorStatus::Ready {
                    waiting.remove(e);
                }
            } else if t > warm_up {
                steady_stalls += new;
            }
        }
        if every(t, previous, 30) || previous == Duration::ZERO {
            let ready = stats
                .characters
                .values()
                .filter(|s| s.status == AnimatorStatus::Ready)
                .count();
            let memory = resident();
            if warm_memory == 0 && t >= warm_up {
                warm_memory = memory;
            }
            samples.push((
                t.as_secs_f64() / 60.0,
                memory,
                stats.windows_computed,
                ready,
                failed.len(),
            ));
            println!(
                "  {:5.1} | {:7.1} | {:7} | {:2} | {:2} | {steady_stalls} | {switch_stalls}",
                t.as_secs_f64() / 60.0,
                memory as f64 / 1e6,
                stats.windows_computed,
                ready,
                failed.len()
            );
        }
        previous = t;
        std::thread::sleep(Duration::from_secs_f64(1.0 / 60.0).saturating_sub(tick.elapsed()));
    }
    let after: Vec<u64> = samples
        .iter()
        .filter(|s| s.0 * 60.0 >= warm_up.as_secs_f64())
        .map(|s| s.1)
        .collect();
    let (lo, hi) = after
        .iter()
        .fold((u64::MAX, 0), |(lo, hi), &m| (lo.min(m), hi.max(m)));
    let spread = if after.is_empty() {
        0.0
    } else {
        (hi - lo) as f64 / warm_memory.max(1) as f64
    };
    let only_corrupt = failed.keys().all(|e| corrupt.contains(e));
    let corrupt_failed = corrupt.iter().filter(|e| failed.contains_key(e)).count();
    let windows = app
        .world()
        .resource::<TemporalJacobianStats>()
        .windows_computed;
    println!(
        "soak: {minutes} min: {next} characters spawned, {switches} clip switches, {reimports} \
         avatar imports, {corrupt_files} corrupt weights files ({corrupt_failed} of their \
         characters failed) and {imports_refused} of {corrupt_files} truncated GLBs refused; \
         {windows} windows; resident memory after the {:.0}-minute warm-up {:.1}-{:.1} MB, \
         spread {:.1} % of {:.1} MB (target within 5 %); stalls after the warm-up, apart from \
         switches: {steady_stalls} (target 0); ticks waiting on a switch's first frame: \
         {switch_stalls}; failed: {} (only the corrupt ones: {only_corrupt})",
        warm_up.as_secs_f64() / 60.0,
        lo as f64 / 1e6,
        hi as f64 / 1e6,
        spread * 100.0,
        warm_memory as f64 / 1e6,
        failed.len(),
    );
    for (e, reason) in &failed {
        if !corrupt.contains(e) {
            println!("  failed and not corrupt: {e}: {reason}");
        }
    }
    std::fs::remove_dir_all(&root).ok();
}

/// The walk clip's frames on a Mixamo-named rig, one a tick.
#[derive(Resource)]
struct Drive {
    motion: trj::motion::Motion,
    joints: Vec<Entity>,
    tick: usize,
}

fn drive_rig(mut drive: ResMut<Drive>, mut transforms: Query<&mut Transform>) {
    let frame = drive.motion.frames()[drive.tick % drive.motion.len()];
    for (j, &e) in drive.joints.iter().enumerate() {
        if let Ok(mut t) = transforms.get_mut(e) {
            t.rotation = Quat::from_array(frame.rotations[j].as_quat().to_array());
            if j == 0 {
                t.translation = Vec3::from_array(frame.root.as_vec3().to_array());
            }
        }
    }
    drive.tick += 1;
}

/// A rig of Mixamo-named joints on the stick figure's T-pose with a skinned mesh, under a
/// `LiveSkeleton` root; its joints in stick order.
fn spawn_rig(app: &mut App) -> (Entity, Vec<Entity>) {
    use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
    use trj::motion::{JointMap, PARENTS, Skeleton};
    let rest = Skeleton::canonical().rest_positions();
    let names = JointMap::mixamo("mixamorig:").pairs;
    let v3 = |p: glam::DVec3| Vec3::from_array(p.as_vec3().to_array());
    let root = app
        .world_mut()
        .spawn((Transform::default(), LiveSkeleton::default()))
        .id();
    let mut joints: Vec<Entity> = Vec::new();
    for (j, at) in rest.iter().enumerate() {
        let (parent, offset) = match PARENTS[j] {
            None => (root, *at),
            Some(p) => (joints[p], *at - rest[p]),
        };
        let name = &names.iter().find(|(s, _)| *s as usize == j).unwrap().1;
        joints.push(
            app.world_mut()
                .spawn((
                    Name::new(name.clone()),
                    Transform::from_translation(v3(offset)),
                    ChildOf(parent),
                ))
                .id(),
        );
    }
    let inverse: Vec<Mat4> = rest
        .iter()
        .map(|p| Mat4::from_translation(-v3(*p)))
        .collect();
    app.init_asset::<SkinnedMeshInverseBindposes>();
    let inverse = app
        .world_mut()
        .resource_mut::<Assets<SkinnedMeshInverseBindposes>>()
        .add(SkinnedMeshInverseBindposes::from(inverse));
    let mut body = shapes::icosphere(1, 1.0);
    for p in &mut body.positions {
        *p = glam::DVec3::new(p.x * 0.25, p.y * 0.85 + 0.85, p.z * 0.15);
    }
    let mesh = app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .add(mesh_from_trimesh(&body));
    app.world_mut().spawn((
        Mesh3d(mesh),
        SkinnedMesh {
            inverse_bindposes: inverse,
            joints: joints.clone(),
        },
        ChildOf(root),
    ));
    (root, joints)
}

fn live(characters: usize, workers: usize) {
    let mut app = app(workers, false);
    let (rig, joints) = spawn_rig(&mut app);
    let mut mesh = shapes::cube_sphere(20, 0.5);
    for p in &mut mesh.positions {
        *p = glam::DVec3::new(p.x * 0.5, p.y + 0.9, p.z * 0.3);
    }
    let faces = mesh.triangles.len();
    for i in 0..characters {
        let m = app
            .world_mut()
            .resource_mut::<Assets<Mesh>>()
            .add(mesh_from_trimesh(&mesh));
        app.world_mut().spawn((
            Mesh3d(m),
            Transform::from_xyz(i as f32, 0.0, 0.0),
            TemporalJacobianAnimator::new(rig),
        ));
    }
    let ready = tick_until(&mut app, Duration::from_secs(600), |app| {
        all(app, characters, |s| s.status == AnimatorStatus::Ready)
    });
    assert!(ready, "the live followers did not get ready");
    app.insert_resource(Drive {
        motion: clip().motion().as_ref().clone(),
        joints,
        tick: 0,
    })
    .add_systems(Update, drive_rig);
    let mut shown = std::collections::HashMap::new();
    let mut latency = Vec::new();
    let (mut frames_behind, start) = (0u64, Instant::now());
    while start.elapsed() < Duration::from_secs(20) {
        let t = Instant::now();
        app.update();
        let stats = app.world().resource::<TemporalJacobianStats>();
        for (e, s) in &stats.characters {
            if shown.insert(*e, s.source_frame) != Some(s.source_frame)
                && start.elapsed() > Duration::from_secs(2)
            {
                latency.push(s.source_latency.as_secs_f64() * 1e3);
            }
            frames_behind = frames_behind.max(s.skips);
        }
        std::thread::sleep(Duration::from_secs_f64(1.0 / 60.0).saturating_sub(t.elapsed()));
    }
    latency.sort_by(f64::total_cmp);
    let at =
        |q: f64| latency[((latency.len() as f64 * q).ceil() as usize).clamp(1, latency.len()) - 1];
    let (p50, p95, worst) = (at(0.5), at(0.95), latency[latency.len() - 1]);
    let read = 1e3 / trj::motion::CANONICAL_FPS;
    println!(
        "live: {characters} characters of {faces} faces following one live skeleton on \
         {workers} worker(s), 18 s at 60 ticks a second ({} frames shown): from a pose read \
         to its frame on screen p50 {p50:.1} ms, p95 {p95:.1} ms, worst {worst:.1} ms; with \
         the wait to be read (at most {read:.1} ms at 30 fps) p95 at most {:.1} ms, target \
         100 ms: {:.2}x; most skips of one character {frames_behind}",
        latency.len(),
        p95 + read,
        100.0 / (p95 + read),
    );
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("machine: {cores} cores");
    if std::env::args().any(|a| a == "--live") {
        // One worker, then the plugin's default (one per core).
        live(4, 1);
        live(4, TemporalJacobianPlugin::default().worker_threads);
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    if let Some(at) = args.iter().position(|a| a == "--soak") {
        let minutes = args
            .get(at + 1)
            .and_then(|m| m.parse::<f64>().ok())
            .unwrap_or(30.0);
        soak(minutes, TemporalJacobianPlugin::default().worker_threads);
        return;
    }
    if std::env::args().any(|a| a == "--swarm") {
        // One worker, then the plugin's default (one per core).
        swarm(64, 1);
        swarm(64, TemporalJacobianPlugin::default().worker_threads);
        return;
    }
    let (one, _) = prepare_instances(1, cores);
    let (eight, made) = prepare_instances(8, cores);
    println!(
        "preparation: 1 character of 4800 faces ready in {one:.2} s, 8 instances of its mesh in \
         {eight:.2} s ({made} preparation made): {:.2}x one (target at most 1.2x)",
        eight / one
    );
    main_thread_cost(if quick { 2 } else { 8 });
    let mut best = 0;
    for n in [1, 2, 4, 8] {
        if quick && n > 2 {
            break;
        }
        let (ok, line) = real_time(n, cores.max(1));
        println!(
            "real time: {line}: {}",
            if ok { "keeps up" } else { "falls behind" }
        );
        if !ok {
            break;
        }
        best = n;
    }
    println!(
        "real time: {best} characters of 4800 faces play at 30 motion fps (target 8: {:.2}x)",
        best as f64 / 8.0
    );
}
