//! `marr ecv` and `marr bench ecv`: read an RGB-D frame, call the ECV pipeline, write its
//! outputs into one directory (all or none). Exit codes: 0 done, 2 errors.

use crate::args::{EcvLevelArg, InputArgs};
use anyhow::{Context, Result};
use marr::ecv::EcvLevel;
use marr::io::output::{write_file, OutputDir};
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
    let names = output_files(lvl);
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
        rows.push(serde_json::json!({
            "frame": depth.display().to_string(),
            "width": f.image.width,
            "height": f.image.height,
            "texlets_s": tex,
            "texlets_hz": 1.0 / tex,
            "hierarchy_s": all,
            "counts": counts,
        }));
    }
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
    Ok(())
}
