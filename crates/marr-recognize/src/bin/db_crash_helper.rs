//! Test helper for `tests/db_crash.rs` (not a user command): adds objects to a model
//! database in a loop until killed, printing `BEGIN name` before and `COMMITTED name` after
//! each transaction.
//!
//! Usage: `db_crash_helper DB_PATH PREFIX`. Object `PREFIX-i` holds a mesh of
//! `2000 * (1 + i % 4)` triangles, one JSON manifest representation
//! (`{"name", "reps", "triangles", "blob_fnv": [...]}`) and `1 + i % 3` blob
//! representations of 64-192 KiB, `1 + i % 5` views (64 x 64 orthographic range images)
//! each with its COSMOS entry (moments `[i, view, 0, ...]`) in `1 + i % 2` clusters, all in
//! ONE transaction, so that a reader can check completeness without sharing code with this
//! program (the manifest also records `views` and `clusters`).

use marr_geom::{Point3, RangeImage, SensorModel, TriangleMesh};
use marr_recognize::db::{
    ModelDb, ModelStore, NewCluster, NewCosmos, NewObject, NewRepresentation, NewView,
    NewViewFeatures, ObjectSource, RepresentationData,
};
use std::io::Write;

/// 64-bit FNV-1a.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A grid strip of `2 * n` triangles with coordinates depending on `seed`.
fn strip_mesh(n: usize, seed: u64) -> TriangleMesh {
    let s = (seed % 97) as f64 * 1e-3;
    let mut vertices = Vec::with_capacity(2 * (n + 1));
    for i in 0..=n {
        let x = i as f64 * 0.001 + s;
        vertices.push(Point3::new(x, (x * 7.0).sin() * 0.01, 0.0));
        vertices.push(Point3::new(x, 0.01 + s, (x * 3.0).cos() * 0.01));
    }
    let mut faces = Vec::with_capacity(2 * n);
    for i in 0..n as u32 {
        let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
        faces.push([a, c, b]);
        faces.push([b, c, d]);
    }
    TriangleMesh {
        vertices,
        faces,
        ..Default::default()
    }
}

/// A 64 x 64 orthographic view of a tilted plane, different for each `(i, v)`.
fn plane_view(i: u64, v: u64) -> RangeImage {
    let sensor = SensorModel::Orthographic {
        x0: 0.0,
        y0: 0.0,
        dx: 0.001,
        dy: 0.001,
    };
    let tilt = 0.01 * ((i + v) % 7) as f64;
    let points = (0..64 * 64)
        .map(|k| {
            let (x, y) = ((k % 64) as f64 * 0.001, (k / 64) as f64 * 0.001);
            Point3::new(x, y, 0.5 + tilt * x)
        })
        .collect();
    RangeImage::from_points(64, 64, points, sensor).unwrap_or_else(|e| {
        eprintln!("view: {e}");
        std::process::exit(1)
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: db_crash_helper DB_PATH PREFIX");
        std::process::exit(2);
    }
    let mut db = match ModelDb::open(&args[1]) {
        Ok(db) => db,
        Err(e) => {
            eprintln!("open: {e}");
            std::process::exit(1);
        }
    };
    let prefix = &args[2];
    let stdout = std::io::stdout();
    for i in 0u64.. {
        let name = format!("{prefix}-{i}");
        let mesh = strip_mesh(1000 * (1 + (i % 4) as usize), i);
        let blobs: Vec<Vec<u8>> = (0..1 + i % 3)
            .map(|j| {
                let len = 65536 * (1 + ((i + j) % 3) as usize);
                (0..len)
                    .map(|k| (k as u64).wrapping_mul(31).wrapping_add(i * 7 + j) as u8)
                    .collect()
            })
            .collect();
        let mut reps = vec![NewRepresentation {
            kind: "manifest".into(),
            params: serde_json::json!({}),
            data: RepresentationData::Json(serde_json::json!({
                "name": name,
                "reps": blobs.len() + 1,
                "triangles": mesh.faces.len(),
                "blob_fnv": blobs.iter().map(|b| fnv1a(b).to_string()).collect::<Vec<_>>(),
                "views": 1 + i % 5,
                "clusters": 1 + i % 2,
            })),
        }];
        reps.extend(
            blobs
                .into_iter()
                .enumerate()
                .map(|(j, b)| NewRepresentation {
                    kind: "blob".into(),
                    params: serde_json::json!({ "j": j }),
                    data: RepresentationData::Bytes(b),
                }),
        );
        let object = NewObject {
            name: name.clone(),
            source: ObjectSource::Part {
                part: "strip".into(),
                params: serde_json::json!({ "i": i }),
            },
            source_unit: "m".into(),
            mesh: &mesh,
        };
        {
            let mut out = stdout.lock();
            let _ = writeln!(out, "BEGIN {name}");
            let _ = out.flush();
        }
        let images: Vec<RangeImage> = (0..1 + i % 5).map(|v| plane_view(i, v)).collect();
        let views: Vec<NewView<'_>> = images
            .iter()
            .map(|image| NewView {
                image,
                noise: serde_json::json!({}),
                seed: i,
                encoding: Default::default(),
            })
            .collect();
        let n_clusters = (1 + i % 2) as usize;
        let cosmos = NewCosmos {
            views: (0..views.len())
                .map(|v| {
                    let mut moments = [0.0; 10];
                    moments[0] = i as f64;
                    moments[1] = v as f64;
                    NewViewFeatures {
                        moments,
                        features: serde_json::json!({ "view": v }),
                        cluster: v % n_clusters,
                    }
                })
                .collect(),
            clusters: (0..n_clusters)
                .map(|_| NewCluster {
                    centroid: [0.0; 10],
                    size: 1,
                })
                .collect(),
            params: serde_json::json!({}),
        };
        if let Err(e) = db.add_object_with_views(&object, &reps, &views, Some(&cosmos)) {
            eprintln!("add {name}: {e}");
            std::process::exit(1);
        }
        let mut out = stdout.lock();
        let _ = writeln!(out, "COMMITTED {name}");
        let _ = out.flush();
    }
}
