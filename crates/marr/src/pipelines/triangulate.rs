//! `marr triangulate IN --tolerance T --out MESH`: tolerance triangulation of range data
//! (seed 002 §3.2), optionally smoothed into Clough-Tocher Bezier triangles (§3.3).
//!
//! Range images (organised PCD, Stanford scans, depth images) are triangulated over their
//! pixel grid; clouds (and the vertices of a mesh) over their best-fit plane when they are a
//! height field over it (the fast path), and otherwise, as whole objects such as the model
//! `marr merge` builds, by the restricted 3D Delaunay triangulation of
//! [`marr_surface::restricted`] (normals estimated and oriented outward when the cloud has
//! none). The output mesh is in the input's frame (a range image's sensor frame).

use marr_geom::{PointCloud, TriangleMesh};
use marr_io::{read_path, write_path, Document, Geometry, IoError, ReadOptions, WriteOptions};
use marr_surface::bezier::{fit_bezier_range_image, fit_bezier_triangles, BezierParams};
pub use marr_surface::restricted::distances_to_mesh;
use marr_surface::restricted::{reconstruct_surface, ReconstructParams, ReconstructionStats};
use marr_surface::triangulate::{
    triangulate_cloud, triangulate_range_image, TriangulateParams, TriangulationStats,
};
use marr_surface::SurfaceError;
use serde::Serialize;
use std::path::Path;

/// What the caller asked for (the CLI flags).
#[derive(Debug, Clone, PartialEq)]
pub struct TriangulateRequest {
    /// Tolerance (metres): every input point within this distance of its triangle.
    pub tolerance_m: f64,
    /// When set, the output is the Clough-Tocher Bezier surface over the triangulation,
    /// tessellated with this many steps per patch edge (`--smooth N`), instead of the
    /// triangulation itself.
    pub bezier_subdivisions: Option<usize>,
    /// Replace an existing output file.
    pub overwrite: bool,
    /// How to read the input (unit, depth scale, camera intrinsics for depth images).
    pub read_options: ReadOptions,
}

impl Default for TriangulateRequest {
    fn default() -> Self {
        Self {
            tolerance_m: TriangulateParams::default().tolerance,
            bezier_subdivisions: None,
            overwrite: false,
            read_options: ReadOptions::default(),
        }
    }
}

/// Summary of a run (the JSON of `marr triangulate --json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TriangulateSummary {
    /// `range image WxH` or `cloud`.
    pub input: String,
    /// Triangulation counts, errors and time (for whole objects, the counts of
    /// `reconstruction` in the same fields).
    pub stats: TriangulationStats,
    /// Whole-object reconstruction report (outliers, gaps, non-manifold and small pieces
    /// skipped, topology); `None` on the height-field paths.
    pub reconstruction: Option<ReconstructionStats>,
    /// Triangles of the written mesh (the tessellated Bezier surface when smoothing).
    pub output_triangles: usize,
    /// Bezier patches (0 without smoothing).
    pub bezier_patches: usize,
    /// Total seconds (reading and writing excluded).
    pub seconds: f64,
}

/// Errors of the triangulation pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TriangulatePipelineError {
    /// Reading or writing a file.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The triangulation or the Bezier construction.
    #[error(transparent)]
    Surface(#[from] SurfaceError),
}

/// Triangulates a geometry to `req.tolerance_m` (and smooths it on request).
///
/// # Errors
/// [`TriangulatePipelineError::Surface`] for invalid parameters or too few points, and for
/// `--smooth` on a cloud that is not a height field (Bezier triangles over whole-object
/// meshes are not built yet).
pub fn triangulate_geometry(
    geometry: &Geometry,
    req: &TriangulateRequest,
) -> Result<(TriangleMesh, TriangulateSummary), TriangulatePipelineError> {
    let t0 = std::time::Instant::now();
    let params = TriangulateParams {
        tolerance: req.tolerance_m,
        ..Default::default()
    };
    let (tri, input, bezier) = match geometry {
        Geometry::Range(img) => {
            let tri = triangulate_range_image(img, &params)?;
            let bez = match req.bezier_subdivisions {
                Some(_) => Some(fit_bezier_range_image(img, &tri, &BezierParams::default())?),
                None => None,
            };
            (
                tri,
                format!("range image {}x{}", img.width, img.height),
                bez,
            )
        }
        Geometry::Cloud(cloud) => match cloud_case(cloud, req, &params) {
            Err(SurfaceError::NotHeightField { .. }) => {
                return whole_object(cloud, req, t0);
            }
            r => r?,
        },
        Geometry::Mesh(mesh) => {
            let cloud = mesh.to_cloud();
            match cloud_case(&cloud, req, &params) {
                Err(SurfaceError::NotHeightField { .. }) => {
                    return whole_object(&cloud, req, t0);
                }
                r => r?,
            }
        }
    };
    let (mesh, patches) = match (&bezier, req.bezier_subdivisions) {
        (Some(b), Some(n)) => (b.tessellate(n)?, b.patches.len()),
        _ => (tri.mesh.clone(), 0),
    };
    let summary = TriangulateSummary {
        input,
        stats: tri.stats,
        reconstruction: None,
        output_triangles: mesh.faces.len(),
        bezier_patches: patches,
        seconds: t0.elapsed().as_secs_f64(),
    };
    Ok((mesh, summary))
}

/// A cloud that is not a height field: the whole-object reconstruction.
fn whole_object(
    cloud: &PointCloud,
    req: &TriangulateRequest,
    t0: std::time::Instant,
) -> Result<(TriangleMesh, TriangulateSummary), TriangulatePipelineError> {
    if req.bezier_subdivisions.is_some() {
        return Err(SurfaceError::InvalidParameter {
            name: "smooth",
            reason: "Bezier triangles over a whole-object (not height-field) mesh are not \
                     built yet; run without --smooth"
                .into(),
        }
        .into());
    }
    let rec = reconstruct_surface(
        cloud,
        &ReconstructParams {
            tolerance: req.tolerance_m,
            ..Default::default()
        },
    )?;
    let r = rec.stats;
    let stats = TriangulationStats {
        input_points: r.input_points,
        vertices: r.vertices,
        triangles: r.triangles,
        uncovered_points: r.uncovered_points,
        max_error_m: r.max_error_m,
        mean_error_m: r.mean_error_m,
        insertions: r.delaunay_points,
        seconds: r.seconds,
        ..Default::default()
    };
    let summary = TriangulateSummary {
        input: format!(
            "cloud of {} points (whole object, restricted 3D Delaunay)",
            cloud.len()
        ),
        stats,
        output_triangles: rec.mesh.faces.len(),
        bezier_patches: 0,
        reconstruction: Some(r),
        seconds: t0.elapsed().as_secs_f64(),
    };
    Ok((rec.mesh, summary))
}

type Built = (
    marr_surface::triangulate::Triangulation,
    String,
    Option<marr_surface::bezier::BezierSurface>,
);

fn cloud_case(
    cloud: &PointCloud,
    req: &TriangulateRequest,
    params: &TriangulateParams,
) -> Result<Built, SurfaceError> {
    let tri = triangulate_cloud(cloud, params)?;
    let bez = match req.bezier_subdivisions {
        Some(_) => {
            // Vertex tangent planes: the cloud's own normals when it has them, otherwise
            // the mesh's area-weighted vertex normals (the builder's fallback).
            let normals = tri
                .source_index
                .iter()
                .map(|&i| {
                    cloud
                        .normals
                        .as_ref()
                        .and_then(|n| n.get(i as usize).copied())
                        .unwrap_or(marr_geom::Vector3::repeat(f64::NAN))
                })
                .collect::<Vec<_>>();
            Some(fit_bezier_triangles(&tri, &normals)?)
        }
        None => None,
    };
    Ok((tri, format!("cloud of {} points", cloud.len()), bez))
}

/// Reads `input`, triangulates it and writes the mesh to `output` (format from the
/// extension, through `marr_io::write_path`).
///
/// # Errors
/// [`TriangulatePipelineError::Io`] for unreadable input or an unwritable output (an
/// existing file without `req.overwrite`), and as [`triangulate_geometry`].
pub fn triangulate_file(
    input: &Path,
    output: &Path,
    req: &TriangulateRequest,
) -> Result<TriangulateSummary, TriangulatePipelineError> {
    marr_io::output::check_output_file(output, req.overwrite)?;
    let doc = read_path(input, &req.read_options)?;
    let (mesh, summary) = triangulate_geometry(&doc.geometry, req)?;
    let opts = WriteOptions {
        overwrite: req.overwrite,
        ..Default::default()
    };
    write_path(&Document::new(Geometry::Mesh(mesh)), output, &opts)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{Point3, Vector3};
    use marr_sim::analytic::{scan_range_image, AnalyticScanParams, AnalyticSurface};

    fn sphere_image() -> marr_geom::RangeImage {
        let params = AnalyticScanParams {
            width: 80,
            height: 60,
            sensor: marr_geom::SensorModel::Pinhole(marr_geom::PinholeIntrinsics {
                fx: 200.0,
                fy: 200.0,
                cx: 39.5,
                cy: 29.5,
            }),
            ..Default::default()
        };
        let s = AnalyticSurface::Sphere {
            center: Point3::new(0.0, 0.0, 1.2),
            radius: 0.5,
        };
        scan_range_image(&s, &params).unwrap().image
    }

    #[test]
    fn file_round_trip_and_smoothing() {
        let dir = std::env::temp_dir().join(format!("marr-tri-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("sphere.pcd");
        let output = dir.join("sphere_mesh.ply");
        let img = sphere_image();
        write_path(
            &Document::new(Geometry::Range(img.clone())),
            &input,
            &WriteOptions {
                overwrite: true,
                ..Default::default()
            },
        )
        .unwrap();
        let req = TriangulateRequest {
            tolerance_m: 0.001,
            overwrite: true,
            ..Default::default()
        };
        let s = triangulate_file(&input, &output, &req).unwrap();
        assert!(
            s.stats.max_error_m <= 0.001,
            "tolerance kept: {}",
            s.stats.max_error_m
        );
        assert!(
            s.stats.triangles * 20 < s.stats.grid_triangles,
            "far fewer triangles"
        );
        let back = read_path(&output, &ReadOptions::default()).unwrap();
        let Geometry::Mesh(m) = back.geometry else {
            panic!("a mesh file")
        };
        assert_eq!(m.faces.len(), s.output_triangles);
        // Smoothing: the Bezier tessellation stays on the sphere far better than tol.
        let (mesh, sm) = triangulate_geometry(
            &Geometry::Range(img),
            &TriangulateRequest {
                tolerance_m: 0.002,
                bezier_subdivisions: Some(4),
                overwrite: false,
                read_options: Default::default(),
            },
        )
        .unwrap();
        assert_eq!(sm.output_triangles, 16 * sm.bezier_patches);
        let c = Point3::new(0.0, 0.0, 1.2);
        let worst = mesh
            .vertices
            .iter()
            .map(|p| ((p - c).norm() - 0.5).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 0.0005,
            "Bezier vertices within 0.5 mm of the sphere: {worst}"
        );
        // A folded cloud (closed sphere, no normals) is not a height field: it takes the
        // whole-object path and closes (normals estimated and oriented outward).
        let pts: Vec<Point3<f64>> = (0..6000)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / 6000.0;
                let phi = i as f64 * 2.399963;
                let r = (1.0 - z * z).sqrt();
                Point3::from(Vector3::new(r * phi.cos(), r * phi.sin(), z) * 0.1)
            })
            .collect();
        let sphere = Geometry::Cloud(PointCloud::from_points(pts));
        let (mesh, s) = triangulate_geometry(&sphere, &TriangulateRequest::default()).unwrap();
        let r = s.reconstruction.expect("whole-object report");
        assert!(r.normals_estimated && r.topology.watertight, "{r:?}");
        assert_eq!(r.uncovered_points, 0, "every point within 0.5 mm: {r:?}");
        let inward = mesh
            .face_normals()
            .iter()
            .enumerate()
            .filter(|(f, n)| n.dot(&mesh.triangle(*f)[0].coords) <= 0.0)
            .count();
        assert_eq!(inward, 0, "faces facing the centre");
        // Smoothing of a whole object is refused with a reason, not a panic.
        let err = triangulate_geometry(
            &sphere,
            &TriangulateRequest {
                bezier_subdivisions: Some(2),
                ..Default::default()
            },
        );
        assert!(
            matches!(
                err,
                Err(TriangulatePipelineError::Surface(
                    SurfaceError::InvalidParameter { name: "smooth", .. }
                ))
            ),
            "whole-object smoothing refused"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
