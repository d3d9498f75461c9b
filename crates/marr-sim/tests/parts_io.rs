//! Every built-in part survives a PLY and STL round trip through `marr_io`.

#![allow(clippy::unwrap_used)]

use marr_geom::TriangleMesh;
use marr_io::format::write_to;
use marr_io::{read_bytes, Document, Encoding, Format, Geometry, ReadOptions, WriteOptions};
use marr_sim::parts::library;
use std::path::Path;

fn round_trip(mesh: &TriangleMesh, format: Format, encoding: Encoding, path: &str) -> TriangleMesh {
    let doc = Document::new(Geometry::Mesh(mesh.clone()));
    let opts = WriteOptions {
        encoding,
        ..Default::default()
    };
    let mut bytes = Vec::new();
    write_to(&doc, format, &opts, &mut bytes, Path::new(path)).unwrap();
    match read_bytes(&bytes, Path::new(path), &ReadOptions::default())
        .unwrap()
        .geometry
    {
        Geometry::Mesh(m) => m,
        other => panic!("{path}: read back a {}", other.kind()),
    }
}

#[test]
fn ply_round_trip_is_identical_with_labels() {
    for e in library() {
        let part = e.spec.build().unwrap();
        for enc in [
            Encoding::BinaryLittleEndian,
            Encoding::BinaryBigEndian,
            Encoding::Ascii,
        ] {
            let back = round_trip(&part.mesh, Format::Ply, enc, &format!("{}.ply", e.name));
            assert_eq!(
                back.vertices, part.mesh.vertices,
                "{} {enc:?}: vertices",
                e.name
            );
            assert_eq!(back.faces, part.mesh.faces, "{} {enc:?}: faces", e.name);
            assert_eq!(
                back.face_labels, part.mesh.face_labels,
                "{} {enc:?}: labels",
                e.name
            );
            assert!(
                back.is_watertight(),
                "{} {enc:?}: no longer watertight",
                e.name
            );
        }
    }
}

#[test]
fn stl_round_trip_keeps_the_welded_mesh() {
    for e in library() {
        let part = e.spec.build().unwrap();
        let m = &part.mesh;
        // Ascii STL stores shortest round-trip f64 text: bit-identical vertices, and the
        // reader's exact-equality welding restores the shared vertices in first-use order.
        let back = round_trip(m, Format::Stl, Encoding::Ascii, &format!("{}.stl", e.name));
        assert_eq!(back.faces.len(), m.faces.len(), "{}: face count", e.name);
        assert_eq!(
            back.vertices.len(),
            m.vertices.len(),
            "{}: vertex count",
            e.name
        );
        for (f, (a, b)) in back.faces.iter().zip(&m.faces).enumerate() {
            for k in 0..3 {
                let (pa, pb) = (back.vertices[a[k] as usize], m.vertices[b[k] as usize]);
                assert_eq!(pa, pb, "{}: face {f} corner {k}", e.name);
            }
        }
        assert!(back.is_watertight(), "{}: ascii STL not watertight", e.name);
        // Binary STL stores f32: every corner within f32 rounding (2^-24 relative of
        // coordinates below 0.2 m, so < 1.2e-8 m), topology unchanged.
        let back = round_trip(
            m,
            Format::Stl,
            Encoding::BinaryLittleEndian,
            &format!("{}.stl", e.name),
        );
        assert_eq!(back.faces.len(), m.faces.len(), "{}: face count", e.name);
        assert_eq!(
            back.vertices.len(),
            m.vertices.len(),
            "{}: binary vertex count",
            e.name
        );
        let mut worst: f64 = 0.0;
        for (a, b) in back.faces.iter().zip(&m.faces) {
            for k in 0..3 {
                worst =
                    worst.max((back.vertices[a[k] as usize] - m.vertices[b[k] as usize]).norm());
            }
        }
        assert!(
            worst < 1.2e-8,
            "{}: binary STL corner moved {worst:e} m",
            e.name
        );
        let r = back.watertight_report();
        assert!(r.watertight, "{}: binary STL {r:?}", e.name);
    }
}

/// Equal JSON values, numbers to 1e-15 relative.
fn close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            (x - y).abs() <= 1e-15 * x.abs().max(y.abs())
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| close(p, q))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| close(v, w)))
        }
        _ => a == b,
    }
}

#[test]
fn part_specs_and_surfaces_round_trip_through_json() {
    for e in library() {
        let json = serde_json::to_string(&e.spec).unwrap();
        let back: marr_sim::parts::PartSpec = serde_json::from_str(&json).unwrap();
        assert_eq!(back, e.spec, "{}: {json}", e.name);
        assert_eq!(back.name(), e.name);
        let part = back.build().unwrap();
        let json = serde_json::to_string(&part.surfaces).unwrap();
        let surfaces: Vec<marr_sim::parts::PartSurface> = serde_json::from_str(&json).unwrap();
        // serde_json's default float parser may miss the last bit (no float_roundtrip).
        let (a, b) = (
            serde_json::to_value(&surfaces).unwrap(),
            serde_json::to_value(&part.surfaces).unwrap(),
        );
        assert!(close(&a, &b), "{}: surfaces {a} vs {b}", e.name);
    }
    let torus = serde_json::to_value(marr_sim::parts::by_name("torus").unwrap()).unwrap();
    assert_eq!(torus["kind"], "torus");
    assert_eq!(torus["major"], 0.05);
    assert_eq!(torus["resolution"]["chordal_tolerance"], 5e-5);
}
