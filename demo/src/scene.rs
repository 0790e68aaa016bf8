//! The scene: ground, lights, an orbit camera, the stick figure playing the current clip,
//! and the characters the plugin animates, side by side.

use crate::cli::Cli;
use crate::import::{
    AvatarFile, AvatarKind, ImportFinished, Imported, Imports, Origin, file_asset_path,
};
use bevy::camera::visibility::RenderLayers;
use bevy::camera::{CameraOutputMode, Viewport};
use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::light::CascadeShadowConfigBuilder;
use bevy::prelude::*;
use bevy::render::render_resource::BlendState;
use bevy_egui::{EguiGlobalSettings, PrimaryEguiContext};
use bevy_trj::prelude::*;
use std::path::{Path, PathBuf};

/// Metres between neighbouring characters.
const SPACING: f32 = 1.9;
/// Every avatar is shown this large along its longest side, whatever its file units.
const DISPLAY_SIZE: f32 = 1.7;
/// How far behind its character a rest-pose copy stands.
const REST_OFFSET: Vec3 = Vec3::new(0.6, 0.0, -1.5);

/// One character that ships with the demo.
#[derive(Debug, Clone, Copy)]
pub struct ShippedAvatar {
    /// Short name for `--characters`.
    pub key: &'static str,
    /// Name in the panel.
    pub label: &'static str,
    /// Path in the assets folder.
    pub file: &'static str,
    /// Base colour for meshes without a texture.
    pub color: [f32; 3],
}

/// The shipped characters, left to right.
pub const SHIPPED_AVATARS: [ShippedAvatar; 5] = [
    ShippedAvatar {
        key: "human",
        label: "MakeHuman body",
        file: "avatars/makehuman_body.obj",
        color: [0.86, 0.66, 0.55],
    },
    ShippedAvatar {
        key: "cesium",
        label: "CesiumMan",
        file: "avatars/CesiumMan.glb",
        color: [0.8, 0.8, 0.8],
    },
    ShippedAvatar {
        key: "fox",
        label: "Fox",
        file: "avatars/Fox.glb",
        color: [0.9, 0.5, 0.2],
    },
    ShippedAvatar {
        key: "spot",
        label: "spot",
        file: "avatars/spot.obj",
        color: [0.9, 0.9, 0.9],
    },
    ShippedAvatar {
        key: "bob",
        label: "bob",
        file: "avatars/bob.obj",
        color: [0.95, 0.8, 0.2],
    },
];

/// Colours for imported meshes without a texture.
const PALETTE: [[f32; 3]; 4] = [
    [0.45, 0.65, 0.9],
    [0.6, 0.85, 0.5],
    [0.85, 0.5, 0.75],
    [0.9, 0.75, 0.45],
];

/// A clip the panel can switch to.
#[derive(Debug, Clone)]
pub struct ClipEntry {
    /// Category (the folder under `motions/`, or "imported").
    pub category: String,
    /// File name without extension.
    pub name: String,
    /// The clip.
    pub handle: Handle<MotionClip>,
}

/// Every clip known to the demo, shipped ones first.
#[derive(Resource, Default)]
pub struct Library {
    /// In category order.
    pub clips: Vec<ClipEntry>,
}

/// The player the stick figure shows; the panel's transport controls start here.
#[derive(Component)]
pub struct MainPlayer;

/// A character on stage.
#[derive(Component, Debug, Clone)]
pub struct Character {
    /// Name in the panel.
    pub label: String,
    /// The file it came from.
    pub path: PathBuf,
    /// Its own player (so one character can follow another clip).
    pub player: Entity,
    /// Place in the row: characters stand by this order, after the stick figure.
    pub order: usize,
    /// Feet on the ground and centred, at display size.
    pub base: Transform,
    /// The glTF still loading, to notice a file Bevy cannot read.
    pub gltf: Option<Handle<Gltf>>,
    /// The rest-pose copy, while shown.
    pub ghost: Option<Entity>,
    /// An OBJ's mesh as imported (the animator writes into its own copy) and material.
    pub rest_mesh: Option<(Handle<Mesh>, Handle<StandardMaterial>)>,
}

/// A character's rest-pose copy.
#[derive(Component)]
pub struct RestGhost;

/// What the panel and command line toggle.
#[derive(Resource, Debug, Clone)]
pub struct ViewOptions {
    /// Draw the stick figure.
    pub stick_figure: bool,
    /// Show the characters.
    pub characters: bool,
    /// Show the rest pose behind every character.
    pub rest_pose: bool,
    /// Show the panel.
    pub panel: bool,
}

/// The orbit camera's state: left drag orbits, right or middle drag pans, the wheel zooms.
#[derive(Component, Debug, Clone)]
pub struct OrbitCamera {
    /// Point looked at.
    pub focus: Vec3,
    /// Turn about the vertical, radians.
    pub yaw: f32,
    /// Elevation, radians.
    pub pitch: f32,
    /// Distance from the focus, metres.
    pub distance: f32,
    /// Whether the user moved it (then the row no longer reframes it).
    pub touched: bool,
}

impl OrbitCamera {
    fn transform(&self) -> Transform {
        let rotation = Quat::from_euler(EulerRot::YXZ, self.yaw, -self.pitch, 0.0);
        let eye = self.focus + rotation * Vec3::new(0.0, 0.0, self.distance);
        Transform::from_translation(eye).looking_at(self.focus, Vec3::Y)
    }
}

/// Horizontal position of a slot in a row of `count`.
pub fn slot_x(slot: usize, count: usize) -> f32 {
    (slot as f32 - (count.saturating_sub(1)) as f32 * 0.5) * SPACING
}

/// Ground, lights and camera.
pub fn spawn_stage(
    mut commands: Commands,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut egui_settings: ResMut<EguiGlobalSettings>,
) {
    // The panel gets a camera of its own over the whole window, so the 3D camera's viewport
    // can leave room for it without moving the panel.
    egui_settings.auto_create_primary_context = false;
    commands.spawn((
        PrimaryEguiContext,
        Camera2d,
        RenderLayers::none(),
        Camera {
            order: 1,
            output_mode: CameraOutputMode::Write {
                blend_state: Some(BlendState::ALPHA_BLENDING),
                clear_color: ClearColorConfig::None,
            },
            clear_color: ClearColorConfig::Custom(Color::NONE),
            ..default()
        },
    ));
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(60.0, 60.0))),
        MeshMaterial3d(materials.add(StandardMaterial {
            base_color: Color::srgb(0.42, 0.45, 0.42),
            perceptual_roughness: 0.95,
            ..default()
        })),
    ));
    commands.insert_resource(GlobalAmbientLight {
        color: Color::srgb(0.85, 0.9, 1.0),
        brightness: 400.0,
        ..default()
    });
    commands.spawn((
        DirectionalLight {
            illuminance: 9_000.0,
            shadow_maps_enabled: true,
            ..default()
        },
        CascadeShadowConfigBuilder {
            num_cascades: 1,
            maximum_distance: 30.0,
            ..default()
        }
        .build(),
        Transform::from_xyz(3.0, 8.0, 6.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    let orbit = OrbitCamera {
        focus: Vec3::new(0.0, 0.75, 0.0),
        yaw: 0.0,
        pitch: 0.12,
        distance: 9.0,
        touched: false,
    };
    commands.spawn((
        Camera3d::default(),
        Projection::Perspective(PerspectiveProjection {
            fov: 40f32.to_radians(),
            ..default()
        }),
        orbit.transform(),
        orbit,
    ));
}

/// The shipped clips (every `.bvh` under `motions/<category>/`), the stick figure's player,
/// and the imports of the shipped characters and of the command line's files.
pub fn load_library(
    mut commands: Commands,
    cli: Res<Cli>,
    assets: Res<AssetServer>,
    mut library: ResMut<Library>,
    mut imports: ResMut<Imports>,
) {
    let root = cli.assets_dir();
    for (category, file) in shipped_clips(&root.join("motions")) {
        let name = Path::new(&file)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        library.clips.push(ClipEntry {
            category: category.clone(),
            handle: assets.load(format!("motions/{category}/{file}")),
            name,
        });
    }
    if library.clips.is_empty() {
        imports.error(format!(
            "no clips found under {}; import a .bvh to start",
            root.join("motions").display()
        ));
    }
    let first = cli
        .clip
        .as_ref()
        .and_then(|want| {
            library
                .clips
                .iter()
                .find(|c| c.name.contains(want.as_str()) || c.category.contains(want.as_str()))
        })
        .or_else(|| library.clips.iter().find(|c| c.category == "walk"))
        .or(library.clips.first());
    if let (Some(want), None) = (&cli.clip, &first) {
        imports.error(format!("no shipped clip is named like {want:?}"));
    }
    let mut player = MotionPlayer::new(first.map(|c| c.handle.clone()).unwrap_or_default());
    if let Some(t) = cli.time {
        player.time = t.max(0.0);
        player.paused = true;
    }
    commands.spawn((player, MainPlayer, Name::new("stick figure")));
    for avatar in SHIPPED_AVATARS {
        let wanted = cli.characters.is_empty()
            || cli
                .characters
                .iter()
                .any(|k| avatar.key.contains(k.as_str()));
        if wanted {
            imports.start(root.join(avatar.file), Origin::Shipped(avatar));
        }
    }
    for path in cli.avatars.iter().chain(&cli.motions) {
        imports.start(path.clone(), Origin::User);
    }
}

/// `(category, file name)` of every BVH one folder below `dir`, sorted.
fn shipped_clips(dir: &Path) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let Ok(categories) = std::fs::read_dir(dir) else {
        return out;
    };
    for category in categories.flatten().filter(|e| e.path().is_dir()) {
        let Ok(files) = std::fs::read_dir(category.path()) else {
            continue;
        };
        for file in files.flatten() {
            let path = file.path();
            if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("bvh"))
            {
                out.push((
                    category.file_name().to_string_lossy().into_owned(),
                    file.file_name().to_string_lossy().into_owned(),
                ));
            }
        }
    }
    out.sort();
    out
}

/// Where an avatar stands and how large it is shown: feet on the ground, centred, its
/// longest side [`DISPLAY_SIZE`].
fn base_transform(file: &AvatarFile) -> Transform {
    let extent = (file.max - file.min).max_element().max(1e-6);
    let scale = DISPLAY_SIZE / extent;
    let centre = (file.min + file.max) * 0.5;
    Transform::from_translation(Vec3::new(
        -centre.x * scale,
        -file.min.y * scale,
        -centre.z * scale,
    ))
    .with_scale(Vec3::splat(scale))
}

/// Puts finished imports on stage: avatars as new characters following the current clip,
/// clips into the library (the command line's last one becomes current).
#[allow(clippy::too_many_arguments)]
pub fn take_imports(
    mut commands: Commands,
    mut finished: MessageReader<ImportFinished>,
    mut imports: ResMut<Imports>,
    mut library: ResMut<Library>,
    mut clips: ResMut<Assets<MotionClip>>,
    assets: Res<AssetServer>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    options: Res<ViewOptions>,
    mut main: Query<&mut MotionPlayer, With<MainPlayer>>,
) {
    for done in finished.read() {
        let Ok(mut main) = main.single_mut() else {
            continue;
        };
        match &done.imported {
            Imported::Clip { clip, name } => {
                let handle = clips.add(clip.clone());
                let stem = Path::new(name)
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| name.clone());
                library.clips.push(ClipEntry {
                    category: "imported".into(),
                    name: stem,
                    handle: handle.clone(),
                });
                let frames = clip.motion().len();
                imports.info(format!(
                    "imported clip {name} ({frames} frames); playing it"
                ));
                main.switch(handle.clone());
                commands.queue(move |world: &mut World| switch_all(world, &handle));
            }
            Imported::Avatar(file) => {
                let (label, color) = match &done.origin {
                    Origin::Shipped(a) => (a.label.to_string(), a.color),
                    Origin::User => (
                        file.path
                            .file_stem()
                            .map(|s| s.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                        PALETTE[done.order % PALETTE.len()],
                    ),
                };
                let mut player = MotionPlayer::new(main.clip.clone());
                player.time = main.time;
                player.speed = main.speed;
                player.looping = main.looping;
                player.paused = main.paused;
                let player = commands
                    .spawn((player, Name::new(format!("{label} player"))))
                    .id();
                let base = base_transform(file);
                let visibility = if options.characters {
                    Visibility::Inherited
                } else {
                    Visibility::Hidden
                };
                let mut animator = TemporalJacobianAnimator::new(player);
                animator.root_motion = RootMotion::InPlace;
                let mut entity =
                    commands.spawn((animator, base, visibility, Name::new(label.clone())));
                let mut rest_mesh = None;
                let gltf = match &file.kind {
                    AvatarKind::Gltf => {
                        let path = file_asset_path(&file.path);
                        let scene = assets.load(GltfAssetLabel::Scene(0).from_asset(path.clone()));
                        entity.insert(WorldAssetRoot(scene));
                        Some(assets.load(path))
                    }
                    AvatarKind::Obj(obj) => {
                        let material = StandardMaterial {
                            base_color: if obj.texture.is_some() {
                                Color::WHITE
                            } else {
                                Color::srgb(color[0], color[1], color[2])
                            },
                            base_color_texture: obj
                                .texture
                                .as_ref()
                                .map(|t| assets.load(file_asset_path(t))),
                            perceptual_roughness: 0.7,
                            double_sided: true,
                            cull_mode: None,
                            ..default()
                        };
                        let mesh = meshes.add(crate::import::obj_to_mesh(obj));
                        let material = materials.add(material);
                        entity.insert((Mesh3d(mesh.clone()), MeshMaterial3d(material.clone())));
                        rest_mesh = Some((mesh, material));
                        None
                    }
                };
                entity.insert(Character {
                    label: label.clone(),
                    path: file.path.clone(),
                    player,
                    order: done.order,
                    base,
                    gltf,
                    ghost: None,
                    rest_mesh,
                });
                if matches!(done.origin, Origin::User) {
                    imports.info(format!(
                        "imported avatar {label} ({} faces); preparing it",
                        file.faces
                    ));
                }
            }
        }
    }
}

/// Switches the main player and every character's player to `clip` from its start.
pub fn switch_all(world: &mut World, clip: &Handle<MotionClip>) {
    let mut players = world.query::<&mut MotionPlayer>();
    for mut player in players.iter_mut(world) {
        player.switch(clip.clone());
    }
}

/// Reports glTF files Bevy could not load (the check before only read the geometry) and
/// takes those characters off stage.
pub fn watch_gltf_loads(
    mut commands: Commands,
    assets: Res<AssetServer>,
    mut characters: Query<(Entity, &mut Character)>,
    mut imports: ResMut<Imports>,
) {
    for (entity, mut character) in &mut characters {
        let Some(handle) = &character.gltf else {
            continue;
        };
        match assets.load_state(handle) {
            bevy::asset::LoadState::Loaded => character.gltf = None,
            bevy::asset::LoadState::Failed(e) => {
                imports.error(format!("{} could not be loaded: {e}", character.label));
                character.gltf = None;
                commands.queue(RemoveCharacter(entity));
            }
            _ => {}
        }
    }
}

/// Places the characters in a row (the stick figure first) and frames the row while the
/// user has not moved the camera.
pub fn layout_row(
    mut characters: Query<(&Character, &mut Transform), Without<OrbitCamera>>,
    mut camera: Query<(&mut OrbitCamera, &Camera)>,
) {
    let mut orders: Vec<usize> = characters.iter().map(|(c, _)| c.order).collect();
    orders.sort_unstable();
    let count = orders.len() + 1;
    for (character, mut transform) in &mut characters {
        let slot = orders.partition_point(|&o| o < character.order) + 1;
        let mut t = character.base;
        t.translation.x += slot_x(slot, count);
        if *transform != t {
            *transform = t;
        }
    }
    let Ok((mut orbit, camera)) = camera.single_mut() else {
        return;
    };
    if orbit.touched {
        return;
    }
    let aspect = camera
        .logical_viewport_size()
        .map_or(16.0 / 9.0, |s| s.x / s.y.max(1.0));
    let half_width = count as f32 * SPACING * 0.5;
    let tan_half_h = (20f32.to_radians()).tan() * aspect;
    let distance = (half_width / tan_half_h).max(2.0 / 20f32.to_radians().tan()) + 0.5;
    if (orbit.distance - distance).abs() > 1e-3 {
        orbit.distance = distance;
    }
}

/// Keeps every character's rest-pose copy in step with the toggle.
pub fn sync_rest_ghosts(
    mut commands: Commands,
    options: Res<ViewOptions>,
    mut characters: Query<(&mut Character, &Transform, Option<&WorldAssetRoot>)>,
    mut ghosts: Query<&mut Transform, (With<RestGhost>, Without<Character>)>,
) {
    for (mut character, transform, scene) in &mut characters {
        let mut want = *transform;
        want.translation += REST_OFFSET;
        match (options.rest_pose, character.ghost) {
            (true, None) => {
                let name = Name::new(format!("{} rest pose", character.label));
                let mut ghost = commands.spawn((RestGhost, want, name));
                if let Some(scene) = scene {
                    // A fresh instance of the scene, without an animator: the bind pose.
                    ghost.insert(WorldAssetRoot(scene.0.clone()));
                } else if let Some((mesh, material)) = &character.rest_mesh {
                    ghost.insert((Mesh3d(mesh.clone()), MeshMaterial3d(material.clone())));
                }
                character.ghost = Some(ghost.id());
            }
            (false, Some(ghost)) => {
                commands.entity(ghost).try_despawn();
                character.ghost = None;
            }
            (true, Some(ghost)) => {
                if let Ok(mut t) = ghosts.get_mut(ghost)
                    && *t != want
                {
                    *t = want;
                }
            }
            (false, None) => {}
        }
    }
}

/// Shows or hides the characters with the toggle.
pub fn apply_visibility(
    options: Res<ViewOptions>,
    mut characters: Query<&mut Visibility, With<Character>>,
) {
    if !options.is_changed() {
        return;
    }
    for mut visibility in &mut characters {
        *visibility = if options.characters {
            Visibility::Inherited
        } else {
            Visibility::Hidden
        };
    }
}

/// Draws the stick figure of the main player (in place, like the characters), and its rest
/// pose behind it when asked.
pub fn draw_stick_figure(
    mut gizmos: Gizmos,
    options: Res<ViewOptions>,
    clips: Res<Assets<MotionClip>>,
    main: Query<&MotionPlayer, With<MainPlayer>>,
    characters: Query<&Character>,
    live: Res<crate::live::LiveScene>,
) {
    // In the live scene the rig stands where the stick figure would.
    if !options.stick_figure || live.on {
        return;
    }
    let Ok(player) = main.single() else {
        return;
    };
    let Some(clip) = clips.get(&player.clip) else {
        return;
    };
    let x = slot_x(0, characters.iter().count() + 1);
    let pose = bevy_trj::stick_figure_pose(player, clip);
    let root = pose.positions[0];
    let joints: Vec<Vec3> = pose
        .positions
        .iter()
        .map(|p| Vec3::new((p.x - root.x) as f32 + x, p.y as f32, (p.z - root.z) as f32))
        .collect();
    draw_skeleton(
        &mut gizmos,
        &joints,
        Color::srgb(1.0, 0.55, 0.1),
        Color::srgb(1.0, 0.95, 0.8),
    );
    if options.rest_pose {
        let skeleton = clip.motion().skeleton();
        let rest = skeleton.forward_kinematics(&trj::motion::Frame::rest(skeleton));
        let root = rest.positions[0];
        let joints: Vec<Vec3> = rest
            .positions
            .iter()
            .map(|p| {
                Vec3::new((p.x - root.x) as f32 + x, p.y as f32, (p.z - root.z) as f32)
                    + REST_OFFSET
            })
            .collect();
        draw_skeleton(
            &mut gizmos,
            &joints,
            Color::srgb(0.6, 0.6, 0.6),
            Color::srgb(0.8, 0.8, 0.8),
        );
    }
}

fn draw_skeleton(gizmos: &mut Gizmos, joints: &[Vec3], bone: Color, joint: Color) {
    for (j, parent) in trj::motion::PARENTS.iter().enumerate() {
        if let Some(p) = parent {
            gizmos.line(joints[*p], joints[j], bone);
        }
    }
    for &p in joints {
        gizmos.sphere(Isometry3d::from_translation(p), 0.025, joint);
    }
    // A head above the head joint, so the figure reads as a person.
    if let Some(head) = trj::motion::JOINT_NAMES.iter().position(|&n| n == "head") {
        gizmos.sphere(
            Isometry3d::from_translation(joints[head] + Vec3::Y * 0.1),
            0.1,
            bone,
        );
    }
}

/// Left drag orbits, right or middle drag pans, the wheel zooms (not while the pointer is
/// over the panel).
pub fn orbit_camera(
    buttons: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    mut camera: Query<(&mut OrbitCamera, &mut Transform)>,
) {
    let Ok((mut orbit, mut transform)) = camera.single_mut() else {
        return;
    };
    let delta = motion.delta;
    if buttons.pressed(MouseButton::Left) && delta != Vec2::ZERO {
        orbit.yaw -= delta.x * 0.006;
        orbit.pitch = (orbit.pitch + delta.y * 0.006).clamp(-0.2, 1.45);
        orbit.touched = true;
    }
    if (buttons.pressed(MouseButton::Right) || buttons.pressed(MouseButton::Middle))
        && delta != Vec2::ZERO
    {
        let scale = orbit.distance * 0.0015;
        let right = transform.right();
        let up = transform.up();
        orbit.focus += (-delta.x * *right + delta.y * *up) * scale;
        orbit.touched = true;
    }
    if scroll.delta.y != 0.0 {
        orbit.distance = (orbit.distance * (1.0 - scroll.delta.y * 0.1)).clamp(1.0, 60.0);
        orbit.touched = true;
    }
    let want = orbit.transform();
    if *transform != want {
        *transform = want;
    }
}

/// Fits the camera's viewport to the window right of the panel.
pub fn fit_viewport(
    panel: Res<crate::panel::PanelWidth>,
    windows: Query<&Window, With<bevy::window::PrimaryWindow>>,
    mut cameras: Query<&mut Camera, With<OrbitCamera>>,
) {
    let (Ok(window), Ok(mut camera)) = (windows.single(), cameras.single_mut()) else {
        return;
    };
    let size = UVec2::new(window.physical_width(), window.physical_height());
    let left = ((panel.0 * window.scale_factor()) as u32).min(size.x.saturating_sub(16));
    let viewport = (left > 0 && size.x > 0 && size.y > 0).then(|| Viewport {
        physical_position: UVec2::new(left, 0),
        physical_size: UVec2::new(size.x - left, size.y),
        ..default()
    });
    let same = match (&camera.viewport, &viewport) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.physical_position == b.physical_position && a.physical_size == b.physical_size
        }
        _ => false,
    };
    if !same {
        camera.viewport = viewport;
    }
}

/// Takes a character off stage with its player and rest-pose copy.
pub struct RemoveCharacter(pub Entity);

impl Command for RemoveCharacter {
    type Out = ();

    fn apply(self, world: &mut World) {
        let Some(character) = world.get::<Character>(self.0).cloned() else {
            return;
        };
        for entity in [Some(self.0), Some(character.player), character.ghost]
            .into_iter()
            .flatten()
        {
            if let Ok(e) = world.get_entity_mut(entity) {
                e.despawn();
            }
        }
    }
}
