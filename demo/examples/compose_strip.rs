//! Puts demo screenshots side by side into one strip (how `docs/demo_strip.png` is made):
//!
//! ```sh
//! cargo run -p trj-demo --example compose_strip -- OUT.png [--crop X,Y,W,H] IN.png...
//! ```
//!
//! `--crop` keeps the same rectangle of every input (pixels), e.g. just the characters.

use image::{GenericImage, RgbImage};

fn main() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .ok_or("usage: compose_strip OUT.png [--crop X,Y,W,H] IN.png...")?;
    let mut crop = None;
    let mut inputs = Vec::new();
    while let Some(arg) = args.next() {
        if arg == "--crop" {
            let text = args.next().ok_or("--crop needs X,Y,W,H")?;
            let v: Vec<u32> = text
                .split(',')
                .map(|s| s.trim().parse().map_err(|_| format!("bad crop {text:?}")))
                .collect::<Result<_, _>>()?;
            let [x, y, w, h] = v[..] else {
                return Err(format!("--crop needs four numbers, got {text:?}"));
            };
            crop = Some((x, y, w, h));
        } else {
            inputs.push(arg);
        }
    }
    if inputs.is_empty() {
        return Err("no input images".into());
    }
    let mut frames = Vec::new();
    for path in &inputs {
        let img = image::open(path)
            .map_err(|e| format!("{path}: {e}"))?
            .to_rgb8();
        let (x, y, w, h) = crop.unwrap_or((0, 0, img.width(), img.height()));
        if x + w > img.width() || y + h > img.height() {
            return Err(format!(
                "{path}: the crop does not fit its {}x{}",
                img.width(),
                img.height()
            ));
        }
        frames.push(image::imageops::crop_imm(&img, x, y, w, h).to_image());
    }
    let (w, h) = frames[0].dimensions();
    let gap = 4;
    let total = w * frames.len() as u32 + gap * (frames.len() as u32 - 1);
    let mut strip = RgbImage::from_pixel(total, h, image::Rgb([255, 255, 255]));
    for (i, frame) in frames.iter().enumerate() {
        if frame.dimensions() != (w, h) {
            return Err(format!("{} is not {w}x{h} like the first", inputs[i]));
        }
        strip
            .copy_from(frame, i as u32 * (w + gap), 0)
            .map_err(|e| e.to_string())?;
    }
    strip.save(&out).map_err(|e| format!("{out}: {e}"))?;
    println!("wrote {out}: {} frames, {total}x{h}", frames.len());
    Ok(())
}
