//! Round trips through the model database: a 10k-triangle mesh bit-exact, representations,
//! three simulated 640x480 views; cascade delete; duplicate names; atomic inserts.

#![allow(clippy::unwrap_used)] // test helpers

use marr_geom::{Isometry3, PinholeIntrinsics, Point3, SensorModel, TriangleMesh, Vector3};
use marr_recognize::db::{
    schema, DbError, ModelDb, ModelStore, NewObject, NewRepresentation, NewView, ObjectKind,
    ObjectSource, RepresentationData, ViewEncoding,
};
use marr_sim::analytic::{look_at, scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use serde_json::json;

/// A torus of `nu x nv` vertices and `2 nu nv` triangles (R = 0.05 m, r = 0.02 m) with face
/// labels and vertex normals.
fn torus(nu: usize, nv: usize) -> TriangleMesh {
    let (big, small) = (0.05, 0.02);
    let mut vertices = Vec::new();
    let mut normals = Vec::new();
    for i in 0..nu {
        let u = i as f64 / nu as f64 * std::f64::consts::TAU;
        for j in 0..nv {
            let v = j as f64 / nv as f64 * std::f64::consts::TAU;
            let n = Vector3::new(u.cos() * v.cos(), u.sin() * v.cos(), v.sin());
            let c = Vector3::new(big * u.cos(), big * u.sin(), 0.0);
            vertices.push(Point3::from(c + n * small));
            normals.push(n);
        }
    }
    let id = |i: usize, j: usize| ((i % nu) * nv + j % nv) as u32;
    let mut faces = Vec::new();
    let mut labels = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            labels.extend([(i / 10) as u32, (i / 10) as u32]);
        }
    }
    let mut m = TriangleMesh::try_new(vertices, faces).unwrap();
    m.vertex_normals = Some(normals);
    m.face_labels = Some(labels);
    m
}

fn bits(m: &TriangleMesh) -> Vec<u64> {
    let mut b: Vec<u64> = m
        .vertices
        .iter()
        .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect();
    if let Some(n) = &m.vertex_normals {
        b.extend(
            n.iter()
                .flat_map(|v| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]),
        );
    }
    b
}

fn new_object<'a>(name: &str, mesh: &'a TriangleMesh) -> NewObject<'a> {
    NewObject {
        name: name.to_string(),
        source: ObjectSource::Part {
            part: "torus".into(),
            params: json!({"major_radius_m": 0.05, "minor_radius_m": 0.02}),
        },
        source_unit: "m".into(),
        mesh,
    }
}

fn reps() -> Vec<NewRepresentation> {
    vec![
        NewRepresentation {
            kind: "egi".into(),
            params: json!({"level": 2}),
            data: RepresentationData::Json(json!({"cells": 320, "weights": [0.25, 0.5, 1e-300]})),
        },
        NewRepresentation {
            kind: "curvature".into(),
            params: json!({"method": "meyer"}),
            data: RepresentationData::Bytes((0..=255u8).cycle().take(100_000).collect()),
        },
        NewRepresentation {
            kind: "edges".into(),
            params: json!({"min_dihedral_rad": 0.5}),
            data: RepresentationData::Json(json!([[0, 1], [1, 2]])),
        },
    ]
}

/// A 640x480 PrimeSense view of a sphere (label 1) in front of a plane (label 2).
fn view(seed: u64, eye: Point3<f64>, noise_sigma_m: f64) -> marr_geom::RangeImage {
    let patches = [
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::origin(),
                radius: 0.1,
            },
            clip: None,
            label: 1,
        },
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, -0.1),
                normal: Vector3::z(),
            },
            clip: Some(marr_geom::Aabb {
                min: Point3::new(-0.15, -0.15, -0.2),
                max: Point3::new(0.15, 0.15, 0.0),
            }),
            label: 2,
        },
    ];
    let params = AnalyticScanParams {
        world_from_sensor: look_at(&eye, &Point3::origin(), &Vector3::z()),
        noise_sigma_m,
        seed,
        ..Default::default()
    };
    scan_scene(&patches, &params).unwrap().image
}

#[test]
fn object_mesh_representations_and_views_round_trip() {
    let dir = marr_testkit::temp_dir("db-roundtrip");
    let path = dir.join("models.sqlite");
    let mesh = torus(100, 50);
    assert_eq!(mesh.faces.len(), 10_000);
    let views = [
        view(1, Point3::new(0.0, -0.6, 0.4), 0.0),
        view(2, Point3::new(0.5, 0.3, 0.5), 0.0005),
        view(3, Point3::new(-0.4, 0.2, 0.6), 0.001),
    ];
    let (id, view_ids) = {
        let mut db = ModelDb::open(&path).unwrap();
        let id = db
            .add_object_with_representations(&new_object("torus", &mesh), &reps())
            .unwrap();
        let mut ids = vec![];
        // One depth-encoded (Auto), one xyz f32, one bit-exact xyz f64.
        for (v, enc) in views.iter().zip([
            ViewEncoding::Auto,
            ViewEncoding::XyzF32,
            ViewEncoding::XyzF64,
        ]) {
            ids.push(
                db.add_view(
                    id,
                    &NewView {
                        image: v,
                        noise: json!({"gaussian_sigma_m": 0.001}),
                        seed: u64::MAX - 7,
                        encoding: enc,
                    },
                )
                .unwrap(),
            );
        }
        (id, ids)
    };
    // Reopen from disk.
    let db = ModelDb::open_existing(&path).unwrap();
    assert_eq!(db.schema_version().unwrap(), schema::LATEST_VERSION);
    db.integrity_check().unwrap();
    let rec = db.get("torus").unwrap().expect("stored");
    assert_eq!(rec.id, id);
    assert_eq!(rec.kind, ObjectKind::Part);
    assert_eq!((rec.vertex_count, rec.triangle_count), (5000, 10_000));
    assert_eq!(rec.view_count, 3);
    assert_eq!(
        rec.representations
            .iter()
            .map(|r| r.kind.as_str())
            .collect::<Vec<_>>(),
        ["egi", "curvature", "edges"]
    );
    assert_eq!(rec.representations[1].data_bytes, 100_000);
    assert_eq!(rec.representations[1].encoding, "blob");
    let bb = rec.bounding_box.unwrap();
    assert!(
        (bb.max.x - 0.07).abs() < 1e-12 && (bb.min.z + 0.02).abs() < 1e-4,
        "bbox {bb:?} vs torus R+r = 0.07, r = 0.02"
    );
    assert!(
        (rec.surface_area_m2 - mesh.area()).abs() < 1e-15,
        "area {}",
        rec.surface_area_m2
    );
    // 32-byte header + 5000 * (24 + 24 normals) + 10000 * (12 + 4 labels)
    assert_eq!(rec.mesh_bytes, 32 + 5000 * 48 + 10_000 * 16);
    let back = db.mesh(id).unwrap();
    assert_eq!(back.faces, mesh.faces);
    assert_eq!(back.face_labels, mesh.face_labels);
    assert_eq!(bits(&back), bits(&mesh), "mesh must round-trip bit-exactly");

    let stored = db.representations(id, None).unwrap();
    for (s, r) in stored.iter().zip(reps()) {
        assert_eq!(s.info.kind, r.kind);
        assert_eq!(s.info.params, r.params);
        assert_eq!(s.data, r.data);
    }
    assert_eq!(db.representations(id, Some("edges")).unwrap().len(), 1);

    let stored_views = db.views(id).unwrap();
    assert_eq!(
        stored_views.iter().map(|v| v.info.id).collect::<Vec<_>>(),
        view_ids
    );
    for (k, (s, v)) in stored_views.iter().zip(&views).enumerate() {
        assert_eq!(s.info.seed, u64::MAX - 7);
        assert_eq!(s.info.sensor, v.sensor);
        assert_eq!((s.image.width, s.image.height), (640, 480));
        assert_eq!(s.image.valid, v.valid, "view {k} validity");
        assert_eq!(s.image.labels, v.labels, "view {k} labels");
        assert_eq!(s.info.valid_count, v.valid_count());
        let pose_err = (s.info.world_from_sensor.to_homogeneous()
            - v.world_from_sensor.to_homogeneous())
        .abs()
        .max();
        assert!(pose_err < 1e-12, "view {k} pose error {pose_err}");
        let mut worst_rel = 0.0f64;
        for (p, q) in s.image.points.iter().zip(&v.points) {
            if q.x.is_finite() {
                worst_rel = worst_rel.max((p - q).norm() / q.coords.norm());
            }
        }
        let bound = [1.2e-7, 1.2e-7, 0.0][k];
        assert!(
            worst_rel <= bound,
            "view {k}: worst relative point error {worst_rel:e} > {bound:e} (f32 rounding 6e-8, f64 exact)"
        );
        let n = 640 * 480;
        let per = [4, 12, 24][k];
        let runs_max = 4 + 8 * 3 * 480 * 4; // a few label changes per row
        eprintln!(
            "view {k}: {} valid of {n}, blob {} bytes = {:.2} bytes/pixel ({:?})",
            s.info.valid_count,
            s.info.blob_bytes,
            s.info.blob_bytes as f64 / n as f64,
            ["depth f32", "xyz f32", "xyz f64"][k]
        );
        assert!(
            s.info.blob_bytes <= 36 + n / 8 + per * s.info.valid_count + runs_max,
            "view {k}: blob {} bytes above mask + values + label runs",
            s.info.blob_bytes
        );
    }
    // The depth-encoded 640x480 view is far below a raw f32 xyz grid (3.7 MB).
    assert!(stored_views[0].info.blob_bytes < 640 * 480 * 4 + 40_000);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn removing_an_object_cascades_to_its_representations_and_views() {
    let mut db = ModelDb::open_in_memory().unwrap();
    let mesh = torus(12, 8);
    let image = view(5, Point3::new(0.0, -0.5, 0.3), 0.0);
    let mut ids = vec![];
    for name in ["a", "b"] {
        let id = db
            .add_object_with_representations(&new_object(name, &mesh), &reps())
            .unwrap();
        let v = NewView {
            image: &image,
            noise: json!(null),
            seed: 0,
            encoding: ViewEncoding::Auto,
        };
        db.add_views(id, &[v.clone(), v]).unwrap();
        ids.push(id);
    }
    let s = db.stats().unwrap();
    assert_eq!((s.objects, s.representations, s.views), (2, 6, 4));
    assert!(db.remove("a").unwrap());
    assert!(!db.remove("a").unwrap(), "second removal finds nothing");
    let s = db.stats().unwrap();
    assert_eq!(
        (s.objects, s.representations, s.views),
        (1, 3, 2),
        "representations and views of `a` must go with it"
    );
    assert!(db.get("a").unwrap().is_none());
    assert!(db.representations(ids[0], None).unwrap().is_empty());
    assert!(db.views(ids[0]).unwrap().is_empty());
    assert_eq!(db.get("b").unwrap().unwrap().view_count, 2);
    db.integrity_check().unwrap();
}

#[test]
fn duplicate_name_is_a_typed_error_and_stores_nothing() {
    let mut db = ModelDb::open_in_memory().unwrap();
    let mesh = torus(12, 8);
    db.add_object_with_representations(&new_object("bracket", &mesh), &reps())
        .unwrap();
    let err = db
        .add_object_with_representations(&new_object("bracket", &mesh), &reps())
        .unwrap_err();
    assert!(
        matches!(&err, DbError::NameExists { name } if name == "bracket"),
        "{err}"
    );
    assert!(
        err.to_string().contains("\"bracket\" already exists"),
        "{err}"
    );
    let s = db.stats().unwrap();
    assert_eq!((s.objects, s.representations), (1, 3));
}

#[test]
fn object_with_representations_is_one_transaction() {
    let mut db = ModelDb::open_in_memory().unwrap();
    let mesh = torus(12, 8);
    let mut bad = reps();
    bad.push(NewRepresentation {
        kind: String::new(), // rejected after the object and three representations
        params: json!({}),
        data: RepresentationData::Json(json!(1)),
    });
    let err = db
        .add_object_with_representations(&new_object("x", &mesh), &bad)
        .unwrap_err();
    assert!(matches!(err, DbError::InvalidInput { .. }), "{err}");
    let s = db.stats().unwrap();
    assert_eq!(
        (s.objects, s.representations),
        (0, 0),
        "a failed insert must leave neither the object nor its first representations"
    );
    // Views and representations of a missing object are typed errors.
    let image = view(5, Point3::new(0.0, -0.5, 0.3), 0.0);
    let e = db
        .add_view(
            marr_recognize::db::ObjectId(42),
            &NewView {
                image: &image,
                noise: json!(null),
                seed: 0,
                encoding: ViewEncoding::Auto,
            },
        )
        .unwrap_err();
    assert!(matches!(e, DbError::NoSuchObject { .. }), "{e}");
    let e = db
        .add_representation(marr_recognize::db::ObjectId(42), &reps()[0])
        .unwrap_err();
    assert!(matches!(e, DbError::NoSuchObject { .. }), "{e}");
}

#[test]
fn depth_encoding_refuses_points_off_their_rays_and_auto_falls_back() {
    let mut db = ModelDb::open_in_memory().unwrap();
    let mesh = torus(12, 8);
    let id = db.add_object(&new_object("t", &mesh)).unwrap();
    let mut image = marr_geom::RangeImage::new(
        4,
        2,
        SensorModel::Pinhole(PinholeIntrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 1.5,
            cy: 0.5,
        }),
    );
    image.set(0, 0, Point3::new(0.3, -0.2, 1.0)).unwrap(); // not on pixel (0, 0)'s ray
    image.world_from_sensor = Isometry3::translation(1.0, 2.0, 3.0);
    let v = |encoding| NewView {
        image: &image,
        noise: json!({}),
        seed: 1,
        encoding,
    };
    assert!(matches!(
        db.add_view(id, &v(ViewEncoding::DepthF32)),
        Err(DbError::InvalidInput { .. })
    ));
    db.add_view(id, &v(ViewEncoding::Auto)).unwrap();
    let back = &db.views(id).unwrap()[0];
    let p = back.image.points[0];
    assert!(
        (p - Point3::new(0.3, -0.2, 1.0)).norm() < 1e-7,
        "auto kept xyz: {p:?}"
    );
    assert_eq!(
        back.info.blob_bytes,
        36 + 1 + 12,
        "header + 1 mask byte + one f32 xyz"
    );
}

#[test]
fn thirty_views_are_stored_compactly_and_fast() {
    let dir = marr_testkit::temp_dir("db-views");
    let path = dir.join("views.sqlite");
    let mut db = ModelDb::open(&path).unwrap();
    let mesh = torus(12, 8);
    let id = db.add_object(&new_object("t", &mesh)).unwrap();
    let images: Vec<_> = (0..30)
        .map(|k| {
            let a = k as f64 * 0.2;
            view(k, Point3::new(0.6 * a.cos(), 0.6 * a.sin(), 0.4), 0.0005)
        })
        .collect();
    let views: Vec<NewView> = images
        .iter()
        .enumerate()
        .map(|(k, image)| NewView {
            image,
            noise: json!({"gaussian_sigma_m": 0.0005}),
            seed: k as u64,
            encoding: ViewEncoding::Auto,
        })
        .collect();
    let t = std::time::Instant::now();
    db.add_views(id, &views).unwrap();
    let write_s = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let back = db.views(id).unwrap();
    let read_all_s = t.elapsed().as_secs_f64();
    assert_eq!(back.len(), 30);
    for (b, img) in back.iter().zip(&images) {
        assert_eq!(b.image.valid, img.valid);
        assert_eq!(b.image.labels, img.labels);
    }
    drop(back);
    // Listing without images, then decoding one at a time (memory reused).
    let t = std::time::Instant::now();
    let infos = db.view_infos(id).unwrap();
    let list_s = t.elapsed().as_secs_f64();
    assert_eq!(infos.len(), 30);
    let t = std::time::Instant::now();
    let mut back = Vec::new();
    for (info, img) in infos.iter().zip(&images) {
        let v = db.view(info.id).unwrap().expect("listed view exists");
        assert_eq!(&v.info, info);
        assert_eq!(v.image.valid_count(), img.valid_count());
        back.push(v.info);
    }
    let read_one_s = t.elapsed().as_secs_f64();
    assert!(db.view(marr_recognize::db::ViewId(9999)).unwrap().is_none());
    eprintln!(
        "list 30 view infos in {:.2} ms; all images at once {:.0} views/s, one at a time {:.0} views/s",
        list_s * 1e3,
        30.0 / read_all_s,
        30.0 / read_one_s
    );
    let blob_total: usize = back.iter().map(|v| v.blob_bytes).sum();
    let stats = db.stats().unwrap();
    eprintln!(
        "30 views of 640x480: {:.1} KB/view, write {:.0} views/s (one transaction), database {:.2} MB",
        blob_total as f64 / 30.0 / 1e3,
        30.0 / write_s,
        stats.database_bytes as f64 / 1e6
    );
    assert!(
        (stats.database_bytes as f64) < 1.15 * blob_total as f64 + 200_000.0,
        "SQLite overhead: database {} bytes for {} bytes of blobs",
        stats.database_bytes,
        blob_total
    );
    let _ = std::fs::remove_dir_all(&dir);
}
