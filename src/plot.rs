//! Training curves as PNG, for humans: success rate against training cycle,
//! one line per run or method, optionally over a translucent spread band.
//!
//! What it is: a tiny software rasteriser (anti-aliased strokes, filled
//! spans and rectangles) over an RGB buffer, an embedded 5x7 bitmap font and
//! the `png` encoder, so charts need no font or plotting dependency.
//! What it is not: a general plotting library. Size, palette, layout and
//! legend placement are fixed (inside the plot for up to two series with
//! short labels, below it otherwise); there are no log axes, markers or
//! annotations.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result};

/// Output size, pixels.
const WIDTH: i32 = 800;
const HEIGHT: i32 = 500;
/// Each font pixel is drawn as a `SCALE` x `SCALE` block: 5x7 is too small to read at 1.
const SCALE: i32 = 2;
/// Height of capitals; the descender row hangs below it.
const CAP_H: i32 = 7 * SCALE;
/// Height of one text line including the descender and a gap.
const LINE_H: i32 = 9 * SCALE;
/// Height of one legend row.
const LEGEND_ROW_H: i32 = LINE_H + 6;
/// Plot area margins that do not depend on the tick labels.
const TOP: i32 = 44;
const RIGHT: i32 = 24;
const BOTTOM: i32 = 62;
/// Stroke widths, pixels; a lone point is drawn as a dot so it stays visible.
const LINE_WIDTH: f64 = 2.0;
const DOT_DIAMETER: f64 = 7.0;
/// Opacity of spread bands, low enough that lines behind them stay visible.
const BAND_ALPHA: f64 = 0.2;

/// Colours as 0xRRGGBB.
const WHITE: u32 = 0xFFFFFF;
const GRID: u32 = 0xE4E4E4;
const FRAME: u32 = 0x5A5A5A;
const INK: u32 = 0x191919;
/// Series colours: blue, orange, green, red, purple, brown, pink, grey.
const PALETTE: [u32; 8] = [
    0x1F77B4, 0xFF7F0E, 0x2CA02C, 0xD62728, 0x9467BD, 0x8C564B, 0xE377C2, 0x7F7F7F,
];

/// One curve.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// (x, y) in drawing order; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// Optional (x, low, high) band drawn translucent behind the line.
    pub band: Vec<(f64, f64, f64)>,
}

/// A chart.
pub struct Chart {
    /// Text centred above the plot.
    pub title: String,
    /// Text under the x axis.
    pub x_label: String,
    /// Text beside the y axis, reading upwards.
    pub y_label: String,
    /// Curves, coloured in order from a fixed palette.
    pub series: Vec<Series>,
    /// Fixed y range, e.g. `Some((0.0, 1.0))` for success rates; `None` = fit the data.
    pub y_range: Option<(f64, f64)>,
}

/// A series' finite points and band entries.
type Finite = (Vec<(f64, f64)>, Vec<(f64, f64, f64)>);

impl Chart {
    /// Draws the chart and writes it to `path` as an RGB PNG, 800x500 with
    /// up to two series; with more, the legend goes below the plot and the
    /// image grows by its height.
    ///
    /// Missing parent directories are created. The file is written next to
    /// `path` and renamed over it, because charts are redrawn every training
    /// cycle and a viewer may be reading the old one meanwhile.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let canvas = self.draw();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating directory {}", dir.display()))?;
        }
        let tmp = path.with_extension("png.tmp");
        canvas
            .encode(&tmp)
            .with_context(|| format!("writing chart {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
    }

    fn draw(&self) -> Canvas {
        let mut cv = Canvas::new(WIDTH, HEIGHT + self.legend_below());
        let data: Vec<Finite> = self.series.iter().map(finite).collect();
        let f = self.frame(&data);
        f.draw_grid_and_axes(&mut cv);
        let (x0, y0, x1, y1) = (f.left + 1, f.top + 1, f.right, f.bottom);
        // Bands first, so no band covers another series' line.
        for (i, (_, band)) in data.iter().enumerate() {
            f.fill_band(&mut cv, band);
            cv.flush(PALETTE[i % 8], BAND_ALPHA, (x0, y0, x1, y1));
        }
        for (i, (pts, _)) in data.iter().enumerate() {
            f.stroke(&mut cv, pts);
            // A little outside the frame, so a curve sitting at 1.0 is not cut in half.
            cv.flush(PALETTE[i % 8], 1.0, (x0 - 3, y0 - 3, x1 + 3, y1 + 3));
        }
        self.draw_labels(&mut cv, &f);
        self.draw_legend(&mut cv, &f);
        cv
    }

    /// Axes fitted to the data, and a plot area leaving room for the labels.
    fn frame(&self, data: &[Finite]) -> Frame {
        let xs = || {
            data.iter()
                .flat_map(|(p, b)| p.iter().map(|q| q.0).chain(b.iter().map(|q| q.0)))
        };
        let ys = data
            .iter()
            .flat_map(|(p, b)| p.iter().map(|q| q.1).chain(b.iter().flat_map(|q| [q.1, q.2])));
        let y = match self.y_range {
            Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => axis(lo, hi, nice_step((hi - lo) / 5.0)),
            _ => fitted_axis(bounds(ys)),
        };
        let left = 12 + LINE_H + 12 + y.widest_label() + 10;
        let right = WIDTH - RIGHT;
        let integer = xs().all(|v| (v - v.round()).abs() < 1e-9);
        let x = spaced_axis(bounds(xs()), integer, (right - left) as f64);
        Frame {
            left,
            top: TOP,
            right,
            bottom: HEIGHT - BOTTOM,
            x,
            y,
        }
    }

    fn draw_labels(&self, cv: &mut Canvas, f: &Frame) {
        cv.text((WIDTH - text_width(&self.title)) / 2, 14, &self.title, INK, false);
        let (xw, yw) = (text_width(&self.x_label), text_width(&self.y_label));
        let x_top = f.bottom + 10 + LINE_H + 6;
        cv.text((f.left + f.right - xw) / 2, x_top, &self.x_label, INK, false);
        cv.text(12, (f.top + f.bottom + yw) / 2, &self.y_label, INK, true);
    }

    /// Height of the legend box.
    fn legend_h(&self) -> i32 {
        LEGEND_ROW_H * self.series.len() as i32 + 10
    }

    /// Legend box width.
    fn legend_w(&self) -> i32 {
        self.series.iter().map(|s| text_width(&s.label)).max().unwrap_or(0) + 54
    }

    /// Extra image height for a legend below the plot (more than two series,
    /// or labels wider than half the image: a box inside the plot would
    /// cover the curves).
    fn legend_below(&self) -> i32 {
        if self.series.len() > 2 || self.legend_w() > WIDTH / 2 {
            self.legend_h() + 12
        } else {
            0
        }
    }

    /// Legend box: in the lower right of the plot area, where rising curves
    /// rarely are, or below the plot when it would cover too much of it.
    fn draw_legend(&self, cv: &mut Canvas, f: &Frame) {
        if self.series.is_empty() {
            return;
        }
        let row_h = LEGEND_ROW_H;
        let (w, h) = (self.legend_w(), self.legend_h());
        let (x0, y0) = if self.legend_below() > 0 {
            (f.left.min(WIDTH - 4 - w).max(4), HEIGHT)
        } else {
            (f.right - 12 - w, f.bottom - 12 - h)
        };
        cv.rect(x0, y0, x0 + w, y0 + h, FRAME, 1.0);
        cv.rect(x0 + 1, y0 + 1, x0 + w - 1, y0 + h - 1, WHITE, 1.0);
        for (i, s) in self.series.iter().enumerate() {
            let cy = y0 + 5 + row_h * i as i32 + row_h / 2;
            if !s.band.is_empty() {
                cv.rect(x0 + 10, cy - 7, x0 + 36, cy + 7, PALETTE[i % 8], BAND_ALPHA);
            }
            cv.rect(x0 + 10, cy - 1, x0 + 36, cy + 1, PALETTE[i % 8], 1.0);
            cv.text(x0 + 44, cy - CAP_H / 2, &s.label, INK, false);
        }
    }
}

fn finite(s: &Series) -> Finite {
    let points = s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite());
    let band = s.band.iter().filter(|b| [b.0, b.1, b.2].iter().all(|v| v.is_finite()));
    (points.copied().collect(), band.copied().collect())
}

/// (min, max) of the values, widened when they are all equal so an axis has a span;
/// (0, 1) when there are none.
fn bounds(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + lo.abs()) {
        let pad = (lo.abs() * 0.1).max(0.5);
        return (lo - pad, hi + pad);
    }
    (lo, hi)
}

/// The smallest step of the form 1, 2 or 5 x 10^k that is at least `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let fits = |m: &f64| m * mag >= raw * (1.0 - 1e-9);
    [1.0, 2.0, 5.0].into_iter().find(fits).unwrap_or(10.0) * mag
}

fn axis(lo: f64, hi: f64, step: f64) -> Axis {
    Axis { lo, hi, step }
}

/// A y axis rounded out to whole steps, so the top and bottom carry labels.
fn fitted_axis((lo, hi): (f64, f64)) -> Axis {
    let step = nice_step((hi - lo) / 5.0);
    axis((lo / step).floor() * step, (hi / step).ceil() * step, step)
}

/// An x axis spanning exactly the data, with a step wide enough that the
/// tick labels do not collide; integer steps when the data are integers.
fn spaced_axis((lo, hi): (f64, f64), integer: bool, width_px: f64) -> Axis {
    let step = nice_step((hi - lo) / 8.0);
    let mut a = axis(lo, hi, if integer { step.max(1.0) } else { step });
    // Bounded, because a non-finite span would never space out.
    for _ in 0..20 {
        if (a.widest_label() + 24) as f64 <= a.step / (hi - lo) * width_px {
            break;
        }
        a.step = nice_step(a.step * 1.5);
    }
    a
}

/// The value range an axis shows and its tick step.
struct Axis {
    lo: f64,
    hi: f64,
    step: f64,
}

impl Axis {
    /// Multiples of the step inside the range (capped, for absurd ranges).
    fn ticks(&self) -> Vec<f64> {
        let first = (self.lo / self.step - 1e-9).ceil() as i64;
        let last = (self.hi / self.step + 1e-9).floor() as i64;
        (first..=last).take(200).map(|k| k as f64 * self.step).collect()
    }

    /// Just enough decimals to tell ticks apart; no "-0.0".
    fn label(&self, v: f64) -> String {
        let decimals = (-(self.step.log10() + 1e-9).floor()).max(0.0) as usize;
        let v = if v.abs() < self.step * 1e-6 { 0.0 } else { v };
        format!("{v:.decimals$}")
    }

    fn widest_label(&self) -> i32 {
        let widths = self.ticks().into_iter().map(|v| text_width(&self.label(v)));
        widths.max().unwrap_or(0)
    }

    fn frac(&self, v: f64) -> f64 {
        (v - self.lo) / (self.hi - self.lo)
    }
}

/// The plot area (pixel rows and columns of its frame) and the axes mapped onto it.
struct Frame {
    left: i32,
    top: i32,
    right: i32,
    bottom: i32,
    x: Axis,
    y: Axis,
}

impl Frame {
    /// Data to continuous pixel coordinates; axis ends land on the frame's pixel centres.
    fn px(&self, (x, y): (f64, f64)) -> (f64, f64) {
        let (w, h) = ((self.right - self.left) as f64, (self.bottom - self.top) as f64);
        let px = self.left as f64 + 0.5 + self.x.frac(x) * w;
        (px, self.bottom as f64 + 0.5 - self.y.frac(y) * h)
    }

    fn draw_grid_and_axes(&self, cv: &mut Canvas) {
        let (l, t, r, b) = (self.left, self.top, self.right, self.bottom);
        for v in self.x.ticks() {
            let c = self.px((v, self.y.lo)).0.floor() as i32;
            cv.rect(c, t, c + 1, b, GRID, 1.0);
            cv.rect(c, b, c + 1, b + 6, FRAME, 1.0);
            // Centred under the tick, but kept on the image at the ends.
            let (s, w) = (self.x.label(v), text_width(&self.x.label(v)));
            cv.text((c - w / 2).clamp(0, WIDTH - w), b + 10, &s, INK, false);
        }
        for v in self.y.ticks() {
            let row = self.px((self.x.lo, v)).1.floor() as i32;
            cv.rect(l, row, r, row + 1, GRID, 1.0);
            cv.rect(l - 5, row, l, row + 1, FRAME, 1.0);
            let s = self.y.label(v);
            cv.text(l - 10 - text_width(&s), row - CAP_H / 2, &s, INK, false);
        }
        cv.rect(l, t, r + 1, t + 1, FRAME, 1.0);
        cv.rect(l, b, r + 1, b + 1, FRAME, 1.0);
        cv.rect(l, t, l + 1, b, FRAME, 1.0);
        cv.rect(r, t, r + 1, b, FRAME, 1.0);
    }

    /// The series' line into the coverage layer.
    fn stroke(&self, cv: &mut Canvas, pts: &[(f64, f64)]) {
        let px: Vec<_> = pts.iter().map(|&p| self.px(p)).collect();
        match px.as_slice() {
            [p] => cv.stroke(*p, *p, DOT_DIAMETER),
            _ => px.windows(2).for_each(|w| cv.stroke(w[0], w[1], LINE_WIDTH)),
        }
    }

    /// The band into the coverage layer, column by column between its low and high edges.
    fn fill_band(&self, cv: &mut Canvas, band: &[(f64, f64, f64)]) {
        let edge = |&(x, lo, hi): &(f64, f64, f64)| {
            let ((px, a), (_, b)) = (self.px((x, lo)), self.px((x, hi)));
            (px, a.min(b), a.max(b))
        };
        let mut b: Vec<_> = band.iter().map(edge).collect();
        b.sort_by(|p, q| p.0.total_cmp(&q.0));
        if let [(x, lo, hi)] = b[..] {
            // A band at one x: a bar as wide as a dot, so it is still visible.
            b = vec![(x - 3.5, lo, hi), (x + 3.5, lo, hi)];
        }
        for w in b.windows(2) {
            let (p, q) = (w[0], w[1]);
            let (start, end) = (p.0.floor().max(0.0) as i32, q.0.ceil().min(WIDTH as f64) as i32);
            for x in start..end {
                let t = ((x as f64 + 0.5 - p.0) / (q.0 - p.0).max(1e-9)).clamp(0.0, 1.0);
                cv.column(x, p.1 + t * (q.1 - p.1), p.2 + t * (q.2 - p.2));
            }
        }
    }
}

/// An RGB8 image, row-major, plus a coverage layer for the shape being drawn.
/// Pieces of one shape take the maximum coverage, so the joints of a polyline
/// do not come out darker than its segments; `flush` then blends it once.
struct Canvas {
    w: i32,
    h: i32,
    rgb: Vec<u8>,
    cov: Vec<f32>,
}

impl Canvas {
    fn new(w: i32, h: i32) -> Self {
        let n = (w * h) as usize;
        Self {
            w,
            h,
            rgb: vec![255; 3 * n],
            cov: vec![0.0; n],
        }
    }

    fn inside(&self, x: i32, y: i32) -> bool {
        (0..self.w).contains(&x) && (0..self.h).contains(&y)
    }

    fn blend(&mut self, x: i32, y: i32, c: u32, alpha: f64) {
        if self.inside(x, y) {
            let i = ((y * self.w + x) * 3) as usize;
            for (dst, src) in self.rgb[i..i + 3].iter_mut().zip(&c.to_be_bytes()[1..]) {
                *dst = (*dst as f64 + (*src as f64 - *dst as f64) * alpha).round() as u8;
            }
        }
    }

    /// Half-open rectangle [x0, x1) x [y0, y1).
    fn rect(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, c: u32, alpha: f64) {
        for y in y0.max(0)..y1.min(self.h) {
            for x in x0.max(0)..x1.min(self.w) {
                self.blend(x, y, c, alpha);
            }
        }
    }

    fn cover(&mut self, x: i32, y: i32, c: f64) {
        if self.inside(x, y) {
            let v = &mut self.cov[(y * self.w + x) as usize];
            *v = v.max(c as f32);
        }
    }

    /// A segment `width` wide with round ends, anti-aliased by distance from it.
    fn stroke(&mut self, a: (f64, f64), b: (f64, f64), width: f64) {
        let r = width / 2.0;
        let x0 = (a.0.min(b.0) - r - 1.0).floor().max(0.0) as i32;
        let x1 = (a.0.max(b.0) + r + 1.0).ceil().min(self.w as f64) as i32;
        let y0 = (a.1.min(b.1) - r - 1.0).floor().max(0.0) as i32;
        let y1 = (a.1.max(b.1) + r + 1.0).ceil().min(self.h as f64) as i32;
        for (x, y) in (y0..y1).flat_map(|y| (x0..x1).map(move |x| (x, y))) {
            let d = segment_distance((x as f64 + 0.5, y as f64 + 0.5), a, b);
            self.cover(x, y, (r + 0.5 - d).clamp(0.0, 1.0));
        }
    }

    /// Column `x` between `top` and `bottom`, with fractional end pixels.
    fn column(&mut self, x: i32, top: f64, bottom: f64) {
        let (y0, y1) = (top.floor().max(0.0) as i32, bottom.ceil().min(self.h as f64) as i32);
        for y in y0..y1 {
            self.cover(x, y, bottom.min(y as f64 + 1.0) - top.max(y as f64));
        }
    }

    /// Blends the coverage layer in one colour inside the half-open `clip`, then clears it.
    fn flush(&mut self, c: u32, alpha: f64, (x0, y0, x1, y1): (i32, i32, i32, i32)) {
        for (x, y) in (y0..y1).flat_map(|y| (x0..x1).map(move |x| (x, y))) {
            if self.inside(x, y) {
                let cov = self.cov[(y * self.w + x) as usize] as f64;
                self.blend(x, y, c, cov * alpha);
            }
        }
        self.cov.fill(0.0);
    }

    /// Text with its top left at (x, y); `vertical` turns it a quarter left,
    /// reading upwards from (x, y) as its bottom left.
    fn text(&mut self, x: i32, y: i32, s: &str, c: u32, vertical: bool) {
        for (i, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, col) in (0..8).flat_map(|r| (0..5).map(move |c| (r, c))) {
                if (g >> (56 - 8 * row) >> (4 - col)) & 1 == 1 {
                    let (gx, gy) = ((i as i32 * 6 + col) * SCALE, row * SCALE);
                    let (px, py) = if vertical {
                        (x + gy, y - gx - SCALE)
                    } else {
                        (x + gx, y + gy)
                    };
                    self.rect(px, py, px + SCALE, py + SCALE, c, 1.0);
                }
            }
        }
    }

    fn encode(&self, path: &Path) -> Result<()> {
        let mut enc = png::Encoder::new(BufWriter::new(File::create(path)?), self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&self.rgb)?;
        Ok(writer.finish()?)
    }
}

fn segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    // A zero-length segment has a zero numerator, so the guard only avoids 0 / 0.
    let t = (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2.max(1e-12)).clamp(0.0, 1.0);
    (p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy)
}

/// Width in pixels of `s` drawn with [`Canvas::text`]: 6 columns a character, less the last gap.
fn text_width(s: &str) -> i32 {
    (s.chars().count() as i32 * 6 - 1).max(0) * SCALE
}

/// The bitmap of `ch`; a small box for anything outside printable ASCII.
fn glyph(ch: char) -> u64 {
    match ch as u32 {
        c @ 32..=126 => FONT[(c - 32) as usize],
        _ => 0x00001F1111111F00,
    }
}

/// 5x7 glyphs for ASCII 32..=126, plus one descender row. Each glyph is 8
/// rows, top row in the high byte; in each row bit 4 is the leftmost column.
#[rustfmt::skip]
const FONT: [u64; 95] = [
    0x0000000000000000, 0x0404040404000400, 0x0A0A0A0000000000, 0x0A0A1F0A1F0A0A00, //   ! " #
    0x040F140E051E0400, 0x1819020408130300, 0x0C12140815120D00, 0x0404040000000000, // $ % & '
    0x0204080808040200, 0x0804020202040800, 0x0004150E15040000, 0x0004041F04040000, // ( ) * +
    0x00000000000C0C08, 0x0000001F00000000, 0x00000000000C0C00, 0x0101020408101000, // , - . /
    0x0E11131519110E00, 0x040C040404040E00, 0x0E11010204081F00, 0x1F02040201110E00, // 0 1 2 3
    0x02060A121F020200, 0x1F101E0101110E00, 0x0608101E11110E00, 0x1F01020408080800, // 4 5 6 7
    0x0E11110E11110E00, 0x0E11110F01020C00, 0x000C0C000C0C0000, 0x000C0C000C0C0800, // 8 9 : ;
    0x0204081008040200, 0x00001F001F000000, 0x0804020102040800, 0x0E11010204000400, // < = > ?
    0x0E11171517100E00, 0x0E11111F11111100, 0x1E11111E11111E00, 0x0E11101010110E00, // @ A B C
    0x1E11111111111E00, 0x1F10101E10101F00, 0x1F10101E10101000, 0x0E11101711110F00, // D E F G
    0x1111111F11111100, 0x0E04040404040E00, 0x0702020202120C00, 0x1112141814121100, // H I J K
    0x1010101010101F00, 0x111B151511111100, 0x1111191513111100, 0x0E11111111110E00, // L M N O
    0x1E11111E10101000, 0x0E11111115120D00, 0x1E11111E14121100, 0x0F10100E01011E00, // P Q R S
    0x1F04040404040400, 0x1111111111110E00, 0x11111111110A0400, 0x1111111515150A00, // T U V W
    0x11110A040A111100, 0x11110A0404040400, 0x1F01020408101F00, 0x0E08080808080E00, // X Y Z [
    0x1010080402010100, 0x0E02020202020E00, 0x040A110000000000, 0x000000000000001F, // \ ] ^ _
    0x0804020000000000, 0x00000E010F110F00, 0x10101E1111111E00, 0x00000E1010110E00, // ` a b c
    0x01010F1111110F00, 0x00000E111F100E00, 0x0609081C08080800, 0x00000F11110F010E, // d e f g
    0x1010161911111100, 0x04000C0404040E00, 0x020006020202120C, 0x1010121418141200, // h i j k
    0x0C04040404040E00, 0x00001A1515151500, 0x0000161911111100, 0x00000E1111110E00, // l m n o
    0x00001E11111E1010, 0x00000F11110F0101, 0x0000161910101000, 0x00000F100E011E00, // p q r s
    0x08081C0808090600, 0x0000111111130D00, 0x00001111110A0400, 0x0000111115150A00, // t u v w
    0x0000110A040A1100, 0x00001111110F010E, 0x00001F0204081F00, 0x0304040804040300, // x y z {
    0x0404040404040400, 0x1804040204041800, 0x0000081502000000, // | } ~
];

#[cfg(test)]
mod tests {
    use super::*;

    fn series(label: &str, points: Vec<(f64, f64)>, band: Vec<(f64, f64, f64)>) -> Series {
        Series {
            label: label.into(),
            points,
            band,
        }
    }

    /// A rising curve over 100 cycles with a band, and a slower one.
    fn sample() -> Chart {
        let (qmp, her) = (|c: f64| 1.0 - (-c / 25.0).exp(), |c: f64| 0.8 - 0.8 * (-c / 70.0).exp());
        let cycles = || (0..=100).map(f64::from);
        let band = cycles().map(|c| (c, qmp(c) * 0.85, (qmp(c) * 1.1).min(1.0))).collect();
        let series = vec![
            series("QMP-HER", cycles().map(|c| (c, qmp(c))).collect(), band),
            series("HER", cycles().map(|c| (c, her(c))).collect(), vec![]),
        ];
        let (title, x_label, y_label) = ("push: success rate".into(), "cycle".into(), "success".into());
        Chart {
            title,
            x_label,
            y_label,
            series,
            y_range: Some((0.0, 1.0)),
        }
    }

    fn decoded_size(path: &Path) -> (u32, u32) {
        let reader = png::Decoder::new(std::io::BufReader::new(File::open(path).unwrap()));
        let info = reader.read_info().unwrap();
        (info.info().width, info.info().height)
    }

    #[test]
    fn writes_a_decodable_png() {
        let dir = std::env::temp_dir().join(format!("qmp-plot-two-{}", std::process::id()));
        let path = dir.join("nested").join("push.png");
        sample().write_png(&path).unwrap();
        sample().write_png(&path).unwrap(); // redrawing replaces the file
        assert_eq!(decoded_size(&path), (WIDTH as u32, HEIGHT as u32));
        assert!(!path.with_extension("png.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn charts_without_data_still_render() {
        let dir = std::env::temp_dir().join(format!("qmp-plot-empty-{}", std::process::id()));
        let mut chart = sample();
        chart.series.clear();
        chart.y_range = None;
        chart.write_png(&dir.join("none.png")).unwrap();
        chart
            .series
            .push(series("nan", vec![(f64::NAN, 1.0), (2.0, f64::INFINITY)], vec![]));
        chart
            .series
            .push(series("one", vec![(3.0, 0.5)], vec![(3.0, 0.4, 0.6)]));
        chart.write_png(&dir.join("odd.png")).unwrap();
        assert_eq!(decoded_size(&dir.join("odd.png")), (WIDTH as u32, HEIGHT as u32));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_legend_of_many_series_goes_below_the_plot() {
        let dir = std::env::temp_dir().join(format!("qmp-plot-many-{}", std::process::id()));
        let mut chart = sample();
        for name in ["a", "b"] {
            chart.series.push(series(name, vec![(0.0, 0.5), (100.0, 0.5)], vec![]));
        }
        chart.write_png(&dir.join("many.png")).unwrap();
        let below = LEGEND_ROW_H * 4 + 10 + 12;
        assert_eq!(
            decoded_size(&dir.join("many.png")),
            (WIDTH as u32, (HEIGHT + below) as u32)
        );
        // Where the box would sit inside the plot (its lower edge, 13 pixels
        // above the x axis) there is no frame colour; a two-series chart has it.
        let frame = FRAME.to_be_bytes()[1..].to_vec();
        let edge = |cv: &Canvas| {
            let y = HEIGHT - BOTTOM - 13;
            (WIDTH - RIGHT - 200..WIDTH - RIGHT - 20)
                .filter(|&x| cv.rgb[((y * WIDTH + x) * 3) as usize..][..3] == frame[..])
                .count()
        };
        assert_eq!(edge(&chart.draw()), 0);
        assert!(edge(&sample().draw()) > 100);
        // Two series whose label would make the box wider than half the
        // image go below too; one character less and the box stays inside.
        let fits = (1..200)
            .take_while(|&n| text_width(&"x".repeat(n)) + 54 <= WIDTH / 2)
            .last()
            .unwrap();
        let mut wide = sample();
        wide.series[0].label = "x".repeat(fits + 1);
        assert!(wide.legend_below() > 0);
        assert_eq!(edge(&wide.draw()), 0);
        wide.series[0].label = "x".repeat(fits);
        assert_eq!(wide.legend_below(), 0);
        assert!(edge(&wide.draw()) > 100);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn text_draws_ink() {
        let mut cv = Canvas::new(200, 40);
        cv.text(4, 4, "Success 0.95", INK, false);
        let inked = cv.rgb.chunks(3).filter(|p| p != &[255; 3]).count();
        assert!(inked > 100, "only {inked} pixels inked");
        assert!((33..=126u8).all(|c| glyph(char::from(c)) != 0), "blank glyph");
        assert_ne!(glyph('\u{e9}'), glyph(' '));
    }

    #[test]
    fn ticks_are_round_and_labelled_briefly() {
        assert_eq!([0.17, 3.0, 60.0].map(nice_step), [0.2, 5.0, 100.0]);
        let x = spaced_axis((0.0, 100.0), true, 600.0);
        assert_eq!(x.ticks(), [0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        assert_eq!(spaced_axis((0.0, 3.0), true, 600.0).step, 1.0);
        let y = fitted_axis(bounds([-0.03, 0.42].into_iter()));
        assert_eq!([y.lo, 0.0, y.hi].map(|v| y.label(v)), ["-0.1", "0.0", "0.5"]);
    }
}
