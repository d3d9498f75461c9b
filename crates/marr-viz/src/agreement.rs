//! The two-panel picture of how well registered views agree (`marr merge`'s `MODEL.png`).
//!
//! **In:** the agreement samples of `marr_register::agreement` (world frame, metres): their
//! positions, normals, view index and local disagreement. **Out:** a picture of width
//! `2 * panel`: both panels in the same orthographic view ([`MeshView::fit`]); left, the
//! samples coloured by view ([`label_color`] of view index + 1, the legend along the
//! bottom); right, coloured by the magnitude of their local disagreement (turbo, 0 to
//! `color_full_m`; no other view near, NaN: grey), with its scale in millimetres.

use crate::{draw_text, label_color, render_points, turbo_color, MeshView};
use image::{Rgb, RgbImage};
use nalgebra::{Point3, Vector3};

/// The agreement picture of samples `points` / `normals` (world frame) of views `view_of`
/// with local disagreements `local_m` (metres; NaN: seen by one view only), the views named
/// by `names`; turbo reaches full colour at `color_full_m`. Height `panel` plus a legend
/// strip.
pub fn agreement_picture(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    view_of: &[usize],
    local_m: &[f64],
    names: &[String],
    color_full_m: f64,
    panel: u32,
) -> RgbImage {
    let view = MeshView::fit(points, (panel, panel));
    let by_view = render_points(points, Some(normals), &view, 2, |i| {
        Some(label_color(view_of[i] as u32 + 1).0)
    });
    let by_agreement = render_points(points, Some(normals), &view, 2, |i| {
        let d = local_m[i];
        Some(if d.is_finite() {
            turbo_color(d.abs() / color_full_m).0
        } else {
            [170, 170, 170]
        })
    });
    // Legend: a swatch and the name of every view (left), the scale (right).
    let cell = 8 * (names.iter().map(|n| n.chars().count()).max().unwrap_or(1) as u32 + 3);
    let per_row = (panel / cell.max(1)).max(1);
    let rows = (names.len() as u32).div_ceil(per_row).max(1);
    let legend = 14 * rows + 30;
    let mut img = RgbImage::from_pixel(2 * panel, panel + legend, Rgb([255, 255, 255]));
    image::imageops::replace(&mut img, &by_view, 0, 0);
    image::imageops::replace(&mut img, &by_agreement, i64::from(panel), 0);
    let black = [0, 0, 0];
    for (k, name) in names.iter().enumerate() {
        let (x, y) = (
            4 + (k as u32 % per_row) * cell,
            panel + 6 + (k as u32 / per_row) * 14,
        );
        let c = label_color(k as u32 + 1);
        for yy in y..y + 9 {
            for xx in x..x + 12 {
                if xx < panel {
                    img.put_pixel(xx, yy, c);
                }
            }
        }
        draw_text(&mut img, i64::from(x + 16), i64::from(y), name, black);
    }
    let (x0, bar) = (panel + 16, panel - 32);
    for x in 0..bar {
        let c = turbo_color((x as f64 + 0.5) / bar as f64);
        for y in panel + 6..panel + 16 {
            img.put_pixel(x0 + x, y, c);
        }
    }
    let mm = color_full_m * 1e3;
    for (t, label) in [
        (0.0, "0".to_string()),
        (0.5, format!("{:.2}", mm / 2.0)),
        (1.0, format!("{mm:.2} mm")),
    ] {
        let x = i64::from(x0) + (t * f64::from(bar) - 8.0 * label.len() as f64 * t) as i64;
        draw_text(
            &mut img,
            x.max(i64::from(panel)),
            i64::from(panel + 19),
            &label,
            black,
        );
    }
    draw_text(
        &mut img,
        i64::from(panel + 16),
        i64::from(panel + 32),
        "local disagreement between views (grey: seen by one view only)",
        black,
    );
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_panels_side_by_side_above_the_legend() {
        let points = [Point3::origin(), Point3::new(0.01, 0.0, 0.0)];
        let normals = [Vector3::z(); 2];
        let names = ["a".to_string(), "b".to_string()];
        let img = agreement_picture(
            &points,
            &normals,
            &[0, 1],
            &[0.0, f64::NAN],
            &names,
            5e-4,
            200,
        );
        assert_eq!(img.dimensions().0, 400);
        assert!(img.dimensions().1 > 200, "legend strip below the panels");
    }
}
