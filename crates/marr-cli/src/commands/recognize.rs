//! `marr recognize`: read the view, call the recognition pipeline, print and write the
//! answer. Exit codes: 0 recognised, 1 nothing recognised, 2 errors.

use crate::args::{ClutterArg, CoarseArg, InputArgs, RecognizeArgs};
use crate::commands::Exit;
use crate::progress::Stage;
use anyhow::{anyhow, Context, Result};
use marr::io::output::{write_file, OutputDir};
use marr::pipelines::recognize::{
    open_recognizer, query_view, recognition_picture, recognize_image, ClutterMode, ObjectReport,
    QueryView, RecognizeOptions, RecognizeReport,
};
use std::path::Path;

/// Reads the query and makes it a range view ([`query_view`]: organised data as is, a
/// sensor model recovered from the points where there is none, Cyberware grids turned and
/// resampled, clouds projected).
fn read_query(path: &Path, input: &InputArgs) -> Result<QueryView> {
    let doc = marr::io::read_path(path, &crate::commands::read_options(input)?)
        .with_context(|| format!("reading {}", path.display()))?;
    query_view(doc.geometry).with_context(|| format!("{}: as a query", path.display()))
}

fn describe(o: &ObjectReport, top: usize) -> String {
    let mut s = match (&o.object, o.sensor_from_model) {
        (Some(name), Some(p)) => {
            let t = p.translation.vector;
            let (axis, angle) = p
                .rotation
                .axis_angle()
                .map(|(a, g)| (a.into_inner(), g))
                .unwrap_or((marr::geom::Vector3::z(), 0.0));
            format!(
                "recognised {name} (score {:.3}) at ({:.1}, {:.1}, {:.1}) mm, rotated {:.1} deg about ({:.2}, {:.2}, {:.2})",
                o.score,
                t.x * 1e3,
                t.y * 1e3,
                t.z * 1e3,
                angle.to_degrees(),
                axis.x,
                axis.y,
                axis.z
            )
        }
        _ => format!(
            "not recognised: {}",
            o.rejection.clone().unwrap_or_else(|| "no candidate".into())
        ),
    };
    let c: Vec<String> = o
        .candidates
        .iter()
        .take(top)
        .map(|c| format!("{} (view {}, {:.3})", c.object, c.view, c.score))
        .collect();
    if !c.is_empty() {
        s.push_str(&format!("\n  candidates: {}", c.join(", ")));
    }
    s.push_str(&format!(
        "\n  examined {} of {} views; {:.3} s (features {:.3}, retrieval {:.4}, verification {:.3})",
        o.examined_views,
        o.database_views,
        o.seconds.total,
        o.seconds.features,
        o.seconds.retrieval,
        o.seconds.verification
    ));
    s
}

/// Runs `marr recognize`.
pub fn recognize(a: &RecognizeArgs) -> Result<()> {
    run(a).map_err(crate::commands::exit2)
}

fn run(a: &RecognizeArgs) -> Result<()> {
    // The two outputs are checked before the work and put in place together.
    let set = a
        .out
        .as_deref()
        .map(|out| OutputDir::begin(out, &["recognized.png", "recognition.json"], a.force))
        .transpose()?;
    let QueryView {
        image: img,
        file_from_query,
        note,
    } = read_query(&a.range_image, &a.input)?;
    let stage = Stage::start("loading the view database", a.json);
    let t = std::time::Instant::now();
    let rec = open_recognizer(&a.db).with_context(|| format!("{}", a.db.display()))?;
    let load_s = t.elapsed().as_secs_f64();
    stage.finish();
    let mut opts = RecognizeOptions {
        clutter: match a.clutter {
            ClutterArg::Auto => ClutterMode::Auto,
            ClutterArg::On => ClutterMode::On,
            ClutterArg::Off => ClutterMode::Off,
        },
        ..Default::default()
    };
    opts.params.coarse = match a.coarse {
        CoarseArg::Patches => marr::recognize::CoarseMethod::Patches,
        CoarseArg::Egi => marr::recognize::CoarseMethod::Egi,
    };
    let stage = Stage::start("recognising", a.json);
    let mut report: RecognizeReport = recognize_image(&rec, &img, &opts)
        .with_context(|| format!("recognising {}", a.range_image.display()))?;
    stage.finish();
    report.best.seconds.load = load_s;
    report.best.candidates.truncate(a.top.max(1));
    if let Some(objs) = &mut report.objects {
        for o in objs.iter_mut() {
            o.candidates.truncate(a.top.max(1));
        }
    }
    // Poses in the input's frame for the user; the picture draws in the view's own.
    let in_file = report.in_input_frame(&file_from_query);
    let json = serde_json::to_string_pretty(&in_file)?;
    if let Some(set) = set {
        let pic = recognition_picture(&rec, &img, &report);
        let mut png = Vec::new();
        pic.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .context("encoding recognized.png")?;
        write_file(&set.path("recognized.png"), &png, false)?;
        write_file(&set.path("recognition.json"), json.as_bytes(), false)?;
        set.commit()?;
    }
    if a.json {
        outln!("{json}");
    } else {
        if let Some(n) = note {
            outln!("{}: {n}", a.range_image.display());
        }
        match &in_file.objects {
            Some(objs) => {
                outln!(
                    "{}: {} support plane(s) removed, {} object hypotheses",
                    a.range_image.display(),
                    in_file.support_planes.len(),
                    objs.len()
                );
                for (k, o) in objs.iter().enumerate() {
                    outln!("[{}] {} px: {}", k + 1, o.pixels, describe(o, a.top));
                }
            }
            None => outln!("{}", describe(&in_file.best, a.top)),
        }
        if let Some(out) = &a.out {
            outln!("wrote {}", out.join("recognized.png").display());
        }
    }
    let any = match &report.objects {
        Some(o) => o.iter().any(|o| o.object.is_some()),
        None => report.best.object.is_some(),
    };
    if !any {
        return Err(anyhow!(Exit {
            code: 1,
            message: String::new(),
        }));
    }
    Ok(())
}
