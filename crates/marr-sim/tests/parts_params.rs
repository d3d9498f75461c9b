//! Part parameters: bad values give a typed error naming the parameter, never a panic;
//! random valid parameters always give a watertight part of the right volume.

#![allow(clippy::unwrap_used)]

use marr_geom::TriangleMesh;
use marr_sim::analytic::SimError;
use marr_sim::parts::{
    BlockHolesParams, BlockParams, BlockPocketParams, ConeParams, CylinderParams, Hole,
    LBracketParams, PartSpec, PocketShape, Resolution, ShaftStep, SphereParams, SteppedShaftParams,
    TorusParams,
};
use proptest::prelude::*;
use std::f64::consts::PI;

fn signed_volume(m: &TriangleMesh) -> f64 {
    (0..m.faces.len())
        .map(|f| {
            let [a, b, c] = m.triangle(f);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum()
}

fn bad_param(spec: PartSpec) -> &'static str {
    let v = spec.validate();
    let b = spec.build();
    match (v, b) {
        (
            Err(SimError::InvalidParameter { name, .. }),
            Err(SimError::InvalidParameter { name: n2, .. }),
        ) => {
            assert_eq!(name, n2, "validate and build disagree");
            name
        }
        other => panic!("expected an error for {spec:?}, got {other:?}"),
    }
}

fn hole(u: f64, v: f64, r: f64) -> Hole {
    Hole {
        center: [u, v],
        radius: r,
    }
}

#[test]
fn bad_parameters_are_named() {
    for x in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        let spec = PartSpec::Block(BlockParams {
            width: x,
            ..Default::default()
        });
        assert_eq!(bad_param(spec), "width");
        let spec = PartSpec::Sphere(SphereParams {
            radius: x,
            ..Default::default()
        });
        assert_eq!(bad_param(spec), "radius");
        let spec = PartSpec::Cylinder(CylinderParams {
            height: x,
            ..Default::default()
        });
        assert_eq!(bad_param(spec), "height");
    }
    // Holes leaving the face, overlapping, or of bad radius.
    for holes in [
        vec![hole(0.045, 0.0, 0.008)],
        vec![hole(0.0, 0.025, 0.008)],
        vec![hole(0.0, 0.0, 0.008), hole(0.015, 0.0, 0.008)],
        vec![hole(0.0, 0.0, -0.001)],
        vec![hole(f64::NAN, 0.0, 0.001)],
    ] {
        let spec = PartSpec::BlockHoles(BlockHolesParams {
            holes,
            ..Default::default()
        });
        assert_eq!(bad_param(spec), "holes");
    }
    let spec = PartSpec::BlockPocket(BlockPocketParams {
        depth: 0.04,
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "depth");
    let spec = PartSpec::BlockPocket(BlockPocketParams {
        pocket: PocketShape::Rectangular {
            length: 0.10,
            width: 0.01,
        },
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "pocket");
    let spec = PartSpec::BlockPocket(BlockPocketParams {
        center: [0.03, 0.0],
        ..BlockPocketParams::round()
    });
    assert_eq!(bad_param(spec), "pocket");
    // Shafts: equal neighbours, oversized chamfer, no steps.
    let s = |radius, length| ShaftStep { radius, length };
    let spec = PartSpec::SteppedShaft(SteppedShaftParams {
        steps: vec![s(0.01, 0.02), s(0.01, 0.02)],
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "steps");
    let spec = PartSpec::SteppedShaft(SteppedShaftParams {
        chamfer: 0.011,
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "chamfer");
    let spec = PartSpec::SteppedShaft(SteppedShaftParams {
        steps: vec![],
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "steps");
    let spec = PartSpec::Cone(ConeParams {
        top_radius: 0.05,
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "top_radius");
    let spec = PartSpec::Torus(TorusParams {
        minor: 0.05,
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "minor");
    // A base hole reaching into the upright plate, an upright hole above the top.
    let spec = PartSpec::LBracket(LBracketParams {
        base_holes: vec![hole(0.010, 0.0, 0.004)],
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "base_holes");
    let spec = PartSpec::LBracket(LBracketParams {
        upright_holes: vec![hole(0.078, 0.0, 0.004)],
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "upright_holes");
    let spec = PartSpec::LBracket(LBracketParams {
        thickness: 0.2,
        ..Default::default()
    });
    assert_eq!(bad_param(spec), "thickness");
    for res in [
        Resolution::ChordalTolerance(0.0),
        Resolution::ChordalTolerance(f64::NAN),
        Resolution::SegmentsPerCircle(2),
    ] {
        let spec = PartSpec::Torus(TorusParams::default()).with_resolution(res);
        assert_eq!(bad_param(spec), "resolution");
    }
}

#[test]
fn an_increasing_shaft_and_three_segment_circles_stay_watertight() {
    let s = |radius, length| ShaftStep { radius, length };
    let p = SteppedShaftParams {
        steps: vec![s(0.01, 0.02), s(0.02, 0.01), s(0.005, 0.03)],
        chamfer: 0.0,
        resolution: Resolution::SegmentsPerCircle(3),
    };
    let part = p.build().unwrap();
    let r = part.mesh.watertight_report();
    assert!(r.watertight && r.degenerate_faces == 0, "{r:?}");
    // Triangular prisms: area of the inscribed triangle is (3 sqrt 3 / 4) r^2.
    let k = 3.0 * 3f64.sqrt() / 4.0;
    let want = k * (0.01f64.powi(2) * 0.02 + 0.02f64.powi(2) * 0.01 + 0.005f64.powi(2) * 0.03);
    let got = signed_volume(&part.mesh);
    assert!(
        (got - want).abs() < 1e-15,
        "volume {got} vs inscribed-prism {want}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Random holes: an error, or a watertight genus-N block whose volume is the block minus
    /// the inscribed hole polygons (exactly, to 1e-12 relative).
    #[test]
    fn random_block_holes(
        holes in proptest::collection::vec((-0.05..0.05f64, -0.03..0.03f64, 0.0005..0.012f64), 0..5),
        n in 3u32..40,
    ) {
        let holes: Vec<Hole> = holes.iter().map(|&(u, v, r)| hole(u, v, r)).collect();
        let p = BlockHolesParams {
            holes: holes.clone(),
            resolution: Resolution::SegmentsPerCircle(n),
            ..Default::default()
        };
        match p.build() {
            Err(SimError::InvalidParameter { name, .. }) => prop_assert_eq!(name, "holes"),
            Err(e) => prop_assert!(false, "unexpected error {e:?}"),
            Ok(part) => {
                let r = part.mesh.watertight_report();
                prop_assert!(r.watertight && r.degenerate_faces == 0, "{:?}", r);
                let chi = part.mesh.vertices.len() as i64 - r.edges as i64 + part.mesh.faces.len() as i64;
                prop_assert_eq!(chi, 2 - 2 * holes.len() as i64);
                let poly = 0.5 * n as f64 * (2.0 * PI / n as f64).sin();
                let want = (0.10 * 0.06 - holes.iter().map(|h| poly * h.radius * h.radius).sum::<f64>()) * 0.03;
                let got = signed_volume(&part.mesh);
                prop_assert!((got - want).abs() < 1e-12 * want, "volume {} vs {}", got, want);
            }
        }
    }

    /// Random shafts: an error, or a watertight genus-0 shaft.
    #[test]
    fn random_shafts(
        steps in proptest::collection::vec((0.001..0.03f64, 0.001..0.05f64), 1..5),
        chamfer in 0.0..0.004f64,
    ) {
        let p = SteppedShaftParams {
            steps: steps.iter().map(|&(radius, length)| ShaftStep { radius, length }).collect(),
            chamfer,
            resolution: Resolution::ChordalTolerance(1e-4),
        };
        match p.build() {
            Err(SimError::InvalidParameter { name, .. }) => prop_assert!(name == "steps" || name == "chamfer"),
            Err(e) => prop_assert!(false, "unexpected error {e:?}"),
            Ok(part) => {
                let r = part.mesh.watertight_report();
                prop_assert!(r.watertight && r.degenerate_faces == 0, "{:?}", r);
                let chi = part.mesh.vertices.len() as i64 - r.edges as i64 + part.mesh.faces.len() as i64;
                prop_assert_eq!(chi, 2);
                prop_assert!(signed_volume(&part.mesh) > 0.0);
            }
        }
    }
}
