//! The demo, rendered for real: under Xvfb with whatever Vulkan driver is installed (Mesa's
//! software lavapipe in CI, see `ci/install-demo-deps.sh`), three screenshots of the same
//! clip (two times, and the first time with the characters hidden) are checked: not blank,
//! the characters where the row puts them, and the two times differing where the
//! characters are and nowhere else.
//!
//! Skips, saying why, only where no X server or no Vulkan driver can be had.

use image::RgbImage;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

const WIDTH: u32 = 640;
const HEIGHT: u32 = 360;

/// An Xvfb server on a free display, stopped on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join(program).is_file()))
}

/// Why the test cannot run here, if it cannot.
fn missing_prerequisite() -> Option<String> {
    if !on_path("Xvfb") {
        return Some("Xvfb is not installed (ci/install-demo-deps.sh installs it)".into());
    }
    let icd_dirs = [
        "/usr/share/vulkan/icd.d",
        "/etc/vulkan/icd.d",
        "/usr/local/share/vulkan/icd.d",
    ];
    let has_icd = std::env::var_os("VK_ICD_FILENAMES").is_some()
        || icd_dirs.iter().any(|d| {
            std::fs::read_dir(d).is_ok_and(|mut e| {
                e.any(|f| f.is_ok_and(|f| f.path().extension().is_some_and(|x| x == "json")))
            })
        });
    if !has_icd {
        return Some(
            "no Vulkan driver is installed (ci/install-demo-deps.sh installs mesa-vulkan-drivers)"
                .into(),
        );
    }
    None
}

fn start_xvfb() -> Result<Xvfb, String> {
    // -displayfd: the server picks a free display and writes its number to stdout.
    let mut child = Command::new("Xvfb")
        .args([
            "-displayfd",
            "1",
            "-screen",
            "0",
            "1280x800x24",
            "-nolisten",
            "tcp",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start Xvfb: {e}"))?;
    let mut line = String::new();
    let stdout = child.stdout.take().ok_or("no stdout from Xvfb")?;
    BufReader::new(stdout)
        .read_line(&mut line)
        .map_err(|e| format!("Xvfb said nothing: {e}"))?;
    let number = line.trim();
    if number.is_empty() {
        let _ = child.kill();
        return Err("Xvfb did not report a display".into());
    }
    Ok(Xvfb {
        child,
        display: format!(":{number}"),
    })
}

fn out_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("demo-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs the demo in screenshot mode and reads the image.
fn screenshot(x: &Xvfb, name: &str, extra: &[&str]) -> RgbImage {
    screenshot_with_log(x, name, extra).0
}

/// Runs the demo in screenshot mode; the image and what the demo logged.
fn screenshot_with_log(x: &Xvfb, name: &str, extra: &[&str]) -> (RgbImage, String) {
    let out = out_dir().join(format!("{name}.png"));
    let _ = std::fs::remove_file(&out);
    let size = format!("{WIDTH}x{HEIGHT}");
    let start = Instant::now();
    let output = Command::new(env!("CARGO_BIN_EXE_trj-demo"))
        .args(["--window", &size, "--hide-panel", "--hide-stick-figure"])
        .args(["--characters", "human,fox", "--clip", "jumping_jacks"])
        .args(["--after-frames", "3", "--screenshot-timeout", "400"])
        .arg("--screenshot")
        .arg(&out)
        .args(extra)
        .env("DISPLAY", &x.display)
        .env_remove("WAYLAND_DISPLAY")
        .env("WGPU_BACKEND", "vulkan")
        .output()
        .expect("the demo binary runs");
    eprintln!("{name}: {:.1} s", start.elapsed().as_secs_f64());
    assert!(
        output.status.success() && out.is_file(),
        "the demo failed to take {name} ({}):\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    let image = image::open(&out).expect("a PNG").to_rgb8();
    assert_eq!(
        image.dimensions(),
        (WIDTH, HEIGHT),
        "{name} has the window's size"
    );
    (image, String::from_utf8_lossy(&output.stderr).into_owned())
}

fn std_dev(image: &RgbImage) -> f64 {
    let n = (image.width() * image.height() * 3) as f64;
    let mean = image.as_raw().iter().map(|&v| v as f64).sum::<f64>() / n;
    (image
        .as_raw()
        .iter()
        .map(|&v| (v as f64 - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

/// Pixels that differ by more than `threshold` in some channel.
fn diff_mask(a: &RgbImage, b: &RgbImage, threshold: u8) -> Vec<bool> {
    a.pixels()
        .zip(b.pixels())
        .map(|(p, q)| (0..3).any(|c| p[c].abs_diff(q[c]) > threshold))
        .collect()
}

fn dilate(mask: &[bool], radius: i64) -> Vec<bool> {
    let (w, h) = (WIDTH as i64, HEIGHT as i64);
    let mut out = vec![false; mask.len()];
    for y in 0..h {
        for x in 0..w {
            if !mask[(y * w + x) as usize] {
                continue;
            }
            for dy in -radius..=radius {
                for dx in -radius..=radius {
                    let (u, v) = (x + dx, y + dy);
                    if (0..w).contains(&u) && (0..h).contains(&v) {
                        out[(v * w + u) as usize] = true;
                    }
                }
            }
        }
    }
    out
}

/// Set pixels in the columns `[x0, x1)`.
fn count_in_columns(mask: &[bool], x0: u32, x1: u32) -> usize {
    mask.iter()
        .enumerate()
        .filter(|&(i, &m)| m && (x0..x1).contains(&(i as u32 % WIDTH)))
        .count()
}

/// The screen column of a slot's centre: the row is framed symmetrically about the
/// centre of the window (slots 1.9 m apart, the stick figure in slot 0, then the human and
/// the fox), so with three slots the human stands in the middle and the fox right of it.
fn expect_layout(characters: &[bool]) {
    let third = WIDTH / 3;
    let left = count_in_columns(characters, 0, third);
    let middle = count_in_columns(characters, third, 2 * third);
    let right = count_in_columns(characters, 2 * third, WIDTH);
    eprintln!("character pixels by thirds: {left} {middle} {right}");
    assert!(
        middle > 2_000,
        "the human stands in the middle ({middle} pixels)"
    );
    assert!(right > 800, "the fox stands on the right ({right} pixels)");
    assert!(
        left * 20 < middle + right,
        "nothing of the characters shows left, where the (hidden) stick figure stands ({left} pixels)"
    );
}

#[test]
fn screenshots_show_the_characters_moving() {
    if let Some(why) = missing_prerequisite() {
        eprintln!("SKIPPED: demo screenshot test: {why}");
        return;
    }
    let x = match start_xvfb() {
        Ok(x) => x,
        Err(why) => {
            eprintln!("SKIPPED: demo screenshot test: {why}");
            return;
        }
    };
    let early = screenshot(&x, "early", &["--time", "0.7"]);
    let late = screenshot(&x, "late", &["--time", "1.4"]);
    let empty = screenshot(&x, "empty", &["--time", "0.7", "--hide-characters"]);

    for (name, image) in [("early", &early), ("late", &late), ("empty", &empty)] {
        let s = std_dev(image);
        assert!(s > 8.0, "{name} is blank (standard deviation {s:.1})");
    }

    let early_chars = diff_mask(&early, &empty, 12);
    let late_chars = diff_mask(&late, &empty, 12);
    expect_layout(&early_chars);
    expect_layout(&late_chars);

    let moved = diff_mask(&early, &late, 12);
    let moved_count = moved.iter().filter(|&&m| m).count();
    assert!(
        moved_count > 500,
        "the characters move between the two times ({moved_count} pixels)"
    );
    let union: Vec<bool> = early_chars
        .iter()
        .zip(&late_chars)
        .map(|(a, b)| *a || *b)
        .collect();
    let near_characters = dilate(&union, 4);
    let outside = moved
        .iter()
        .zip(&near_characters)
        .filter(|&(&m, &near)| m && !near)
        .count();
    eprintln!("moved pixels: {moved_count}, outside the characters: {outside}");
    assert!(
        outside * 50 < moved_count,
        "the two times differ only where the characters are ({outside} of {moved_count} changed pixels elsewhere)"
    );

    bad_input_is_reported(&x, &early, &empty);
}

/// Bad files given at start (the same path as a drop or the panel's import): each is
/// refused with a message, nothing panics, and the character that is fine still plays.
fn bad_input_is_reported(x: &Xvfb, reference: &RgbImage, empty: &RgbImage) {
    let dir = out_dir().join("bad-input");
    std::fs::create_dir_all(&dir).unwrap();
    let corrupt = dir.join("corrupt.glb");
    std::fs::write(&corrupt, b"glTF\x02\x00\x00\x00not a real glTF").unwrap();
    let not_mesh = dir.join("shopping.obj");
    std::fs::write(&not_mesh, [0xffu8, 0xfe, 0x00, 0x13, 0x80, 0x00]).unwrap();
    let alien = dir.join("alien.bvh");
    std::fs::write(
        &alien,
        "HIERARCHY\nROOT Blob\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition \
         Zrotation Xrotation Yrotation\n JOINT Tentacle\n {\n  OFFSET 0 1 0\n  CHANNELS 3 \
         Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\n\
         Frames: 2\nFrame Time: 0.033333\n0 0 0 0 0 0 0 0 0\n0 0 0 0 0 0 0 0 0\n",
    )
    .unwrap();
    // 2 x 400 x 300 = 240,000 triangles: over the demo's limit.
    let dense = dir.join("dense.obj");
    let text = trj::mesh::shapes::grid(400, 300, 4.0, 3.0).to_obj();
    std::fs::write(&dense, text).unwrap();
    let files = [&corrupt, &not_mesh, &dense];
    let mut args: Vec<String> = ["--time", "0.7"].map(String::from).to_vec();
    for f in files {
        args.push("--avatar".into());
        args.push(f.display().to_string());
    }
    args.push("--motion".into());
    args.push(alien.display().to_string());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (image, log) = screenshot_with_log(x, "bad-input", &args);
    for name in ["corrupt.glb", "shopping.obj", "dense.obj", "alien.bvh"] {
        assert!(
            log.contains(name),
            "the demo said nothing about {name}:\n{log}"
        );
    }
    assert!(
        log.contains("240000 faces"),
        "the dense mesh is refused for its size:\n{log}"
    );
    // The good characters are there as in the reference (same clip and time).
    let with_bad = diff_mask(&image, empty, 12).iter().filter(|&&m| m).count();
    let good = diff_mask(reference, empty, 12)
        .iter()
        .filter(|&&m| m)
        .count();
    assert!(
        with_bad * 10 > good * 9,
        "the characters still show next to the refused files ({with_bad} vs {good} pixels)"
    );
}
