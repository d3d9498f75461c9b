//! Subcommand implementations: read, call a `marr` pipeline, write, report.

use crate::args::{Cli, Command, EncodingArg, InputArgs, OutputArgs};
use crate::progress::{Progress, Stage};
use anyhow::{bail, Context, Result};
use marr::io::{self, Document, Encoding, ReadOptions, WriteOptions};
use std::path::Path;

mod batch;
mod bench;
mod bench_batch;
mod bench_classify;
pub(crate) mod bench_global;
pub(crate) mod bench_icp;
pub(crate) mod bench_recognize;
pub(crate) mod bench_segment_cloud;
pub(crate) mod bench_triangulate;
mod cad;
mod classify;
mod demo;
mod ecv;
mod features;
mod grasps;
mod page;
mod recognize;
pub(crate) mod register;
mod view;

/// Runs one parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Info { file, json, input } => info(&file, json, &input),
        Command::View(a) => view::run(&a).map_err(exit2),
        Command::Convert {
            input_file,
            output,
            out_unit,
            json,
            input,
            output_args,
        } => convert(
            &input_file,
            &output,
            out_unit.unit(),
            json,
            &input,
            &output_args,
        ),
        Command::Normals {
            input_file,
            output,
            k,
            radius,
            robust,
            viewpoint,
            json,
            input,
            output_args,
        } => features::normals(
            &input_file,
            &output,
            k,
            radius,
            robust,
            viewpoint,
            json,
            &input,
            &output_args,
        ),
        Command::Curvature {
            input_file,
            output,
            estimator,
            smooth,
            k,
            planar_threshold,
            no_pictures,
            json,
            input,
            output_args,
        } => features::curvature(
            &input_file,
            &output,
            estimator,
            smooth,
            k,
            planar_threshold,
            !no_pictures,
            json,
            &input,
            &output_args,
        ),
        Command::Downsample {
            input_file,
            output,
            voxel,
            json,
            input,
            output_args,
        } => features::downsample(&input_file, &output, voxel, json, &input, &output_args),
        Command::Bench {
            what: crate::args::BenchWhat::Recognize,
            no_peer,
            python,
            json,
            data,
            objects,
            views,
            queries,
            unknown,
            seed,
            out,
            renderer,
            ..
        } => bench_recognize::run(&bench_recognize::BenchRecognizeArgs {
            objects,
            views,
            queries,
            unknown,
            seed,
            peers: !no_peer,
            python,
            data,
            out,
            json,
            renderer,
        }),
        Command::Bench {
            what: crate::args::BenchWhat::Icp,
            repeat,
            no_peer,
            python,
            json,
            data,
            ..
        } => bench::icp(&data, repeat, !no_peer, &python, json),
        Command::Bench {
            what: crate::args::BenchWhat::SegmentCloud,
            repeat,
            no_peer,
            python,
            json,
            ..
        } => bench::segment_cloud(repeat, !no_peer, &python, json),
        Command::Bench {
            what: crate::args::BenchWhat::Global,
            repeat,
            no_peer,
            python,
            json,
            data,
            ..
        } => bench::global(&data, repeat, !no_peer, &python, json),
        Command::Bench {
            what: crate::args::BenchWhat::Batch,
            files,
            json,
            ..
        } => bench_batch::run(files, json),
        Command::Bench {
            what: crate::args::BenchWhat::Classify,
            objects,
            views,
            queries,
            seed,
            data,
            out,
            json,
            ..
        } => bench_classify::run(&bench_classify::BenchClassifyArgs {
            objects,
            views,
            queries,
            seed,
            data,
            out,
            json,
        }),
        Command::Bench {
            what: crate::args::BenchWhat::Triangulate,
            tolerance,
            repeat,
            no_peer,
            python,
            json,
            data,
            ..
        } => bench_triangulate::run(&data, tolerance, repeat, !no_peer, &python, json),
        Command::Bench {
            what: crate::args::BenchWhat::Ecv,
            repeat,
            data,
            json,
            ..
        } => ecv::bench(&data, repeat, json),
        Command::Bench {
            what,
            points,
            k,
            repeat,
            no_peer,
            python,
            json,
            ..
        } => bench::run(what, points, k, repeat, !no_peer, &python, json),
        Command::Register {
            source,
            target,
            method,
            init,
            global,
            voxel,
            max_distance,
            iterations,
            normal_angle,
            normal_angle_final,
            aligned,
            pose_out,
            report,
            json,
            input,
            output_args,
        } => register::run(&register::RegisterArgs {
            source,
            target,
            method,
            init,
            global,
            voxel,
            max_distance,
            iterations,
            normal_angle,
            normal_angle_final,
            aligned,
            pose_out,
            report,
            json,
            input,
            output_args,
        }),
        Command::EvalSeg {
            gt,
            seg,
            tolerance,
            range,
            min_region_px,
            gt_as_labels,
            sweep,
            force,
            json,
        } => register::eval_seg(
            &gt,
            &seg,
            tolerance,
            range.as_deref(),
            min_region_px,
            gt_as_labels,
            sweep.as_deref(),
            force,
            json,
        ),
        Command::FitSurface {
            input_file,
            tolerance,
            noise_sigma,
            no_noise_test,
            out,
            force,
            json,
            input,
        } => features::fit_surface(
            &input_file,
            &features::FitArgs {
                tolerance,
                noise_sigma,
                noise_test: !no_noise_test,
            },
            &out,
            force,
            json,
            &input,
        ),
        Command::Segment {
            range_image,
            out,
            params,
            tau,
            force,
            json,
            input,
        } => register::segment(range_image, out, params, tau, force, json, &input),
        Command::Merge {
            views,
            poses,
            out,
            force,
            json,
            gauge,
            report,
            input,
        } => register::merge(&register::MergeArgs {
            views: &views,
            poses: poses.as_deref(),
            out: &out,
            force,
            json,
            gauge,
            report: report.as_deref(),
            input: &input,
        }),
        Command::Triangulate {
            input_file,
            tolerance,
            out,
            smooth,
            force,
            json,
            input,
        } => features::triangulate(&input_file, tolerance, &out, smooth, force, json, &input),
        Command::EstimateTau {
            image,
            shape,
            json,
            input,
        } => register::estimate_tau(&image, shape, json, &input),
        Command::Demo { out, force, json } => demo::run(&out, force, json),
        Command::Ecv {
            frame,
            color,
            out,
            level,
            force,
            json,
            input,
        } => ecv::ecv(&ecv::EcvArgs {
            frame,
            color,
            out,
            level,
            force,
            json,
            input,
        }),
        Command::Grasps {
            frame,
            color,
            out,
            gripper,
            max_width,
            force,
            json,
            input,
        } => grasps::grasps(&grasps::GraspsArgs {
            frame,
            color,
            out,
            gripper,
            max_width,
            force,
            json,
            input,
        }),
        Command::EcvPose {
            source,
            target,
            source_color,
            target_color,
            no_refine,
            pose_out,
            force,
            json,
            input,
        } => ecv::ecv_pose(&ecv::EcvPoseArgs {
            source,
            target,
            source_color,
            target_color,
            refine: !no_refine,
            pose_out,
            force,
            json,
            input,
        }),
        Command::Represent {
            model,
            egi,
            egi_per_part,
            gc,
            edges,
            decompose,
            out,
            force,
            json,
            unit,
        } => cad::represent(
            &model,
            egi,
            egi_per_part,
            gc,
            edges,
            decompose,
            &out,
            force,
            json,
            unit,
        ),
        Command::Db { action, db, json } => cad::db(action, &db, json),
        Command::Recognize(a) => recognize::recognize(&a),
        Command::Classify(a) => classify::classify(&a),
        Command::Batch(a) => batch::run(&a),
        Command::Scan {
            model,
            sensor,
            pose,
            size,
            spacing,
            noise,
            sigma,
            seed,
            out,
            force,
            json,
            unit,
            labels_from,
        } => cad::scan(&cad::ScanArgs {
            labels_from,
            model,
            sensor,
            pose,
            size,
            spacing,
            noise,
            sigma,
            seed,
            out,
            force,
            json,
            unit,
        }),
    }
}

/// Read options from the shared input flags.
pub fn read_options(input: &InputArgs) -> Result<ReadOptions> {
    let mut o = ReadOptions {
        unit: input.unit.map(|u| u.unit()),
        ..Default::default()
    };
    if let Some(p) = input.depth_preset {
        o.depth_units_per_m = match p {
            crate::args::DepthPreset::Redwood => 1000.0,
            crate::args::DepthPreset::Tum => 5000.0,
            crate::args::DepthPreset::Sun => 1000.0,
        };
        if p == crate::args::DepthPreset::Sun {
            o.depth_encoding = io::DepthEncoding::SunBitRotated;
        }
    }
    if let Some(s) = input.depth_scale {
        if !(s.is_finite() && s > 0.0) {
            bail!("--depth-scale must be a positive number of stored units per metre, got {s}");
        }
        o.depth_units_per_m = s;
    }
    if let Some(path) = &input.intrinsics {
        let cam = io::depth::read_intrinsics_json(path)?;
        o.intrinsics = Some(cam.intrinsics);
        o.intrinsics_size = Some((cam.width, cam.height));
    }
    Ok(o)
}

/// Write options from the shared output flags.
pub fn write_options(out: &OutputArgs) -> WriteOptions {
    WriteOptions {
        encoding: match out.encoding {
            EncodingArg::Ascii => Encoding::Ascii,
            EncodingArg::Binary => Encoding::BinaryLittleEndian,
            EncodingArg::BinaryBe => Encoding::BinaryBigEndian,
            EncodingArg::Compressed => Encoding::BinaryCompressed,
        },
        overwrite: out.force,
        ..Default::default()
    }
}

/// Reads an input with a spinner.
pub fn read_input(path: &Path, input: &InputArgs, quiet: bool) -> Result<Document> {
    let opts = read_options(input)?;
    let stage = Stage::start(&format!("reading {}", path.display()), quiet);
    let doc = io::read_path(path, &opts)?;
    stage.finish();
    warn_dropped(path, &doc);
    Ok(doc)
}

/// Says on stderr what the reader dropped or repaired to read `path` ([`io::Meta`]'s
/// `warnings`: degenerate OBJ faces, dangling normal indices, surplus ASCII PLY values).
pub fn warn_dropped(path: &Path, doc: &Document) {
    for w in &doc.meta.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
}

/// Checks an output file before any work, by marr's one rule
/// ([`marr::io::output::check_output_file`]): its directory must exist (marr does not create
/// it), it must not be a directory, and an existing file or link is replaced only with
/// `force` (a link itself, never its target).
pub fn check_output(path: &Path, force: bool) -> Result<()> {
    io::output::check_output_file(path, force)?;
    Ok(())
}

/// Points per chunk when a large cloud is read in chunks (`marr info`, `marr downsample`):
/// about 12-50 MB of records.
pub const CHUNK_POINTS: usize = 1 << 20;

/// The chunked reader of `path` when it is a plain binary PLY cloud of at least one point
/// ([`io::ply::VertexChunks`]: one `vertex` element of scalars and the size its header
/// declares), else `None` (read the file whole).
pub fn chunked_input(path: &Path, input: &InputArgs) -> Result<Option<io::ply::VertexChunks>> {
    let opts = read_options(input)?;
    Ok(io::ply::VertexChunks::open(path, &opts)?.filter(|c| !c.is_empty()))
}

/// `marr info` of a chunked cloud (memory: one chunk), with a progress bar.
fn info_chunked(
    file: &Path,
    mut chunks: io::ply::VertexChunks,
    quiet: bool,
) -> Result<Option<marr::pipelines::info::InfoReport>> {
    let bar = Progress::start(&format!("reading {}", file.display()), chunks.len(), quiet);
    let mut acc = marr::pipelines::info::ChunkedInfo::default();
    while let Some(doc) = chunks.next_chunk(CHUNK_POINTS)? {
        if let io::Geometry::Cloud(c) = &doc.geometry {
            bar.inc(c.len() as u64);
        }
        acc.add(&doc);
    }
    bar.finish();
    Ok(acc.finish())
}

fn info(file: &Path, json: bool, input: &InputArgs) -> Result<()> {
    let chunked = match chunked_input(file, input)? {
        Some(chunks) => info_chunked(file, chunks, json)?,
        None => None,
    };
    let r = match chunked {
        Some(r) => r,
        None => marr::pipelines::info::describe(&read_input(file, input, json)?),
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    outln!("file:       {}", file.display());
    outln!(
        "format:     {}{}",
        r.format,
        r.encoding
            .as_ref()
            .map(|e| format!(" ({e})"))
            .unwrap_or_default()
    );
    outln!("holds:      {}", r.kind.replace('_', " "));
    match (r.width, r.height) {
        (Some(w), Some(h)) => outln!(
            "grid:       {w} x {h} (organised), {} valid pixels, {:.1}% without return",
            r.points,
            100.0 * r.invalid_fraction.unwrap_or(0.0)
        ),
        _ => outln!("points:     {} (unorganised)", r.points),
    }
    if let Some(f) = r.faces {
        outln!("faces:      {f}");
    }
    if let Some(w) = &r.watertight {
        outln!(
            "watertight: {} ({} boundary, {} non-manifold, {} flipped edges; {} degenerate faces)",
            if w.watertight { "yes" } else { "no" },
            w.boundary_edges,
            w.non_manifold_edges,
            w.inconsistent_edges,
            w.degenerate_faces
        );
    }
    outln!("fields:     {}", r.fields.join(" "));
    if let Some(s) = &r.sensor {
        let p: Vec<String> = s.parameters.iter().map(|v| format!("{v}")).collect();
        outln!(
            "sensor:     {} {}{}",
            s.model,
            p.join(" "),
            s.description
                .as_ref()
                .map(|d| format!(" [{}]", d.lines().next().unwrap_or("")))
                .unwrap_or_default()
        );
    }
    match &r.bounding_box {
        Some(b) => outln!(
            "bbox (m):   min ({:.6}, {:.6}, {:.6}) max ({:.6}, {:.6}, {:.6}) extent ({:.6}, {:.6}, {:.6})",
            b.min[0], b.min[1], b.min[2], b.max[0], b.max[1], b.max[2], b.extent[0], b.extent[1], b.extent[2]
        ),
        None => outln!("bbox (m):   none (no finite point)"),
    }
    outln!("unit:       {} (as read; marr works in metres)", r.unit);
    if r.non_finite_points > 0 {
        outln!(
            "non-finite: {} points with NaN/inf coordinates",
            r.non_finite_points
        );
    }
    for c in r.comments.iter().take(5) {
        outln!("comment:    {c}");
    }
    if !r.obj_info.is_empty() {
        outln!("obj_info:   {} lines", r.obj_info.len());
    }
    Ok(())
}

fn convert(
    input_path: &Path,
    output: &Path,
    out_unit: io::LengthUnit,
    json: bool,
    input: &InputArgs,
    out: &OutputArgs,
) -> Result<()> {
    check_output(output, out.force)?;
    let mut doc = read_input(input_path, input, json)?;
    doc.geometry.scale(1.0 / out_unit.metres());
    doc.meta.unit = Some(out_unit);
    let stage = Stage::start(&format!("writing {}", output.display()), json);
    io::write_path(&doc, output, &write_options(out))
        .with_context(|| format!("converting {}", input_path.display()))?;
    let secs = stage.finish();
    let d = marr::pipelines::info::describe(&doc);
    if json {
        let format = io::Format::from_extension(output).map(io::Format::name);
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "input": input_path.display().to_string(),
                "output": output.display().to_string(),
                "format": format,
                "kind": doc.geometry.kind(),
                "points": d.points,
                "faces": d.faces,
                "unit": out_unit.name(),
                "seconds": secs,
            }))?
        );
    } else {
        eprintln!(
            "wrote {} ({} {}) in {secs:.2} s",
            output.display(),
            d.points,
            doc.geometry.kind().replace('_', " ")
        );
    }
    Ok(())
}

/// An error that ends the process with a given exit code (its message, if any, is printed
/// to stderr): `marr recognize` exits 1 when nothing is recognised and 2 on errors.
#[derive(Debug)]
pub struct Exit {
    /// The exit code.
    pub code: u8,
    /// What to print (may be empty).
    pub message: String,
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// The error and its causes joined by ": ", leaving out a cause whose text the message
/// already holds (typed errors print their source in their own message, so anyhow's `{:#}`
/// would say "No such file or directory" twice).
/// Errors of the commands whose errors end with exit code 2 (`recognize`, `ecv`), a broken
/// pipe and an [`Exit`] left as they are.
pub(crate) fn exit2(e: anyhow::Error) -> anyhow::Error {
    let pipe = e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    });
    if pipe || e.downcast_ref::<Exit>().is_some() {
        e
    } else {
        anyhow::anyhow!(Exit {
            code: 2,
            message: format!("error: {}", chain(&e)),
        })
    }
}

pub fn chain(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if msg.contains(&text) {
            continue;
        }
        if !msg.is_empty() {
            msg.push_str(": ");
        }
        msg.push_str(&text);
    }
    msg
}
