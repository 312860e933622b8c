//! Drawing recorded episodes for humans: an animated GIF or a PNG strip of
//! frames drawn by [`qmp_sim::render`] (a top view and a side view of the
//! scene above a progress bar).
//!
//! What it is: the GIF and PNG writers around the simulator's frame
//! renderer. What it is not: a renderer itself; what a frame shows, and
//! what it leaves out, is said in [`qmp_sim::render`].

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result, bail};
use qmp_sim::render::{FRAME_HEIGHT, FRAME_WIDTH, Frame, PALETTE, Renderer};
use qmp_sim::{Snapshot, Task};

/// Size of one frame image, pixels.
const FRAME_W: i32 = FRAME_WIDTH as i32;
const FRAME_H: i32 = FRAME_HEIGHT as i32;
/// Frames shown in a PNG strip (fewer if the episode is shorter).
const STRIP_FRAMES: usize = 8;
/// GIF frame delay in hundredths of a second: one 0.04 s sim step.
const GIF_DELAY: u16 = 4;

/// Draws an episode as an animated GIF (path ends in `.gif`) or a vertical
/// strip of about eight evenly spaced frames (path ends in `.png`).
///
/// Parent directories of `out` are created if missing.
pub fn render_episode(task: Task, frames: &[Snapshot], out: &Path) -> Result<()> {
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext != "gif" && ext != "png" {
        bail!("output must end in .gif or .png: got {}", out.display());
    }
    if frames.is_empty() {
        bail!("cannot render an empty episode to {}", out.display());
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating directory {}", dir.display()))?;
    }
    let file = File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let writer = BufWriter::new(file);
    let renderer = Renderer::new(task);
    if ext == "gif" {
        write_gif(&renderer, frames, writer)
    } else {
        write_png_strip(&renderer, frames, writer)
    }
    .with_context(|| format!("writing {}", out.display()))
}

fn write_gif(renderer: &Renderer, frames: &[Snapshot], w: BufWriter<File>) -> Result<()> {
    let flat: Vec<u8> = PALETTE.iter().flatten().copied().collect();
    let mut enc = gif::Encoder::new(w, FRAME_W as u16, FRAME_H as u16, &flat)?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    let mut prev: Option<Frame> = None;
    for i in 0..frames.len() {
        let cur = renderer.draw(&frames[..=i], frames.len());
        // Only the changed rectangle is stored; earlier pixels are kept
        // (the default disposal), which keeps long episodes small.
        let (x0, y0, x1, y1) = match &prev {
            Some(p) => changed_bounds(p, &cur).unwrap_or((0, 0, 0, 0)),
            None => (0, 0, FRAME_W - 1, FRAME_H - 1),
        };
        let mut pixels = Vec::with_capacity(((x1 - x0 + 1) * (y1 - y0 + 1)) as usize);
        for y in y0..=y1 {
            let row = (y * FRAME_W) as usize;
            pixels.extend_from_slice(&cur.pixels[row + x0 as usize..=row + x1 as usize]);
        }
        let mut frame = gif::Frame::from_indexed_pixels((x1 - x0 + 1) as u16, (y1 - y0 + 1) as u16, pixels, None);
        frame.left = x0 as u16;
        frame.top = y0 as u16;
        frame.delay = GIF_DELAY;
        enc.write_frame(&frame)?;
        prev = Some(cur);
    }
    enc.into_inner()?;
    Ok(())
}

/// The bounding rectangle (inclusive) of the pixels that differ.
fn changed_bounds(a: &Frame, b: &Frame) -> Option<(i32, i32, i32, i32)> {
    let mut bounds: Option<(i32, i32, i32, i32)> = None;
    for (k, _) in a.pixels.iter().zip(&b.pixels).enumerate().filter(|(_, (p, q))| p != q) {
        let (x, y) = (k as i32 % FRAME_W, k as i32 / FRAME_W);
        bounds = Some(match bounds {
            None => (x, y, x, y),
            Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
        });
    }
    bounds
}

fn write_png_strip(renderer: &Renderer, frames: &[Snapshot], w: BufWriter<File>) -> Result<()> {
    let picks = strip_indices(frames.len());
    let mut rgb = Vec::with_capacity(picks.len() * (FRAME_W * FRAME_H * 3) as usize);
    for &i in &picks {
        renderer.draw(&frames[..=i], frames.len()).push_rgb(&mut rgb);
    }
    let mut enc = png::Encoder::new(w, FRAME_W as u32, (FRAME_H as usize * picks.len()) as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    writer.write_image_data(&rgb)?;
    writer.finish()?;
    Ok(())
}

/// About `STRIP_FRAMES` evenly spaced indices, always including first and last.
fn strip_indices(n: usize) -> Vec<usize> {
    if n <= STRIP_FRAMES {
        return (0..n).collect();
    }
    let last = STRIP_FRAMES - 1;
    (0..STRIP_FRAMES).map(|k| (k * (n - 1) + last / 2) / last).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use qmp_sim::task::BLOCK_HALF_SIZE;

    fn episode() -> Vec<Snapshot> {
        (0..3)
            .map(|k| {
                let t = k as f32 * 0.1;
                let grip = [1.3 + t, 0.75, 0.45 + t / 2.0];
                Snapshot {
                    grip,
                    target: grip,
                    finger_left: [grip[0], grip[1] + BLOCK_HALF_SIZE, grip[2]],
                    finger_right: [grip[0], grip[1] - BLOCK_HALF_SIZE, grip[2]],
                    block: Some(grip),
                    goal: [1.6375, 0.6625, 0.40],
                }
            })
            .collect()
    }

    #[test]
    fn renders_gif_and_png() {
        let dir = std::env::temp_dir().join(format!("qmp-render-test-{}", std::process::id()));
        let (gif_path, png_path) = (dir.join("ep.gif"), dir.join("ep.png"));
        render_episode(Task::PickAndThrow, &episode(), &gif_path).unwrap();
        render_episode(Task::PickAndThrow, &episode(), &png_path).unwrap();
        for p in [&gif_path, &png_path] {
            assert!(std::fs::metadata(p).unwrap().len() > 0, "{} is empty", p.display());
        }
        let file = std::io::BufReader::new(File::open(&png_path).unwrap());
        let reader = png::Decoder::new(file).read_info().unwrap();
        assert_eq!(reader.info().width, FRAME_W as u32);
        assert_eq!(reader.info().height, 3 * FRAME_H as u32);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn refuses_other_extensions() {
        let out = std::env::temp_dir().join("qmp-render-test.txt");
        let err = render_episode(Task::Push, &episode(), &out).unwrap_err();
        assert!(err.to_string().contains("output must end in .gif or .png"), "{err}");
        assert!(render_episode(Task::Push, &[], &out.with_extension("gif")).is_err());
    }

    #[test]
    fn strip_keeps_first_and_last() {
        assert_eq!(strip_indices(3), vec![0, 1, 2]);
        let picks = strip_indices(100);
        assert_eq!((picks.len(), picks[0], picks[7]), (8, 0, 99));
    }
}
