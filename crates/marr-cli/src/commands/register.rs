//! `marr register` and `marr estimate-tau`.

use super::{check_output, read_input, write_options};
use crate::args::{InputArgs, MethodArg, OutputArgs, ShapeArg};
use crate::progress::Stage;
use anyhow::{bail, Context, Result};
use marr::io::output::{write_file, OutputDir};
use marr::io::{self, Document, Geometry};
use marr::pipelines::pages::{
    matrix_text, merge_scene, registration_scene, NamedPoints, PlacedView,
};
use marr::pipelines::register::{
    pose_conf, pose_json, read_init_pose, register_geometries, RegisterRequest,
};
use marr::register::icp::{IcpMethod, IcpParams};
use marr::render::viewer::ViewFrame;
use std::path::{Path, PathBuf};

/// The flags of `marr register`.
pub struct RegisterArgs {
    pub source: PathBuf,
    pub target: PathBuf,
    pub method: MethodArg,
    pub init: Option<PathBuf>,
    pub global: bool,
    pub voxel: Option<f64>,
    pub max_distance: Option<f64>,
    pub iterations: Option<usize>,
    pub aligned: Option<PathBuf>,
    pub pose_out: Option<PathBuf>,
    pub json: bool,
    pub input: InputArgs,
    pub output_args: OutputArgs,
    /// `--normal-angle` (degrees).
    pub normal_angle: Option<f64>,
    /// `--normal-angle-final` (degrees).
    pub normal_angle_final: Option<f64>,
    /// `--report DIR`: the page directory.
    pub report: Option<PathBuf>,
}

/// The data files `register --report DIR` writes beside the page.
const REGISTER_REPORT_FILES: [&str; 2] = ["pose.json", "summary.json"];

/// The data files `merge --report DIR` writes beside the page.
const MERGE_REPORT_FILES: [&str; 3] = ["views.png", "poses.json", "summary.json"];

/// Opens the staging directory of a `--report DIR` page (the page's files and `data`),
/// refusing, before any work, an existing output without `force`.
fn begin_report(dir: &Path, data: &[&str], force: bool) -> Result<OutputDir> {
    let page = super::page::page_files();
    let names: Vec<&str> = data
        .iter()
        .copied()
        .chain(page.iter().map(String::as_str))
        .collect();
    Ok(OutputDir::begin(dir, &names, force)?)
}

/// The file name of `p` (or all of it).
fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// How a page's camera starts for `target`: as its sensor saw it when it is a range image or
/// a cloud with a sensor pose, else from above with z up (as `marr view` chooses).
fn frame_of(target: &Geometry) -> ViewFrame {
    let optical = match target {
        Geometry::Range(_) => true,
        Geometry::Cloud(c) => c
            .viewpoint
            .is_some_and(|v| v != marr::geom::Isometry3::identity()),
        Geometry::Mesh(_) => false,
    };
    if optical {
        ViewFrame::Optical
    } else {
        ViewFrame::ZUp
    }
}

/// Writes the `register --report` page into `set` and puts it in place: the facts, the 3D
/// view of the target and the source before and after, `pose.json` and `summary.json`.
#[allow(clippy::too_many_arguments)]
fn write_register_report(
    set: OutputDir,
    a: &RegisterArgs,
    source: &Geometry,
    target: &Geometry,
    initial: &marr::geom::Isometry3<f64>,
    pose: &marr::geom::Isometry3<f64>,
    facts: Vec<(String, String)>,
    summary_json: &str,
) -> Result<PathBuf> {
    let src = source.to_cloud();
    let tgt = target.to_cloud();
    let (sname, tname) = (file_name(&a.source), file_name(&a.target));
    let mut scene = registration_scene(
        &format!("{sname} onto {tname}"),
        NamedPoints {
            name: &sname,
            points: &src.points,
        },
        NamedPoints {
            name: &tname,
            points: &tgt.points,
        },
        initial,
        pose,
        frame_of(target),
    );
    scene.link(&super::view::file_url(&a.source), &sname);
    scene.link(&super::view::file_url(&a.target), &tname);
    write_file(&set.path("pose.json"), pose_json(pose).as_bytes(), false)?;
    write_file(&set.path("summary.json"), summary_json.as_bytes(), false)?;
    super::page::write_page(
        &set,
        &super::page::Page {
            title: format!("marr register {sname} onto {tname}"),
            facts,
            pictures: Vec::new(),
            heading: "Target and source before and after registration (target frame; colour \
                      by view, or the source after by error: distance to the nearest target \
                      point)"
                .into(),
            scene: &scene,
            files: REGISTER_REPORT_FILES
                .iter()
                .map(|f| f.to_string())
                .collect(),
        },
    )?;
    let dir = set.commit()?;
    Ok(dir.join("index.html"))
}

/// The facts every register page starts with: the two inputs.
fn input_facts(a: &RegisterArgs) -> Vec<(String, String)> {
    vec![
        ("source".to_string(), a.source.display().to_string()),
        ("target".to_string(), a.target.display().to_string()),
    ]
}

/// `marr register`.
pub fn run(a: &RegisterArgs) -> Result<()> {
    check_output_paths(a)?;
    let report = a
        .report
        .as_deref()
        .map(|d| begin_report(d, &REGISTER_REPORT_FILES, a.output_args.force))
        .transpose()?;
    if a.global {
        return run_global(a, report);
    }
    let source = read_input(&a.source, &a.input, a.json)?;
    let target = read_input(&a.target, &a.input, a.json)?;
    unit_hint(a, &[&source.geometry, &target.geometry]);
    let mut params = IcpParams {
        method: icp_method(a.method),
        ..Default::default()
    };
    if let Some(d) = a.max_distance {
        params.max_correspondence_distance_m = d;
    }
    if let Some(n) = a.iterations {
        params.max_iterations = n;
    }
    if let Some(deg) = a.normal_angle {
        params.normal_compatibility_rad = Some(deg.to_radians());
    }
    params.normal_compatibility_final_rad = a.normal_angle_final.map(f64::to_radians);
    if a.normal_angle.is_some() || a.normal_angle_final.is_some() {
        params
            .validate()
            .map_err(|e| anyhow::anyhow!("--normal-angle / --normal-angle-final: {e}"))?;
    }
    let init = a
        .init
        .as_deref()
        .map(|p| read_init_pose(p, &a.source, &a.target))
        .transpose()?;
    let stage = Stage::start("registering", a.json);
    let out = register_geometries(
        &source.geometry,
        &target.geometry,
        &RegisterRequest { params, init },
    )
    .with_context(|| {
        format!(
            "registering {} onto {}",
            a.source.display(),
            a.target.display()
        )
    })?;
    stage.finish();
    if let Some(p) = &a.aligned {
        io::write_path(
            &Document::new(Geometry::Cloud(out.aligned.clone())),
            p,
            &write_options(&a.output_args),
        )?;
    }
    write_pose(a, &out.result.target_from_source)?;
    let s = &out.summary;
    let page = match report {
        Some(set) => {
            let mut facts = input_facts(a);
            facts.extend([
                ("method".to_string(), s.method.clone()),
                (
                    "stop reason".into(),
                    format!("{} after {} iterations", s.stop_reason, s.iterations),
                ),
                ("RMSE".into(), format!("{:.3} mm", s.rmse_m * 1e3)),
                (
                    "fitness (inlier fraction)".into(),
                    format!(
                        "{:.4} ({:.1} %)",
                        s.inlier_fraction,
                        100.0 * s.inlier_fraction
                    ),
                ),
                (
                    "initial pose".into(),
                    a.init.as_ref().map_or_else(
                        || "identity".to_string(),
                        |p| format!("from {}", p.display()),
                    ),
                ),
                (
                    "target_from_source".into(),
                    matrix_text(&s.target_from_source),
                ),
                ("seconds".into(), format!("{:.2}", s.seconds)),
            ]);
            verdict_facts(&mut facts, s.failure.as_deref(), &s.warnings);
            Some(write_register_report(
                set,
                a,
                &source.geometry,
                &target.geometry,
                &init.unwrap_or_else(marr::geom::Isometry3::identity),
                &out.result.target_from_source,
                facts,
                &serde_json::to_string_pretty(s)?,
            )?)
        }
        None => None,
    };
    if a.json {
        outln!("{}", serde_json::to_string_pretty(s)?);
    } else {
        outln!(
            "{}: {} after {} iterations, RMSE {:.3} mm, inliers {:.1}%{} in {:.2} s",
            s.method,
            s.stop_reason,
            s.iterations,
            s.rmse_m * 1e3,
            100.0 * s.inlier_fraction,
            if s.normal_test_applied {
                ", normal-compatibility test applied"
            } else {
                ""
            },
            s.seconds
        );
        outln!("target_from_source =");
        print_matrix(&s.target_from_source)?;
        if let Some(p) = &page {
            outln!("wrote {} (open it in a browser)", p.display());
        }
    }
    report_verdict(s.failure.as_deref(), &s.warnings)
}

/// Adds the verdict to a page's facts: the failure (the pose must not be used) and the
/// warnings.
fn verdict_facts(facts: &mut Vec<(String, String)>, failure: Option<&str>, warnings: &[String]) {
    facts.push((
        "verdict".into(),
        match failure {
            Some(f) => format!("FAILED: {f}; the pose must not be used"),
            None => "no failure: the pose may be used".into(),
        },
    ));
    if !warnings.is_empty() {
        facts.push(("warnings".into(), warnings.join("\n")));
    }
}

/// The two files `--pose-out P` writes: `(json, conf)`. `P` names the JSON and the `.conf`
/// goes beside it with the extension replaced, unless `P` itself ends in `.conf`: then it is
/// the `.conf` and the JSON goes beside it as `.json`.
pub(crate) fn pose_paths(p: &Path) -> (PathBuf, PathBuf) {
    let is_conf = p
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("conf"));
    if is_conf {
        (p.with_extension("json"), p.to_path_buf())
    } else {
        (p.to_path_buf(), p.with_extension("conf"))
    }
}

/// Refuses, before any work, every output that exists (unless `--force`).
fn check_output_paths(a: &RegisterArgs) -> Result<()> {
    if let Some(p) = &a.aligned {
        check_output(p, a.output_args.force)?;
        use marr::io::Format;
        let cloud_format = matches!(
            Format::from_extension(p),
            Some(Format::Ply | Format::Pcd | Format::Xyz | Format::Obj | Format::Off)
        );
        if !cloud_format {
            anyhow::bail!(
                "--aligned {}: the aligned source is a point cloud, which this extension \
                 cannot hold; use .ply, .pcd, .xyz, .obj or .off",
                p.display()
            );
        }
    }
    if let Some(p) = &a.pose_out {
        let (json, conf) = pose_paths(p);
        check_output(&json, a.output_args.force)?;
        check_output(&conf, a.output_args.force)?;
    }
    Ok(())
}

/// Writes `--pose-out`: the 4 x 4 JSON and the Stanford `.conf` (see [`pose_paths`]).
fn write_pose(a: &RegisterArgs, pose: &marr::geom::Isometry3<f64>) -> Result<()> {
    let Some(p) = &a.pose_out else {
        return Ok(());
    };
    let (json, conf) = pose_paths(p);
    let name = a
        .source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let force = a.output_args.force;
    let (j, c) = (pose_json(pose), pose_conf(pose, &name));
    io::output::write_sibling_files(&[(&json, j.as_bytes()), (&conf, c.as_bytes())], force)?;
    Ok(())
}

/// Prints a row-major 4 x 4 pose, one bracketed row a line.
fn print_matrix(m: &[[f64; 4]; 4]) -> Result<()> {
    for r in m {
        outln!(
            "  [{:>12.8} {:>12.8} {:>12.8} {:>12.8}]",
            r[0],
            r[1],
            r[2],
            r[3]
        );
    }
    Ok(())
}

/// Prints the warnings to stderr and turns a failure into an error (non-zero exit), after
/// the report has been printed.
/// Clouds larger than this (bounding-box diagonal, metres) are probably not in metres.
const UNIT_HINT_EXTENT_M: f64 = 50.0;

/// Warns when a cloud read as metres spans more than [`UNIT_HINT_EXTENT_M`] and no `--unit`
/// was given: millimetre files then fail with "too few correspondences" under the
/// metre-scale default gate, which does not point at the cause.
fn unit_hint(a: &RegisterArgs, geometries: &[&Geometry]) {
    if a.input.unit.is_some() {
        return;
    }
    for (g, path) in geometries.iter().zip([&a.source, &a.target]) {
        let c = g.to_cloud();
        let (mut lo, mut hi) = (
            marr::geom::Vector3::repeat(f64::INFINITY),
            marr::geom::Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in c
            .points
            .iter()
            .filter(|p| p.coords.iter().all(|x| x.is_finite()))
        {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let extent = (hi - lo).norm();
        if extent.is_finite() && extent > UNIT_HINT_EXTENT_M {
            eprintln!(
                "warning: {} spans {extent:.0} m read as metres; if its unit is millimetres \
                 (or cm, in), add --unit mm (the correspondence gate and voxel sizes are in \
                 metres)",
                path.display()
            );
        }
    }
}

fn report_verdict(failure: Option<&str>, warnings: &[String]) -> Result<()> {
    for w in warnings {
        eprintln!("warning: {w}");
    }
    match failure {
        Some(f) => bail!("{f}; the pose above must not be used"),
        None => Ok(()),
    }
}

/// `marr estimate-tau`.
pub fn estimate_tau(image: &Path, shape: ShapeArg, json: bool, input: &InputArgs) -> Result<()> {
    use marr::segment::{estimate_tau, grow::estimate_tau_cloud, grow::KnownShape};
    let doc = read_input(image, input, json)?;
    let shape = match shape {
        ShapeArg::Plane => KnownShape::Plane,
        ShapeArg::Sphere => KnownShape::Sphere,
    };
    let (t, unit) = match &doc.geometry {
        Geometry::Range(img) => (estimate_tau(img, shape), "pixels"),
        Geometry::Cloud(c) => (estimate_tau_cloud(&c.points, shape), "points"),
        Geometry::Mesh(_) => anyhow::bail!(
            "{}: holds a {}, expected a range image or a point cloud",
            image.display(),
            doc.geometry.kind()
        ),
    };
    let t = t.with_context(|| format!("estimating tau from {}", image.display()))?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&t)?);
    } else {
        outln!(
            "tau = {:.3} mm: the 95th percentile of |residual| to the fitted {} over {} {unit} \
             (RMS {:.3} mm, robust sigma {:.3} mm{})",
            t.tau_m * 1e3,
            match shape {
                KnownShape::Plane => "plane",
                _ => "sphere",
            },
            t.n_points,
            t.rms_m * 1e3,
            t.robust_sigma_m * 1e3,
            t.sphere_radius_m
                .map(|r| format!(", sphere radius {:.2} mm", r * 1e3))
                .unwrap_or_default()
        );
        outln!("use it as `marr segment --tau {:.6}`", t.tau_m);
    }
    // Sensor noise is nearly uncorrelated between neighbouring pixels; a smooth misfit
    // (wrong --shape, a curved target fitted as a plane) is not.
    if t.neighbour_correlation > 0.5 {
        eprintln!(
            "warning: the residuals of neighbouring pixels are correlated ({:.2}; sensor \
             noise gives about 0): the target is not a {} (or not one surface), so this tau \
             measures the misfit, not the sensor; check --shape",
            t.neighbour_correlation,
            match shape {
                KnownShape::Plane => "plane",
                _ => "sphere",
            }
        );
    }
    // Gaussian residuals put the 95th percentile of |r| at 1.96 sigma; far above that the
    // image holds more than the one surface.
    if t.tau_m > 4.0 * t.robust_sigma_m {
        eprintln!(
            "warning: the residuals are far from sensor noise (95th percentile {:.1} x the \
             robust sigma; Gaussian noise gives 2): the image does not show one {}, so this \
             tau is not the sensor's; crop to the known surface",
            t.tau_m / t.robust_sigma_m.max(1e-300),
            match shape {
                KnownShape::Plane => "plane",
                _ => "sphere",
            }
        );
    }
    Ok(())
}

fn icp_method(m: MethodArg) -> IcpMethod {
    match m {
        MethodArg::PointToPoint => IcpMethod::PointToPoint,
        MethodArg::PointToPlane => IcpMethod::PointToPlane,
        MethodArg::PointToTriangle => IcpMethod::PointToTriangle,
    }
}

/// `--global`: FPFH + RANSAC, then ICP refined with `--method`, `--max-distance` and
/// `--iterations` (each keeps the voxel-derived default when not given).
fn run_global(a: &RegisterArgs, report: Option<OutputDir>) -> Result<()> {
    use marr::pipelines::merge::{register_global_files, GlobalRegisterParams};
    let params = GlobalRegisterParams {
        voxel_size_m: a.voxel,
        read_options: super::read_options(&a.input)?,
        refine: marr::pipelines::merge::RefineOverrides {
            method: Some(icp_method(a.method)),
            max_correspondence_distance_m: a.max_distance,
            max_iterations: a.iterations,
        },
        ..Default::default()
    };
    let stage = Stage::start("global alignment (FPFH + RANSAC) and ICP", a.json);
    let out = register_global_files(&a.source, &a.target, &params).with_context(|| {
        format!(
            "registering {} onto {}",
            a.source.display(),
            a.target.display()
        )
    })?;
    stage.finish();
    if let Some(p) = &a.aligned {
        io::write_path(
            &Document::new(Geometry::Cloud(out.aligned.clone())),
            p,
            &write_options(&a.output_args),
        )?;
    }
    write_pose(a, &out.result.target_from_source)?;
    let s = &out.summary;
    let page = match report {
        Some(set) => {
            // The page shows the files as read (the alignment read them itself).
            let source = read_input(&a.source, &a.input, true)?;
            let target = read_input(&a.target, &a.input, true)?;
            let mut facts = input_facts(a);
            facts.extend([
                (
                    "global alignment".to_string(),
                    format!(
                        "{} ({:?} after {} RANSAC hypotheses; {} of {} feature matches \
                         consistent; fitness {:.3}) on {} / {} points at voxel {:.2} mm",
                        if s.found { "found" } else { "not found" },
                        s.ransac_stop_reason,
                        s.ransac_iterations,
                        s.correspondence_inliers,
                        s.correspondences,
                        s.fitness,
                        s.downsampled.0,
                        s.downsampled.1,
                        s.voxel_size_m * 1e3
                    ),
                ),
                (
                    "initial pose".into(),
                    "identity (no guess: --global)".into(),
                ),
            ]);
            if let (Some(r), Some(n), Some(rmse), Some(f)) = (
                &s.icp_stop_reason,
                s.icp_iterations,
                s.icp_rmse_m,
                s.icp_inlier_fraction,
            ) {
                facts.extend([
                    (
                        "ICP refinement stop reason".to_string(),
                        format!("{r} after {n} iterations"),
                    ),
                    ("RMSE".into(), format!("{:.3} mm", rmse * 1e3)),
                    (
                        "fitness (inlier fraction)".into(),
                        format!("{f:.4} ({:.1} %)", 100.0 * f),
                    ),
                ]);
            }
            facts.extend([
                (
                    "target_from_source".to_string(),
                    matrix_text(&s.target_from_source),
                ),
                ("seconds".into(), format!("{:.2}", s.seconds)),
            ]);
            verdict_facts(&mut facts, s.failure.as_deref(), &s.warnings);
            Some(write_register_report(
                set,
                a,
                &source.geometry,
                &target.geometry,
                &marr::geom::Isometry3::identity(),
                &out.result.target_from_source,
                facts,
                &serde_json::to_string_pretty(s)?,
            )?)
        }
        None => None,
    };
    if a.json {
        outln!("{}", serde_json::to_string_pretty(s)?);
    } else {
        outln!(
            "global alignment: {} ({:?} after {} RANSAC hypotheses; {} of {} feature matches \
             consistent; fitness {:.3}) on {} / {} points at voxel {:.2} mm",
            if s.found { "found" } else { "not found" },
            s.ransac_stop_reason,
            s.ransac_iterations,
            s.correspondence_inliers,
            s.correspondences,
            s.fitness,
            s.downsampled.0,
            s.downsampled.1,
            s.voxel_size_m * 1e3
        );
        if let (Some(r), Some(n), Some(rmse), Some(f)) = (
            &s.icp_stop_reason,
            s.icp_iterations,
            s.icp_rmse_m,
            s.icp_inlier_fraction,
        ) {
            outln!(
                "ICP refinement: {r} after {n} iterations, RMSE {:.3} mm, inliers {:.1}%",
                rmse * 1e3,
                100.0 * f
            );
        }
        outln!("in {:.2} s; target_from_source =", s.seconds);
        print_matrix(&s.target_from_source)?;
        if let Some(p) = &page {
            outln!("wrote {} (open it in a browser)", p.display());
        }
    }
    report_verdict(s.failure.as_deref(), &s.warnings)
}

/// The flags of `marr merge`.
pub struct MergeArgs<'a> {
    pub views: &'a [PathBuf],
    pub poses: Option<&'a Path>,
    pub out: &'a Path,
    pub force: bool,
    pub json: bool,
    pub gauge: crate::args::GaugeArg,
    /// `--report DIR`: the page directory.
    pub report: Option<&'a Path>,
    pub input: &'a InputArgs,
}

/// `marr merge`.
pub fn merge(a: &MergeArgs<'_>) -> Result<()> {
    use marr::pipelines::merge::{merge_output_paths, merge_views, write_merge, MergeParams};
    use marr::register::multiview::{Gauge, MultiviewParams};
    let MergeArgs {
        views,
        poses,
        out,
        force,
        json,
        gauge,
        report,
        input,
    } = *a;
    // All outputs are refused before the (seconds-long) merge, not after it.
    let files = merge_output_paths(out);
    for p in [&files.model, &files.conf, &files.json, &files.picture] {
        check_output(p, force)?;
    }
    let report = report
        .map(|d| begin_report(d, &MERGE_REPORT_FILES, force))
        .transpose()?;
    let params = MergeParams {
        read_options: super::read_options(input)?,
        multiview: MultiviewParams {
            gauge: match gauge {
                crate::args::GaugeArg::FitGiven => Gauge::FitGiven,
                crate::args::GaugeArg::FirstView => Gauge::FirstView,
            },
            ..Default::default()
        },
        ..Default::default()
    };
    // Views the pose file does not name are placed by global alignment: say so before the
    // merge, so a misspelt name in a .conf is not silently a RANSAC start.
    if let Some(p) = poses {
        let names: Vec<String> = views
            .iter()
            .map(|v| marr::pipelines::merge::view_name(v))
            .collect();
        let given = marr::pipelines::merge::read_view_poses(p, &names)?;
        let missing: Vec<&str> = names
            .iter()
            .zip(&given)
            .filter(|(_, g)| g.is_none())
            .map(|(n, _)| n.as_str())
            .collect();
        if !missing.is_empty() {
            let listed = marr::io::conf::read_conf(p)
                .map(|c| {
                    c.views
                        .iter()
                        .map(|v| v.file.clone())
                        .collect::<Vec<_>>()
                        .join(", ")
                })
                .unwrap_or_default();
            eprintln!(
                "warning: {} gives no pose for {}; {} placed by global alignment{}",
                p.display(),
                missing.join(", "),
                if missing.len() == 1 {
                    "it is"
                } else {
                    "they are"
                },
                if listed.is_empty() {
                    String::new()
                } else {
                    format!(" (the file names: {listed})")
                }
            );
        }
    }
    let stage = Stage::start(
        &format!(
            "merging {} views (sequential ICP, then joint refinement)",
            views.len()
        ),
        json,
    );
    let m = merge_views(views, poses, &params)?;
    stage.finish();
    let files = write_merge(&m, out, force)?;
    let s = &m.summary;
    let page = match report {
        Some(set) => Some(write_merge_report(
            set,
            views,
            &m,
            &params.read_options,
            &files,
        )?),
        None => None,
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(s)?);
        return Ok(());
    }
    outln!(
        "{:<16} {:>8} {:>7} {:>6} {:>9} {:<24} {:>14} {:>8} {:>9}",
        "view",
        "points",
        "start",
        "iters",
        "rmse_mm",
        "icp",
        "joint_deg/mm",
        "overlap",
        "agree_mm"
    );
    for v in &s.views {
        outln!(
            "{:<16} {:>8} {:>7} {:>6} {:>9} {:<24} {:>6.3}/{:<7.3} {:>7.0}% {:>9.3}",
            v.file,
            v.points,
            v.start,
            v.icp_iterations.map(|n| n.to_string()).unwrap_or_default(),
            v.icp_rmse_m
                .map(|r| format!("{:.3}", r * 1e3))
                .unwrap_or_default(),
            v.icp_stop_reason.clone().unwrap_or_default(),
            v.joint_change_deg_mm.0,
            v.joint_change_deg_mm.1,
            v.agreement.overlap_fraction * 100.0,
            v.agreement.median_abs_m * 1e3
        );
    }
    if let (Some(n), Some((before, after)), Some(pairs)) = (
        s.joint_iterations,
        s.joint_rmse_m,
        s.joint_overlapping_pairs,
    ) {
        outln!(
            "joint refinement over {pairs} overlapping pairs: {n} iterations, RMS {:.3} -> \
             {:.3} mm{}",
            before * 1e3,
            after * 1e3,
            if s.joint_converged == Some(false) {
                " (not converged)"
            } else {
                ""
            }
        );
    }
    for v in &s.views {
        if let Some(weak) = &v.icp_weak_motions {
            eprintln!(
                "warning: {}: its ICP against the model leaves {weak} weakly constrained \
                 (condition {:.1e}); the joint refinement may still pin it",
                v.file,
                v.icp_condition.unwrap_or(f64::NAN)
            );
        }
    }
    if let Some(why) = &s.joint_skipped {
        eprintln!("warning: joint refinement skipped, sequential poses written: {why}");
    }
    if s.length_scale != 1.0 {
        outln!(
            "registration lengths scaled x{} for the data's sampling (gates, voxels)",
            s.length_scale
        );
    }
    match s.gauge_correction_deg_mm {
        Some((a, d)) => {
            let worst = s
                .views
                .iter()
                .filter_map(|v| v.from_given_deg_mm)
                .fold((0.0f64, 0.0f64), |w, (a, d)| (w.0.max(a), w.1.max(d)));
            outln!(
                "world frame fitted to the {} given poses ({a:.3} deg / {d:.3} mm from the \
                 first view's); farthest view from its given pose {:.3} deg / {:.3} mm",
                s.views
                    .iter()
                    .filter(|v| v.from_given_deg_mm.is_some())
                    .count(),
                worst.0,
                worst.1
            );
        }
        None => outln!("world frame: {}", s.gauge),
    }
    outln!(
        "{} points in {:.1} s; wrote {}, {}, {} and {} (views and their agreement)",
        s.model_points,
        s.seconds,
        files.model.display(),
        files.conf.display(),
        files.json.display(),
        files.picture.display()
    );
    if let Some(p) = &page {
        outln!("wrote {} (open it in a browser)", p.display());
    }
    Ok(())
}

/// Writes the `merge --report` page into `set` and puts it in place: the facts per view, the
/// views picture, a 3D view of every view at its final pose (read again, as stored) and
/// the merged model, `poses.json` and `summary.json`.
fn write_merge_report(
    set: OutputDir,
    views: &[PathBuf],
    m: &marr::pipelines::merge::MergeOutput,
    read_options: &marr::io::ReadOptions,
    files: &marr::pipelines::merge::MergeFiles,
) -> Result<PathBuf> {
    let s = &m.summary;
    let clouds: Vec<marr::geom::PointCloud> = views
        .iter()
        .map(|p| {
            io::read_path(p, read_options)
                .map(|d| d.geometry.to_cloud())
                .with_context(|| format!("reading {} again for the report", p.display()))
        })
        .collect::<Result<_>>()?;
    let placed: Vec<PlacedView<'_>> = m
        .files
        .iter()
        .zip(&clouds)
        .zip(&m.world_from_view)
        .map(|((name, c), pose)| PlacedView {
            name,
            points: &c.points,
            world_from_view: pose,
        })
        .collect();
    let mut scene = merge_scene(&format!("{} views merged", views.len()), &placed, &m.model);
    for (p, name) in views.iter().zip(&m.files) {
        scene.link(&super::view::file_url(p), name);
    }
    scene.link(
        &super::view::file_url(&files.model),
        &format!("{} (the merged model, full)", file_name(&files.model)),
    );
    let mut facts = vec![
        ("views".to_string(), views.len().to_string()),
        (
            "merged model".into(),
            format!("{} points, {}", s.model_points, files.model.display()),
        ),
    ];
    for v in &s.views {
        facts.push((
            v.file.clone(),
            format!(
                "{} points, start {}, {}, joint change {:.3} deg / {:.3} mm, overlap {:.0} %, \
                 agreement {:.3} mm",
                v.points,
                v.start,
                match (&v.icp_stop_reason, v.icp_iterations, v.icp_rmse_m) {
                    (Some(r), Some(n), Some(e)) => {
                        format!("ICP {r} ({n} iterations, RMSE {:.3} mm)", e * 1e3)
                    }
                    (Some(r), _, _) => format!("ICP {r}"),
                    _ => "no ICP".to_string(),
                },
                v.joint_change_deg_mm.0,
                v.joint_change_deg_mm.1,
                100.0 * v.agreement.overlap_fraction,
                v.agreement.median_abs_m * 1e3,
            ),
        ));
    }
    if let (Some(n), Some((before, after)), Some(pairs)) = (
        s.joint_iterations,
        s.joint_rmse_m,
        s.joint_overlapping_pairs,
    ) {
        facts.push((
            "joint refinement".into(),
            format!(
                "{pairs} overlapping pairs, {n} iterations, RMS {:.3} -> {:.3} mm{}",
                before * 1e3,
                after * 1e3,
                if s.joint_converged == Some(false) {
                    " (not converged)"
                } else {
                    ""
                }
            ),
        ));
    }
    if let Some(why) = &s.joint_skipped {
        facts.push(("joint refinement".into(), format!("skipped: {why}")));
    }
    facts.push(("world frame".into(), s.gauge.clone()));
    facts.push((
        "poses".into(),
        "world_from_view of every view (4 x 4): poses.json".into(),
    ));
    facts.push(("seconds".into(), format!("{:.1}", s.seconds)));
    let png = marr::render::encode_png(&m.picture).context("encoding views.png")?;
    write_file(&set.path("views.png"), &png, false)?;
    write_file(
        &set.path("poses.json"),
        marr::io::pose::poses_json(&m.files, &m.world_from_view).as_bytes(),
        false,
    )?;
    write_file(
        &set.path("summary.json"),
        serde_json::to_string_pretty(s)?.as_bytes(),
        false,
    )?;
    super::page::write_page(
        &set,
        &super::page::Page {
            title: format!("marr merge: {}", m.files.join(", ")),
            facts,
            pictures: vec![marr::render::report_page::ReportPicture {
                file: "views.png".into(),
                caption: "The views coloured by view and by how far each lies from the others"
                    .into(),
            }],
            heading: "Each view at its final pose, coloured by view, and the merged model \
                      (world frame)"
                .into(),
            scene: &scene,
            files: ["poses.json", "summary.json"]
                .iter()
                .map(|f| f.to_string())
                .collect(),
        },
    )?;
    let dir = set.commit()?;
    Ok(dir.join("index.html"))
}

/// `marr eval-seg`.
#[allow(clippy::too_many_arguments)]
pub fn eval_seg(
    gt: &Path,
    seg: &Path,
    tolerance: f64,
    range: Option<&Path>,
    min_region_px: usize,
    gt_as_labels: bool,
    sweep: Option<&Path>,
    force: bool,
    json: bool,
) -> Result<()> {
    use marr::pipelines::eval_seg::{
        evaluate_any, format_report, write_sweep_plot, EvalSegRequest, GtRegions, SweepMode,
    };
    if let Some(p) = sweep {
        check_output(p, force)?;
    }
    let req = EvalSegRequest {
        tolerance,
        min_gt_region_px: min_region_px.max(1),
        sweep: if sweep.is_some() {
            SweepMode::Sweep
        } else {
            SweepMode::Off
        },
        gt_regions: if gt_as_labels {
            GtRegions::Labels
        } else {
            GtRegions::default()
        },
        ..Default::default()
    };
    let r = evaluate_any(gt, seg, range, &req)?;
    if let Some(p) = sweep {
        write_sweep_plot(&r.sweep, p, force)?;
    }
    if json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        out!("{}", format_report(&r));
    }
    Ok(())
}

/// `marr segment`.
pub fn segment(
    input_path: PathBuf,
    out: PathBuf,
    params: Option<PathBuf>,
    tau_m: Option<f64>,
    force: bool,
    json: bool,
    input: &InputArgs,
) -> Result<()> {
    use marr::pipelines::segment::SegmentJob;
    use marr::pipelines::segment_cloud::{run_segment_any, SegmentOutcome};
    if let Some(t) = tau_m {
        if !(t.is_finite() && t > 0.0) {
            bail!("--tau must be a positive distance in metres, got {t}");
        }
    }
    let job = SegmentJob {
        input: input_path.clone(),
        out_dir: out.clone(),
        params_file: params,
        overwrite: force,
        read_options: crate::commands::read_options(input)?,
        tau_m,
    };
    let stage = Stage::start("segmenting and extracting the B-rep", json);
    let r =
        run_segment_any(&job).with_context(|| format!("segmenting {}", input_path.display()))?;
    stage.finish();
    if json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let r = match r {
        SegmentOutcome::Range(r) => *r,
        SegmentOutcome::Cloud(c) => {
            return print_cloud_segmentation(&input_path, &out, &c);
        }
    };
    let mut kinds: std::collections::BTreeMap<&str, usize> = Default::default();
    for s in &r.surfaces {
        *kinds.entry(s.kind).or_default() += 1;
    }
    let kinds: Vec<String> = kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
    outln!(
        "{}: {} x {}, {} valid pixels, {} labelled ({:.1}%), tau {:.2} mm",
        input_path.display(),
        r.width,
        r.height,
        r.valid_pixels,
        r.labelled_pixels,
        100.0 * r.labelled_pixels as f64 / r.valid_pixels.max(1) as f64,
        r.tau_used_m * 1e3
    );
    if let Some(k) = &r.fitted_intrinsics {
        outln!(
            "sensor: pinhole recovered from the organised points (fx {:.2}, fy {:.2}, cx {:.2}, \
             cy {:.2} px)",
            k.fx,
            k.fy,
            k.cx,
            k.cy
        );
    } else if r.fitted_orthographic.is_some() {
        outln!("sensor: orthographic grid recovered from the organised points");
    }
    outln!(
        "surfaces: {} ({}); curves {}, vertices {}, holes {}; model.step: {} faces ({} surfaces left out{})",
        r.surfaces.len(),
        kinds.join(", "),
        r.curves,
        r.vertices,
        r.holes,
        r.step_faces,
        r.step_skipped_surfaces,
        if r.step_pixel_boundary_faces > 0 {
            format!(
                "; {} bounded by their pixel boundary",
                r.step_pixel_boundary_faces
            )
        } else {
            String::new()
        }
    );
    let t = &r.timings;
    outln!(
        "time: read {:.2} s, segment {:.2} s, B-rep {:.2} s, image to B-rep {:.2} s, write {:.2} s",
        t.read_s,
        t.segment_s,
        t.brep_s,
        t.image_to_brep_s,
        t.write_s
    );
    // Name the files actually written: model.step is left out when no surface could be
    // exported (a sphere-only or empty scene).
    let names: Vec<String> = r
        .outputs
        .iter()
        .map(|o| {
            Path::new(o)
                .file_name()
                .map_or_else(|| o.clone(), |n| n.to_string_lossy().into_owned())
        })
        .collect();
    outln!("wrote {} to {}", names.join(", "), out.display());
    if !names.iter().any(|n| n == "model.step") {
        eprintln!(
            "warning: no model.step written: none of the {} surfaces could be exported as a \
             bounded STEP face",
            r.surfaces.len()
        );
    }
    Ok(())
}

/// The human summary of `marr segment` on an unorganised cloud.
fn print_cloud_segmentation(
    input: &Path,
    out: &Path,
    r: &marr::pipelines::segment_cloud::CloudSegmentReport,
) -> Result<()> {
    use marr::segment::cloud::TauSource;
    let mut kinds: std::collections::BTreeMap<&str, usize> = Default::default();
    for s in &r.regions {
        *kinds.entry(s.kind).or_default() += 1;
    }
    let kinds: Vec<String> = kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
    let why = match r.tau.source {
        TauSource::Measured => "measured: 1.96 sigma of the cloud's planar patches",
        TauSource::SpacingFloor => "the spacing floor: the measured noise is below it",
        TauSource::Default => "seed 003's default: the cloud's noise could not be measured",
        TauSource::Given => "given",
    };
    outln!(
        "{}: unorganised, {} points, {} labelled ({:.1}%), tau {:.3} mm ({why})",
        input.display(),
        r.points,
        r.labelled_points,
        100.0 * r.labelled_points as f64 / r.points.max(1) as f64,
        r.tau_used_m * 1e3
    );
    outln!("surfaces: {} ({})", r.regions.len(), kinds.join(", "));
    for s in r.regions.iter().filter(|s| s.kind != "plane").take(10) {
        let detail = match &s.surface {
            marr::segment::specialize::Specialised::Cylinder { radius, .. }
            | marr::segment::specialize::Specialised::Sphere { radius, .. } => {
                format!(" r = {:.2} mm", radius * 1e3)
            }
            marr::segment::specialize::Specialised::Cone { half_angle, .. } => {
                format!(" half angle {:.1} deg", half_angle.to_degrees())
            }
            _ => String::new(),
        };
        outln!("  {} {}{detail}: {} points", s.label, s.kind, s.points);
    }
    let t = &r.timings;
    outln!(
        "time: read {:.2} s, segment {:.2} s, write {:.2} s",
        t.read_s,
        t.segment_s,
        t.write_s
    );
    outln!(
        "wrote segments.ply, report.json to {} (no brep.json / model.step: the B-rep needs an \
         organised range image)",
        out.display()
    );
    Ok(())
}
