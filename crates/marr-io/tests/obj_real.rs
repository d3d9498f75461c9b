//! OBJ on trimesh's `fandisk.obj` (Meshlab export: 2,877 `v`, 5,750 faces with `v//vn`).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_io::{read_path, Format, Geometry, ReadOptions};

#[test]
fn fandisk_counts_and_vertex_normals() {
    let Some(p) = marr_testkit::data_path("trimesh-cad-parts/fandisk.obj") else {
        return;
    };
    let d = read_path(&p, &ReadOptions::default()).unwrap();
    assert_eq!(d.meta.format, Some(Format::Obj));
    assert!(
        d.meta.comments.iter().any(|c| c.contains("Meshlab")),
        "comments kept"
    );
    let Geometry::Mesh(m) = d.geometry else {
        panic!("expected a mesh")
    };
    assert_eq!(m.vertices.len(), 2877, "fandisk vertices (PROVENANCE)");
    assert_eq!(m.faces.len(), 5750, "fandisk faces (PROVENANCE)");
    let n = m
        .vertex_normals
        .as_ref()
        .expect("fandisk `f a//a` maps one vn per vertex");
    let unit = n.iter().filter(|v| (v.norm() - 1.0).abs() < 1e-4).count();
    assert_eq!(unit, 2877, "every vertex normal is a stored unit vn (1e-4)");
    // The stored normals agree with the area-weighted ones of the mesh (measured: all 2,877
    // within 30 degrees; Meshlab splits vertices along fandisk's creases).
    let computed = m.compute_vertex_normals();
    let agree = n
        .iter()
        .zip(&computed)
        .filter(|(a, b)| a.dot(b) > 30f64.to_radians().cos())
        .count();
    assert_eq!(
        agree, 2877,
        "vertex normals agreeing with the mesh within 30 deg (measured)"
    );
    let bb = m.bounding_box().unwrap();
    let ext = bb.max - bb.min;
    for (got, want) in [(ext.x, 1.69), (ext.y, 0.86), (ext.z, 1.56)] {
        marr_testkit::assert_near!(got, want, 0.01, "fandisk extent (PROVENANCE, 2 digits)");
    }
    let r = m.watertight_report();
    assert!(
        r.watertight,
        "fandisk is closed with 8,625 edges (measured): {r:?}"
    );
    assert_eq!(r.edges, 8625);
}
