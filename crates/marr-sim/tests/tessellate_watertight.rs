//! Watertight tessellation of multi-patch B-spline models, with the chord error measured
//! against the exact surfaces by closest-point Newton.
#![allow(clippy::unwrap_used)]

use marr_geom::nurbs::{construct, ParametricSurface};
use marr_geom::{Point3, Vector3};
use marr_sim::bspline_parts::{self, BsplineModel};
use marr_sim::tessellate::{tessellate_model, tessellate_surface, TessellateParams, Tessellation};

/// Asserts watertightness, orientation against the surface normal, and the chord error.
fn check(model: &BsplineModel, t: &Tessellation, tol: f64, expect_closed: bool) -> f64 {
    let rep = t.mesh.watertight_report();
    if expect_closed {
        assert!(
            rep.watertight,
            "{}: not watertight: {rep:?}, shared {} open {}",
            model.name, t.shared_boundaries, t.open_boundaries
        );
        assert_eq!(t.open_boundaries, 0, "{}", model.name);
    }
    assert_eq!(rep.degenerate_faces, 0, "{}: {rep:?}", model.name);
    assert_eq!(rep.non_manifold_edges, 0, "{}: {rep:?}", model.name);
    assert_eq!(rep.inconsistent_edges, 0, "{}: {rep:?}", model.name);
    let labels = t.mesh.face_labels.as_ref().unwrap();
    let mut worst: f64 = 0.0;
    for f in 0..t.mesh.faces.len() {
        let s = &model.patches[labels[f] as usize];
        let tri = t.mesh.triangle(f);
        let uv = t.face_uv[f];
        // Corners lie on the surface (to the matching tolerance for shared vertices).
        for k in 0..3 {
            let p = s.eval(uv[k][0], uv[k][1]);
            assert!(
                (p - tri[k]).norm() < 1e-6,
                "{}: corner {k} of face {f} is {} m off its uv",
                model.name,
                (p - tri[k]).norm()
            );
        }
        let cu = (uv[0][0] + uv[1][0] + uv[2][0]) / 3.0;
        let cv = (uv[0][1] + uv[1][1] + uv[2][1]) / 3.0;
        let fnorm = t.mesh.face_cross(f).normalize();
        let sn = s.normal(cu, cv);
        if sn.norm() > 0.5 {
            assert!(
                fnorm.dot(&sn) > 0.5,
                "{}: face {f} flipped or folded (dot {})",
                model.name,
                fnorm.dot(&sn)
            );
        }
        let centroid = Point3::from((tri[0].coords + tri[1].coords + tri[2].coords) / 3.0);
        let mut probes = vec![(centroid, [cu, cv])];
        for (a, b) in [(0, 1), (1, 2), (2, 0)] {
            let m = Point3::from((tri[a].coords + tri[b].coords) * 0.5);
            probes.push((
                m,
                [0.5 * (uv[a][0] + uv[b][0]), 0.5 * (uv[a][1] + uv[b][1])],
            ));
        }
        for (q, guess) in probes {
            let cp = s.closest_point(&q, guess);
            worst = worst.max(cp.distance);
        }
    }
    assert!(
        worst <= tol,
        "{}: max distance of centroids/edge midpoints to the surface {worst} > tolerance {tol}",
        model.name
    );
    worst
}

fn params(tol: f64) -> TessellateParams {
    TessellateParams {
        chord_tolerance: tol,
        ..Default::default()
    }
}

#[test]
fn sphere_two_patches_and_one_patch() {
    let tol = 2e-4;
    let model = bspline_parts::sphere_model(Point3::new(0.0, 0.0, 0.5), 0.05).unwrap();
    let t = tessellate_model(&model, &params(tol)).unwrap();
    let worst = check(&model, &t, tol, true);
    assert_eq!(
        t.shared_boundaries, 2,
        "two meridian seams between the hemispheres"
    );
    // Closed genus-0 surface: V - E + F = 2.
    let rep = t.mesh.watertight_report();
    let euler = t.mesh.vertices.len() as i64 - rep.edges as i64 + t.mesh.faces.len() as i64;
    assert_eq!(euler, 2, "sphere Euler characteristic");
    let area = t.mesh.area();
    let exact = 4.0 * std::f64::consts::PI * 0.05f64.powi(2);
    assert!(
        (area - exact).abs() / exact < 0.01,
        "area {area} vs {exact}"
    );
    eprintln!("sphere: {} faces, worst {worst:.2e}", t.mesh.faces.len());

    let single = construct::sphere(Point3::origin(), 0.05).unwrap();
    let t1 = tessellate_surface(&single, tol).unwrap();
    let m1 = BsplineModel::try_new("one", vec![single], vec!["s".into()]).unwrap();
    check(&m1, &t1, tol, true);
}

#[test]
fn cylinder_with_differently_parameterised_caps() {
    let tol = 2e-4;
    let axis = nalgebra::Unit::new_normalize(Vector3::new(0.2, -0.3, 1.0));
    let model =
        bspline_parts::cylinder_model(Point3::new(0.1, 0.0, 0.0), axis, 0.03, 0.12).unwrap();
    let t = tessellate_model(&model, &params(tol)).unwrap();
    check(&model, &t, tol, true);
    // Seam + 5 bottom-rim pieces + 5 top-rim pieces (each rim cut at its 0-degree start
    // and at the caps' four 45-degree corners).
    assert_eq!(t.shared_boundaries, 11);
    let labels = t.mesh.face_labels.as_ref().unwrap();
    for p in 0..3u32 {
        assert!(labels.contains(&p), "patch {p} has faces");
    }
    let rep = t.mesh.watertight_report();
    let euler = t.mesh.vertices.len() as i64 - rep.edges as i64 + t.mesh.faces.len() as i64;
    assert_eq!(euler, 2);
    // Enclosed volume by the divergence theorem vs pi r^2 h.
    let vol: f64 = (0..t.mesh.faces.len())
        .map(|f| {
            let [a, b, c] = t.mesh.triangle(f);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum();
    let exact = std::f64::consts::PI * 0.03f64.powi(2) * 0.12;
    assert!(
        (vol - exact).abs() / exact < 0.01,
        "volume {vol} vs {exact}"
    );
}

#[test]
fn caps_with_refined_knots_still_match() {
    // Different knot vectors on the two sides of the rim: refine the top cap and the side.
    let tol = 5e-4;
    let mut model =
        bspline_parts::cylinder_model(Point3::origin(), Vector3::z_axis(), 0.04, 0.05).unwrap();
    model.patches[1] = model.patches[1].refine_u(&[0.3, 0.7]).unwrap();
    model.patches[0] = model.patches[0]
        .refine_u(&[0.1, 0.6])
        .unwrap()
        .refine_v(&[0.5])
        .unwrap();
    let t = tessellate_model(&model, &params(tol)).unwrap();
    check(&model, &t, tol, true);
}

#[test]
fn extruded_and_revolved_profiles() {
    let tol = 2e-4;
    let prof = bspline_parts::example_extrusion_profile().unwrap();
    let ext = bspline_parts::extruded_profile(&prof, Vector3::new(0.0, 0.01, 0.06)).unwrap();
    let t = tessellate_model(&ext, &params(tol)).unwrap();
    check(&ext, &t, tol, true);

    let rp = bspline_parts::example_revolution_profile().unwrap();
    let rev = bspline_parts::revolved_profile(&rp, Point3::origin(), Vector3::z_axis()).unwrap();
    assert_eq!(rev.patches.len(), 3, "side + two caps");
    let t = tessellate_model(&rev, &params(tol)).unwrap();
    check(&rev, &t, tol, true);
}

#[test]
fn torus_single_patch() {
    let tol = 2e-4;
    let model =
        bspline_parts::torus_model(Point3::new(0.0, 0.1, 0.0), Vector3::x_axis(), 0.08, 0.025)
            .unwrap();
    let t = tessellate_model(&model, &params(tol)).unwrap();
    check(&model, &t, tol, true);
    let rep = t.mesh.watertight_report();
    let euler = t.mesh.vertices.len() as i64 - rep.edges as i64 + t.mesh.faces.len() as i64;
    assert_eq!(euler, 0, "torus Euler characteristic");
}

#[test]
fn open_coons_patch_and_bad_params() {
    let tol = 2e-4;
    let model = bspline_parts::fig8_coons_patch(&Default::default()).unwrap();
    let t = tessellate_model(&model, &params(tol)).unwrap();
    check(&model, &t, tol, false);
    assert_eq!(t.open_boundaries, 4);
    assert!(t.mesh.watertight_report().boundary_edges > 0);
    assert!(tessellate_model(&model, &params(0.0)).is_err());
    assert!(tessellate_model(&model, &params(f64::NAN)).is_err());
}
