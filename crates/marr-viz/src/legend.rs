//! Legends of categorical pictures: one colour swatch and name per class, in columns on the
//! right of the picture.

use crate::text::{draw_text, text_width, GLYPH_PX};
use image::{Rgb, RgbImage};

/// One class of a categorical picture: the colour its pixels have and its name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LegendEntry {
    /// The class's pixel colour (RGB).
    pub color: [u8; 3],
    /// The class name drawn beside the swatch (ASCII; `font8x8` glyphs).
    pub name: String,
}

impl LegendEntry {
    /// An entry from a colour and a name.
    pub fn new(color: [u8; 3], name: impl Into<String>) -> Self {
        Self {
            color,
            name: name.into(),
        }
    }
}

/// Height of one legend row (pixels).
pub const LEGEND_ROW_PX: u32 = 14;
/// Swatch width and height (pixels, inside its 1-pixel frame).
pub const SWATCH_PX: (u32, u32) = (12, 10);
/// Colour of the frame around each swatch (so black and white classes show on white).
pub const SWATCH_FRAME: [u8; 3] = [90, 90, 90];
/// Columns between the picture and the first legend column (pixels).
pub const LEGEND_GAP_PX: u32 = 6;
const TEXT: [u8; 3] = [0, 0, 0];
const PAPER: Rgb<u8> = Rgb([255, 255, 255]);

/// Fills a [`SWATCH_PX`] swatch of `color` whose top-left inner pixel is `(x, y)`, with a
/// [`SWATCH_FRAME`] frame one pixel outside it.
pub(crate) fn draw_swatch(img: &mut RgbImage, x: u32, y: u32, color: [u8; 3]) {
    let (w, h) = SWATCH_PX;
    let (iw, ih) = img.dimensions();
    for yy in y.saturating_sub(1)..=(y + h) {
        for xx in x.saturating_sub(1)..=(x + w) {
            if xx >= iw || yy >= ih {
                continue;
            }
            let inside = xx >= x && xx < x + w && yy >= y && yy < y + h;
            img.put_pixel(xx, yy, Rgb(if inside { color } else { SWATCH_FRAME }));
        }
    }
}

/// A copy of `img` with a legend of `entries` (in the order given) on its right: a white
/// strip of columns of [`LEGEND_ROW_PX`] rows, each a framed swatch of the entry's colour
/// and its name in black. The picture stays pixel-identical at the top left; rows are added
/// at the bottom only when the picture is shorter than one legend row. No entries: the
/// picture unchanged.
///
/// # Example
/// ```
/// use marr_viz::{add_legend, LegendEntry};
/// let img = image::RgbImage::new(40, 40);
/// let out = add_legend(&img, &[LegendEntry::new([230, 25, 75], "peak")]);
/// assert!(out.width() > 40 && out.height() == 40);
/// assert!(out.pixels().any(|p| p.0 == [230, 25, 75]));
/// ```
pub fn add_legend(img: &RgbImage, entries: &[LegendEntry]) -> RgbImage {
    if entries.is_empty() {
        return img.clone();
    }
    let (w, h) = img.dimensions();
    let margin = 6;
    let rows_fit = (h.saturating_sub(2 * margin) / LEGEND_ROW_PX).max(1);
    let n = entries.len() as u32;
    let columns = n.div_ceil(rows_fit);
    let rows = n.min(rows_fit);
    let name_w = entries
        .iter()
        .map(|e| text_width(&e.name))
        .max()
        .unwrap_or(0);
    let column_w = SWATCH_PX.0 + 2 + 4 + name_w + 8;
    let out_w = w + LEGEND_GAP_PX + columns * column_w;
    let out_h = h.max(2 * margin + rows * LEGEND_ROW_PX);
    let mut out = RgbImage::from_pixel(out_w, out_h, PAPER);
    image::imageops::replace(&mut out, img, 0, 0);
    for (k, e) in entries.iter().enumerate() {
        let (col, row) = (k as u32 / rows_fit, k as u32 % rows_fit);
        let x = w + LEGEND_GAP_PX + 1 + col * column_w;
        let y = margin + 1 + row * LEGEND_ROW_PX;
        draw_swatch(&mut out, x, y, e.color);
        let ty = i64::from(y) + (i64::from(SWATCH_PX.1) - i64::from(GLYPH_PX)) / 2;
        draw_text(
            &mut out,
            i64::from(x + SWATCH_PX.0 + 1 + 4),
            ty,
            &e.name,
            TEXT,
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn picture(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| Rgb([(x * 7) as u8, (y * 5) as u8, 77]))
    }

    #[test]
    fn the_legend_shows_each_entry_and_nothing_else() {
        let img = picture(60, 90);
        let entries = [
            LegendEntry::new([230, 25, 75], "peak"),
            LegendEntry::new([0, 130, 200], "pit"),
            LegendEntry::new([0, 0, 0], "unknown"),
        ];
        let out = add_legend(&img, &entries);
        assert_eq!(out.height(), 90, "tall enough: no rows added");
        for y in 0..90 {
            for x in 0..60 {
                assert_eq!(out.get_pixel(x, y), img.get_pixel(x, y), "({x}, {y}) kept");
            }
        }
        // Every swatch is a full 12 x 10 block of its colour inside the strip, in order down
        // the first column.
        for (k, e) in entries.iter().enumerate() {
            let (x, y) = (60 + LEGEND_GAP_PX + 1, 7 + k as u32 * LEGEND_ROW_PX);
            for yy in y..y + SWATCH_PX.1 {
                for xx in x..x + SWATCH_PX.0 {
                    assert_eq!(
                        out.get_pixel(xx, yy).0,
                        e.color,
                        "{} at ({xx}, {yy})",
                        e.name
                    );
                }
            }
            // Its name: black text pixels right of the swatch on its row.
            let ink = (x + SWATCH_PX.0 + 2..out.width())
                .flat_map(|xx| (y..y + SWATCH_PX.1).map(move |yy| (xx, yy)))
                .filter(|&(xx, yy)| out.get_pixel(xx, yy).0 == [0, 0, 0])
                .count();
            assert!(ink > 10, "{}: {ink} text pixels", e.name);
        }
        let strip: std::collections::HashSet<[u8; 3]> = (60..out.width())
            .flat_map(|x| (0..out.height()).map(move |y| (x, y)))
            .map(|(x, y)| out.get_pixel(x, y).0)
            .collect();
        let mut want: std::collections::HashSet<[u8; 3]> =
            entries.iter().map(|e| e.color).collect();
        want.extend([[255, 255, 255], SWATCH_FRAME]);
        assert_eq!(
            strip, want,
            "the strip holds the entries' colours, frame and paper"
        );
    }

    #[test]
    fn a_short_picture_gets_more_columns_and_an_empty_legend_nothing() {
        let img = picture(20, 40);
        let entries: Vec<LegendEntry> = (0..5)
            .map(|k| LegendEntry::new([10 * k, 200, 0], format!("c{k}")))
            .collect();
        let out = add_legend(&img, &entries);
        // (40 - 12) / 14 = 2 rows a column: 3 columns.
        let column_w = SWATCH_PX.0 + 2 + 4 + 16 + 8;
        assert_eq!(out.dimensions(), (20 + LEGEND_GAP_PX + 3 * column_w, 40));
        for e in &entries {
            assert!(out.pixels().any(|p| p.0 == e.color), "{} shown", e.name);
        }
        let tiny = add_legend(&picture(5, 3), &entries[..1]);
        assert_eq!(
            tiny.height(),
            12 + LEGEND_ROW_PX,
            "rows added below a 3-row picture"
        );
        assert_eq!(add_legend(&img, &[]), img);
    }
}
