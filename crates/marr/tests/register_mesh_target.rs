//! Seed 002 §2.1 on the Stanford bunny: a new view registered against the triangulated model
//! (closest points on the closest triangles, the seed's equation 1; marr's point-to-triangle
//! ICP over a tolerance-driven triangulation of the target scan) against today's point-cloud
//! target (point-to-plane), from the same 5 deg / 5 mm starts, scored against bun.conf.

use marr::features::normals::{estimate_normals, NormalParams, Orientation};
use marr::geom::{PointCloud, RangeImage};
use marr::register::icp::{
    register_icp, IcpMethod, IcpParams, IcpTarget, Multiscale, ScaleLevel, StopReason,
};
use marr_geom::transform::pose_difference;
use marr_surface::triangulate::{triangulate_range_image, TriangulateParams};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use std::path::Path;

const PAIRS: [(&str, &str); 5] = [
    ("bun045.ply", "bun000.ply"),
    ("bun090.ply", "bun045.ply"),
    ("bun315.ply", "bun000.ply"),
    ("ear_back.ply", "bun180.ply"),
    ("top2.ply", "bun180.ply"),
];

fn scan(dir: &Path, name: &str) -> RangeImage {
    match marr::io::read_path(&dir.join(name), &Default::default())
        .expect("scan reads")
        .geometry
    {
        marr::io::Geometry::Range(r) => r,
        _ => panic!("{name} is not a range image"),
    }
}

/// The scan's points with PCA normals facing the scanner (it looks down -z).
fn cloud(r: &RangeImage) -> PointCloud {
    let mut c = r.to_cloud();
    let n = estimate_normals(
        &c,
        &NormalParams {
            orientation: Orientation::Viewpoint(Point3::new(0.0, 0.0, 1.0)),
            ..Default::default()
        },
    )
    .expect("normals");
    c.normals = Some(n.normals);
    c
}

/// `truth` turned 5 degrees about a fixed axis per pair through the source centroid and
/// shifted 5 mm.
fn start(truth: &Isometry3<f64>, source: &PointCloud, k: usize) -> Isometry3<f64> {
    let axes = [
        Vector3::new(1.0, 0.3, -0.2),
        Vector3::new(-0.2, 1.0, 0.4),
        Vector3::new(0.3, -0.4, 1.0),
        Vector3::new(0.7, 0.7, 0.1),
        Vector3::new(-0.5, 0.2, 0.8),
    ];
    let axis = Unit::new_normalize(axes[k % axes.len()]);
    let shift = Unit::new_normalize(axes[(k + 2) % axes.len()]).into_inner() * 0.005;
    let n = source.len() as f64;
    let c = truth * Point3::from(source.points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let rot = UnitQuaternion::from_axis_angle(&axis, 5f64.to_radians());
    Translation3::from(c.coords + shift) * rot * Translation3::from(-c.coords) * truth
}

fn params(method: IcpMethod) -> IcpParams {
    IcpParams {
        method,
        max_correspondence_distance_m: 0.0015,
        relative_error_stop: 1e-4,
        multiscale: Multiscale::Levels(vec![
            ScaleLevel {
                voxel_m: 0.002,
                max_correspondence_distance_m: 0.015,
                max_iterations: 30,
            },
            ScaleLevel {
                voxel_m: 0.001,
                max_correspondence_distance_m: 0.005,
                max_iterations: 30,
            },
            ScaleLevel {
                voxel_m: 0.0,
                max_correspondence_distance_m: 0.0015,
                max_iterations: 50,
            },
        ]),
        ..Default::default()
    }
}

/// Measured (degrees / mm from bun.conf): against the 0.5 mm triangulation (3,255-3,410
/// triangles over 40,000 points) mean 0.104 / 0.152, worst 0.138 deg, 0.256 mm; against the
/// points 0.084 / 0.103: the seed's triangle target is as good to a tenth of a millimetre
/// with a twelfth of the primitives. Both must converge within 0.25 deg / 0.5 mm. (Before
/// the triangulation faced a Cyberware grid's faces toward +z, they faced the origin, inside
/// the bunny, and the normal test rejected every pair.)
#[test]
fn bunny_views_register_against_the_triangulated_model_as_well_as_against_its_points() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let conf = marr::io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    println!("pair                      mesh target: triangles (of points) | deg mm it  | cloud target: deg mm it");
    let mut failures = Vec::new();
    let (mut sum_mesh, mut sum_cloud) = ((0.0, 0.0), (0.0, 0.0));
    for (k, (s, t)) in PAIRS.iter().enumerate() {
        let (src_img, tgt_img) = (scan(&dir, s), scan(&dir, t));
        let src = cloud(&src_img);
        let tgt = cloud(&tgt_img);
        let ws = conf.view(s).expect("source pose").world_from_scan;
        let wt = conf.view(t).expect("target pose").world_from_scan;
        let truth = wt.inverse() * ws;
        let init = start(&truth, &src, k);
        // The seed's model: a triangulation of the target to 0.5 mm.
        let tri = triangulate_range_image(&tgt_img, &TriangulateParams::default())
            .expect("triangulation");
        let mesh_target = IcpTarget::from_mesh(&tri.mesh).expect("mesh index");
        let cloud_target = IcpTarget::from_cloud(&tgt).expect("cloud index");
        let on_mesh = register_icp(
            &src,
            &mesh_target,
            &init,
            &params(IcpMethod::PointToTriangle),
        )
        .expect("point-to-triangle");
        let on_cloud = register_icp(&src, &cloud_target, &init, &params(IcpMethod::PointToPlane))
            .expect("point-to-plane");
        let (ma, md) = pose_difference(&on_mesh.target_from_source, &truth);
        let (ca, cd) = pose_difference(&on_cloud.target_from_source, &truth);
        println!(
            "{s:>12}->{t:<12}  {:6} ({:6})                  | {:.3} {:.3} {:2} | {:.3} {:.3} {:2}",
            tri.mesh.faces.len(),
            tgt.len(),
            ma.to_degrees(),
            md * 1e3,
            on_mesh.iterations,
            ca.to_degrees(),
            cd * 1e3,
            on_cloud.iterations
        );
        let n = PAIRS.len() as f64;
        sum_mesh.0 += ma.to_degrees() / n;
        sum_mesh.1 += md * 1e3 / n;
        sum_cloud.0 += ca.to_degrees() / n;
        sum_cloud.1 += cd * 1e3 / n;
        for (what, r, a, d) in [("mesh", &on_mesh, ma, md), ("cloud", &on_cloud, ca, cd)] {
            if r.stop_reason != StopReason::Converged || a.to_degrees() > 0.25 || d > 0.5e-3 {
                failures.push(format!(
                    "{s}->{t} on the {what}: {:.3} deg {:.3} mm {:?}",
                    a.to_degrees(),
                    d * 1e3,
                    r.stop_reason
                ));
            }
        }
    }
    println!(
        "mean: mesh target {:.3} deg {:.3} mm, cloud target {:.3} deg {:.3} mm",
        sum_mesh.0, sum_mesh.1, sum_cloud.0, sum_cloud.1
    );
    assert!(failures.is_empty(), "{failures:?}");
}
