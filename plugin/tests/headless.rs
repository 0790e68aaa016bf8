//! The plugin in a headless Bevy app: real weights, real clips, real worker threads.

use bevy::asset::RenderAssetUsages;
use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
use bevy::mesh::{MeshPlugin, PrimitiveTopology, VertexAttributeValues};
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_trj::prelude::*;
use bevy_trj::{TemporalJacobianSettings, mesh_from_trimesh, timeline_frame};
use glam::{DQuat, DVec3};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use trj::mesh::{CANONICAL_HEIGHT, PrepareOptions, Surface, TriMesh, shapes};
use trj::runtime::inference::Animator;

const TICK: f64 = 1.0 / 30.0;

fn app(workers: usize, frames_ahead: usize) -> App {
    app_with_budget(workers, frames_ahead, bevy_trj::DEFAULT_FACE_BUDGET)
}

fn app_with_budget(workers: usize, frames_ahead: usize, face_budget: usize) -> App {
    app_at(
        concat!(env!("CARGO_MANIFEST_DIR"), "/.."),
        workers,
        frames_ahead,
        face_budget,
    )
}

/// An app whose assets are read from the folder `root`.
fn app_at(root: &str, workers: usize, frames_ahead: usize, face_budget: usize) -> App {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin {
            file_path: root.into(),
            ..default()
        },
        TransformPlugin,
        MeshPlugin,
        TemporalJacobianPlugin {
            worker_threads: workers,
            frames_ahead,
            face_budget,
        },
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(
        TICK,
    )));
    app
}

/// The networks of the shipped weights, as the plugin holds them.
fn shipped_model(app: &App) -> Arc<trj::nn::model::TrjModel> {
    app.world()
        .resource::<Assets<TrjWeights>>()
        .get(&DEFAULT_WEIGHTS)
        .unwrap()
        .model
        .clone()
}

fn clip(name: &str) -> MotionClip {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/motions");
    let path = std::fs::read_dir(dir.join(name))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "bvh"))
        .unwrap();
    MotionClip::from_bvh(&std::fs::read_to_string(&path).unwrap(), name).unwrap()
}

/// A tall ellipsoid: something body-sized the model can move.
fn capsule(subdivisions: u32) -> TriMesh {
    let mut m = shapes::icosphere(subdivisions, 1.0);
    for p in &mut m.positions {
        *p = DVec3::new(p.x * 0.25, p.y * 0.85 + 0.85, p.z * 0.15);
    }
    m
}

fn positions(app: &App, entity: Entity) -> Vec<[f32; 3]> {
    let handle = app.world().get::<Mesh3d>(entity).unwrap().0.clone();
    let mesh = app.world().resource::<Assets<Mesh>>().get(&handle).unwrap();
    match mesh.attribute(Mesh::ATTRIBUTE_POSITION).unwrap() {
        VertexAttributeValues::Float32x3(v) => v.clone(),
        _ => unreachable!(),
    }
}

fn normals(app: &App, entity: Entity) -> Vec<[f32; 3]> {
    let handle = app.world().get::<Mesh3d>(entity).unwrap().0.clone();
    let mesh = app.world().resource::<Assets<Mesh>>().get(&handle).unwrap();
    match mesh.attribute(Mesh::ATTRIBUTE_NORMAL).unwrap() {
        VertexAttributeValues::Float32x3(v) => v.clone(),
        _ => unreachable!(),
    }
}

fn max_distance(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(a, b)| Vec3::from(*a).distance(Vec3::from(*b)))
        .fold(0.0, f32::max)
}

fn status(app: &App, entity: Entity) -> AnimatorStatus {
    app.world().get::<AnimatorStatus>(entity).cloned().unwrap()
}

fn stats(app: &App, entity: Entity) -> bevy_trj::CharacterStats {
    app.world()
        .resource::<TemporalJacobianStats>()
        .characters
        .get(&entity)
        .cloned()
        .unwrap_or_default()
}

/// Ticks about as fast as the clock, a thirtieth of a second of motion each, until `done`,
/// or panics after `limit`.
fn run_until(app: &mut App, limit: Duration, what: &str, mut done: impl FnMut(&mut App) -> bool) {
    let start = Instant::now();
    while !done(app) {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        let tick = Instant::now();
        app.update();
        std::thread::sleep(Duration::from_secs_f64(TICK).saturating_sub(tick.elapsed()));
    }
}

fn spawn_player(app: &mut App, clip: MotionClip, paused: bool) -> (Entity, Handle<MotionClip>) {
    let handle = app
        .world_mut()
        .resource_mut::<Assets<MotionClip>>()
        .add(clip);
    let player = app
        .world_mut()
        .spawn(MotionPlayer {
            paused,
            ..MotionPlayer::new(handle.clone())
        })
        .id();
    (player, handle)
}

fn spawn_character(app: &mut App, mesh: &TriMesh, source: Entity, at: Vec3) -> Entity {
    let handle = app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .add(mesh_from_trimesh(mesh));
    app.world_mut()
        .spawn((
            Mesh3d(handle),
            Transform::from_translation(at),
            TemporalJacobianAnimator::new(source),
        ))
        .id()
}

fn unpause(app: &mut App, player: Entity) {
    app.world_mut()
        .get_mut::<MotionPlayer>(player)
        .unwrap()
        .paused = false;
}

#[test]
fn vertex_buffer_follows_direct_inference_every_tick() {
    follows_direct_inference(None);
}

#[test]
fn over_the_face_budget_a_proxy_animates_every_vertex() {
    follows_direct_inference(Some(400));
}

/// The character's vertex buffer tick by tick against the model's own inference API on the
/// same mesh and frames (through a proxy when `face_budget` is below its 1,280 faces).
fn follows_direct_inference(face_budget: Option<usize>) {
    let mut app = app_with_budget(1, 96, face_budget.unwrap_or(bevy_trj::DEFAULT_FACE_BUDGET));
    let walk = clip("walk");
    // What a looping player plays.
    let motion = walk.timeline(true).clone();
    let (player, _) = spawn_player(&mut app, walk, true);
    // As the plugin reads it back from the Bevy mesh: f32 positions (the proxy's decimation
    // may choose differently on positions a rounding apart).
    let mut mesh = capsule(3);
    for p in &mut mesh.positions {
        *p = p.as_vec3().as_dvec3();
    }
    let character = spawn_character(&mut app, &mesh, player, Vec3::ZERO);
    let rest = positions(&app, character);
    run_until(
        &mut app,
        Duration::from_secs(120),
        "96 frames ahead",
        |app| stats(app, character).frames_buffered >= 96,
    );
    assert_eq!(status(&app, character), AnimatorStatus::Ready);
    let s = stats(&app, character);
    assert_eq!(s.surface_faces, mesh.triangles.len());
    match face_budget {
        Some(b) => assert!(s.faces <= b + b / 10, "the networks see {} faces", s.faces),
        None => assert_eq!(s.faces, mesh.triangles.len()),
    }
    let weights = shipped_model(&app);
    let surface = Surface::prepare(&mesh, &PrepareOptions::default()).unwrap();
    let mut direct = match face_budget {
        Some(b) => Animator::with_face_budget(weights, surface, b).unwrap(),
        None => Animator::new(weights, surface).unwrap(),
    };
    let frames: Vec<_> = (0..96).map(|k| timeline_frame(&motion, true, k)).collect();
    let mut expected = Vec::new();
    for (w, chunk) in frames.chunks(32).enumerate() {
        let poses: Vec<_> = chunk.iter().map(|f| direct.pose_features(f)).collect();
        for (i, x) in direct.next_window(&poses).unwrap().iter().enumerate() {
            let root = RootMotion::Full.transform(
                &motion,
                &frames[w * 32 + i],
                &motion.frames()[0],
                CANONICAL_HEIGHT,
            );
            expected.push(direct.to_imported(x, root.as_ref()));
        }
    }
    unpause(&mut app, player);
    let mut previous = positions(&app, character);
    assert!(
        max_distance(&previous, &rest) > 1e-3,
        "ready: no longer the rest pose"
    );
    let mut moves = Vec::new();
    let centroid = |p: &[[f32; 3]]| p.iter().map(|&v| Vec3::from(v)).sum::<Vec3>() / p.len() as f32;
    let start = centroid(&rest);
    let mut travelled = Vec::new();
    for tick in 1..90 {
        app.update();
        let now = positions(&app, character);
        let moved = max_distance(&now, &previous);
        moves.push(moved);
        travelled.push(centroid(&now).xz().distance(start.xz()));
        assert!(moved > 1e-5, "tick {tick}: the buffer changed");
        let want: Vec<[f32; 3]> = expected[tick]
            .iter()
            .map(|p| p.to_array().map(|v| v as f32))
            .collect();
        let error = max_distance(&now, &want);
        assert!(error < 1e-4, "tick {tick}: {error} m from direct inference");
        previous = now;
    }
    // The walk loops at tick `motion.len()`: across it the mesh moves on as it walks, no
    // further in a tick than the walk moves it, and walks on instead of going back to
    // where it started.
    let wrap = motion.len();
    let walking = moves[..wrap - 10].iter().copied().fold(0.0, f32::max);
    let across = moves[wrap - 10..wrap + 3]
        .iter()
        .copied()
        .fold(0.0, f32::max);
    eprintln!("largest move of a tick {walking} m walking, {across} m across the loop");
    assert!(
        across < 1.5 * walking,
        "{across} m across the loop, {walking} walking"
    );
    assert!(
        travelled[wrap + 2] > travelled[wrap - 3],
        "back towards the start: {:?}",
        &travelled[wrap - 3..]
    );
    // Normals are unit length, and on the whole point outwards.
    let normals = normals(&app, character);
    let centre = previous.iter().map(|&p| Vec3::from(p)).sum::<Vec3>() / previous.len() as f32;
    let mut outwards = 0;
    for (n, p) in normals.iter().zip(&previous) {
        assert!((Vec3::from(*n).length() - 1.0).abs() < 1e-3);
        outwards += (Vec3::from(*n).dot(Vec3::from(*p) - centre) > 0.0) as usize;
    }
    assert!(
        outwards * 10 > normals.len() * 9,
        "{outwards} of {}",
        normals.len()
    );
    let s = stats(&app, character);
    assert_eq!(s.stalls, 0, "{s:?}");
    assert!(s.windows_computed >= 3, "{s:?}");
}

#[test]
fn slow_inference_holds_the_pose_and_every_character_gets_ready() {
    // One worker for four large characters: far slower than the timeline, which advances a
    // thirtieth of a second per tick whatever the wall time, a tick every millisecond or two
    // (32 ticks take less than four windows' compute). (That the main thread never
    // waits for a worker is shown without a clock by the plugin's own test
    // `a_held_worker_never_holds_up_the_main_thread`.)
    let mut app = app(1, 64);
    let (player, _) = spawn_player(&mut app, clip("jumping_jacks"), false);
    let mesh = capsule(3);
    let a = spawn_character(&mut app, &mesh, player, Vec3::ZERO);
    let others: Vec<Entity> = (1..4)
        .map(|i| spawn_character(&mut app, &mesh, player, Vec3::X * i as f32))
        .collect();
    let mut ticks = 0;
    let mut changes = 0;
    let mut holds = 0;
    let mut previous = positions(&app, a);
    let start = Instant::now();
    while ticks < 2_000 || stats(&app, a).windows_computed < 3 {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "no windows computed"
        );
        app.update();
        ticks += 1;
        std::thread::sleep(Duration::from_millis(1));
        let now = positions(&app, a);
        if max_distance(&now, &previous) > 0.0 {
            changes += 1;
        } else if stats(&app, a).stalls > 0 {
            holds += 1;
        }
        previous = now;
    }
    let s = stats(&app, a);
    eprintln!("{ticks} ticks; {s:?}; changes {changes}, holds {holds}");
    for &o in &others {
        assert_eq!(status(&app, o), AnimatorStatus::Ready);
    }
    assert!(
        s.stalls > 0 && holds > 0,
        "inference this slow must stall: {s:?}"
    );
    assert!(changes > 0, "the character moves when windows arrive");
}

#[test]
fn switching_motion_blends_without_a_jump() {
    let mut app = app(1, 64);
    let (player, _) = spawn_player(&mut app, clip("walk"), false);
    let jacks = app
        .world_mut()
        .resource_mut::<Assets<MotionClip>>()
        .add(clip("jumping_jacks"));
    let character = spawn_character(&mut app, &capsule(2), player, Vec3::ZERO);
    app.world_mut()
        .get_mut::<TemporalJacobianAnimator>(character)
        .unwrap()
        .root_motion = RootMotion::InPlace;
    let mut switched = Vec::new();
    let mut cursor = app
        .world()
        .resource::<Messages<MotionSwitched>>()
        .get_cursor();
    // Moves are measured per motion frame (the mesh's move over the playhead's advance since
    // the mesh last moved), so how fast the app happens to tick does not enter: a tick that
    // covers two frames moves twice as far.
    let playhead = |app: &App| app.world().get::<MotionPlayer>(player).unwrap().time * 30.0;
    // Steady playback first: the fastest the clip itself moves the mesh.
    let mut steady = 0.0f32;
    let mut previous: Option<(Vec<[f32; 3]>, f64)> = None;
    let mut shown = 0;
    run_until(
        &mut app,
        Duration::from_secs(120),
        "steady walking",
        |app| {
            let now = positions(app, character);
            if stats(app, character).windows_computed >= 1 {
                match &previous {
                    Some((p, _)) if *p == now => {}
                    Some((p, at)) => {
                        let frames = (playhead(app) - at).max(1e-3) as f32;
                        steady = steady.max(max_distance(&now, p) / frames);
                        previous = Some((now, playhead(app)));
                        shown += 1;
                    }
                    None => previous = Some((now, playhead(app))),
                }
            }
            shown > 60
        },
    );
    app.world_mut()
        .get_mut::<MotionPlayer>(player)
        .unwrap()
        .switch(jacks.clone());
    let before = positions(&app, character);
    // Per move after the switch: distance per motion frame.
    let mut speeds = Vec::new();
    let mut previous = (before.clone(), playhead(&app));
    let mut ticks = 0;
    run_until(
        &mut app,
        Duration::from_secs(120),
        "the new motion",
        |app| {
            let now = positions(app, character);
            if now != previous.0 {
                let frames = (playhead(app) - previous.1).max(1e-3) as f32;
                speeds.push(max_distance(&now, &previous.0) / frames);
                previous = (now, playhead(app));
            }
            let messages = app.world().resource::<Messages<MotionSwitched>>();
            switched.extend(cursor.read(messages).map(|m| m.entity));
            ticks += 1;
            // Enough moves of the new motion that its last 20 come well after the blend,
            // however long a loaded machine keeps the worker behind the playhead.
            stats(app, character).windows_computed >= 4 && ticks > 60 && speeds.len() >= 40
        },
    );
    let worst = speeds.iter().copied().fold(0.0f32, f32::max);
    // The new clip's own motion, well after the blend.
    let steady = speeds[speeds.len() - 20..]
        .iter()
        .copied()
        .fold(steady, f32::max);
    let after = positions(&app, character);
    let change = max_distance(&after, &before);
    eprintln!(
        "steady {steady} m/frame, switch worst {worst} m/frame, overall change {change}; {:?}",
        stats(&app, character)
    );
    assert_eq!(switched, vec![character]);
    assert!(change > steady, "the pose really changed: {change}");
    let blend = 6.0;
    assert!(
        worst <= (2.0 * steady).max(1.6 * change / blend),
        "a jump of {worst} m per frame (steady {steady}, change {change})"
    );
    assert_eq!(stats(&app, character).switches, 1);
}

#[test]
fn a_broken_mesh_fails_alone() {
    let mut app = app(2, 64);
    let (player, _) = spawn_player(&mut app, clip("walk"), false);
    let good = spawn_character(&mut app, &capsule(2), player, Vec3::ZERO);
    // Every triangle degenerate: preparation on the worker fails.
    let mut flat = capsule(2);
    for p in &mut flat.positions {
        *p = DVec3::new(p.x, 0.0, 0.0);
    }
    let degenerate = spawn_character(&mut app, &flat, player, Vec3::X);
    // Not triangles at all: gathering fails on the main thread.
    let lines = app.world_mut().resource_mut::<Assets<Mesh>>().add(
        Mesh::new(PrimitiveTopology::LineList, RenderAssetUsages::default())
            .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, vec![[0.0f32; 3], [0.0, 1.0, 0.0]]),
    );
    let lines = app
        .world_mut()
        .spawn((
            Mesh3d(lines),
            Transform::default(),
            TemporalJacobianAnimator::new(player),
        ))
        .id();
    let other = spawn_character(&mut app, &capsule(1), player, Vec3::NEG_X);
    // Weights whose every number is NaN (the header, with its architecture, intact): the
    // first window is non-finite.
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../model/weights/trj.safetensors"
    );
    let mut bytes = std::fs::read(path).unwrap();
    let header = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    bytes[header..].fill(0xff);
    let nan = TrjWeights::from_bytes(bytes, "NaN weights").unwrap();
    let nan = app
        .world_mut()
        .resource_mut::<Assets<TrjWeights>>()
        .add(nan);
    let poisoned = spawn_character(&mut app, &capsule(1), player, Vec3::Z);
    app.world_mut()
        .get_mut::<TemporalJacobianAnimator>(poisoned)
        .unwrap()
        .model = nan;
    let mut failures = Vec::new();
    let mut moved = 0;
    let mut previous = positions(&app, good);
    let mut cursor = app
        .world()
        .resource::<Messages<AnimatorFailed>>()
        .get_cursor();
    run_until(
        &mut app,
        Duration::from_secs(120),
        "the good ones to move",
        |app| {
            let messages = app.world().resource::<Messages<AnimatorFailed>>();
            failures.extend(cursor.read(messages).map(|m| (m.entity, m.reason.clone())));
            let now = positions(app, good);
            if max_distance(&now, &previous) > 0.0 {
                moved += 1;
            }
            previous = now;
            moved > 10 && stats(app, other).windows_computed >= 2
        },
    );
    let mut failed: Vec<Entity> = failures.iter().map(|f| f.0).collect();
    failed.sort();
    let mut want = vec![degenerate, lines, poisoned];
    want.sort();
    assert_eq!(failed, want, "{failures:?}");
    for (e, reason) in &failures {
        assert!(!reason.is_empty());
        assert!(matches!(status(&app, *e), AnimatorStatus::Failed(_)));
    }
    assert!(
        failures
            .iter()
            .any(|(e, r)| *e == lines && r.contains("triangle")),
        "{failures:?}"
    );
    assert_eq!(status(&app, good), AnimatorStatus::Ready);
    assert_eq!(status(&app, other), AnimatorStatus::Ready);
}

#[test]
fn sixty_four_characters_play_and_half_despawn_cleanly() {
    let mut app = app(2, 64);
    let (player, _) = spawn_player(&mut app, clip("hop"), false);
    let mesh = capsule(1);
    let characters: Vec<Entity> = (0..64)
        .map(|i| {
            let at = Vec3::new((i % 8) as f32, 0.0, (i / 8) as f32);
            spawn_character(&mut app, &mesh, player, at)
        })
        .collect();
    run_until(
        &mut app,
        Duration::from_secs(240),
        "all 64 to play",
        |app| {
            characters
                .iter()
                .all(|&c| stats(app, c).windows_computed >= 1)
        },
    );
    let model = shipped_model(&app);
    let meshes_before = app.world().resource::<Assets<Mesh>>().len();
    // Despawn half while their next windows are being computed.
    for &c in &characters[..32] {
        app.world_mut().despawn(c);
    }
    let kept = &characters[32..];
    let before: Vec<_> = kept.iter().map(|&c| positions(&app, c)).collect();
    let mut moved = vec![false; kept.len()];
    run_until(
        &mut app,
        Duration::from_secs(240),
        "workers to let go, and every character left to move",
        |app| {
            for (i, &c) in kept.iter().enumerate() {
                moved[i] |= max_distance(&positions(app, c), &before[i]) > 0.0;
            }
            // Ours, the asset's, the 32 characters still alive and the one preparation of
            // their mesh they share.
            Arc::strong_count(&model) == 2 + 32 + 1 && moved.iter().all(|&m| m)
        },
    );
    for &c in kept {
        assert_eq!(status(&app, c), AnimatorStatus::Ready);
    }
    let stats = app.world().resource::<TemporalJacobianStats>();
    assert_eq!(stats.characters.len(), 32);
    // Each despawned character's own copy of its mesh is gone with it.
    let meshes_after = app.world().resource::<Assets<Mesh>>().len();
    // (Its own copy of its mesh, and the original it was spawned with.)
    assert_eq!(
        meshes_before - meshes_after,
        64,
        "{meshes_before} -> {meshes_after}"
    );
    assert_eq!(
        app.world()
            .resource::<TemporalJacobianSettings>()
            .worker_threads,
        2
    );
}

#[test]
fn a_hierarchy_with_a_skinned_part_animates_as_one_character_until_the_animator_is_removed() {
    let mut app = app(1, 64);
    let walk = clip("walk");
    // What a looping player plays.
    let motion = walk.timeline(true).clone();
    let (player, _) = spawn_player(&mut app, walk, true);
    let body = capsule(2);
    // A head above the body, a separate component, skinned to a joint that lifts it 1.2 m
    // in its bind pose.
    let head_raw = shapes::icosphere(1, 0.1);
    let mut head_mesh = mesh_from_trimesh(&head_raw);
    let n = head_raw.positions.len();
    head_mesh.insert_attribute(
        Mesh::ATTRIBUTE_JOINT_INDEX,
        VertexAttributeValues::Uint16x4(vec![[0; 4]; n]),
    );
    head_mesh.insert_attribute(
        Mesh::ATTRIBUTE_JOINT_WEIGHT,
        vec![[1.0f32, 0.0, 0.0, 0.0]; n],
    );
    let world = app.world_mut();
    let body_handle = world
        .resource_mut::<Assets<Mesh>>()
        .add(mesh_from_trimesh(&body));
    let head_handle = world.resource_mut::<Assets<Mesh>>().add(head_mesh);
    let (body_handle_kept, head_handle_kept) = (body_handle.clone(), head_handle.clone());
    let bindposes = world
        .resource_mut::<Assets<SkinnedMeshInverseBindposes>>()
        .add(SkinnedMeshInverseBindposes::from(vec![Mat4::IDENTITY]));
    let root = world
        .spawn((
            Transform::from_xyz(3.0, 0.0, 0.0).with_scale(Vec3::splat(2.0)),
            Visibility::default(),
            TemporalJacobianAnimator {
                root_motion: RootMotion::Off,
                ..TemporalJacobianAnimator::new(player)
            },
        ))
        .id();
    let joint = world
        .spawn((Transform::from_xyz(0.0, 1.95, 0.0), ChildOf(root)))
        .id();
    let body_entity = world
        .spawn((
            Mesh3d(body_handle),
            Transform::from_xyz(0.0, 0.0, 0.0),
            ChildOf(root),
        ))
        .id();
    let head_entity = world
        .spawn((
            Mesh3d(head_handle),
            // Ignored for a skinned mesh until the skin is taken off.
            Transform::from_xyz(0.0, 0.5, 0.0),
            SkinnedMesh {
                inverse_bindposes: bindposes,
                joints: vec![joint],
            },
            ChildOf(body_entity),
        ))
        .id();
    run_until(&mut app, Duration::from_secs(120), "the frames", |app| {
        stats(app, root).frames_buffered >= 64
    });
    assert!(
        app.world().get::<SkinnedMesh>(head_entity).is_none(),
        "the rig is ignored"
    );
    // Direct inference on the character as it stands in the root's space.
    let mut head_root = head_raw.clone();
    for p in &mut head_root.positions {
        *p += DVec3::new(0.0, 1.95, 0.0);
    }
    let all = shapes::concat(&[body.clone(), head_root]);
    let model = shipped_model(&app);
    let mut direct = Animator::new(
        model,
        Surface::prepare(&all, &PrepareOptions::default()).unwrap(),
    )
    .unwrap();
    let poses: Vec<_> = (0..32)
        .map(|k| direct.pose_features(&timeline_frame(&motion, true, k)))
        .collect();
    let window = direct.next_window(&poses).unwrap();
    let nb = body.positions.len();
    // Frame `k` of direct inference, split into the body's and the head's vertices (the
    // head mesh's own space is 0.5 m above the body's).
    let want = |k: usize| {
        let frame = direct.to_imported(&window[k], None);
        let f32s = |p: &DVec3| p.to_array().map(|v| v as f32);
        let body: Vec<_> = frame[..nb].iter().map(f32s).collect();
        let head: Vec<_> = frame[nb..]
            .iter()
            .map(|p| f32s(&(*p - DVec3::new(0.0, 0.5, 0.0))))
            .collect();
        (body, head)
    };
    let (body_now, head_now) = (positions(&app, body_entity), positions(&app, head_entity));
    let (body_want, head_want) = want(0);
    assert!(max_distance(&body_now, &body_want) < 1e-4);
    assert!(max_distance(&head_now, &head_want) < 1e-4);
    // Playing on, both parts stay exactly where direct inference on the whole character
    // puts them, the head carried by the body's deformation at its anchor (the timeline
    // advances a frame per tick).
    unpause(&mut app, player);
    for _ in 0..30 {
        app.update();
    }
    let (body_later, head_later) = (positions(&app, body_entity), positions(&app, head_entity));
    let (body_want, head_want) = want(30);
    assert!(max_distance(&body_later, &body_want) < 1e-4);
    assert!(max_distance(&head_later, &head_want) < 1e-4);
    // ...and the head really moved with it, not held still.
    assert!(
        max_distance(&head_later, &head_now) > 1e-3,
        "the head moves ({} m)",
        max_distance(&head_later, &head_now)
    );
    // Taking the animator off puts the original meshes and the skin back, and the
    // character stops being animated.
    app.world_mut()
        .entity_mut(root)
        .remove::<TemporalJacobianAnimator>();
    app.update();
    assert_eq!(
        app.world().get::<Mesh3d>(body_entity).unwrap().0,
        body_handle_kept
    );
    assert_eq!(
        app.world().get::<Mesh3d>(head_entity).unwrap().0,
        head_handle_kept
    );
    assert!(
        app.world().get::<SkinnedMesh>(head_entity).is_some(),
        "the skin is back"
    );
    assert!(app.world().get::<AnimatorStatus>(root).is_none());
    let body_rest: Vec<[f32; 3]> = body
        .positions
        .iter()
        .map(|p| p.to_array().map(|v| v as f32))
        .collect();
    for _ in 0..5 {
        app.update();
        assert_eq!(positions(&app, body_entity), body_rest);
    }
    assert!(
        !app.world()
            .resource::<TemporalJacobianStats>()
            .characters
            .contains_key(&root)
    );
}

#[test]
fn clips_and_weights_load_through_the_asset_server() {
    let mut app = app(1, 64);
    let assets = app.world().resource::<AssetServer>().clone();
    let walk: Handle<MotionClip> = assets.load("assets/motions/walk/cmu_02_01_walk.bvh");
    let weights: Handle<TrjWeights> = assets.load("model/weights/njf.safetensors");
    let broken: Handle<MotionClip> = assets.load("model/tests/data/bvh_bad/bad_number.bvh");
    run_until(&mut app, Duration::from_secs(60), "the assets", |app| {
        let clips = app.world().resource::<Assets<MotionClip>>();
        let w = app.world().resource::<Assets<TrjWeights>>();
        clips.get(&walk).is_some()
            && w.get(&weights).is_some()
            && assets.load_state(&broken).is_failed()
    });
    let clip = app
        .world()
        .resource::<Assets<MotionClip>>()
        .get(&walk)
        .unwrap()
        .clone();
    assert!(clip.motion().len() > 30, "{} frames", clip.motion().len());
    assert!(clip.report.is_some());
    let w = app
        .world()
        .resource::<Assets<TrjWeights>>()
        .get(&weights)
        .unwrap()
        .clone();
    assert_eq!(w.metadata.config.kind, trj::nn::model::ModelKind::Njf);
}

#[test]
fn a_clip_loads_with_the_captures_one_frame_pops_mended() {
    use trj::motion::{Frame, Motion, Skeleton};
    let sk = Skeleton::with_height(1.7).unwrap();
    let frames: Vec<Frame> = (0..20)
        .map(|i| {
            let mut f = Frame::rest(&sk);
            f.rotations[1] = DQuat::from_rotation_x((3.0 * i as f64).to_radians());
            if i == 9 {
                f.rotations[1] = DQuat::from_rotation_y(140f64.to_radians()) * f.rotations[1];
            }
            f
        })
        .collect();
    let captured = Motion::new(30.0, sk, frames).unwrap();
    assert_eq!(captured.pops(60.0).len(), 1);
    let text = trj::motion::export::to_bvh_string(&captured);
    let clip = MotionClip::from_bvh(&text, "popping").unwrap();
    assert!(clip.motion().pops(60.0).is_empty());
    let report = clip.report.unwrap();
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("frame 9") && w.contains("mended")),
        "{:?}",
        report.warnings
    );
}

#[test]
fn a_character_modelled_in_an_a_pose_is_measured_unless_its_pose_is_given() {
    // (And one with no arms to measure is reported so, and read as it is.)
    use trj::motion::Skeleton;
    use trj::synth::{Body, BodyOptions, Variant, body::sample_beta};
    let body = Body::generate(&BodyOptions {
        beta: sample_beta(77, 0),
        variant: Variant::Human,
        faces: 900,
    })
    .unwrap();
    let mesh = body.posed(
        &RestPose::arms_down(45.0)
            .unwrap()
            .to_frame(&Skeleton::canonical()),
    );
    let mut app = app(2, 64);
    let (player, _) = spawn_player(&mut app, clip("jumping_jacks"), false);
    let measured = spawn_character(&mut app, &mesh, player, Vec3::ZERO);
    let given = spawn_character(&mut app, &mesh, player, Vec3::X);
    app.world_mut()
        .get_mut::<TemporalJacobianAnimator>(given)
        .unwrap()
        .rest_pose = Some(RestPose::T_POSE);
    // A person-sized column has no arms to measure: unknown, read as it is.
    let mut column = shapes::icosphere(3, 0.5);
    for p in &mut column.positions {
        *p = DVec3::new(p.x * 0.4, (p.y + 0.5) * 1.7, p.z * 0.3);
    }
    let armless = spawn_character(&mut app, &column, player, Vec3::NEG_X);
    let mut cursor = app
        .world()
        .resource::<Messages<AnimatorReady>>()
        .get_cursor();
    let mut ready = Vec::new();
    run_until(
        &mut app,
        Duration::from_secs(120),
        "all three to move",
        |app| {
            let messages = app.world().resource::<Messages<AnimatorReady>>();
            ready.extend(
                cursor
                    .read(messages)
                    .map(|m| (m.entity, m.rest_pose, m.rest_estimate)),
            );
            [measured, given, armless]
                .iter()
                .all(|&e| stats(app, e).windows_computed >= 2)
        },
    );
    let pose_of = |e: Entity| ready.iter().find(|r| r.0 == e).unwrap().1;
    let estimate_of = |e: Entity| ready.iter().find(|r| r.0 == e).unwrap().2;
    for d in pose_of(measured).arm_degrees() {
        assert!((d - 45.0).abs() < 4.0, "measured arms {d} degrees down");
    }
    assert_eq!(
        estimate_of(measured),
        RestEstimate::Measured(pose_of(measured))
    );
    assert!(pose_of(given).is_t_pose());
    // The mesh is measured even when its pose is given.
    assert_eq!(estimate_of(given), estimate_of(measured));
    assert_eq!(estimate_of(armless), RestEstimate::Unknown);
    assert!(pose_of(armless).is_t_pose());
    // The same mesh and frame, arms turned from different rests: the buffers differ.
    let apart = max_distance(&positions(&app, measured), &positions(&app, given));
    assert!(apart > 0.05, "{apart} m");
}

#[test]
fn instances_of_one_mesh_share_one_preparation_and_play_their_own_clips() {
    let mut app = app(2, 32);
    let (walk, _) = spawn_player(&mut app, clip("walk"), true);
    let (jacks, _) = spawn_player(&mut app, clip("jumping_jacks"), true);
    let body = capsule(2);
    // Three instances of one mesh, each its own Bevy mesh asset (equal by content), on two
    // clips, and one other mesh.
    let a = spawn_character(&mut app, &body, walk, Vec3::ZERO);
    let b = spawn_character(&mut app, &body, walk, Vec3::X);
    let c = spawn_character(&mut app, &body, jacks, Vec3::X * 2.0);
    let other = spawn_character(&mut app, &capsule(1), jacks, Vec3::X * 3.0);
    let all = [a, b, c, other];
    let ready = |app: &mut App| {
        all.iter().all(|&e| {
            status(app, e) == AnimatorStatus::Ready && stats(app, e).frames_buffered >= 32
        })
    };
    run_until(&mut app, Duration::from_secs(120), "four characters", ready);
    let preparations = |app: &App| app.world().resource::<TemporalJacobianStats>().preparations;
    assert_eq!(preparations(&app), 2, "two meshes, two preparations");
    for player in [walk, jacks] {
        unpause(&mut app, player);
    }
    for _ in 0..10 {
        app.update();
    }
    // Same clip and time, same vertices (each in its own local space); another clip moves
    // the same mesh otherwise.
    assert_eq!(positions(&app, a), positions(&app, b));
    let apart = max_distance(&positions(&app, a), &positions(&app, c));
    assert!(apart > 0.05, "walk and jumping jacks {apart} m apart");

    // A later instance takes the preparation of the ones alive.
    let d = spawn_character(&mut app, &body, jacks, Vec3::X * 4.0);
    run_until(
        &mut app,
        Duration::from_secs(120),
        "a fifth character",
        |app| status(app, d) == AnimatorStatus::Ready,
    );
    assert_eq!(preparations(&app), 2);
    // Once every character of a mesh is gone, so is its preparation. Paused and with their
    // frames ahead computed, none has a window on a worker (which would hold it a while).
    for player in [walk, jacks] {
        app.world_mut()
            .get_mut::<MotionPlayer>(player)
            .unwrap()
            .paused = true;
    }
    run_until(&mut app, Duration::from_secs(120), "frames ahead", |app| {
        [a, b, c, d]
            .iter()
            .all(|&e| stats(app, e).frames_buffered >= 32)
    });
    for e in [a, b, c, d] {
        app.world_mut().despawn(e);
    }
    app.update();
    let e = spawn_character(&mut app, &body, walk, Vec3::ZERO);
    run_until(
        &mut app,
        Duration::from_secs(120),
        "the mesh again",
        |app| status(app, e) == AnimatorStatus::Ready,
    );
    assert_eq!(
        preparations(&app),
        3,
        "prepared again after all its instances went"
    );
}

#[test]
fn faults_through_the_real_paths_fail_alone_and_lose_nothing() {
    // Damaged weights and clips as a player drops them into a game's asset folder.
    let root = std::env::temp_dir().join(format!("trj_faults_{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/weights/njf.safetensors");
    let good = std::fs::read(&weights).unwrap();
    let header = |bytes: &[u8]| 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    // The same bytes with one piece of the header's text swapped for another as long.
    let edited = |from: &str, to: &str| {
        assert_eq!(from.len(), to.len());
        let mut bytes = good.clone();
        let end = header(&bytes);
        let at = bytes[8..end]
            .windows(from.len())
            .position(|w| w == from.as_bytes())
            .unwrap_or_else(|| panic!("{from} is not in the header"));
        bytes[8 + at..8 + at + from.len()].copy_from_slice(to.as_bytes());
        bytes
    };
    let files: [(&str, Vec<u8>); 5] = [
        ("good.safetensors", good.clone()),
        ("truncated.safetensors", good[..good.len() / 2].to_vec()),
        (
            "version.safetensors",
            edited("\"format_version\":\"1\"", "\"format_version\":\"7\""),
        ),
        (
            "shape.safetensors",
            edited("pose_dim\\\":126", "pose_dim\\\":127"),
        ),
        (
            "nan.bvh",
            std::fs::read(
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../model/tests/data/bvh_bad/nan_value.bvh"),
            )
            .unwrap(),
        ),
    ];
    for (name, bytes) in &files {
        std::fs::write(root.join(name), bytes).unwrap();
    }
    let mut app = app_at(root.to_str().unwrap(), 2, 64, bevy_trj::DEFAULT_FACE_BUDGET);
    let assets = app.world().resource::<AssetServer>().clone();
    let weights: Vec<Handle<TrjWeights>> =
        files[..4].iter().map(|(n, _)| assets.load(*n)).collect();
    let nan: Handle<MotionClip> = assets.load("nan.bvh");
    run_until(&mut app, Duration::from_secs(60), "the files", |_| {
        weights
            .iter()
            .all(|w| assets.is_loaded(w) || assets.load_state(w).is_failed())
            && assets.load_state(&nan).is_failed()
    });
    assert!(assets.is_loaded(&weights[0]));
    let reason = |h: &Handle<TrjWeights>| match assets.load_state(h) {
        bevy::asset::LoadState::Failed(e) => e.to_string(),
        other => panic!("{other:?}"),
    };
    assert!(
        reason(&weights[1]).contains("truncated.safetensors"),
        "{}",
        reason(&weights[1])
    );
    assert!(
        reason(&weights[2]).contains("format version 7"),
        "{}",
        reason(&weights[2])
    );
    assert!(
        reason(&weights[3]).contains("does not match its architecture"),
        "{}",
        reason(&weights[3])
    );

    // Characters: one on the weights loaded through the asset server, one whose mesh has
    // no faces at all, one whose animator is taken away while it is being prepared, and one
    // on the damaged weights.
    let (player, _) = spawn_player(&mut app, clip("walk"), false);
    let served = spawn_character(&mut app, &capsule(1), player, Vec3::ZERO);
    app.world_mut()
        .get_mut::<TemporalJacobianAnimator>(served)
        .unwrap()
        .model = weights[0].clone();
    let empty = app.world_mut().resource_mut::<Assets<Mesh>>().add(
        Mesh::new(
            PrimitiveTopology::TriangleList,
            RenderAssetUsages::default(),
        )
        .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, Vec::<[f32; 3]>::new()),
    );
    let faceless = app
        .world_mut()
        .spawn((
            Mesh3d(empty.clone()),
            Transform::default(),
            TemporalJacobianAnimator::new(player),
        ))
        .id();
    let abandoned = spawn_character(&mut app, &capsule(2), player, Vec3::X);
    let abandoned_mesh = app.world().get::<Mesh3d>(abandoned).unwrap().0.clone();
    let broken = spawn_character(&mut app, &capsule(1), player, Vec3::NEG_X);
    app.world_mut()
        .get_mut::<TemporalJacobianAnimator>(broken)
        .unwrap()
        .model = weights[1].clone();
    let mut cursor = app
        .world()
        .resource::<Messages<AnimatorFailed>>()
        .get_cursor();
    let mut failures = Vec::new();
    run_until(
        &mut app,
        Duration::from_secs(60),
        "the preparation to start",
        |app| status(app, abandoned) == AnimatorStatus::Preparing,
    );
    app.world_mut()
        .entity_mut(abandoned)
        .remove::<TemporalJacobianAnimator>();
    let before = positions(&app, served);
    run_until(
        &mut app,
        Duration::from_secs(120),
        "the served weights to play",
        |app| {
            let messages = app.world().resource::<Messages<AnimatorFailed>>();
            failures.extend(cursor.read(messages).map(|m| (m.entity, m.reason.clone())));
            stats(app, served).windows_computed >= 3
                && max_distance(&positions(app, served), &before) > 0.0
        },
    );
    for _ in 0..30 {
        app.update();
    }
    let messages = app.world().resource::<Messages<AnimatorFailed>>();
    failures.extend(cursor.read(messages).map(|m| (m.entity, m.reason.clone())));
    let mut failed: Vec<Entity> = failures.iter().map(|f| f.0).collect();
    failed.sort();
    let mut want = vec![faceless, broken];
    want.sort();
    assert_eq!(failed, want, "{failures:?}");
    let said = |e: Entity| failures.iter().find(|f| f.0 == e).unwrap().1.clone();
    assert!(
        said(broken).contains("weights did not load"),
        "{}",
        said(broken)
    );
    // One line naming the file, without the backtrace Bevy keeps with the error (resolving
    // it costs hundreds of megabytes of memory for the rest of the run).
    assert!(
        said(broken).contains("truncated.safetensors") && said(broken).lines().count() == 1,
        "{}",
        said(broken)
    );
    assert!(!said(faceless).is_empty());
    assert!(matches!(status(&app, broken), AnimatorStatus::Failed(_)));
    assert!(matches!(status(&app, faceless), AnimatorStatus::Failed(_)));
    assert_eq!(status(&app, served), AnimatorStatus::Ready);
    // The abandoned character lost nothing: its entity and its own mesh are as they were,
    // and nothing of it is counted any more.
    assert_eq!(
        app.world().get::<Mesh3d>(abandoned).unwrap().0,
        abandoned_mesh
    );
    assert!(
        app.world()
            .resource::<Assets<Mesh>>()
            .get(&abandoned_mesh)
            .is_some()
    );
    let stats = app.world().resource::<TemporalJacobianStats>();
    assert!(!stats.characters.contains_key(&abandoned));
    std::fs::remove_dir_all(&root).ok();
}

/// What drives the test rig: a clip's frames, one a tick, and which frame each tick showed.
#[derive(Resource)]
struct Drive {
    motion: trj::motion::Motion,
    joints: Vec<Entity>,
    tick: usize,
    shown: Vec<usize>,
}

fn drive_rig(mut drive: ResMut<Drive>, mut transforms: Query<&mut Transform>) {
    let k = drive.tick % drive.motion.len();
    let frame = drive.motion.frames()[k];
    for (j, &e) in drive.joints.iter().enumerate() {
        // (Gone once the test despawns the rig.)
        let Ok(mut t) = transforms.get_mut(e) else {
            continue;
        };
        t.rotation = Quat::from_array(frame.rotations[j].as_quat().to_array());
        if j == 0 {
            t.translation = Vec3::from_array(frame.root.as_vec3().to_array());
        }
    }
    drive.shown.push(k);
    drive.tick += 1;
}

/// A rig of Mixamo-named joints on the stick figure's T-pose, with a skinned body-sized
/// mesh, under a `LiveSkeleton` root; its joints in stick order.
fn spawn_rig(app: &mut App) -> (Entity, Vec<Entity>) {
    use trj::motion::{JointMap, PARENTS, Skeleton};
    let rest = Skeleton::canonical().rest_positions();
    let names = JointMap::mixamo("mixamorig:").pairs;
    let root = app
        .world_mut()
        .spawn((Transform::from_xyz(3.0, 0.0, -2.0), LiveSkeleton::default()))
        .id();
    let mut joints: Vec<Entity> = Vec::new();
    for (j, at) in rest.iter().enumerate() {
        let (parent, offset) = match PARENTS[j] {
            None => (root, *at),
            Some(p) => (joints[p], *at - rest[p]),
        };
        let name = &names.iter().find(|(s, _)| *s as usize == j).unwrap().1;
        let e = app
            .world_mut()
            .spawn((
                Name::new(name.clone()),
                Transform::from_translation(Vec3::from_array(offset.as_vec3().to_array())),
                ChildOf(parent),
            ))
            .id();
        joints.push(e);
    }
    let inverse: Vec<Mat4> = rest
        .iter()
        .map(|p| Mat4::from_translation(-Vec3::from_array(p.as_vec3().to_array())))
        .collect();
    let inverse = app
        .world_mut()
        .resource_mut::<Assets<SkinnedMeshInverseBindposes>>()
        .add(SkinnedMeshInverseBindposes::from(inverse));
    let mesh = app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .add(mesh_from_trimesh(&capsule(1)));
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

/// A character follows a rig that a system animates tick by tick: the rig is recognised by
/// its joint names, each pose it takes shows on the character within a few ticks as exactly
/// what the networks give for that pose (NJF weights, whose frames depend on their own pose
/// alone, so the live mode must equal the clip played as a clip), and when the rig is
/// despawned the character holds its last pose and says why.
#[test]
fn a_live_skeleton_drives_a_character_and_its_loss_leaves_the_last_pose() {
    let mut app = app(1, 64);
    app.init_asset::<SkinnedMeshInverseBindposes>();
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/weights/njf.safetensors");
    let njf = TrjWeights::from_bytes(std::fs::read(weights).unwrap(), "njf").unwrap();
    let model = njf.model.clone();
    let njf = app
        .world_mut()
        .resource_mut::<Assets<TrjWeights>>()
        .add(njf);
    let (rig, joints) = spawn_rig(&mut app);
    let motion = clip("walk").motion().as_ref().clone();
    let body = capsule(2);
    let handle = app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .add(mesh_from_trimesh(&body));
    let character = app
        .world_mut()
        .spawn((
            Mesh3d(handle),
            TemporalJacobianAnimator {
                model: njf,
                root_motion: RootMotion::Off,
                blend_frames: 0.0,
                ..TemporalJacobianAnimator::new(rig)
            },
        ))
        .id();
    run_until(&mut app, Duration::from_secs(120), "ready", |app| {
        status(app, character) == AnimatorStatus::Ready && stats(app, character).source_frame > 0
    });
    assert!(
        matches!(
            app.world().get::<LiveSkeletonStatus>(rig),
            Some(LiveSkeletonStatus::Following(map)) if map == "Mixamo"
        ),
        "{:?}",
        app.world().get::<LiveSkeletonStatus>(rig)
    );
    app.insert_resource(Drive {
        motion: motion.clone(),
        joints,
        tick: 0,
        shown: Vec::new(),
    })
    .add_systems(Update, drive_rig);
    // What NJF gives for each of the clip's frames.
    let surface = Surface::prepare(&body, &PrepareOptions::default()).unwrap();
    let mut direct = Animator::new(model, surface).unwrap();
    let expected: Vec<Vec<[f32; 3]>> = motion.frames()[..60]
        .iter()
        .map(|f| {
            let x = direct.next_frame(&direct.pose_features(f)).unwrap();
            direct
                .to_imported(&x, None)
                .iter()
                .map(|p| p.to_array().map(|v| v as f32))
                .collect()
        })
        .collect();
    // Each tick the character shows one of the frames the rig took, the newest it has
    // computed: once it shows the first of them (before, poses of the rig standing still
    // are on screen), every later tick shows a driven frame exactly, never an older one than
    // the tick before. How many ticks behind is how loaded the machine is: only reported.
    let (mut lags, mut last) = (Vec::new(), 0);
    for tick in 0..60 {
        app.update();
        std::thread::sleep(Duration::from_millis(15));
        let now = positions(&app, character);
        let shown = &app.world().resource::<Drive>().shown;
        let (lag, error) = (0..shown.len())
            .map(|lag| {
                (
                    lag,
                    max_distance(&now, &expected[shown[shown.len() - 1 - lag]]),
                )
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        if lags.is_empty() && error > 1e-3 {
            continue;
        }
        assert!(
            error < 1e-3,
            "tick {tick}: {error} m from NJF on any frame the rig took"
        );
        let at = shown.len() - 1 - lag;
        assert!(at >= last, "tick {tick}: frame {at} after frame {last}");
        last = at;
        lags.push(lag);
    }
    eprintln!("ticks from a pose to its frame on screen: {lags:?}");
    assert!(
        lags.len() >= 30,
        "only {} ticks showed a driven frame",
        lags.len()
    );
    assert!(
        last >= 30,
        "the character reached the rig's frame {last} of 60"
    );
    let s = stats(&app, character);
    assert!(s.source_latency > Duration::ZERO, "{s:?}");

    // The rig goes: the character holds its pose and says why.
    app.world_mut().despawn(rig);
    app.update();
    let held = positions(&app, character);
    for _ in 0..10 {
        app.update();
    }
    assert_eq!(positions(&app, character), held);
    match status(&app, character) {
        AnimatorStatus::Held(reason) => assert!(reason.contains("is gone"), "{reason}"),
        other => panic!("{other:?}"),
    }
}

/// A rigged glTF loads by type as its animations on the stick figure, each the very motion
/// `trj`'s glTF clip import gives (and a labelled sub-asset of the file); a rig that is not
/// a humanoid is refused with the joints it lacks.
#[test]
fn a_rigged_gltfs_animations_load_as_motion_clips() {
    let mut app = app(1, 64);
    let assets = app.world().resource::<AssetServer>().clone();
    let cesium: Handle<GltfMotions> = assets.load("assets/avatars/CesiumMan.glb");
    let fox: Handle<GltfMotions> = assets.load("assets/avatars/Fox.glb");
    run_until(&mut app, Duration::from_secs(60), "the glTF files", |app| {
        app.world()
            .resource::<Assets<GltfMotions>>()
            .get(&cesium)
            .is_some()
            && assets.load_state(&fox).is_failed()
    });
    let motions = app
        .world()
        .resource::<Assets<GltfMotions>>()
        .get(&cesium)
        .unwrap()
        .clone();
    assert_eq!(motions.rig, "CesiumMan");
    assert_eq!(motions.clips.len(), 1, "{:?}", motions.skipped);
    assert_eq!(
        motions.clips[0].path().map(|p| p.to_string()).as_deref(),
        Some("assets/avatars/CesiumMan.glb#Motion0")
    );
    let clip = app
        .world()
        .resource::<Assets<MotionClip>>()
        .get(&motions.clips[0])
        .unwrap()
        .clone();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/avatars/CesiumMan.glb");
    let reference = trj::synth::artist_clip::clip_motion(
        &path,
        "0",
        None,
        &trj::motion::ClipOptions::default(),
    )
    .unwrap();
    assert_eq!(clip.motion().as_ref(), &reference.motion);
    let named = motions.named.get(&reference.animation.name).unwrap();
    assert_eq!(named, &motions.clips[0]);
    // The same through the constructor.
    let bytes = std::fs::read(&path).unwrap();
    let direct = MotionClip::from_gltf(&bytes, "0", "CesiumMan.glb").unwrap();
    assert_eq!(direct.motion().as_ref(), &reference.motion);
    let e = MotionClip::from_gltf(&bytes, "Dance", "CesiumMan.glb")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no animation \"Dance\""), "{e}");
    match assets.load_state(&fox) {
        bevy::asset::LoadState::Failed(e) => {
            let e = e.to_string();
            assert!(
                e.contains("Fox.glb") && e.contains("no known joint map"),
                "{e}"
            );
        }
        other => panic!("{other:?}"),
    }
}

/// A mesh of 200,000 faces, 40 times the face budget, is prepared through a proxy and every
/// one of its vertices moves, while a small character beside it, spawned with it, plays on
/// the other worker.
#[test]
fn a_mesh_of_200k_faces_plays_through_its_proxy_beside_a_small_one() {
    let mut app = app(2, 64);
    let (player, _) = spawn_player(&mut app, clip("walk"), false);
    // An icosphere of 5 subdivisions has 20,480 faces; a cube sphere of 130 quads a side
    // 202,800.
    let mut big = shapes::cube_sphere(130, 1.0);
    for p in &mut big.positions {
        *p = DVec3::new(p.x * 0.25, p.y * 0.85 + 0.85, p.z * 0.15);
    }
    assert!(big.triangles.len() >= 200_000);
    let small = spawn_character(&mut app, &capsule(2), player, Vec3::X);
    let large = spawn_character(&mut app, &big, player, Vec3::ZERO);
    let rest = positions(&app, large);
    let mut small_windows_while_preparing = 0;
    run_until(
        &mut app,
        Duration::from_secs(900),
        "the large character to play",
        |app| {
            if status(app, large) == AnimatorStatus::Preparing {
                small_windows_while_preparing = stats(app, small).windows_computed;
            }
            stats(app, large).windows_computed >= 1
                && max_distance(&positions(app, large), &rest) > 0.01
        },
    );
    let s = stats(&app, large);
    assert_eq!(s.status, AnimatorStatus::Ready);
    assert_eq!(s.surface_faces, big.triangles.len());
    assert!(
        s.faces <= bevy_trj::DEFAULT_FACE_BUDGET * 11 / 10,
        "the networks see {} faces",
        s.faces
    );
    let now = positions(&app, large);
    assert_eq!(now.len(), rest.len());
    assert!(now.iter().flatten().all(|x| x.is_finite()));
    // Every vertex is carried by the proxy: none stays where it was.
    let still = now
        .iter()
        .zip(&rest)
        .filter(|(a, b)| Vec3::from(**a).distance(Vec3::from(**b)) < 1e-6)
        .count();
    assert_eq!(still, 0, "{still} vertices did not move");
    assert!(
        small_windows_while_preparing >= 1,
        "the small character played while the large one was prepared"
    );
    assert_eq!(status(&app, small), AnimatorStatus::Ready);
}
