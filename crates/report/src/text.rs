//! Text for charts: DejaVu Sans embedded in the binary (`fonts/`), and the
//! drawing backend the charts draw on.
//!
//! The backend is plotters' bitmap backend except for text: plotters
//! 0.3.7 places each `ab_glyph` glyph without its left side bearing, so a
//! "1" sits against the glyph before it and leaves a gap after it ("1 00").
//! Here glyphs are laid out at their true positions, and text is measured
//! the same way, so the axes leave the right room for their labels.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, OutlinedGlyph, ScaleFont};
use plotters::prelude::{BitMapBackend, DrawingBackend, FontStyle};
use plotters::style::text_anchor::{HPos, VPos};
use plotters_backend::{BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind};

/// The family name the font is registered under with plotters.
pub(crate) const FAMILY: &str = "sans-serif";

/// DejaVu Sans 2.37, from Debian's fonts-dejavu-core (fonts/README.md).
static FONT_BYTES: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// The embedded font, parsed once and registered with plotters (for any
/// text plotters measures itself); `None` if it does not load.
fn font() -> Option<&'static FontRef<'static>> {
    static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_BYTES).ok()?;
        FontRef::try_from_slice(FONT_BYTES).ok()
    })
    .as_ref()
}

/// Loads the font, or says that the embedded copy is damaged.
pub(crate) fn load_font() -> Result<(), String> {
    font()
        .map(|_| ())
        .ok_or_else(|| "the embedded font fonts/DejaVuSans.ttf does not load".into())
}

/// The outlines of `text` at `size` pixels (a line's height), with the top
/// of its box at y = 0, and the box's width and height.
fn layout(text: &str, size: f64) -> (Vec<OutlinedGlyph>, (u32, u32)) {
    let Some(font) = font() else {
        return (Vec::new(), (0, 0));
    };
    let scaled = font.as_scaled(size as f32);
    let (mut caret, mut prev, mut glyphs) = (0.0, None, Vec::new());
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(prev) = prev {
            caret += scaled.kern(prev, id);
        }
        let glyph = id.with_scale_and_position(size as f32, ab_glyph::point(caret, scaled.ascent()));
        glyphs.extend(font.outline_glyph(glyph));
        caret += scaled.h_advance(id);
        prev = Some(id);
    }
    let height = scaled.ascent() - scaled.descent();
    (glyphs, (caret.ceil() as u32, height.ceil() as u32))
}

/// Width in pixels of `text` at `size`.
pub(crate) fn text_width(text: &str, size: f64) -> u32 {
    layout(text, size).1.0
}

/// A plotters backend (the bitmap one, or SVG) whose text is measured by
/// [`layout`]; on a bitmap it is drawn by [`layout`] too (`raster_text`),
/// in SVG it stays text for the viewer to draw.
pub(crate) struct Canvas<B> {
    pub inner: B,
    pub raster_text: bool,
}

impl<'a> Canvas<BitMapBackend<'a>> {
    /// A bitmap canvas, text drawn glyph by glyph.
    pub fn bitmap(inner: BitMapBackend<'a>) -> Self {
        Canvas {
            inner,
            raster_text: true,
        }
    }
}

type Drawn<B> = Result<(), DrawingErrorKind<<B as DrawingBackend>::ErrorType>>;

impl<B: DrawingBackend> DrawingBackend for Canvas<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Drawn<B> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Drawn<B> {
        self.inner.present()
    }

    fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> Drawn<B> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(&mut self, from: BackendCoord, to: BackendCoord, style: &S) -> Drawn<B> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(&mut self, ul: BackendCoord, br: BackendCoord, style: &S, fill: bool) -> Drawn<B> {
        self.inner.draw_rect(ul, br, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(&mut self, path: I, style: &S) -> Drawn<B> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(&mut self, c: BackendCoord, r: u32, style: &S, fill: bool) -> Drawn<B> {
        self.inner.draw_circle(c, r, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(&mut self, v: I, style: &S) -> Drawn<B> {
        self.inner.fill_polygon(v, style)
    }

    fn blit_bitmap(&mut self, pos: BackendCoord, size: (u32, u32), src: &[u8]) -> Drawn<B> {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn estimate_text_size<T: BackendTextStyle>(
        &self,
        text: &str,
        style: &T,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        Ok(layout(text, style.size()).1)
    }

    /// `text` anchored at `pos` as `style` says, turned by its transform.
    fn draw_text<T: BackendTextStyle>(&mut self, text: &str, style: &T, pos: BackendCoord) -> Drawn<B> {
        if !self.raster_text {
            return self.inner.draw_text(text, style, pos);
        }
        let color = style.color();
        let (glyphs, (w, h)) = layout(text, style.size());
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Center => -(w as i32) / 2,
            HPos::Right => -(w as i32),
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -(h as i32) / 2,
            VPos::Bottom => -(h as i32),
        };
        let (turn, (width, height)) = (style.transform(), self.get_size());
        let mut pixels = Vec::new();
        for glyph in &glyphs {
            let corner = glyph.px_bounds().min;
            glyph.draw(|x, y, coverage| {
                let (x, y) = (corner.x as i32 + x as i32 + dx, corner.y as i32 + y as i32 + dy);
                let (x, y) = turn.transform(x, y);
                pixels.push(((pos.0 + x, pos.1 + y), coverage));
            });
        }
        let inside =
            |&((x, y), _): &(BackendCoord, f32)| (0..width as i32).contains(&x) && (0..height as i32).contains(&y);
        for (point, coverage) in pixels.into_iter().filter(inside) {
            let alpha = color.alpha * coverage.clamp(0.0, 1.0) as f64;
            self.inner.draw_pixel(point, BackendColor { alpha, rgb: color.rgb })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Glyphs keep their side bearings: the ink of "1" starts after the
    /// caret (plotters' own layout puts it at 0), and "100" is as wide as
    /// three digits' advances.
    #[test]
    fn glyphs_sit_at_their_true_positions() {
        load_font().unwrap();
        let (glyphs, (w, h)) = layout("100", 20.0);
        assert_eq!(glyphs.len(), 3);
        let left = |g: &OutlinedGlyph| g.px_bounds().min.x;
        let advance = text_width("0", 20.0) as f32;
        assert!(left(&glyphs[0]) >= 1.0, "{}", left(&glyphs[0]));
        assert!((left(&glyphs[2]) - left(&glyphs[1]) - advance).abs() <= 1.5);
        assert!((w as f32 - 3.0 * advance).abs() <= 2.0 && h >= 20, "{w}x{h}");
        assert_eq!(text_width("", 20.0), 0);
    }
}
