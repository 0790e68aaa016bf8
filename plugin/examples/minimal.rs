//! The whole integration a game writes: a stick-figure clip player, and an animator on an
//! unrigged character. Run with `cargo run -p bevy_trj --example minimal --release`.

use bevy::prelude::*;
use bevy_trj::prelude::*;

fn main() {
    App::new()
        .add_plugins(DefaultPlugins.set(AssetPlugin {
            file_path: "../assets".into(),
            ..default()
        }))
        .add_plugins(TemporalJacobianPlugin::default())
        .add_systems(Startup, setup)
        .run();
}

fn setup(mut commands: Commands, assets: Res<AssetServer>) {
    let clip = assets.load("motions/walk/cmu_02_01_walk.bvh");
    let walk = commands.spawn(MotionPlayer::new(clip)).id();
    commands.spawn((
        WorldAssetRoot(assets.load(GltfAssetLabel::Scene(0).from_asset("avatars/CesiumMan.glb"))),
        TemporalJacobianAnimator::new(walk),
    ));
    commands.spawn((
        Camera3d::default(),
        Transform::from_xyz(0.0, 1.2, 4.5).looking_at(Vec3::new(0.0, 0.9, 0.0), Vec3::Y),
    ));
    commands.spawn((
        DirectionalLight::default(),
        Transform::from_xyz(2.0, 4.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
}
