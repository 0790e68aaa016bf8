//! Playback cost in a headless app with the shipped weights:
//! 1. main-thread time per character per tick (the plugin's systems: copy, interpolate,
//!    upload) for 5k-vertex characters, against the 0.1 ms target;
//! 2. how many 5k-face characters play in real time at 30 motion fps on this machine,
//!    against the target of 8;
//! 3. (first) the time to get 8 instances of one mesh ready against one, which share one
//!    preparation;
//! 4. (with `-- --swarm`, alone) 64 characters of distinct 4,800-face meshes spawned in one
//!    tick: the main thread's tick at the 99th percentile while they are prepared, against
//!    the 4 ms target, and resident memory per character.
//! 5. (with `-- --live`, alone) 4 characters of 4,800 faces following a live skeleton that a
//!    system animates every tick: from a pose being read to its frame on screen, at the
//!    95th percentile, against the 100 ms target (the skeleton is read at 30 fps, so a pose
//!    waits up to a thirtieth of a second more to be read), on the plugin's default workers
//!    and on one per core.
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
        let m = app
            .world_mut()
            .resource_mut::<Assets<Mesh>>()
            .add(mesh_from_trimesh(mesh));
        app.world_mut().spawn((
            Mesh3d(m),
            Transform::from_xyz(i as f32, 0.0, 0.0),
            TemporalJacobianAnimator::new(player),
        ));
    }
    player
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
        let m = app
            .world_mut()
            .resource_mut::<Assets<Mesh>>()
            .add(mesh_from_trimesh(&mesh));
        app.world_mut().spawn((
            Mesh3d(m),
            Transform::from_xyz(i as f32, 0.0, 0.0),
            TemporalJacobianAnimator::new(player),
        ));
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
        "swarm: {characters} distinct 4800-face characters spawned in one tick, {made} \
         preparations, all ready after {ready:.1?} ({ticks} ticks): tick p99 {w99:.2} ms (worst \
         {wmax:.2}), the plugin's main-thread share p99 {p99p:.2} ms (worst {pmax:.2}), target \
         4 ms: {:.2}x; resident memory {:.1} MB more after 3 s of play, {:.2} MB per character",
        4.0 / w99,
        after.saturating_sub(before) as f64 / 1e6,
        after.saturating_sub(before) as f64 / 1e6 / characters as f64,
    );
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
        // The plugin's default (one less than the cores), then every core.
        live(4, TemporalJacobianPlugin::default().worker_threads);
        live(4, cores);
        return;
    }
    if std::env::args().any(|a| a == "--swarm") {
        swarm(64, cores);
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
