//! EGI acceptance tests (issue 3, seed 000 "Extended Gaussian image representation").
#![allow(clippy::unwrap_used)]

mod egi_common;

use egi_common::*;
use marr_geom::{Point3, PointCloud, TriangleMesh, UnitQuaternion, UnitVector3, Vector3};
use marr_represent::egi::*;
use proptest::prelude::*;
use std::f64::consts::PI;

fn egi(mesh: &TriangleMesh, level: usize) -> ExtendedGaussianImage {
    ExtendedGaussianImage::from_mesh(mesh, &EgiParams { level }).unwrap()
}

#[test]
fn icosphere_levels_tile_the_sphere() {
    let ico = Icosphere::new(4).unwrap();
    for level in 0..=4 {
        assert_eq!(
            ico.cells[level].len(),
            20 * 4usize.pow(level as u32),
            "cells at level {level}"
        );
        let total: f64 = (0..cell_count(level))
            .map(|c| ico.cell_solid_angle(level, c).unwrap())
            .sum();
        assert!(
            (total - 4.0 * PI).abs() < 1e-9,
            "level {level} solid angles sum to {total}, expected 4 pi"
        );
        for c in 0..cell_count(level) {
            assert!(
                ico.cell_solid_angle(level, c).unwrap() > 0.0,
                "cell {c} at level {level} is CCW from outside"
            );
        }
        if level > 0 {
            for p in 0..cell_count(level - 1) {
                let kids: f64 = (4 * p..4 * p + 4)
                    .map(|c| ico.cell_solid_angle(level, c).unwrap())
                    .sum();
                let parent = ico.cell_solid_angle(level - 1, p).unwrap();
                assert!(
                    (kids - parent).abs() < 1e-12,
                    "children of {p} at level {level} tile it: {kids} vs {parent}"
                );
            }
        }
    }
    // Angular cell size: 63.43 deg at level 0 (the icosahedron edge), then about half per level.
    let s0 = ico.angular_cell_size(0).unwrap();
    assert!(
        (s0.to_degrees() - 63.434_948_8).abs() < 1e-6,
        "icosahedron edge arc {}",
        s0.to_degrees()
    );
    for level in 1..=4 {
        let r = ico.angular_cell_size(level).unwrap() / ico.angular_cell_size(level - 1).unwrap();
        assert!(
            (0.45..0.6).contains(&r),
            "cell size ratio {r} at level {level}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]
    #[test]
    fn lookup_descends_in_at_most_20_plus_4n_tests(x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0) {
        prop_assume!(x * x + y * y + z * z > 1e-6);
        let ico = Icosphere::new(5).unwrap();
        let d = Vector3::new(x, y, z).normalize();
        for level in 0..=5 {
            let l = ico.locate(&d, level).unwrap();
            prop_assert!(l.tests <= 20 + 4 * level, "{} tests at level {level}", l.tests);
            for k in 1..=level {
                prop_assert_eq!(l.path[k] / 4, l.path[k - 1]);
            }
            // Oracle: the cell's spherical triangle contains d (brute-force corner test).
            let [a, b, c] = ico.corners(level, l.path[level] as usize).unwrap();
            for (p, q) in [(a, b), (b, c), (c, a)] {
                prop_assert!(p.cross(&q).normalize().dot(&d) >= -1e-12, "d outside its cell at level {level}");
            }
        }
    }
}

#[test]
fn worst_case_lookup_reaches_but_never_exceeds_the_bound() {
    let ico = Icosphere::new(3).unwrap();
    let mut worst = 0;
    for i in 0..20_000 {
        let d = dir(
            (1.0 - 2.0 * (i as f64 + 0.5) / 20_000.0).acos(),
            i as f64 * 2.399_963,
        );
        worst = worst.max(ico.locate(&d, 3).unwrap().tests);
    }
    assert_eq!(
        worst,
        20 + 4 * 3,
        "worst case over 20,000 directions must hit 4n + 20 = 32 exactly"
    );
}

#[test]
fn total_mass_equals_surface_area() {
    let meshes = [
        ("sphere", geodesic_sphere_mesh(5, 0.07).unwrap()),
        ("box", box_mesh([0.3, 0.2, 0.1])),
        ("lumpy", lumpy_sphere(4, 0.05)),
        ("pocket block", pocket_block(0.01)),
        ("cylinder", cylinder_mesh(0.02, 0.08, 64, 8)),
    ];
    for (name, m) in &meshes {
        let e = egi(m, 4);
        let area = m.area();
        for level in 0..=4 {
            let mass: f64 = e.weights(level).unwrap().iter().sum();
            assert!(
                (mass - area).abs() <= 1e-9 * area,
                "{name}: level {level} mass {mass} vs area {area} (1e-9 relative)"
            );
        }
        assert_eq!(e.skipped, 0, "{name}: no face skipped");
    }
}

#[test]
fn parent_weight_is_exactly_the_sum_of_its_children() {
    let e = egi(&lumpy_sphere(4, 0.05), 5);
    for level in 0..5 {
        for p in 0..cell_count(level) {
            let kids = &e.levels[level + 1][4 * p..4 * p + 4];
            assert_eq!(
                e.levels[level][p],
                kids[0] + kids[1] + kids[2] + kids[3],
                "cell {p} at level {level}"
            );
            let mk: Vector3<f64> = e.mass_vectors[level + 1][4 * p..4 * p + 4].iter().sum();
            assert_eq!(
                e.mass_vectors[level][p], mk,
                "mass vector of cell {p} at level {level}"
            );
        }
    }
}

#[test]
fn mass_centroid_of_closed_objects_is_the_origin() {
    let closed = [
        ("sphere", geodesic_sphere_mesh(5, 0.07).unwrap()),
        ("box", box_mesh([0.3, 0.2, 0.1])),
        ("lumpy", lumpy_sphere(4, 0.05)),
        ("pocket block", pocket_block(0.01)),
        ("cylinder", cylinder_mesh(0.02, 0.08, 64, 8)),
    ];
    for (name, m) in &closed {
        let e = egi(m, 3);
        let c = e.mass_centroid().norm();
        assert!(
            c <= 1e-6 * m.area(),
            "{name}: |sum area x normal| = {c} must be within 1e-6 of the area {}",
            m.area()
        );
    }
    // An open box (top removed) is not balanced: its centroid is the missing face's area.
    let mut open = box_mesh([0.3, 0.2, 0.1]);
    let top: Vec<usize> = (0..open.faces.len())
        .filter(|&f| open.face_cross(f).z > 0.0)
        .collect();
    open.faces = (0..open.faces.len())
        .filter(|f| !top.contains(f))
        .map(|f| open.faces[f])
        .collect();
    let c = egi(&open, 3).mass_centroid();
    assert!(
        (c.z + 0.3 * 0.2).abs() < 1e-12,
        "open box centroid z {} = -(top area 0.06)",
        c.z
    );
}

/// Invariance under rotation, to within cell quantisation. Measure: the EGI of the rotated
/// object is rotated back by re-binning its level-5 cells (mean normals, 1/8 of a level-2
/// cell across) and compared at level 2 with the EGI of the unrotated object; the L1
/// distance over the total mass is the fraction of area that changed level-2 cell.
#[test]
fn weights_are_invariant_under_rotation_within_cell_quantisation() {
    let objects = [
        ("lumpy", lumpy_sphere(5, 0.05)),
        ("cylinder", cylinder_mesh(0.02, 0.08, 256, 16)),
    ];
    for (name, m) in &objects {
        let e = egi(m, 5);
        let mut worst: f64 = 0.0;
        for seed in 0..5 {
            let q = random_rotation(seed);
            let back = egi(&rotate_mesh(m, &q), 5).rotated(&q.inverse()).unwrap();
            let area = m.area();
            assert!(
                (back.total_mass() - area).abs() < 1e-9 * area,
                "{name}: rotation keeps the mass"
            );
            let l1 = e.l1_distance(&back, 2).unwrap() / area;
            let l1_coarse = e.l1_distance(&back, 0).unwrap() / area;
            eprintln!("{name} seed {seed}: L1/area level 2 = {l1:.4}, level 0 = {l1_coarse:.4}");
            worst = worst.max(l1);
        }
        // Measured at most 2.6% (lumpy) and 2.5% (cylinder): the area in level-5 cells that
        // straddle level-2 boundaries and whose mean normal lands on the other side.
        assert!(
            worst < 0.05,
            "{name}: worst L1/area {worst} at level 2 must be below 5%"
        );
    }
}

/// Seed 000 Fig. 14: a cylinder of length twice its diameter maps to two cap cells and a band.
#[test]
fn cylinder_of_length_twice_diameter_gives_two_cap_cells_and_a_band() {
    let (r, len) = (0.02, 0.08);
    let z_mesh = cylinder_mesh(r, len, 128, 4);
    // A generic axis so that +-axis fall inside cells, not on their edges.
    let q =
        UnitQuaternion::rotation_between(&Vector3::z(), &Vector3::new(0.3, -0.45, 0.84)).unwrap();
    let m = rotate_mesh(&z_mesh, &q);
    let axis = q * Vector3::z();
    let ico = Icosphere::new(3).unwrap();
    let e = egi(&m, 3);
    let n = 128.0;
    let cap_area = 0.5 * n * r * r * (2.0 * PI / n).sin();
    let side_area = n * 2.0 * r * (PI / n).sin() * len;
    for level in 0..=3 {
        let w = e.weights(level).unwrap();
        let top = ico
            .cell_of(&UnitVector3::new_normalize(axis), level)
            .unwrap();
        let bottom = ico
            .cell_of(&UnitVector3::new_normalize(-axis), level)
            .unwrap();
        assert!(
            (w[top] - cap_area).abs() < 1e-12 || level < 2,
            "level {level}: top cap cell {} vs {cap_area}",
            w[top]
        );
        if level == 3 {
            // At level 3 the band (within 90 +- 0 deg of the axis) cannot reach the cap cells.
            assert!(
                (w[top] - cap_area).abs() < 1e-12 && (w[bottom] - cap_area).abs() < 1e-12,
                "cap cells hold exactly the caps"
            );
            let band: f64 = (0..cell_count(3))
                .filter(|&c| c != top && c != bottom)
                .map(|c| w[c])
                .sum();
            assert!(
                (band - side_area).abs() < 1e-12,
                "band mass {band} vs side area {side_area}"
            );
            // Every band cell straddles the great circle perpendicular to the axis.
            let mut band_cells = 0;
            for c in 0..cell_count(3) {
                if c == top || c == bottom || w[c] == 0.0 {
                    continue;
                }
                band_cells += 1;
                let dots: Vec<f64> = ico
                    .corners(3, c)
                    .unwrap()
                    .iter()
                    .map(|k| k.dot(&axis))
                    .collect();
                let (lo, hi) = dots
                    .iter()
                    .fold((f64::MAX, f64::MIN), |(a, b), &d| (a.min(d), b.max(d)));
                assert!(
                    lo <= 1e-12 && hi >= -1e-12,
                    "band cell {c} does not cross the equator: dots {dots:?}"
                );
            }
            // The equator crosses about 2 pi / (cell size) cells, times ~2 for the triangles'
            // zig-zag; measured 78 for this axis.
            assert!((40..=120).contains(&band_cells), "{band_cells} band cells");
            eprintln!("level 3: {band_cells} band cells, caps {cap_area} m^2 each");
        }
    }
}

fn rotation_recovery(name: &str, mesh: &TriangleMesh, level: usize, seeds: std::ops::Range<u64>) {
    let ico = Icosphere::new(level).unwrap();
    let cell = ico.angular_cell_size(level).unwrap();
    let a = egi(mesh, level);
    for seed in seeds {
        let q = random_rotation(seed + 100);
        let b = egi(&rotate_mesh(mesh, &q), level);
        let t = std::time::Instant::now();
        let fit = estimate_rotation(&a, &b, &EgiAlignParams::default()).unwrap();
        let err = fit.b_from_a.angle_to(&q);
        eprintln!(
            "{name} level {level} seed {seed}: error {:.3} deg (cell {:.2} deg), score {:.4}, {} evals, {:.0} ms",
            err.to_degrees(), cell.to_degrees(), fit.score, fit.evaluations, t.elapsed().as_secs_f64() * 1e3
        );
        assert!(
            err < cell,
            "{name}: rotation error {} deg must be below the level-{level} cell size {} deg",
            err.to_degrees(),
            cell.to_degrees()
        );
        // Regression guard, tighter than the acceptance bound: measured at most 6% of a cell.
        assert!(
            err < 0.25 * cell,
            "{name}: rotation error {} deg above a quarter cell",
            err.to_degrees()
        );
        assert!(
            fit.score > 0.9,
            "{name}: normalised correlation {}",
            fit.score
        );
    }
}

#[test]
fn orientation_is_recovered_within_the_cell_size_lumpy_sphere() {
    rotation_recovery("lumpy sphere", &lumpy_sphere(4, 0.05), 3, 0..3);
}

#[test]
fn orientation_is_recovered_within_the_cell_size_chamfered_box() {
    // A rectilinear object cannot be used: a closed surface has as much area facing +x as -x,
    // so its EGI is symmetric under the 180-degree turns about the axes. A box with one
    // corner cut off by a generic plane has no rotational symmetry (Minkowski: a convex
    // polyhedron is determined by its EGI).
    let m = chamfered_box([0.3, 0.2, 0.1], [0.12, 0.07, 0.05]);
    assert!(m.is_watertight(), "{:?}", m.watertight_report());
    assert_eq!(
        m.faces.len(),
        3 * 3 + 3 * 2 + 1,
        "3 pentagons, 3 rectangles, 1 triangle"
    );
    rotation_recovery("chamfered box", &m, 2, 0..6);
    rotation_recovery("chamfered box", &m, 3, 3..4);
}

#[test]
fn one_egi_per_part() {
    let m = cylinder_mesh(0.02, 0.08, 64, 4);
    let parts = egi_per_label(&m, &EgiParams { level: 2 }).unwrap();
    let labels: Vec<u32> = parts.iter().map(|p| p.label).collect();
    assert_eq!(labels, vec![0, 1, 2]);
    let whole = egi(&m, 2);
    for level in 0..=2 {
        for c in 0..cell_count(level) {
            let sum: f64 = parts.iter().map(|p| p.egi.levels[level][c]).sum();
            assert!(
                (sum - whole.levels[level][c]).abs() < 1e-15,
                "parts sum to the whole at cell {c}"
            );
        }
    }
    // The side's EGI is balanced (a closed band of normals), each cap's is not.
    assert!(parts[0].egi.mass_centroid().norm() < 1e-12 * parts[0].egi.total_mass());
    let cap = parts[1].egi.mass_centroid();
    assert!(
        (cap.z - parts[1].egi.total_mass()).abs() < 1e-12,
        "top cap's mass all at +z"
    );
}

#[test]
fn cloud_egi_matches_mesh_egi() {
    let m = box_mesh([0.3, 0.2, 0.1]);
    let normals = m.face_normals();
    let areas: Vec<f64> = (0..m.faces.len())
        .map(|f| 0.5 * m.face_cross(f).norm())
        .collect();
    let mut cloud = PointCloud::from_points(vec![Point3::origin(); m.faces.len()]);
    cloud.normals = Some(normals);
    let e = ExtendedGaussianImage::from_cloud(&cloud, &areas, &EgiParams { level: 3 }).unwrap();
    assert_eq!(e, egi(&m, 3));
    cloud.normals = None;
    assert_eq!(
        ExtendedGaussianImage::from_cloud(&cloud, &areas, &EgiParams { level: 3 }),
        Err(EgiError::MissingNormals)
    );
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let m = box_mesh([1.0, 1.0, 1.0]);
    assert!(matches!(
        ExtendedGaussianImage::from_mesh(&m, &EgiParams { level: 8 }),
        Err(EgiError::LevelTooHigh { level: 8, max: 7 })
    ));
    let mut bad = m.clone();
    bad.faces.push([0, 1, 99]);
    assert!(matches!(
        ExtendedGaussianImage::from_mesh(&bad, &EgiParams::default()),
        Err(EgiError::Geom(_))
    ));
    let mut nan = m.clone();
    nan.vertices[0].x = f64::NAN;
    let e = ExtendedGaussianImage::from_mesh(&nan, &EgiParams::default()).unwrap();
    assert_eq!(
        e.skipped, 6,
        "the 6 faces touching the NaN vertex are skipped"
    );
    let ico = Icosphere::new(2).unwrap();
    assert!(matches!(
        ico.locate(&Vector3::zeros(), 1),
        Err(EgiError::BadDirection { .. })
    ));
    assert!(matches!(
        ico.locate(&Vector3::x(), 3),
        Err(EgiError::LevelTooHigh { .. })
    ));
    let empty =
        ExtendedGaussianImage::from_mesh(&TriangleMesh::default(), &EgiParams::default()).unwrap();
    assert!(matches!(
        estimate_rotation(&empty, &egi(&m, 3), &EgiAlignParams::default()),
        Err(EgiError::EmptyImage { .. })
    ));
    let mut broken = egi(&m, 2);
    broken.levels[1].pop();
    assert!(matches!(broken.validate(), Err(EgiError::Malformed(_))));
}

#[test]
fn egi_round_trips_through_json_and_renders() {
    let e = egi(&lumpy_sphere(3, 0.05), 3);
    let json = serde_json::to_string(&e).unwrap();
    let back: ExtendedGaussianImage = serde_json::from_str(&json).unwrap();
    back.validate().unwrap();
    // serde_json's default float parser may differ from the written value in the last bit.
    for level in 0..=3 {
        for (x, y) in e.levels[level].iter().zip(&back.levels[level]) {
            assert!(
                (x - y).abs() <= 1e-15 * x.abs().max(1e-300),
                "weight {x} came back as {y}"
            );
        }
    }
    let cells = egi_cells_for_rendering(&e, 2).unwrap();
    assert_eq!(cells.len(), 320);
    let total: f64 = cells.iter().map(|c| c.weight).sum();
    assert!((total - e.total_mass()).abs() < 1e-12);
}
