//! Provides the viewer's on-screen text: an 8x8 bitmap font (font8x8, public domain) drawn
//! into a 0RGB pixel buffer over a darkened band, so the HUD stays readable on any image.

use font8x8::UnicodeFonts;

/// Pixels per font pixel.
pub const SCALE: usize = 1;
/// Height of one text line in pixels.
pub const LINE: usize = 10 * SCALE;

/// A 0RGB pixel buffer of `width` x `height`.
pub struct Canvas<'a> {
    /// The pixels, row-major.
    pub pixels: &'a mut [u32],
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

impl Canvas<'_> {
    /// Darkens the rows `y0..y1` to a third, behind text.
    pub fn shade_band(&mut self, y0: usize, y1: usize) {
        for y in y0..y1.min(self.height) {
            for p in &mut self.pixels[y * self.width..(y + 1) * self.width] {
                let (r, g, b) = ((*p >> 16) & 255, (*p >> 8) & 255, *p & 255);
                *p = ((r / 3) << 16) | ((g / 3) << 8) | (b / 3);
            }
        }
    }

    /// Draws `text` with its top-left corner at (x, y) in `color` (0RGB); returns the x after
    /// the last glyph. Glyphs outside the canvas are clipped; unknown characters draw as `?`.
    pub fn text(&mut self, x: usize, y: usize, text: &str, color: u32) -> usize {
        let mut cx = x;
        for ch in text.chars() {
            let glyph = font8x8::BASIC_FONTS
                .get(ch)
                .or_else(|| font8x8::BASIC_FONTS.get('?'))
                .unwrap_or([0; 8]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 0 {
                        continue;
                    }
                    for sy in 0..SCALE {
                        for sx in 0..SCALE {
                            let (px, py) = (cx + col * SCALE + sx, y + row * SCALE + sy);
                            if px < self.width && py < self.height {
                                self.pixels[py * self.width + px] = color;
                            }
                        }
                    }
                }
            }
            cx += 8 * SCALE;
        }
        cx
    }

    /// Draws `lines` from the top, over a darkened band; returns the band's height.
    pub fn hud(&mut self, lines: &[String]) -> usize {
        let h = lines.len() * LINE + 4;
        self.shade_band(0, h);
        for (i, l) in lines.iter().enumerate() {
            self.text(4, 2 + i * LINE, l, 0x00ff_ffff);
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_sets_pixels_only_where_glyphs_are_and_clips() {
        let mut px = vec![0u32; 64 * 16];
        let mut c = Canvas {
            pixels: &mut px,
            width: 64,
            height: 16,
        };
        let end = c.text(0, 0, "I", 0xffffff);
        assert_eq!(end, 8 * SCALE);
        let lit = px.iter().filter(|&&p| p == 0xffffff).count();
        assert!(lit > 5 && lit < 64, "{lit}");
        // A string running off the right edge does not panic.
        let mut c = Canvas {
            pixels: &mut px,
            width: 64,
            height: 16,
        };
        c.text(60, 10, "WWWW", 1);
    }

    #[test]
    fn band_darkens_to_a_third() {
        let mut px = vec![0x00_99_99_99u32; 4 * 4];
        let mut c = Canvas {
            pixels: &mut px,
            width: 4,
            height: 4,
        };
        c.shade_band(0, 2);
        assert_eq!(px[0], 0x00_33_33_33);
        assert_eq!(px[15], 0x00_99_99_99);
    }
}
