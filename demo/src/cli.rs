//! Command-line options: the same things the panel does, so the demo can be scripted.

use bevy::prelude::Resource;
use clap::Parser;
use std::path::PathBuf;

/// The live demo of Temporal Residual Jacobians: stick-figure clips drive unrigged
/// characters. Drop a .glb/.gltf/.obj (a new avatar) or a .bvh (a new clip) on the window.
#[derive(Debug, Clone, Parser, Resource)]
#[command(name = "trj-demo", version, about)]
pub struct Cli {
    /// Import an avatar at start (.glb, .gltf or .obj); may be given several times.
    #[arg(long = "avatar", value_name = "FILE")]
    pub avatars: Vec<PathBuf>,
    /// Import a BVH clip at start; may be given several times. The last becomes the current
    /// motion.
    #[arg(long = "motion", value_name = "FILE")]
    pub motions: Vec<PathBuf>,
    /// Start with the shipped clip whose file name or category contains this text
    /// (e.g. `walk`, `jumping_jacks`).
    #[arg(long, value_name = "NAME")]
    pub clip: Option<String>,
    /// Show only the shipped characters whose key contains one of these words
    /// (human, cesium, fox, spot, bob); all of them by default.
    #[arg(long, value_delimiter = ',', value_name = "KEYS")]
    pub characters: Vec<String>,
    /// Start in the live scene: the characters follow a rigged character that an
    /// AnimationGraph plays (keys 1-4: walk, run, jump, wave), starting with this clip.
    #[arg(long, value_name = "CLIP", num_args = 0..=1, default_missing_value = "walk")]
    pub live: Option<String>,
    /// Seek the clip to this time (seconds) and pause there: reproducible screenshots.
    #[arg(long, value_name = "SECONDS")]
    pub time: Option<f64>,
    /// Render, save the window to this PNG and exit (when every character is ready).
    #[arg(long, value_name = "OUT.png")]
    pub screenshot: Option<PathBuf>,
    /// Frames to render after everything is ready and before the screenshot.
    #[arg(long, default_value_t = 5, value_name = "N")]
    pub after_frames: u32,
    /// Give up on the screenshot (exit code 1) after this many seconds.
    #[arg(long, default_value_t = 600.0, value_name = "SECONDS")]
    pub screenshot_timeout: f64,
    /// Window size in physical pixels.
    #[arg(long, default_value = "1280x720", value_parser = parse_size, value_name = "WxH")]
    pub window: (u32, u32),
    /// Do not draw the characters (the stick figure and the ground still show).
    #[arg(long)]
    pub hide_characters: bool,
    /// Do not draw the stick figure.
    #[arg(long)]
    pub hide_stick_figure: bool,
    /// Show every character's rest pose behind it (and the stick figure's).
    #[arg(long)]
    pub show_rest_pose: bool,
    /// Do not show the panel.
    #[arg(long)]
    pub hide_panel: bool,
    /// The assets folder (motions/, avatars/); by default the repository's.
    #[arg(long, value_name = "DIR")]
    pub assets: Option<PathBuf>,
}

fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, got {text:?}"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<u32>()
            .ok()
            .filter(|&v| (16..=8192).contains(&v))
            .ok_or_else(|| format!("{s:?} is not a size between 16 and 8192 pixels"))
    };
    Ok((parse(w)?, parse(h)?))
}

impl Cli {
    /// The assets folder: `--assets`, else the repository's (where this crate was built
    /// from), else `assets` in the working directory.
    pub fn assets_dir(&self) -> PathBuf {
        if let Some(dir) = &self.assets {
            return dir.clone();
        }
        let built = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets"));
        if built.join("motions").is_dir() {
            built.canonicalize().unwrap_or(built)
        } else {
            PathBuf::from("assets")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_sizes_parse() {
        assert_eq!(parse_size("640x360"), Ok((640, 360)));
        assert!(parse_size("640").is_err());
        assert!(parse_size("0x10").is_err());
    }
}
