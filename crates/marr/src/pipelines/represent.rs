//! `marr represent`: the seed-000 vision models of one CAD model, with pictures.
//!
//! Runs the representations of `marr-represent` on a mesh: the multi-resolution extended
//! Gaussian image (and one per labelled part), polyhedral edges by dihedral angle,
//! generalized cylinders by iterative splitting, and the curvature part decomposition.

use crate::pipelines::demo::Picture;
use crate::render::{draw_polyline, egi_image, label_color, render_mesh, MeshView};
use marr_geom::{Point3, TriangleMesh};
use marr_represent::decompose::{decompose_mesh, DecomposeParams, PartGraph};
use marr_represent::edges::{detect_edges, EdgeParams, EdgeSet};
use marr_represent::egi::{
    egi_per_label_bounded, EgiParams, ExtendedGaussianImage, Icosphere, PartEgi, PartEgiLimits,
};
use marr_represent::gcyl::{generalized_cylinder, GcParams, GeneralizedCylinder};
use serde::Serialize;
use std::time::Instant;

/// Which representations to build.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RepresentRequest {
    /// EGI finest level (`None` = no EGI): 20 * 4^level cells.
    pub egi_level: Option<usize>,
    /// Also one EGI per labelled part (needs `face_labels`).
    pub egi_per_part: bool,
    /// Generalized cylinders.
    pub gc: bool,
    /// Polyhedral edges.
    pub edges: bool,
    /// Curvature part decomposition.
    pub decompose: bool,
    /// Picture size (pixels, square).
    pub picture_px: u32,
}

impl Default for RepresentRequest {
    fn default() -> Self {
        Self {
            egi_level: Some(3),
            egi_per_part: false,
            gc: true,
            edges: true,
            decompose: false,
            picture_px: 480,
        }
    }
}

/// A one-line-per-representation summary (the JSON of `marr represent --json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RepresentSummary {
    /// Model name.
    pub model: String,
    /// Vertices and faces.
    pub vertices: usize,
    /// Faces.
    pub faces: usize,
    /// Surface area (m^2).
    pub area_m2: f64,
    /// Watertight?
    pub watertight: bool,
    /// EGI: level, cells, total mass (m^2), |mass centroid| / area.
    pub egi: Option<EgiSummary>,
    /// Feature edges: count, convex, concave, total length (m).
    pub edges: Option<EdgeSummary>,
    /// Generalized cylinders: segments and their lengths (m).
    pub gc: Option<GcSummary>,
    /// Part decomposition: parts and adjacencies.
    pub parts: Option<PartsSummary>,
    /// Seconds per representation.
    pub timings: Vec<(String, f64)>,
    /// Representations that failed, with the reason (the others are still produced).
    pub failures: Vec<(String, String)>,
    /// What was built only in part (per-part EGIs beyond the cap, say).
    pub warnings: Vec<String>,
}

/// EGI summary.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EgiSummary {
    /// Finest level.
    pub level: usize,
    /// Cells at that level.
    pub cells: usize,
    /// Total mass = surface area (m^2).
    pub total_mass_m2: f64,
    /// |mass centroid| / total mass (0 for a closed surface).
    pub centroid_rel: f64,
    /// Cells holding 90% of the mass (a measure of how peaked the EGI is).
    pub cells_for_90_percent: usize,
    /// Parts with their own EGI.
    pub per_part: usize,
}

/// Edge summary.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EdgeSummary {
    /// Feature edges.
    pub edges: usize,
    /// Convex ones.
    pub convex: usize,
    /// Concave ones.
    pub concave: usize,
    /// Total length (m).
    pub length_m: f64,
    /// Chains.
    pub chains: usize,
}

/// GC summary.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GcSummary {
    /// Segments.
    pub segments: usize,
    /// Length of each segment's axis (m).
    pub lengths_m: Vec<f64>,
    /// Mean equivalent radius of each segment (m).
    pub mean_radius_m: Vec<f64>,
    /// Splits made.
    pub splits: usize,
}

/// Decomposition summary.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PartsSummary {
    /// Parts.
    pub parts: usize,
    /// Adjacent pairs.
    pub adjacencies: usize,
}

/// Everything [`represent`] produced.
#[derive(Debug, Clone)]
pub struct RepresentOutput {
    /// Summary.
    pub summary: RepresentSummary,
    /// The EGI.
    pub egi: Option<ExtendedGaussianImage>,
    /// Per-part EGIs.
    pub part_egis: Vec<PartEgi>,
    /// Feature edges.
    pub edges: Option<EdgeSet>,
    /// Generalized cylinders.
    pub gc: Option<GeneralizedCylinder>,
    /// Part graph.
    pub parts: Option<PartGraph>,
    /// Pictures: `model.png`, `egi.png`, `edges.png`, `gc.png`, `parts.png` as built.
    pub pictures: Vec<Picture>,
}

/// The file names of every picture [`represent`] may draw (`marr represent` checks them all
/// before the work).
pub const PICTURE_FILES: [&str; 5] = ["model.png", "egi.png", "edges.png", "gc.png", "parts.png"];

fn picture(file: &str, caption: &str, image: image::RgbImage) -> Picture {
    Picture {
        file: file.into(),
        caption: caption.into(),
        image,
    }
}

/// Builds the requested representations of `mesh` (metres). A representation that fails
/// on this mesh (e.g. generalized cylinders of an open mesh) is listed in
/// `summary.failures` and the others are still built.
pub fn represent(name: &str, mesh: &TriangleMesh, req: &RepresentRequest) -> RepresentOutput {
    let mut timings = Vec::new();
    let mut failures = Vec::new();
    let mut warnings = Vec::new();
    let px = req.picture_px.max(64);
    let view = MeshView::fit(&mesh.vertices, (px, px));
    let label_of = |f: usize| {
        mesh.face_labels
            .as_ref()
            .and_then(|l| l.get(f).copied())
            .unwrap_or(1)
    };
    let mut pictures = vec![picture(
        "model.png",
        "model (faces tinted by label)",
        render_mesh(mesh, &view, |f| label_color(label_of(f)).0),
    )];
    let wt = mesh.watertight_report();

    let mut egi = None;
    let mut part_egis = Vec::new();
    let mut egi_summary = None;
    if let Some(level) = req.egi_level {
        let t = Instant::now();
        let params = EgiParams { level };
        match (
            ExtendedGaussianImage::from_mesh(mesh, &params),
            Icosphere::new(level),
        ) {
            (Ok(e), Ok(ico)) => {
                if req.egi_per_part {
                    // Bounded as `db add` is: one EGI per label of a file with thousands of
                    // labels (or separate triangles) was thousands of EGIs.
                    let limits = PartEgiLimits::default();
                    match egi_per_label_bounded(mesh, &params, &limits) {
                        Ok(p) => {
                            let left_out = p.skipped_small + p.skipped_over_cap;
                            if left_out > 0 {
                                warnings.push(format!(
                                    "egi per part: {} of {} parts have an EGI; {} smaller than \
                                     {:.1} % of the area and {} beyond the cap of {} left out \
                                     ({:.2} % of the area)",
                                    p.parts.len(),
                                    p.total_parts,
                                    p.skipped_small,
                                    100.0 * limits.min_area_rel,
                                    p.skipped_over_cap,
                                    limits.max_parts,
                                    100.0 * p.skipped_area_rel
                                ));
                            }
                            part_egis = p.parts;
                        }
                        Err(err) => failures.push(("egi per part".to_string(), err.to_string())),
                    }
                }
                let w = e.weights(level).map(<[f64]>::to_vec).unwrap_or_default();
                let mut sorted = w.clone();
                sorted.sort_by(|a, b| b.total_cmp(a));
                let total: f64 = sorted.iter().sum();
                let mut acc = 0.0;
                let cells90 = sorted
                    .iter()
                    .take_while(|&&v| {
                        let before = acc;
                        acc += v;
                        before < 0.9 * total
                    })
                    .count();
                egi_summary = Some(EgiSummary {
                    level,
                    cells: w.len(),
                    total_mass_m2: e.total_mass(),
                    centroid_rel: if total > 0.0 {
                        e.mass_centroid().norm() / total
                    } else {
                        0.0
                    },
                    cells_for_90_percent: cells90,
                    per_part: part_egis.len(),
                });
                let img = egi_image(
                    &w,
                    |d| {
                        marr_geom::UnitVector3::try_new(*d, 1e-12)
                            .and_then(|u| ico.cell_of(&u, level).ok())
                    },
                    px / 2,
                );
                pictures.push(picture(
                    "egi.png",
                    &format!(
                        "EGI level {level} ({} cells): front and back hemispheres, sqrt(weight)",
                        w.len()
                    ),
                    img,
                ));
                egi = Some(e);
            }
            (Err(err), _) | (_, Err(err)) => failures.push(("egi".to_string(), err.to_string())),
        }
        timings.push(("egi".to_string(), t.elapsed().as_secs_f64()));
    }

    let mut edges = None;
    if req.edges {
        let t = Instant::now();
        match detect_edges(mesh, &EdgeParams::default()) {
            Ok(set) => {
                let mut img = render_mesh(mesh, &view, |_| [210, 210, 210]);
                for e in &set.edges {
                    let (a, b) = (mesh.vertices[e.a as usize], mesh.vertices[e.b as usize]);
                    let col = if e.convex {
                        [200, 30, 30]
                    } else {
                        [30, 60, 200]
                    };
                    draw_polyline(&mut img, &view, &[a, b], col);
                }
                pictures.push(picture(
                    "edges.png",
                    "feature edges (red convex, blue concave)",
                    img,
                ));
                edges = Some(set);
            }
            Err(err) => failures.push(("edges".to_string(), err.to_string())),
        }
        timings.push(("edges".to_string(), t.elapsed().as_secs_f64()));
    }

    let mut gc = None;
    if req.gc {
        let t = Instant::now();
        match generalized_cylinder(mesh, &GcParams::default()) {
            Ok(g) => {
                let mut img = render_mesh(mesh, &view, |_| [225, 225, 225]);
                for seg in &g.segments {
                    for cs in &seg.cross_sections {
                        for lp in &cs.loops {
                            let mut pts: Vec<Point3<f64>> = lp.points.clone();
                            if let Some(&first) = pts.first() {
                                pts.push(first);
                            }
                            draw_polyline(&mut img, &view, &pts, [40, 90, 220]);
                        }
                    }
                    draw_polyline(&mut img, &view, &seg.axis, [220, 30, 30]);
                }
                pictures.push(picture(
                    "gc.png",
                    "generalized cylinders: axes (red), cross sections (blue)",
                    img,
                ));
                gc = Some(g);
            }
            Err(err) => failures.push(("generalized cylinders".to_string(), err.to_string())),
        }
        timings.push((
            "generalized cylinders".to_string(),
            t.elapsed().as_secs_f64(),
        ));
    }

    let mut parts = None;
    if req.decompose {
        let t = Instant::now();
        match decompose_mesh(mesh, &DecomposeParams::default()) {
            Ok(pg) => {
                let img = render_mesh(mesh, &view, |f| {
                    label_color(pg.labels.get(f).copied().unwrap_or(0)).0
                });
                pictures.push(picture(
                    "parts.png",
                    "part decomposition (K zero crossings, concave creases)",
                    img,
                ));
                parts = Some(pg);
            }
            Err(err) => failures.push(("part decomposition".to_string(), err.to_string())),
        }
        timings.push(("part decomposition".to_string(), t.elapsed().as_secs_f64()));
    }

    let summary = RepresentSummary {
        model: name.to_string(),
        vertices: mesh.vertices.len(),
        faces: mesh.faces.len(),
        area_m2: mesh.area(),
        watertight: wt.watertight,
        egi: egi_summary,
        edges: edges.as_ref().map(|s| EdgeSummary {
            edges: s.edges.len(),
            convex: s.convex_count(),
            concave: s.concave_count(),
            length_m: s.total_length(),
            chains: s.chains.len(),
        }),
        gc: gc.as_ref().map(|g| GcSummary {
            segments: g.segments.len(),
            lengths_m: g.segments.iter().map(|s| s.length).collect(),
            mean_radius_m: g
                .segments
                .iter()
                .map(|s| {
                    s.radius_profile.iter().sum::<f64>() / s.radius_profile.len().max(1) as f64
                })
                .collect(),
            splits: g.diagnostics.splits,
        }),
        parts: parts.as_ref().map(|p| PartsSummary {
            parts: p.parts.len(),
            adjacencies: p.adjacency.len(),
        }),
        timings,
        failures,
        warnings,
    };
    RepresentOutput {
        summary,
        egi,
        part_egis,
        edges,
        gc,
        parts,
        pictures,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::Point3;

    /// 200 separate triangles of equal area, each its own label: per-part EGIs stop at the
    /// cap (64) and the summary says what was left out.
    #[test]
    fn per_part_egis_are_capped_and_reported() {
        let mut mesh = TriangleMesh::default();
        for i in 0..200u32 {
            let x = f64::from(i) * 0.02;
            let k = mesh.vertices.len() as u32;
            mesh.vertices.extend([
                Point3::new(x, 0.0, 0.0),
                Point3::new(x + 0.01, 0.0, 0.0),
                Point3::new(x, 0.01, 0.0),
            ]);
            mesh.faces.push([k, k + 1, k + 2]);
        }
        mesh.face_labels = Some((0..200).collect());
        let req = RepresentRequest {
            egi_per_part: true,
            edges: false,
            gc: false,
            picture_px: 64,
            ..Default::default()
        };
        let out = represent("slivers", &mesh, &req);
        assert!(
            out.summary.failures.is_empty(),
            "{:?}",
            out.summary.failures
        );
        let egi = out.summary.egi.as_ref().expect("egi");
        assert_eq!(egi.per_part, 64, "capped at 64 of 200");
        assert!(
            out.summary
                .warnings
                .iter()
                .any(|w| w.contains("64 of 200 parts") && w.contains("136 beyond the cap")),
            "{:?}",
            out.summary.warnings
        );
    }
}
