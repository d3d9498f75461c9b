//! PLY read throughput: a generated 1M-vertex cloud (x y z nx ny nz float) in binary and
//! ascii. Prints MB/s (criterion also reports bytes/s through `Throughput::Bytes`).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use marr_geom::{Point3, PointCloud, Vector3};
use marr_io::{ply, Document, Encoding, Geometry, ReadOptions, WriteOptions};
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

fn cloud(n: usize) -> PointCloud {
    // deterministic, f32-representable (so the writer picks `float`): a noisy sphere
    let mut points = Vec::with_capacity(n);
    let mut normals = Vec::with_capacity(n);
    for i in 0..n {
        let t = i as f64 * 0.618_033_988_75;
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let v = Vector3::new(
            r * (t * std::f64::consts::TAU).cos(),
            r * (t * std::f64::consts::TAU).sin(),
            z,
        );
        let p = v * 0.1;
        points.push(Point3::new(
            f64::from(p.x as f32),
            f64::from(p.y as f32),
            f64::from(p.z as f32),
        ));
        normals.push(Vector3::new(
            f64::from(v.x as f32),
            f64::from(v.y as f32),
            f64::from(v.z as f32),
        ));
    }
    PointCloud {
        points,
        normals: Some(normals),
        ..Default::default()
    }
}

fn file(n: usize, encoding: Encoding) -> Vec<u8> {
    let doc = Document::new(Geometry::Cloud(cloud(n)));
    let mut out = Vec::new();
    ply::write(
        &doc,
        &WriteOptions {
            encoding,
            ..Default::default()
        },
        &mut out,
        Path::new("bench.ply"),
    )
    .expect("writes");
    out
}

fn bench(c: &mut Criterion) {
    let n = 1_000_000;
    for (name, enc) in [
        ("binary_le", Encoding::BinaryLittleEndian),
        ("ascii", Encoding::Ascii),
    ] {
        let bytes = file(n, enc);
        // a quick stand-alone figure, printed once
        let reps = if enc == Encoding::Ascii { 3 } else { 10 };
        let t = Instant::now();
        for _ in 0..reps {
            let d =
                ply::read(&bytes, Path::new("bench.ply"), &ReadOptions::default()).expect("reads");
            black_box(d);
        }
        let s = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "ply_read/{name}: {} vertices, {:.1} MB in {:.1} ms = {:.0} MB/s",
            n,
            bytes.len() as f64 / 1e6,
            s * 1e3,
            bytes.len() as f64 / 1e6 / s
        );
        let mut g = c.benchmark_group("ply_read");
        g.throughput(Throughput::Bytes(bytes.len() as u64));
        g.sample_size(10);
        g.bench_function(name, |b| {
            b.iter(|| {
                ply::read(
                    black_box(&bytes),
                    Path::new("bench.ply"),
                    &ReadOptions::default(),
                )
                .expect("reads")
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
