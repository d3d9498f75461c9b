//! `marr grasps`: read an RGB-D frame, call the grasp pipeline, write `grasps.json` and
//! `grasps.png` into one directory (both or none). Exit codes: 0 done (also when there is no
//! grasp: the JSON says why), 2 errors.

use crate::args::{GripperArg, InputArgs};
use anyhow::{Context, Result};
use marr::io::output::{write_file, OutputDir};
use marr::pipelines::grasps::{run_grasps, GraspsOptions, OUTPUT_FILES};
use marr::recognize::grasp::{GraspParams, GripperKind};
use std::path::PathBuf;

/// Arguments of `marr grasps`.
pub struct GraspsArgs {
    /// The frame.
    pub frame: PathBuf,
    /// Its colour image.
    pub color: Option<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// Gripper.
    pub gripper: GripperArg,
    /// Widest opening (metres).
    pub max_width: f64,
    /// Replace outputs.
    pub force: bool,
    /// Print JSON.
    pub json: bool,
    /// Reading flags.
    pub input: InputArgs,
}

/// Runs `marr grasps`.
pub fn grasps(a: &GraspsArgs) -> Result<()> {
    run(a).map_err(crate::commands::exit2)
}

fn run(a: &GraspsArgs) -> Result<()> {
    let grasp = GraspParams {
        gripper: match a.gripper {
            GripperArg::Parallel => GripperKind::Parallel,
            GripperArg::ThreeFinger => GripperKind::ThreeFinger,
        },
        max_width_m: a.max_width,
        ..Default::default()
    };
    grasp.validate().context("--max-width")?;
    let set = OutputDir::begin(&a.out, &OUTPUT_FILES, a.force)?;
    let t = std::time::Instant::now();
    let opts = crate::commands::read_options(&a.input)?;
    let frame = marr::io::rgbd::read_rgbd_frame(&a.frame, a.color.as_deref(), &opts)
        .with_context(|| format!("reading {}", a.frame.display()))?;
    let read_s = t.elapsed().as_secs_f64();
    let mut out = run_grasps(
        &frame.image,
        &GraspsOptions {
            grasp,
            ..Default::default()
        },
    )
    .with_context(|| format!("{}", a.frame.display()))?;
    out.json["timings"]["read_s"] = serde_json::json!(read_s);
    let text = serde_json::to_string_pretty(&out.json)?;
    write_file(&set.path("grasps.json"), text.as_bytes(), false)?;
    let mut png = Vec::new();
    out.picture
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding grasps.png")?;
    write_file(&set.path("grasps.png"), &png, false)?;
    set.commit()?;
    if a.json {
        outln!("{text}");
        return Ok(());
    }
    let g = &out.grasps;
    outln!(
        "{}: {} x {}, {} grasps ({} hypotheses: {} edge, {} surface, {} boundary, {} three-finger)",
        a.frame.display(),
        frame.image.width,
        frame.image.height,
        g.grasps.len(),
        g.diagnostics.edge_hypotheses
            + g.diagnostics.surface_hypotheses
            + g.diagnostics.boundary_hypotheses
            + g.diagnostics.three_finger_hypotheses,
        g.diagnostics.edge_hypotheses,
        g.diagnostics.surface_hypotheses,
        g.diagnostics.boundary_hypotheses,
        g.diagnostics.three_finger_hypotheses
    );
    if let Some(r) = &g.reason {
        outln!("  no grasp: {r}");
    }
    for (k, x) in g.grasps.iter().take(5).enumerate() {
        outln!(
            "  #{}: {:?}, width {:.1} mm, score {:.3} (stability {:.2}, clearance {:.2})",
            k + 1,
            x.grasp_type,
            x.width * 1e3,
            x.score,
            x.stability,
            x.clearance
        );
    }
    outln!(
        "  wrote {} files into {}",
        OUTPUT_FILES.len(),
        a.out.display()
    );
    Ok(())
}
