//! OFF: variants, comments, counts on the keyword line, errors with lines, round trips.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_geom::{Point3, PointCloud, TriangleMesh, Vector3};
use marr_io::{off, Document, Geometry, IoError, Location, ReadOptions, WriteOptions};
use proptest::prelude::*;
use std::path::Path;

fn read(s: &[u8]) -> Result<Document, IoError> {
    off::read(s, Path::new("t.off"), &ReadOptions::default())
}

const QUAD: &str =
    "OFF\n# a comment\n4 1 0\n0 0 0\n1 0 0 # trailing\n\n1 1 0\n0 1 0\n4 0 1 2 3 255 0 0\n";

#[test]
fn quad_with_comments_and_face_colour() {
    let Geometry::Mesh(m) = read(QUAD.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(m.vertices.len(), 4);
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
}

#[test]
fn counts_on_the_keyword_line_and_modelnet_glued_header() {
    for s in [
        "OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
        "OFF3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
    ] {
        let Geometry::Mesh(m) = read(s.as_bytes()).unwrap().geometry else {
            panic!("{s}")
        };
        assert_eq!(m.faces, vec![[0, 1, 2]], "{s}");
    }
}

#[test]
fn coff_noff_cnoff() {
    let s = "COFF\n3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0\n0 1 0 0 0 255 128\n3 0 1 2\n";
    let Geometry::Mesh(m) = read(s.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(
        m.vertex_colors.unwrap(),
        vec![[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 128]]
    );
    let s = "COFF\n3 1 0\n0 0 0 1.0 0 0\n1 0 0 0 0.5 0\n0 1 0 0 0 1\n3 0 1 2\n";
    let Geometry::Mesh(m) = read(s.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(
        m.vertex_colors.unwrap()[1],
        [0, 128, 0, 255],
        "float colours scale by 255"
    );
    let s = "NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n";
    let Geometry::Mesh(m) = read(s.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(m.vertex_normals.unwrap(), vec![Vector3::z(); 3]);
    let s = "CNOFF\n3 0 0\n0 0 0 0 0 1 1 2 3 4\n1 0 0 0 0 1 1 2 3 4\n0 1 0 0 0 1 1 2 3 4\n";
    let Geometry::Cloud(c) = read(s.as_bytes()).unwrap().geometry else {
        panic!("no faces: a cloud")
    };
    assert_eq!(c.colors.unwrap()[2], [1, 2, 3, 4]);
    assert_eq!(c.normals.unwrap()[0], Vector3::z());
}

#[test]
fn lies_and_garbage_are_errors() {
    let big = QUAD.replace("4 1 0", "1000000000000 1 0");
    assert!(matches!(
        read(big.as_bytes()),
        Err(IoError::Parse {
            location: Location::Line(3),
            ..
        })
    ));
    let many_faces = QUAD.replace("4 1 0", "4 1000000000000 0");
    assert!(read(many_faces.as_bytes()).is_err());
    let oob = QUAD.replace("4 0 1 2 3 255", "4 0 1 2 7 255");
    match read(oob.as_bytes()).unwrap_err() {
        IoError::Parse {
            location: Location::Line(9),
            message,
            ..
        } => assert!(message.contains('7'), "{message}"),
        e => panic!("{e}"),
    }
    assert!(
        read(QUAD.replace("4 0 1 2 3 255 0 0", "5 0 1 2 3").as_bytes()).is_err(),
        "short face"
    );
    assert!(
        read(QUAD.replace("1 1 0\n", "1 1\n").as_bytes()).is_err(),
        "short vertex"
    );
    assert!(read(b"").is_err());
    assert!(read(b"# nothing\n").is_err());
    assert!(read(b"OFF\n").is_err());
    assert!(matches!(
        read(b"4OFF\n1 0 0\n0 0 0 1\n"),
        Err(IoError::Unsupported { .. })
    ));
    assert!(read(b"PLY\n").is_err());
    let nan = "OFF\n1 0 0\nnan -inf 0\n";
    let Geometry::Cloud(c) = read(nan.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert!(c.points[0].x.is_nan() && c.points[0].y == f64::NEG_INFINITY);
    for cut in 0..QUAD.len() {
        let _ = read(&QUAD.as_bytes()[..cut]);
    }
}

fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>().prop_filter("finite", |x| x.is_finite()),
        -1e3f64..1e3
    ]
}

fn any_mesh() -> impl Strategy<Value = TriangleMesh> {
    (1usize..30).prop_flat_map(|n| {
        let v = proptest::collection::vec(
            (coord(), coord(), coord()).prop_map(|(x, y, z)| Point3::new(x, y, z)),
            n,
        );
        let f = proptest::collection::vec([0..n as u32, 0..n as u32, 0..n as u32], 0..40);
        let nrm = proptest::option::of(proptest::collection::vec(
            (coord(), coord(), coord()).prop_map(|(a, b, c)| Vector3::new(a, b, c)),
            n,
        ));
        let col = proptest::option::of(proptest::collection::vec(any::<[u8; 4]>(), n));
        (v, f, nrm, col).prop_map(
            |(vertices, faces, vertex_normals, vertex_colors)| TriangleMesh {
                vertices,
                faces,
                vertex_normals,
                vertex_colors,
                ..Default::default()
            },
        )
    })
}

proptest! {
    #[test]
    fn round_trip_is_exact(m in any_mesh()) {
        let mut out = Vec::new();
        off::write(&Document::new(Geometry::Mesh(m.clone())), &WriteOptions::default(), &mut out, Path::new("o.off")).unwrap();
        match read(&out).unwrap().geometry {
            Geometry::Mesh(back) => prop_assert_eq!(back, m),
            Geometry::Cloud(c) => {
                prop_assert!(m.faces.is_empty());
                prop_assert_eq!(c, PointCloud { points: m.vertices, normals: m.vertex_normals, colors: m.vertex_colors, ..Default::default() });
            }
            Geometry::Range(_) => prop_assert!(false),
        }
    }

    #[test]
    fn corruption_never_panics(edits in proptest::collection::vec((0usize..200, any::<u8>()), 1..12)) {
        let mut b = QUAD.as_bytes().to_vec();
        for (i, v) in edits {
            let n = b.len();
            b[i % n] = v;
        }
        let _ = read(&b);
    }
}
