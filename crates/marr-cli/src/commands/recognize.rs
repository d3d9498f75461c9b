//! `marr recognize`: read the view, call the recognition pipeline, print and write the
//! answer. Exit codes: 0 recognised, 1 nothing recognised, 2 errors.

use crate::args::{ClutterArg, CoarseArg, InputArgs, RecognizeArgs};
use crate::commands::Exit;
use crate::progress::Stage;
use anyhow::{anyhow, Context, Result};
use marr::geom::{RangeImage, TriangleMesh};
use marr::io::output::{write_file, OutputDir};
use marr::pipelines::recognize::{
    open_recognizer_cached, query_view, recognition_picture, recognize_image, ClutterMode,
    ObjectReport, QueryView, RecognizeOptions, RecognizeReport,
};
use marr::recognize::Recognizer;
use marr::register::mesh_distance::MeshDistance;
use marr::render::label_color;
use marr::render::report_page::ReportPicture;
use marr::render::viewer::{Coloring, Layer, ViewFrame, ViewerScene};
use marr::render::ColorMap;
use std::path::Path;

fn file_name(p: &Path) -> String {
    p.file_name()
        .map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into())
}

/// The answers of a report: the single view's or each hypothesis'.
fn answers(report: &RecognizeReport) -> Vec<&ObjectReport> {
    match &report.objects {
        Some(objs) => objs.iter().collect(),
        None => vec![&report.best],
    }
}

/// The page's facts: per answer its object (or why none), score and pose (no timings: the
/// page is a function of the data, as the kill-loop tests compare).
fn recognition_facts(report: &RecognizeReport) -> Vec<(String, String)> {
    let many = report.objects.is_some();
    let mut facts = Vec::new();
    for (k, o) in answers(report).into_iter().enumerate() {
        let key = if many {
            format!("hypothesis {} ({} px)", k + 1, o.pixels)
        } else {
            "object".to_string()
        };
        let value = match (&o.object, o.sensor_from_model) {
            (Some(name), Some(p)) => {
                let t = p.translation.vector * 1e3;
                format!(
                    "{name}, score {:.3}, at ({:.1}, {:.1}, {:.1}) mm, rotated {:.1} deg",
                    o.score,
                    t.x,
                    t.y,
                    t.z,
                    p.rotation.angle().to_degrees()
                )
            }
            _ => format!(
                "none: {}",
                o.rejection.clone().unwrap_or_else(|| "no candidate".into())
            ),
        };
        facts.push((key, value));
    }
    let b = &report.best;
    facts.push((
        "views examined".into(),
        format!("{} of {}", b.examined_views, b.database_views),
    ));
    facts
}

/// The 3D view of an answer, in the query's sensor frame (metres): the query's points,
/// coloured by their distance to the nearest recognised model surface (or as read when
/// nothing was recognised), and each recognised model's mesh at its found pose.
fn recognition_scene(rec: &Recognizer, img: &RangeImage, report: &RecognizeReport) -> ViewerScene {
    let mut scene = ViewerScene::new("query and recognised models", ViewFrame::Optical);
    let cloud = img.to_cloud();
    let mut all = TriangleMesh::default();
    let mut models = Vec::new();
    for (k, o) in answers(report).into_iter().enumerate() {
        let (Some(name), Some(pose)) = (&o.object, o.sensor_from_model) else {
            continue;
        };
        let Some(obj) = rec.objects.iter().find(|x| &x.name == name) else {
            continue;
        };
        let mut mesh = obj.mesh.clone();
        for v in &mut mesh.vertices {
            *v = pose * *v;
        }
        let base = all.vertices.len() as u32;
        all.vertices.extend_from_slice(&mesh.vertices);
        all.faces.extend(
            mesh.faces
                .iter()
                .map(|f| [f[0] + base, f[1] + base, f[2] + base]),
        );
        let mut layer = Layer::from_mesh(&format!("{name} at its pose"), &mesh);
        // One colour per recognised model, and no per-face colourings of its own.
        layer.colorings.clear();
        models.push(layer.with_default_coloring(Coloring::uniform(
            "model",
            label_color(k as u32 + 1).0,
            name,
        )));
    }
    let mut query = Layer::from_cloud("query", &cloud);
    if let Some(target) = (!all.faces.is_empty())
        .then(|| MeshDistance::build(&all).ok())
        .flatten()
    {
        let d: Vec<f64> = cloud
            .points
            .iter()
            .map(|p| {
                target
                    .closest(p, f64::INFINITY)
                    .map_or(f64::NAN, |c| c.dist_sq.sqrt())
            })
            .collect();
        query = query.with_default_coloring(Coloring::scalar(
            "distance to the model",
            &d,
            ColorMap::Turbo,
            "m",
        ));
    }
    scene.push(query);
    for m in models {
        scene.push(m);
    }
    scene.link("recognition.json", "recognition.json");
    scene
}

/// Reads the query and makes it a range view ([`query_view`]: organised data as is, a
/// sensor model recovered from the points where there is none, Cyberware grids turned and
/// resampled, clouds projected).
fn read_query(path: &Path, input: &InputArgs) -> Result<QueryView> {
    let doc = marr::io::read_path(path, &crate::commands::read_options(input)?)
        .with_context(|| format!("reading {}", path.display()))?;
    crate::commands::warn_dropped(path, &doc);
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
        .map(|out| {
            let page = super::page::page_files();
            let names: Vec<&str> = ["recognized.png", "recognition.json"]
                .into_iter()
                .chain(page.iter().map(String::as_str))
                .collect();
            OutputDir::begin(out, &names, a.force)
        })
        .transpose()?;
    let QueryView {
        image: img,
        file_from_query,
        note,
    } = read_query(&a.range_image, &a.input)?;
    let stage = Stage::start("loading the view database", a.json);
    let t = std::time::Instant::now();
    let loaded = open_recognizer_cached(&a.db).with_context(|| format!("{}", a.db.display()))?;
    let load_s = t.elapsed().as_secs_f64();
    stage.finish();
    if let Some(why) = &loaded.note {
        eprintln!("note: {}: {why}", a.db.display());
    }
    let rec = loaded.recognizer;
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
        let scene = recognition_scene(&rec, &img, &report);
        super::page::write_page(
            &set,
            &super::page::Page {
                title: format!("marr recognize {}", file_name(&a.range_image)),
                facts: recognition_facts(&in_file),
                pictures: vec![ReportPicture {
                    file: "recognized.png".into(),
                    caption: "The query with the recognised models drawn at their poses".into(),
                }],
                heading: "The query and the recognised models at their poses".into(),
                scene: &scene,
                files: vec!["recognition.json".into()],
            },
        )?;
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
            outln!(
                "wrote {} and {} (open it in a browser)",
                out.join("recognized.png").display(),
                out.join("index.html").display()
            );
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
