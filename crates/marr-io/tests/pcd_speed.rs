//! Throughput of the PCD reader on real files (run with
//! `cargo test --release -p marr-io --test pcd_speed -- --ignored --nocapture`).
//! Prints MB/s; asserts only that re-encoded files read back to the same geometry.

use marr_io::{pcd, read_path, Document, Encoding, ReadOptions, WriteOptions};
use std::path::Path;
use std::time::Instant;

fn best_of<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
#[ignore]
fn pcd_read_throughput() {
    for rel in ["pcl-test/cturtle.pcd", "pcl-test/office1.pcd"] {
        let Some(path) = marr_testkit::data_path(rel) else {
            return;
        };
        let doc = read_path(&path, &ReadOptions::default()).unwrap();
        for enc in [
            Encoding::BinaryCompressed,
            Encoding::BinaryLittleEndian,
            Encoding::Ascii,
        ] {
            let mut buf = Vec::new();
            let opts = WriteOptions {
                encoding: enc,
                ..Default::default()
            };
            let tw = best_of(3, || {
                buf.clear();
                pcd::write(
                    &Document::new(doc.geometry.clone()),
                    &opts,
                    &mut buf,
                    Path::new("x.pcd"),
                )
                .unwrap();
            });
            let p = Path::new("x.pcd");
            let mut back = None;
            let tr = best_of(5, || {
                back = Some(pcd::read(&buf, p, &ReadOptions::default()).unwrap())
            });
            let back = back.unwrap();
            match (&back.geometry, &doc.geometry) {
                (marr_io::Geometry::Cloud(a), marr_io::Geometry::Cloud(b)) => {
                    assert_eq!(a, b, "{rel} {enc:?}")
                }
                (marr_io::Geometry::Range(a), marr_io::Geometry::Range(b)) => {
                    assert_eq!(a.valid, b.valid, "{rel} {enc:?}");
                    assert_eq!(a.colors, b.colors, "{rel} {enc:?}");
                }
                _ => panic!("{rel}: geometry kind changed"),
            }
            let n = back.geometry.to_cloud().len().max(1);
            println!(
                "{rel} {enc:?}: {} bytes, read {:.2} ms = {:.0} MB/s of file ({:.1} Mpts/s), write {:.2} ms",
                buf.len(),
                tr * 1e3,
                buf.len() as f64 / tr / 1e6,
                n as f64 / tr / 1e6,
                tw * 1e3
            );
        }
    }
}
