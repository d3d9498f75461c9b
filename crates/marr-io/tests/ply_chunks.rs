//! Chunked reading of binary PLY clouds (`marr_io::ply::VertexChunks`) against the
//! whole-file reader, and the files it must leave to that reader.
#![allow(clippy::unwrap_used)]

use marr_geom::{Point3, PointCloud, ScalarField, ScalarKind, Vector3};
use marr_io::ply::VertexChunks;
use marr_io::{read_path, Document, Encoding, Geometry, LengthUnit, ReadOptions, WriteOptions};
use std::path::{Path, PathBuf};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("marr-ply-chunks-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn cloud(n: usize) -> PointCloud {
    let f = |i: usize, k: f64| ((i as f64 * 0.618_034 + k).fract() - 0.5) * 3.0;
    let mut c = PointCloud::from_points(
        (0..n)
            .map(|i| Point3::new(f(i, 0.1), f(i, 0.2), f(i, 0.3)))
            .collect(),
    );
    c.points[5] = Point3::new(f64::NAN, 1.0, 2.0);
    c.normals = Some(
        (0..n)
            .map(|i| Vector3::new(f(i, 0.4), f(i, 0.5), 1.0).normalize())
            .collect(),
    );
    c.colors = Some((0..n).map(|i| [(i % 256) as u8, 3, 200, 255]).collect());
    c.scalars.push(ScalarField {
        name: "intensity".into(),
        kind: ScalarKind::F32,
        values: (0..n).map(|i| (i % 97) as f64).collect(),
    });
    c
}

fn write(c: &PointCloud, path: &Path, encoding: Encoding) {
    let doc = Document::new(Geometry::Cloud(c.clone()));
    let opts = WriteOptions {
        encoding,
        overwrite: true,
        ..Default::default()
    };
    marr_io::write_path(&doc, path, &opts).unwrap();
}

fn chunked(path: &Path, opts: &ReadOptions, chunk: usize) -> PointCloud {
    let mut r = VertexChunks::open(path, opts).unwrap().unwrap();
    let mut all: Option<PointCloud> = None;
    let mut chunks = 0;
    while let Some(doc) = r.next_chunk(chunk).unwrap() {
        let Geometry::Cloud(c) = doc.geometry else {
            panic!("a chunk is not a cloud")
        };
        chunks += 1;
        all = Some(match all {
            None => c,
            Some(mut a) => {
                a.points.extend(c.points);
                a.normals.as_mut().unwrap().extend(c.normals.unwrap());
                a.colors.as_mut().unwrap().extend(c.colors.unwrap());
                for (s, t) in a.scalars.iter_mut().zip(c.scalars) {
                    s.values.extend(t.values);
                }
                a
            }
        });
    }
    assert_eq!(chunks, r.len().div_ceil(chunk as u64) as usize);
    assert_eq!(r.read_so_far(), r.len());
    all.unwrap()
}

#[test]
fn chunks_equal_the_whole_file() {
    let c = cloud(1000);
    for enc in [Encoding::BinaryLittleEndian, Encoding::BinaryBigEndian] {
        let p = temp(&format!("cloud-{enc:?}.ply"));
        write(&c, &p, enc);
        for opts in [
            ReadOptions::default(),
            ReadOptions {
                unit: Some(LengthUnit::Millimetre),
                ..Default::default()
            },
        ] {
            let Geometry::Cloud(whole) = read_path(&p, &opts).unwrap().geometry else {
                panic!("not a cloud")
            };
            for chunk in [1, 7, 1000, 5000] {
                // Compared through their debug text: the cloud holds a NaN point.
                let got = chunked(&p, &opts, chunk);
                assert!(
                    format!("{got:?}") == format!("{whole:?}"),
                    "{enc:?}, chunks of {chunk}: the chunks differ from the whole file"
                );
            }
        }
    }
}

#[test]
fn other_files_are_left_to_the_whole_reader() {
    let c = cloud(50);
    let opts = ReadOptions::default();
    // ASCII.
    let p = temp("ascii.ply");
    write(&c, &p, Encoding::Ascii);
    assert!(VertexChunks::open(&p, &opts).unwrap().is_none());
    // A mesh (a face element).
    let p = temp("mesh.ply");
    let m = marr_geom::TriangleMesh {
        vertices: c.points[6..9].to_vec(),
        faces: vec![[0, 1, 2]],
        ..Default::default()
    };
    marr_io::write_path(
        &Document::new(Geometry::Mesh(m)),
        &p,
        &WriteOptions {
            overwrite: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(VertexChunks::open(&p, &opts).unwrap().is_none());
    // Truncated by one byte, and one byte too long: the whole reader reports these.
    let p = temp("cut.ply");
    write(&c, &p, Encoding::BinaryLittleEndian);
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 1]).unwrap();
    assert!(VertexChunks::open(&p, &opts).unwrap().is_none());
    assert!(read_path(&p, &opts).is_err());
    let mut longer = bytes.clone();
    longer.push(0);
    std::fs::write(&p, &longer).unwrap();
    assert!(VertexChunks::open(&p, &opts).unwrap().is_none());
    // Not a PLY at all, and a missing file.
    std::fs::write(&p, b"0 0 0\n1 1 1\n").unwrap();
    assert!(VertexChunks::open(&p, &opts).unwrap().is_none());
    assert!(VertexChunks::open(&temp("missing.ply"), &opts).is_err());
}

#[test]
fn empty_cloud_has_no_chunk() {
    let p = temp("empty.ply");
    std::fs::write(
        &p,
        b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    )
    .unwrap();
    let mut r = VertexChunks::open(&p, &ReadOptions::default())
        .unwrap()
        .unwrap();
    assert!(r.is_empty());
    assert!(r.next_chunk(10).unwrap().is_none());
}
