//! Grasp hypotheses (seed 004 §5.1, issue 16 item 1) on simulated single views of a box, a
//! cylinder and machined parts on a table, checked against the simulator's ground truth
//! (the posed part mesh); on a real Redwood (PrimeSense) frame; and on bad input.
//!
//! Measured 2026-12-24 (the table in `marr_recognize::grasp`'s module docs): top-5 contacts
//! within 1.15 mm of the true surface, normals within 17.8 deg of antiparallel, 100 % of the
//! top-5 grasps force-closed at mu = 0.5 with the true normals (normal cone at edges; 58-76 %
//! with the nearest face's normal alone) on the box, cylinder, block with holes and
//! L-bracket; one L-bracket view of five has no grasp.

#![allow(clippy::unwrap_used)]

use marr_ecv::{build_hierarchy, EcvLevel, EcvParams};
use marr_geom::{Isometry3, Point3, Vector3};
use marr_recognize::grasp::{grasp_hypotheses, GraspParams, GraspSet, GraspType, GripperKind};
use marr_sim::scene::{primitives::rectangle, Scene};
use marr_sim::sensor::{DepthProportionalNoise, NoiseModel, SimSensor};

/// Closest point on triangle `abc` to `p` (Ericson, Real-Time Collision Detection, 5.1.5).
fn closest_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// A part on a table seen from one view, with its posed mesh for the truth.
struct View {
    img: marr_geom::RangeImage,
    /// Part mesh in the sensor frame (outward normals).
    mesh: marr_geom::TriangleMesh,
}

/// `name` from the parts library turned by `yaw` about the table normal, on a 0.8 m table,
/// seen from `distance` at 45 deg elevation by a PrimeSense VGA camera with Kinect depth
/// noise (0.5 mm + 1.425e-3 z^2) and seed `seed`.
fn view(name: &str, yaw: f64, distance: f64, seed: u64) -> View {
    let part = marr_sim::parts::by_name(name).unwrap().build().unwrap();
    let mut scene = Scene::new();
    scene
        .add_part(
            &rectangle(-0.4, 0.4, -0.4, 0.4, 0.0),
            Isometry3::identity(),
            1,
        )
        .unwrap();
    let pose = Isometry3::new(Vector3::zeros(), Vector3::z() * yaw);
    scene.add_part(&part.mesh, pose, 2).unwrap();
    let e = distance / 2f64.sqrt();
    let eye = Point3::new(0.0, -e, e + 0.03);
    let w = marr_sim::analytic::look_at(&eye, &Point3::new(0.0, 0.0, 0.03), &Vector3::z());
    let noise = NoiseModel {
        gaussian_sigma_m: 0.5e-3,
        depth_proportional: Some(DepthProportionalNoise::KINECT_V1),
        seed,
        ..Default::default()
    };
    let s = scene.scan(&SimSensor::PRIMESENSE_VGA, &w, &noise).unwrap();
    let sensor_from_part = w.inverse() * pose;
    let mut mesh = part.mesh.clone();
    for v in &mut mesh.vertices {
        *v = sensor_from_part * *v;
    }
    View { img: s.image, mesh }
}

/// Distance from `p` to the mesh and the outward normals of the faces within 1.5 mm of the
/// nearest distance (one normal on a face, two or three at an edge or corner: the normal cone
/// there is spanned by them).
fn truth(mesh: &marr_geom::TriangleMesh, p: &Point3<f64>) -> (f64, Vec<Vector3<f64>>) {
    let mut faces = Vec::with_capacity(mesh.faces.len());
    for f in &mesh.faces {
        let (a, b, c) = (
            mesh.vertices[f[0] as usize],
            mesh.vertices[f[1] as usize],
            mesh.vertices[f[2] as usize],
        );
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-15 {
            continue;
        }
        faces.push((
            (closest_on_triangle(p, &a, &b, &c) - p).norm(),
            n.normalize(),
        ));
    }
    let d = faces.iter().map(|f| f.0).fold(f64::INFINITY, f64::min);
    let mut normals: Vec<Vector3<f64>> = Vec::new();
    for (fd, n) in faces {
        if fd <= d + 1.5e-3 && !normals.iter().any(|m| m.dot(&n) > 0.999) {
            normals.push(n);
        }
    }
    (d, normals)
}

fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b) / (a.norm() * b.norm())).clamp(-1.0, 1.0).acos()
}

/// Top-5 statistics of one view against the truth.
#[derive(Default, Debug, Clone, Copy)]
struct Stats {
    grasps: usize,
    max_contact_mm: f64,
    max_antiparallel_deg: f64,
    force_closed: usize,
    force_closed_nearest_face: usize,
}

/// Checks the top five grasps of `g` on `v`: contact distance to the true surface, claimed
/// normals' antiparallelism, and force closure at mu = 0.5 with the TRUE normals: at each
/// contact the true outward normal is the face normal (of the faces within 1.5 mm, i.e. the
/// normal cone at an edge) closest to the contact line's outward direction; also counted with
/// the nearest face's normal alone.
fn check(g: &GraspSet, v: &View) -> Stats {
    let mut s = Stats {
        grasps: g.grasps.len(),
        ..Default::default()
    };
    let cone = 0.5f64.atan();
    for gr in g.grasps.iter().take(5) {
        let mut best_angles = Vec::new();
        let mut nearest_angles = Vec::new();
        let centroid = gr
            .contacts
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / gr.contacts.len() as f64;
        for (k, c) in gr.contacts.iter().enumerate() {
            let (d, normals) = truth(&v.mesh, c);
            s.max_contact_mm = s.max_contact_mm.max(d * 1e3);
            // Inward force direction: toward the other contact (two) or the centroid (three).
            let inward = if gr.contacts.len() == 2 {
                gr.contacts[1 - k] - c
            } else {
                centroid - c.coords
            };
            let best = normals
                .iter()
                .map(|n| angle(&inward, &-n))
                .fold(f64::INFINITY, f64::min);
            best_angles.push(best);
            let (_, nn) = truth_nearest(&v.mesh, c);
            nearest_angles.push(angle(&inward, &-nn));
        }
        if gr.contacts.len() == 2 {
            let a = angle(&gr.contact_normals[0], &-gr.contact_normals[1].into_inner());
            s.max_antiparallel_deg = s.max_antiparallel_deg.max(a.to_degrees());
            if best_angles.iter().all(|&a| a <= cone) {
                s.force_closed += 1;
            } else {
                println!(
                    "    not force-closed: {:?} {:?} width {:.1} mm, true-normal angles {:?} deg, claimed normals {:?}, contacts {:?}",
                    gr.grasp_type,
                    gr.contact_kinds,
                    gr.width * 1e3,
                    best_angles.iter().map(|a| a.to_degrees().round()).collect::<Vec<_>>(),
                    gr.contact_normals.iter().map(|n| [n.x, n.y, n.z].map(|v| (v * 100.0).round() / 100.0)).collect::<Vec<_>>(),
                    gr.contacts.iter().map(|c| { let (d, ns) = truth(&v.mesh, c); (d * 1e3, ns.len()) }).collect::<Vec<_>>()
                );
            }
            if nearest_angles.iter().all(|&a| a <= cone) {
                s.force_closed_nearest_face += 1;
            }
        } else {
            // Three fingers: positive span with the true normals.
            let normals: Vec<_> = gr
                .contacts
                .iter()
                .enumerate()
                .map(|(k, c)| {
                    let (_, ns) = truth(&v.mesh, c);
                    let inward = centroid - c.coords;
                    let _ = k;
                    let n = ns
                        .into_iter()
                        .min_by(|a, b| angle(&inward, &-a).total_cmp(&angle(&inward, &-b)))
                        .unwrap();
                    marr_geom::UnitVector3::new_normalize(n)
                })
                .collect();
            let w = marr_recognize::grasp::quality::contact_wrenches(&gr.contacts, &normals, 0.5);
            if marr_recognize::grasp::quality::positively_spans(&w) {
                s.force_closed += 1;
                s.force_closed_nearest_face += 1;
            }
        }
    }
    s
}

/// Nearest face's normal.
fn truth_nearest(mesh: &marr_geom::TriangleMesh, p: &Point3<f64>) -> (f64, Vector3<f64>) {
    let mut best = (f64::INFINITY, Vector3::z());
    for f in &mesh.faces {
        let (a, b, c) = (
            mesh.vertices[f[0] as usize],
            mesh.vertices[f[1] as usize],
            mesh.vertices[f[2] as usize],
        );
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-15 {
            continue;
        }
        let d = (closest_on_triangle(p, &a, &b, &c) - p).norm();
        if d < best.0 {
            best = (d, n.normalize());
        }
    }
    best
}

fn grasps_of(v: &View, gripper: GripperKind) -> GraspSet {
    let h = build_hierarchy(&v.img, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    grasp_hypotheses(
        &v.img,
        &h,
        &GraspParams {
            gripper,
            ..Default::default()
        },
    )
    .unwrap()
}

/// Runs five seeded views of `name` and checks the targets on each view's top five.
fn run_object(name: &str, gripper: GripperKind) -> usize {
    let mut total = 0;
    let mut closed = 0;
    let mut closed_nearest = 0;
    let mut views_without = 0;
    let mut three_finger = 0;
    for seed in 0..5u64 {
        let yaw = (17.0 + 37.0 * seed as f64).to_radians();
        let distance = 0.45 + 0.03 * seed as f64;
        let v = view(name, yaw, distance, seed + 1);
        let g = grasps_of(&v, gripper);
        let s = check(&g, &v);
        let top = g.grasps.len().min(5);
        println!(
            "{name} seed {seed} yaw {:.0} deg at {distance:.2} m: {} grasps ({:?}); top 5: max contact {:.2} mm, max antiparallel {:.1} deg, force-closed {}/{top} (nearest face only {}/{top}); types {:?}",
            yaw.to_degrees(),
            s.grasps,
            g.reason,
            s.max_contact_mm,
            s.max_antiparallel_deg,
            s.force_closed,
            s.force_closed_nearest_face,
            g.grasps.iter().take(5).map(|x| (x.grasp_type, x.contact_kinds.clone(), (x.width * 1e3).round(), (x.score * 100.0).round() / 100.0)).collect::<Vec<_>>()
        );
        if top == 0 {
            println!("    {name} seed {seed}: no grasp: {:?}", g.reason);
            assert!(g.reason.is_some(), "an empty list comes with a reason");
            views_without += 1;
        }
        assert!(
            s.max_contact_mm <= 2.0,
            "{name} seed {seed}: a top-5 contact is {:.2} mm from the true surface (target 2 mm)",
            s.max_contact_mm
        );
        assert!(
            s.max_antiparallel_deg <= 20.0,
            "{name} seed {seed}: top-5 contact normals {:.1} deg from antiparallel (target 20)",
            s.max_antiparallel_deg
        );
        three_finger += g
            .grasps
            .iter()
            .take(5)
            .filter(|x| x.contacts.len() == 3)
            .count();
        total += top;
        closed += s.force_closed;
        closed_nearest += s.force_closed_nearest_face;
    }
    // Measured 2026-12-24: every view of the box, the cylinder and the block with holes
    // has grasps; the L-bracket turned by 165 deg has none (its plates are seen edge-on or
    // hidden: every hypothesis fails the rim or force-closure test), so one view in five
    // may come out empty, with its reason.
    assert!(
        views_without <= 1,
        "{name}: {views_without} of 5 views without a grasp (at most 1 measured)"
    );
    let frac = closed as f64 / total as f64;
    println!(
        "{name}: force closure at mu = 0.5 with true normals {closed}/{total} = {:.0} % (nearest face only {closed_nearest}/{total})",
        frac * 100.0
    );
    assert!(
        frac >= 0.9,
        "{name}: {closed}/{total} top-5 grasps force-closed (target 90 %)"
    );
    three_finger
}

#[test]
fn box_top_five_grasps_touch_the_true_surface_and_are_force_closed() {
    let _ = run_object("block", GripperKind::Parallel);
}

#[test]
fn cylinder_top_five_grasps_touch_the_true_surface_and_are_force_closed() {
    let _ = run_object("cylinder", GripperKind::Parallel);
}

#[test]
fn l_bracket_top_five_grasps_touch_the_true_surface_and_are_force_closed() {
    let _ = run_object("l-bracket", GripperKind::Parallel);
}

#[test]
fn block_with_holes_top_five_grasps_touch_the_true_surface_and_are_force_closed() {
    let _ = run_object("block-holes", GripperKind::Parallel);
}

#[test]
fn three_finger_grasps_on_a_box_are_force_closed() {
    let n = run_object("block", GripperKind::ThreeFinger);
    println!("three-finger grasps among the top five of five box views: {n}");
    assert!(
        n >= 2,
        "three-finger grasps are proposed and survive ({n}; measured 3)"
    );
}

/// A view of the bare table: no surface to grasp, an empty list and a reason.
#[test]
fn a_bare_table_gives_no_grasp_and_a_reason() {
    let mut scene = Scene::new();
    scene
        .add_part(
            &rectangle(-0.8, 0.8, -0.8, 0.8, 0.0),
            Isometry3::identity(),
            1,
        )
        .unwrap();
    let w = marr_sim::analytic::look_at(
        &Point3::new(0.0, -0.35, 0.35),
        &Point3::origin(),
        &Vector3::z(),
    );
    let noise = NoiseModel {
        gaussian_sigma_m: 0.5e-3,
        seed: 3,
        ..Default::default()
    };
    let s = scene.scan(&SimSensor::PRIMESENSE_VGA, &w, &noise).unwrap();
    let h = build_hierarchy(&s.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let g = grasp_hypotheses(&s.image, &h, &GraspParams::default()).unwrap();
    println!("{:?} {:?}", g.reason, g.diagnostics);
    assert!(g.grasps.is_empty());
    assert!(g
        .reason
        .as_deref()
        .unwrap()
        .contains("no surface large enough"));
    assert!(
        g.diagnostics.support_surface.is_some(),
        "the table is found as the support"
    );
}

/// An image without valid depth: no grasp and a reason, no panic; a hierarchy without
/// surfaces and bad parameters are typed errors.
#[test]
fn an_empty_view_and_bad_parameters_are_handled() {
    let k = marr_geom::PinholeIntrinsics::PRIMESENSE;
    let img = marr_geom::RangeImage::new(640, 480, marr_geom::SensorModel::Pinhole(k));
    let h = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let g = grasp_hypotheses(&img, &h, &GraspParams::default()).unwrap();
    assert!(g.grasps.is_empty());
    assert!(g.reason.unwrap().contains("no valid depth"));
    let h2 = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Texlets).unwrap();
    assert!(matches!(
        grasp_hypotheses(&img, &h2, &GraspParams::default()),
        Err(marr_recognize::RecognizeError::InvalidParameter {
            name: "hierarchy",
            ..
        })
    ));
    let bad = GraspParams {
        friction_mu: -1.0,
        ..Default::default()
    };
    assert!(matches!(
        grasp_hypotheses(&img, &h, &bad),
        Err(marr_recognize::RecognizeError::InvalidParameter {
            name: "friction_mu",
            ..
        })
    ));
}

/// Open3D's Redwood frame 0 (PrimeSense, with its associated colour): the grasps are well
/// formed, each contact is a measured point of the frame, normals are unit, sorted by score.
#[test]
fn redwood_frame_grasps_lie_on_measured_points() {
    let (Some(depth), Some(cam)) = (
        marr_testkit::data_path("open3d-testdata/RGBD/depth/00000.png"),
        marr_testkit::data_path("open3d-testdata/camera_primesense.json"),
    ) else {
        return;
    };
    let k = marr_io::depth::read_intrinsics_json(&cam).unwrap();
    let opts = marr_io::ReadOptions {
        intrinsics: Some(k.intrinsics),
        intrinsics_size: Some((k.width, k.height)),
        ..Default::default()
    };
    let f = marr_io::rgbd::read_rgbd_frame(&depth, None, &opts).unwrap();
    let h = build_hierarchy(&f.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let g = grasp_hypotheses(&f.image, &h, &GraspParams::default()).unwrap();
    println!(
        "redwood 0: {} grasps, reason {:?}, {:?}",
        g.grasps.len(),
        g.reason,
        g.diagnostics
    );
    for gr in g.grasps.iter().take(5) {
        println!(
            "  {:?} width {:.3} score {:.2} kinds {:?}",
            gr.grasp_type, gr.width, gr.score, gr.contact_kinds
        );
    }
    assert!(
        !g.grasps.is_empty(),
        "a room frame has graspable things: {:?}",
        g.reason
    );
    assert!(g.reason.is_none());
    // The frame has colour (rgbd.match), so the contour method proposes grasps too
    // (measured: 67 contour-pair hypotheses; an edge-based grasp among the 17).
    assert!(f.image.colors.is_some());
    assert!(g.diagnostics.edge_hypotheses > 0, "{:?}", g.diagnostics);
    assert!(
        g.grasps.iter().any(|x| x.grasp_type == GraspType::Edge),
        "an edge-based grasp survives"
    );
    for w in g.grasps.windows(2) {
        assert!(w[0].score >= w[1].score, "sorted by score");
    }
    for gr in &g.grasps {
        assert_eq!(gr.contacts.len(), gr.contact_normals.len());
        assert_eq!(gr.contacts.len(), 2);
        for (c, px) in gr.contacts.iter().zip(&gr.contact_pixels) {
            let i = px[1] * f.image.width + px[0];
            assert!(f.image.valid[i], "contact on a valid pixel");
            assert!(
                (f.image.points[i] - c).norm() < 1e-12,
                "contact is the measured point"
            );
        }
        for n in &gr.contact_normals {
            assert!((n.norm() - 1.0).abs() < 1e-9);
        }
        assert!(gr.width <= 0.10 + 1e-9 && gr.width >= 0.01 - 1e-9);
        assert!((0.0..=1.0).contains(&gr.score));
        let r = gr.gripper_pose.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((r.transpose() * r - marr_geom::Matrix3::identity()).norm() < 1e-9);
        assert!((r.column(2) - gr.approach.into_inner()).norm() < 1e-9);
    }
}
