//! EGI construction time on a 1,310,720-triangle geodesic sphere (level 8) at EGI level 4
//! (5120 cells), and on a 20,480-triangle one for scale.

#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use marr_represent::egi::{geodesic_sphere_mesh, EgiParams, ExtendedGaussianImage, Icosphere};
use std::hint::black_box;

fn bench_egi(c: &mut Criterion) {
    let mut g = c.benchmark_group("egi");
    g.sample_size(10);
    let params = EgiParams { level: 4 };
    let ico = Icosphere::new(4).unwrap();
    for level in [5usize, 8] {
        let mesh = geodesic_sphere_mesh(level, 0.1).unwrap();
        let name = format!("build_level4_{}_triangles", mesh.faces.len());
        g.bench_function(&name, |b| {
            b.iter(|| {
                ExtendedGaussianImage::from_mesh_on(&ico, black_box(&mesh), params.level).unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_egi);
criterion_main!(benches);
