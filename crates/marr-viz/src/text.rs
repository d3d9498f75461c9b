//! Bitmap text: the 8 x 8 pixel public-domain `font8x8` glyphs, which cover printable ASCII
//! (digits, letters, `- . + / ^ ( ) %` and the rest), so pictures can carry numbers and
//! units without a TrueType font on the machine.

use image::{Rgb, RgbImage};

/// Width and height of one glyph cell (pixels).
pub const GLYPH_PX: u32 = 8;

/// Width of `text` drawn by [`draw_text`] (pixels: [`GLYPH_PX`] per character).
pub fn text_width(text: &str) -> u32 {
    GLYPH_PX * text.chars().count() as u32
}

/// Draws `text` with the 8 x 8 pixel `font8x8` glyphs, top-left corner at `(x, y)` (pixels;
/// characters outside ASCII are blank, pixels outside the picture skipped).
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, color: [u8; 3]) {
    let (w, h) = img.dimensions();
    for (k, ch) in text.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY
            .get(ch as usize)
            .copied()
            .unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for bit in 0..8 {
                let (px, py) = (x + 8 * k as i64 + bit, y + row as i64);
                if bits & (1 << bit) != 0 && px >= 0 && py >= 0 && px < w as i64 && py < h as i64 {
                    img.put_pixel(px as u32, py as u32, Rgb(color));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The characters numbers and units need all have ink, and different glyphs.
    #[test]
    fn number_and_unit_characters_are_drawn() {
        let chars = "0123456789-+.e/m^()%";
        let mut glyphs = Vec::new();
        for ch in chars.chars() {
            let mut img = RgbImage::new(8, 8);
            draw_text(&mut img, 0, 0, &ch.to_string(), [255, 255, 255]);
            let ink: Vec<bool> = img.pixels().map(|p| p.0[0] > 0).collect();
            assert!(ink.iter().any(|&b| b), "{ch:?} has ink");
            assert!(!glyphs.contains(&ink), "{ch:?} is its own glyph");
            glyphs.push(ink);
        }
        assert_eq!(text_width("1/m^2"), 40);
    }

    #[test]
    fn text_outside_the_picture_is_clipped() {
        let mut img = RgbImage::new(10, 10);
        draw_text(&mut img, -4, 6, "88", [255, 0, 0]);
        assert!(img.pixels().any(|p| p.0 == [255, 0, 0]));
    }
}
