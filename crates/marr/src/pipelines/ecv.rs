//! `marr ecv`: the RGB-D surface hierarchy of one frame (seed 004) with its outputs.
//!
//! Runs [`marr_ecv::build_hierarchy`] and turns the result into what the command writes:
//! `texlets.ply`, `surflings.ply`, `edges.ply`, `surfaces.json` and `contours.json`
//! ([`marr_ecv::export`] documents their properties and schemas), `report.json`
//! ([`EcvReport`]) and pictures of each level over the colour image (`texlets.png`,
//! `surflings.png`, `surfaces.png`, `edges.png`; over a grey depth shading without colour;
//! `marr-viz`'s [`crate::render::ecv`]). Sensor frame, metres, in every file.

use crate::pipelines::demo::Picture;
use crate::render::ecv::{edges_picture, surfaces_picture, surflings_picture, texlets_picture};
use marr_ecv::export::{contours_json, edges_ply, surfaces_json, surflings_ply, texlets_ply};
use marr_ecv::{
    build_hierarchy, EcvError, EcvLevel, EcvParams, EmptyLevel, Hierarchy, LevelCounts,
    StageTimings,
};
use marr_geom::RangeImage;
use serde::Serialize;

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

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{Point3, SensorModel};

    #[test]
    fn run_ecv_gives_every_output_of_its_level() {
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
        let n = out.hierarchy.texlets.texlets.len();
        assert!(n > 100);
        // The files are marr_ecv::export's (their properties are tested there).
        assert_eq!(out.texlets_ply, texlets_ply(&out.hierarchy));
        assert_eq!(
            out.surfaces_json.as_deref(),
            Some(surfaces_json(&out.hierarchy).as_str())
        );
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
