//! Legacy VTK on PCL's `tum_rabbit.vtk` (10,429 points, 20,715 polygons per PROVENANCE.md).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_io::{read_path, Format, Geometry, ReadOptions};

#[test]
fn tum_rabbit_counts() {
    let Some(p) = marr_testkit::data_path("pcl-test/tum_rabbit.vtk") else {
        return;
    };
    let d = read_path(&p, &ReadOptions::default()).unwrap();
    assert_eq!(d.meta.format, Some(Format::Vtk));
    let Geometry::Mesh(m) = d.geometry else {
        panic!("expected a mesh")
    };
    assert_eq!(m.vertices.len(), 10_429, "tum_rabbit points (PROVENANCE)");
    // All 20,715 polygons are triangles (size 82,860 = 4 x 20,715), so one face each.
    assert_eq!(m.faces.len(), 20_715, "tum_rabbit polygons (PROVENANCE)");
    let n = m.vertex_normals.as_ref().expect("POINT_DATA NORMALS kept");
    assert_eq!(n.len(), 10_429);
    let unit = n.iter().filter(|v| (v.norm() - 1.0).abs() < 1e-3).count();
    assert_eq!(unit, 10_429, "every stored normal is unit (1e-3)");
    // Independent check of the polygon connectivity: the file's own LINES section lists
    // 31,143 edges, which must be the mesh's distinct undirected edges.
    let r = m.watertight_report();
    assert_eq!(r.edges, 31_143, "distinct edges = the file's LINES count");
    assert_eq!(r.non_manifold_edges, 0);
    assert_eq!(r.inconsistent_edges, 0);
    assert_eq!(
        r.boundary_edges, 141,
        "open rabbit scan: boundary edges (measured)"
    );
}
