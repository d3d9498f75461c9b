//! Edge primitives and contours at known discontinuities of coloured simulated scenes
//! (fixed seeds): a colour edge on one plane (surface edge) and a depth step (occluding).

#![allow(clippy::unwrap_used)]

use marr_ecv::{build_hierarchy, EcvLevel, EcvParams, EdgeKind};
use marr_geom::{Aabb, Point3, Vector3};
use marr_sim::analytic::{scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use marr_sim::appearance::{colorize_scan, SurfaceAppearance, Texture};

fn half(z: f64, x0: f64, x1: f64, label: u32) -> ScenePatch {
    ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::new(0.0, 0.0, z),
            normal: -Vector3::z(),
        },
        clip: Some(Aabb {
            min: Point3::new(x0, -10.0, 0.0),
            max: Point3::new(x1, 10.0, 10.0),
        }),
        label,
    }
}

fn scene(z_left: f64, z_right: f64) -> marr_geom::RangeImage {
    let mut s = scan_scene(
        &[half(z_left, -10.0, 0.0, 1), half(z_right, 0.0, 10.0, 2)],
        &AnalyticScanParams {
            noise_sigma_m: 1.425e-3,
            seed: 9,
            ..Default::default()
        },
    )
    .unwrap();
    colorize_scan(
        &mut s,
        &[
            SurfaceAppearance {
                label: 1,
                albedo: [40, 40, 200],
                texture: Texture::Uniform,
            },
            SurfaceAppearance {
                label: 2,
                albedo: [230, 200, 60],
                texture: Texture::Uniform,
            },
        ],
        [0, 0, 0, 255],
    );
    s.image
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn colour_edge_on_a_plane_is_a_surface_edge_at_the_boundary() {
    let img = scene(1.0, 1.0);
    let h = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Texlets).unwrap();
    let e = &h.edges.primitives;
    // The boundary x = 0 is the column cx = 319.5 (rays through x = 0).
    let near: Vec<_> = e
        .iter()
        .filter(|p| (p.pixel[0] - 319.5).abs() < 6.0)
        .collect();
    assert!(
        near.len() > 40,
        "primitives along a 480-row edge at 10 px spacing: {}",
        near.len()
    );
    let off = median(near.iter().map(|p| (p.pixel[0] - 319.5).abs()).collect());
    eprintln!(
        "colour edge: {} primitives, {} near the boundary, median offset {off:.2} px",
        e.len(),
        near.len()
    );
    assert!(off < 0.5, "median position error {off} px");
    for p in &near {
        assert!(
            p.direction_2d[1].abs() > 0.99,
            "vertical edge: {:?}",
            p.direction_2d
        );
        assert_eq!(
            p.kind,
            Some(EdgeKind::Surface),
            "no depth jump across a colour edge"
        );
        // Dark (blue, left of x = 0) on the left, bright (yellow) on the right.
        assert!(
            p.color_right[0] > 200.0 && p.color_left[2] > 180.0,
            "{:?} {:?}",
            p.color_left,
            p.color_right
        );
        assert!(
            (p.phase.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-9,
            "a step"
        );
        assert!((p.position.unwrap().z - 1.0).abs() < 0.01);
    }
    let longest = h
        .edges
        .contours
        .iter()
        .max_by(|a, b| a.length_m.total_cmp(&b.length_m))
        .unwrap();
    eprintln!(
        "longest contour {:.3} m, direction {:?}",
        longest.length_m, longest.direction
    );
    assert!(
        longest.length_m > 0.5,
        "the edge spans 0.9 m at 1 m: {}",
        longest.length_m
    );
    assert!(longest.direction.y.abs() > 0.99);
    assert_eq!(longest.occluding, 0);
}

#[test]
fn depth_step_gives_occluding_edges_on_the_nearer_surface() {
    let img = scene(1.0, 1.5);
    let h = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Texlets).unwrap();
    let near: Vec<_> = h
        .edges
        .primitives
        .iter()
        .filter(|p| (p.pixel[0] - 319.5).abs() < 6.0)
        .collect();
    assert!(near.len() > 40, "{}", near.len());
    let occ = near
        .iter()
        .filter(|p| p.kind == Some(EdgeKind::Occluding))
        .count();
    eprintln!("depth step: {occ} of {} primitives occluding", near.len());
    assert!(
        occ as f64 > 0.9 * near.len() as f64,
        "{occ} of {}",
        near.len()
    );
    let z = median(
        near.iter()
            .filter_map(|p| p.position.map(|q| q.z))
            .collect(),
    );
    assert!(
        (z - 1.0).abs() < 0.01,
        "occluding edges lie on the nearer plane: z {z}"
    );
    let jump = median(near.iter().filter_map(|p| p.depth_jump_m).collect());
    assert!(
        (jump - 0.5).abs() < 0.02,
        "left-to-right depth jump {jump} m"
    );
}

#[test]
fn no_colour_no_edges_with_a_reason() {
    let mut img = scene(1.0, 1.5);
    img.colors = None;
    let h = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Texlets).unwrap();
    assert!(h.edges.primitives.is_empty());
    assert!(h
        .empty_levels
        .iter()
        .any(|e| e.level == "edges" && e.reason.contains("no colour")));
}
