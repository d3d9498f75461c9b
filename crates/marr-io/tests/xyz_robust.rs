//! XYZ / PTS: column layouts, count lines, separators, errors with lines, exact round trip.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_geom::{Point3, PointCloud, Vector3};
use marr_io::{
    read_bytes, xyz, Document, Format, Geometry, IoError, Location, ReadOptions, WriteOptions,
};
use proptest::prelude::*;
use std::path::Path;

fn read(s: &[u8]) -> Result<PointCloud, IoError> {
    match xyz::read(s, Path::new("t.xyz"), &ReadOptions::default())?.geometry {
        Geometry::Cloud(c) => Ok(c),
        g => panic!("expected a cloud, got {}", g.kind()),
    }
}

#[test]
fn layouts() {
    let c = read(b"1 2 3\n4,5,6\n7;8;9\n").unwrap();
    assert_eq!(c.points[2], Point3::new(7.0, 8.0, 9.0));
    let c = read(b"0 0 0 0 0 1\n1 0 0 0.6 0.8 0\n").unwrap();
    assert_eq!(c.normals.unwrap()[1], Vector3::new(0.6, 0.8, 0.0));
    let c = read(b"0 0 0 255 0 10\n1 0 0 3 4 5\n").unwrap();
    assert!(c.normals.is_none());
    assert_eq!(c.colors.unwrap()[0], [255, 0, 10, 255]);
    let c = read(b"0 0 0 0.5 0.25 1\n1 0 0 0.1 0.1 0.1\n").unwrap();
    assert_eq!(c.colors.unwrap()[0], [128, 64, 255, 255]);
    let c = read(b"0 0 0 7.5\n").unwrap();
    assert_eq!(c.scalar("intensity").unwrap().values, vec![7.5]);
    let c = read(b"0 0 0 1 0 0 10 20 30\n").unwrap();
    assert_eq!(
        (c.normals.unwrap()[0], c.colors.unwrap()[0]),
        (Vector3::x(), [10, 20, 30, 255])
    );
    let c = read(b"0 0 0 10 20 30 0 1 0\n").unwrap();
    assert_eq!(
        (c.normals.unwrap()[0], c.colors.unwrap()[0]),
        (Vector3::y(), [10, 20, 30, 255])
    );
    let c = read(b"0 0 0 5 6 7 8 9\n").unwrap();
    assert_eq!(c.scalar("field_7").unwrap().values, vec![9.0]);
}

#[test]
fn leica_pts_with_count_lines() {
    let s =
        b"3\n0.1 0.2 0.3 -1200 10 20 30\n1 2 3 45 0 0 0\n2 3 4 -7 255 255 255\n1\n9 9 9 0 1 1 1\n";
    let d = read_bytes(s, Path::new("scan.pts"), &ReadOptions::default()).unwrap();
    assert_eq!(d.meta.format, Some(Format::Xyz));
    let Geometry::Cloud(c) = d.geometry else {
        panic!()
    };
    assert_eq!(c.len(), 4, "two scans, count lines skipped");
    assert_eq!(
        c.scalar("intensity").unwrap().values,
        vec![-1200.0, 45.0, -7.0, 0.0]
    );
    assert_eq!(c.colors.unwrap()[0], [10, 20, 30, 255]);
}

#[test]
fn errors_name_the_line() {
    assert!(matches!(
        read(b"1 2 3\n4 5\n"),
        Err(IoError::Parse {
            location: Location::Line(2),
            ..
        })
    ));
    assert!(matches!(
        read(b"# c\n1 2 x\n"),
        Err(IoError::Parse {
            location: Location::Line(2),
            ..
        })
    ));
    assert!(matches!(
        read(b"1 2\n"),
        Err(IoError::Parse {
            location: Location::Line(1),
            ..
        })
    ));
    assert!(read(b"").is_err());
    assert!(read(b"\n\n# only comments\n").is_err());
    assert!(
        read(b"1000000000000\n").is_err(),
        "a count line and no point"
    );
    assert!(read(b"\x00\xff\xfe").is_err());
    // A 1-column file says so instead of "empty file" (issue 19).
    let e = read(b"3\n17\n42\n").unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            IoError::Parse {
                location: Location::Line(1),
                ..
            }
        ) && msg.contains("1 column")
            && msg.contains("3 rows")
            && !msg.contains("empty"),
        "{msg}"
    );
    let c = read(b"nan inf -inf\n").unwrap();
    assert!(c.points[0].x.is_nan() && c.points[0].y.is_infinite());
}

fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>().prop_filter("finite", |x| x.is_finite()),
        -1e3f64..1e3,
        Just(0.0)
    ]
}

fn unit() -> impl Strategy<Value = Vector3<f64>> {
    (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
        .prop_filter("non-zero", |(a, b, c)| a * a + b * b + c * c > 1e-6)
        .prop_map(|(a, b, c)| Vector3::new(a, b, c).normalize())
}

proptest! {
    #[test]
    fn round_trip_is_exact(pts in proptest::collection::vec(((coord(), coord(), coord()), unit()), 1..60), with_normals in any::<bool>()) {
        let c = PointCloud {
            points: pts.iter().map(|((x, y, z), _)| Point3::new(*x, *y, *z)).collect(),
            normals: with_normals.then(|| pts.iter().map(|(_, n)| *n).collect()),
            ..Default::default()
        };
        let mut out = Vec::new();
        xyz::write(&Document::new(Geometry::Cloud(c.clone())), &WriteOptions::default(), &mut out, Path::new("o.xyz")).unwrap();
        prop_assert_eq!(read(&out).unwrap(), c);
    }

    #[test]
    fn corruption_never_panics(edits in proptest::collection::vec((0usize..200, any::<u8>()), 1..12)) {
        let mut b = b"3\n0.1 0.2 0.3 1 0 0\n1e3 -2 3 0 1 0\n4,5,6,0,0,1\n".to_vec();
        for (i, v) in edits {
            let n = b.len();
            b[i % n] = v;
        }
        let _ = read(&b);
    }
}
