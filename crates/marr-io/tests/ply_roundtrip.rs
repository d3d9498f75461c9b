//! PLY write -> read is the identity (bit-exact, all three encodings), and corrupt or
//! truncated files never panic.

use marr_geom::{
    Point3, PointCloud, RangeImage, Rgba, ScalarField, ScalarKind, SensorModel, TriangleMesh,
    Vector3,
};
use marr_io::{ply, Document, Encoding, Geometry, ReadOptions, WriteOptions};
use proptest::prelude::*;
use std::path::Path;

const ENCODINGS: [Encoding; 3] = [
    Encoding::Ascii,
    Encoding::BinaryLittleEndian,
    Encoding::BinaryBigEndian,
];

fn write(doc: &Document, encoding: Encoding) -> Vec<u8> {
    let mut out = Vec::new();
    ply::write(
        doc,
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

fn read(bytes: &[u8]) -> Result<Document, marr_io::IoError> {
    marr_io::read_bytes(bytes, Path::new("t.ply"), &ReadOptions::default())
}

fn coord(f32_only: bool) -> BoxedStrategy<f64> {
    if f32_only {
        any::<f32>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(f64::from)
            .boxed()
    } else {
        any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .boxed()
    }
}

fn points(n: usize) -> impl Strategy<Value = Vec<Point3<f64>>> {
    any::<bool>().prop_flat_map(move |f| {
        prop::collection::vec(
            (coord(f), coord(f), coord(f)).prop_map(|(x, y, z)| Point3::new(x, y, z)),
            n,
        )
    })
}

fn normals(n: usize) -> impl Strategy<Value = Vec<Vector3<f64>>> {
    prop::collection::vec(
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
            .prop_filter("non-zero", |(x, y, z)| x * x + y * y + z * z > 1e-6)
            .prop_map(|(x, y, z)| Vector3::new(x, y, z).normalize()),
        n,
    )
}

fn value(kind: ScalarKind) -> BoxedStrategy<f64> {
    match kind {
        ScalarKind::I8 => any::<i8>().prop_map(f64::from).boxed(),
        ScalarKind::U8 => any::<u8>().prop_map(f64::from).boxed(),
        ScalarKind::I16 => any::<i16>().prop_map(f64::from).boxed(),
        ScalarKind::U16 => any::<u16>().prop_map(f64::from).boxed(),
        ScalarKind::I32 => any::<i32>().prop_map(f64::from).boxed(),
        ScalarKind::U32 => any::<u32>().prop_map(f64::from).boxed(),
        ScalarKind::F32 => coord(true),
        ScalarKind::F64 => coord(false),
    }
}

fn scalars(n: usize) -> impl Strategy<Value = Vec<ScalarField>> {
    let kinds = [
        ScalarKind::I8,
        ScalarKind::U8,
        ScalarKind::I16,
        ScalarKind::U16,
        ScalarKind::I32,
        ScalarKind::U32,
        ScalarKind::F32,
        ScalarKind::F64,
    ];
    prop::collection::vec(prop::sample::select(kinds.to_vec()), 0..4).prop_flat_map(move |ks| {
        ks.into_iter()
            .enumerate()
            .map(|(i, kind)| {
                prop::collection::vec(value(kind), n).prop_map(move |values| ScalarField {
                    name: format!("field_{i}"),
                    kind,
                    values,
                })
            })
            .collect::<Vec<_>>()
    })
}

fn colors(n: usize) -> impl Strategy<Value = Vec<Rgba>> {
    prop::collection::vec(any::<[u8; 4]>(), n)
}

fn cloud() -> impl Strategy<Value = PointCloud> {
    (0usize..40).prop_flat_map(|n| {
        (
            points(n),
            prop::option::of(normals(n)),
            prop::option::of(colors(n)),
            prop::option::of(prop::collection::vec(any::<u32>(), n)),
            scalars(n),
        )
            .prop_map(|(points, normals, colors, labels, scalars)| PointCloud {
                points,
                normals,
                colors,
                labels,
                scalars,
                viewpoint: None,
                pixel_of_point: None,
            })
    })
}

fn mesh() -> impl Strategy<Value = TriangleMesh> {
    (1usize..30, 0usize..40).prop_flat_map(|(n, nf)| {
        let face = (0..n as u32, 0..n as u32, 0..n as u32).prop_map(|(a, b, c)| [a, b, c]);
        (
            points(n),
            prop::collection::vec(face, nf),
            prop::option::of(normals(n)),
            prop::option::of(colors(n)),
            prop::option::of(prop::collection::vec(any::<u32>(), nf)),
            scalars(n),
        )
            .prop_map(
                |(vertices, faces, vertex_normals, vertex_colors, face_labels, vertex_scalars)| {
                    TriangleMesh {
                        vertices,
                        faces,
                        vertex_normals,
                        vertex_colors,
                        face_labels,
                        vertex_scalars,
                    }
                },
            )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn cloud_round_trips_bit_exact(c in cloud(), comment in "[a-z ]{0,12}") {
        let mut doc = Document::new(Geometry::Cloud(c));
        doc.meta.comments = vec![comment.trim().to_string()].into_iter().filter(|s| !s.is_empty()).collect();
        for enc in ENCODINGS {
            let back = read(&write(&doc, enc)).map_err(|e| TestCaseError::fail(format!("{enc:?}: {e}")))?;
            prop_assert_eq!(&back.geometry, &doc.geometry, "{:?}", enc);
            prop_assert_eq!(&back.meta.comments, &doc.meta.comments);
            prop_assert_eq!(back.meta.encoding, Some(enc));
            // bit-exact, not just ==: compare the raw bits of every coordinate
            let (Geometry::Cloud(a), Geometry::Cloud(b)) = (&back.geometry, &doc.geometry) else { unreachable!() };
            for (p, q) in a.points.iter().zip(&b.points) {
                prop_assert!(p.coords.iter().zip(q.coords.iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
            }
        }
    }

    #[test]
    fn mesh_round_trips(m in mesh()) {
        let doc = Document::new(Geometry::Mesh(m));
        for enc in ENCODINGS {
            let back = read(&write(&doc, enc)).map_err(|e| TestCaseError::fail(format!("{enc:?}: {e}")))?;
            prop_assert_eq!(&back.geometry, &doc.geometry, "{:?}", enc);
        }
    }

    #[test]
    fn corrupt_or_truncated_files_never_panic(
        m in mesh(),
        enc in prop::sample::select(ENCODINGS.to_vec()),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
    ) {
        let mut bytes = write(&Document::new(Geometry::Mesh(m)), enc);
        for (i, b) in flips {
            let i = i.index(bytes.len());
            bytes[i] = b;
        }
        if truncate {
            bytes.truncate(cut.index(bytes.len() + 1));
        }
        // any Ok or Err is fine; a panic fails the test
        let _ = read(&bytes);
    }
}

/// Equality of range images where invalid pixels hold NaN (so `==` cannot be used): same
/// grid, mask, sensor, pose and attributes, and bit-identical valid points.
fn assert_same_image(a: &RangeImage, b: &RangeImage, what: &str) {
    assert_eq!((a.width, a.height), (b.width, b.height), "{what}: size");
    assert_eq!(a.valid, b.valid, "{what}: validity mask");
    assert_eq!(a.sensor, b.sensor, "{what}: sensor");
    assert_eq!(a.world_from_sensor, b.world_from_sensor, "{what}: pose");
    assert_eq!(
        (&a.colors, &a.labels),
        (&b.colors, &b.labels),
        "{what}: colours / labels"
    );
    assert_eq!(a.scalars.len(), b.scalars.len(), "{what}: scalar fields");
    for (i, v) in a.valid.iter().enumerate() {
        if *v {
            let bits = |p: &Point3<f64>| p.coords.map(f64::to_bits);
            assert_eq!(bits(&a.points[i]), bits(&b.points[i]), "{what}: pixel {i}");
        } else {
            assert!(
                a.points[i].x.is_nan() && b.points[i].x.is_nan(),
                "{what}: invalid pixel {i} is NaN"
            );
        }
    }
}

#[test]
fn range_image_round_trips_as_range_grid() {
    let mut img = RangeImage::new(
        4,
        3,
        SensorModel::Scanner {
            description: "num_cols 4\nnum_rows 3".into(),
        },
    );
    for (i, (r, c)) in [(0, 0), (0, 3), (1, 1), (2, 2), (2, 3)]
        .into_iter()
        .enumerate()
    {
        img.set(
            r,
            c,
            Point3::new(c as f64 * 0.1, -(r as f64) * 0.1, 1.0 + i as f64 * 1e-9),
        )
        .expect("inside");
    }
    for enc in ENCODINGS {
        let doc = Document::new(Geometry::Range(img.clone()));
        let back = read(&write(&doc, enc)).expect("reads");
        let Geometry::Range(b) = &back.geometry else {
            panic!("{enc:?}: range image expected")
        };
        assert_same_image(b, &img, &format!("{enc:?}"));
    }
}

#[test]
fn bun000_round_trips_through_binary() {
    let Some(p) = marr_testkit::data_path("stanford-bunny/data/bun000.ply") else {
        return;
    };
    let doc = marr_io::read_path(&p, &ReadOptions::default()).expect("reads");
    for enc in ENCODINGS {
        let bytes = write(&doc, enc);
        let back = read(&bytes).expect("re-reads");
        let (Geometry::Range(a), Geometry::Range(b)) = (&back.geometry, &doc.geometry) else {
            panic!("{enc:?}: range images expected")
        };
        assert_same_image(a, b, &format!("bun000 {enc:?}"));
        assert_eq!(back.meta.obj_info, doc.meta.obj_info, "{enc:?}");
        if enc != Encoding::Ascii {
            // float positions (exactly representable) + 1-int grid entries: 40,256 x 12 bytes
            // of vertices, 204,800 count bytes and 40,256 x 4 index bytes
            let header = bytes
                .windows(11)
                .position(|w| w == b"end_header\n")
                .expect("header")
                + 11;
            assert_eq!(
                bytes.len() - header,
                40_256 * 12 + 204_800 + 40_256 * 4,
                "{enc:?}: body size"
            );
        }
    }
}

/// Labels are written as `int` (Open3D reads `int` label properties and drops `uint`
/// ones), and as `uint` only when one is beyond `i32::MAX`; both read back exactly.
#[test]
fn labels_are_written_as_int_unless_they_do_not_fit() {
    let cloud = |labels: Vec<u32>| {
        Document::new(Geometry::Cloud(PointCloud {
            points: vec![Point3::new(0.0, 0.0, 1.0), Point3::new(1.0, 0.0, 1.0)],
            labels: Some(labels),
            ..Default::default()
        }))
    };
    for (labels, kind) in [
        (vec![0, 7], "property int label"),
        (vec![1, u32::MAX], "property uint label"),
    ] {
        let bytes = write(&cloud(labels.clone()), Encoding::BinaryLittleEndian);
        let text = String::from_utf8_lossy(&bytes);
        assert!(
            text.contains(kind),
            "{kind}: {}",
            &text[..200.min(text.len())]
        );
        let back = read(&bytes).expect("reads");
        let Geometry::Cloud(c) = back.geometry else {
            panic!("not a cloud")
        };
        assert_eq!(c.labels, Some(labels));
    }
}
