//! `marr ecv`: the RGB-D surface hierarchy of one frame (seed 004) with its outputs.
//!
//! Runs [`marr_ecv::build_hierarchy`] and turns the result into what the command writes:
//! `texlets.ply` (binary little-endian vertices with exactly `x y z nx ny nz red green blue
//! size confidence`; colour 0 without colour), `surflings.ply` (one vertex per surfling:
//! `x y z nx ny nz red green blue length width boundary surface`), `surfaces.json` (the
//! schema below), `report.json` ([`EcvReport`]) and pictures of each level over the colour
//! image (`texlets.png`, `surflings.png`, `surfaces.png`; over a grey depth shading without
//! colour), `edges.ply` (one vertex per 3D edge primitive: `x y z dx dy dz red green blue`
//! (the mean of its side colours) `occluding contour`), `contours.json` and `edges.png`.
//! Sensor frame, metres, in every file.
//!
//! The pictures are `marr-viz`'s ([`crate::render::ecv`]).
//!
//! `surfaces.json`: `{"surfaces": [{"id", "surflings": [ids], "texlet_count", "centroid",
//! "normal", "u_axis", "v_axis", "quadratic": [a, b, c, d, e, f] | null, "rms_residual_m",
//! "k1", "k2" (1/m, null without a fit), "dir1", "dir2", "color", "boundary_surflings"}],
//! "surflings": [{"id", "texlets": [ids], "surface", "position", "normal", "x_axis",
//! "size_m": [l_x, l_y], "color", "uncertainty", "boundary", "boundary_normal"}],
//! "texlets": [{"id", "pixel": [x, y], "surfling"}]}` — the navigation links texlet ->
//! surfling -> surface both ways (ids are the row numbers of `texlets.ply` / `surflings.ply`).

use crate::pipelines::demo::Picture;
use crate::render::ecv::{edges_picture, surfaces_picture, surflings_picture, texlets_picture};
use marr_ecv::{
    build_hierarchy, EcvError, EcvLevel, EcvParams, EmptyLevel, Hierarchy, LevelCounts,
    StageTimings,
};
use marr_geom::{Point3, RangeImage, Vector3};
use serde::Serialize;
use serde_json::json;

/// What to build.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EcvOptions {
    /// Parameters of every level.
    pub params: EcvParams,
    /// How far up to go (`Surfaces` by default).
    pub level: Option<EcvLevel>,
}

/// `report.json` and `marr ecv --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EcvReport {
    /// Frame columns.
    pub width: usize,
    /// Frame rows.
    pub height: usize,
    /// Sensor model kind (`pinhole`, `orthographic`).
    pub sensor: String,
    /// Where the colour came from (set by the caller; `none` = depth only).
    pub color: String,
    /// Whether there was colour.
    pub has_color: bool,
    /// The highest level built.
    pub level: EcvLevel,
    /// Entities per level.
    pub counts: LevelCounts,
    /// Grid cells without a texlet, by reason.
    pub texlet_rejections: marr_ecv::texlet::TexletRejections,
    /// Seconds per stage of the hierarchy.
    pub timings: StageTimings,
    /// Seconds to read the frame (set by the caller).
    pub read_s: f64,
    /// Levels that came out empty, and why.
    pub empty_levels: Vec<EmptyLevel>,
    /// The parameters used.
    pub params: EcvParams,
}

/// Everything `marr ecv` writes, in memory.
#[derive(Debug, Clone)]
pub struct EcvOutputs {
    /// The hierarchy itself.
    pub hierarchy: Hierarchy,
    /// The report.
    pub report: EcvReport,
    /// `texlets.ply`.
    pub texlets_ply: Vec<u8>,
    /// `surflings.ply` (when surflings were built).
    pub surflings_ply: Option<Vec<u8>>,
    /// `surfaces.json` (when surfaces were built).
    pub surfaces_json: Option<String>,
    /// `edges.ply`.
    pub edges_ply: Vec<u8>,
    /// `contours.json`.
    pub contours_json: String,
    /// `texlets.png`, `surflings.png`, `surfaces.png` as built, and `edges.png`.
    pub pictures: Vec<Picture>,
}

/// The files `marr ecv` writes for a level, in a fixed order.
pub fn output_files(level: EcvLevel) -> Vec<&'static str> {
    let mut v = vec!["report.json", "texlets.ply", "texlets.png"];
    if level >= EcvLevel::Surflings {
        v.extend(["surflings.ply", "surflings.png"]);
    }
    if level >= EcvLevel::Surfaces {
        v.extend(["surfaces.json", "surfaces.png"]);
    }
    v.extend(["edges.ply", "contours.json", "edges.png"]);
    v
}

/// Builds the hierarchy of one frame and its outputs.
///
/// # Errors
/// As [`build_hierarchy`].
pub fn run_ecv(img: &RangeImage, color: &str, opts: &EcvOptions) -> Result<EcvOutputs, EcvError> {
    let level = opts.level.unwrap_or(EcvLevel::Surfaces);
    let h = build_hierarchy(img, &opts.params, level)?;
    let report = EcvReport {
        width: img.width,
        height: img.height,
        sensor: img.sensor.kind().to_string(),
        color: color.to_string(),
        has_color: h.has_color,
        level,
        counts: h.counts(),
        texlet_rejections: h.texlets.rejections,
        timings: h.timings,
        read_s: 0.0,
        empty_levels: h.empty_levels.clone(),
        params: opts.params.clone(),
    };
    let mut pictures = vec![Picture {
        file: "texlets.png".into(),
        caption: "3D texlets: a disc of each texlet's mean colour with its normal as a needle (colour = normal direction)".into(),
        image: texlets_picture(img, &h),
    }];
    if h.surflings.is_some() {
        pictures.push(Picture {
            file: "surflings.png".into(),
            caption: "surflings: rectangles (4 sqrt(E)), boundary surflings circled in black with their boundary normals in red".into(),
            image: surflings_picture(img, &h),
        });
    }
    if h.surfaces.is_some() {
        pictures.push(Picture {
            file: "surfaces.png".into(),
            caption: "surfaces: texlet cells coloured by surface".into(),
            image: surfaces_picture(img, &h),
        });
    }
    pictures.push(Picture {
        file: "edges.png".into(),
        caption: "edge primitives: occluding in red, surface edges in yellow, 2D only in grey; contours in their own colours".into(),
        image: edges_picture(img, &h),
    });
    Ok(EcvOutputs {
        edges_ply: edges_ply(&h),
        contours_json: contours_json(&h),
        texlets_ply: texlets_ply(&h),
        surflings_ply: h.surflings.as_ref().map(|_| surflings_ply(&h)),
        surfaces_json: h.surfaces.as_ref().map(|_| surfaces_json(&h)),
        pictures,
        report,
        hierarchy: h,
    })
}

/// The PLY header of the ECV files. Written here rather than by marr-io's PLY writer,
/// which always adds `alpha` to colours: the issue names `texlets.ply`'s properties
/// exactly (`x y z nx ny nz red green blue size confidence`, test
/// `texlet_ply_has_exactly_the_documented_properties`).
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
        out.push(u8::from(x.kind == Some(marr_ecv::EdgeKind::Occluding)));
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

/// `surfaces.json` (module docs).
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
    use marr_geom::SensorModel;

    #[test]
    fn texlet_ply_has_exactly_the_documented_properties() {
        let k = marr_geom::PinholeIntrinsics {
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
        let out = run_ecv(&img, "none", &EcvOptions::default()).unwrap();
        let doc = marr_io::read_bytes(
            &out.texlets_ply,
            std::path::Path::new("texlets.ply"),
            &Default::default(),
        )
        .unwrap();
        let n = out.hierarchy.texlets.texlets.len();
        assert!(n > 100);
        let text = String::from_utf8_lossy(&out.texlets_ply[..400]).to_string();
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
        assert_eq!(doc.geometry.kind(), "cloud");
        let json: serde_json::Value =
            serde_json::from_str(out.surfaces_json.as_ref().unwrap()).unwrap();
        assert_eq!(json["texlets"].as_array().unwrap().len(), n);
        assert_eq!(json["surfaces"].as_array().unwrap().len(), 1);
        let rep = serde_json::to_value(&out.report).unwrap();
        assert_eq!(rep["counts"]["texlets"].as_u64().unwrap() as usize, n);
        assert_eq!(out.pictures.len(), 4);
        assert_eq!(
            output_files(EcvLevel::Texlets),
            [
                "report.json",
                "texlets.ply",
                "texlets.png",
                "edges.ply",
                "contours.json",
                "edges.png"
            ]
        );
        // Depth only: no edge primitives, and the report says why.
        assert!(out.hierarchy.edges.primitives.is_empty());
        assert!(out.report.empty_levels.iter().any(|e| e.level == "edges"));
    }
}
