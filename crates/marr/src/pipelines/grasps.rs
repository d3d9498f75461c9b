//! `marr grasps`: grasp hypotheses for unknown objects in one RGB-D view (seed 004 §5.1,
//! issue 16 item 1).
//!
//! Builds the ECV hierarchy of the frame ([`marr_ecv::build_hierarchy`], up to surfaces) and
//! runs [`marr_recognize::grasp::grasp_hypotheses`] on it; turns the result into what the
//! command writes: `grasps.json` (schema below) and `grasps.png` (the five best grasps over
//! the colour image, or over a grey depth shading without colour: each contact a filled
//! disc, the closing line between the contacts, the best grasp in red, the next in orange,
//! yellow, green, cyan).
//!
//! `grasps.json`: `{"grasps": [{"type": "edge" | "surface" | "boundary" |
//! "boundary_three_finger", "contacts": [[x, y, z], ...] (sensor frame, metres: measured view
//! points), "contact_normals": [[nx, ny, nz], ...] (outward surface normals at the contacts),
//! "contact_kinds": ["surface" | "rim", ...], "contact_pixels": [[column, row], ...],
//! "approach": [ax, ay, az], "width" (metres), "gripper_pose": 4 x 4 rows
//! (sensor_from_gripper: z along the approach, y along the closing line), "score",
//! "stability", "clearance"}] (best score first), "reason": null | "why there is none",
//! "gripper": "parallel" | "three-finger", "max_width_m", "friction_mu", "diagnostics": {...},
//! "hierarchy": {entity counts}, "timings": {"hierarchy_s", "grasps_s", "read_s"}}`.
//! Numbers are rounded to 6 decimals.

use crate::render::{draw_circle, draw_line, range_background, CircleFill};
use image::RgbImage;
use marr_ecv::{build_hierarchy, EcvError, EcvLevel, EcvParams, Hierarchy};
use marr_geom::RangeImage;
use marr_recognize::grasp::{grasp_hypotheses, GraspParams, GraspSet};
use marr_recognize::RecognizeError;
use serde_json::{json, Value};

/// Errors of the grasp pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GraspsError {
    /// The hierarchy could not be built.
    #[error(transparent)]
    Ecv(#[from] EcvError),
    /// Grasping failed (bad parameters).
    #[error(transparent)]
    Grasp(#[from] RecognizeError),
}

/// What to compute.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GraspsOptions {
    /// The hierarchy's parameters (seed 004 §4 defaults).
    pub ecv: EcvParams,
    /// The grasps' parameters (§5.1; gripper, width, friction).
    pub grasp: GraspParams,
}

/// Everything `marr grasps` writes, in memory.
#[derive(Debug, Clone)]
pub struct GraspsOutputs {
    /// The hierarchy.
    pub hierarchy: Hierarchy,
    /// The grasps.
    pub grasps: GraspSet,
    /// `grasps.json` as a value (module docs); `timings.read_s` is 0 (the caller sets it).
    pub json: Value,
    /// `grasps.png`.
    pub picture: RgbImage,
}

/// The files `marr grasps` writes.
pub const OUTPUT_FILES: [&str; 2] = ["grasps.json", "grasps.png"];

fn r6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn a3(v: [f64; 3]) -> [f64; 3] {
    v.map(r6)
}

/// The JSON of a grasp set (module docs).
pub fn grasps_json(g: &GraspSet, h: &Hierarchy, params: &GraspParams, hierarchy_s: f64) -> Value {
    let grasps: Vec<Value> = g
        .grasps
        .iter()
        .map(|x| {
            let pose: Vec<[f64; 4]> = (0..4)
                .map(|r| std::array::from_fn(|c| r6(x.gripper_pose[(r, c)])))
                .collect();
            json!({
                "type": x.grasp_type,
                "contacts": x.contacts.iter().map(|p| a3([p.x, p.y, p.z])).collect::<Vec<_>>(),
                "contact_normals": x.contact_normals.iter().map(|n| a3([n.x, n.y, n.z])).collect::<Vec<_>>(),
                "contact_kinds": x.contact_kinds,
                "contact_pixels": x.contact_pixels,
                "approach": a3([x.approach.x, x.approach.y, x.approach.z]),
                "width": r6(x.width),
                "gripper_pose": pose,
                "score": r6(x.score),
                "stability": r6(x.stability),
                "clearance": r6(x.clearance),
            })
        })
        .collect();
    json!({
        "grasps": grasps,
        "reason": g.reason,
        "gripper": params.gripper,
        "max_width_m": params.max_width_m,
        "friction_mu": params.friction_mu,
        "diagnostics": g.diagnostics,
        "hierarchy": h.counts(),
        "timings": {"hierarchy_s": hierarchy_s, "grasps_s": g.diagnostics.seconds, "read_s": 0.0},
    })
}

/// Colours of the five best grasps, best first.
const COLOURS: [[u8; 3]; 5] = [
    [255, 0, 0],
    [255, 140, 0],
    [255, 230, 0],
    [0, 220, 0],
    [0, 220, 255],
];

/// The five best grasps over the view (module docs).
pub fn grasps_picture(img: &RangeImage, g: &GraspSet) -> RgbImage {
    let mut out = range_background(img);
    for (k, x) in g.grasps.iter().take(5).enumerate().rev() {
        let c = COLOURS[k];
        let px: Vec<(f64, f64)> = x
            .contact_pixels
            .iter()
            .map(|p| (p[0] as f64, p[1] as f64))
            .collect();
        for i in 0..px.len() {
            for j in i + 1..px.len() {
                draw_line(&mut out, px[i], px[j], c);
            }
        }
        for p in &px {
            draw_circle(&mut out, *p, 3.0, c, CircleFill::Filled);
            draw_circle(&mut out, *p, 5.0, [255, 255, 255], CircleFill::Outline);
        }
    }
    out
}

/// Builds the hierarchy of one frame, its grasps and the outputs.
///
/// # Errors
/// [`GraspsError::Ecv`] as [`build_hierarchy`]; [`GraspsError::Grasp`] for bad grasp
/// parameters.
pub fn run_grasps(img: &RangeImage, opts: &GraspsOptions) -> Result<GraspsOutputs, GraspsError> {
    let t = std::time::Instant::now();
    let h = build_hierarchy(img, &opts.ecv, EcvLevel::Surfaces)?;
    let hierarchy_s = t.elapsed().as_secs_f64();
    let g = grasp_hypotheses(img, &h, &opts.grasp)?;
    let json = grasps_json(&g, &h, &opts.grasp, hierarchy_s);
    let picture = grasps_picture(img, &g);
    Ok(GraspsOutputs {
        hierarchy: h,
        grasps: g,
        json,
        picture,
    })
}
