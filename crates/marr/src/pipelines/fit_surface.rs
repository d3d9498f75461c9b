//! `marr fit-surface IN --tolerance T --out FILE.igs|FILE.step`: a trimmed tensor-product
//! NURBS surface fitted to range data within a tolerance (seed 002 §3.4), exported for CAD.
//!
//! Range images (organised PCD, Stanford scans, depth images) are fitted over their pixel
//! grid; clouds (and the vertices of a mesh) over their best-fit plane. The surface is
//! written in the input's frame (a range image's sensor frame), in metres:
//! * `.igs` / `.iges`: IGES 5.3, entity 144 (trimmed surface) over 128 with the trimming
//!   loops as 142/126 (`marr_io::iges`), unit flag 6 (metres);
//! * `.step` / `.stp`: AP214 `ADVANCED_FACE` on a `B_SPLINE_SURFACE_WITH_KNOTS`
//!   (`marr_io::step_write`, millimetres), bounded by the trimming loops as closed polyline
//!   edges on the surface with their `(u, v)` polylines as pcurves (or the four sides of the
//!   parameter rectangle when untrimmed).

use marr_io::iges::{write_iges, IgesFace, IgesTrim, IgesWriteOptions};
use marr_io::step_write::{write_step_shell, StepWriteOptions};
use marr_io::{read_path, Geometry, IoError, ReadOptions};
use marr_surface::nurbs_fit::shell::trimmed_shell;
use marr_surface::nurbs_fit::{fit_nurbs, FitInput, NurbsFitParams, NurbsFitResult};
use marr_surface::SurfaceError;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Errors of the fit-surface pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FitSurfaceError {
    /// Reading or writing a file failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The fit could not run.
    #[error(transparent)]
    Surface(#[from] SurfaceError),
    /// The output extension is neither IGES nor STEP.
    #[error("{}: output must end in .igs, .iges, .step or .stp", path.display())]
    UnknownOutput {
        /// The output path.
        path: PathBuf,
    },
}

/// What the caller asked for (the CLI flags).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FitSurfaceRequest {
    /// Fit parameters; `tolerance_m` is the `--tolerance` (metres).
    pub params: NurbsFitParams,
    /// Replace an existing output file.
    pub overwrite: bool,
    /// How to read the input (unit, depth scale, camera intrinsics for depth images).
    pub read_options: ReadOptions,
}

/// The summary `marr fit-surface` prints (JSON).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FitSurfaceSummary {
    /// Input file.
    pub input: String,
    /// Output file.
    pub output: String,
    /// `iges` or `step`.
    pub format: &'static str,
    /// `range_image`, `cloud` or `mesh`.
    pub input_kind: &'static str,
    /// Samples fitted.
    pub samples: usize,
    /// Tolerance asked for (metres).
    pub tolerance_m: f64,
    /// Whether every sample is within the tolerance.
    pub converged: bool,
    /// Range noise of the data used by the noise test (metres; measured unless given).
    pub noise_sigma_m: f64,
    /// Not converged only because of the noise: every sample beyond the tolerance lies
    /// where the residuals are the data's noise (`NurbsFitResult::noise_limited`).
    pub noise_limited: bool,
    /// Largest sample-to-surface distance (metres).
    pub max_error_m: f64,
    /// RMS sample-to-surface distance (metres).
    pub rms_error_m: f64,
    /// Control mesh `[u, v]` of the result.
    pub control_mesh: [usize; 2],
    /// Control mesh `[u, v]` estimated from the HK surface types.
    pub initial_control_mesh: [usize; 2],
    /// HK patches counted `[u, v]`.
    pub hk_patches: [usize; 2],
    /// Knots inserted `[u, v]`.
    pub knots_inserted: [usize; 2],
    /// Refinement iterations.
    pub iterations: usize,
    /// Trimming loops written (outer + holes; 0 when untrimmed).
    pub trim_loops: usize,
    /// Wall time of reading, fitting and writing (seconds).
    pub seconds: f64,
}

/// Fits the geometry of a document (see the module documentation for the frames).
///
/// # Errors
/// [`FitSurfaceError::Surface`] from [`fit_nurbs`].
pub fn fit_geometry(
    geometry: &Geometry,
    params: &NurbsFitParams,
) -> Result<NurbsFitResult, FitSurfaceError> {
    Ok(match geometry {
        Geometry::Range(img) => fit_nurbs(
            &FitInput::RangeImage {
                image: img,
                mask: None,
            },
            params,
        )?,
        Geometry::Cloud(c) => fit_nurbs(&FitInput::Cloud(&c.points), params)?,
        Geometry::Mesh(m) => fit_nurbs(&FitInput::Cloud(&m.vertices), params)?,
    })
}

/// The IGES face of a fit: the surface, trimmed by its loops when it has any.
///
/// # Errors
/// [`IoError::Geometry`] for a degenerate loop.
pub fn iges_face(fit: &NurbsFitResult, path: &Path) -> Result<IgesFace, IoError> {
    Ok(IgesFace {
        surface: fit.surface.clone(),
        trim: fit
            .trim
            .as_ref()
            .map(|t| IgesTrim::from_parameter_loops(&t.outer, &t.holes, path))
            .transpose()?,
    })
}

fn output_format(path: &Path) -> Option<&'static str> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "igs" | "iges" => Some("iges"),
        "step" | "stp" => Some("step"),
        _ => None,
    }
}

/// Reads `input`, fits a NURBS surface to `req.params.tolerance_m`, writes `output` as IGES
/// or STEP (by extension) and returns the summary. A fit that does not reach the tolerance
/// is still written; `converged` says so.
///
/// # Errors
/// [`FitSurfaceError::UnknownOutput`] for another extension, [`IoError::WouldOverwrite`]
/// when `output` exists and `overwrite` is false, [`IoError::Io`] when its directory does
/// not exist (both checked before reading), read, fit (collinear or coincident points:
/// [`SurfaceError::NoPlane`]) and write errors.
pub fn fit_surface_file(
    input: &Path,
    output: &Path,
    req: &FitSurfaceRequest,
) -> Result<FitSurfaceSummary, FitSurfaceError> {
    let start = std::time::Instant::now();
    let format = output_format(output).ok_or_else(|| FitSurfaceError::UnknownOutput {
        path: output.to_path_buf(),
    })?;
    // Refuse an output that cannot be written before the work, not after it.
    marr_io::output::check_output_file(output, req.overwrite)?;
    let doc = read_path(input, &req.read_options)?;
    let fit = fit_geometry(&doc.geometry, &req.params)?;
    let mut buf: Vec<u8> = Vec::new();
    match format {
        "iges" => {
            let face = iges_face(&fit, output)?;
            let opts = IgesWriteOptions {
                file_name: output
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                ..Default::default()
            };
            write_iges(&[face], &opts, &mut buf, output)?;
        }
        _ => {
            let name = input
                .file_stem()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_else(|| "surface".into());
            write_step_shell(
                &trimmed_shell(&fit, &name),
                &StepWriteOptions::default(),
                &mut buf,
                output,
            )?;
        }
    }
    marr_io::output::write_file(output, &buf, req.overwrite)?;
    Ok(FitSurfaceSummary {
        input: input.display().to_string(),
        output: output.display().to_string(),
        format,
        input_kind: doc.geometry.kind(),
        samples: fit.points.len(),
        tolerance_m: req.params.tolerance_m,
        converged: fit.converged,
        noise_sigma_m: fit.noise_sigma_m,
        noise_limited: fit.noise_limited,
        max_error_m: fit.max_error_m,
        rms_error_m: fit.rms_error_m,
        control_mesh: [fit.surface.count_u(), fit.surface.count_v()],
        initial_control_mesh: fit.initial_controls,
        hk_patches: fit.hk_patches,
        knots_inserted: fit.knots_inserted,
        iterations: fit.iterations,
        trim_loops: fit.trim.as_ref().map_or(0, |t| 1 + t.holes.len()),
        seconds: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::nurbs::ParametricSurface;
    use marr_geom::Point3;
    use marr_geom::{PinholeIntrinsics, RangeImage, SensorModel};
    use marr_surface::nurbs_fit::{fit_nurbs, FitInput};

    /// A pinhole range image of the paraboloid `z = 1 + 0.75 x^2 + 0.4 y^2` with a hole.
    fn image() -> RangeImage {
        let k = PinholeIntrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 39.5,
            cy: 29.5,
        };
        let (w, h) = (80, 60);
        let mut img = RangeImage::new(w, h, SensorModel::Pinhole(k));
        for r in 0..h {
            for c in 0..w {
                if (r as f64 - 30.0).powi(2) + (c as f64 - 40.0).powi(2) < 25.0 {
                    continue;
                }
                let (dx, dy) = ((c as f64 - k.cx) / k.fx, (r as f64 - k.cy) / k.fy);
                // Ray (dx, dy, 1) t meets z = 1 + a x^2 + b y^2.
                let (a, b) = (0.75, 0.4);
                let qa = a * dx * dx + b * dy * dy;
                let t = if qa > 0.0 {
                    (1.0 - (1.0 - 4.0 * qa).sqrt()) / (2.0 * qa)
                } else {
                    1.0
                };
                img.set(r, c, Point3::new(dx * t, dy * t, t))
                    .expect("pixel");
            }
        }
        img
    }

    #[test]
    fn writes_iges_and_step_and_refuses_overwrite() {
        let dir = std::env::temp_dir().join(format!("marr_fit_surface_{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let input = dir.join("para.pcd");
        let doc = marr_io::Document::new(Geometry::Range(image()));
        marr_io::write_path(&doc, &input, &marr_io::WriteOptions::default()).expect("pcd");
        let req = FitSurfaceRequest {
            params: NurbsFitParams {
                tolerance_m: 2e-4,
                ..Default::default()
            },
            overwrite: false,
            read_options: Default::default(),
        };
        let igs = dir.join("para.igs");
        let s = fit_surface_file(&input, &igs, &req).expect("fit iges");
        assert!(s.converged && s.max_error_m <= 2e-4, "{s:?}");
        assert_eq!(s.trim_loops, 2, "outer boundary and the hole");
        let back =
            marr_io::iges::read_iges(&std::fs::read(&igs).expect("read"), &igs).expect("parse");
        assert_eq!(back.faces.len(), 1);
        assert_eq!(back.faces[0].trim.as_ref().map(|t| t.holes.len()), Some(1));
        let again = fit_surface_file(&input, &igs, &req);
        assert!(
            matches!(
                again,
                Err(FitSurfaceError::Io(IoError::WouldOverwrite { .. }))
            ),
            "refuses to overwrite"
        );
        let step = dir.join("para.step");
        let s2 = fit_surface_file(&input, &step, &req).expect("fit step");
        assert_eq!(s2.format, "step");
        let m =
            marr_io::step::read_step(&std::fs::read(&step).expect("read"), &step).expect("step");
        assert_eq!(m.faces.len(), 1, "one STEP face");
        assert!(matches!(
            fit_surface_file(&input, &dir.join("x.ply"), &req),
            Err(FitSurfaceError::UnknownOutput { .. })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// OpenCASCADE's view of STEP and IGES files: faces, BRepCheck validity, area (mm^2).
    const OCC_AREAS: &str = r#"
import json, sys
from OCP.IGESControl import IGESControl_Reader, IGESControl_Controller
from OCP.STEPControl import STEPControl_Reader, STEPControl_Controller
from OCP.Interface import Interface_Static
from OCP.IFSelect import IFSelect_RetDone
from OCP.TopExp import TopExp_Explorer
from OCP.TopAbs import TopAbs_FACE
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.GProp import GProp_GProps
from OCP.BRepGProp import BRepGProp
out = {}
for path in sys.argv[1:]:
    if path.endswith(".igs"):
        IGESControl_Controller.Init_s(); r = IGESControl_Reader()
    else:
        STEPControl_Controller.Init_s(); r = STEPControl_Reader()
    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    assert r.ReadFile(path) == IFSelect_RetDone, "cannot read " + path
    r.TransferRoots()
    sh = r.OneShape()
    n = 0
    ex = TopExp_Explorer(sh, TopAbs_FACE)
    while ex.More():
        n += 1; ex.Next()
    g = GProp_GProps(); BRepGProp.SurfaceProperties_s(sh, g)
    out[path.rsplit(".", 1)[1]] = {"faces": n, "valid": bool(BRepCheck_Analyzer(sh).IsValid()), "area_mm2": g.Mass()}
print("OCC", json.dumps(out))
"#;

    /// Area (mm^2) of the fitted surface over its trim, by 400 x 400 parameter cells.
    fn trimmed_area_mm2(fit: &NurbsFitResult) -> f64 {
        let t = fit.trim.as_ref().expect("a trim");
        let n = 400;
        let d = 1.0 / n as f64;
        let mut a = 0.0;
        for j in 0..n {
            for i in 0..n {
                let (u, v) = ((i as f64 + 0.5) * d, (j as f64 + 0.5) * d);
                if t.contains(u, v) {
                    let p = fit.surface.eval(u - 0.5 * d, v - 0.5 * d);
                    let q = fit.surface.eval(u + 0.5 * d, v - 0.5 * d);
                    let r = fit.surface.eval(u - 0.5 * d, v + 0.5 * d);
                    a += (q - p).cross(&(r - p)).norm();
                }
            }
        }
        a * 1e6
    }

    /// Area (mm^2) of the grid triangulation of the valid pixels (two triangles per cell of
    /// four valid corners, one for three); with `cut_jumps`, without triangles with an edge
    /// over 5 times the median (they bridge depth jumps; a sphere has none, only grazing
    /// triangles at the rim that belong to it).
    fn grid_area_mm2(img: &RangeImage, cut_jumps: bool) -> f64 {
        let w = img.width;
        let ok = |i: usize| img.valid[i] && img.points[i].x.is_finite();
        let mut tris = Vec::new();
        for r in 0..img.height - 1 {
            for c in 0..w - 1 {
                let q = [
                    r * w + c,
                    r * w + c + 1,
                    (r + 1) * w + c + 1,
                    (r + 1) * w + c,
                ];
                let v: Vec<usize> = q.iter().copied().filter(|&i| ok(i)).collect();
                if v.len() == 4 {
                    tris.push([v[0], v[1], v[2]]);
                    tris.push([v[0], v[2], v[3]]);
                } else if v.len() == 3 {
                    tris.push([v[0], v[1], v[2]]);
                }
            }
        }
        let p = &img.points;
        let mut lens: Vec<f64> = tris.iter().map(|t| (p[t[1]] - p[t[0]]).norm()).collect();
        lens.sort_by(f64::total_cmp);
        let long = if cut_jumps {
            5.0 * lens[lens.len() / 2]
        } else {
            f64::INFINITY
        };
        tris.iter()
            .filter(|t| (0..3).all(|k| (p[t[(k + 1) % 3]] - p[t[k]]).norm() <= long))
            .map(|t| 0.5 * (p[t[1]] - p[t[0]]).cross(&(p[t[2]] - p[t[0]])).norm())
            .sum::<f64>()
            * 1e6
    }

    /// Writes the STEP and IGES of `fit`, loads both into OpenCASCADE and checks one valid
    /// face each whose area agrees with the trimmed fit (2 %), with each other (1 %) and
    /// with `data_mm2` (10 %). `None`: OCP missing (loud skip; a failure under
    /// MARR_REQUIRE_DATA=1).
    fn check_in_occ(fit: &NurbsFitResult, data_mm2: f64, name: &str) -> Option<()> {
        let dir = marr_testkit::temp_dir(name);
        let step = dir.join(format!("{name}.step"));
        let igs = dir.join(format!("{name}.igs"));
        let mut buf = Vec::new();
        write_step_shell(
            &trimmed_shell(fit, name),
            &StepWriteOptions::default(),
            &mut buf,
            &step,
        )
        .expect("step");
        std::fs::write(&step, &buf).expect("write step");
        let mut buf = Vec::new();
        write_iges(
            &[iges_face(fit, &igs).expect("iges face")],
            &IgesWriteOptions::default(),
            &mut buf,
            &igs,
        )
        .expect("iges");
        std::fs::write(&igs, &buf).expect("write iges");
        let text = marr_testkit::run_ocp_script(OCC_AREAS, &[&step, &igs])?;
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix("OCC "))
            .unwrap_or_else(|| panic!("no OCC line in {text}"));
        let rep: serde_json::Value = serde_json::from_str(line).expect("json");
        let fit_mm2 = trimmed_area_mm2(fit);
        eprintln!("{name}: OCC {rep}, fit over trim {fit_mm2:.1} mm2, data {data_mm2:.1} mm2");
        let mut areas = Vec::new();
        for kind in ["step", "igs"] {
            let r = &rep[kind];
            assert_eq!(r["faces"], 1, "{name}.{kind}: one face in OCC, got {r}");
            assert_eq!(r["valid"], true, "{name}.{kind}: BRepCheck_Analyzer valid");
            let a = r["area_mm2"].as_f64().expect("area");
            assert!(
                (a - fit_mm2).abs() <= 0.02 * fit_mm2,
                "{name}.{kind}: OCC area {a:.1} mm2 vs the fit over its trim {fit_mm2:.1} (2 %)"
            );
            assert!(
                (a - data_mm2).abs() <= 0.10 * data_mm2,
                "{name}.{kind}: OCC area {a:.1} mm2 vs the triangulated data {data_mm2:.1} (10 %)"
            );
            areas.push(a);
        }
        assert!(
            (areas[0] - areas[1]).abs() <= 0.01 * areas[1],
            "{name}: STEP area {:.1} vs IGES {:.1} mm2 (1 %)",
            areas[0],
            areas[1]
        );
        let _ = std::fs::remove_dir_all(&dir);
        Some(())
    }

    /// A pinhole scan of a 50 mm sphere (0.2 mm noise) with 80 dropout specks of 1-4 pixels
    /// and one real 7-pixel-radius hole: the trim is the rim plus that hole only, and both
    /// CAD files come back from OpenCASCADE as one valid face of the scanned area.
    #[test]
    fn sphere_scan_exports_one_valid_face_of_the_scanned_area() {
        use marr_sim::analytic::{scan_range_image, AnalyticScanParams, AnalyticSurface};
        let (w, h) = (160, 120);
        let scan = |noise: f64| {
            scan_range_image(
                &AnalyticSurface::Sphere {
                    center: Point3::new(0.0, 0.0, 0.3),
                    radius: 0.05,
                },
                &AnalyticScanParams {
                    width: w,
                    height: h,
                    sensor: SensorModel::Pinhole(PinholeIntrinsics {
                        fx: 200.0,
                        fy: 200.0,
                        cx: 79.5,
                        cy: 59.5,
                    }),
                    world_from_sensor: marr_geom::Isometry3::identity(),
                    noise_sigma_m: noise,
                    seed: 3,
                },
            )
            .expect("scan")
            .image
        };
        let (mut img, mut clean) = (scan(2e-4), scan(0.0));
        let mut rng = 12345u64;
        let mut next = |m: usize| {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 33) as usize) % m
        };
        let drop = |img: &mut RangeImage, clean: &mut RangeImage, i: usize| {
            for im in [img, clean] {
                im.valid[i] = false;
                im.points[i] = Point3::new(f64::NAN, f64::NAN, f64::NAN);
            }
        };
        for _ in 0..80 {
            let (r, c) = (20 + next(80), 30 + next(100));
            for k in 0..1 + next(4) {
                drop(&mut img, &mut clean, r * w + c + k % 2 + (k / 2) * w);
            }
        }
        for r in 0..h {
            for c in 0..w {
                if (r as f64 - 50.0).powi(2) + (c as f64 - 90.0).powi(2) < 49.0 {
                    drop(&mut img, &mut clean, r * w + c);
                }
            }
        }
        let fit = fit_nurbs(
            &FitInput::RangeImage {
                image: &img,
                mask: None,
            },
            &NurbsFitParams {
                tolerance_m: 1e-3,
                ..Default::default()
            },
        )
        .expect("fit");
        let loops = fit.trim.as_ref().map_or(0, |t| 1 + t.holes.len());
        assert_eq!(loops, 2, "rim + the 7 px hole; the 80 specks are not holes");
        check_in_occ(&fit, grid_area_mm2(&clean, false), "sphere");
    }

    /// bun000 (the QA case `marr fit-surface bun000.ply --tolerance 0.001`): STEP was
    /// 282,190 mm^2 in OCC, IGES 3 faces; now both one valid face of the scanned area.
    #[test]
    fn bun000_exports_one_valid_face_of_the_scanned_area() {
        let Some(path) = marr_testkit::data_path("stanford-bunny/data/bun000.ply") else {
            return;
        };
        if marr_testkit::run_ocp_script("import OCP", &[] as &[&str]).is_none() {
            return;
        }
        let doc = read_path(&path, &ReadOptions::default()).expect("bun000");
        let Geometry::Range(img) = &doc.geometry else {
            panic!("bun000 is a range image")
        };
        let fit = fit_geometry(&doc.geometry, &NurbsFitParams::default()).expect("fit");
        let loops = fit.trim.as_ref().map_or(0, |t| 1 + t.holes.len());
        assert!(loops <= 8, "bun000: {loops} trimming loops (at most 8)");
        check_in_occ(&fit, grid_area_mm2(img, true), "bun000");
    }
}
