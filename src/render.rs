//! Drawing recorded episodes for humans: an animated GIF or a PNG strip of
//! a top view and a side view of the scene.
//!
//! What it is: a tiny software rasteriser (filled and outlined rectangles,
//! lines, discs) over an indexed-colour canvas, plus GIF and PNG writers.
//! What it is not: a physics debugger or a 3-D renderer. Boxes are drawn as
//! axis-aligned orthographic projections, the block's rotation is ignored,
//! and contacts, forces and collider details are not shown.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result, bail};
use qmp_sim::scene::{FINGER_HALF, FINGER_OFFSET_Z, PALM_HALF, PALM_OFFSET_Z, fixed_boxes};
use qmp_sim::task::BLOCK_HALF_SIZE;
use qmp_sim::{Snapshot, Task};

/// Size of one view panel, pixels.
const PANEL_W: i32 = 320;
const PANEL_H: i32 = 240;
/// Height of the progress bar strip under the panels.
const BAR_H: i32 = 20;
/// Size of one frame image: two panels side by side above the bar.
const FRAME_W: i32 = 2 * PANEL_W;
const FRAME_H: i32 = PANEL_H + BAR_H;
/// World margin around the scene, metres.
const MARGIN: f32 = 0.05;
/// Frames shown in a PNG strip (fewer if the episode is shorter).
const STRIP_FRAMES: usize = 8;
/// GIF frame delay in hundredths of a second: one 0.04 s sim step.
const GIF_DELAY: u16 = 4;

/// Palette indices; the canvas stores these, so the GIF needs no quantising.
const BG: u8 = 0;
const FIXED: u8 = 1;
const FIXED_EDGE: u8 = 2;
const BLOCK: u8 = 3;
const BLOCK_TRAIL: u8 = 4;
const GOAL: u8 = 5;
const GRIP: u8 = 6;
const FINGER: u8 = 7;
const BAR_BG: u8 = 8;
const FRAME_EDGE: u8 = 9;
const PALETTE: [[u8; 3]; 10] = [
    [255, 255, 255],
    [195, 195, 195],
    [100, 100, 100],
    [255, 140, 0],
    [240, 175, 100],
    [215, 25, 25],
    [40, 90, 225],
    [20, 30, 120],
    [225, 225, 225],
    [40, 40, 40],
];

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
    let scene = Scene::new(task);
    if ext == "gif" {
        write_gif(&scene, frames, writer)
    } else {
        write_png_strip(&scene, frames, writer)
    }
    .with_context(|| format!("writing {}", out.display()))
}

fn write_gif(scene: &Scene, frames: &[Snapshot], w: BufWriter<File>) -> Result<()> {
    let flat: Vec<u8> = PALETTE.iter().flatten().copied().collect();
    let mut enc = gif::Encoder::new(w, FRAME_W as u16, FRAME_H as u16, &flat)?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    let mut prev: Option<Canvas> = None;
    for i in 0..frames.len() {
        let cur = scene.draw(frames, i);
        // Only the changed rectangle is stored; earlier pixels are kept
        // (the default disposal), which keeps long episodes small.
        let (x0, y0, x1, y1) = match &prev {
            Some(p) => changed_bounds(p, &cur).unwrap_or((0, 0, 0, 0)),
            None => (0, 0, FRAME_W - 1, FRAME_H - 1),
        };
        let mut pixels = Vec::with_capacity(((x1 - x0 + 1) * (y1 - y0 + 1)) as usize);
        for y in y0..=y1 {
            let row = (y * FRAME_W) as usize;
            pixels.extend_from_slice(&cur.pix[row + x0 as usize..=row + x1 as usize]);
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
fn changed_bounds(a: &Canvas, b: &Canvas) -> Option<(i32, i32, i32, i32)> {
    let mut bounds: Option<(i32, i32, i32, i32)> = None;
    for (k, _) in a.pix.iter().zip(&b.pix).enumerate().filter(|(_, (p, q))| p != q) {
        let (x, y) = (k as i32 % FRAME_W, k as i32 / FRAME_W);
        bounds = Some(match bounds {
            None => (x, y, x, y),
            Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
        });
    }
    bounds
}

fn write_png_strip(scene: &Scene, frames: &[Snapshot], w: BufWriter<File>) -> Result<()> {
    let picks = strip_indices(frames.len());
    let mut rgb = Vec::with_capacity(picks.len() * (FRAME_W * FRAME_H * 3) as usize);
    for &i in &picks {
        rgb.extend(scene.draw(frames, i).pix.iter().flat_map(|&c| PALETTE[c as usize]));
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

/// What stays fixed over an episode: the boxes and the two projections.
struct Scene {
    boxes: Vec<qmp_sim::scene::FixedBox>,
    top: Panel,
    side: Panel,
}

impl Scene {
    fn new(task: Task) -> Scene {
        // The window holds every fixed box and the whole workspace, so the
        // view does not move between frames or episodes of one task.
        let [mut lo, mut hi] = task.workspace();
        let mut boxes = fixed_boxes(task);
        for b in &boxes {
            for a in 0..3 {
                lo[a] = lo[a].min(b.centre[a] - b.half[a]);
                hi[a] = hi[a].max(b.centre[a] + b.half[a]);
            }
        }
        for a in 0..3 {
            lo[a] -= MARGIN;
            hi[a] += MARGIN;
        }
        // One scale for both panels, so x reads the same in each.
        let span = |a: usize| hi[a] - lo[a];
        let fit = |a: usize, pixels: i32| pixels as f32 / span(a);
        let scale = fit(0, PANEL_W).min(fit(1, PANEL_H)).min(fit(2, PANEL_H));
        let panel = |left: i32, v: usize| Panel {
            left,
            axes: (0, v),
            scale,
            // Centre the window inside the panel.
            u0: lo[0] - (PANEL_W as f32 / scale - span(0)) / 2.0,
            v0: lo[v] - (PANEL_H as f32 / scale - span(v)) / 2.0,
        };
        // Seen from above, higher boxes must cover lower ones.
        boxes.sort_by(|a, b| (a.centre[2] + a.half[2]).total_cmp(&(b.centre[2] + b.half[2])));
        Scene {
            boxes,
            top: panel(0, 1),
            side: panel(PANEL_W, 2),
        }
    }

    /// Draws frame `i` with the trails of frames `0..=i`.
    fn draw(&self, frames: &[Snapshot], i: usize) -> Canvas {
        let mut c = Canvas::new(FRAME_W, FRAME_H);
        for p in [&self.top, &self.side] {
            c.clip = (p.left, 0, p.left + PANEL_W - 1, PANEL_H - 1);
            self.draw_panel(&mut c, p, &frames[..=i]);
            c.outline(p.left, 0, p.left + PANEL_W - 1, PANEL_H - 1, FRAME_EDGE);
        }
        c.clip = (0, 0, FRAME_W - 1, FRAME_H - 1);
        draw_progress(&mut c, i, frames.len());
        c
    }

    fn draw_panel(&self, c: &mut Canvas, p: &Panel, history: &[Snapshot]) {
        // All fills before all outlines, so walls hidden behind others in
        // one projection (the bins in the side view) still show their edges.
        for b in &self.boxes {
            p.draw_box(c, b.centre, b.half, Some(FIXED), None);
        }
        for b in &self.boxes {
            p.draw_box(c, b.centre, b.half, None, Some(FIXED_EDGE));
        }
        p.polyline(c, history.iter().filter_map(|s| s.block), BLOCK_TRAIL);
        p.polyline(c, history.iter().map(|s| s.grip), GRIP);
        let now = history[history.len() - 1];
        if let Some(block) = now.block {
            p.draw_box(c, block, [BLOCK_HALF_SIZE; 3], Some(BLOCK), None);
        }
        // The goal goes over the block, so a reached goal stays visible.
        let (gx, gy) = p.px(now.goal);
        c.ring(gx, gy, 5, 3, GOAL);
        // The gripper last: it is above everything in the top view.
        let pad = |origin: [f32; 3], side: f32| {
            [
                origin[0],
                origin[1] + side * FINGER_HALF[1],
                origin[2] + FINGER_OFFSET_Z,
            ]
        };
        p.draw_box(c, pad(now.finger_left, 1.0), FINGER_HALF, Some(FINGER), None);
        p.draw_box(c, pad(now.finger_right, -1.0), FINGER_HALF, Some(FINGER), None);
        let palm = [now.grip[0], now.grip[1], now.grip[2] + PALM_OFFSET_Z];
        p.draw_box(c, palm, PALM_HALF, None, Some(GRIP));
    }
}

/// A bar along the bottom, filled in proportion to `(i + 1) / n`.
fn draw_progress(c: &mut Canvas, i: usize, n: usize) {
    let (x0, x1, y0, y1) = (8, FRAME_W - 9, PANEL_H + 5, FRAME_H - 6);
    c.fill(x0, y0, x1, y1, BAR_BG);
    let filled = x0 + ((x1 - x0) as f32 * (i + 1) as f32 / n as f32).round() as i32;
    c.fill(x0, y0, filled, y1, GRIP);
    c.outline(x0, y0, x1, y1, FRAME_EDGE);
}

/// An orthographic projection of world axes `axes` onto one panel.
struct Panel {
    /// Left edge of the panel in the frame, pixels.
    left: i32,
    /// World axes shown as (right, up).
    axes: (usize, usize),
    /// Pixels per metre.
    scale: f32,
    /// World coordinates of the panel's bottom-left corner.
    u0: f32,
    v0: f32,
}

impl Panel {
    /// Pixel of a world point (image y grows downward).
    fn px(&self, p: [f32; 3]) -> (i32, i32) {
        let u = (p[self.axes.0] - self.u0) * self.scale;
        let v = (p[self.axes.1] - self.v0) * self.scale;
        (self.left + u.round() as i32, PANEL_H - 1 - v.round() as i32)
    }

    fn draw_box(&self, c: &mut Canvas, centre: [f32; 3], half: [f32; 3], fill: Option<u8>, edge: Option<u8>) {
        let lo: [f32; 3] = std::array::from_fn(|a| centre[a] - half[a]);
        let hi: [f32; 3] = std::array::from_fn(|a| centre[a] + half[a]);
        let ((xa, ya), (xb, yb)) = (self.px(lo), self.px(hi));
        let (x0, x1, y0, y1) = (xa.min(xb), xa.max(xb), ya.min(yb), ya.max(yb));
        if let Some(col) = fill {
            c.fill(x0, y0, x1, y1, col);
        }
        if let Some(col) = edge {
            c.outline(x0, y0, x1, y1, col);
        }
    }

    fn polyline(&self, c: &mut Canvas, points: impl Iterator<Item = [f32; 3]>, col: u8) {
        let mut last: Option<(i32, i32)> = None;
        for q in points.map(|p| self.px(p)) {
            if let Some(l) = last {
                c.line(l, q, col);
            }
            last = Some(q);
        }
    }
}

/// An indexed-colour image; every write is clipped to `clip` (inclusive).
struct Canvas {
    w: i32,
    pix: Vec<u8>,
    clip: (i32, i32, i32, i32),
}

impl Canvas {
    fn new(w: i32, h: i32) -> Canvas {
        Canvas {
            w,
            pix: vec![BG; (w * h) as usize],
            clip: (0, 0, w - 1, h - 1),
        }
    }

    fn set(&mut self, x: i32, y: i32, col: u8) {
        let (x0, y0, x1, y1) = self.clip;
        if (x0..=x1).contains(&x) && (y0..=y1).contains(&y) {
            self.pix[(y * self.w + x) as usize] = col;
        }
    }

    fn fill(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, col: u8) {
        // Clamp first so a huge off-screen box costs nothing.
        let (cx0, cy0, cx1, cy1) = self.clip;
        for y in y0.max(cy0)..=y1.min(cy1) {
            for x in x0.max(cx0)..=x1.min(cx1) {
                self.set(x, y, col);
            }
        }
    }

    fn outline(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, col: u8) {
        self.line((x0, y0), (x1, y0), col);
        self.line((x0, y1), (x1, y1), col);
        self.line((x0, y0), (x0, y1), col);
        self.line((x1, y0), (x1, y1), col);
    }

    /// Bresenham's line, both ends included.
    fn line(&mut self, (mut x, mut y): (i32, i32), (x1, y1): (i32, i32), col: u8) {
        let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
        let (sx, sy) = ((x1 - x).signum(), (y1 - y).signum());
        let mut err = dx + dy;
        loop {
            self.set(x, y, col);
            if x == x1 && y == y1 {
                return;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// The pixels between radius `inner` and `outer` around a centre.
    fn ring(&mut self, cx: i32, cy: i32, outer: i32, inner: i32, col: u8) {
        for y in -outer..=outer {
            for x in -outer..=outer {
                let d2 = x * x + y * y;
                if d2 <= outer * outer && d2 >= inner * inner {
                    self.set(cx + x, cy + y, col);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
