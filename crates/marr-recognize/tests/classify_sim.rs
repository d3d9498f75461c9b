//! Relation-histogram classification (seed 004 §5.2) on simulated views of the built-in
//! parts: trained on marr's view sphere (224 px), tested on views from another camera
//! (320 px, 40 degree field of view, random direction, distance and roll, 0.2 mm range
//! noise) that training never saw.

#![allow(clippy::unwrap_used)]

use marr_ecv::histogram::histogram_distance;
use marr_geom::{Isometry3, PinholeIntrinsics, UnitQuaternion, Vector3};
use marr_recognize::classify::{
    multi_view_histograms, object_training_views, view_histograms, view_texlets, ClassifyError,
    ForestParams, RelationForest, TrainingView, ViewFeatureParams,
};
use marr_sim::analytic::look_at;
use marr_sim::scene::Scene;
use marr_sim::sensor::{NoiseModel, SimSensor};
use marr_sim::view_sphere::{random_view, render_view_sphere, RandomViewParams, ViewSphereParams};

const UNKNOWN: &str = "torus";

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

struct Setup {
    train: Vec<TrainingView>,
    meshes: Vec<(&'static str, marr_geom::TriangleMesh)>,
}

fn setup(views: usize) -> Setup {
    let fp = ViewFeatureParams::default();
    let mut train = Vec::new();
    let mut meshes = Vec::new();
    for entry in marr_sim::parts::library() {
        let part = entry.spec.build().unwrap();
        if entry.name != UNKNOWN {
            let vs = render_view_sphere(
                &part.mesh,
                &ViewSphereParams {
                    views,
                    ..Default::default()
                },
            )
            .unwrap();
            let texlets: Vec<_> = vs
                .iter()
                .map(|(img, _)| (view_texlets(img, &fp).unwrap(), img.world_from_sensor))
                .collect();
            // As `marr classify` trains: every view, and half as many three-view triples.
            train.extend(object_training_views(
                entry.name,
                &texlets,
                views / 2,
                &fp,
                7,
            ));
        }
        meshes.push((entry.name, part.mesh));
    }
    Setup { train, meshes }
}

#[test]
fn built_in_parts_classified_from_unseen_views() {
    let views = env("MARR_TEST_VIEWS", 40);
    let queries = env("MARR_TEST_QUERIES", 6);
    let t = std::time::Instant::now();
    let s = setup(views);
    eprintln!(
        "{} training views in {:.1} s",
        s.train.len(),
        t.elapsed().as_secs_f64()
    );
    let forest = RelationForest::train(&s.train, &ForestParams::default()).unwrap();
    eprintln!(
        "forest: {} trees, OOB accuracy {:.3}, fit {:.1} s, relations {:?}",
        forest.tree_count(),
        forest.summary.oob_accuracy,
        forest.summary.fit_seconds,
        forest.summary.relations
    );
    let fp = ViewFeatureParams::default();
    let (mut right, mut total, mut flagged_known) = (0, 0, 0);
    let mut unknown_flagged = 0;
    let mut unknown_total = 0;
    for (name, mesh) in &s.meshes {
        for q in 0..queries {
            let (img, _) =
                random_view(mesh, &RandomViewParams::default(), 1000 + q as u64).unwrap();
            let h = view_histograms(&img, &fp).unwrap();
            let c = forest.classify(&h).unwrap();
            if *name == UNKNOWN {
                unknown_total += 1;
                unknown_flagged += usize::from(c.low_confidence);
                continue;
            }
            total += 1;
            let ok = c.object.as_deref() == Some(*name);
            right += usize::from(ok);
            flagged_known += usize::from(c.low_confidence);
            if !ok {
                eprintln!(
                    "{name} view {q}: {:?} ({:.2}), nearest {:.3}",
                    c.object, c.probabilities[0].1, c.nearest_training_distance
                );
            }
        }
    }
    let acc = right as f64 / total as f64;
    // Three registered views of the cell (the paper's three cameras) of each known object
    // in a random turn about the vertical.
    let (mut right3, mut total3) = (0, 0);
    for (k, (name, mesh)) in s.meshes.iter().enumerate() {
        if *name == UNKNOWN {
            continue;
        }
        for q in 0..queries.min(3) {
            let rot =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7 * (k * 3 + q) as f64 + 0.3);
            let views = cell_views(mesh, &rot, 500 + 10 * q as u64);
            let refs: Vec<_> = views.iter().map(|(img, pose)| (img, *pose)).collect();
            let c = forest
                .classify(&multi_view_histograms(&refs, &fp).unwrap())
                .unwrap();
            total3 += 1;
            right3 += usize::from(c.object.as_deref() == Some(*name));
        }
    }
    let acc3 = right3 as f64 / total3 as f64;
    eprintln!(
        "single view {right}/{total} = {acc:.3}; three views {right3}/{total3} = {acc3:.3}; known flagged {flagged_known}; unknown flagged {unknown_flagged}/{unknown_total}"
    );
    // Measured (40 training views a part and 20 triples, 6 queries): one view 49/60 =
    // 0.817, three views 30/30.
    // One view of a block from below is the same for a block with a pocket on top: the
    // single-view floor is below the paper's steady state, three views reach it.
    assert!(
        acc >= 0.75,
        "top-1 on unseen single views {acc:.3} (measured 0.817)"
    );
    assert!(
        acc3 >= 0.85,
        "top-1 on three unseen views {acc3:.3} (target 0.85)"
    );
    assert!(
        unknown_flagged * 3 >= unknown_total * 2,
        "views of a part not in the training set flagged low-confidence: {unknown_flagged}/{unknown_total}"
    );
}

/// The paper's cell (§5.2, Fig. 10): three cameras 120 degrees apart in azimuth, 35
/// degrees above the object, 3 bounding radii away (320 px, 40 degree field of view, 0.2 mm
/// noise); the object in a pose given by `rotation` (the cell turned about the object's
/// centre, which is the same). Returns each view with its `world_from_sensor`.
fn cell_views(
    mesh: &marr_geom::TriangleMesh,
    rotation: &UnitQuaternion<f64>,
    seed: u64,
) -> Vec<(marr_geom::RangeImage, Isometry3<f64>)> {
    let b = mesh.bounding_box().unwrap();
    let r = 0.5 * b.diagonal();
    let f = 160.0 / 20f64.to_radians().tan();
    let sensor = SimSensor::Pinhole {
        intrinsics: PinholeIntrinsics {
            fx: f,
            fy: f,
            cx: 159.5,
            cy: 159.5,
        },
        width: 320,
        height: 320,
    };
    let scene = Scene::single(mesh).unwrap();
    (0..3)
        .map(|c| {
            let az = (120.0 * c as f64).to_radians();
            let el = 35f64.to_radians();
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let eye = b.center() + rotation * dir * 3.0 * r;
            let pose = look_at(&eye, &b.center(), &(rotation * Vector3::z()));
            let noise = NoiseModel {
                gaussian_sigma_m: 0.2e-3,
                seed: seed + c as u64,
                ..Default::default()
            };
            (scene.scan(&sensor, &pose, &noise).unwrap().image, pose)
        })
        .collect()
}

#[test]
fn same_object_in_two_poses_is_closer_than_other_objects() {
    use rand::{Rng, SeedableRng};
    let fp = ViewFeatureParams::default();
    let parts: Vec<_> = marr_sim::parts::library()
        .into_iter()
        .map(|e| (e.name, e.spec.build().unwrap().mesh))
        .collect();
    let poses = env("MARR_TEST_POSES", 3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut hs = Vec::new();
    for (name, mesh) in &parts {
        for k in 0..poses {
            // An object rests on the table on a side: a random turn about the vertical and a
            // tilt of up to 30 degrees.
            let rot = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                rng.random_range(0.0..std::f64::consts::TAU),
            ) * UnitQuaternion::from_axis_angle(
                &Vector3::x_axis(),
                rng.random_range(-0.52..0.52),
            );
            let views = cell_views(mesh, &rot, 100 * k as u64);
            let refs: Vec<_> = views.iter().map(|(img, pose)| (img, *pose)).collect();
            hs.push((*name, k, multi_view_histograms(&refs, &fp).unwrap()));
        }
    }
    let (mut ok, mut pairs) = (0, 0);
    for (i, (na, ka, ha)) in hs.iter().enumerate() {
        for (nb, kb, hb) in hs.iter().skip(i + 1) {
            if na != nb || ka == kb {
                continue;
            }
            let same = histogram_distance(ha, hb);
            let other = hs
                .iter()
                .filter(|(n, _, _)| n != na)
                .map(|(_, _, h)| histogram_distance(ha, h).min(histogram_distance(hb, h)))
                .fold(f64::INFINITY, f64::min);
            pairs += 1;
            ok += usize::from(same < other);
            if same >= other {
                eprintln!("{na} poses {ka}/{kb}: same {same:.4} vs other {other:.4}");
            }
        }
    }
    let share = ok as f64 / pairs as f64;
    eprintln!("view invariance: {ok}/{pairs} = {share:.3}");
    assert!(
        share >= 0.95,
        "same object closer in {share:.3} of pairs (target 0.95)"
    );
}

#[test]
fn one_object_cannot_be_discriminated() {
    let fp = ViewFeatureParams::default();
    let mesh = marr_sim::parts::by_name("block")
        .unwrap()
        .build()
        .unwrap()
        .mesh;
    let vs = render_view_sphere(
        &mesh,
        &ViewSphereParams {
            views: 6,
            ..Default::default()
        },
    )
    .unwrap();
    let train: Vec<TrainingView> = vs
        .iter()
        .map(|(img, _)| TrainingView {
            class: "block".into(),
            histograms: view_histograms(img, &fp).unwrap(),
        })
        .collect();
    let e = RelationForest::train(&train, &ForestParams::default()).unwrap_err();
    assert!(
        matches!(e, ClassifyError::TooFewClasses { found: 1 }),
        "{e}"
    );
    assert!(e.to_string().contains("at least 2 objects"), "{e}");
}
