//! Ground-truth surface labels for real CAD meshes: the ABC sample's STL against its
//! features YAML, `featuretype.STL` against its STEP B-rep; and the built-in parts as an
//! oracle (their meshes carry exact labels).
#![allow(clippy::unwrap_used)]

use marr_io::{abc, step, Geometry, LengthUnit, ReadOptions};
use marr_sim::cad_labels::{
    label_mesh_by_surfaces, surfaces_from_abc, surfaces_from_step, LabelGeometry, LabelParams,
    LabelSurface,
};
use marr_sim::parts::by_name;

const ABC: &str = "abc-sample/00000050_80d90bfdd2e74e709956122a";

fn mesh(path: &std::path::Path, unit: LengthUnit) -> marr_geom::TriangleMesh {
    let doc = marr_io::read_path(
        path,
        &ReadOptions {
            unit: Some(unit),
            ..Default::default()
        },
    )
    .unwrap();
    match doc.geometry {
        Geometry::Mesh(m) => m,
        other => panic!("expected a mesh, got {}", other.kind()),
    }
}

#[test]
fn abc_stl_labelled_by_yaml_surfaces() {
    let (Some(stl), Some(yml)) = (
        marr_testkit::data_path(&format!("{ABC}_trimesh_000.stl")),
        marr_testkit::data_path(&format!("{ABC}_features_000.yml")),
    ) else {
        return;
    };
    let m = mesh(&stl, LengthUnit::Metre);
    assert_eq!(m.faces.len(), 7614, "PROVENANCE: 7,614 triangles");
    let features = abc::read_features_path(&yml).unwrap();
    let surfaces = surfaces_from_abc(&features);
    assert_eq!(surfaces.len(), 43, "every plane and cylinder converts");
    let params = LabelParams::default();
    let r = label_mesh_by_surfaces(&m, &surfaces, &params).unwrap();
    let frac = r.fraction_within_tolerance();
    eprintln!(
        "ABC: {} triangles, {:.4} within 0.01 mm, max residual {:.3e} m, {} ambiguous, {} outside: {:?}",
        m.faces.len(),
        frac,
        r.max_residual,
        r.ambiguous,
        r.outside_tolerance.len(),
        &r.outside_tolerance[..r.outside_tolerance.len().min(10)]
    );
    assert!(
        frac >= 0.99,
        "{frac} of triangles fit their YAML surface within 0.01 mm (need 0.99)"
    );
    // Corners alone: PROVENANCE measured every STL vertex within 0.01 mm of a surface.
    assert!(
        r.max_corner_residual < 1e-5,
        "corner residual {} m",
        r.max_corner_residual
    );
    // Surfaces 36 and 39 are the same infinite cylinder / plane as 3 and 11 (faces of two
    // bodies on one surface); without loops the lower label takes their triangles. Every
    // surface that labels nothing must coincide with one that does.
    let unused: Vec<usize> = (0..43).filter(|&i| r.counts[i] == 0).collect();
    assert_eq!(unused, vec![35, 38], "counts {:?}", r.counts);
    for i in unused {
        let twin =
            (0..43).find(|&j| j != i && r.counts[j] > 0 && coincide(&surfaces[i], &surfaces[j]));
        assert!(
            twin.is_some(),
            "surface {} labels nothing and coincides with no labelled one",
            i + 1
        );
    }
    assert!(r.labels.iter().all(|l| (1..=43).contains(l)));
}

#[test]
fn featuretype_stl_labelled_by_step_faces() {
    let (Some(stl), Some(stp)) = (
        marr_testkit::data_path("trimesh-cad-parts/featuretype.STL"),
        marr_testkit::data_path("trimesh-cad-parts/featuretype.STEP"),
    ) else {
        return;
    };
    let mut m = mesh(&stl, LengthUnit::Inch);
    m.weld(1e-6 * 0.0254);
    assert!(
        m.watertight_report().boundary_edges == 0,
        "weld(1e-6 in) closes the STL"
    );
    let model = step::read_step_path(&stp).unwrap();
    // Tolerance 0.05 mm: the STL's corners lie within 6.1e-6 m of the B-rep (measured), but
    // the centroids of chord triangles on the 0.1-in fillets sit up to 4.3e-5 m inside the
    // cylinders (the sagitta of SolidWorks' tessellation); at 0.01 mm only 59.7 % pass.
    let params = LabelParams {
        tolerance: 5e-5,
        ..Default::default()
    };
    let (surfaces, skipped) = surfaces_from_step(&model, &params);
    assert_eq!((surfaces.len(), skipped.len()), (96, 0));
    let r = label_mesh_by_surfaces(&m, &surfaces, &params).unwrap();
    let frac = r.fraction_within_tolerance();
    eprintln!(
        "featuretype: {} triangles, {:.4} within 0.05 mm, max residual {:.3e} m, {} ambiguous, {} decided by loops, {} faces used",
        m.faces.len(),
        frac,
        r.max_residual,
        r.ambiguous,
        r.decided_by_loops,
        r.counts.iter().filter(|c| **c > 0).count()
    );
    assert!(
        frac >= 0.99,
        "{frac} of triangles fit a STEP face within 0.05 mm (need 0.99)"
    );
    assert!(
        r.max_corner_residual < 1e-5,
        "corner residual {} m, bound 0.01 mm",
        r.max_corner_residual
    );
    assert_eq!(
        r.counts.iter().filter(|c| **c > 0).count(),
        96,
        "every face labels triangles"
    );
    // Independent check of the loop decisions: the labelled mesh area of each planar face
    // equals the face's B-rep area (outer loop minus holes, arcs sampled every 0.05 rad).
    let areas: Vec<f64> = (0..m.faces.len())
        .map(|f| 0.5 * m.face_cross(f).norm())
        .collect();
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (k, face) in model.faces.iter().enumerate() {
        let step::StepSurface::Plane { placement } = &face.surface else {
            continue;
        };
        let n = placement.axis.into_inner();
        let mut brep = 0.0;
        for l in &face.bounds {
            let poly = l.polyline(0.05);
            let mut a = nalgebra::Vector3::zeros();
            for i in 0..poly.len() {
                a += poly[i].coords.cross(&poly[(i + 1) % poly.len()].coords);
            }
            let a = 0.5 * a.dot(&n).abs();
            brep += if l.outer { a } else { -a };
        }
        let mesh_area: f64 = (0..m.faces.len())
            .filter(|&f| r.labels[f] as usize == k + 1)
            .map(|f| areas[f])
            .sum();
        let rel = (mesh_area - brep).abs() / brep;
        if rel.is_nan() || rel >= 0.01 {
            eprintln!(
                "face #{} brep {brep:.3e} mesh {mesh_area:.3e} loops {:?}",
                face.id,
                face.bounds
                    .iter()
                    .map(|l| (l.outer, l.edges.len(), l.polyline(0.05).len()))
                    .collect::<Vec<_>>()
            );
        }
        worst = worst.max(rel);
        checked += 1;
    }
    eprintln!("planar faces: {checked}, worst relative area error {worst:.4}");
    assert_eq!(checked, 49);
    // Measured 0.47 %: the mesh's inscribed polygons make holes slightly smaller.
    assert!(
        worst < 0.01,
        "planar face area mesh vs B-rep: worst relative error {worst}, bound 1 %"
    );
}

fn coincide(a: &LabelSurface, b: &LabelSurface) -> bool {
    use marr_sim::parts::SurfaceKind as K;
    match (&a.geometry, &b.geometry) {
        (
            LabelGeometry::Analytic(K::Plane {
                point: p,
                normal: n,
            }),
            LabelGeometry::Analytic(K::Plane {
                point: q,
                normal: m,
            }),
        ) => n.cross(m).norm() < 1e-9 && (q - p).dot(n).abs() < 1e-9,
        (
            LabelGeometry::Analytic(K::Cylinder {
                axis_point: p,
                axis: n,
                radius: r,
            }),
            LabelGeometry::Analytic(K::Cylinder {
                axis_point: q,
                axis: m,
                radius: s,
            }),
        ) => {
            let d = q - p;
            n.cross(m).norm() < 1e-9
                && (r - s).abs() < 1e-9
                && (d - n.into_inner() * d.dot(n)).norm() < 1e-9
        }
        _ => false,
    }
}

#[test]
fn built_in_parts_relabel_to_their_own_labels() {
    for name in [
        "block-holes",
        "stepped-shaft",
        "l-bracket",
        "torus",
        "sphere",
    ] {
        let part = by_name(name).unwrap().build().unwrap();
        let surfaces: Vec<LabelSurface> = part
            .surfaces
            .iter()
            .map(|s| LabelSurface {
                geometry: LabelGeometry::Analytic(s.kind),
                loops: vec![],
                source: s.name.clone(),
            })
            .collect();
        let r = label_mesh_by_surfaces(&part.mesh, &surfaces, &LabelParams::default()).unwrap();
        let truth = part.mesh.face_labels.as_ref().unwrap();
        let agree = r.labels.iter().zip(truth).filter(|(a, b)| a == b).count();
        assert_eq!(
            agree,
            truth.len(),
            "{name}: relabelling must reproduce the exact labels"
        );
    }
}
