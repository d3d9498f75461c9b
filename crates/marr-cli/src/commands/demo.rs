//! `marr demo`: the main job on built-in data, written to a directory.

use anyhow::{bail, Context, Result};
use marr::io::{self, Document, Encoding, Geometry, WriteOptions};
use marr::pipelines::demo::{run_demo, DemoParams};
use std::path::Path;

/// Runs the demo and writes pictures, PLY/PCD, JSON and `index.html` into `out`.
pub fn run(out: &Path, force: bool, json: bool) -> Result<()> {
    if out.exists() && !out.is_dir() {
        bail!("{}: exists and is not a directory", out.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let files = ["index.html", "summary.json", "scene.pcd", "curvature.ply"];
    if !force {
        for f in files {
            if out.join(f).exists() {
                bail!(
                    "{}: exists; refusing to overwrite (pass --force)",
                    out.join(f).display()
                );
            }
        }
    }
    let stage = crate::progress::Stage::start("simulating and analysing the demo scene", json);
    let result = run_demo(&DemoParams::default())?;
    stage.finish();
    for p in &result.pictures {
        marr::render::save_png(&p.image, &out.join(&p.file), force).map_err(anyhow::Error::msg)?;
    }
    let wo = WriteOptions {
        overwrite: force,
        ..Default::default()
    };
    let scan = Document::new(Geometry::Range(result.scan.clone()));
    io::write_path(
        &scan,
        &out.join("scene.pcd"),
        &WriteOptions {
            encoding: Encoding::BinaryLittleEndian,
            ..wo.clone()
        },
    )?;
    io::write_path(
        &Document::new(Geometry::Cloud(result.cloud.clone())),
        &out.join("curvature.ply"),
        &wo,
    )?;
    let summary = serde_json::to_string_pretty(&result.report)?;
    std::fs::write(out.join("summary.json"), &summary)?;
    std::fs::write(out.join("index.html"), &result.html)?;
    if json {
        println!("{summary}");
        return Ok(());
    }
    let r = &result.report;
    println!(
        "marr demo: {} x {} simulated range image, {} valid pixels, noise {:.2} mm (seed {})",
        r.width,
        r.height,
        r.valid_pixels,
        r.noise_sigma_m * 1e3,
        r.seed
    );
    println!(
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
        println!(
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
        println!("  {stage}: {s:.3} s");
    }
    println!("wrote {}/index.html (open it in a browser), summary.json, scene.pcd, curvature.ply and {} pictures", out.display(), result.pictures.len());
    Ok(())
}
