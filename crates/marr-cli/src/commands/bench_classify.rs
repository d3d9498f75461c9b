//! `marr bench classify`: the learning curve of relation-histogram classification (seed 004
//! §5.2, the paper's Fig. 15(b)): accuracy on held-out views against the number of training
//! views per object, for single views and for three registered views combined.
//!
//! Objects: the built-in parts interleaved with the shared CAD meshes (as `marr bench
//! recognize`). Training views: marr's view sphere (224 x 224 pinhole, 3 bounding radii, no
//! noise), `--views` per object, of which the curve takes evenly spread subsets (every k-th
//! Fibonacci direction), each with half as many three-view triples, as `marr classify`
//! trains. Held-out queries: another camera (`random_view`: 320 x 320, 40 deg
//! field of view, 2.5-4 bounding radii, random direction and roll, 0.2 mm range noise); the
//! three-view queries add two more cameras 120 degrees apart about the object's vertical
//! axis, registered by their true poses. No peer library classifies from texlet relation
//! histograms (PCL's VFH needs its own training pipeline and Open3D has no classifier): the
//! table has no ratio column.

use anyhow::{bail, Context, Result};
use marr::geom::{Isometry3, RangeImage, UnitQuaternion, Vector3};
use marr::recognize::classify::{
    multi_view_histograms, object_training_views, view_histograms, view_texlets, ForestParams,
    RelationForest, TrainingView, ViewFeatureParams,
};
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Options of `marr bench classify`.
#[derive(Debug, Clone)]
pub struct BenchClassifyArgs {
    /// Objects.
    pub objects: usize,
    /// Training views per object (the largest point of the curve).
    pub views: usize,
    /// Held-out queries per object.
    pub queries: usize,
    /// Seed of the query views.
    pub seed: u64,
    /// Data folder.
    pub data: PathBuf,
    /// Output folder for learning_curve.png and classify.json.
    pub out: Option<PathBuf>,
    /// Print JSON.
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct Point {
    training_views_per_object: usize,
    single_view_accuracy: f64,
    three_view_accuracy: f64,
    oob_accuracy: f64,
    fit_seconds: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    objects: Vec<String>,
    queries_per_object: usize,
    curve: Vec<Point>,
    training_histograms_seconds: f64,
    query_histograms_seconds: f64,
    seconds_per_query: f64,
    relations: Vec<marr::recognize::classify::RelationImportance>,
    notes: Vec<String>,
}

/// Runs `marr bench classify`.
pub fn run(a: &BenchClassifyArgs) -> Result<()> {
    if a.objects < 2 || a.views == 0 || a.queries == 0 {
        bail!("--objects must be at least 2, --views and --queries positive");
    }
    let mut notes = Vec::new();
    let root = super::bench_recognize::data_root(&a.data);
    let sources = super::bench_recognize::catalog_sources(&root, &mut notes);
    let sources: Vec<_> = sources.into_iter().take(a.objects).collect();
    if sources.len() < 2 {
        bail!("fewer than 2 objects available under {}", root.display());
    }
    let fp = ViewFeatureParams::default();
    let quiet = a.json;
    let t0 = Instant::now();
    let mut names = Vec::new();
    // Per object, each view's texlets with its world_from_sensor (None: too few texlets).
    type ViewTexlets = Option<(Vec<marr::ecv::Texlet>, Isometry3<f64>)>;
    let mut training: Vec<Vec<ViewTexlets>> = Vec::new();
    let mut meshes = Vec::new();
    for (k, (name, spec, unit)) in sources.iter().enumerate() {
        if !quiet {
            eprint!(
                "\r[{}/{}] {name}: training views        ",
                k + 1,
                sources.len()
            );
        }
        let m = marr::pipelines::model::load_model(spec, *unit)
            .with_context(|| format!("loading {name}"))?;
        let views = marr::sim::view_sphere::render_view_sphere(
            &m.mesh,
            &marr::sim::view_sphere::ViewSphereParams {
                views: a.views,
                ..Default::default()
            },
        )?;
        let hs: Vec<ViewTexlets> = views
            .par_iter()
            .map(|(img, _)| {
                view_texlets(img, &fp)
                    .ok()
                    .filter(|t| t.len() >= fp.histograms.min_texlets)
                    .map(|t| (t, img.world_from_sensor))
            })
            .collect();
        training.push(hs);
        names.push(name.clone());
        meshes.push(m.mesh);
    }
    let training_s = t0.elapsed().as_secs_f64();

    // Queries: one view, and the same view with two more cameras 120 deg about the object.
    let t1 = Instant::now();
    let mut single = Vec::new();
    // Summed wall time of each single-view query's texlets and histograms (each measured
    // alone, while the other core works on another query).
    let mut single_feature_s = 0.0;
    let mut triple = Vec::new();
    for (oi, mesh) in meshes.iter().enumerate() {
        if !quiet {
            eprint!(
                "\r[{}/{}] {}: queries        ",
                oi + 1,
                meshes.len(),
                names[oi]
            );
        }
        let qs: Vec<_> = (0..a.queries)
            .into_par_iter()
            .map(|q| -> Result<_> {
                let seed = a.seed.wrapping_mul(1_000_003) ^ ((oi as u64) << 20) ^ q as u64;
                let views = cell_views(mesh, seed)?;
                let t_single = Instant::now();
                let s = view_histograms(&views[0].0, &fp).ok();
                let single_s = t_single.elapsed().as_secs_f64();
                let refs: Vec<(&RangeImage, Isometry3<f64>)> =
                    views.iter().map(|(i, p)| (i, *p)).collect();
                let t = multi_view_histograms(&refs, &fp).ok();
                Ok((s, t, single_s))
            })
            .collect::<Result<_>>()?;
        for (s, t, secs) in qs {
            single_feature_s += secs;
            single.push((oi, s));
            triple.push((oi, t));
        }
    }
    let query_s = t1.elapsed().as_secs_f64();
    if !quiet {
        eprint!("\r{:60}\r", "");
    }

    let mut steps: Vec<usize> = [5usize, 10, 20, 40, 80, 160, 320]
        .into_iter()
        .filter(|&n| n < a.views)
        .collect();
    steps.push(a.views);
    let mut curve = Vec::new();
    let mut relations = Vec::new();
    let mut per_query = 0.0;
    for &n in &steps {
        let stride = (a.views as f64 / n as f64).max(1.0);
        // As `marr classify` trains: each view, and half as many three-view triples.
        let mut train: Vec<TrainingView> = Vec::new();
        for (oi, hs) in training.iter().enumerate() {
            let subset: Vec<(Vec<marr::ecv::Texlet>, Isometry3<f64>)> = (0..n)
                .filter_map(|k| hs[((k as f64 * stride) as usize).min(hs.len() - 1)].clone())
                .collect();
            train.extend(object_training_views(
                &names[oi],
                &subset,
                n / 2,
                &fp,
                oi as u64,
            ));
        }
        let forest = RelationForest::train(&train, &ForestParams::default())?;
        let t = Instant::now();
        let acc = |qs: &[(usize, Option<marr::ecv::histogram::RelationHistograms>)]| {
            let right = qs
                .iter()
                .filter(|(oi, h)| {
                    h.as_ref()
                        .and_then(|h| forest.classify(h).ok())
                        .and_then(|c| c.object)
                        .is_some_and(|o| o == names[*oi])
                })
                .count();
            right as f64 / qs.len().max(1) as f64
        };
        let s = acc(&single);
        per_query = t.elapsed().as_secs_f64() / single.len().max(1) as f64;
        let tr = acc(&triple);
        relations = forest.summary.relations.clone();
        curve.push(Point {
            training_views_per_object: n,
            single_view_accuracy: s,
            three_view_accuracy: tr,
            oob_accuracy: forest.summary.oob_accuracy,
            fit_seconds: forest.summary.fit_seconds,
        });
    }
    let failed = single.iter().filter(|(_, h)| h.is_none()).count();
    if failed > 0 {
        notes.push(format!(
            "{failed} single-view queries gave no histograms (too few texlets): counted wrong"
        ));
    }
    let report = Report {
        objects: names,
        queries_per_object: a.queries,
        curve,
        training_histograms_seconds: training_s,
        query_histograms_seconds: query_s,
        seconds_per_query: per_query + single_feature_s / single.len().max(1) as f64,
        relations,
        notes,
    };
    if let Some(out) = &a.out {
        if !out.is_dir() {
            std::fs::create_dir(out).with_context(|| format!("creating {}", out.display()))?;
        }
        let plot = marr::viz::plot::CurvePlot {
            x_min: 0.0,
            x_max: a.views as f64,
            x_ticks: 4,
            x_label: "training views per object".into(),
            curves: vec![
                marr::viz::plot::Curve {
                    name: "1 view %".into(),
                    color: [31, 119, 180],
                    points: report
                        .curve
                        .iter()
                        .map(|p| {
                            (
                                p.training_views_per_object as f64,
                                100.0 * p.single_view_accuracy,
                            )
                        })
                        .collect(),
                },
                marr::viz::plot::Curve {
                    name: "3 views %".into(),
                    color: [214, 39, 40],
                    points: report
                        .curve
                        .iter()
                        .map(|p| {
                            (
                                p.training_views_per_object as f64,
                                100.0 * p.three_view_accuracy,
                            )
                        })
                        .collect(),
                },
            ],
        };
        let img = marr::viz::plot::curve_plot(&plot, 640, 400);
        img.save(out.join("learning_curve.png"))
            .context("writing learning_curve.png")?;
        std::fs::write(
            out.join("classify.json"),
            serde_json::to_vec_pretty(&report)?,
        )?;
    }
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    outln!(
        "classification from relation histograms (seed 004 §5.2): {} objects, {} held-out queries each (other camera, 0.2 mm noise)",
        report.objects.len(),
        a.queries
    );
    outln!(
        "{:>22} {:>10} {:>10} {:>10} {:>8}",
        "training views/object",
        "1 view",
        "3 views",
        "OOB",
        "fit s"
    );
    for p in &report.curve {
        outln!(
            "{:>22} {:>9.1}% {:>9.1}% {:>9.1}% {:>8.1}",
            p.training_views_per_object,
            100.0 * p.single_view_accuracy,
            100.0 * p.three_view_accuracy,
            100.0 * p.oob_accuracy,
            p.fit_seconds
        );
    }
    let rel: Vec<String> = report
        .relations
        .iter()
        .map(|r| format!("{} {:.2}", r.relation, r.importance))
        .collect();
    outln!("relations that mattered most: {}", rel.join(", "));
    outln!(
        "histograms: training views {:.1} s, queries {:.1} s; {:.3} s a single-view query (texlets, histograms, forest)",
        report.training_histograms_seconds,
        report.query_histograms_seconds,
        report.seconds_per_query
    );
    outln!("peer: none (no peer library classifies objects from texlet relation histograms)");
    for n in &report.notes {
        outln!("note: {n}");
    }
    Ok(())
}

/// A held-out query camera (`random_view`) and two more 120 and 240 degrees about the
/// object's vertical axis through its centre, with each view's `world_from_sensor` (model
/// frame).
fn cell_views(
    mesh: &marr::geom::TriangleMesh,
    seed: u64,
) -> Result<Vec<(RangeImage, Isometry3<f64>)>> {
    let params = marr::sim::view_sphere::RandomViewParams::default();
    let (img, sensor_from_model) = marr::sim::view_sphere::random_view(mesh, &params, seed)?;
    let world_from_sensor = sensor_from_model.inverse();
    let c = mesh
        .bounding_box()
        .map(|b| b.center())
        .context("empty mesh")?;
    let mut out = vec![(img, world_from_sensor)];
    let scene = marr::sim::scene::Scene::single(mesh)?;
    let sensor = marr::sim::view_sphere::random_view_sensor(&params);
    for k in 1..3 {
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), k as f64 * 2.0944);
        let about_c = Isometry3::translation(c.x, c.y, c.z)
            * Isometry3::from_parts(Default::default(), turn)
            * Isometry3::translation(-c.x, -c.y, -c.z);
        let pose = about_c * world_from_sensor;
        let noise = marr::sim::sensor::NoiseModel {
            gaussian_sigma_m: params.noise_sigma_m,
            seed: seed ^ (k as u64) << 40,
            ..Default::default()
        };
        out.push((scene.scan(&sensor, &pose, &noise)?.image, pose));
    }
    Ok(out)
}
