//! PCD header parsing with very many fields: a 200,000-field ascii file with one point
//! (the duplicate-name check was quadratic: 80,000 fields took 18.4 s; linear now, about
//! 0.3 s for 200,000 including the body and the 200,000 scalar fields).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use marr_io::{pcd, ReadOptions};
use std::hint::black_box;
use std::path::Path;

fn many_fields(n: usize) -> Vec<u8> {
    let mut names: Vec<String> = ["x", "y", "z"].map(String::from).to_vec();
    names.extend((3..n).map(|i| format!("f{i}")));
    let rep = |v: &str| vec![v; n].join(" ");
    format!(
        "VERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n{}\n",
        names.join(" "),
        rep("4"),
        rep("F"),
        rep("1"),
        rep("0")
    )
    .into_bytes()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("pcd_many_fields");
    g.sample_size(10);
    for n in [20_000, 200_000] {
        let f = many_fields(n);
        g.throughput(Throughput::Bytes(f.len() as u64));
        g.bench_function(format!("header_{n}_fields"), |b| {
            b.iter(|| pcd::read_header(black_box(&f), Path::new("f.pcd")).expect("parses"))
        });
        g.bench_function(format!("read_{n}_fields"), |b| {
            b.iter(|| {
                pcd::read(black_box(&f), Path::new("f.pcd"), &ReadOptions::default())
                    .expect("reads")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
