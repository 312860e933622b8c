//! Line charts as PNG, for humans: success rate against training cycle,
//! one line per run or method, optionally over a translucent spread band.
//!
//! Drawn with `plotters` into an RGB buffer, encoded with `png`; text in
//! DejaVu Sans embedded in the binary (`fonts/`), so no font is looked up
//! on the machine. Size, palette and layout are fixed: 800x500, a light
//! grid, and a legend inside the plot for up to two series with short
//! labels, below it otherwise.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::axis::Axis;
use crate::text::{Canvas, FAMILY as FONT, load_font};
use crate::{Error, Result, write_atomic};

/// Image width, pixels.
pub const WIDTH: u32 = 800;
/// Image height without a legend below the plot, pixels.
pub const HEIGHT: u32 = 500;

/// Text sizes, pixels.
const TITLE_SIZE: f64 = 20.0;
const LABEL_SIZE: f64 = 16.0;
const TICK_SIZE: f64 = 14.0;
/// Height of one legend row.
const LEGEND_ROW_H: u32 = 24;
/// Stroke width of a line; a lone point is drawn as a dot so it stays visible.
const LINE_WIDTH: u32 = 2;
const DOT_RADIUS: i32 = 4;
/// Opacity of spread bands, low enough that lines behind them stay visible.
const BAND_ALPHA: f64 = 0.2;

const GRID: RGBColor = RGBColor(0xE4, 0xE4, 0xE4);
const FRAME: RGBColor = RGBColor(0x5A, 0x5A, 0x5A);
const INK: RGBColor = RGBColor(0x19, 0x19, 0x19);
/// Series colours (tab10): blue, orange, green, red, purple, brown, pink, grey, olive, cyan.
const PALETTE: [RGBColor; 10] = [
    RGBColor(0x1F, 0x77, 0xB4),
    RGBColor(0xFF, 0x7F, 0x0E),
    RGBColor(0x2C, 0xA0, 0x2C),
    RGBColor(0xD6, 0x27, 0x28),
    RGBColor(0x94, 0x67, 0xBD),
    RGBColor(0x8C, 0x56, 0x4B),
    RGBColor(0xE3, 0x77, 0xC2),
    RGBColor(0x7F, 0x7F, 0x7F),
    RGBColor(0xBC, 0xBD, 0x22),
    RGBColor(0x17, 0xBE, 0xCF),
];

/// One curve.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// (x, y) in drawing order; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// (x, low, high), drawn as a translucent fill of the series' colour
    /// behind the lines; empty for none.
    pub band: Vec<(f64, f64, f64)>,
}

/// A chart.
#[derive(Clone, Debug, Default, PartialEq)]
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
    /// Draws the chart and writes it to `path` as an RGB PNG, [`WIDTH`] x
    /// [`HEIGHT`], taller by the legend's height where the legend goes below
    /// the plot. Missing parent directories are created; the file is written
    /// beside `path` and renamed over it, as a viewer may be reading it.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let failed = |reason: String| Error::Draw {
            path: path.to_path_buf(),
            reason,
        };
        load_font().map_err(failed)?;
        let size = (WIDTH, HEIGHT + self.legend_below());
        let mut rgb = vec![255u8; 3 * (size.0 * size.1) as usize];
        self.draw(Canvas::bitmap(BitMapBackend::with_buffer(&mut rgb, size)))
            .map_err(failed)?;
        let png = encode(&rgb, size).map_err(|e| failed(e.to_string()))?;
        write_atomic(path, &png)
    }

    /// The chart as an SVG document, the same size and layout as
    /// [`Chart::write_png`]'s (text is left to the viewer's sans-serif font).
    pub fn to_svg(&self) -> std::result::Result<String, String> {
        load_font()?;
        let size = (WIDTH, HEIGHT + self.legend_below());
        let mut svg = String::new();
        let canvas = Canvas {
            inner: SVGBackend::with_string(&mut svg, size),
            raster_text: false,
        };
        self.draw(canvas)?;
        Ok(svg)
    }

    fn draw<B: DrawingBackend>(&self, canvas: Canvas<B>) -> Result<(), String> {
        let root = canvas.into_drawing_area();
        root.fill(&WHITE).map_err(reason)?;
        let (plot, _) = root.split_vertically(HEIGHT);
        let data: Vec<Finite> = self.series.iter().map(finite).collect();
        let (x, y) = self.axes(&data);
        let mut chart = ChartBuilder::on(&plot)
            .caption(&self.title, (FONT, TITLE_SIZE).into_font().color(&INK))
            .margin(12)
            .margin_right(24)
            .x_label_area_size(48)
            .y_label_area_size(y.tick_labels().iter().map(|l| text_width(l)).max().unwrap_or(0) + 46)
            .build_cartesian_2d(x.lo..x.hi, y.lo..y.hi)
            .map_err(reason)?;
        let (x_tick, y_tick) = (|v: &f64| x.label(*v), |v: &f64| y.label(*v));
        chart
            .configure_mesh()
            .bold_line_style(GRID)
            .light_line_style(TRANSPARENT)
            .axis_style(FRAME)
            .x_labels(x.labels)
            .y_labels(y.labels)
            .x_label_formatter(&x_tick)
            .y_label_formatter(&y_tick)
            .label_style((FONT, TICK_SIZE).into_font().color(&INK))
            .axis_desc_style((FONT, LABEL_SIZE).into_font().color(&INK))
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .draw()
            .map_err(reason)?;
        let (px, py) = chart.plotting_area().get_pixel_range();
        let frame = [(px.start, py.start), (px.end - 1, py.end - 1)];
        root.draw(&Rectangle::new(frame, FRAME)).map_err(reason)?;
        // Bands first, so no band covers another series' line.
        let dot_width = (x.hi - x.lo) * DOT_RADIUS as f64 / (px.end - px.start).max(1) as f64;
        for (i, (_, band)) in data.iter().enumerate() {
            let fill = PALETTE[i % PALETTE.len()].mix(BAND_ALPHA).filled();
            chart.draw_series(band_shape(band, dot_width, fill)).map_err(reason)?;
        }
        // Lines in pixels on the whole image, not clipped to the plot area,
        // so that a curve along its edge (success 1.0) is not cut in half.
        for (i, (points, _)) in data.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let pixel = |&(a, b): &(f64, f64)| chart.backend_coord(&(a, b.clamp(y.lo, y.hi)));
            match points.iter().map(pixel).collect::<Vec<_>>().as_slice() {
                [p] => root.draw(&Circle::new(*p, DOT_RADIUS, colour.filled())),
                line => root.draw(&PathElement::new(line.to_vec(), colour.stroke_width(LINE_WIDTH))),
            }
            .map_err(reason)?;
        }
        self.draw_legend(&root, (px.start, px.end, py.end))?;
        root.present().map_err(reason)
    }

    /// The axes fitted to the data.
    fn axes(&self, data: &[Finite]) -> (Axis, Axis) {
        let xs = data
            .iter()
            .flat_map(|(p, b)| p.iter().map(|q| q.0).chain(b.iter().map(|q| q.0)));
        let ys = data
            .iter()
            .flat_map(|(p, b)| p.iter().map(|q| q.1).chain(b.iter().flat_map(|q| [q.1, q.2])));
        (Axis::x(xs), Axis::y(self.y_range, ys))
    }

    /// Legend box width.
    fn legend_w(&self) -> u32 {
        self.series.iter().map(|s| text_width(&s.label)).max().unwrap_or(0) + 54
    }

    fn legend_h(&self) -> u32 {
        LEGEND_ROW_H * self.series.len() as u32 + 10
    }

    /// Extra image height for a legend below the plot: more than two
    /// series, or labels wider than half the image, would cover the curves.
    fn legend_below(&self) -> u32 {
        if self.series.len() > 2 || self.legend_w() > WIDTH / 2 {
            self.legend_h() + 12
        } else {
            0
        }
    }

    /// The legend: in the lower right of the plot area, where rising curves
    /// rarely are, or below the plot. `(left, right, bottom)` of the plot area.
    fn draw_legend<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
        plot: (i32, i32, i32),
    ) -> Result<(), String> {
        if self.series.is_empty() {
            return Ok(());
        }
        let (w, h) = (self.legend_w() as i32, self.legend_h() as i32);
        let (x0, y0) = if self.legend_below() > 0 {
            (plot.0.min(WIDTH as i32 - 4 - w).max(4), HEIGHT as i32)
        } else {
            (plot.1 - 12 - w, plot.2 - 12 - h)
        };
        let corners = [(x0, y0), (x0 + w, y0 + h)];
        root.draw(&Rectangle::new(corners, WHITE.filled())).map_err(reason)?;
        root.draw(&Rectangle::new(corners, FRAME)).map_err(reason)?;
        let font = (FONT, TICK_SIZE)
            .into_font()
            .color(&INK)
            .pos(Pos::new(HPos::Left, VPos::Center));
        for (i, s) in self.series.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let cy = y0 + 5 + (LEGEND_ROW_H as i32) * i as i32 + LEGEND_ROW_H as i32 / 2;
            if !s.band.is_empty() {
                let swatch = [(x0 + 10, cy - 7), (x0 + 36, cy + 7)];
                root.draw(&Rectangle::new(swatch, colour.mix(BAND_ALPHA).filled()))
                    .map_err(reason)?;
            }
            let line = [(x0 + 10, cy - 1), (x0 + 36, cy + 1)];
            root.draw(&Rectangle::new(line, colour.filled())).map_err(reason)?;
            root.draw(&Text::new(s.label.as_str(), (x0 + 44, cy), &font))
                .map_err(reason)?;
        }
        Ok(())
    }
}

/// The band as one polygon (high edge forward, low edge back), or a bar as
/// wide as a dot where it has a single x.
fn band_shape(band: &[(f64, f64, f64)], dot_width: f64, fill: ShapeStyle) -> Vec<Polygon<(f64, f64)>> {
    let mut band = band.to_vec();
    band.sort_by(|p, q| p.0.total_cmp(&q.0));
    if let [(x, lo, hi)] = band[..] {
        band = vec![(x - dot_width, lo, hi), (x + dot_width, lo, hi)];
    }
    if band.is_empty() {
        return Vec::new();
    }
    let high = band.iter().map(|&(x, _, hi)| (x, hi));
    let outline = high
        .chain(band.iter().rev().map(|&(x, lo, _)| (x, lo)))
        .collect::<Vec<_>>();
    vec![Polygon::new(outline, fill)]
}

fn finite(s: &Series) -> Finite {
    let points = s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite());
    let band = s.band.iter().filter(|b| [b.0, b.1, b.2].iter().all(|v| v.is_finite()));
    (points.copied().collect(), band.copied().collect())
}

/// Width in pixels of `s` at the tick and legend size.
fn text_width(s: &str) -> u32 {
    crate::text::text_width(s, TICK_SIZE)
}

fn reason(e: impl std::fmt::Display) -> String {
    e.to_string()
}

fn encode(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(out)
}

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
        Chart {
            title: "push: success rate".into(),
            x_label: "cycle".into(),
            y_label: "success rate".into(),
            series: vec![
                series("QMP-HER (2 seeds)", cycles().map(|c| (c, qmp(c))).collect(), band),
                series("HER (1 seed)", cycles().map(|c| (c, her(c))).collect(), vec![]),
            ],
            y_range: Some((0.0, 1.0)),
        }
    }

    /// Width, height and RGB pixels of a PNG file.
    fn decode(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
        let bytes = std::fs::read(path).unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes)).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        let pixels = buf[..info.buffer_size()]
            .chunks(3)
            .map(|p| [p[0], p[1], p[2]])
            .collect();
        (info.width, info.height, pixels)
    }

    fn temp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("qmp-report-chart-{name}-{}", std::process::id()))
    }

    #[test]
    fn writes_a_chart_with_lines_band_and_text() {
        let dir = temp("two");
        let path = dir.join("nested").join("push.png");
        sample().write_png(&path).unwrap();
        sample().write_png(&path).unwrap(); // redrawing replaces the file
        assert!(!dir.join("nested").join("push.png.tmp").exists());
        let (w, h, px) = decode(&path);
        assert_eq!((w, h), (WIDTH, HEIGHT));
        let count = |c: [u8; 3]| px.iter().filter(|&&p| p == c).count();
        let [blue, orange] = [PALETTE[0], PALETTE[1]].map(|c| count([c.0, c.1, c.2]));
        assert!(blue > 500 && orange > 500, "lines: {blue} blue, {orange} orange pixels");
        // The band: light blue, that is blue over white at BAND_ALPHA.
        let tint = |c: u8| (255.0 + (c as f64 - 255.0) * BAND_ALPHA).round() as u8;
        let light = px
            .iter()
            .filter(|p| p.iter().zip([0x1F, 0x77, 0xB4]).all(|(&v, c)| v.abs_diff(tint(c)) <= 2));
        assert!(light.count() > 5000, "no band");
        // Text in the title's rows: dark, anti-aliased glyph pixels.
        let title = px[..(30 * WIDTH) as usize]
            .iter()
            .filter(|p| p.iter().all(|&v| v < 0x60))
            .count();
        assert!(title > 100, "title: {title} dark pixels");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn draws_the_same_chart_as_svg_with_text_as_text() {
        let svg = sample().to_svg().unwrap();
        assert!(
            svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{}",
            &svg[..80]
        );
        assert!(svg.contains(&format!("width=\"{WIDTH}\"")));
        // Both lines in their palette colours, and the title and legend as text.
        for colour in ["#1F77B4", "#FF7F0E"] {
            assert!(svg.to_uppercase().contains(colour), "no line in {colour}");
        }
        assert!(svg.contains(">\npush: success rate\n</text>") && svg.contains(">\nHER (1 seed)\n</text>"));
    }

    #[test]
    fn charts_without_data_still_render() {
        let dir = temp("odd");
        let mut chart = sample();
        chart.series.clear();
        chart.y_range = None;
        chart.write_png(&dir.join("none.png")).unwrap();
        let (_, _, px) = decode(&dir.join("none.png"));
        assert!(px.iter().any(|p| *p != px[0]), "a single colour");
        chart
            .series
            .push(series("nan", vec![(f64::NAN, 1.0), (2.0, f64::INFINITY)], vec![]));
        chart
            .series
            .push(series("one", vec![(3.0, 0.5)], vec![(3.0, 0.4, 0.6)]));
        chart.write_png(&dir.join("odd.png")).unwrap();
        let (w, h, px) = decode(&dir.join("odd.png"));
        assert_eq!((w, h), (WIDTH, HEIGHT));
        let orange = px.iter().filter(|p| **p == [0xFF, 0x7F, 0x0E]).count();
        assert!(orange > 20, "the lone point is a dot: {orange} pixels");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_legend_of_many_series_or_long_labels_goes_below_the_plot() {
        let dir = temp("many");
        let mut chart = sample();
        for name in ["a", "b"] {
            chart.series.push(series(name, vec![(0.0, 0.5), (100.0, 0.5)], vec![]));
        }
        chart.write_png(&dir.join("many.png")).unwrap();
        let below = LEGEND_ROW_H * 4 + 10 + 12;
        assert_eq!(decode(&dir.join("many.png")).1, HEIGHT + below);
        load_font().unwrap();
        assert_eq!(sample().legend_below(), 0);
        // Two series whose label would make the box wider than half the
        // image go below too; one character less and the box stays inside.
        let mut wide = sample();
        let fits = (1..200)
            .take_while(|&n| text_width(&"x".repeat(n)) + 54 <= WIDTH / 2)
            .last()
            .unwrap();
        wide.series[0].label = "x".repeat(fits + 1);
        assert!(wide.legend_below() > 0);
        wide.series[0].label = "x".repeat(fits);
        assert_eq!(wide.legend_below(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
