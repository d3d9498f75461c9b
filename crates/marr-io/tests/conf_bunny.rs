//! Stanford `.conf` poses: parsing bun.conf and checking the convention on real scans.

use marr_geom::neighbors::KdIndex;
use marr_io::conf::{format_conf, parse_conf, read_conf, write_conf};
use marr_io::{read_path, Geometry, ReadOptions};
use marr_testkit::data_path;
use std::path::Path;

#[test]
fn bun_conf_has_ten_views_and_bun000_is_identity() {
    let Some(p) = data_path("stanford-bunny/data/bun.conf") else {
        return;
    };
    let c = read_conf(&p).expect("bun.conf parses");
    assert_eq!(c.views.len(), 10, "bun.conf lists 10 bmesh lines");
    assert!(c.camera.is_some());
    let v0 = c.view("bun000.ply").expect("bun000 listed");
    assert!(
        v0.world_from_scan.translation.vector.norm() == 0.0
            && v0.world_from_scan.rotation.angle() == 0.0
    );
    // bun090: qy = -0.708202, qw = 0.706009 -> a rotation of ~90 degrees about y
    let v90 = c.view("bun090.ply").expect("bun090 listed");
    let angle = v90.world_from_scan.rotation.angle().to_degrees();
    assert!(
        (angle - 90.0).abs() < 0.5,
        "bun090 rotates by {angle} deg, expected ~90"
    );
    let axis = v90.world_from_scan.rotation.axis().expect("axis");
    // conjugate of a rotation about -y is a rotation about +y
    assert!(
        axis.y > 0.999,
        "bun090 world_from_scan axis {axis:?}, expected +y"
    );
}

#[test]
fn write_then_parse_round_trips() {
    let Some(p) = data_path("stanford-bunny/data/bun.conf") else {
        return;
    };
    let c = read_conf(&p).expect("bun.conf parses");
    let mut out = Vec::new();
    write_conf(&c, &mut out, Path::new("out.conf")).expect("writes");
    let back = parse_conf(
        std::str::from_utf8(&out).expect("utf8"),
        Path::new("out.conf"),
    )
    .expect("re-parses");
    assert_eq!(back.views.len(), c.views.len());
    for (a, b) in c.views.iter().zip(&back.views) {
        assert_eq!(a.file, b.file);
        let d = a.world_from_scan.inverse() * b.world_from_scan;
        assert!(
            d.translation.vector.norm() < 1e-15 && d.rotation.angle() < 1e-12,
            "{}: {d:?}",
            a.file
        );
    }
    // a second pass is textually stable
    assert_eq!(
        format_conf(&back),
        format_conf(&parse_conf(&format_conf(&back), Path::new("x")).expect("ok"))
    );
}

#[test]
fn parse_errors_carry_line_numbers() {
    let e = parse_conf(
        "camera 0 0 0 0 0 0 1\nbmesh a.ply 0 0 zero 0 0 0 1\n",
        Path::new("x.conf"),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            marr_io::IoError::Parse {
                location: marr_io::Location::Line(2),
                ..
            }
        ),
        "{e}"
    );
    let e = parse_conf("\n\nbmesh a.ply 0 0 0 0 0 0\n", Path::new("x.conf")).unwrap_err();
    assert!(
        matches!(
            e,
            marr_io::IoError::Parse {
                location: marr_io::Location::Line(3),
                ..
            }
        ),
        "{e}"
    );
    let e = parse_conf("scan a.ply 0 0 0 0 0 0 1\n", Path::new("x.conf")).unwrap_err();
    assert!(
        matches!(
            e,
            marr_io::IoError::Parse {
                location: marr_io::Location::Line(1),
                ..
            }
        ),
        "{e}"
    );
    let e = parse_conf("bmesh a.ply 0 0 0 0 0 0 0\n", Path::new("x.conf")).unwrap_err();
    assert!(e.to_string().contains("zero quaternion"), "{e}");
}

fn world_points(
    rel: &str,
    conf: &marr_io::conf::StanfordConf,
) -> Option<Vec<marr_geom::Point3<f64>>> {
    let p = data_path(&format!("stanford-bunny/data/{rel}"))?;
    let doc = read_path(&p, &ReadOptions::default()).expect("scan reads");
    let Geometry::Range(img) = doc.geometry else {
        panic!("{rel}: range image expected")
    };
    let pose = conf.view(rel).expect("listed in bun.conf").world_from_scan;
    Some(img.to_cloud().points.iter().map(|q| pose * q).collect())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn bun045_aligns_to_bun000_with_conf_pose() {
    let Some(p) = data_path("stanford-bunny/data/bun.conf") else {
        return;
    };
    let conf = read_conf(&p).expect("bun.conf parses");
    let (Some(target), Some(source)) = (
        world_points("bun000.ply", &conf),
        world_points("bun045.ply", &conf),
    ) else {
        return;
    };
    let index = KdIndex::build(&target).expect("non-empty");
    let d: Vec<f64> = source
        .iter()
        .map(|q| index.nearest(q).dist_sq.sqrt())
        .collect();
    let overlap: Vec<f64> = d.iter().copied().filter(|&x| x < 5e-3).collect();
    let frac = overlap.len() as f64 / d.len() as f64;
    let med = median(overlap);
    // measured: median 0.32 mm over 96.5 % of bun045's points (those with an NN within 5 mm);
    // PROVENANCE reports 0.23-0.33 mm against the union of all scans. Bound: 1 mm, 90 %.
    assert!(
        med < 1e-3,
        "median NN distance bun045 -> bun000 within 5 mm: {med} m, expected < 1 mm"
    );
    assert!(
        frac > 0.9,
        "overlap fraction {frac}: expected most of bun045 within 5 mm of bun000"
    );
    // the wrong convention (p' = R p + t) must be clearly worse: a sanity check of the test
    let wrong = conf.view("bun045.ply").expect("listed").world_from_scan;
    let wrong = marr_geom::Isometry3::from_parts(wrong.translation, wrong.rotation.inverse());
    let src045 = world_points("bun045.ply", &conf).expect("present");
    let inv = conf
        .view("bun045.ply")
        .expect("listed")
        .world_from_scan
        .inverse();
    let dw: Vec<f64> = src045
        .iter()
        .map(|q| index.nearest(&(wrong * (inv * q))).dist_sq.sqrt())
        .collect();
    let med_wrong = median(dw);
    eprintln!("bun045->bun000: median {med} m over {frac} of points within 5 mm; wrong convention median {med_wrong} m");
    assert!(
        med_wrong > 5e-3,
        "R p + t gives a median of {med_wrong} m, expected centimetres"
    );
}
