//! Tolerance triangulation of a 640 x 480 range image (PrimeSense pinhole: a sphere of
//! radius 0.3 m at 1.0 m in front of a tilted wall at ~1.6 m, so the image has a depth
//! silhouette) to 0.5 mm, and the same on the bunny scan `bun000.ply` when present.

use criterion::{criterion_group, criterion_main, Criterion};
use marr_geom::{Point3, RangeImage, Vector3};
use marr_sim::analytic::{scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use marr_surface::triangulate::{triangulate_range_image, TriangulateParams};

fn scene() -> Option<RangeImage> {
    let patches = [
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.05, -0.02, 1.0),
                radius: 0.3,
            },
            clip: None,
            label: 1,
        },
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, 1.6),
                normal: Vector3::new(0.15, -0.1, -1.0),
            },
            clip: None,
            label: 2,
        },
    ];
    scan_scene(&patches, &AnalyticScanParams::default())
        .ok()
        .map(|s| s.image)
}

fn bench(c: &mut Criterion) {
    let params = TriangulateParams {
        tolerance: 0.0005,
        ..Default::default()
    };
    let Some(img) = scene() else {
        eprintln!("scene simulation failed: benchmark skipped");
        return;
    };
    match triangulate_range_image(&img, &params) {
        Ok(t) => eprintln!("640x480 sphere + wall at 0.5 mm: {:?}", t.stats),
        Err(e) => {
            eprintln!("triangulation failed: {e}");
            return;
        }
    }
    let mut g = c.benchmark_group("triangulate");
    g.sample_size(10);
    g.bench_function("640x480 sphere+wall tol 0.5 mm", |b| {
        b.iter(|| triangulate_range_image(&img, &params).map(|t| t.stats.triangles))
    });
    let bunny = marr_testkit::data_path("stanford-bunny/data/bun000.ply")
        .and_then(|p| marr_io::read_path(&p, &marr_io::ReadOptions::default()).ok())
        .and_then(|d| match d.geometry {
            marr_io::Geometry::Range(r) => Some(r),
            _ => None,
        });
    if let Some(b) = bunny {
        if let Ok(t) = triangulate_range_image(&b, &params) {
            eprintln!("bun000 512x400 at 0.5 mm: {:?}", t.stats);
        }
        g.bench_function("bun000 512x400 tol 0.5 mm", |bch| {
            bch.iter(|| triangulate_range_image(&b, &params).map(|t| t.stats.triangles))
        });
    } else {
        eprintln!("stanford-bunny data missing: bunny case skipped");
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
