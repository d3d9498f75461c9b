//! Malformed STEP: typed errors with lines and entity numbers, never a panic; unit and
//! complex-entity handling on small hand-written files.
#![allow(clippy::unwrap_used)]

use marr_io::step::{parse_exchange, read_step, StepError, StepSurface};
use proptest::prelude::*;

fn wrap(data: &str) -> String {
    format!(
        "ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION(('t'),'2;1');\nFILE_SCHEMA(('AUTOMOTIVE_DESIGN'));\nENDSEC;\nDATA;\n{data}ENDSEC;\nEND-ISO-10303-21;\n"
    )
}

/// A millimetre file with one cylinder face (radius 5 mm) and one rational B-spline face.
fn sample() -> String {
    wrap(concat!(
        "/* units */\n",
        "#1 = ( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) );\n",
        "#2 = ( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) );\n",
        "#3 = ( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNIT_ASSIGNED_CONTEXT((#1,#2)) REPRESENTATION_CONTEXT('','') );\n",
        "#10 = CARTESIAN_POINT('', (1., 2., 3.));\n",
        "#11 = DIRECTION('', (0., 0., 2.));\n",
        "#12 = DIRECTION('', (1., 0., 0.5));\n",
        "#13 = AXIS2_PLACEMENT_3D('', #10, #11, #12);\n",
        "#14 = CYLINDRICAL_SURFACE('', #13, 5.);\n",
        "#15 = ADVANCED_FACE('', (), #14, .T.);\n",
        "#20 = CARTESIAN_POINT('', (0., 0., 0.));\n",
        "#21 = CARTESIAN_POINT('', (0., 10., 0.));\n",
        "#22 = CARTESIAN_POINT('', (10., 0., 1.));\n",
        "#23 = CARTESIAN_POINT('', (10., 10., 1.E0));\n",
        "#24 = ( BOUNDED_SURFACE() B_SPLINE_SURFACE(1, 1, ((#20, #21), (#22, #23)), .UNSPECIFIED., .F., .F., .F.)\n",
        "  B_SPLINE_SURFACE_WITH_KNOTS((2, 2), (2, 2), (0., 1.), (0., 1.), .UNSPECIFIED.)\n",
        "  GEOMETRIC_REPRESENTATION_ITEM() RATIONAL_B_SPLINE_SURFACE(((1., 2.), (0.5, 1.)))\n",
        "  REPRESENTATION_ITEM('') SURFACE() );\n",
        "#25 = ADVANCED_FACE('it''s', (), #24, .F.);\n",
    ))
}

#[test]
fn millimetre_unit_and_rational_complex_bspline() {
    let m = read_step(sample().as_bytes(), "s.step".as_ref()).unwrap();
    assert_eq!(m.unit_name.as_deref(), Some("MILLI METRE"));
    assert!((m.unit_m - 1e-3).abs() < 1e-18);
    assert_eq!(m.faces.len(), 2);
    match &m.faces[0].surface {
        StepSurface::Cylinder { placement, radius } => {
            assert!(
                (radius - 0.005).abs() < 1e-15,
                "5 mm = 0.005 m, got {radius}"
            );
            assert!(
                (placement.location.coords - nalgebra::Vector3::new(1e-3, 2e-3, 3e-3)).norm()
                    < 1e-15
            );
            assert!((placement.axis.z - 1.0).abs() < 1e-15, "axis normalised");
            // ref_direction (1, 0, 0.5) made orthogonal to z -> x.
            assert!((placement.ref_direction.x - 1.0).abs() < 1e-15);
        }
        other => panic!("expected a cylinder, got {other:?}"),
    }
    assert!(m.faces[0].same_sense && !m.faces[1].same_sense);
    match &m.faces[1].surface {
        StepSurface::BSpline(b) => {
            assert_eq!((b.u_degree, b.v_degree, b.u_count, b.v_count), (1, 1, 2, 2));
            assert_eq!(b.u_knots, vec![0.0, 0.0, 1.0, 1.0]);
            assert_eq!(b.weights.as_deref(), Some(&[1.0, 2.0, 0.5, 1.0][..]));
            assert!((b.control_points[3].x - 0.01).abs() < 1e-15);
        }
        other => panic!("expected a B-spline, got {other:?}"),
    }
}

#[test]
fn inch_conversion_based_unit() {
    let f = wrap(concat!(
        "#1 = ( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT($,.METRE.) );\n",
        "#2 = LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(0.0254), #1);\n",
        "#3 = ( CONVERSION_BASED_UNIT('INCH', #2) LENGTH_UNIT() NAMED_UNIT(#4) );\n",
        "#4 = DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.);\n",
        "#5 = ( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNIT_ASSIGNED_CONTEXT((#3)) REPRESENTATION_CONTEXT('','') );\n",
        "#6 = CARTESIAN_POINT('', (1., 0., 0.));\n",
        "#7 = AXIS2_PLACEMENT_3D('', #6, $, $);\n",
        "#8 = SPHERICAL_SURFACE('', #7, 2.);\n",
        "#9 = ADVANCED_FACE('', (), #8, .T.);\n",
    ));
    let m = read_step(f.as_bytes(), "i.step".as_ref()).unwrap();
    assert_eq!(m.unit_name.as_deref(), Some("INCH"));
    match &m.faces[0].surface {
        StepSurface::Sphere { placement, radius } => {
            assert!(
                (radius - 0.0508).abs() < 1e-15,
                "2 in = 0.0508 m, got {radius}"
            );
            assert!((placement.location.x - 0.0254).abs() < 1e-15);
        }
        other => panic!("expected a sphere, got {other:?}"),
    }
}

fn err(text: &str) -> StepError {
    read_step(text.as_bytes(), "bad.step".as_ref()).unwrap_err()
}

#[test]
fn unbalanced_parentheses_give_the_line() {
    let e = err(&wrap(
        "#1 = CARTESIAN_POINT('', (0., 0., 0.);\n#2 = DIRECTION('', (1., 0., 0.));\n",
    ));
    match e {
        StepError::Syntax { line, .. } => assert_eq!(line, 7, "the `#1` line"),
        other => panic!("expected a syntax error, got {other}"),
    }
    let e = err(&wrap("#1 = CARTESIAN_POINT('', (0., 0., 0.)));\n"));
    assert!(matches!(e, StepError::Syntax { line: 7, .. }), "{e}");
}

#[test]
fn dangling_reference_names_both_entities() {
    let e = err(&wrap("#5 = ADVANCED_FACE('', (), #99, .T.);\n"));
    match e {
        StepError::DanglingReference {
            entity,
            target,
            line,
            ..
        } => {
            assert_eq!((entity, target, line), (5, 99, 7));
        }
        other => panic!("expected a dangling reference, got {other}"),
    }
}

#[test]
fn wrong_parameters_are_bad_entities() {
    let e = err(&wrap(
        "#1 = CARTESIAN_POINT('', (0., 0.));\n#2 = AXIS2_PLACEMENT_3D('', #1, $, $);\n#3 = PLANE('', #2);\n#4 = ADVANCED_FACE('', (), #3, 7);\n",
    ));
    assert!(matches!(e, StepError::BadEntity { entity: 4, .. }), "{e}");
    let e = err(&wrap(
        "#1 = CYLINDRICAL_SURFACE('', 3.0, 1.0);\n#2 = ADVANCED_FACE('', (), #1, .T.);\n",
    ));
    assert!(matches!(e, StepError::BadEntity { entity: 1, .. }), "{e}");
}

#[test]
fn huge_knot_multiplicity_is_rejected_before_allocating() {
    let e = err(&wrap(concat!(
        "#1 = CARTESIAN_POINT('', (0., 0., 0.));\n",
        "#2 = B_SPLINE_SURFACE_WITH_KNOTS('', 1, 1, ((#1, #1), (#1, #1)), .UNSPECIFIED., .F., .F., .F.,\n",
        "  (1000000000000000000, 2), (2, 2), (0., 1.), (0., 1.), .UNSPECIFIED.);\n",
        "#3 = ADVANCED_FACE('', (), #2, .T.);\n",
    )));
    match e {
        StepError::BadEntity {
            entity, message, ..
        } => {
            assert_eq!(entity, 2);
            assert!(message.contains("multiplicities"), "{message}");
        }
        other => panic!("expected a bad entity, got {other}"),
    }
}

#[test]
fn deep_nesting_duplicates_and_truncation() {
    let deep = wrap(&format!(
        "#1 = X({}{});\n",
        "(".repeat(100_000),
        ")".repeat(100_000)
    ));
    assert!(matches!(err(&deep), StepError::Syntax { .. }));
    let dup = wrap("#1 = DIRECTION('', (1., 0., 0.));\n#1 = DIRECTION('', (1., 0., 0.));\n");
    assert!(
        matches!(err(&dup), StepError::Syntax { line: 8, .. }),
        "{}",
        err(&dup)
    );
    assert!(matches!(err("hello"), StepError::Syntax { line: 1, .. }));
    assert!(matches!(err(""), StepError::Syntax { .. }));
    let s = sample();
    for cut in (0..s.trim_end().len() - 1).step_by(7) {
        let r = read_step(&s.as_bytes()[..cut], "t.step".as_ref());
        assert!(r.is_err(), "a file cut at byte {cut} must not parse");
    }
    let unterminated = "ISO-10303-21;\nDATA;\n#1 = X('abc);\n";
    assert!(matches!(
        err(unterminated),
        StepError::Syntax { line: 3, .. }
    ));
}

#[test]
fn exchange_header_and_comments() {
    let f = parse_exchange(sample().as_bytes(), "s.step".as_ref()).unwrap();
    assert_eq!(f.schemas(), vec!["AUTOMOTIVE_DESIGN".to_string()]);
    assert_eq!(f.entities.len(), 15, "#1-#3, #10-#15, #20-#25");
    assert!(f.entities[&24].complex);
    assert_eq!(f.entities[&25].records[0].params[0].as_str(), Some("it's"));
}

#[test]
fn real_files_survive_truncation() {
    let Some(path) =
        marr_testkit::data_path("abc-sample/00000050_80d90bfdd2e74e709956122a_step_000.step")
    else {
        return;
    };
    let bytes = std::fs::read(path).unwrap();
    for k in 1..40 {
        let cut = bytes.len() * k / 40;
        assert!(
            read_step(&bytes[..cut], "t.step".as_ref()).is_err(),
            "cut at {cut}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    /// Overwriting bytes of a valid file: an error or a model, never a panic.
    #[test]
    fn corrupted_bytes_never_panic(edits in proptest::collection::vec((0usize..2000, any::<u8>()), 1..8)) {
        let mut b = sample().into_bytes();
        let n = b.len();
        for (at, byte) in edits {
            b[at % n] = byte;
        }
        let _ = read_step(&b, "c.step".as_ref());
    }

    /// Deleting a span: an error or a model, never a panic.
    #[test]
    fn deleted_spans_never_panic(start in 0usize..2000, len in 1usize..50) {
        let mut b = sample().into_bytes();
        let s = start % b.len();
        let e = (s + len).min(b.len());
        b.drain(s..e);
        let _ = read_step(&b, "d.step".as_ref());
    }
}
