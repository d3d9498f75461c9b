//! Simulator throughput: BVH build time and rays per second of a 640 x 480 pinhole scan of
//! a ~1M-triangle mesh (an icosphere of 1,310,720 faces, and a 999,698-face terrain).
//!
//! Run with `cargo bench -p marr-sim --bench raycast`; besides criterion's report it prints
//! the build time and rays/s of one timed scan per mesh.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use marr_geom::{Isometry3, Point3, TriangleMesh, Vector3};
use marr_sim::analytic::look_at;
use marr_sim::raycast::Bvh;
use marr_sim::scene::primitives::{height_field, icosphere};
use marr_sim::scene::Scene;
use marr_sim::sensor::{NoiseModel, SimSensor};
use std::hint::black_box;
use std::time::Instant;

fn meshes() -> Vec<(&'static str, TriangleMesh, Isometry3<f64>)> {
    // Sphere of radius 1 m filling most of the view from 2.5 m.
    let sphere = icosphere(1.0, 8);
    let sphere_view = Isometry3::translation(0.0, 0.0, -2.5);
    // Rolling terrain 4 m x 4 m, 708 x 708 vertices, seen obliquely from 2 m above.
    let terrain = height_field(-2.0, 2.0, -2.0, 2.0, 708, 708, |x, y| {
        0.1 * (3.0 * x).sin() * (2.0 * y).cos() + 0.03 * (11.0 * x + 7.0 * y).sin()
    });
    let terrain_view = look_at(
        &Point3::new(0.0, -1.5, 2.0),
        &Point3::new(0.0, 0.3, 0.0),
        &Vector3::z(),
    );
    vec![
        ("icosphere_1.31M", sphere, sphere_view),
        ("terrain_1.0M", terrain, terrain_view),
    ]
}

fn bench(c: &mut Criterion) {
    let sensor = SimSensor::PRIMESENSE_VGA;
    let rays = 640 * 480;
    let mut group = c.benchmark_group("raycast");
    group.sample_size(10);
    group.throughput(Throughput::Elements(rays as u64));
    for (name, mesh, pose) in meshes() {
        let t0 = Instant::now();
        let bvh = Bvh::build(&mesh).unwrap();
        let build = t0.elapsed().as_secs_f64();
        let scene = Scene::single(&mesh).unwrap();
        let t0 = Instant::now();
        let scan = scene.scan(&sensor, &pose, &NoiseModel::default()).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{name}: {} triangles, {} nodes, build {build:.2} s; 640x480 scan {:.1} ms, \
             {:.2} Mrays/s, {} hits, {} threads",
            bvh.triangle_count(),
            bvh.node_count(),
            dt * 1e3,
            rays as f64 / dt / 1e6,
            scan.image.valid_count(),
            rayon::current_num_threads()
        );
        group.bench_function(format!("pinhole_640x480_{name}"), |b| {
            b.iter(|| black_box(scene.scan(&sensor, &pose, &NoiseModel::default()).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
