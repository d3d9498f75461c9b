//! Property tests: write -> read is the identity for f32-representable clouds and organised
//! images in every encoding; corrupted or truncated files never panic.

use marr_geom::{
    Isometry3, Point3, PointCloud, RangeImage, ScalarField, ScalarKind, SensorModel, Translation3,
    UnitQuaternion, Vector3,
};
use marr_io::{pcd, Document, Encoding, Geometry, ReadOptions, WriteOptions};
use proptest::prelude::*;
use std::path::Path;

const ENCODINGS: [Encoding; 3] = [
    Encoding::Ascii,
    Encoding::BinaryLittleEndian,
    Encoding::BinaryCompressed,
];

fn f32v() -> impl Strategy<Value = f64> {
    (-1.0e4f32..1.0e4f32).prop_map(f64::from)
}

fn pose() -> impl Strategy<Value = Option<Isometry3<f64>>> {
    prop_oneof![
        Just(None),
        (
            f32v(),
            f32v(),
            0.1f64..10.0,
            -1.0f64..1.0,
            -1.0f64..1.0,
            -1.0f64..1.0,
            -3.0f64..3.0
        )
            .prop_map(|(x, y, z, ax, ay, az, ang)| {
                let axis = Vector3::new(ax, ay, az + 1e-3);
                Some(Isometry3::from_parts(
                    Translation3::new(x, y, z),
                    UnitQuaternion::from_scaled_axis(axis.normalize() * ang),
                ))
            })
    ]
}

/// Scalars with values their kind holds exactly.
fn scalars(n: usize) -> impl Strategy<Value = Vec<ScalarField>> {
    let kinds = prop::collection::vec(0usize..4, 0..4);
    kinds.prop_flat_map(move |ks| {
        ks.into_iter()
            .enumerate()
            .map(|(i, k)| {
                let (name, kind, vals): (String, ScalarKind, BoxedStrategy<Vec<f64>>) = match k {
                    0 => (
                        format!("intensity{i}"),
                        ScalarKind::F32,
                        prop::collection::vec(f32v(), n).boxed(),
                    ),
                    1 => (
                        format!("k{i}"),
                        ScalarKind::F64,
                        prop::collection::vec(-1e300f64..1e300, n).boxed(),
                    ),
                    2 => (
                        format!("ring{i}"),
                        ScalarKind::U8,
                        prop::collection::vec((0u8..=255).prop_map(f64::from), n).boxed(),
                    ),
                    _ => (
                        format!("t{i}"),
                        ScalarKind::I16,
                        prop::collection::vec(any::<i16>().prop_map(f64::from), n).boxed(),
                    ),
                };
                vals.prop_map(move |values| ScalarField {
                    name: name.clone(),
                    kind,
                    values,
                })
            })
            .collect::<Vec<_>>()
    })
}

fn cloud() -> impl Strategy<Value = PointCloud> {
    (0usize..40).prop_flat_map(|n| {
        (
            prop::collection::vec((f32v(), f32v(), f32v()), n),
            prop::option::of(prop::collection::vec((f32v(), f32v(), f32v()), n)),
            prop::option::of(prop::collection::vec(any::<[u8; 4]>(), n)),
            prop::option::of(prop::collection::vec(any::<u32>(), n)),
            scalars(n),
            pose(),
        )
            .prop_map(|(p, nr, colors, labels, scalars, viewpoint)| PointCloud {
                points: p
                    .into_iter()
                    .map(|(x, y, z)| Point3::new(x, y, z))
                    .collect(),
                normals: nr.map(|v| {
                    v.into_iter()
                        .map(|(x, y, z)| Vector3::new(x, y, z))
                        .collect()
                }),
                colors,
                labels,
                scalars,
                viewpoint,
                pixel_of_point: None,
            })
    })
}

fn image() -> impl Strategy<Value = RangeImage> {
    (2usize..7, 2usize..7).prop_flat_map(|(w, h)| {
        let n = w * h;
        (
            prop::collection::vec(prop::option::weighted(0.7, (f32v(), f32v(), f32v())), n),
            prop::option::of(prop::collection::vec(any::<[u8; 4]>(), n)),
            prop::option::of(prop::collection::vec(any::<u32>(), n)),
            scalars(n),
            pose(),
        )
            .prop_map(move |(p, colors, labels, scalars, pose)| {
                let nan = f64::NAN;
                let pts = p
                    .into_iter()
                    .map(|o| o.map_or(Point3::new(nan, nan, nan), |(x, y, z)| Point3::new(x, y, z)))
                    .collect();
                let sensor = SensorModel::Scanner {
                    description: format!(
                        "organised PCD (WIDTH {w} x HEIGHT {h}); intrinsics unknown"
                    ),
                };
                let mut img = RangeImage::from_points(w, h, pts, sensor).expect("grid");
                img.colors = colors;
                img.labels = labels;
                img.scalars = scalars;
                img.world_from_sensor = pose.unwrap_or_else(Isometry3::identity);
                img
            })
    })
}

fn round_trip(g: Geometry, enc: Encoding) -> Geometry {
    let opts = WriteOptions {
        encoding: enc,
        ..Default::default()
    };
    let mut buf = Vec::new();
    pcd::write(&Document::new(g), &opts, &mut buf, Path::new("p.pcd")).expect("write");
    let doc = pcd::read(&buf, Path::new("p.pcd"), &ReadOptions::default()).expect("read back");
    assert_eq!(doc.meta.encoding, Some(enc));
    doc.geometry
}

fn write_bytes(g: Geometry, enc: Encoding) -> Vec<u8> {
    let opts = WriteOptions {
        encoding: enc,
        ..Default::default()
    };
    let mut buf = Vec::new();
    pcd::write(&Document::new(g), &opts, &mut buf, Path::new("p.pcd")).expect("write");
    buf
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn cloud_round_trip(c in cloud(), e in 0usize..3) {
        let back = round_trip(Geometry::Cloud(c.clone()), ENCODINGS[e]);
        prop_assert_eq!(back, Geometry::Cloud(c), "{:?}", ENCODINGS[e]);
    }

    #[test]
    fn image_round_trip(img in image(), e in 0usize..3) {
        let Geometry::Range(back) = round_trip(Geometry::Range(img.clone()), ENCODINGS[e]) else {
            panic!("organised files read back as range images")
        };
        prop_assert_eq!((back.width, back.height), (img.width, img.height));
        prop_assert_eq!(&back.valid, &img.valid);
        for i in 0..img.len() {
            if img.valid[i] {
                prop_assert_eq!(back.points[i], img.points[i], "pixel {}", i);
            }
        }
        prop_assert_eq!(&back.colors, &img.colors);
        prop_assert_eq!(&back.labels, &img.labels);
        prop_assert_eq!(&back.scalars, &img.scalars);
        prop_assert_eq!(back.world_from_sensor, img.world_from_sensor);
        prop_assert_eq!(back.sensor, img.sensor);
    }

    #[test]
    fn corruption_never_panics(
        c in cloud(),
        e in 0usize..3,
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut b = write_bytes(Geometry::Cloud(c), ENCODINGS[e]);
        for (i, v) in flips {
            let k = i.index(b.len());
            b[k] = v;
        }
        let _ = pcd::read(&b, Path::new("p.pcd"), &ReadOptions::default());
        let k = cut.index(b.len() + 1);
        let _ = pcd::read(&b[..k], Path::new("p.pcd"), &ReadOptions::default());
        let _ = marr_io::read_bytes(&b[..k], Path::new("p.pcd"), &ReadOptions::default());
    }
}
