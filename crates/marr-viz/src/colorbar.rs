//! Colour bars of false-colour scalar pictures: the ramp, its minimum, middle and maximum
//! values, and the quantity with its unit, in a strip on the right of the picture.

use crate::colormap::{robust_range, scalar_image, ColorMap};
use crate::legend::{draw_swatch, LegendEntry, LEGEND_ROW_PX, SWATCH_FRAME, SWATCH_PX};
use crate::text::{draw_text, text_width, GLYPH_PX};
use image::{Rgb, RgbImage};
use std::ops::Range;

/// Columns between the picture and the bar's frame (pixels).
pub const BAR_GAP_PX: u32 = 6;
/// Width of the colour ramp (pixels, inside its 1-pixel frame).
pub const BAR_WIDTH_PX: u32 = 14;
/// Row of the top of the ramp (pixels from the top: the title sits above it).
pub const BAR_TOP_PX: u32 = 22;
/// Shortest ramp drawn (pixels): a shorter picture gets rows added below.
pub const BAR_MIN_HEIGHT_PX: u32 = 40;
const BOTTOM_MARGIN_PX: u32 = 8;
const TEXT: [u8; 3] = [0, 0, 0];
const PAPER: Rgb<u8> = Rgb([255, 255, 255]);

/// What a colour bar shows: the map and value range of its picture, the quantity and its
/// unit, and colours of the picture that are not on the ramp.
#[derive(Debug, Clone, PartialEq)]
pub struct ColorBar {
    /// The colour map of the picture.
    pub map: ColorMap,
    /// The value range the picture was drawn with (as given to [`scalar_image`]; a
    /// diverging bar shows `-m..m`, [`ColorMap::displayed_range`]).
    pub range: (f64, f64),
    /// The quantity (`H`, `depth`, `shape index`).
    pub quantity: String,
    /// Its unit (`1/m`, `1/m^2`, `m`; empty for a dimensionless quantity).
    pub unit: String,
    /// Colours of the picture that are not values on the ramp (`planar` grey of a shape
    /// index picture), drawn as swatches under the bar.
    pub swatches: Vec<LegendEntry>,
}

/// Where [`add_color_bar`] draws, for a picture of a given size (pixels of the annotated
/// picture).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ColorBarLayout {
    /// Size of the annotated picture (width, height).
    pub size: (u32, u32),
    /// Columns of the ramp.
    pub bar_x: Range<u32>,
    /// Rows of the ramp: the top row is the maximum, the bottom row the minimum.
    pub bar_y: Range<u32>,
    /// First column of the value labels.
    pub text_x: u32,
    /// Top rows of the maximum, middle and minimum value labels.
    pub tick_text_y: [u32; 3],
    /// Top-left inner pixel of each swatch.
    pub swatch_xy: Vec<(u32, u32)>,
}

impl ColorBar {
    /// A bar without extra swatches.
    pub fn new(
        map: ColorMap,
        range: (f64, f64),
        quantity: impl Into<String>,
        unit: impl Into<String>,
    ) -> Self {
        Self {
            map,
            range,
            quantity: quantity.into(),
            unit: unit.into(),
            swatches: Vec::new(),
        }
    }

    /// The title drawn above the ramp: `quantity (unit)`, or the quantity alone.
    pub fn title(&self) -> String {
        if self.unit.is_empty() {
            self.quantity.clone()
        } else {
            format!("{} ({})", self.quantity, self.unit)
        }
    }

    /// The (minimum, middle, maximum) values the bar labels, in the picture's unit.
    pub fn ticks(&self) -> [f64; 3] {
        let (lo, hi) = self.map.displayed_range(self.range);
        [lo, 0.5 * (lo + hi), hi]
    }

    /// The value at a row of the ramp (`bar_y` of [`ColorBar::layout`]): linear from the
    /// maximum at the top row to the minimum at the bottom row, sampled at the row centre.
    pub fn value_at_row(&self, layout: &ColorBarLayout, row: u32) -> f64 {
        let (lo, hi) = self.map.displayed_range(self.range);
        let n = (layout.bar_y.end - layout.bar_y.start).max(1) as f64;
        let t = 1.0 - ((row.saturating_sub(layout.bar_y.start)) as f64 + 0.5) / n;
        lo + t * (hi - lo)
    }

    /// Where the bar goes beside a `width x height` picture.
    pub fn layout(&self, width: u32, height: u32) -> ColorBarLayout {
        let labels = self.ticks().map(format_value);
        let tick_w = labels.iter().map(|l| text_width(l)).max().unwrap_or(0);
        let swatch_w = self
            .swatches
            .iter()
            .map(|s| SWATCH_PX.0 + 6 + text_width(&s.name))
            .max()
            .unwrap_or(0);
        let ramp_w = 1 + BAR_WIDTH_PX + 1 + 3 + 3 + tick_w;
        let strip_w = BAR_GAP_PX + text_width(&self.title()).max(ramp_w).max(swatch_w) + 6;
        let swatch_h = LEGEND_ROW_PX * self.swatches.len() as u32;
        let out_h = height.max(BAR_TOP_PX + BAR_MIN_HEIGHT_PX + swatch_h + BOTTOM_MARGIN_PX);
        let bar_x0 = width + BAR_GAP_PX + 1;
        let bar_y = BAR_TOP_PX..out_h - BOTTOM_MARGIN_PX - swatch_h;
        let text_x = bar_x0 + BAR_WIDTH_PX + 1 + 3 + 3;
        let half = GLYPH_PX / 2;
        let tick_text_y = [
            bar_y.start - half,
            (bar_y.start + bar_y.end) / 2 - half,
            bar_y.end - 1 - half,
        ];
        let swatch_xy = (0..self.swatches.len() as u32)
            .map(|k| (bar_x0, bar_y.end + 6 + k * LEGEND_ROW_PX))
            .collect();
        ColorBarLayout {
            size: (width + strip_w, out_h),
            bar_x: bar_x0..bar_x0 + BAR_WIDTH_PX,
            bar_y,
            text_x,
            tick_text_y,
            swatch_xy,
        }
    }
}

/// A number as a short label: 0 as `0`, magnitudes in `[0.01, 1000)` with three significant
/// digits or fewer (`0.123`, `4.56`, `78.9`, `123`), others in exponent form (`1.23e-3`,
/// `4.50e4`).
///
/// # Example
/// ```
/// assert_eq!(marr_viz::format_value(-0.0412), "-0.041");
/// assert_eq!(marr_viz::format_value(0.00123), "1.23e-3");
/// ```
pub fn format_value(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if !v.is_finite() {
        format!("{v}")
    } else if (0.01..1000.0).contains(&a) {
        let decimals = if a >= 100.0 {
            0
        } else if a >= 10.0 {
            1
        } else if a >= 1.0 {
            2
        } else {
            3
        };
        format!("{v:.decimals$}")
    } else {
        format!("{v:.2e}")
    }
}

/// A copy of `img` with `bar` on its right: a white strip with the title
/// ([`ColorBar::title`]) at the top, the ramp in a grey frame (maximum at the top) with tick
/// marks and the maximum, middle and minimum values beside it, and the bar's swatches below.
/// The picture stays pixel-identical at the top left; rows are added at the bottom only when
/// the picture is too short for a [`BAR_MIN_HEIGHT_PX`] ramp.
///
/// # Example
/// ```
/// use marr_viz::{add_color_bar, scalar_image, ColorBar, ColorMap};
/// let img = scalar_image(&[0.0, 1.0, 2.0, 3.0], 2, 2, ColorMap::Turbo, Some((0.0, 3.0)));
/// let bar = ColorBar::new(ColorMap::Turbo, (0.0, 3.0), "depth", "m");
/// let out = add_color_bar(&img, &bar);
/// assert_eq!(out.dimensions(), bar.layout(2, 2).size);
/// ```
pub fn add_color_bar(img: &RgbImage, bar: &ColorBar) -> RgbImage {
    let (w, h) = img.dimensions();
    let layout = bar.layout(w, h);
    let mut out = RgbImage::from_pixel(layout.size.0, layout.size.1, PAPER);
    image::imageops::replace(&mut out, img, 0, 0);
    draw_text(&mut out, i64::from(w + BAR_GAP_PX), 4, &bar.title(), TEXT);
    let (xs, ys) = (layout.bar_x.clone(), layout.bar_y.clone());
    // Frame one pixel outside the ramp.
    for y in ys.start - 1..=ys.end {
        for x in xs.start - 1..=xs.end {
            out.put_pixel(x, y, Rgb(SWATCH_FRAME));
        }
    }
    let range = bar.range;
    for y in ys.clone() {
        let c = bar.map.color(bar.value_at_row(&layout, y), range);
        for x in xs.clone() {
            out.put_pixel(x, y, c);
        }
    }
    let labels = bar.ticks().map(format_value);
    // Labels top to bottom: maximum, middle, minimum; a 3-pixel tick at each one's row.
    for (k, label) in labels.iter().rev().enumerate() {
        let ty = layout.tick_text_y[k];
        let row = ty + GLYPH_PX / 2;
        for x in xs.end + 1..xs.end + 4 {
            out.put_pixel(x, row.min(ys.end - 1), Rgb(TEXT));
        }
        draw_text(
            &mut out,
            i64::from(layout.text_x),
            i64::from(ty),
            label,
            TEXT,
        );
    }
    for (s, &(x, y)) in bar.swatches.iter().zip(&layout.swatch_xy) {
        draw_swatch(&mut out, x, y, s.color);
        let ty = i64::from(y) + (i64::from(SWATCH_PX.1) - i64::from(GLYPH_PX)) / 2;
        draw_text(&mut out, i64::from(x + SWATCH_PX.0 + 5), ty, &s.name, TEXT);
    }
    out
}

/// [`scalar_image`] with its colour bar ([`add_color_bar`]): the picture's left part is
/// exactly `scalar_image(values, width, height, map, range)`, `range` defaulting to
/// [`robust_range`], and the bar names `quantity` and `unit`.
pub fn scalar_image_with_bar(
    values: &[f64],
    width: usize,
    height: usize,
    map: ColorMap,
    range: Option<(f64, f64)>,
    quantity: &str,
    unit: &str,
) -> RgbImage {
    let range = range.unwrap_or_else(|| robust_range(values, map));
    let img = scalar_image(values, width, height, map, Some(range));
    add_color_bar(&img, &ColorBar::new(map, range, quantity, unit))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value whose colour is nearest `c` among 2001 samples of the displayed range.
    fn invert(bar: &ColorBar, c: Rgb<u8>) -> (f64, i32) {
        let (lo, hi) = bar.map.displayed_range(bar.range);
        (0..=2000)
            .map(|k| {
                let v = lo + (hi - lo) * k as f64 / 2000.0;
                let d = bar.map.color(v, bar.range);
                let e: i32 = (0..3).map(|i| (d[i] as i32 - c[i] as i32).abs()).sum();
                (v, e)
            })
            .min_by_key(|&(_, e)| e)
            .unwrap_or((f64::NAN, i32::MAX))
    }

    fn check_bar(img: &RgbImage, bar: &ColorBar, out: &RgbImage) {
        let (w, h) = img.dimensions();
        let layout = bar.layout(w, h);
        assert_eq!(out.dimensions(), layout.size);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(out.get_pixel(x, y), img.get_pixel(x, y), "({x}, {y}) kept");
            }
        }
        // The middle column of the ramp, top to bottom: colours of monotone non-increasing
        // values (recovered by inverting the map) from the maximum to the minimum.
        let x = (layout.bar_x.start + layout.bar_x.end) / 2;
        let seq: Vec<f64> = layout
            .bar_y
            .clone()
            .map(|y| {
                let (v, e) = invert(bar, *out.get_pixel(x, y));
                assert!(e <= 3, "row {y} is a colour of the map (off by {e})");
                v
            })
            .collect();
        let (lo, hi) = bar.map.displayed_range(bar.range);
        let tol = (hi - lo) * 0.01;
        for pair in seq.windows(2) {
            assert!(pair[1] <= pair[0] + tol, "monotone ramp: {pair:?}");
        }
        assert!(
            (seq[0] - hi).abs() < 0.05 * (hi - lo),
            "top {} ~ max {hi}",
            seq[0]
        );
        let last = seq[seq.len() - 1];
        assert!(
            (last - lo).abs() < 0.05 * (hi - lo),
            "bottom {last} ~ min {lo}"
        );
        // Text: ink at the title row and at each of the three value labels.
        let ink = |x0: u32, y0: u32, x1: u32, y1: u32| {
            (x0..x1.min(out.width()))
                .flat_map(|x| (y0..y1.min(out.height())).map(move |y| (x, y)))
                .filter(|&(x, y)| out.get_pixel(x, y).0 == TEXT)
                .count()
        };
        assert!(ink(w, 4, out.width(), 12) > 15, "title drawn");
        for ty in layout.tick_text_y {
            assert!(
                ink(layout.text_x, ty, out.width(), ty + GLYPH_PX) > 8,
                "value label at row {ty}"
            );
        }
    }

    #[test]
    fn a_diverging_bar_is_monotone_symmetric_and_labelled() {
        let (w, h) = (50usize, 120usize);
        let values: Vec<f64> = (0..w * h)
            .map(|i| (i as f64 / (w * h) as f64 - 0.3) * 2.0)
            .collect();
        let out = scalar_image_with_bar(&values, w, h, ColorMap::Diverging, None, "H", "1/m");
        let range = robust_range(&values, ColorMap::Diverging);
        let img = scalar_image(&values, w, h, ColorMap::Diverging, None);
        let bar = ColorBar::new(ColorMap::Diverging, range, "H", "1/m");
        check_bar(&img, &bar, &out);
        let [lo, mid, hi] = bar.ticks();
        assert_eq!((lo, mid), (-hi, 0.0), "symmetric about zero");
        assert_eq!(bar.title(), "H (1/m)");
    }

    #[test]
    fn a_turbo_bar_on_a_short_picture_adds_rows_and_shows_its_swatch() {
        let values = [0.5, 1.5, 2.5, 3.5, f64::NAN, 2.0];
        let img = scalar_image(&values, 3, 2, ColorMap::Turbo, Some((0.5, 3.5)));
        let mut bar = ColorBar::new(ColorMap::Turbo, (0.5, 3.5), "depth", "m");
        bar.swatches
            .push(LegendEntry::new([128, 128, 128], "planar"));
        let out = add_color_bar(&img, &bar);
        check_bar(&img, &bar, &out);
        let layout = bar.layout(3, 2);
        assert!(
            layout.size.1 >= BAR_TOP_PX + BAR_MIN_HEIGHT_PX,
            "rows added"
        );
        let (x, y) = layout.swatch_xy[0];
        assert_eq!(
            out.get_pixel(x + 3, y + 3).0,
            [128, 128, 128],
            "planar swatch"
        );
        assert_eq!(bar.ticks(), [0.5, 2.0, 3.5]);
    }

    #[test]
    fn values_print_short() {
        assert_eq!(format_value(0.0), "0");
        assert_eq!(format_value(0.5), "0.500");
        assert_eq!(format_value(-1.0), "-1.00");
        assert_eq!(format_value(12.34), "12.3");
        assert_eq!(format_value(-250.0), "-250");
        assert_eq!(format_value(2.5e-5), "2.50e-5");
        assert_eq!(format_value(12345.0), "1.23e4");
    }
}
