//! The rest-pose estimate ([`RestPose::estimate`]) against the truth on every rigged
//! humanoid character in `shared/data/characters`: each rig's upper arm (shoulder joint to
//! elbow joint) taken through the same normalisation as the mesh, its angle below the
//! horizontal, beside what the estimate measures from the mesh alone, on the prepared
//! surface and on the 5000-face proxy the plugin animates a denser one through.
//!
//! `cargo run --release -p trj --example rest_pose_characters [-- FILE.glb ...]` (default:
//! CesiumMan and the Quaternius characters under the shared data folder). `--joints`
//! prints each rig's joint names; `--bodies` adds generated bodies of every variant skinned
//! by their own rigs with the arms 0 to 85 degrees down.

use std::path::{Path, PathBuf};

use glam::DVec3;
use trj::mesh::{ImportedSkin, PrepareOptions, Surface};
use trj::motion::JointMap;
use trj::motion::skeleton::Joint;
use trj::motion::{RestEstimate, RestPose, Skeleton};
use trj::runtime::proxy::Proxy;
use trj::synth::body::sample_beta;
use trj::synth::{Body, BodyOptions, Variant};

/// The plugin's default face budget (`bevy_trj::DEFAULT_FACE_BUDGET`).
const FACE_BUDGET: usize = 5_000;

/// The rig's shoulder and elbow joints, `[left, right]`, through the joint map its names
/// fit (`JointMap::detect`: Quaternius', CesiumMan's).
fn upper_arms(skin: &ImportedSkin) -> Option<[(usize, usize); 2]> {
    let of = JointMap::detect(skin)?.resolve(skin).ok()?;
    let arm = |s: Joint, e: Joint| Some((of[s.index()]?, of[e.index()]?));
    Some([
        arm(Joint::LeftShoulder, Joint::LeftElbow)?,
        arm(Joint::RightShoulder, Joint::RightElbow)?,
    ])
}

/// Degrees below the horizontal of a direction.
fn down(d: DVec3) -> f64 {
    (-d.y).atan2(d.x.hypot(d.z)).to_degrees()
}

/// An estimate for the table, and its largest error against `truth` (`None` when unknown).
fn shown(estimate: RestEstimate, truth: [f64; 2]) -> (String, Option<f64>) {
    match estimate {
        RestEstimate::Unknown => ("unknown".into(), None),
        RestEstimate::Measured(pose) => {
            let measured = pose.arm_degrees();
            let error = (0..2)
                .map(|i| (measured[i] - truth[i]).abs())
                .fold(0.0, f64::max);
            let text = if pose.is_t_pose() {
                "T".to_string()
            } else {
                format!("{:.1} {:.1}", measured[0], measured[1])
            };
            (text, Some(error))
        }
    }
}

fn main() -> anyhow::Result<()> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let show_joints = args.iter().any(|a| a == "--joints");
    let show_bodies = args.iter().any(|a| a == "--bodies");
    args.retain(|a| a != "--joints" && a != "--bodies");
    let files: Vec<PathBuf> = if args.is_empty() {
        let Some(data) = trj::learn::data::shared_data_dir() else {
            anyhow::bail!("no shared data folder (set TRJ_SHARED_DATA)");
        };
        let characters = data.join("characters");
        let mut files = vec![characters.join("CesiumMan.glb")];
        for group in ["modular_men", "modular_women", "animated"] {
            let folder = characters.join("quaternius").join(group);
            let mut found: Vec<PathBuf> = std::fs::read_dir(&folder)
                .map_err(|e| anyhow::anyhow!("cannot list {}: {e}", folder.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "glb"))
                .collect();
            found.sort();
            files.extend(found);
        }
        files
    } else {
        args.iter().map(PathBuf::from).collect()
    };
    println!(
        "{:<34} {:>6} {:>6}  {:>12}  {:>12}  {:>6}",
        "character (faces)", "true L", "true R", "estimate", "on proxy", "error"
    );
    let (mut worst, mut unknown) = (0.0f64, 0);
    for file in &files {
        let imported = trj::mesh::load(file)?;
        let Some(skin) = &imported.skin else {
            println!("{:<34} (no skin)", short(file));
            continue;
        };
        if show_joints {
            let names: Vec<&str> = skin.joints.iter().map(|j| j.name.as_str()).collect();
            println!("  joints: {}", names.join(" "));
        }
        let Some(arms) = upper_arms(skin) else {
            println!("{:<34} (no upper-arm joints found)", short(file));
            continue;
        };
        let options = PrepareOptions {
            convention: imported.convention,
            ..PrepareOptions::default()
        };
        let surface = Surface::prepare(&imported.mesh, &options)?;
        let at = |k: usize| surface.normalization.apply_point(skin.joints[k].position);
        // The estimate's left arm is the one along +X in the canonical frame.
        let mut truth = arms.map(|(s, e)| (down(at(e) - at(s)), at(s).x));
        if truth[0].1 < truth[1].1 {
            truth.swap(0, 1);
        }
        let truth = truth.map(|(d, _)| d);
        let (text, error) = shown(
            RestPose::estimate(&surface.positions, &surface.faces),
            truth,
        );
        let (on_proxy, proxy_error) = if surface.faces.len() > FACE_BUDGET {
            let proxy = Proxy::build(&surface, FACE_BUDGET)?;
            let s = &proxy.surface;
            shown(RestPose::estimate(&s.positions, &s.faces), truth)
        } else {
            ("-".into(), None)
        };
        for e in [error, proxy_error] {
            worst = worst.max(e.unwrap_or(0.0));
        }
        unknown += usize::from(error.is_none());
        let error = error.map_or("-".into(), |e| format!("{e:.1}"));
        println!(
            "{:<34} {:>6.1} {:>6.1}  {text:>12}  {on_proxy:>12}  {error:>6}",
            format!("{} ({})", short(file), surface.faces.len()),
            truth[0],
            truth[1],
        );
    }
    println!("largest error of a measured pose: {worst:.1} degrees; {unknown} unknown");
    if show_bodies {
        generated_bodies()?;
    }
    Ok(())
}

/// The estimate on generated bodies of every variant, skinned by their own rigs into poses
/// with the arms a known angle down.
fn generated_bodies() -> anyhow::Result<()> {
    let angles = [0.0, 20.0, 30.0, 45.0, 60.0, 70.0, 75.0, 80.0, 85.0];
    print!("\n{:<14}", "body");
    for a in angles {
        print!(" {a:>7}");
    }
    println!();
    for variant in std::iter::once(Variant::Human).chain(Variant::NON_HUMAN) {
        for seed in [3, 8, 21] {
            let body = Body::generate(&BodyOptions {
                beta: sample_beta(seed, 0),
                variant,
                faces: 1500,
            })?;
            print!("{:<14}", format!("{} {seed}", variant.name()));
            for degrees in angles {
                let pose = RestPose::arms_down(degrees)?;
                let mesh = body.posed(&pose.to_frame(&Skeleton::canonical()));
                let surface = Surface::prepare(&mesh, &PrepareOptions::default())?;
                let text = match RestPose::estimate(&surface.positions, &surface.faces) {
                    RestEstimate::Unknown => "?".to_string(),
                    RestEstimate::Measured(p) if p.is_t_pose() => "T".to_string(),
                    RestEstimate::Measured(p) => {
                        let [l, r] = p.arm_degrees();
                        format!("{l:.0}/{r:.0}")
                    }
                };
                print!(" {text:>7}");
            }
            println!();
        }
    }
    println!("(T: the T-pose measured; ?: unknown)");
    Ok(())
}

/// The file's name with its folder, for the table.
fn short(path: &Path) -> String {
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    match path.parent() {
        Some(parent) => format!("{}/{}", name(parent), name(path)),
        None => name(path),
    }
}
