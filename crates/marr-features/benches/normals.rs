//! Normal estimation throughput: 1,000,000 points of a seeded noisy wavy sheet
//! (`marr_sim::clouds::wavy_sheet`), k = 20, PCA, oriented toward the cloud's viewpoint.
//! Open3D's `estimate_normals` (KNN 20) takes about 1-2 s for 1M points on two cores.

use criterion::{criterion_group, criterion_main, Criterion};
use marr_features::normals::{
    estimate_normals, Neighborhood, NormalParams, Orientation, TangentEstimator,
};
use std::hint::black_box;
use std::time::Instant;

fn bench_normals(c: &mut Criterion) {
    let n = 1_000_000;
    let cloud = marr_sim::clouds::wavy_sheet(n, 1e-4, 42);
    let params = NormalParams {
        neighborhood: Neighborhood::Knn(20),
        estimator: TangentEstimator::Pca,
        orientation: Orientation::SensorOfCloud,
    };
    // One timed run printed as points/s (criterion reports the distribution below).
    let t = Instant::now();
    let r = estimate_normals(&cloud, &params).expect("normals");
    let dt = t.elapsed().as_secs_f64();
    println!(
        "estimate_normals: {n} points, k=20, PCA + viewpoint: {dt:.3} s = {:.0} points/s ({} estimated)",
        n as f64 / dt,
        r.estimated
    );
    let mut g = c.benchmark_group("normals");
    g.sample_size(10);
    g.bench_function("pca_knn20_1M", |b| {
        b.iter(|| estimate_normals(black_box(&cloud), &params).expect("normals"))
    });
    g.finish();
}

criterion_group!(benches, bench_normals);
criterion_main!(benches);
