//! STEP writer: round trip through `marr_io::step::read_step`, and loading into
//! OpenCASCADE (`python3` with the `cadquery-ocp` package) when it is installed.
#![allow(clippy::unwrap_used)]

use marr_geom::nurbs::NurbsSurface;
use marr_io::step::{read_step, StepSurface};
use marr_io::step_write::*;
use nalgebra::{Point3, Unit, Vector3};
use std::path::Path;

/// A plate (plane z = 0, 10 x 10 mm) with a 2 mm hole whose wall is a 3 mm deep cylinder,
/// a hemisphere bounded by its equator, a bilinear B-spline patch and a cone frustum band.
fn sample_shell() -> StepShell {
    let mm = 1e-3;
    let p = |x: f64, y: f64, z: f64| Point3::new(x * mm, y * mm, z * mm);
    let mut vertices = vec![
        p(0.0, 0.0, 0.0),
        p(10.0, 0.0, 0.0),
        p(10.0, 10.0, 0.0),
        p(0.0, 10.0, 0.0),
    ];
    let mut edges: Vec<StepEdgeOut> = (0..4)
        .map(|i| StepEdgeOut {
            start: i,
            end: (i + 1) % 4,
            curve: StepCurveOut::Line,
        })
        .collect();
    let z = Vector3::z_axis();
    // Hole: top circle (v4), bottom circle (v5), seam.
    vertices.push(p(7.0, 5.0, 0.0));
    vertices.push(p(7.0, 5.0, -3.0));
    edges.push(StepEdgeOut {
        start: 4,
        end: 4,
        curve: StepCurveOut::Circle {
            center: p(5.0, 5.0, 0.0),
            normal: z,
            radius: 2.0 * mm,
        },
    }); // e4
    edges.push(StepEdgeOut {
        start: 5,
        end: 5,
        curve: StepCurveOut::Circle {
            center: p(5.0, 5.0, -3.0),
            normal: z,
            radius: 2.0 * mm,
        },
    }); // e5
    edges.push(StepEdgeOut {
        start: 4,
        end: 5,
        curve: StepCurveOut::Line,
    }); // e6 seam
        // Hemisphere: equator circle through v6.
    vertices.push(p(23.0, 5.0, 0.0));
    edges.push(StepEdgeOut {
        start: 6,
        end: 6,
        curve: StepCurveOut::Circle {
            center: p(20.0, 5.0, 0.0),
            normal: z,
            radius: 3.0 * mm,
        },
    }); // e7
        // B-spline patch: square 30..40 x 0..10 at z = 0, bounded by a polyline and lines.
    for (x, y) in [(30.0, 0.0), (40.0, 0.0), (40.0, 10.0), (30.0, 10.0)] {
        vertices.push(p(x, y, 0.0));
    }
    edges.push(StepEdgeOut {
        start: 7,
        end: 8,
        curve: StepCurveOut::Polyline(vec![
            p(30.0, 0.0, 0.0),
            p(35.0, 0.0, 0.0),
            p(40.0, 0.0, 0.0),
        ]),
    }); // e8
    for (a, b) in [(8, 9), (9, 10), (10, 7)] {
        edges.push(StepEdgeOut {
            start: a,
            end: b,
            curve: StepCurveOut::Line,
        });
    } // e9..e11
    let nurbs = NurbsSurface::try_new(
        1,
        1,
        vec![0.0, 0.0, 1.0, 1.0],
        vec![0.0, 0.0, 1.0, 1.0],
        vec![
            p(30.0, 0.0, 0.0),
            p(30.0, 10.0, 0.0),
            p(40.0, 0.0, 0.0),
            p(40.0, 10.0, 0.0),
        ],
        vec![1.0; 4],
    )
    .unwrap();
    let fwd = |edge| StepOrientedEdge {
        edge,
        forward: true,
    };
    let rev = |edge| StepOrientedEdge {
        edge,
        forward: false,
    };
    let faces = vec![
        StepFaceOut {
            surface: StepSurfaceOut::Plane {
                origin: p(0.0, 0.0, 0.0),
                normal: z,
            },
            bounds: vec![
                StepBoundOut {
                    outer: true,
                    edges: (0..4).map(fwd).collect(),
                },
                StepBoundOut {
                    outer: false,
                    edges: vec![rev(4)],
                },
            ],
            same_sense: true,
        },
        StepFaceOut {
            surface: StepSurfaceOut::Cylinder {
                origin: p(5.0, 5.0, 0.0),
                axis: z,
                radius: 2.0 * mm,
                ref_direction: None,
            },
            bounds: vec![StepBoundOut {
                outer: true,
                edges: vec![fwd(4), fwd(6), rev(5), rev(6)],
            }],
            same_sense: false,
        },
        StepFaceOut {
            surface: StepSurfaceOut::Sphere {
                center: p(20.0, 5.0, 0.0),
                radius: 3.0 * mm,
                axis: None,
                ref_direction: None,
            },
            bounds: vec![StepBoundOut {
                outer: true,
                edges: vec![fwd(7)],
            }],
            same_sense: true,
        },
        StepFaceOut {
            surface: StepSurfaceOut::BSpline(nurbs),
            bounds: vec![StepBoundOut {
                outer: true,
                edges: vec![fwd(8), fwd(9), fwd(10), fwd(11)],
            }],
            same_sense: true,
        },
    ];
    StepShell {
        name: "marr test shell".into(),
        vertices,
        edges,
        faces,
        pcurves: Vec::new(),
    }
}

#[test]
fn round_trip_through_the_reader() {
    let shell = sample_shell();
    for unit in [StepLengthUnit::Millimetre, StepLengthUnit::Metre] {
        let opts = StepWriteOptions {
            unit,
            ..Default::default()
        };
        let path = Path::new("shell.step");
        let text = step_shell_to_string(&shell, &opts, path).unwrap();
        assert!(text.contains("AUTOMOTIVE_DESIGN") && text.contains("OPEN_SHELL"));
        let model = read_step(text.as_bytes(), path).unwrap();
        let kinds: Vec<&str> = model.faces.iter().map(|f| f.surface.kind_name()).collect();
        assert_eq!(
            kinds,
            ["plane", "cylinder", "sphere", "bspline"],
            "{unit:?}"
        );
        match &model.faces[1].surface {
            StepSurface::Cylinder { placement, radius } => {
                assert!(
                    (radius - 2e-3).abs() < 1e-12,
                    "cylinder radius {radius} m vs 2 mm"
                );
                assert!((placement.location - Point3::new(5e-3, 5e-3, 0.0)).norm() < 1e-12);
                assert!((placement.axis.z.abs() - 1.0).abs() < 1e-12);
            }
            s => panic!("expected a cylinder, got {s:?}"),
        }
        match &model.faces[2].surface {
            StepSurface::Sphere { placement, radius } => {
                assert!((radius - 3e-3).abs() < 1e-12, "sphere radius {radius}");
                assert!((placement.location - Point3::new(20e-3, 5e-3, 0.0)).norm() < 1e-12);
            }
            s => panic!("expected a sphere, got {s:?}"),
        }
        match &model.faces[3].surface {
            StepSurface::BSpline(b) => {
                assert_eq!((b.u_degree, b.v_degree, b.u_count, b.v_count), (1, 1, 2, 2));
                assert!((b.control_points[3] - Point3::new(40e-3, 10e-3, 0.0)).norm() < 1e-12);
            }
            s => panic!("expected a B-spline, got {s:?}"),
        }
        // Loops: the plate has an outer square and an inner circle.
        let plate = &model.faces[0];
        assert_eq!(plate.bounds.len(), 2);
        assert!(plate.bounds[0].outer && !plate.bounds[1].outer);
        assert_eq!(plate.bounds[0].edges.len(), 4);
        assert!((plate.bounds[0].edges[1].start - Point3::new(10e-3, 0.0, 0.0)).norm() < 1e-12);
        assert!(!model.faces[1].same_sense);
    }
}

#[test]
fn invalid_shells_are_typed_errors() {
    let path = Path::new("bad.step");
    let mut s = sample_shell();
    s.faces[0].bounds[0].edges.swap(0, 1);
    let e = step_shell_to_string(&s, &StepWriteOptions::default(), path).unwrap_err();
    assert!(e.to_string().contains("loop"), "{e}");
    let mut s = sample_shell();
    s.edges[0].end = 99;
    assert!(step_shell_to_string(&s, &StepWriteOptions::default(), path).is_err());
    let mut s = sample_shell();
    s.vertices[0].x = f64::NAN;
    assert!(step_shell_to_string(&s, &StepWriteOptions::default(), path).is_err());
    let mut s = sample_shell();
    s.faces[1].surface = StepSurfaceOut::Cylinder {
        origin: Point3::origin(),
        axis: Unit::new_normalize(Vector3::z()),
        radius: -1.0,
        ref_direction: None,
    };
    assert!(step_shell_to_string(&s, &StepWriteOptions::default(), path).is_err());
}

use marr_testkit::occ_face_types;

#[test]
fn opencascade_reads_the_shell() {
    let dir = std::env::temp_dir().join(format!("marr_step_occ_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("shell.step");
    let text = step_shell_to_string(&sample_shell(), &StepWriteOptions::default(), &path).unwrap();
    std::fs::write(&path, text).unwrap();
    if let Some(types) = occ_face_types(&path) {
        assert_eq!(
            types,
            [
                "GeomAbs_Plane",
                "GeomAbs_Cylinder",
                "GeomAbs_Sphere",
                "GeomAbs_BSplineSurface"
            ],
            "OpenCASCADE face types"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
