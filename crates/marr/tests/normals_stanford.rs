//! Default normals of the Stanford scans (Cyberware range grids, scanner looking along `-z`)
//! against the outward normals of the reconstructed bunny (`bun_zipper.ply`, in `bun.conf`'s
//! world frame): issue 14's "> 95 % oriented correctly".

use marr::pipelines::normals::{normals_for, NormalsRequest};
use marr_geom::Vector3;
use marr_register::icp::IcpTarget;

#[test]
fn default_normals_of_the_stanford_scans_point_out_of_the_bunny() {
    let (Some(scans), Some(recon)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction"),
    ) else {
        return;
    };
    let mesh = match marr::io::read_path(&recon.join("bun_zipper.ply"), &Default::default())
        .expect("bun_zipper")
        .geometry
    {
        marr::io::Geometry::Mesh(m) => m,
        _ => panic!("bun_zipper.ply is a mesh"),
    };
    let target = IcpTarget::from_mesh(&mesh).expect("target");
    let conf = marr::io::conf::read_conf(&scans.join("bun.conf")).expect("bun.conf");
    for n in [
        "bun000.ply",
        "bun045.ply",
        "bun090.ply",
        "bun180.ply",
        "top2.ply",
    ] {
        let doc = marr::io::read_path(&scans.join(n), &Default::default()).expect("scan");
        let (out, _) = normals_for(&doc.geometry, &NormalsRequest::default()).expect("normals");
        assert_eq!(out.kind(), "range_image", "{n}: the scan's grid is kept");
        let cloud = out.to_cloud();
        let pose = conf.view(n).expect("listed").world_from_scan;
        let normals = cloud.normals.as_ref().expect("normals");
        let (mut out, mut total) = (0usize, 0usize);
        for (p, nv) in cloud.points.iter().zip(normals).step_by(7) {
            if !nv.iter().all(|v| v.is_finite()) {
                continue;
            }
            let w = pose * p;
            // The mesh's outward normal at the closest point: the face normal there.
            let Some((_, mesh_n, _)) = target.closest(&w, 0.003) else {
                continue;
            };
            let mesh_n: Vector3<f64> = mesh_n;
            total += 1;
            if (pose.rotation * nv).dot(&mesh_n) > 0.0 {
                out += 1;
            }
        }
        let frac = out as f64 / total.max(1) as f64;
        eprintln!("{n}: {out}/{total} normals outward ({:.1} %)", 100.0 * frac);
        assert!(total > 1000, "{n}: only {total} points near the mesh");
        assert!(
            frac > 0.95,
            "{n}: {:.1} % outward (want > 95 %)",
            100.0 * frac
        );
    }
}
