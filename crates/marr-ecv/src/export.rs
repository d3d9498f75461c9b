//! The hierarchy's files, as `marr ecv` writes them (sensor frame, metres, in every file):
//! `texlets.ply` (binary little-endian vertices with exactly `x y z nx ny nz red green blue
//! size confidence`; colour 0 without colour), `surflings.ply` (one vertex per surfling:
//! `x y z nx ny nz red green blue length width boundary surface`), `edges.ply` (one vertex
//! per 3D edge primitive: `x y z dx dy dz red green blue` (the mean of its side colours)
//! `occluding contour`), [`surfaces_json`] and [`contours_json`] (schemas in their docs).
//! Numbers in the JSON are rounded to 6 decimals.
//!
//! Written by hand: the PLY header and records are a few lines each, and the JSON is
//! `serde_json`'s.

use crate::Hierarchy;
use nalgebra::{Point3, Vector3};
use serde_json::json;

/// The PLY header of the ECV files. Written here rather than by marr-io's PLY writer
/// (which always adds `alpha` to colours, and which this crate does not depend on): the
/// properties are exactly the documented ones (`x y z nx ny nz red green blue size
/// confidence` for texlets, test `texlet_ply_has_exactly_the_documented_properties`).
fn ply_header(count: usize, props: &[(&str, &str)]) -> Vec<u8> {
    let mut s = format!(
        "ply\nformat binary_little_endian 1.0\ncomment marr ecv (seed 004), sensor frame, metres\nelement vertex {count}\n"
    );
    for (ty, name) in props {
        s.push_str(&format!("property {ty} {name}\n"));
    }
    s.push_str("end_header\n");
    s.into_bytes()
}

/// `texlets.ply` bytes.
pub fn texlets_ply(h: &Hierarchy) -> Vec<u8> {
    let t = &h.texlets.texlets;
    let props = [
        ("float", "x"),
        ("float", "y"),
        ("float", "z"),
        ("float", "nx"),
        ("float", "ny"),
        ("float", "nz"),
        ("uchar", "red"),
        ("uchar", "green"),
        ("uchar", "blue"),
        ("float", "size"),
        ("float", "confidence"),
    ];
    let mut out = ply_header(t.len(), &props);
    for x in t {
        for v in [
            x.position.x,
            x.position.y,
            x.position.z,
            x.normal.x,
            x.normal.y,
            x.normal.z,
        ] {
            out.extend((v as f32).to_le_bytes());
        }
        let c = x.appearance.map_or([0.0; 3], |a| a.mean_rgb);
        out.extend(c.map(|v| v.round().clamp(0.0, 255.0) as u8));
        out.extend((x.size_m as f32).to_le_bytes());
        out.extend((x.confidence as f32).to_le_bytes());
    }
    out
}

/// `surflings.ply` bytes (`surface` is -1 for none).
pub fn surflings_ply(h: &Hierarchy) -> Vec<u8> {
    let s = h.surflings.as_ref().map_or(&[][..], |s| &s.surflings[..]);
    let props = [
        ("float", "x"),
        ("float", "y"),
        ("float", "z"),
        ("float", "nx"),
        ("float", "ny"),
        ("float", "nz"),
        ("uchar", "red"),
        ("uchar", "green"),
        ("uchar", "blue"),
        ("float", "length"),
        ("float", "width"),
        ("uchar", "boundary"),
        ("int", "surface"),
    ];
    let mut out = ply_header(s.len(), &props);
    for x in s {
        for v in [
            x.position.x,
            x.position.y,
            x.position.z,
            x.normal.x,
            x.normal.y,
            x.normal.z,
        ] {
            out.extend((v as f32).to_le_bytes());
        }
        out.extend(
            x.color
                .unwrap_or([0.0; 3])
                .map(|v| v.round().clamp(0.0, 255.0) as u8),
        );
        out.extend((x.size_m[0] as f32).to_le_bytes());
        out.extend((x.size_m[1] as f32).to_le_bytes());
        out.push(u8::from(x.boundary));
        out.extend(x.surface.map_or(-1i32, |v| v as i32).to_le_bytes());
    }
    out
}

/// `edges.ply` bytes: the 3D edge primitives (`contour` -1 for none).
pub fn edges_ply(h: &Hierarchy) -> Vec<u8> {
    let e: Vec<_> = h
        .edges
        .primitives
        .iter()
        .filter_map(|e| Some((e, e.position?, e.direction?)))
        .collect();
    let props = [
        ("float", "x"),
        ("float", "y"),
        ("float", "z"),
        ("float", "dx"),
        ("float", "dy"),
        ("float", "dz"),
        ("uchar", "red"),
        ("uchar", "green"),
        ("uchar", "blue"),
        ("uchar", "occluding"),
        ("int", "contour"),
    ];
    let mut out = ply_header(e.len(), &props);
    for (x, p, d) in e {
        for v in [p.x, p.y, p.z, d.x, d.y, d.z] {
            out.extend((v as f32).to_le_bytes());
        }
        for q in 0..3 {
            out.push(
                (0.5 * (x.color_left[q] + x.color_right[q]))
                    .round()
                    .clamp(0.0, 255.0) as u8,
            );
        }
        out.push(u8::from(x.kind == Some(crate::EdgeKind::Occluding)));
        out.extend(x.contour.map_or(-1i32, |v| v as i32).to_le_bytes());
    }
    out
}

/// `contours.json`: `{"contours": [{"id", "primitives": [ids], "position", "direction",
/// "length_m", "colors": [left, middle, right], "phase", "occluding"}], "primitives": [{"id",
/// "pixel", "direction_2d", "phase", "color_left", "color_middle", "color_right",
/// "confidence", "position", "direction", "kind", "depth_jump_m", "contour"}]}`.
pub fn contours_json(h: &Hierarchy) -> String {
    let contours: Vec<_> = h
        .edges
        .contours
        .iter()
        .enumerate()
        .map(|(id, c)| {
            json!({
                "id": id,
                "primitives": c.primitives,
                "position": p3(&c.position),
                "direction": v3(&c.direction),
                "length_m": round6(c.length_m),
                "colors": c.colors,
                "phase": c.phase,
                "occluding": c.occluding,
            })
        })
        .collect();
    let prims: Vec<_> = h
        .edges
        .primitives
        .iter()
        .enumerate()
        .map(|(id, e)| {
            json!({
                "id": id,
                "pixel": e.pixel,
                "direction_2d": e.direction_2d,
                "phase": e.phase,
                "color_left": e.color_left,
                "color_middle": e.color_middle,
                "color_right": e.color_right,
                "confidence": e.confidence,
                "position": e.position.map(|p| p3(&p)),
                "direction": e.direction.map(|d| v3(&d)),
                "kind": e.kind,
                "depth_jump_m": e.depth_jump_m,
                "contour": e.contour,
            })
        })
        .collect();
    serde_json::to_string_pretty(&json!({
        "frame": "sensor (x right, y down, z forward), metres; pixels (x, y)",
        "contours": contours,
        "primitives": prims,
    }))
    .unwrap_or_default()
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn p3(p: &Point3<f64>) -> [f64; 3] {
    [round6(p.x), round6(p.y), round6(p.z)]
}

fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [round6(v.x), round6(v.y), round6(v.z)]
}

/// `surfaces.json`: `{"surfaces": [{"id", "surflings": [ids], "texlet_count", "centroid",
/// "normal", "u_axis", "v_axis", "quadratic": [a, b, c, d, e, f] | null, "rms_residual_m",
/// "k1", "k2" (1/m, null without a fit), "dir1", "dir2", "color", "boundary_surflings"}],
/// "surflings": [{"id", "texlets": [ids], "surface", "position", "normal", "x_axis",
/// "size_m": [l_x, l_y], "color", "uncertainty", "boundary", "boundary_normal"}],
/// "texlets": [{"id", "pixel": [x, y], "surfling"}]}` — the navigation links texlet ->
/// surfling -> surface both ways (ids are the row numbers of `texlets.ply` /
/// `surflings.ply`).
pub fn surfaces_json(h: &Hierarchy) -> String {
    let surfaces: Vec<_> = h
        .surfaces
        .as_ref()
        .map_or(&[][..], |s| &s.surfaces[..])
        .iter()
        .enumerate()
        .map(|(id, s)| {
            json!({
                "id": id,
                "surflings": s.surflings,
                "texlet_count": s.texlet_count,
                "centroid": p3(&s.centroid),
                "normal": v3(&s.normal),
                "u_axis": v3(&s.u_axis),
                "v_axis": v3(&s.v_axis),
                "quadratic": s.quadratic,
                "rms_residual_m": s.rms_residual_m,
                "k1": s.curvature.map(|c| c.k1),
                "k2": s.curvature.map(|c| c.k2),
                "dir1": s.curvature.map(|c| v3(&c.dir1)),
                "dir2": s.curvature.map(|c| v3(&c.dir2)),
                "color": s.color,
                "boundary_surflings": s.boundary_surflings,
            })
        })
        .collect();
    let surflings: Vec<_> = h
        .surflings
        .as_ref()
        .map_or(&[][..], |s| &s.surflings[..])
        .iter()
        .enumerate()
        .map(|(id, s)| {
            json!({
                "id": id,
                "texlets": s.texlets,
                "surface": s.surface,
                "position": p3(&s.position),
                "normal": v3(&s.normal),
                "x_axis": v3(&s.x_axis),
                "size_m": [round6(s.size_m[0]), round6(s.size_m[1])],
                "color": s.color,
                "uncertainty": s.uncertainty,
                "boundary": s.boundary,
                "boundary_normal": s.boundary_normal.map(|d| v3(&d)),
            })
        })
        .collect();
    let texlets: Vec<_> = h
        .texlets
        .texlets
        .iter()
        .enumerate()
        .map(|(id, t)| {
            json!({
                "id": id,
                "pixel": h.texlets.texlets2d[t.texlet2d].pixel,
                "surfling": t.surfling,
            })
        })
        .collect();
    serde_json::to_string_pretty(&json!({
        "frame": "sensor (x right, y down, z forward), metres",
        "surfaces": surfaces,
        "surflings": surflings,
        "texlets": texlets,
    }))
    .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{build_hierarchy, EcvLevel, EcvParams};
    use marr_geom::{PinholeIntrinsics, RangeImage, SensorModel};

    /// A fronto-parallel plane 1 m ahead of a 160 x 120 pinhole, depth only.
    fn plane_frame() -> RangeImage {
        let k = PinholeIntrinsics {
            fx: 131.25,
            fy: 131.25,
            cx: 79.5,
            cy: 59.5,
        };
        let mut img = RangeImage::new(160, 120, SensorModel::Pinhole(k));
        for r in 0..120 {
            for c in 0..160 {
                let p = Point3::new((c as f64 - 79.5) / 131.25, (r as f64 - 59.5) / 131.25, 1.0);
                img.set(r, c, p).unwrap();
            }
        }
        img
    }

    #[test]
    fn texlet_ply_has_exactly_the_documented_properties() {
        let img = plane_frame();
        let h = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
        let ply = texlets_ply(&h);
        let doc = marr_io::read_bytes(
            &ply,
            std::path::Path::new("texlets.ply"),
            &Default::default(),
        )
        .unwrap();
        let n = h.texlets.texlets.len();
        assert!(n > 100);
        assert_eq!(doc.geometry.kind(), "cloud");
        assert_eq!(doc.geometry.to_cloud().len(), n);
        let text = String::from_utf8_lossy(&ply[..400]).to_string();
        let props: Vec<&str> = text
            .lines()
            .filter(|l| l.starts_with("property"))
            .map(|l| l.rsplit(' ').next().unwrap())
            .collect();
        assert_eq!(
            props,
            [
                "x",
                "y",
                "z",
                "nx",
                "ny",
                "nz",
                "red",
                "green",
                "blue",
                "size",
                "confidence"
            ]
        );
        let json: serde_json::Value = serde_json::from_str(&surfaces_json(&h)).unwrap();
        assert_eq!(json["texlets"].as_array().unwrap().len(), n);
        assert_eq!(json["surfaces"].as_array().unwrap().len(), 1);
        // Depth only: no edge primitives, an empty edges.ply and contours.json.
        let edges = edges_ply(&h);
        assert!(String::from_utf8_lossy(&edges).contains("element vertex 0\n"));
        let c: serde_json::Value = serde_json::from_str(&contours_json(&h)).unwrap();
        assert!(c["primitives"].as_array().unwrap().is_empty());
    }
}
