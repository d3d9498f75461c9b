//! STL on real CAD parts (trimesh test models, ABC sample): counts, welding, watertightness.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_geom::TriangleMesh;
use marr_io::{read_path, Encoding, Geometry, ReadOptions};

fn mesh(rel: &str) -> Option<(TriangleMesh, marr_io::Meta)> {
    let p = marr_testkit::data_path(rel)?;
    let d = read_path(&p, &ReadOptions::default()).unwrap_or_else(|e| panic!("{rel}: {e}"));
    match d.geometry {
        Geometry::Mesh(m) => Some((m, d.meta)),
        g => panic!("{rel}: expected a mesh, got a {}", g.kind()),
    }
}

fn signed_volume(m: &TriangleMesh) -> f64 {
    (0..m.faces.len())
        .map(|f| {
            let [a, b, c] = m.triangle(f);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum()
}

#[test]
fn triangle_counts_match_provenance() {
    // (file, triangles from PROVENANCE.md, binary?)
    let cases = [
        ("featuretype.STL", 3476, true),
        ("angle_block.STL", 704, true),
        ("idler_riser.STL", 1572, true),
        ("plate_holes.STL", 1252, true),
        ("octagonal_pocket.stl", 3262, true),
        ("round.stl", 1120, true),
        ("box.STL", 8954, true),
        ("busted.STL", 3878, true),
        ("1002_tray_bottom.STL", 4520, false),
    ];
    for (f, n, binary) in cases {
        let Some((m, meta)) = mesh(&format!("trimesh-cad-parts/{f}")) else {
            return;
        };
        assert_eq!(m.faces.len(), n, "{f}: triangle count from PROVENANCE.md");
        let enc = if binary {
            Encoding::BinaryLittleEndian
        } else {
            Encoding::Ascii
        };
        assert_eq!(
            meta.encoding,
            Some(enc),
            "{f}: encoding (4 binary files begin with `solid`)"
        );
        // A closed soup repeats each vertex ~6 times; welding must shrink it well below 3n.
        assert!(
            m.vertices.len() < m.faces.len(),
            "{f}: {} welded vertices for {n} faces",
            m.vertices.len()
        );
    }
}

#[test]
fn binary_header_starting_with_solid_is_binary() {
    let Some((m, meta)) = mesh("trimesh-cad-parts/octagonal_pocket.stl") else {
        return;
    };
    assert_eq!(
        meta.comments.first().map(String::as_str),
        Some("solid pullup")
    );
    let bb = m.bounding_box().unwrap();
    let ext = bb.max - bb.min;
    // PROVENANCE: 0.229 x 0.165 x 0.016 m.
    for (got, want) in [(ext.x, 0.229), (ext.y, 0.165), (ext.z, 0.016)] {
        marr_testkit::assert_near!(
            got,
            want,
            1e-3,
            "octagonal_pocket extent (m, PROVENANCE, 1 mm)"
        );
    }
}

#[test]
fn abc_sample_welds_to_3795_vertices_and_is_closed() {
    let Some((m, _)) = mesh("abc-sample/00000050_80d90bfdd2e74e709956122a_trimesh_000.stl") else {
        return;
    };
    assert_eq!(m.faces.len(), 7614, "ABC triangles (PROVENANCE)");
    assert_eq!(
        m.vertices.len(),
        3795,
        "ABC unique vertices after exact welding (PROVENANCE)"
    );
    let r = m.watertight_report();
    assert!(
        r.watertight,
        "ABC mesh closed and consistently oriented after exact welding: {r:?}"
    );
    assert!(
        signed_volume(&m) > 0.0,
        "outward-facing faces give positive volume"
    );
}

#[test]
fn featuretype_needs_tolerance_welding() {
    let Some((mut m, _)) = mesh("trimesh-cad-parts/featuretype.STL") else {
        return;
    };
    // Measured: exact welding leaves 288 near-duplicate vertices (float noise of the
    // exporter), so 576 edges stay open; a 1 micro-inch weld closes the mesh.
    assert_eq!(
        m.vertices.len(),
        2010,
        "featuretype exact-weld vertex count (measured)"
    );
    let r = m.watertight_report();
    assert_eq!(
        r.boundary_edges, 576,
        "featuretype boundary edges after exact welding (measured)"
    );
    assert!(!r.watertight);
    m.weld(1e-6);
    assert_eq!(
        m.vertices.len(),
        1722,
        "featuretype vertices after weld(1e-6) (measured)"
    );
    assert_eq!(m.faces.len(), 3476, "no face collapses at 1e-6");
    let r = m.watertight_report();
    assert!(r.watertight, "featuretype closed after weld(1e-6): {r:?}");
    let bb = m.bounding_box().unwrap();
    let ext = bb.max - bb.min;
    for (got, want) in [(ext.x, 5.0), (ext.y, 2.5), (ext.z, 1.375)] {
        marr_testkit::assert_near!(got, want, 1e-5, "featuretype extent (inches, PROVENANCE)");
    }
}

#[test]
fn exact_welding_closes_the_other_parts() {
    // Measured: these weld to closed meshes exactly.
    for (f, v) in [
        ("plate_holes.STL", 618),
        ("round.stl", 560),
        ("box.STL", 4455),
        ("1002_tray_bottom.STL", 2216),
    ] {
        let Some((m, _)) = mesh(&format!("trimesh-cad-parts/{f}")) else {
            return;
        };
        assert_eq!(
            m.vertices.len(),
            v,
            "{f}: exact-weld vertex count (measured)"
        );
        let r = m.watertight_report();
        assert!(r.watertight, "{f}: closed after exact welding: {r:?}");
    }
}

#[test]
fn busted_is_closed_but_its_facet_normals_are_all_zero() {
    // The brief expected busted.STL to be open. Measured: after exact welding every edge has
    // two consistently oriented faces (Euler characteristic 2, positive volume); what is
    // "busted" is that all 3,878 stored facet normals are (0, 0, 0). The reader recomputes
    // normals, so check that the recomputed ones are all unit.
    let Some((m, _)) = mesh("trimesh-cad-parts/busted.STL") else {
        return;
    };
    let Some(p) = marr_testkit::data_path("trimesh-cad-parts/busted.STL") else {
        return;
    };
    let bytes = std::fs::read(p).unwrap();
    let zero_normals = bytes[84..]
        .chunks_exact(50)
        .filter(|r| r[..12].iter().all(|&b| b == 0))
        .count();
    assert_eq!(
        zero_normals, 3878,
        "busted.STL stored facet normals that are zero"
    );
    let r = m.watertight_report();
    assert!(
        r.watertight,
        "busted.STL edge-closed after exact welding (measured): {r:?}"
    );
    let euler = m.vertices.len() as i64 - r.edges as i64 + m.faces.len() as i64;
    assert_eq!(euler, 2, "busted.STL is a topological sphere (V - E + F)");
    assert!(
        m.face_normals()
            .iter()
            .all(|n| (n.norm() - 1.0).abs() < 1e-9),
        "recomputed normals"
    );
    assert!(signed_volume(&m) > 0.0);
}

#[test]
fn open_parts_are_reported_open() {
    // Measured under exact welding: exporter float noise leaves seams open.
    for (f, b) in [
        ("angle_block.STL", 166),
        ("idler_riser.STL", 44),
        ("octagonal_pocket.stl", 54),
    ] {
        let Some((m, _)) = mesh(&format!("trimesh-cad-parts/{f}")) else {
            return;
        };
        assert_eq!(
            m.watertight_report().boundary_edges,
            b,
            "{f}: boundary edges (measured)"
        );
    }
}
