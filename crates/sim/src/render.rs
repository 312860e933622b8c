//! Drawing one moment of an episode: a top view and a side view of the
//! scene, side by side above a progress bar, as an indexed-colour image.
//!
//! What it is: a tiny software rasteriser (filled and outlined rectangles,
//! lines, discs) over [`PALETTE`] indices, shared by the CLI (which encodes
//! GIFs and PNG strips) and the Python package (whose `render()` returns
//! the RGB pixels). What it is not: a physics debugger or a 3-D renderer.
//! Boxes are drawn as axis-aligned orthographic projections, the block's
//! rotation is ignored, and contacts, forces and collider details are not
//! shown.

use crate::Snapshot;
use crate::scene::{FINGER_HALF, FINGER_OFFSET_Z, FixedBox, PALM_HALF, PALM_OFFSET_Z, fixed_boxes};
use crate::task::{BLOCK_HALF_SIZE, Task};

/// Size of one view panel, pixels.
const PANEL_W: i32 = 320;
const PANEL_H: i32 = 240;
/// Height of the progress bar strip under the panels.
const BAR_H: i32 = 20;
/// Width of a frame, pixels: two panels side by side.
pub const FRAME_WIDTH: usize = 2 * PANEL_W as usize;
/// Height of a frame, pixels: the panels above the bar.
pub const FRAME_HEIGHT: usize = (PANEL_H + BAR_H) as usize;
const FRAME_W: i32 = FRAME_WIDTH as i32;
const FRAME_H: i32 = FRAME_HEIGHT as i32;
/// World margin around the scene, metres.
const MARGIN: f32 = 0.05;

/// Palette indices; frames store these, so a GIF needs no quantising.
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
/// The RGB colour of each palette index a [`Frame`] holds.
pub const PALETTE: [[u8; 3]; 10] = [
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

/// One drawn frame: [`FRAME_WIDTH`] x [`FRAME_HEIGHT`] palette indices, row by row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Palette indices ([`PALETTE`]), row-major from the top-left corner.
    pub pixels: Vec<u8>,
}

impl Frame {
    /// The frame as RGB bytes, row-major (height x width x 3).
    pub fn rgb(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.pixels.len() * 3);
        self.push_rgb(&mut out);
        out
    }

    /// Appends the frame's RGB bytes to `out`.
    pub fn push_rgb(&self, out: &mut Vec<u8>) {
        out.extend(self.pixels.iter().flat_map(|&c| PALETTE[c as usize]));
    }
}

/// What stays fixed over the episodes of a task: the boxes and the two
/// projections, so the view does not move between frames or episodes.
pub struct Renderer {
    boxes: Vec<FixedBox>,
    top: Panel,
    side: Panel,
}

impl Renderer {
    /// The views of `task`'s scene.
    pub fn new(task: Task) -> Renderer {
        // The window holds every fixed box and the whole workspace.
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
        Renderer {
            boxes,
            top: panel(0, 1),
            side: panel(PANEL_W, 2),
        }
    }

    /// Draws the last snapshot of `history` with the trails of all of them;
    /// the progress bar is filled to `history.len() / frames` (the episode's
    /// frame count: reset plus steps).
    ///
    /// # Panics
    /// If `history` is empty.
    pub fn draw(&self, history: &[Snapshot], frames: usize) -> Frame {
        assert!(!history.is_empty(), "a frame needs at least one snapshot");
        let mut c = Canvas::new(FRAME_W, FRAME_H);
        for p in [&self.top, &self.side] {
            c.clip = (p.left, 0, p.left + PANEL_W - 1, PANEL_H - 1);
            self.draw_panel(&mut c, p, history);
            c.outline(p.left, 0, p.left + PANEL_W - 1, PANEL_H - 1, FRAME_EDGE);
        }
        c.clip = (0, 0, FRAME_W - 1, FRAME_H - 1);
        draw_progress(&mut c, history.len(), frames.max(1));
        Frame { pixels: c.pix }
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

/// A bar along the bottom, filled in proportion to `done / total`.
fn draw_progress(c: &mut Canvas, done: usize, total: usize) {
    let (x0, x1, y0, y1) = (8, FRAME_W - 9, PANEL_H + 5, FRAME_H - 6);
    c.fill(x0, y0, x1, y1, BAR_BG);
    let filled = x0 + ((x1 - x0) as f32 * done as f32 / total as f32).round() as i32;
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
    use crate::FetchEnv;

    #[test]
    fn frames_show_the_scene_and_follow_the_episode() {
        let mut env = FetchEnv::new(Task::PickAndPlace);
        env.reset(0);
        let r = Renderer::new(Task::PickAndPlace);
        let mut history = vec![env.snapshot().unwrap()];
        let first = r.draw(&history, 51);
        assert_eq!(first.pixels.len(), FRAME_WIDTH * FRAME_HEIGHT);
        assert_eq!(first.rgb().len(), 3 * FRAME_WIDTH * FRAME_HEIGHT);
        for colour in [FIXED, BLOCK, GOAL, GRIP, FINGER] {
            assert!(first.pixels.contains(&colour), "colour {colour} missing");
        }
        for _ in 0..5 {
            env.step(&[1.0, 0.0, 0.5, 0.0]).unwrap();
            history.push(env.snapshot().unwrap());
        }
        let later = r.draw(&history, 51);
        assert_ne!(first, later, "the gripper moved");
        // The same history draws the same frame.
        assert_eq!(later, r.draw(&history, 51));
    }
}
