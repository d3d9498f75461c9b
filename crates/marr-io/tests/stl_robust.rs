//! STL: malformed input gives typed errors, never a panic; write -> read round trips.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_geom::{Point3, TriangleMesh};
use marr_io::{stl, Document, Encoding, Geometry, IoError, Location, ReadOptions, WriteOptions};
use proptest::prelude::*;
use std::path::Path;

fn read(b: &[u8]) -> Result<Document, IoError> {
    stl::read(b, Path::new("t.stl"), &ReadOptions::default())
}

fn binary(tris: &[[[f32; 3]; 3]], claimed: u32) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b[..5].copy_from_slice(b"solid");
    b.extend_from_slice(&claimed.to_le_bytes());
    for t in tris {
        b.extend_from_slice(&[0u8; 12]);
        for v in t {
            for c in v {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0xAB, 0xCD]);
    }
    b
}

const TET: [[[f32; 3]; 3]; 4] = [
    [[0., 0., 0.], [0., 1., 0.], [1., 0., 0.]],
    [[0., 0., 0.], [1., 0., 0.], [0., 0., 1.]],
    [[1., 0., 0.], [0., 1., 0.], [0., 0., 1.]],
    [[0., 0., 0.], [0., 0., 1.], [0., 1., 0.]],
];

#[test]
fn binary_with_solid_header_welds_and_ignores_attributes() {
    let d = read(&binary(&TET, 4)).unwrap();
    let Geometry::Mesh(m) = d.geometry else {
        panic!()
    };
    assert_eq!((m.vertices.len(), m.faces.len()), (4, 4));
    assert!(m.is_watertight());
    assert_eq!(d.meta.encoding, Some(Encoding::BinaryLittleEndian));
}

#[test]
fn negative_zero_welds_with_zero() {
    let mut t = TET;
    t[1][0] = [-0.0, 0.0, -0.0];
    let Geometry::Mesh(m) = read(&binary(&t, 4)).unwrap().geometry else {
        panic!()
    };
    assert_eq!(m.vertices.len(), 4);
}

#[test]
fn lying_counts_and_truncation_are_errors() {
    let full = binary(&TET, 4);
    for claimed in [3u32, 5, u32::MAX] {
        let e = read(&binary(&TET, claimed)).unwrap_err();
        assert!(
            matches!(
                e,
                IoError::Parse {
                    location: Location::Byte(80),
                    ..
                }
            ),
            "{e}"
        );
    }
    for cut in [0usize, 10, 83, 84, 100, full.len() - 1] {
        assert!(read(&full[..cut]).is_err(), "truncated at {cut}");
    }
}

#[test]
fn nan_coordinates_read_as_is() {
    let mut t = TET;
    t[0][0] = [f32::NAN, f32::INFINITY, 0.0];
    let Geometry::Mesh(m) = read(&binary(&t, 4)).unwrap().geometry else {
        panic!()
    };
    assert!(m.vertices.iter().any(|p| p.x.is_nan()));
    assert!(m.vertices.iter().any(|p| p.y.is_infinite()));
}

#[test]
fn ascii_errors_name_the_line() {
    let bad = "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 zz\n";
    match read(bad.as_bytes()).unwrap_err() {
        IoError::Parse {
            location: Location::Line(5),
            message,
            ..
        } => assert!(message.contains("zz")),
        e => panic!("{e}"),
    }
    let open = "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n";
    assert!(read(open.as_bytes()).is_err(), "unterminated facet");
    let two =
        "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\n";
    assert!(matches!(
        read(two.as_bytes()),
        Err(IoError::Parse {
            location: Location::Line(7),
            ..
        })
    ));
    assert!(read(b"").is_err());
    assert!(read(b"   \n").is_err());
    assert!(read(b"solid x\nhello world\n").is_err());
}

#[test]
fn ascii_and_binary_write_round_trip() {
    let Geometry::Mesh(m) = read(&binary(&TET, 4)).unwrap().geometry else {
        panic!()
    };
    for enc in [Encoding::Ascii, Encoding::BinaryLittleEndian] {
        let mut out = Vec::new();
        let opts = WriteOptions {
            encoding: enc,
            ..Default::default()
        };
        stl::write(
            &Document::new(Geometry::Mesh(m.clone())),
            &opts,
            &mut out,
            Path::new("o.stl"),
        )
        .unwrap();
        if enc == Encoding::BinaryLittleEndian {
            assert_eq!(out.len(), 84 + 50 * 4);
            assert!(
                !out.starts_with(b"solid"),
                "binary header must not start with solid"
            );
        }
        let Geometry::Mesh(back) = read(&out).unwrap().geometry else {
            panic!()
        };
        assert_eq!(back, m, "{enc:?} round trip");
    }
}

#[test]
fn clouds_cannot_be_written() {
    let d = Document::new(Geometry::Cloud(marr_geom::PointCloud::from_points(vec![
        Point3::origin(),
    ])));
    let e = stl::write(
        &d,
        &WriteOptions::default(),
        &mut Vec::new(),
        Path::new("o.stl"),
    )
    .unwrap_err();
    assert!(matches!(e, IoError::CannotWrite { .. }));
}

/// A random soup of triangles with vertices on a coarse grid (so some are shared).
fn soup() -> impl Strategy<Value = TriangleMesh> {
    let v = (-20i32..20, -20i32..20, -20i32..20)
        .prop_map(|(x, y, z)| Point3::new(x as f64 * 0.37, y as f64 * 1.1, z as f64 * 0.013));
    proptest::collection::vec([v.clone(), v.clone(), v], 1..40).prop_map(|tris| {
        let mut m = TriangleMesh::default();
        for t in tris {
            let b = m.vertices.len() as u32;
            m.vertices.extend(t);
            m.faces.push([b, b + 1, b + 2]);
        }
        m
    })
}

/// Exact welding in first-appearance order, the reader's contract.
fn weld_exact(m: &TriangleMesh) -> TriangleMesh {
    let mut out = TriangleMesh::default();
    let mut map = std::collections::HashMap::new();
    for f in &m.faces {
        let mut g = [0u32; 3];
        for k in 0..3 {
            let p = m.vertices[f[k] as usize];
            let key = (p.x.to_bits(), p.y.to_bits(), p.z.to_bits());
            g[k] = *map.entry(key).or_insert_with(|| {
                out.vertices.push(p);
                (out.vertices.len() - 1) as u32
            });
        }
        out.faces.push(g);
    }
    out
}

proptest! {
    #[test]
    fn write_read_round_trip(m in soup(), ascii in any::<bool>()) {
        // f32 precision for binary: round the input to f32 first.
        let mut m = m;
        if !ascii {
            m.vertices.iter_mut().for_each(|p| p.coords = p.coords.map(|c| c as f32 as f64));
        }
        let enc = if ascii { Encoding::Ascii } else { Encoding::BinaryLittleEndian };
        let mut out = Vec::new();
        let opts = WriteOptions { encoding: enc, ..Default::default() };
        stl::write(&Document::new(Geometry::Mesh(m.clone())), &opts, &mut out, Path::new("o.stl")).unwrap();
        let Geometry::Mesh(back) = read(&out).unwrap().geometry else { panic!() };
        prop_assert_eq!(back, weld_exact(&m));
    }

    #[test]
    fn corruption_never_panics(seed in proptest::collection::vec((0usize..400, any::<u8>()), 1..20), ascii in any::<bool>()) {
        let Geometry::Mesh(m) = read(&binary(&TET, 4)).unwrap().geometry else { panic!() };
        let enc = if ascii { Encoding::Ascii } else { Encoding::BinaryLittleEndian };
        let mut out = Vec::new();
        stl::write(&Document::new(Geometry::Mesh(m)), &WriteOptions { encoding: enc, ..Default::default() }, &mut out, Path::new("o.stl")).unwrap();
        for (i, b) in seed {
            let n = out.len();
            out[i % n] = b;
        }
        let _ = read(&out);
        let _ = read(&out[..out.len() / 2]);
    }
}
