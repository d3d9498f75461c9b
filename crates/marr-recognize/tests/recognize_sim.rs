//! COSMOS recognition on simulated views of the built-in parts: a database of views from
//! marr's view sphere, queries from another camera (320 x 320, other focal length and
//! distance, random viewpoint and roll, 0.2 mm noise), scored against the simulator's exact
//! poses.

#![allow(clippy::unwrap_used)]

use marr_geom::{Isometry3, PinholeIntrinsics, Point3, TriangleMesh, UnitQuaternion, Vector3};
use marr_recognize::db::{ModelDb, ModelStore, NewObject, NewView, ObjectSource};
use marr_recognize::view_db::{view_entries, CLUSTER_CUT};
use marr_recognize::{RecognizeParams, Recognizer};
use marr_represent::cosmos::CosmosParams;
use marr_sim::analytic::look_at;
use marr_sim::scene::Scene;
use marr_sim::sensor::{NoiseModel, SimSensor};
use marr_sim::view_sphere::{render_view_sphere, ViewSphereParams};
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

/// A random view: 320 x 320 pinhole with a 40 deg field of view, 2.5-4 bounding radii away,
/// random direction and roll, 0.2 mm noise. Returns the image and the true sensor_from_model.
fn query(
    mesh: &TriangleMesh,
    rng: &mut impl Rng,
    seed: u64,
) -> (marr_geom::RangeImage, Isometry3<f64>) {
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
    let dir = loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if v.norm() > 0.1 && v.norm() < 1.0 {
            break v.normalize();
        }
    };
    let d = rng.random_range(2.5..4.0) * r;
    let eye = Point3::from(b.center().coords + dir * d);
    let up = if dir.z.abs() > 0.9 {
        Vector3::x()
    } else {
        Vector3::z()
    };
    let base = look_at(&eye, &b.center(), &up);
    let roll = UnitQuaternion::from_axis_angle(
        &Vector3::z_axis(),
        rng.random_range(0.0..std::f64::consts::TAU),
    );
    let world_from_sensor = base * Isometry3::from_parts(Default::default(), roll);
    let scene = Scene::single(mesh).unwrap();
    let noise = NoiseModel {
        gaussian_sigma_m: 0.2e-3,
        seed,
        ..Default::default()
    };
    let scan = scene.scan(&sensor, &world_from_sensor, &noise).unwrap();
    (scan.image, world_from_sensor.inverse())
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
    let mut meshes = Vec::new();
    for entry in marr_sim::parts::library() {
        let part = entry.spec.build().unwrap();
        add(&mut db, entry.name, &part.mesh, views);
        meshes.push((entry.name, part.mesh));
    }
    let rec = Recognizer::from_store(&db).unwrap();
    let params = RecognizeParams::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut right, mut total, mut pose_ok) = (0, 0, 0);
    let mut secs = 0.0;
    for (name, mesh) in &meshes {
        for k in 0..queries {
            let (img, truth) = query(mesh, &mut rng, 100 + k as u64);
            if img.valid_count() < 500 {
                continue;
            }
            let r = rec.recognize(&img, &params).unwrap();
            total += 1;
            secs += r.seconds.total;
            let ok = r.object.as_deref() == Some(*name);
            let mut err = (f64::NAN, f64::NAN);
            if ok {
                right += 1;
                err = marr_geom::transform::pose_difference(&r.sensor_from_model.unwrap(), &truth);
                if err.0.to_degrees() < 5.0 {
                    pose_ok += 1;
                }
            }
            eprintln!(
                "{name} q{k}: -> {:?} score {:.3} (cands: {}) pose err {:.2} deg {:.2} mm, examined {}/{} {:.3}s",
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
        "top-1 {right}/{total}, pose < 5 deg {pose_ok}/{right}, mean {:.3} s",
        secs / total as f64
    );
}
