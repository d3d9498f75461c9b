//! B-rep extraction on simulated range images of built-in parts (ABW-like noise, 0.5 mm).
#![allow(clippy::unwrap_used)]

use marr_segment::brep::{build_brep, Brep, BrepParams, CurveKind, VertexKind};
use marr_segment::specialize::Specialised;
use marr_segment::{segment_range_image, SegmentParams};
use marr_sim::analytic::look_at;
use marr_sim::parts::{by_name, BlockHolesParams, CylinderParams, Hole, Resolution};
use marr_sim::scene::Scene;
use marr_sim::sensor::{NoiseModel, SimSensor};
use nalgebra::{Isometry3, Point3, Vector3};

fn ortho(width: usize, height: usize, spacing: f64) -> SimSensor {
    SimSensor::Orthographic {
        x0: -(width as f64) * spacing / 2.0,
        y0: -(height as f64) * spacing / 2.0,
        dx: spacing,
        dy: spacing,
        width,
        height,
    }
}

fn scan_and_brep(
    mesh: &marr_geom::TriangleMesh,
    sensor: &SimSensor,
    world_from_sensor: &Isometry3<f64>,
    seed: u64,
) -> Brep {
    let scene = Scene::single(mesh).unwrap();
    let scan = scene
        .scan(sensor, world_from_sensor, &NoiseModel::abw_like(seed))
        .unwrap();
    let seg = segment_range_image(&scan.image, &SegmentParams::with_tau(1e-3)).unwrap();
    let brep = build_brep(&scan.image, &seg.partition, &BrepParams::with_tau(1e-3)).unwrap();
    eprintln!(
        "segmentation {:.3} s, B-rep {:?}",
        seg.timings.total_s, brep.timings
    );
    brep
}

fn plane_normal(s: &Specialised) -> Option<Vector3<f64>> {
    match s {
        Specialised::Plane { normal, .. } => Some(normal.into_inner()),
        _ => None,
    }
}

#[test]
fn block_from_a_corner_three_planes_three_lines_one_vertex() {
    let part = by_name("block").unwrap().build().unwrap();
    let bb = part.mesh.bounding_box().unwrap();
    let corner = bb.max; // (+x, +y, top)
    let target = Point3::from(0.5 * (bb.min.coords + bb.max.coords));
    let dir = Vector3::new(1.0, 0.8, 1.2).normalize();
    let eye = target + dir * 0.5;
    let world_from_sensor = look_at(&eye, &target, &Vector3::z());
    let brep = scan_and_brep(&part.mesh, &ortho(160, 160, 1e-3), &world_from_sensor, 3);
    let big: Vec<_> = brep.surfaces.iter().filter(|s| s.area_px >= 300).collect();
    for s in &brep.surfaces {
        eprintln!("surface {} {} px {}", s.id, s.surface.kind(), s.area_px);
    }
    assert_eq!(big.len(), 3, "three visible faces of the block");
    assert!(
        big.iter().all(|s| s.surface.kind() == "plane"),
        "all planes"
    );
    let ids: Vec<usize> = big.iter().map(|s| s.id).collect();
    // Plane angles: 90 degrees within 0.2.
    for i in 0..3 {
        for j in i + 1..3 {
            let a = plane_normal(&big[i].surface).unwrap();
            let b = plane_normal(&big[j].surface).unwrap();
            let ang = a.dot(&b).abs().min(1.0).acos().to_degrees();
            assert!(
                (ang - 90.0).abs() < 0.2,
                "plane angle {ang:.3} deg vs 90 (tol 0.2)"
            );
        }
    }
    let lines: Vec<_> = brep
        .curves
        .iter()
        .filter(|c| {
            c.kind == CurveKind::Line
                && c.surfaces.len() == 2
                && c.surfaces.iter().all(|s| ids.contains(s))
        })
        .collect();
    assert_eq!(
        lines.len(),
        3,
        "three plane-plane intersection lines: {lines:?}"
    );
    let triples: Vec<_> = brep
        .vertices
        .iter()
        .filter(|v| v.kind == VertexKind::Triple)
        .collect();
    assert_eq!(triples.len(), 1, "one triple vertex: {triples:?}");
    let truth = world_from_sensor.inverse() * corner;
    let err = (triples[0].position - truth).norm();
    eprintln!("corner vertex error {:.3} mm", err * 1e3);
    assert!(
        err < 1e-3,
        "corner vertex error {:.3} mm (tolerance 1 mm)",
        err * 1e3
    );
    // Each line ends at the corner vertex.
    for l in &lines {
        assert!(
            l.start_vertex == triples[0].id || l.end_vertex == triples[0].id,
            "line {} must end at the corner",
            l.id
        );
    }
    // 3-D adjacency of the three pairs.
    let adj3 = brep.adjacency.iter().filter(|a| a.adjacent_3d).count();
    assert!(adj3 >= 3, "three 3-D adjacent pairs, got {adj3}");
}

#[test]
fn plate_with_holes_radii_within_0_3_mm_median() {
    let mut holes = Vec::new();
    for iy in -1..=1 {
        for ix in -2..=2 {
            holes.push(Hole {
                center: [ix as f64 * 0.04, iy as f64 * 0.04],
                radius: 0.0075,
            });
        }
    }
    let part = BlockHolesParams {
        length: 0.22,
        width: 0.13,
        height: 0.01,
        holes,
        resolution: Resolution::SegmentsPerCircle(360),
    }
    .build()
    .unwrap();
    // Straight down at 1 mm sampling; the pixel grid is turned by 7 degrees and shifted by
    // a fraction of a pixel so that no hole is digitised symmetrically.
    let a = 7f64.to_radians();
    let world_from_sensor = look_at(
        &Point3::new(0.0, 0.0, 0.5),
        &Point3::new(0.0, 0.0, 0.0),
        &Vector3::new(-a.sin(), a.cos(), 0.0),
    );
    let sensor = SimSensor::Orthographic {
        x0: -0.125 + 0.37e-3,
        y0: -0.085 + 0.21e-3,
        dx: 1e-3,
        dy: 1e-3,
        width: 250,
        height: 170,
    };
    let brep = scan_and_brep(&part.mesh, &sensor, &world_from_sensor, 7);
    for h in &brep.holes {
        eprintln!(
            "hole r {:.3} mm points {} rms {:.3} z {:.2}",
            h.radius * 1e3,
            h.points,
            h.fit_rms_m * 1e3,
            h.runs_z
        );
    }
    assert_eq!(brep.holes.len(), 15, "15 holes modelled as circles");
    let mut errs: Vec<f64> = brep
        .holes
        .iter()
        .map(|h| (h.radius - 0.0075).abs())
        .collect();
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    eprintln!(
        "hole radius errors (mm): {:?}",
        errs.iter().map(|e| e * 1e3).collect::<Vec<_>>()
    );
    assert!(
        median < 0.3e-3,
        "median hole radius error {:.3} mm (tolerance 0.3 mm, seed 003: 0.16 mm)",
        median * 1e3
    );
    // Hole separation: neighbours 40 mm apart.
    let sensor_from_world = world_from_sensor.inverse();
    for h in &brep.holes {
        let c = world_from_sensor * h.center;
        let nearest = part_hole_centres()
            .iter()
            .map(|t| ((c.x - t[0]).powi(2) + (c.y - t[1]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 0.5e-3,
            "hole centre {:.3} mm from truth (tol 0.5 mm)",
            nearest * 1e3
        );
    }
    let _ = sensor_from_world;
}

fn part_hole_centres() -> Vec<[f64; 2]> {
    let mut v = Vec::new();
    for iy in -1..=1 {
        for ix in -2..=2 {
            v.push([ix as f64 * 0.04, iy as f64 * 0.04]);
        }
    }
    v
}

#[test]
fn lying_cylinder_radius_within_0_2_mm() {
    let part = CylinderParams {
        radius: 0.03,
        height: 0.1,
        resolution: Resolution::SegmentsPerCircle(720),
    }
    .build()
    .unwrap();
    // The cylinder's axis is world z; look at its side along world -x.
    let world_from_sensor = look_at(
        &Point3::new(0.5, 0.0, 0.05),
        &Point3::new(0.0, 0.0, 0.05),
        &Vector3::z(),
    );
    let brep = scan_and_brep(&part.mesh, &ortho(120, 140, 1e-3), &world_from_sensor, 9);
    let cyl: Vec<_> = brep
        .surfaces
        .iter()
        .filter_map(|s| match &s.surface {
            Specialised::Cylinder { radius, axis, .. } => Some((*radius, axis.into_inner())),
            _ => None,
        })
        .collect();
    for s in &brep.surfaces {
        eprintln!(
            "surface {} {} ({:?}) px {}",
            s.id,
            s.surface.kind(),
            s.class,
            s.area_px
        );
    }
    assert!(!cyl.is_empty(), "a specialised cylinder");
    let (r, axis) = cyl[0];
    assert!(
        (r - 0.03).abs() < 0.2e-3,
        "cylinder radius {:.3} mm vs 30 mm (tolerance 0.2 mm)",
        r * 1e3
    );
    let true_axis = world_from_sensor.inverse() * Vector3::z();
    let ang = axis.dot(&true_axis).abs().min(1.0).acos().to_degrees();
    assert!(
        ang < 0.2,
        "cylinder axis error {ang:.3} deg (tolerance 0.2)"
    );
}

#[test]
fn empty_and_tiny_images_do_not_panic() {
    use marr_geom::{RangeImage, SensorModel};
    let sensor = SensorModel::Orthographic {
        x0: 0.0,
        y0: 0.0,
        dx: 1e-3,
        dy: 1e-3,
    };
    for (w, h) in [(0usize, 0usize), (1, 1), (5, 3)] {
        let img = RangeImage::new(w, h, sensor.clone());
        let seg = segment_range_image(&img, &SegmentParams::default()).unwrap();
        let brep = build_brep(&img, &seg.partition, &BrepParams::default()).unwrap();
        assert!(brep.surfaces.is_empty() && brep.curves.is_empty());
    }
    // Mismatched partition is a typed error.
    let img = RangeImage::new(4, 4, sensor);
    let part = marr_segment::Partition {
        width: 3,
        height: 3,
        labels: vec![0; 9],
        regions: Vec::new(),
    };
    assert!(build_brep(&img, &part, &BrepParams::default()).is_err());
}

/// Stage timings on a 512 x 512 image (printed; the budget is 1 s image -> B-rep on
/// 2 cores, asserted loosely here because tests share the machine).
#[test]
fn timing_512_by_512() {
    let part = by_name("block-holes").unwrap().build().unwrap();
    let target = Point3::new(0.0, 0.0, 0.015);
    let world_from_sensor = look_at(
        &(target + Vector3::new(0.3, 0.3, 0.35)),
        &target,
        &Vector3::z(),
    );
    let scene = Scene::single(&part.mesh).unwrap();
    let scan = scene
        .scan(
            &ortho(512, 512, 0.25e-3),
            &world_from_sensor,
            &NoiseModel::abw_like(1),
        )
        .unwrap();
    let t = std::time::Instant::now();
    let seg = segment_range_image(&scan.image, &SegmentParams::with_tau(1e-3)).unwrap();
    let ts = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let brep = build_brep(&scan.image, &seg.partition, &BrepParams::with_tau(1e-3)).unwrap();
    let tb = t.elapsed().as_secs_f64();
    eprintln!(
        "512x512: segmentation {ts:.3} s ({:?}), B-rep {tb:.3} s ({:?}), {} surfaces, {} curves, {} holes",
        seg.timings,
        brep.timings,
        brep.surfaces.len(),
        brep.curves.len(),
        brep.holes.len()
    );
    assert!(brep.surfaces.len() >= 3, "top, two sides and more");
    assert!(
        tb < 2.0,
        "B-rep stage {tb:.3} s on 512 x 512 (budget 1 s for everything)"
    );
}
