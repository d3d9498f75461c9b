//! `marr demo`: the main job on built-in data, written to a directory.

use anyhow::Result;
use marr::io::{self, Document, Encoding, Geometry, WriteOptions};
use marr::pipelines::demo::{run_demo, DemoParams};
use std::path::Path;

/// Runs the demo and writes pictures, PLY/PCD, JSON and `index.html` into `out`.
pub fn run(out: &Path, force: bool, json: bool) -> Result<()> {
    // Every file the demo may write, checked before the work; all are written into a
    // staging directory that replaces `out` whole at the end.
    let pictures = marr::pipelines::demo::PICTURE_FILES
        .iter()
        .chain(marr::pipelines::cad_demo::PICTURE_FILES.iter())
        .chain(marr::pipelines::rgbd_demo::PICTURE_FILES.iter());
    let view_names = marr::pipelines::view::ViewFiles::names(&marr::pipelines::demo::DEMO_VIEW_IDS);
    let files: Vec<&str> = [
        "index.html",
        "summary.json",
        "scene.pcd",
        "curvature.ply",
        "models.sqlite",
        "models.sqlite-wal",
        "models.sqlite-shm",
        "models.sqlite-journal",
        "clutter.pcd",
    ]
    .into_iter()
    .chain(pictures.copied())
    .chain(view_names.iter().map(String::as_str))
    .collect();
    let set = io::output::OutputDir::begin(out, &files, force)?;
    let stage = crate::progress::Stage::start("simulating and analysing the demo scene", json);
    let result = run_demo(&DemoParams::default())?;
    stage.finish();
    let db = set.path("models.sqlite");
    let stage =
        crate::progress::Stage::start("building the model database and the cluttered scan", json);
    let cad = marr::pipelines::cad_demo::run_cad_demo(&db, &Default::default())?;
    stage.finish();
    for p in &cad.pictures {
        marr::render::save_png(&p.image, &set.path(&p.file), false).map_err(anyhow::Error::msg)?;
    }
    io::write_path(
        &Document::new(Geometry::Range(cad.scan.clone())),
        &set.path("clutter.pcd"),
        &WriteOptions {
            overwrite: false,
            ..Default::default()
        },
    )?;
    let stage =
        crate::progress::Stage::start("aligning two simulated views with no initial guess", json);
    let reg = marr::pipelines::register_demo::run_register_demo(&Default::default())?;
    stage.finish();
    let stage = crate::progress::Stage::start(
        "RGB-D: the ECV hierarchy of a textured room and the pose between two views",
        json,
    );
    let rgbd = marr::pipelines::rgbd_demo::run_rgbd_demo(&Default::default())
        .map_err(anyhow::Error::msg)?;
    stage.finish();
    for p in &rgbd.pictures {
        marr::render::save_png(&p.image, &set.path(&p.file), false).map_err(anyhow::Error::msg)?;
    }
    let views = marr::pipelines::demo::demo_views(&result, Some(&cad), Some(&reg));
    let scenes: Vec<(&str, &marr::render::viewer::ViewerScene)> =
        views.iter().map(|v| (v.id, &v.scene)).collect();
    let view_files = marr::pipelines::view::view_files(&scenes)?;
    for (name, bytes) in &view_files.files {
        std::fs::write(set.path(name), bytes)?;
    }
    let fragments: Vec<(String, String)> = views
        .iter()
        .zip(&view_files.fragments)
        .map(|(v, f)| (v.heading.clone(), f.clone()))
        .collect();
    let html = marr::pipelines::demo::demo_html(
        &result.report,
        &result.pictures,
        &fragments,
        Some(&cad),
        Some(&reg),
        Some(&rgbd),
    );
    for p in &result.pictures {
        marr::render::save_png(&p.image, &set.path(&p.file), false).map_err(anyhow::Error::msg)?;
    }
    let wo = WriteOptions {
        overwrite: false,
        ..Default::default()
    };
    let scan = Document::new(Geometry::Range(result.scan.clone()));
    io::write_path(
        &scan,
        &set.path("scene.pcd"),
        &WriteOptions {
            encoding: Encoding::BinaryLittleEndian,
            ..wo.clone()
        },
    )?;
    io::write_path(
        &Document::new(Geometry::Cloud(result.cloud.clone())),
        &set.path("curvature.ply"),
        &wo,
    )?;
    let summary = serde_json::to_string_pretty(&serde_json::json!({
        "analytic": &result.report,
        "cad": &cad.report,
        "registration": &reg,
        "rgbd": &rgbd.report,
    }))?;
    std::fs::write(set.path("summary.json"), &summary)?;
    std::fs::write(set.path("index.html"), &html)?;
    set.commit()?;
    if json {
        outln!("{summary}");
        return Ok(());
    }
    let r = &result.report;
    outln!(
        "marr demo: {} x {} simulated range image, {} valid pixels, noise {:.2} mm (seed {})",
        r.width,
        r.height,
        r.valid_pixels,
        r.noise_sigma_m * 1e3,
        r.seed
    );
    outln!(
        "{:<9} {:>7} {:>12} {:>17} {:>10} {:>10} {:>14} {:>8}",
        "patch",
        "pixels",
        "normal err°",
        "true k1/k2 (1/m)",
        "|k1 err|",
        "|k2 err|",
        "HK truth",
        "HK ok"
    );
    for p in &r.patches {
        outln!(
            "{:<9} {:>7} {:>12.3} {:>8.2}/{:<8.2} {:>10.4} {:>10.4} {:>14} {:>7.1}%",
            p.patch,
            p.pixels,
            p.normal_error_median_deg,
            p.k_true_median[0],
            p.k_true_median[1],
            p.k1_error_median,
            p.k2_error_median,
            p.hk_expected,
            100.0 * p.hk_accuracy
        );
    }
    for (stage, s) in &r.timings {
        outln!("  {stage}: {s:.3} s");
    }
    let c = &cad.report;
    outln!(
        "CAD: {} parts in {}; cluttered scan of {} copies, {} valid pixels; normals {:.2} deg median; segmentation {} regions, {}/{} ground-truth surfaces correctly detected at T = 0.8",
        c.database.len(), db.display(), c.placed.len(), c.valid_pixels, c.normal_error_median_deg,
        c.segmented_regions, c.correctly_detected, c.gt_regions
    );
    for (stage, s) in &c.timings {
        outln!("  {stage}: {s:.3} s");
    }
    outln!(
        "registration: two views of the {} {:.0} deg apart, no initial guess: RANSAC {:.2} deg / {:.2} mm, after ICP {:.3} deg / {:.3} mm off the truth ({:.2} s)",
        reg.part,
        reg.view_separation_deg,
        reg.coarse_error_deg_mm.0,
        reg.coarse_error_deg_mm.1,
        reg.final_error_deg_mm.0,
        reg.final_error_deg_mm.1,
        reg.seconds
    );
    let g = &rgbd.report;
    outln!(
        "RGB-D (seed 004): textured room, {} texlets, {} surflings, {} surfaces, {} edge primitives in {:.2} s; two views {:.1} deg / {:.0} mm apart posed from texlet descriptors with no initial guess: {:.3} deg / {:.2} mm off the truth ({:.2} s)",
        g.counts.texlets,
        g.counts.surflings.unwrap_or(0),
        g.counts.surfaces.unwrap_or(0),
        g.counts.edge_primitives,
        g.timings.total_s,
        g.views_apart_deg_mm.0,
        g.views_apart_deg_mm.1,
        g.pose_error_deg_mm.0,
        g.pose_error_deg_mm.1,
        g.pose_seconds
    );
    outln!(
        "wrote {}/index.html (open it in a browser), summary.json, scene.pcd, clutter.pcd, curvature.ply, models.sqlite and {} pictures",
        out.display(),
        result.pictures.len() + cad.pictures.len() + rgbd.pictures.len()
    );
    Ok(())
}
