//! Bicubic 5x5 curvature on a 640x480 range image (the demo scene), with and without the
//! 15-iteration curvature-consistency smoothing.

use criterion::{criterion_group, criterion_main, Criterion};
use marr_features::curvature::{curvature_range_image, GridCurvatureParams, GridMethod};
use std::hint::black_box;
use std::time::Instant;

fn bench(c: &mut Criterion) {
    let scene = match marr_sim::analytic::demo_scene(640, 480, 0.0005, 1) {
        Ok(s) => s,
        Err(e) => panic!("demo scene: {e}"),
    };
    let img = scene.scan.image;
    let raw = GridCurvatureParams {
        smoothing: None,
        ..Default::default()
    };
    let smoothed = GridCurvatureParams::default();
    for (name, p) in [("raw", raw), ("smoothed15", smoothed)] {
        let t = Instant::now();
        let _ = curvature_range_image(&img, &p);
        println!(
            "bicubic5x5 {name} 640x480: {:.1} ms (single run)",
            t.elapsed().as_secs_f64() * 1e3
        );
    }
    let mut g = c.benchmark_group("curvature_640x480");
    g.sample_size(10);
    g.bench_function("bicubic5x5_raw", |b| {
        b.iter(|| curvature_range_image(black_box(&img), &raw))
    });
    g.bench_function("bicubic5x5_smoothed15", |b| {
        b.iter(|| curvature_range_image(black_box(&img), &smoothed))
    });
    let fd = GridCurvatureParams {
        method: GridMethod::FiniteDifference,
        smoothing: None,
        ..raw
    };
    g.bench_function("finite_difference_raw", |b| {
        b.iter(|| curvature_range_image(black_box(&img), &fd))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
