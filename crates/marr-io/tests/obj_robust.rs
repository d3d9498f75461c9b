//! OBJ: index forms, relative indices, normals rule, errors with lines, round trips.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_geom::{Point3, PointCloud, TriangleMesh, Vector3};
use marr_io::{obj, Document, Geometry, IoError, Location, ReadOptions, WriteOptions};
use proptest::prelude::*;
use std::path::Path;

fn read(s: &[u8]) -> Result<Document, IoError> {
    obj::read(s, Path::new("t.obj"), &ReadOptions::default())
}

fn mesh(s: &str) -> TriangleMesh {
    match read(s.as_bytes()).unwrap().geometry {
        Geometry::Mesh(m) => m,
        g => panic!("expected a mesh, got {}", g.kind()),
    }
}

const V4: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n";

#[test]
fn all_corner_forms_and_negative_indices() {
    let s = format!(
        "{V4}vt 0 0\nvn 0 0 1\ng x\ns 1\nusemtl m\nf 1/1 2/1/1 3//1\nf -4 -2 -1\nf 1 2 3 4\n"
    );
    let m = mesh(&s);
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3]]);
    assert!(
        m.vertex_normals.is_none(),
        "corners without vn: no vertex normals"
    );
}

#[test]
fn colours_after_xyz() {
    let m = mesh("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 0.5\nf 1 2 3\n");
    assert_eq!(
        m.vertex_colors.unwrap(),
        vec![[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 128, 255]]
    );
}

#[test]
fn normals_only_when_consistent_per_vertex() {
    let ok = mesh(&format!(
        "{V4}vn 0 0 1\nvn 0 0 1\nf 1//1 2//1 3//2\nf 1//2 3//1 4//1\n"
    ));
    assert_eq!(
        ok.vertex_normals.unwrap()[3],
        Vector3::new(0.0, 0.0, 1.0),
        "equal vectors count as the same normal"
    );
    let faceted = mesh(&format!(
        "{V4}vn 0 0 1\nvn 0 1 0\nf 1//1 2//1 3//1\nf 1//2 3//2 4//2\n"
    ));
    assert!(
        faceted.vertex_normals.is_none(),
        "one vertex, two different normals"
    );
}

#[test]
fn points_lines_and_vertices_only_are_clouds() {
    for s in [
        format!("{V4}p 1 2\n"),
        format!("{V4}l 1 2 3\n"),
        V4.to_string(),
        format!("{V4}vn 0 0 1\nvn 0 0 1\nvn 0 0 1\nvn 1 0 0\n"),
    ] {
        let Geometry::Cloud(c) = read(s.as_bytes()).unwrap().geometry else {
            panic!("{s}")
        };
        assert_eq!(c.len(), 4);
    }
    let Geometry::Cloud(c) =
        read(format!("{V4}vn 0 0 1\nvn 0 0 1\nvn 0 0 1\nvn 1 0 0\n").as_bytes())
            .unwrap()
            .geometry
    else {
        panic!()
    };
    assert_eq!(
        c.normals.unwrap()[3],
        Vector3::new(1.0, 0.0, 0.0),
        "one vn per v: normals by order"
    );
}

#[test]
fn bad_indices_name_the_line() {
    for (face, what) in [
        ("f 1 2 9", "9"),
        ("f 0 1 2", "0"),
        ("f 1 2 -9", "-9"),
        ("f 1//x 2//1 3//1", "x"),
        ("f 1//0 2//1 3//1", "0"),
        ("f 1 x 2", "x"),
    ] {
        match read(format!("{V4}vn 0 0 1\n{face}\n").as_bytes()).unwrap_err() {
            IoError::Parse {
                location: Location::Line(6),
                message,
                ..
            } => assert!(message.contains(what), "{face}: {message}"),
            e => panic!("{face}: {e}"),
        }
    }
    assert!(matches!(
        read(b"v 1 2\n"),
        Err(IoError::Parse {
            location: Location::Line(1),
            ..
        })
    ));
    assert!(read(b"v 1 2 zz\n").is_err());
    assert!(read(b"").is_err());
    assert!(read(b"# only a comment\n").is_err());
    assert!(read(b"\xff\xfe garbage\x00").is_err());
}

#[test]
fn normal_indices_without_vn_are_dropped_with_a_warning() {
    // Before the fix: "normal index 1 out of range (0 defined so far)".
    let doc = read(format!("{V4}f 1//1 2//2 4//4\nf 2//2 3//3 4//4\n").as_bytes()).unwrap();
    assert_eq!(doc.meta.warnings.len(), 1, "{:?}", doc.meta.warnings);
    assert_eq!(
        doc.meta.warnings[0],
        "line 5: 6 face corner(s) name a normal that is not defined (normal index 1, 0 `vn` defined so far); their normal indices were dropped, the geometry kept"
    );
    let Geometry::Mesh(m) = doc.geometry else {
        panic!()
    };
    assert_eq!(m.faces, vec![[0, 1, 3], [1, 2, 3]]);
    assert!(m.vertex_normals.is_none());
    // Past the `vn` that exist: the same.
    let doc = read(format!("{V4}vn 0 0 1\nf 1//3 2//1 3//1\n").as_bytes()).unwrap();
    assert!(
        doc.meta.warnings[0].starts_with("line 6: 1 face corner(s)"),
        "{:?}",
        doc.meta.warnings
    );
}

#[test]
fn faces_with_fewer_than_three_corners_are_dropped_with_a_warning() {
    // Before the fix: "a face needs at least 3 corners, got 2" refused the whole file.
    let doc = read(format!("{V4}f 1 2 3\nf 1 2\nf 1 3 4\nf 4\n").as_bytes()).unwrap();
    assert_eq!(
        doc.meta.warnings,
        vec!["line 6: 2 face(s) with fewer than 3 corners dropped (the first has 2 corner(s))"]
    );
    let Geometry::Mesh(m) = doc.geometry else {
        panic!()
    };
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    // A vertex index out of range in such a face is still an error.
    let e = read(format!("{V4}f 1 2 3\nf 1 9\n").as_bytes()).unwrap_err();
    assert!(e.to_string().contains("vertex index 9 out of range"), "{e}");
    // A clean file has no warning.
    assert!(read(format!("{V4}f 1 2 3\n").as_bytes())
        .unwrap()
        .meta
        .warnings
        .is_empty());
}

#[test]
fn nan_coordinates_and_continuations() {
    let m = mesh("v nan 0 inf\nv 1 \\\n 0 0\nv 0 1 0\nf 1 2 3\n");
    assert!(m.vertices[0].x.is_nan() && m.vertices[0].z.is_infinite());
    assert_eq!(m.vertices[1], Point3::new(1.0, 0.0, 0.0));
}

fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>().prop_filter("finite", |x| x.is_finite()),
        -1e3f64..1e3
    ]
}

fn any_mesh() -> impl Strategy<Value = TriangleMesh> {
    (3usize..30).prop_flat_map(|n| {
        let v = proptest::collection::vec(
            (coord(), coord(), coord()).prop_map(|(x, y, z)| Point3::new(x, y, z)),
            n,
        );
        let f = proptest::collection::vec([0..n as u32, 0..n as u32, 0..n as u32], 1..40);
        let nrm = proptest::option::of(proptest::collection::vec(
            (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0).prop_map(|(a, b, c)| Vector3::new(a, b, c)),
            n,
        ));
        (v, f, nrm).prop_map(|(vertices, faces, vertex_normals)| TriangleMesh {
            vertices,
            faces,
            vertex_normals,
            ..Default::default()
        })
    })
}

proptest! {
    #[test]
    fn mesh_round_trip_is_exact(m in any_mesh()) {
        // A vertex no face uses reads back with a NaN normal; make every vertex used.
        let mut m = m;
        let n = m.vertices.len() as u32;
        m.faces.extend((0..n).map(|i| [i, (i + 1) % n, (i + 2) % n]));
        let mut out = Vec::new();
        obj::write(&Document::new(Geometry::Mesh(m.clone())), &WriteOptions::default(), &mut out, Path::new("o.obj")).unwrap();
        let Geometry::Mesh(back) = read(&out).unwrap().geometry else { panic!() };
        prop_assert_eq!(back, m);
    }

    #[test]
    fn cloud_round_trip_is_exact(pts in proptest::collection::vec((coord(), coord(), coord()), 1..50)) {
        let c = PointCloud::from_points(pts.into_iter().map(|(x, y, z)| Point3::new(x, y, z)).collect());
        let mut out = Vec::new();
        obj::write(&Document::new(Geometry::Cloud(c.clone())), &WriteOptions::default(), &mut out, Path::new("o.obj")).unwrap();
        let Geometry::Cloud(back) = read(&out).unwrap().geometry else { panic!() };
        prop_assert_eq!(back, c);
    }

    #[test]
    fn corruption_never_panics(edits in proptest::collection::vec((0usize..400, any::<u8>()), 1..16)) {
        let mut b = format!("{V4}vn 0 0 1\nf 1//1 2//1 3//1 4//1\nf -1 -2 -3\n").into_bytes();
        for (i, v) in edits {
            let n = b.len();
            b[i % n] = v;
        }
        let _ = read(&b);
    }
}

/// One 10,000-corner face (issue 19): 9,998 triangles in linear time, each corner in at
/// most 4 of them (a fan put all 9,998 slivers on the first corner), and the triangles
/// cover the disc once (their areas add up, all facing +z).
#[test]
fn a_10000_corner_face_is_cut_into_well_spread_triangles() {
    let n = 10_000usize;
    let mut s = String::new();
    for k in 0..n {
        let a = std::f64::consts::TAU * k as f64 / n as f64;
        s.push_str(&format!("v {} {} 0\n", a.cos(), a.sin()));
    }
    s.push('f');
    for k in 1..=n {
        s.push_str(&format!(" {k}"));
    }
    s.push('\n');
    let t = std::time::Instant::now();
    let m = mesh(&s);
    assert!(t.elapsed().as_secs_f64() < 2.0, "{:?}", t.elapsed());
    assert_eq!(m.faces.len(), n - 2);
    let mut valence = vec![0usize; n];
    let mut area = 0.0;
    for (f, tri) in m.faces.iter().enumerate() {
        for &v in tri {
            valence[v as usize] += 1;
        }
        let z = m.face_cross(f).z;
        assert!(z > 0.0, "face {f} {tri:?} faces +z");
        area += 0.5 * z;
    }
    let exact = 0.5 * n as f64 * (std::f64::consts::TAU / n as f64).sin();
    assert!((area - exact).abs() < 1e-9, "area {area} vs {exact}");
    let max = valence.iter().max().copied().unwrap_or(0);
    assert!(max <= 4, "a corner is in {max} triangles");
}
