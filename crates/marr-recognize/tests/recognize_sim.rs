//! COSMOS recognition on simulated views of the built-in parts: a database of views from
//! marr's view sphere, queries from another camera (320 x 320, other focal length and
//! distance, random viewpoint and roll, 0.2 mm noise), scored against the simulator's exact
//! poses.

#![allow(clippy::unwrap_used)]

use marr_geom::{Isometry3, TriangleMesh, UnitQuaternion, Vector3};
use marr_recognize::db::{ModelDb, ModelStore, NewObject, NewView, ObjectSource};
use marr_recognize::view_db::{view_entries, CLUSTER_CUT};
use marr_recognize::{IndexParams, RecognizeParams, Recognizer};
use marr_represent::cosmos::CosmosParams;
use marr_sim::view_sphere::{random_view, render_view_sphere, RandomViewParams, ViewSphereParams};
use rand::{Rng, SeedableRng};

fn add(db: &mut ModelDb, name: &str, mesh: &TriangleMesh, views: usize) {
    let vs = render_view_sphere(
        mesh,
        &ViewSphereParams {
            views,
            ..Default::default()
        },
    )
    .unwrap();
    let imgs: Vec<&marr_geom::RangeImage> = vs.iter().map(|(i, _)| i).collect();
    let e = view_entries(&imgs, &CosmosParams::default(), CLUSTER_CUT);
    let new: Vec<NewView<'_>> = e
        .kept
        .iter()
        .map(|&k| NewView {
            image: &vs[k].0,
            noise: serde_json::json!({}),
            seed: vs[k].1,
            encoding: Default::default(),
        })
        .collect();
    db.add_object_with_views(
        &NewObject {
            name: name.into(),
            source: ObjectSource::Part {
                part: name.into(),
                params: serde_json::json!({}),
            },
            source_unit: "m".into(),
            mesh,
        },
        &[],
        &new,
        Some(&e.cosmos),
    )
    .unwrap();
    eprintln!(
        "{name}: {} views kept, {} dropped, {} clusters",
        e.kept.len(),
        e.dropped.len(),
        e.cosmos.clusters.len()
    );
}

#[test]
fn built_in_parts_recognised_from_unseen_views() {
    let views: usize = std::env::var("MARR_TEST_VIEWS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(80);
    let queries: usize = std::env::var("MARR_TEST_QUERIES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(4);
    let mut db = ModelDb::open_in_memory().unwrap();
    // Two parts stay out of the database: their views must be rejected.
    let unknown = ["sphere", "torus"];
    let mut meshes = Vec::new();
    for entry in marr_sim::parts::library() {
        let part = entry.spec.build().unwrap();
        if !unknown.contains(&entry.name) {
            add(&mut db, entry.name, &part.mesh, views);
        }
        meshes.push((entry.name, part.mesh));
    }
    let rec = Recognizer::from_store(&db).unwrap();
    let mut params = RecognizeParams::default();
    // Tuning runs: MARR_TEST_PARAMS="rolls=6,views=12" overrides the defaults.
    for kv in std::env::var("MARR_TEST_PARAMS")
        .unwrap_or_default()
        .split(',')
    {
        let Some((k, v)) = kv.split_once('=') else {
            continue;
        };
        let n: usize = v.parse().unwrap();
        match k {
            "rolls" => params.rolls = n,
            "aligned" => params.aligned_rolls = n,
            "views" => params.views = n,
            "per_object" => params.views_per_object = n,
            "signature" => params.signature_views = n,
            "clusters" => params.clusters = n,
            "refined" => params.refined_hypotheses = n,
            _ => panic!("unknown parameter {k}"),
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut right, mut total, mut pose_ok) = (0, 0, 0);
    let (mut rejected, mut unknown_total) = (0, 0);
    let mut secs = 0.0;
    let mut examined = 0.0;
    for (name, mesh) in &meshes {
        for k in 0..queries {
            let seed = rng.random::<u64>();
            let (img, truth) = random_view(mesh, &RandomViewParams::default(), seed).unwrap();
            if img.valid_count() < 500 {
                continue;
            }
            let r = rec.recognize(&img, &params).unwrap();
            if unknown.contains(name) {
                unknown_total += 1;
                rejected += usize::from(r.object.is_none());
                eprintln!(
                    "unknown {name} q{k}: -> {:?} score {:.3}",
                    r.object, r.score
                );
                continue;
            }
            if std::env::var("MARR_TEST_MOMENTS").is_ok() {
                let f = marr_represent::cosmos::view_features(&img, &params.cosmos).unwrap();
                let oi = rec.objects.iter().position(|o| o.name == *name).unwrap();
                let cl: Vec<String> = rec
                    .clusters
                    .iter()
                    .filter(|c| c.object == oi)
                    .map(|c| format!("{:.3}/{:.4}", c.centroid[0], c.centroid[1]))
                    .collect();
                eprintln!("moments {name} q{k}: query {:.3}/{:.4} planar {:.2} step {:.2} patches {} | clusters {}", f.view.moments[0], f.view.moments[1], f.view.planar_fraction, f.view.decimation, f.view.patches.len(), cl.join(" "));
            }
            let at_truth = rec
                .score_pose(&img, name, &truth, &params)
                .unwrap()
                .unwrap_or(marr_recognize::verify::Verification {
                    score: f64::NAN,
                    query_explained: f64::NAN,
                    model_explained: f64::NAN,
                    model_visible: 0,
                    tolerance_m: 0.0,
                });
            if std::env::var("MARR_TEST_VIEWPOINT").is_ok() {
                // Angle between the query's line of sight and each retrieved view's (model
                // frame), for the true object; and the best any stored view offers.
                let f = marr_represent::cosmos::view_features(&img, &params.cosmos).unwrap();
                let dir = |pose: &Isometry3<f64>, c: [f64; 3]| {
                    (pose.inverse().rotation * Vector3::from(c)).normalize()
                };
                let qd = dir(&truth, f.view.centroid);
                let oi = rec.objects.iter().position(|o| o.name == *name).unwrap();
                let sq0 = marr_recognize::viewpoint::ViewSignature::new(
                    &f.view,
                    &Vector3::from(f.view.centroid),
                );
                let (cands, _) = rec.retrieve(&f.view.moments, sq0.as_ref(), &params);
                let got: Vec<String> = cands
                    .iter()
                    .filter(|c| rec.views[c.view].object == oi)
                    .map(|c| {
                        let (w, d) = (&rec.views[c.view], c.spectral_distance);
                        format!(
                            "{:.0}deg/{d:.3}",
                            dir(&w.sensor_from_model, w.features.centroid)
                                .angle(&qd)
                                .to_degrees()
                        )
                    })
                    .collect();
                let best = rec
                    .views
                    .iter()
                    .filter(|w| w.object == oi)
                    .map(|w| {
                        dir(&w.sensor_from_model, w.features.centroid)
                            .angle(&qd)
                            .to_degrees()
                    })
                    .fold(f64::MAX, f64::min);
                let sq = marr_recognize::viewpoint::ViewSignature::new(
                    &f.view,
                    &Vector3::from(f.view.centroid),
                )
                .unwrap();
                let mut by_polar: Vec<(f64, f64)> = rec
                    .views
                    .iter()
                    .filter(|w| w.object == oi && w.signature().is_some())
                    .map(|w| {
                        (
                            sq.polar_distance(w.signature().unwrap()),
                            dir(&w.sensor_from_model, w.features.centroid)
                                .angle(&qd)
                                .to_degrees(),
                        )
                    })
                    .collect();
                by_polar.sort_by(|a, b| a.0.total_cmp(&b.0));
                let mut by_sim: Vec<(f64, f64)> = rec
                    .views
                    .iter()
                    .filter(|w| w.object == oi && w.signature().is_some())
                    .map(|w| {
                        (
                            -sq.similarity(w.signature().unwrap()),
                            dir(&w.sensor_from_model, w.features.centroid)
                                .angle(&qd)
                                .to_degrees(),
                        )
                    })
                    .collect();
                by_sim.sort_by(|a, b| a.0.total_cmp(&b.0));
                let show = |v: &[(f64, f64)]| {
                    v.iter()
                        .take(4)
                        .map(|(d, a)| format!("{a:.0}/{d:.2}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                eprintln!("viewpoint {name} q{k}: retrieved {} (nearest stored {best:.0}deg) polar {} sim {}", got.join(" "), show(&by_polar), show(&by_sim));
            }
            if std::env::var("MARR_TEST_BASIN").is_ok() {
                let c = truth * mesh.bounding_box().unwrap().center();
                let mut line = String::new();
                for deg in [5.0f64, 10.0, 15.0, 20.0, 30.0] {
                    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
                    let about = Isometry3::from_parts(marr_geom::Translation3::from(c.coords), rot)
                        * Isometry3::from_parts(
                            marr_geom::Translation3::from(-c.coords),
                            UnitQuaternion::identity(),
                        );
                    let init = about * truth;
                    let r = rec.refine_from(&img, name, &init, &params).unwrap();
                    let s = r.map(|(p, v)| {
                        (
                            v.score,
                            marr_geom::transform::pose_difference(&p, &truth)
                                .0
                                .to_degrees(),
                        )
                    });
                    line.push_str(&format!(" {deg}deg->{s:.2?}"));
                }
                eprintln!("basin {name} q{k}:{line}");
            }
            total += 1;
            secs += r.seconds.total;
            // The first tier bounds the second: at most K leaves of at most `leaf_views`.
            assert!(
                r.examined_views <= params.clusters * IndexParams::default().leaf_views,
                "{} views examined",
                r.examined_views
            );
            examined += r.examined_views as f64 / r.database_views as f64;
            let ok = r.object.as_deref() == Some(*name);
            let own = r
                .candidates
                .iter()
                .find(|c| c.object == *name)
                .map(|c| c.score);
            let mut err = (f64::NAN, f64::NAN);
            if ok {
                right += 1;
                let found = r.sensor_from_model.unwrap();
                err = marr_geom::transform::pose_difference(&found, &truth);
                let pts = marr_recognize::metrics::stride_subset(&mesh.vertices, 1000);
                let adds = marr_recognize::metrics::add_s(&pts, &found, &truth);
                if adds < 0.02 * mesh.bounding_box().unwrap().diagonal() {
                    pose_ok += 1;
                }
            }
            eprintln!(
                "{name} q{k}: truth {:.3} ({:.2}/{:.2}) own {own:?} -> {:?} score {:.3} (cands: {}) pose err {:.2} deg {:.2} mm, examined {}/{} {:.3}s",
                at_truth.score,
                at_truth.query_explained,
                at_truth.model_explained,
                r.object,
                r.score,
                r.candidates.iter().take(4).map(|c| format!("{}:{:.2}/{}", c.object, c.score, c.coarse)).collect::<Vec<_>>().join(" "),
                err.0.to_degrees(),
                err.1 * 1e3,
                r.examined_views,
                r.database_views,
                r.seconds.total
            );
        }
    }
    eprintln!(
        "top-1 {right}/{total}, ADD-S < 2 % of the diameter {pose_ok}/{right}, unknown rejected {rejected}/{unknown_total}, mean {:.3} s, {:.1} % of the database examined",
        secs / total as f64,
        100.0 * examined / total as f64
    );
    // Measured with these settings (80 views a part, 4 queries each, seed 7): top-1 30/36,
    // ADD-S < 2 % 29/30, unknown rejected 8/8. Every wrong answer is one of the blocks
    // (block, block-holes, block-pocket, block-round-pocket, l-bracket from its back),
    // which differ only in features those views do not show.
    assert!(
        right as f64 >= 0.8 * total as f64,
        "top-1 {right}/{total} under 80 %"
    );
    assert!(
        pose_ok as f64 >= 0.9 * right as f64,
        "ADD-S < 2 % for {pose_ok} of {right} correct answers (under 90 %)"
    );
    assert!(
        rejected as f64 >= 0.75 * unknown_total as f64,
        "parts not in the database rejected in {rejected} of {unknown_total} views (under 75 %)"
    );
}
