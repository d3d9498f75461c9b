//! `marr normals`, `marr curvature`, `marr downsample`.

use super::{check_output, chunked_input, read_input, write_options, CHUNK_POINTS};
use crate::args::{EstimatorArg, InputArgs, OutputArgs};
use crate::progress::{Progress, Stage};
use anyhow::{Context, Result};
use marr::geom::filters::{voxel_downsample, VoxelAccumulator, VoxelParams};
use marr::geom::Point3;
use marr::io::{self, Document, Geometry};
use marr::pipelines::curvature::{curvature_for, CurvatureRequest, Estimator};
use marr::pipelines::normals::{normals_for, NormalsRequest};
use serde::Serialize;
use std::path::{Path, PathBuf};

fn write_cloud(cloud: marr::geom::PointCloud, output: &Path, out: &OutputArgs) -> Result<()> {
    let doc = Document::new(Geometry::Cloud(cloud));
    let stage = Stage::start(&format!("writing {}", output.display()), false);
    io::write_path(&doc, output, &write_options(out))?;
    stage.finish();
    Ok(())
}

/// Writes what `normals` made, keeping a grid or faces where the output format holds them:
/// a mesh goes to PCD or XYZ as its vertices with their normals; a range image to a format
/// without a grid as its valid pixels.
fn write_normals(geometry: Geometry, output: &Path, out: &OutputArgs) -> Result<()> {
    let holds_faces = matches!(
        io::Format::from_extension(output),
        Some(io::Format::Ply | io::Format::Obj | io::Format::Off | io::Format::Stl)
    );
    let holds_grid = matches!(
        io::Format::from_extension(output),
        Some(io::Format::Ply | io::Format::Pcd)
    );
    let geometry = match geometry {
        Geometry::Mesh(m) if !holds_faces => Geometry::Cloud(m.to_cloud()),
        Geometry::Range(r) if !holds_grid => Geometry::Cloud(r.to_cloud()),
        g => g,
    };
    let doc = Document::new(geometry);
    let stage = Stage::start(&format!("writing {}", output.display()), false);
    io::write_path(&doc, output, &write_options(out))?;
    stage.finish();
    Ok(())
}

/// `marr normals`.
pub fn normals(
    input_path: &Path,
    output: &Path,
    k: Option<usize>,
    radius: Option<f64>,
    robust: bool,
    viewpoint: Option<[f64; 3]>,
    json: bool,
    input: &InputArgs,
    out: &OutputArgs,
) -> Result<()> {
    check_output(output, out.force)?;
    let doc = read_input(input_path, input, json)?;
    let req = NormalsRequest {
        k,
        radius_m: radius,
        robust,
        viewpoint: viewpoint.map(|[x, y, z]| Point3::new(x, y, z)),
    };
    let stage = Stage::start("estimating normals", json);
    let (geometry, summary) = normals_for(&doc.geometry, &req)
        .with_context(|| format!("normals of {}", input_path.display()))?;
    stage.finish();
    write_normals(geometry, output, out)?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        outln!(
            "{} normals for {} points ({}, {}, oriented: {}) in {:.2} s -> {}",
            summary.estimated,
            summary.points,
            summary.neighborhood,
            summary.estimator,
            summary.orientation,
            summary.seconds,
            output.display()
        );
    }
    Ok(())
}

#[derive(Serialize)]
struct CurvatureJson<'a> {
    #[serde(flatten)]
    summary: &'a marr::pipelines::curvature::CurvatureSummary,
    output: String,
    pictures: Vec<String>,
}

/// `marr curvature`.
pub fn curvature(
    input_path: &Path,
    output: &Path,
    estimator: Option<EstimatorArg>,
    smooth: usize,
    k: usize,
    planar_threshold: f64,
    pictures: bool,
    json: bool,
    input: &InputArgs,
    out: &OutputArgs,
) -> Result<()> {
    check_output(output, out.force)?;
    let doc = read_input(input_path, input, json)?;
    let req = CurvatureRequest {
        estimator: estimator.map(|e| match e {
            EstimatorArg::Bicubic => Estimator::Bicubic,
            EstimatorArg::Quadric => Estimator::Quadric,
            EstimatorArg::FiniteDifference => Estimator::FiniteDifference,
            EstimatorArg::CloudQuadric => Estimator::CloudQuadric,
            EstimatorArg::Mesh => Estimator::Mesh,
        }),
        smooth_iterations: smooth,
        k,
        planar_threshold,
        ..Default::default()
    };
    let stage = Stage::start("estimating curvature", json);
    let result = curvature_for(&doc.geometry, &req)
        .with_context(|| format!("curvature of {}", input_path.display()))?;
    stage.finish();
    let mut written = Vec::new();
    if let (true, Some(p)) = (pictures, &result.pictures) {
        let stem = output
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let dir = output.parent().map(Path::to_path_buf).unwrap_or_default();
        let files: Vec<(PathBuf, &image::RgbImage)> = vec![
            (dir.join(format!("{stem}_H.png")), &p.mean),
            (dir.join(format!("{stem}_K.png")), &p.gaussian),
            (dir.join(format!("{stem}_shape_index.png")), &p.shape_index),
            (dir.join(format!("{stem}_hk.png")), &p.hk),
        ];
        for (path, _) in &files {
            check_output(path, out.force)?;
        }
        for (path, img) in files {
            marr::render::save_png(img, &path, out.force).map_err(anyhow::Error::msg)?;
            written.push(path.display().to_string());
        }
    }
    write_cloud(result.cloud, output, out)?;
    let s = &result.summary;
    if json {
        let j = CurvatureJson {
            summary: s,
            output: output.display().to_string(),
            pictures: written,
        };
        outln!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        outln!(
            "{}{}: curvature at {} of {} samples in {:.2} s; median |H| {:.4} 1/m, median |K| {:.4} 1/m^2, {:.1}% planar",
            s.estimator,
            if s.smoothing_iterations > 0 {
                format!(" + {} curvature-consistency iterations", s.smoothing_iterations)
            } else {
                String::new()
            },
            s.estimated,
            s.samples,
            s.seconds,
            s.median_abs_mean,
            s.median_abs_gaussian,
            100.0 * s.planar_fraction
        );
        if !s.hk_counts.is_empty() {
            let parts: Vec<String> = s
                .hk_counts
                .iter()
                .filter(|(_, n)| *n > 0)
                .map(|(c, n)| format!("{c} {n}"))
                .collect();
            outln!("HK classes (pixels): {}", parts.join(", "));
        }
        outln!(
            "wrote {} (k1 k2 H K shape_index shape_index_cosmos curvedness)",
            output.display()
        );
        for w in written {
            outln!("wrote {w}");
        }
    }
    Ok(())
}

#[derive(Serialize)]
struct DownsampleJson {
    input_points: usize,
    output_points: usize,
    voxel_m: f64,
    seconds: f64,
}

/// `marr downsample` of a plain binary PLY cloud in two chunked passes (the bounding box,
/// then the voxel sums), holding one chunk and the occupied voxels instead of the whole
/// cloud; the result equals [`voxel_downsample`] of the whole file
/// ([`VoxelAccumulator`]). `None` when the file holds no finite point (the whole-file path
/// reports it).
fn downsample_chunked(
    path: &Path,
    input: &InputArgs,
    params: &VoxelParams,
    quiet: bool,
) -> Result<Option<(usize, marr::geom::PointCloud)>> {
    let open = || -> Result<io::ply::VertexChunks> {
        chunked_input(path, input)?
            .with_context(|| format!("{} changed while it was read", path.display()))
    };
    let mut chunks = open()?;
    let total = chunks.len();
    let bar = Progress::start(&format!("bounding box of {}", path.display()), total, quiet);
    let mut bounds: Option<marr::geom::Aabb> = None;
    while let Some(doc) = chunks.next_chunk(CHUNK_POINTS)? {
        if let Geometry::Cloud(c) = &doc.geometry {
            bar.inc(c.len() as u64);
            if let Some(b) = c.bounding_box() {
                bounds = Some(match bounds {
                    None => b,
                    Some(a) => marr::geom::Aabb {
                        min: a.min.inf(&b.min),
                        max: a.max.sup(&b.max),
                    },
                });
            }
        }
    }
    bar.finish();
    let Some(bounds) = bounds else {
        return Ok(None);
    };
    let mut acc = VoxelAccumulator::new(&bounds, params)
        .with_context(|| format!("downsampling {}", path.display()))?;
    let mut chunks = open()?;
    let bar = Progress::start(&format!("downsampling {}", path.display()), total, quiet);
    let mut n_in = 0usize;
    while let Some(doc) = chunks.next_chunk(CHUNK_POINTS)? {
        if let Geometry::Cloud(c) = &doc.geometry {
            bar.inc(c.len() as u64);
            n_in += c.len();
            acc.add(c)
                .with_context(|| format!("downsampling {}", path.display()))?;
        }
    }
    bar.finish();
    Ok(Some((n_in, acc.finish())))
}

/// `marr downsample`.
pub fn downsample(
    input_path: &Path,
    output: &Path,
    voxel: f64,
    json: bool,
    input: &InputArgs,
    out: &OutputArgs,
) -> Result<()> {
    check_output(output, out.force)?;
    let params = VoxelParams {
        voxel_size_m: voxel,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let chunked = match chunked_input(input_path, input)? {
        Some(_) => downsample_chunked(input_path, input, &params, json)?,
        None => None,
    };
    let (n_in, down) = match chunked {
        Some(r) => r,
        None => {
            let doc = read_input(input_path, input, json)?;
            let cloud = doc.geometry.to_cloud();
            let stage = Stage::start("voxel-grid downsampling", json);
            let down = voxel_downsample(&cloud, &params)
                .with_context(|| format!("downsampling {}", input_path.display()))?;
            stage.finish();
            (cloud.len(), down)
        }
    };
    let seconds = t.elapsed().as_secs_f64();
    let n_out = down.len();
    write_cloud(down, output, out)?;
    if json {
        let j = DownsampleJson {
            input_points: n_in,
            output_points: n_out,
            voxel_m: voxel,
            seconds,
        };
        outln!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        outln!(
            "{n_in} -> {n_out} points ({voxel} m voxels) in {seconds:.3} s -> {}",
            output.display()
        );
    }
    Ok(())
}

/// `marr triangulate`.
pub fn triangulate(
    input_path: &Path,
    tolerance: f64,
    out: &Path,
    smooth: Option<usize>,
    force: bool,
    json: bool,
    input: &InputArgs,
) -> Result<()> {
    use marr::pipelines::triangulate::{triangulate_file, TriangulateRequest};
    check_output(out, force)?;
    let req = TriangulateRequest {
        tolerance_m: tolerance,
        bezier_subdivisions: smooth,
        overwrite: force,
        read_options: super::read_options(input)?,
    };
    let stage = Stage::start("triangulating", json);
    let s = triangulate_file(input_path, out, &req)
        .with_context(|| format!("triangulating {}", input_path.display()))?;
    stage.finish();
    if json {
        outln!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    let st = &s.stats;
    outln!(
        "{} ({} points): {} triangles on {} vertices{}, max error {:.3} mm, mean {:.3} mm \
         over the covered points (tolerance {:.3} mm)",
        s.input,
        st.input_points,
        st.triangles,
        st.vertices,
        if st.valid_grid_triangles > 0 {
            format!(
                " ({:.1}% of the {} grid triangles over valid pixels)",
                100.0 * st.triangles as f64 / st.valid_grid_triangles as f64,
                st.valid_grid_triangles
            )
        } else {
            String::new()
        },
        st.max_error_m * 1e3,
        st.mean_error_m * 1e3,
        tolerance * 1e3
    );
    outln!(
        "{} insertions, {} removals, {} triangles cut at depth jumps, {} points left \
         uncovered by the cuts; {:.2} s",
        st.insertions,
        st.removals,
        st.cut_triangles,
        st.uncovered_points,
        s.seconds
    );
    if let Some(r) = &s.reconstruction {
        let t = &r.topology;
        outln!(
            "whole object: {} of {} points as vertices ({:.2} %), {} Delaunay points in {} \
             rounds; skipped: {} outliers, {} faces over data gaps, {} non-manifold faces, {} \
             faces in small pieces; {} boundary edges, {} non-manifold, {} inconsistent{}{}",
            r.vertices,
            r.input_points,
            100.0 * r.vertices as f64 / r.input_points.max(1) as f64,
            r.delaunay_points,
            r.rounds,
            r.outliers,
            r.gap_faces,
            r.non_manifold_faces,
            r.small_piece_faces,
            t.boundary_edges,
            t.non_manifold_edges,
            t.inconsistent_edges,
            if t.watertight { ", watertight" } else { "" },
            if r.normals_estimated {
                ", normals estimated (outward)"
            } else {
                ""
            }
        );
    }
    if s.bezier_patches > 0 {
        outln!(
            "smooth output: {} Clough-Tocher Bezier patches tessellated into {} triangles",
            s.bezier_patches,
            s.output_triangles
        );
    }
    outln!("wrote {}", out.display());
    Ok(())
}

/// The fit options of `marr fit-surface`.
#[derive(Debug, Clone, Copy)]
pub struct FitArgs {
    /// `--tolerance` (metres).
    pub tolerance: f64,
    /// `--noise-sigma` (metres; `None`: measured).
    pub noise_sigma: Option<f64>,
    /// Not `--no-noise-test`.
    pub noise_test: bool,
}

/// `marr fit-surface`: exits non-zero (after writing the file) when the fit does not reach
/// the tolerance everywhere.
pub fn fit_surface(
    input_path: &Path,
    fit: &FitArgs,
    out: &Path,
    force: bool,
    json: bool,
    input: &InputArgs,
) -> Result<()> {
    use marr::pipelines::fit_surface::{fit_surface_file, FitSurfaceRequest};
    check_output(out, force)?;
    let mut req = FitSurfaceRequest {
        overwrite: force,
        read_options: super::read_options(input)?,
        ..Default::default()
    };
    let tolerance = fit.tolerance;
    req.params.tolerance_m = tolerance;
    req.params.noise_sigma_m = fit.noise_sigma;
    if !fit.noise_test {
        req.params.noise_test_sigmas = None;
    }
    let stage = Stage::start("fitting a NURBS surface", json);
    let s = fit_surface_file(input_path, out, &req)
        .with_context(|| format!("fitting {}", input_path.display()))?;
    stage.finish();
    if json {
        outln!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        outln!(
            "{} ({}, {} samples): {} x {} control points ({} + {} knots inserted, {} \
             iterations), max error {:.3} mm, RMS {:.3} mm, data noise {:.3} mm, {} trimming \
             loops; {:.2} s",
            s.input,
            s.input_kind,
            s.samples,
            s.control_mesh[0],
            s.control_mesh[1],
            s.knots_inserted[0],
            s.knots_inserted[1],
            s.iterations,
            s.max_error_m * 1e3,
            s.rms_error_m * 1e3,
            s.noise_sigma_m * 1e3,
            s.trim_loops,
            s.seconds
        );
        outln!("wrote {} ({})", s.output, s.format);
    }
    if !s.converged && s.noise_limited {
        // The largest of n Gaussian samples lies near sigma sqrt(2 ln n).
        let expected = s.noise_sigma_m * (2.0 * (s.samples.max(2) as f64).ln()).sqrt();
        anyhow::bail!(
            "the fit does not meet the tolerance, because the data's noise does not: max \
             error {:.3} mm > {:.3} mm, but every point beyond it lies where the residuals \
             are the measured noise (sigma {:.3} mm; the largest of {} such samples is \
             expected near {:.3} mm). The surface follows the shape, not the noise, and was \
             written to {}; use --tolerance {:.4} or more to pass, or --no-noise-test to \
             refine into the noise",
            s.max_error_m * 1e3,
            tolerance * 1e3,
            s.noise_sigma_m * 1e3,
            s.samples,
            expected * 1e3,
            out.display(),
            noise_limited_tolerance_hint(s.max_error_m, expected)
        );
    }
    if !s.converged {
        anyhow::bail!(
            "the fit does not meet the tolerance: max error {:.3} mm > {:.3} mm (the surface \
             was written to {} anyway; raise --tolerance or fit a smaller region)",
            s.max_error_m * 1e3,
            tolerance * 1e3,
            out.display()
        );
    }
    Ok(())
}

/// The `--tolerance` (metres, rounded up to 0.1 mm) that `marr fit-surface` suggests when the
/// fit is noise-limited: 1 % above the larger of the fit's max error and the expected largest
/// noise residual (`expected_max_m`). QA: the max error alone (2.034 mm on `marr scan
/// block-holes --noise abw`, suggestion 0.0021) did not pass when re-run: the refit at 2.1 mm
/// ended at 2.120 mm; the noise bound (2.362 mm -> 0.0024) passes (max error 2.132 mm).
fn noise_limited_tolerance_hint(max_error_m: f64, expected_max_m: f64) -> f64 {
    (max_error_m.max(expected_max_m) * 1.01 * 1e4).ceil() / 1e4
}

#[cfg(test)]
mod noise_hint_tests {
    use super::noise_limited_tolerance_hint;

    #[test]
    fn suggestion_covers_the_expected_noise_maximum() {
        // block-holes, abw noise: sigma 0.5 mm, 70,102 samples, first fit's max error 2.034 mm.
        let expected = 0.0005 * (2.0 * (70_102f64).ln()).sqrt();
        let hint = noise_limited_tolerance_hint(0.002_034, expected);
        assert!(
            (hint - 0.0024).abs() < 1e-12,
            "hint {hint} m (want 0.0024 m: above the expected noise maximum {expected} m)"
        );
        // A fit whose max error exceeds the noise bound still gets a passing suggestion.
        assert!((noise_limited_tolerance_hint(0.003_05, expected) - 0.0031).abs() < 1e-12);
    }
}
