//! Legacy VTK: malformed input gives typed errors with lines, never a panic.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_io::{vtk, Geometry, IoError, Location, ReadOptions};
use proptest::prelude::*;
use std::path::Path;

fn read(s: &[u8]) -> Result<marr_io::Document, IoError> {
    vtk::read(s, Path::new("t.vtk"), &ReadOptions::default())
}

const QUAD: &str = "# vtk DataFile Version 3.0\nquad\nASCII\nDATASET POLYDATA\nPOINTS 4 float\n0 0 0 1 0 0 1 1 0 0 1 0\nPOLYGONS 1 5\n4 0 1 2 3\n";

#[test]
fn quad_is_fan_triangulated() {
    let d = read(QUAD.as_bytes()).unwrap();
    assert_eq!(d.meta.comments, vec!["quad".to_string()]);
    let Geometry::Mesh(m) = d.geometry else {
        panic!()
    };
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
}

#[test]
fn version5_offsets_layout() {
    let s = "# vtk DataFile Version 5.1\nq\nASCII\nDATASET POLYDATA\nPOINTS 4 float\n0 0 0 1 0 0 1 1 0 0 1 0\nPOLYGONS 2 4\nOFFSETS vtktypeint64\n0 4\nCONNECTIVITY vtktypeint64\n0 1 2 3\n";
    let Geometry::Mesh(m) = read(s.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
}

#[test]
fn vertices_only_is_a_cloud_and_strips_unroll() {
    let s = "# vtk DataFile Version 3.0\nv\nASCII\nDATASET POLYDATA\nPOINTS 2 double\n0 0 nan 1 inf 0\nVERTICES 2 4\n1 0\n1 1\n";
    let Geometry::Cloud(c) = read(s.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(c.len(), 2);
    assert!(
        c.points[0].z.is_nan() && c.points[1].y.is_infinite(),
        "NaN/inf read as-is"
    );
    let s = "# vtk DataFile Version 3.0\nv\nASCII\nDATASET POLYDATA\nPOINTS 4 float\n0 0 0 1 0 0 0 1 0 1 1 0\nTRIANGLE_STRIPS 1 5\n4 0 1 2 3\n";
    let Geometry::Mesh(m) = read(s.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(m.faces, vec![[0, 1, 2], [2, 1, 3]]);
}

#[test]
fn lies_and_garbage_are_errors() {
    let big = QUAD.replace("POINTS 4", "POINTS 1000000000000");
    assert!(matches!(
        read(big.as_bytes()),
        Err(IoError::Parse {
            location: Location::Line(5),
            ..
        })
    ));
    let cells = QUAD.replace("POLYGONS 1 5", "POLYGONS 1000000000000 1000000000000");
    assert!(read(cells.as_bytes()).is_err());
    let oob = QUAD.replace("4 0 1 2 3", "4 0 1 2 9");
    match read(oob.as_bytes()).unwrap_err() {
        IoError::Parse {
            location: Location::Line(7),
            message,
            ..
        } => assert!(message.contains('9'), "{message}"),
        e => panic!("{e}"),
    }
    let lie = QUAD.replace("POLYGONS 1 5", "POLYGONS 1 4");
    assert!(read(lie.as_bytes()).is_err());
    assert!(read(b"").is_err());
    assert!(read(b"# vtk DataFile Version 3.0\nx\nBINARY\nDATASET POLYDATA\n").is_err());
    assert!(read(b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET STRUCTURED_GRID\n").is_err());
    assert!(read(b"hello").is_err());
    for cut in 0..QUAD.len() {
        let _ = read(&QUAD.as_bytes()[..cut]);
    }
}

proptest! {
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
