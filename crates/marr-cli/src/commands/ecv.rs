//! `marr ecv` and `marr bench ecv`: read an RGB-D frame, call the ECV pipeline, write its
//! outputs into one directory (all or none). Exit codes: 0 done, 2 errors.

use crate::args::{EcvLevelArg, InputArgs};
use anyhow::{Context, Result};
use marr::ecv::EcvLevel;
use marr::io::output::{write_file, write_sibling_files, OutputDir};
use marr::pipelines::ecv::{output_files, run_ecv, EcvOptions};
use std::path::{Path, PathBuf};

/// Arguments of `marr ecv`.
pub struct EcvArgs {
    /// The frame.
    pub frame: PathBuf,
    /// Its colour image.
    pub color: Option<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// Highest level.
    pub level: EcvLevelArg,
    /// Replace outputs.
    pub force: bool,
    /// Print JSON.
    pub json: bool,
    /// Reading flags.
    pub input: InputArgs,
}

fn level(l: EcvLevelArg) -> EcvLevel {
    match l {
        EcvLevelArg::Texlets => EcvLevel::Texlets,
        EcvLevelArg::Surflings => EcvLevel::Surflings,
        EcvLevelArg::Surfaces => EcvLevel::Surfaces,
    }
}

fn color_source(s: &marr::io::rgbd::ColorSource) -> String {
    use marr::io::rgbd::ColorSource as C;
    match s {
        C::Given(p) => p.display().to_string(),
        C::Associated { file, color } => format!("{} (from {})", color.display(), file.display()),
        C::InFrame => "the frame's own colour".into(),
        _ => "none".into(),
    }
}

/// Runs `marr ecv`.
pub fn ecv(a: &EcvArgs) -> Result<()> {
    run(a).map_err(crate::commands::exit2)
}

fn run(a: &EcvArgs) -> Result<()> {
    let lvl = level(a.level);
    let page = super::page::page_files();
    let names: Vec<&str> = output_files(lvl)
        .into_iter()
        .chain(page.iter().map(String::as_str))
        .collect();
    // Outputs are checked before the work and put in place together.
    let set = OutputDir::begin(&a.out, &names, a.force)?;
    let t = std::time::Instant::now();
    let opts = crate::commands::read_options(&a.input)?;
    let frame = marr::io::rgbd::read_rgbd_frame(&a.frame, a.color.as_deref(), &opts)
        .with_context(|| format!("reading {}", a.frame.display()))?;
    let read_s = t.elapsed().as_secs_f64();
    let source = color_source(&frame.color_source);
    let mut out = run_ecv(
        &frame.image,
        &source,
        &EcvOptions {
            level: Some(lvl),
            ..Default::default()
        },
    )
    .with_context(|| format!("{}", a.frame.display()))?;
    out.report.read_s = read_s;
    let report = serde_json::to_string_pretty(&out.report)?;
    write_file(&set.path("report.json"), report.as_bytes(), false)?;
    write_file(&set.path("texlets.ply"), &out.texlets_ply, false)?;
    if let Some(b) = &out.surflings_ply {
        write_file(&set.path("surflings.ply"), b, false)?;
    }
    if let Some(j) = &out.surfaces_json {
        write_file(&set.path("surfaces.json"), j.as_bytes(), false)?;
    }
    write_file(&set.path("edges.ply"), &out.edges_ply, false)?;
    write_file(
        &set.path("contours.json"),
        out.contours_json.as_bytes(),
        false,
    )?;
    for p in &out.pictures {
        let mut png = Vec::new();
        p.image
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .with_context(|| format!("encoding {}", p.file))?;
        write_file(&set.path(&p.file), &png, false)?;
    }
    write_ecv_page(&set, a, &out)?;
    set.commit()?;
    if a.json {
        outln!("{report}");
        return Ok(());
    }
    let c = out.report.counts;
    let r = &out.report;
    outln!(
        "{}: {} x {} {}, colour: {}",
        a.frame.display(),
        r.width,
        r.height,
        r.sensor,
        r.color
    );
    outln!(
        "  {} grid cells -> {} 2D texlets ({} edge-like) -> {} 3D texlets in {:.3} s",
        c.grid_cells,
        c.texlets2d,
        r.texlet_rejections.edge_like,
        c.texlets,
        r.timings.texlets_s
    );
    if let (Some(l), Some(s), Some(b)) = (c.texlet_links, c.surflings, c.boundary_surflings) {
        outln!(
            "  {l} texlet links -> {s} surflings ({b} on a boundary) in {:.3} s",
            r.timings.surflings_s
        );
    }
    if let Some(s) = c.surfaces {
        outln!("  {s} surfaces in {:.3} s", r.timings.surfaces_s);
    }
    outln!(
        "  {} edge primitives ({} in 3D, {} occluding) -> {} contours in {:.3} s",
        c.edge_primitives,
        c.edge_primitives_3d,
        c.occluding_edges,
        c.contours,
        r.timings.edges_s
    );
    for e in &r.empty_levels {
        outln!("  empty {}: {}", e.level, e.reason);
    }
    outln!(
        "  total {:.3} s (+ {:.3} s reading); wrote {} files into {}",
        r.timings.total_s,
        read_s,
        names.len(),
        a.out.display()
    );
    Ok(())
}

/// Runs `marr bench ecv`: the hierarchy on Open3D's four Redwood frames, best of `repeat`.
pub fn bench(data: &Path, repeat: usize, json: bool) -> Result<()> {
    let root = crate::commands::bench_recognize::data_root(data).join("open3d-testdata");
    let cam = marr::io::depth::read_intrinsics_json(&root.join("camera_primesense.json"))
        .context("marr bench ecv needs open3d-testdata (pass --data or set MARR_DATA_DIR)")?;
    let opts = marr::io::ReadOptions {
        intrinsics: Some(cam.intrinsics),
        intrinsics_size: Some((cam.width, cam.height)),
        ..Default::default()
    };
    let repeat = repeat.max(1);
    let mut rows = Vec::new();
    let mut frames = Vec::new();
    for k in 0..4 {
        let depth = root.join(format!("RGBD/depth/{k:05}.png"));
        let f = marr::io::rgbd::read_rgbd_frame(&depth, None, &opts)
            .with_context(|| format!("reading {}", depth.display()))?;
        let params = marr::ecv::EcvParams::default();
        // One untimed run: the thread pool and the pages of a fresh frame warm up.
        let _ = marr::ecv::build_hierarchy(&f.image, &params, EcvLevel::Surfaces)?;
        let (mut tex, mut all) = (f64::INFINITY, f64::INFINITY);
        let mut counts = None;
        for _ in 0..repeat {
            let h = marr::ecv::build_hierarchy(&f.image, &params, EcvLevel::Texlets)?;
            tex = tex.min(h.timings.total_s);
            let h = marr::ecv::build_hierarchy(&f.image, &params, EcvLevel::Surfaces)?;
            all = all.min(h.timings.total_s);
            counts = Some(h.counts());
        }
        let h = marr::ecv::build_hierarchy(&f.image, &params, EcvLevel::Texlets)?;
        let (w, hh) = (f.image.width, f.image.height);
        frames.push((f.image, h));
        rows.push(serde_json::json!({
            "frame": depth.display().to_string(),
            "width": w,
            "height": hh,
            "texlets_s": tex,
            "texlets_hz": 1.0 / tex,
            "hierarchy_s": all,
            "counts": counts,
        }));
    }
    let poses = bench_poses(&root, &frames)?;
    let threads = rayon::current_num_threads();
    let worst_hz = rows
        .iter()
        .filter_map(|r| r["texlets_hz"].as_f64())
        .fold(f64::INFINITY, f64::min);
    let worst_s = rows
        .iter()
        .filter_map(|r| r["hierarchy_s"].as_f64())
        .fold(0.0, f64::max);
    if json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "threads": threads,
                "repeat": repeat,
                "frames": rows,
                "texlets_hz_min": worst_hz,
                "hierarchy_s_max": worst_s,
                "poses": poses,
                "targets": {"texlets_hz": 30.0, "hierarchy_s": 0.3},
            }))?
        );
        return Ok(());
    }
    outln!(
        "ECV hierarchy on Open3D's Redwood frames (640 x 480), best of {repeat}, {threads} threads"
    );
    for r in &rows {
        outln!(
            "  {}: texlets {:.1} ms ({:.1} Hz), whole hierarchy {:.1} ms; {} texlets, {} surflings, {} surfaces",
            r["frame"].as_str().unwrap_or("?"),
            r["texlets_s"].as_f64().unwrap_or(f64::NAN) * 1e3,
            r["texlets_hz"].as_f64().unwrap_or(f64::NAN),
            r["hierarchy_s"].as_f64().unwrap_or(f64::NAN) * 1e3,
            r["counts"]["texlets"],
            r["counts"]["surflings"],
            r["counts"]["surfaces"]
        );
    }
    outln!(
        "  slowest: texlets {worst_hz:.1} Hz (target >= 30), hierarchy {:.3} s (target <= 0.3)",
        worst_s
    );
    outln!(
        "pose with no initial guess, the six pairs s < t, against odometry.log (deg / mm, seconds):"
    );
    outln!("  pair    apart          ECV pose (texlets)        FPFH + RANSAC + ICP");
    for p in poses.as_array().into_iter().flatten() {
        let f = |k: &str| p[k].as_f64().unwrap_or(f64::NAN);
        outln!(
            "  {}    {:>5.2} / {:>4.0}   {:>6.3} / {:>5.1} {:>5.2} s    {:>6.3} / {:>5.1} {:>5.2} s",
            p["pair"].as_str().unwrap_or("?"),
            f("apart_deg"),
            f("apart_mm"),
            f("ecv_deg"),
            f("ecv_mm"),
            f("ecv_s"),
            f("fpfh_deg"),
            f("fpfh_mm"),
            f("fpfh_s")
        );
    }
    let ok = |d: &str, m: &str| {
        poses.as_array().map_or(0, |a| {
            a.iter()
                .filter(|p| {
                    p[d].as_f64().unwrap_or(f64::INFINITY) <= 1.0
                        && p[m].as_f64().unwrap_or(f64::INFINITY) <= 10.0
                })
                .count()
        })
    };
    outln!(
        "  within 1 deg / 1 cm: ECV {} of 6, FPFH + RANSAC {} of 6 (ECV seconds exclude the hierarchies, timed above)",
        ok("ecv_deg", "ecv_mm"),
        ok("fpfh_deg", "fpfh_mm")
    );
    Ok(())
}

/// ECV pose and FPFH + RANSAC (+ ICP, `GlobalParams::for_voxel` at 1/70 of the target's
/// diagonal, the `register --global` default) on the frame pairs s < t, against
/// `odometry.log`.
fn bench_poses(
    root: &Path,
    frames: &[(marr::geom::RangeImage, marr::ecv::Hierarchy)],
) -> Result<serde_json::Value> {
    use marr::geom::transform::pose_difference;
    use marr::recognize::ecv_pose::{ecv_pose, EcvPoseParams};
    use marr::register::global::{register_global, GlobalParams, GlobalStopReason};
    let log = root.join("RGBD/odometry.log");
    let text =
        std::fs::read_to_string(&log).with_context(|| format!("reading {}", log.display()))?;
    let world: Vec<marr::geom::Isometry3<f64>> =
        marr::io::pose::parse_poses_log(&text, &log, frames.len())?
            .into_iter()
            .map(|p| p.ok_or_else(|| anyhow::anyhow!("{}: a frame has no pose", log.display())))
            .collect::<Result<_>>()?;
    let mut out = Vec::new();
    for s in 0..frames.len() {
        for t in s + 1..frames.len() {
            let truth = world[t].inverse() * world[s];
            let (ar, at) = pose_difference(&marr::geom::Isometry3::identity(), &truth);
            let (er, et, es) = match ecv_pose(&frames[s].1, &frames[t].1, &EcvPoseParams::default())
            {
                Ok(p) => {
                    let (r, m) = pose_difference(&truth, &p.target_from_source);
                    (r.to_degrees(), m * 1e3, p.timings.total_s)
                }
                Err(_) => (f64::INFINITY, f64::INFINITY, f64::NAN),
            };
            let (src, tgt) = (frames[s].0.to_cloud(), frames[t].0.to_cloud());
            let diag = tgt.bounding_box().map(|b| b.diagonal()).unwrap_or(1.0);
            let t0 = std::time::Instant::now();
            let g = register_global(&src, &tgt, &GlobalParams::for_voxel(diag / 70.0))?;
            let gs = t0.elapsed().as_secs_f64();
            let (gr, gm) = if matches!(
                g.stop_reason,
                GlobalStopReason::Confidence | GlobalStopReason::MaxIterations
            ) {
                let (r, m) = pose_difference(&truth, &g.target_from_source);
                (r.to_degrees(), m * 1e3)
            } else {
                (f64::INFINITY, f64::INFINITY)
            };
            out.push(serde_json::json!({
                "pair": format!("{s}->{t}"),
                "apart_deg": ar.to_degrees(), "apart_mm": at * 1e3,
                "ecv_deg": er, "ecv_mm": et, "ecv_s": es,
                "fpfh_deg": gr, "fpfh_mm": gm, "fpfh_s": gs,
            }));
        }
    }
    Ok(serde_json::Value::Array(out))
}

/// Arguments of `marr ecv-pose`.
pub struct EcvPoseArgs {
    /// The frame to move.
    pub source: PathBuf,
    /// The fixed frame.
    pub target: PathBuf,
    /// Colour of the source.
    pub source_color: Option<PathBuf>,
    /// Colour of the target.
    pub target_color: Option<PathBuf>,
    /// ICP refinement.
    pub refine: bool,
    /// Pose output (JSON + .conf).
    pub pose_out: Option<PathBuf>,
    /// Replace the pose output.
    pub force: bool,
    /// Print JSON.
    pub json: bool,
    /// Reading flags.
    pub input: InputArgs,
}

/// Runs `marr ecv-pose` (exit code 2 on errors).
pub fn ecv_pose(a: &EcvPoseArgs) -> Result<()> {
    run_pose(a).map_err(crate::commands::exit2)
}

fn run_pose(a: &EcvPoseArgs) -> Result<()> {
    use marr::ecv::{build_hierarchy, EcvParams};
    use marr::recognize::ecv_pose::{ecv_pose, EcvPoseParams};
    let paths = a
        .pose_out
        .as_deref()
        .map(crate::commands::register::pose_paths);
    if let Some((j, c)) = &paths {
        crate::commands::check_output(j, a.force)?;
        crate::commands::check_output(c, a.force)?;
    }
    let opts = crate::commands::read_options(&a.input)?;
    let t = std::time::Instant::now();
    let read = |frame: &Path, color: Option<&Path>| -> Result<_> {
        let f = marr::io::rgbd::read_rgbd_frame(frame, color, &opts)
            .with_context(|| format!("reading {}", frame.display()))?;
        let h = build_hierarchy(&f.image, &EcvParams::default(), EcvLevel::Texlets)
            .with_context(|| format!("{}", frame.display()))?;
        Ok((h, color_source(&f.color_source)))
    };
    let ((hs, cs), (ht, ct)) = (
        read(&a.source, a.source_color.as_deref())?,
        read(&a.target, a.target_color.as_deref())?,
    );
    let hierarchy_s = t.elapsed().as_secs_f64();
    let params = EcvPoseParams {
        refine: a.refine,
        ..Default::default()
    };
    let p = ecv_pose(&hs, &ht, &params).with_context(|| {
        format!(
            "posing {} against {}",
            a.source.display(),
            a.target.display()
        )
    })?;
    if let Some((j, c)) = &paths {
        let name = marr::io::pose::view_name(&a.source);
        let (tj, tc) = (
            marr::io::pose::pose_json(&p.target_from_source),
            marr::io::pose::pose_conf(&p.target_from_source, &name),
        );
        write_sibling_files(&[(j, tj.as_bytes()), (c, tc.as_bytes())], a.force)?;
    }
    if a.json {
        let mut v = serde_json::to_value(&p)?;
        v["source"] = a.source.display().to_string().into();
        v["target"] = a.target.display().to_string().into();
        v["source_color"] = cs.into();
        v["target_color"] = ct.into();
        v["timings"]["hierarchies_s"] = hierarchy_s.into();
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    outln!("target_from_source (p_target = M p_source, metres):");
    let m = marr::io::pose::pose_matrix(&p.target_from_source);
    for r in &m {
        outln!(
            "  [{:>12.8} {:>12.8} {:>12.8} {:>12.8}]",
            r[0],
            r[1],
            r[2],
            r[3]
        );
    }
    outln!(
        "texlets {} / {}; {} descriptor matches, {} agree with the pose (within {:.1} mm); \
         {} of {} source texlets validated (within {:.1} mm and {:.0} deg: {:.0} %); {} RANSAC \
         hypotheses; ICP refinement {}",
        p.texlets[0],
        p.texlets[1],
        p.matches,
        p.inliers,
        p.inlier_distance_m * 1e3,
        p.validated_texlets,
        p.validation_texlets,
        p.validation_distance_m * 1e3,
        params.validation_normal_deg,
        100.0 * p.validation,
        p.iterations,
        if p.refined { "kept" } else { "not kept" }
    );
    outln!(
        "colour: source {cs}, target {ct}; seconds: hierarchies {hierarchy_s:.2}, descriptors \
         {:.2}, matching {:.2}, RANSAC {:.2}, ICP {:.2}",
        p.timings.describe_s,
        p.timings.match_s,
        p.timings.ransac_s,
        p.timings.refine_s
    );
    Ok(())
}

/// `index.html`: the counts, the pictures and one 3D view of the levels, each PLY written
/// read back as a layer (texlets and edges shown, surflings toggled on by the user).
fn write_ecv_page(
    set: &OutputDir,
    a: &EcvArgs,
    out: &marr::pipelines::ecv::EcvOutputs,
) -> Result<()> {
    use marr::render::report_page::ReportPicture;
    use marr::render::viewer::{Coloring, Layer, ViewFrame, ViewerScene};
    let mut scene = ViewerScene::new("ECV hierarchy", ViewFrame::Optical);
    // (file, shown at first, the id field coloured by label at first): texlets by their
    // normals (their mean colours are often near grey), surflings by surface, edges by
    // contour.
    let mut plys: Vec<(&str, &[u8], bool, Option<&str>)> =
        vec![("texlets.ply", &out.texlets_ply, true, None)];
    if let Some(b) = &out.surflings_ply {
        plys.push(("surflings.ply", b, false, Some("surface")));
    }
    plys.push(("edges.ply", &out.edges_ply, true, Some("contour")));
    for (name, bytes, shown, id_field) in plys {
        let doc = marr::io::read_bytes(bytes, Path::new(name), &Default::default())
            .with_context(|| format!("reading back {name}"))?;
        let marr::io::Geometry::Cloud(c) = &doc.geometry else {
            continue;
        };
        let mut layer = Layer::from_cloud(name, c);
        let ids = id_field.and_then(|f| c.scalars.iter().find(|s| s.name == f));
        if let Some(ids) = ids {
            // Ids are counts from 0; a negative one (none) gets label 0.
            let labels: Vec<u32> = ids
                .values
                .iter()
                .map(|&v| if v >= 0.0 { v as u32 + 1 } else { 0 })
                .collect();
            let by_id = Coloring::labels(&ids.name, &labels);
            layer.colorings.retain(|k| k.name != by_id.name);
            layer = layer.with_default_coloring(by_id);
        } else if let Some(n) = &c.normals {
            let by_normal = Coloring::normals(n);
            layer.colorings.retain(|k| k.name != by_normal.name);
            layer = layer.with_default_coloring(by_normal);
        }
        scene.push(if shown { layer } else { layer.hidden() });
        scene.link(name, name);
    }
    let c = out.report.counts;
    let mut facts = vec![
        (
            "frame".to_string(),
            format!(
                "{} x {} {}, colour: {}",
                out.report.width, out.report.height, out.report.sensor, out.report.color
            ),
        ),
        ("3D texlets".into(), c.texlets.to_string()),
    ];
    if let Some(s) = c.surflings {
        facts.push(("surflings".into(), s.to_string()));
    }
    if let Some(s) = c.surfaces {
        facts.push(("surfaces".into(), s.to_string()));
    }
    facts.push((
        "edge primitives / contours".into(),
        format!("{} / {}", c.edge_primitives, c.contours),
    ));
    let pictures = out
        .pictures
        .iter()
        .map(|p| ReportPicture {
            file: p.file.clone(),
            caption: p.file.trim_end_matches(".png").replace('_', " "),
        })
        .collect();
    let files = output_files(out.report.level)
        .into_iter()
        .filter(|f| !f.ends_with(".png"))
        .map(String::from)
        .collect();
    super::page::write_page(
        set,
        &super::page::Page {
            title: format!(
                "marr ecv {}",
                a.frame.file_name().map_or_else(
                    || a.frame.display().to_string(),
                    |n| n.to_string_lossy().into()
                )
            ),
            facts,
            pictures,
            heading: "Texlets, surflings and edge primitives (sensor frame)".into(),
            scene: &scene,
            files,
        },
    )
}
