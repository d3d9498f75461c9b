//! Line plots of a few curves against one parameter, drawn by hand with `image` and
//! [`draw_text`] (the `plotters` bitmap backend cannot draw text without a TrueType font
//! from the system, which CI machines need not have).
//!
//! **In:** named curves of `(x, y)` points, an x range with its tick count and label.
//! **Out:** a white picture with grid, axes, tick labels (x with one decimal, y as whole
//! numbers), the curves 2 px wide and a legend on the right.

use crate::draw_text;
use image::{Rgb, RgbImage};

/// One curve of a [`CurvePlot`].
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Name in the legend.
    pub name: String,
    /// Line colour.
    pub color: [u8; 3],
    /// Points in drawing order (`x` within the plot's range; `y >= 0`). A single point is
    /// drawn as a short dash.
    pub points: Vec<(f64, f64)>,
}

/// What [`curve_plot`] draws.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePlot {
    /// Left end of the x axis.
    pub x_min: f64,
    /// Right end of the x axis.
    pub x_max: f64,
    /// Grid intervals along x (ticks at `x_min + k (x_max - x_min) / x_ticks`).
    pub x_ticks: usize,
    /// Label under the x axis.
    pub x_label: String,
    /// The curves; y runs from 0 to the largest value (at least 1).
    pub curves: Vec<Curve>,
}

fn put(img: &mut RgbImage, x: i64, y: i64, color: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(color));
    }
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), color: [u8; 3], thick: i64) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 10_000);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        for dx in 0..thick {
            for dy in 0..thick {
                put(img, x.round() as i64 + dx, y.round() as i64 + dy, color);
            }
        }
    }
}

/// Draws `plot` on `width x height` pixels (at least 200 x 150).
pub fn curve_plot(plot: &CurvePlot, width: u32, height: u32) -> RgbImage {
    let (w, h) = (width.max(200), height.max(150));
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let (left, right, top, bottom) = (48.0, w as f64 - 110.0, 20.0, h as f64 - 36.0);
    let ymax = plot
        .curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .fold(0.0_f64, f64::max)
        .max(1.0);
    let span = plot.x_max - plot.x_min;
    let px = |t: f64| left + (t - plot.x_min) / span * (right - left);
    let py = |v: f64| bottom - v / ymax * (bottom - top);
    let grey = [200, 200, 200];
    let black = [0, 0, 0];
    // Grid and ticks.
    let step = span / plot.x_ticks.max(1) as f64;
    for k in 0..=plot.x_ticks {
        let t = plot.x_min + step * k as f64;
        line(&mut img, (px(t), top), (px(t), bottom), grey, 1);
        draw_text(
            &mut img,
            px(t) as i64 - 12,
            bottom as i64 + 6,
            &format!("{t:.1}"),
            black,
        );
    }
    let ystep = (ymax / 5.0).ceil().max(1.0);
    let mut v = 0.0;
    while v <= ymax + 1e-9 {
        line(&mut img, (left, py(v)), (right, py(v)), grey, 1);
        draw_text(&mut img, 4, py(v) as i64 - 4, &format!("{v:>4.0}"), black);
        v += ystep;
    }
    line(&mut img, (left, bottom), (right, bottom), black, 1);
    line(&mut img, (left, top), (left, bottom), black, 1);
    draw_text(
        &mut img,
        ((left + right) / 2.0) as i64 - 60,
        h as i64 - 14,
        &plot.x_label,
        black,
    );
    // Curves and legend.
    for (k, curve) in plot.curves.iter().enumerate() {
        let color = curve.color;
        for pair in curve.points.windows(2) {
            line(
                &mut img,
                (px(pair[0].0), py(pair[0].1)),
                (px(pair[1].0), py(pair[1].1)),
                color,
                2,
            );
        }
        if let [only] = curve.points[..] {
            line(
                &mut img,
                (px(only.0) - 2.0, py(only.1)),
                (px(only.0) + 2.0, py(only.1)),
                color,
                2,
            );
        }
        let ly = top as i64 + 14 * k as i64;
        for dx in 0..14 {
            for dy in 0..3 {
                put(&mut img, right as i64 + 10 + dx, ly + 3 + dy, color);
            }
        }
        draw_text(&mut img, right as i64 + 28, ly, &curve.name, black);
    }
    img
}
