//! The live scene: a rigged character (Quaternius' platformer, CC0) played by Bevy's
//! `AnimationGraph`, keys 1-4 cross-fading between walk, run, jump and wave, and every
//! character on stage following it live (a [`LiveSkeleton`] source, computed frame by frame
//! in the causal mode) instead of the stick-figure clip.

use crate::scene::{Character, slot_x};
use bevy::prelude::*;
use bevy_trj::prelude::*;
use std::time::Duration;

/// The rigged character, in the assets folder.
pub const LIVE_AVATAR: &str = "avatars/PlatformerCharacter.glb";

/// Its clips the keys switch between: (label, animation name, key).
pub const LIVE_CLIPS: [(&str, &str, KeyCode); 4] = [
    ("walk", "CharacterArmature|Walk", KeyCode::Digit1),
    ("run", "CharacterArmature|Run", KeyCode::Digit2),
    ("jump", "CharacterArmature|Jump", KeyCode::Digit3),
    ("wave", "CharacterArmature|Wave", KeyCode::Digit4),
];

/// How long a switch cross-fades.
const FADE: Duration = Duration::from_millis(250);

/// The live scene's state (the panel reads and asks through it).
#[derive(Resource, Default)]
pub struct LiveScene {
    /// Whether the characters follow the rig (else their clips).
    pub on: bool,
    /// The clip playing, an index into [`LIVE_CLIPS`].
    pub current: usize,
    /// A switch the panel asked for.
    pub requested: Option<usize>,
    /// The rig's root, once spawned.
    pub rig: Option<Entity>,
    /// What went wrong, for the panel.
    pub error: Option<String>,
    gltf: Handle<Gltf>,
    graph: Option<(Handle<AnimationGraph>, Vec<AnimationNodeIndex>)>,
    player: Option<Entity>,
    /// Display scale of the rig (to the characters' size).
    scale: f32,
}

impl LiveScene {
    /// The scene starting with `clip` (a label of [`LIVE_CLIPS`]), or off.
    pub fn new(clip: Option<&str>) -> Self {
        Self {
            on: clip.is_some(),
            current: clip
                .and_then(|c| LIVE_CLIPS.iter().position(|(l, _, _)| l.contains(c)))
                .unwrap_or(0),
            ..default()
        }
    }
}

/// Spawns the rig (the first time the scene is switched on): its glTF scene with a
/// `LiveSkeleton`, shown at the characters' size where the stick figure stands.
pub fn spawn_rig(
    mut commands: Commands,
    mut live: ResMut<LiveScene>,
    assets: Res<AssetServer>,
    cli: Res<crate::cli::Cli>,
) {
    if !live.on || live.rig.is_some() {
        return;
    }
    let path = cli.assets_dir().join(LIVE_AVATAR);
    let height = trj::mesh::GltfAnimations::load(&path).map(|a| {
        let ys = a.imported.mesh.positions.iter().map(|p| p.y);
        ys.clone().fold(f64::MIN, f64::max) - ys.fold(f64::MAX, f64::min)
    });
    let height = match height {
        Ok(h) if h > 1e-6 => h as f32,
        Ok(_) | Err(_) => {
            live.error = Some(format!("cannot read the live rig {}", path.display()));
            live.on = false;
            return;
        }
    };
    live.scale = 1.7 / height;
    live.gltf = assets.load(LIVE_AVATAR);
    let scene = assets.load(GltfAssetLabel::Scene(0).from_asset(LIVE_AVATAR));
    let rig = commands
        .spawn((
            WorldAssetRoot(scene),
            LiveSkeleton::default(),
            Transform::from_scale(Vec3::splat(live.scale)),
            Visibility::default(),
            Name::new("live rig"),
        ))
        .id();
    live.rig = Some(rig);
}

/// Builds the animation graph of the rig's four clips once its glTF has loaded, and plays
/// the current one on its `AnimationPlayer` once the scene has spawned.
pub fn start_rig(
    mut commands: Commands,
    mut live: ResMut<LiveScene>,
    gltfs: Res<Assets<Gltf>>,
    mut graphs: ResMut<Assets<AnimationGraph>>,
    children: Query<&Children>,
    mut players: Query<&mut AnimationPlayer>,
) {
    let Some(rig) = live.rig else {
        return;
    };
    if live.graph.is_none() {
        let Some(gltf) = gltfs.get(&live.gltf) else {
            return;
        };
        let clips: Option<Vec<Handle<AnimationClip>>> = LIVE_CLIPS
            .iter()
            .map(|(_, name, _)| gltf.named_animations.get(*name).cloned())
            .collect();
        let Some(clips) = clips else {
            live.error = Some(format!("{LIVE_AVATAR} lacks one of its four clips"));
            return;
        };
        let (graph, nodes) = AnimationGraph::from_clips(clips);
        live.graph = Some((graphs.add(graph), nodes));
    }
    if live.player.is_some() {
        return;
    }
    let Some(entity) = children
        .iter_descendants(rig)
        .find(|e| players.contains(*e))
    else {
        return;
    };
    let (graph, nodes) = live.graph.clone().expect("built above");
    let mut player = players.get_mut(entity).expect("found above");
    let mut transitions = AnimationTransitions::new();
    transitions
        .play(&mut player, nodes[live.current], Duration::ZERO)
        .repeat();
    commands
        .entity(entity)
        .insert((AnimationGraphHandle(graph), transitions));
    live.player = Some(entity);
}

/// Keys 1-4 (or the panel) cross-fade the rig to another clip.
pub fn switch_rig_clip(
    keys: Res<ButtonInput<KeyCode>>,
    mut live: ResMut<LiveScene>,
    mut players: Query<(&mut AnimationPlayer, &mut AnimationTransitions)>,
) {
    let pressed = LIVE_CLIPS
        .iter()
        .position(|(_, _, key)| keys.just_pressed(*key));
    let Some(want) = live.requested.take().or(pressed) else {
        return;
    };
    let (Some(entity), Some((_, nodes))) = (live.player, live.graph.as_ref()) else {
        return;
    };
    let node = nodes[want];
    if let Ok((mut player, mut transitions)) = players.get_mut(entity) {
        transitions.play(&mut player, node, FADE).repeat();
        live.current = want;
    }
}

/// Points every character's animator at the rig while the scene is on, and back at its own
/// clip player when it is off; keeps the rig where the stick figure stands.
pub fn follow_rig(
    live: Res<LiveScene>,
    mut characters: Query<(&Character, &mut TemporalJacobianAnimator)>,
    mut rig: Query<(&mut Transform, &mut Visibility), With<LiveSkeleton>>,
) {
    let source = live.rig.filter(|_| live.on);
    for (character, mut animator) in &mut characters {
        let want = source.unwrap_or(character.player);
        if animator.source != want {
            animator.source = want;
        }
    }
    if let Some((mut t, mut visibility)) = live.rig.and_then(|r| rig.get_mut(r).ok()) {
        let want = Transform::from_xyz(slot_x(0, characters.iter().count() + 1), 0.0, 0.0)
            .with_scale(Vec3::splat(live.scale));
        if *t != want {
            *t = want;
        }
        let shown = if live.on {
            Visibility::Inherited
        } else {
            Visibility::Hidden
        };
        if *visibility != shown {
            *visibility = shown;
        }
    }
}
