//! PLY reader on malformed input: typed errors with positions, never a panic or a blind
//! allocation.

use marr_geom::{Point3, PointCloud};
use marr_io::{ply, Document, Encoding, Geometry, IoError, Location, ReadOptions, WriteOptions};
use std::path::Path;

fn read(bytes: &[u8]) -> Result<Document, IoError> {
    marr_io::read_bytes(bytes, Path::new("t.ply"), &ReadOptions::default())
}

fn location(e: &IoError) -> Location {
    match e {
        IoError::Parse { location, .. } => *location,
        other => panic!("expected IoError::Parse, got {other:?}"),
    }
}

fn cloud_file(n: usize, encoding: Encoding) -> Vec<u8> {
    let pts = (0..n)
        .map(|i| Point3::new(i as f64 * 0.5, 1.0 + i as f64, -2.0))
        .collect();
    let doc = Document::new(Geometry::Cloud(PointCloud::from_points(pts)));
    let mut out = Vec::new();
    ply::write(
        &doc,
        &WriteOptions {
            encoding,
            ..Default::default()
        },
        &mut out,
        Path::new("t.ply"),
    )
    .expect("writes");
    out
}

const ASCII_HEAD: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n";

#[test]
fn truncated_binary_reports_byte_offset() {
    let full = cloud_file(10, Encoding::BinaryLittleEndian);
    let header_len = full
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("header")
        + 11;
    assert_eq!(full.len(), header_len + 10 * 12, "10 float xyz records");
    // cut in the middle of the 8th record: the count check fires first, at the body start
    let e = read(&full[..full.len() - 30]).unwrap_err();
    assert_eq!(location(&e), Location::Byte(header_len as u64), "{e}");
    assert!(e.to_string().contains("only 90 bytes remain"), "{e}");
}

#[test]
fn truncated_binary_face_list_reports_byte_offset() {
    // one triangle claimed, list count present but only two of three indices
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    let body_start = b.len();
    b.extend(std::iter::repeat_n(0u8, 36));
    b.push(3);
    b.extend(0i32.to_le_bytes());
    b.extend(1i32.to_le_bytes());
    let e = read(&b).unwrap_err();
    assert_eq!(
        location(&e),
        Location::Byte((body_start + 36 + 1 + 8) as u64),
        "{e}"
    );
    assert!(e.to_string().contains("ends early"), "{e}");
}

#[test]
fn truncated_ascii_reports_line() {
    let text = format!("{ASCII_HEAD}0 0 0\n1 1 1\n2 2\n");
    let e = read(text.as_bytes()).unwrap_err();
    assert_eq!(location(&e), Location::Line(10), "{e}");
    assert!(e.to_string().contains("ends early"), "{e}");
}

#[test]
fn bad_ascii_value_reports_line() {
    let text = format!("{ASCII_HEAD}0 0 0\n1 x 1\n2 2 2\n");
    let e = read(text.as_bytes()).unwrap_err();
    assert_eq!(location(&e), Location::Line(9), "{e}");
}

#[test]
fn lying_counts_fail_before_allocating() {
    // 10^12 vertices: the count check rejects it before any Vec is sized from it
    let text = "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0";
    let e = read(text.as_bytes()).unwrap_err();
    assert!(
        e.to_string().contains("1000000000000 vertex records"),
        "{e}"
    );
    let text = text.replace("binary_little_endian", "ascii");
    let e = read(text.as_bytes()).unwrap_err();
    assert!(
        e.to_string().contains("1000000000000 vertex records"),
        "{e}"
    );
    // a u64 overflow of count x record size is also caught
    let text = "ply\nformat binary_big_endian 1.0\nelement vertex 18446744073709551615\nproperty double x\nproperty double y\nproperty double z\nend_header\n";
    assert!(read(text.as_bytes()).is_err());
    // faces: 2^40 claimed
    let text = "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nelement face 1099511627776\nproperty list uchar int vertex_indices\nend_header\n";
    let e = read(text.as_bytes()).unwrap_err();
    assert!(e.to_string().contains("face records"), "{e}");
}

#[test]
fn more_vertices_claimed_than_present() {
    let mut full = cloud_file(100, Encoding::BinaryBigEndian);
    full.truncate(full.len() - 12);
    let e = read(&full).unwrap_err();
    assert!(e.to_string().contains("100 vertex records"), "{e}");
}

#[test]
fn face_index_out_of_range() {
    let text = format!(
        "{}0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
        ASCII_HEAD.replace(
            "end_header",
            "element face 1\nproperty list uchar int vertex_indices\nend_header"
        )
    );
    let e = read(text.as_bytes()).unwrap_err();
    assert_eq!(location(&e), Location::Line(13), "{e}"); // 9 header lines, 3 vertex lines
    assert!(e.to_string().contains("vertex index 3 out of range"), "{e}");
    let text = text.replace("3 0 1 3", "3 0 -1 2");
    assert!(read(text.as_bytes())
        .unwrap_err()
        .to_string()
        .contains("out of range"));
    // faces before vertices: checked after reading
    let text = "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n3 0 1 7\n0 0 0\n1 0 0\n0 1 0\n";
    assert!(read(text.as_bytes())
        .unwrap_err()
        .to_string()
        .contains("out of range"));
}

#[test]
fn nan_and_inf_coordinates_are_read_as_they_are() {
    let text = format!("{ASCII_HEAD}nan 0 0\ninf -inf 1\n1 2 3\n");
    let doc = read(text.as_bytes()).expect("NaN / inf are values");
    let Geometry::Cloud(c) = doc.geometry else {
        panic!("cloud expected")
    };
    assert!(c.points[0].x.is_nan());
    assert_eq!(
        (c.points[1].x, c.points[1].y),
        (f64::INFINITY, f64::NEG_INFINITY)
    );
    assert_eq!(c.points[2], Point3::new(1.0, 2.0, 3.0));
    // binary too
    let mut out = Vec::new();
    let doc = Document::new(Geometry::Cloud(c.clone()));
    ply::write(&doc, &WriteOptions::default(), &mut out, Path::new("t.ply")).expect("writes");
    let Geometry::Cloud(back) = read(&out).expect("reads").geometry else {
        panic!()
    };
    assert!(back.points[0].x.is_nan() && back.points[1].y == f64::NEG_INFINITY);
}

#[test]
fn header_errors() {
    let e = read(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n").unwrap_err();
    assert!(e.to_string().contains("no end_header"), "{e}");
    let e = read(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n0\n")
        .unwrap_err();
    assert_eq!(location(&e), Location::Line(4), "{e}");
    assert!(e.to_string().contains("unknown property type"), "{e}");
    let e = read(
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list float int x\nend_header\n0\n",
    )
    .unwrap_err();
    assert!(e.to_string().contains("list count type"), "{e}");
    let e = read(b"ply\nformat binary_middle_endian 1.0\nend_header\n").unwrap_err();
    assert_eq!(location(&e), Location::Line(2), "{e}");
    let e = read(b"ply\nelement vertex 1\nproperty float x\nend_header\n").unwrap_err();
    assert!(e.to_string().contains("no format"), "{e}");
    let e = read(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float y\nend_header\n0\n")
        .unwrap_err();
    assert!(e.to_string().contains("x, y, z"), "{e}");
    // empty file: nothing to detect
    assert!(read(b"").is_err());
    assert!(matches!(
        ply::read(b"", Path::new("t.ply"), &ReadOptions::default()),
        Err(IoError::Parse { .. })
    ));
}

#[test]
fn unknown_elements_and_lists_are_skipped_in_every_encoding() {
    use marr_geom::{ScalarField, ScalarKind};
    // build a file by hand with an unknown element holding a list, between vertex and face
    for enc in ["ascii", "binary_little_endian", "binary_big_endian"] {
        let mut b = format!(
            "ply\r\nformat {enc} 1.0\r\ncomment hello\r\nelement vertex 3\r\nproperty int16 x\r\nproperty double y\r\n\
             property list ushort uint8 junk\r\nproperty float z\r\nproperty ushort quality\r\n\
             element material 2\r\nproperty list uint int ids\r\nproperty char k\r\n\
             element face 1\r\nproperty uchar flags\r\nproperty list uint16 uint32 vertex_index\r\nproperty float red\r\nend_header\r\n"
        )
        .into_bytes();
        let big = enc == "binary_big_endian";
        macro_rules! put {
            ($v:expr) => {
                if enc == "ascii" {
                    b.extend(format!("{} ", $v).bytes());
                } else if big {
                    b.extend($v.to_be_bytes());
                } else {
                    b.extend($v.to_le_bytes());
                }
            };
        }
        for i in 0..3i16 {
            put!(i);
            put!(f64::from(i) * 0.25);
            put!(2u16);
            put!(7u8);
            put!(8u8);
            put!(-1.5f32);
            put!(100u16 + i as u16);
            if enc == "ascii" {
                b.extend(b"\r\n");
            }
        }
        for m in 0..2u32 {
            put!(m);
            for _ in 0..m {
                put!(-5i32);
            }
            put!(-3i8);
        }
        put!(9u8);
        put!(4u16);
        for i in [0u32, 1, 2, 1] {
            put!(i);
        }
        put!(0.5f32);
        let doc = read(&b).unwrap_or_else(|e| panic!("{enc}: {e}"));
        assert_eq!(doc.meta.comments, ["hello"], "{enc}");
        let Geometry::Mesh(m) = doc.geometry else {
            panic!("{enc}: mesh expected")
        };
        assert_eq!(m.vertices[2], Point3::new(2.0, 0.5, -1.5), "{enc}");
        assert_eq!(
            m.faces,
            [[0, 1, 2], [0, 2, 1]],
            "{enc}: quad fan-triangulated"
        );
        assert_eq!(
            m.vertex_scalars,
            [ScalarField {
                name: "quality".into(),
                kind: ScalarKind::U16,
                values: vec![100.0, 101.0, 102.0]
            }],
            "{enc}"
        );
    }
}

#[test]
fn writer_refuses_inconsistent_or_unnamable_geometry() {
    use marr_geom::ScalarField;
    let mut c = PointCloud::from_points(vec![Point3::origin(); 3]);
    c.colors = Some(vec![[0, 0, 0, 255]; 2]);
    let doc = Document::new(Geometry::Cloud(c.clone()));
    let mut out = Vec::new();
    let e = ply::write(&doc, &WriteOptions::default(), &mut out, Path::new("t.ply")).unwrap_err();
    assert!(matches!(e, IoError::Geometry { .. }), "{e}");
    c.colors = None;
    for bad in ["has space", "x", "red", "label"] {
        let mut c = c.clone();
        c.scalars.push(ScalarField::new(bad, vec![1.0; 3]));
        let doc = Document::new(Geometry::Cloud(c));
        let e =
            ply::write(&doc, &WriteOptions::default(), &mut out, Path::new("t.ply")).unwrap_err();
        assert!(matches!(e, IoError::CannotWrite { .. }), "{bad}: {e}");
    }
}

#[test]
fn ascii_rows_with_surplus_values_read_the_declared_properties_with_a_warning() {
    // Before the fix the token stream misread it silently: the vertex row's surplus 0.5
    // shifted every later value (vertex 2 became (0.5, 1, 1), one face survived).
    let text = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0 0.5\n1 1 0\n0 1 0\n3 0 1 2 7 7\n3 0 2 3\n";
    let doc = read(text.as_bytes()).expect("surplus values are dropped");
    let Geometry::Mesh(m) = doc.geometry else {
        panic!("mesh expected")
    };
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.vertices[1], Point3::new(1.0, 0.0, 0.0));
    assert_eq!(doc.meta.warnings.len(), 2, "{:?}", doc.meta.warnings);
    assert!(
        doc.meta.warnings[0].starts_with("line 11: 1 vertex row(s) hold 1 value(s)"),
        "{:?}",
        doc.meta.warnings
    );
    assert!(
        doc.meta.warnings[1]
            .starts_with("line 14: 1 face row(s) hold 2 value(s) beyond the 1 properties"),
        "{:?}",
        doc.meta.warnings
    );
    // A clean file has no warning; an index out of range in the declared list stays an error.
    let clean = text.replace(" 7 7", "").replace(" 0.5", "");
    assert!(read(clean.as_bytes()).unwrap().meta.warnings.is_empty());
    let e = read(text.replace("3 0 2 3", "3 0 2 9").as_bytes()).unwrap_err();
    assert!(e.to_string().contains("vertex index 9 out of range"), "{e}");
}
