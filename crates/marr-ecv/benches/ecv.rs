//! ECV hierarchy on a coloured, simulated 640 x 480 Kinect-like frame (a textured sphere,
//! cylinder and plane, Kinect noise): the texlet level alone and the whole surface hierarchy.
//! Targets (issue 15): texlets >= 30 Hz, hierarchy <= 0.3 s per frame on 2 cores.

#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use marr_ecv::{build_hierarchy, EcvLevel, EcvParams};
use marr_geom::{Aabb, Point3, Vector3};
use marr_sim::analytic::{scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use marr_sim::appearance::{colorize_scan, SurfaceAppearance, Texture};
use std::hint::black_box;

fn frame() -> marr_geom::RangeImage {
    let patches = [
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, 1.8),
                normal: Vector3::new(0.0, 0.3, -1.0),
            },
            clip: None,
            label: 1,
        },
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.3, 0.0, 1.3),
                radius: 0.2,
            },
            clip: None,
            label: 2,
        },
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(-0.35, 0.0, 1.4),
                axis: Vector3::y(),
                radius: 0.15,
            },
            clip: Some(Aabb {
                min: Point3::new(-1.0, -0.4, 0.0),
                max: Point3::new(1.0, 0.4, 5.0),
            }),
            label: 3,
        },
    ];
    let mut scan = scan_scene(
        &patches,
        &AnalyticScanParams {
            noise_sigma_m: 1.425e-3 * 1.5 * 1.5,
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let tex = Texture::Checker {
        period_m: 0.08,
        contrast: 0.4,
    };
    colorize_scan(
        &mut scan,
        &[
            SurfaceAppearance {
                label: 1,
                albedo: [200, 190, 170],
                texture: tex,
            },
            SurfaceAppearance {
                label: 2,
                albedo: [220, 60, 40],
                texture: tex,
            },
            SurfaceAppearance {
                label: 3,
                albedo: [40, 90, 210],
                texture: tex,
            },
        ],
        [0, 0, 0, 255],
    );
    scan.image
}

fn bench_ecv(c: &mut Criterion) {
    let img = frame();
    let params = EcvParams::default();
    let h = build_hierarchy(&img, &params, EcvLevel::Surfaces).unwrap();
    eprintln!("ecv bench frame: {:?}", h.counts());
    let mut g = c.benchmark_group("ecv_640x480");
    g.sample_size(10);
    g.bench_function("texlets", |b| {
        b.iter(|| build_hierarchy(black_box(&img), &params, EcvLevel::Texlets).unwrap())
    });
    g.bench_function("hierarchy", |b| {
        b.iter(|| build_hierarchy(black_box(&img), &params, EcvLevel::Surfaces).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench_ecv);
criterion_main!(benches);
