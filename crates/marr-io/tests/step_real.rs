//! STEP import on the two real B-rep files: `featuretype.STEP` (SolidWorks 2013, INCH)
//! and the ABC sample `00000050_..._step_000.step` (Onshape, METRE), whose surfaces are
//! checked against the ABC features YAML.
#![allow(clippy::unwrap_used)]

use marr_io::abc::{read_features_path, AbcSurfaceKind};
use marr_io::step::{read_step_path, StepModel, StepSurface};
use std::collections::{BTreeMap, BTreeSet};

const ABC: &str = "abc-sample/00000050_80d90bfdd2e74e709956122a";

fn kind_counts(m: &StepModel) -> BTreeMap<String, usize> {
    let mut c = BTreeMap::new();
    for f in &m.faces {
        *c.entry(f.surface.kind_name().to_string()).or_insert(0) += 1;
    }
    c
}

/// Distance (metres) from `p` to a plane or cylinder of the model; None for other kinds.
fn distance(s: &StepSurface, p: &nalgebra::Point3<f64>) -> Option<f64> {
    match s {
        StepSurface::Plane { placement } => {
            Some((p - placement.location).dot(&placement.axis).abs())
        }
        StepSurface::Cylinder { placement, radius } => {
            let d = p - placement.location;
            let radial = d - placement.axis.into_inner() * d.dot(&placement.axis);
            Some((radial.norm() - radius).abs())
        }
        _ => None,
    }
}

#[test]
fn featuretype_faces_surfaces_and_inch_unit() {
    let Some(path) = marr_testkit::data_path("trimesh-cad-parts/featuretype.STEP") else {
        return;
    };
    let m = read_step_path(&path).unwrap();
    assert_eq!(m.unit_name.as_deref(), Some("INCH"));
    assert!(
        (m.unit_m - 0.0254).abs() < 1e-15,
        "INCH = 0.0254 m, got {}",
        m.unit_m
    );
    assert_eq!(m.faces.len(), 96, "PROVENANCE: 96 ADVANCED_FACEs");
    let c = kind_counts(&m);
    assert_eq!(c.get("plane"), Some(&49), "{c:?}");
    assert_eq!(c.get("cylinder"), Some(&46), "{c:?}");
    assert_eq!(c.get("bspline"), Some(&1), "{c:?}");
    // Each face has its own surface entity (96 distinct ids for 96 faces): SolidWorks
    // writes one surface per face, even for coplanar faces.
    let ids: BTreeSet<u64> = m.faces.iter().map(|f| f.surface_id).collect();
    assert_eq!(ids.len(), 96);
    // Extents in metres: 5 x 2.5 x 1.375 inches (PROVENANCE, the STL's bounding box).
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for f in &m.faces {
        for l in &f.bounds {
            for e in &l.edges {
                for p in [e.start, e.end] {
                    for k in 0..3 {
                        lo[k] = lo[k].min(p[k]);
                        hi[k] = hi[k].max(p[k]);
                    }
                }
            }
        }
    }
    let mut ext: Vec<f64> = (0..3).map(|k| (hi[k] - lo[k]) / 0.0254).collect();
    ext.sort_by(f64::total_cmp);
    for (got, want) in ext.iter().zip([1.375, 2.5, 5.0]) {
        assert!(
            (got - want).abs() < 1e-9,
            "extent {got} in, expected {want} in"
        );
    }
    let bs = m
        .faces
        .iter()
        .find_map(|f| match &f.surface {
            StepSurface::BSpline(b) => Some(b),
            _ => None,
        })
        .unwrap();
    assert_eq!(
        (bs.u_degree, bs.v_degree, bs.u_count, bs.v_count),
        (3, 1, 10, 2)
    );
    assert_eq!(
        bs.u_knots.len(),
        14,
        "10 + 3 + 1 knots after expanding (4,1,1,1,1,1,1,4)"
    );
    assert_eq!(bs.v_knots, vec![0.0, 0.0, 1.0, 1.0]);
    assert!(bs.weights.is_none());
    assert!((bs.u_knots[0] - 0.1804171047776078).abs() < 1e-15);
}

#[test]
fn featuretype_boundary_vertices_lie_on_their_surfaces() {
    let Some(path) = marr_testkit::data_path("trimesh-cad-parts/featuretype.STEP") else {
        return;
    };
    let m = read_step_path(&path).unwrap();
    let mut worst: f64 = 0.0;
    let mut checked = 0;
    for f in &m.faces {
        for l in &f.bounds {
            // Circle arcs sampled between the vertices must stay on the surface too.
            for p in l.polyline(0.05) {
                if let Some(d) = distance(&f.surface, &p) {
                    worst = worst.max(d);
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 1000, "{checked} boundary samples");
    // The file stores 19 significant digits; 1e-9 m is 4e-8 inch.
    assert!(
        worst < 1e-9,
        "worst boundary-to-surface distance {worst} m, tolerance 1e-9 m"
    );
}

#[test]
fn abc_step_agrees_with_yaml() {
    let (Some(step), Some(yml)) = (
        marr_testkit::data_path(&format!("{ABC}_step_000.step")),
        marr_testkit::data_path(&format!("{ABC}_features_000.yml")),
    ) else {
        return;
    };
    let m = read_step_path(&step).unwrap();
    let f = read_features_path(&yml).unwrap();
    assert!(
        (m.unit_m - 1.0).abs() < 1e-15,
        "Onshape writes METRE, got {}",
        m.unit_m
    );
    assert_eq!(m.faces.len(), 43);
    let c = kind_counts(&m);
    assert_eq!(
        (c.get("plane"), c.get("cylinder")),
        (Some(&20), Some(&23)),
        "{c:?}"
    );
    // Match every YAML surface to a distinct STEP face: same type, parallel axis, radius and
    // position within 1e-6 mm = 1e-9 m.
    let tol = 1e-9;
    let mut used = vec![false; m.faces.len()];
    for (i, s) in f.surfaces.iter().enumerate() {
        let loc = s.location.unwrap();
        let z = s.z_axis.unwrap().normalize();
        let hit = m.faces.iter().enumerate().position(|(j, face)| {
            if used[j] {
                return false;
            }
            match (&s.kind, &face.surface) {
                (AbcSurfaceKind::Plane, StepSurface::Plane { placement }) => {
                    placement.axis.cross(&z).norm() < 1e-9
                        && (loc - placement.location).dot(&placement.axis).abs() < tol
                }
                (AbcSurfaceKind::Cylinder, StepSurface::Cylinder { placement, radius }) => {
                    let d = loc - placement.location;
                    let off_axis =
                        (d - placement.axis.into_inner() * d.dot(&placement.axis)).norm();
                    placement.axis.cross(&z).norm() < 1e-9
                        && (radius - s.radius.unwrap()).abs() < tol
                        && off_axis < tol
                }
                _ => false,
            }
        });
        let j = hit.unwrap_or_else(|| {
            panic!(
                "YAML surface {i} ({:?}) has no STEP match within 1e-6 mm",
                s.kind
            )
        });
        used[j] = true;
    }
    assert!(used.iter().all(|u| *u), "every STEP face matched once");
}
