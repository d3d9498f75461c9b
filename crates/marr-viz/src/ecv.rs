//! Pictures of the RGB-D hierarchy (seed 004, `marr_ecv::Hierarchy`) over its frame, as
//! `marr ecv` writes them: texlets, surflings, surfaces and edge primitives drawn over
//! [`range_background`] (the colour image dimmed, or a grey depth shading without colour).
//! Positions are in the frame's sensor frame (metres) and projected with the frame's
//! sensor model; the pictures are `width x height` of the frame.

use crate::draw::{draw_circle, draw_line, range_background, CircleFill};
use crate::labels::label_color;
use image::RgbImage;
use marr_ecv::{EdgeKind, Hierarchy};
use marr_geom::{Point3, RangeImage, SensorModel, Vector3};

/// A unit normal as a colour (`(n + 1) / 2` per axis, x red, y green, z blue).
fn normal_color(n: &Vector3<f64>) -> [u8; 3] {
    [n.x, n.y, n.z].map(|v| ((v * 0.5 + 0.5) * 255.0).round().clamp(0.0, 255.0) as u8)
}

fn project(sensor: &SensorModel, p: &Point3<f64>) -> Option<(f64, f64)> {
    sensor.project(p).map(|q| (q.x, q.y))
}

/// `texlets.png`: a disc of each texlet's mean colour (its normal's colour without colour)
/// at its grid cell, radius 0.4 of the grid spacing, with its normal as a needle three
/// texlet sizes long in the normal's colour.
pub fn texlets_picture(img: &RangeImage, h: &Hierarchy) -> RgbImage {
    let mut out = range_background(img);
    let r = h.texlets.grid.spacing_px * 0.4;
    for t in &h.texlets.texlets {
        let p = h.texlets.texlets2d[t.texlet2d].pixel;
        let nc = normal_color(&t.normal);
        let fill = t
            .appearance
            .map_or(nc, |a| a.mean_rgb.map(|v| v.round() as u8));
        draw_circle(&mut out, (p[0], p[1]), r, fill, CircleFill::Filled);
        // The normal as a needle of three texlet sizes, in the normal's colour.
        let tip = t.position + t.normal.into_inner() * (3.0 * t.size_m);
        if let (Some(a), Some(b)) = (
            project(&img.sensor, &t.position),
            project(&img.sensor, &tip),
        ) {
            draw_line(&mut out, a, b, nc);
        }
    }
    out
}

/// `surflings.png`: each surfling's rectangle (its two extents along its axes) in its own
/// label colour; boundary surflings circled in black with their boundary normal in red.
/// The background alone when the hierarchy has no surflings.
pub fn surflings_picture(img: &RangeImage, h: &Hierarchy) -> RgbImage {
    let mut out = range_background(img);
    let Some(sl) = &h.surflings else {
        return out;
    };
    for (k, s) in sl.surflings.iter().enumerate() {
        let col = label_color(k as u32 + 1).0;
        let (hx, hy) = (
            s.x_axis.into_inner() * (0.5 * s.size_m[0]),
            s.y_axis.into_inner() * (0.5 * s.size_m[1]),
        );
        let corners = [
            s.position + hx + hy,
            s.position - hx + hy,
            s.position - hx - hy,
            s.position + hx - hy,
        ];
        let px: Vec<Option<(f64, f64)>> = corners.iter().map(|c| project(&img.sensor, c)).collect();
        for i in 0..4 {
            if let (Some(a), Some(b)) = (px[i], px[(i + 1) % 4]) {
                draw_line(&mut out, a, b, col);
            }
        }
    }
    for s in sl.surflings.iter().filter(|s| s.boundary) {
        if let Some(c) = project(&img.sensor, &s.position) {
            draw_circle(&mut out, c, 3.0, [0, 0, 0], CircleFill::Outline);
            if let Some(d) = s.boundary_normal {
                let tip = s.position + d.into_inner() * (0.5 * s.size_m[0].max(0.01));
                if let Some(t) = project(&img.sensor, &tip) {
                    draw_line(&mut out, c, t, [255, 0, 0]);
                }
            }
        }
    }
    out
}

/// `surfaces.png`: the texlet cells (discs of 0.55 grid spacings) coloured by the surface
/// their surfling belongs to. The background alone without surflings or surfaces.
pub fn surfaces_picture(img: &RangeImage, h: &Hierarchy) -> RgbImage {
    let mut out = range_background(img);
    let (Some(sl), Some(_)) = (&h.surflings, &h.surfaces) else {
        return out;
    };
    let r = h.texlets.grid.spacing_px * 0.55;
    for t in &h.texlets.texlets {
        let Some(surf) = t.surfling.and_then(|s| sl.surflings[s].surface) else {
            continue;
        };
        let p = h.texlets.texlets2d[t.texlet2d].pixel;
        draw_circle(
            &mut out,
            (p[0], p[1]),
            r,
            label_color(surf as u32 + 1).0,
            CircleFill::Filled,
        );
    }
    out
}

/// `edges.png`: each edge primitive as a stroke of 0.9 grid spacings along its 2D
/// direction, in its contour's label colour, or (outside any contour) red for occluding,
/// yellow for surface edges and grey for 2D-only primitives; occluding primitives get a red
/// dot.
pub fn edges_picture(img: &RangeImage, h: &Hierarchy) -> RgbImage {
    let mut out = range_background(img);
    let half = h.texlets.grid.spacing_px * 0.45;
    for e in &h.edges.primitives {
        let col = match (e.contour, e.kind) {
            (Some(c), _) => label_color(c as u32 + 1).0,
            (None, Some(EdgeKind::Occluding)) => [255, 40, 40],
            (None, Some(EdgeKind::Surface)) => [255, 230, 0],
            (None, None) => [160, 160, 160],
        };
        let (x, y) = (e.pixel[0], e.pixel[1]);
        let (dx, dy) = (e.direction_2d[0] * half, e.direction_2d[1] * half);
        draw_line(&mut out, (x - dx, y - dy), (x + dx, y + dy), col);
        if e.kind == Some(EdgeKind::Occluding) {
            draw_circle(&mut out, (x, y), 1.5, [255, 40, 40], CircleFill::Filled);
        }
    }
    out
}
