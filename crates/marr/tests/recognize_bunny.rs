//! Recognition of the real Stanford bunny scans (Cyberware range grids) against a view
//! database holding the bunny reconstruction and three machined parts, scored against
//! `bun.conf`: the true `sensor_from_model` of a scan is the inverse of its `bun.conf` pose
//! (`bun_zipper.ply` lies in `bun.conf`'s world frame).

use marr::io::LengthUnit;
use marr::pipelines::db::{add_part_or_file, DbAddParams};
use marr::pipelines::recognize::{open_recognizer, query_view, recognize_image, RecognizeOptions};
use marr_geom::transform::{isometry_from_matrix, pose_difference};
use marr_recognize::scene_split::{split_scene, SplitParams};

#[test]
fn stanford_bunny_scans_are_recognised_and_posed_against_bun_conf() {
    let (Some(scans), Some(recon), Some(parts)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction"),
        marr_testkit::data_path("trimesh-cad-parts"),
    ) else {
        return;
    };
    let db = std::env::temp_dir().join(format!(
        "marr-recognize-bunny-{}.sqlite",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&db);
    let add = |path: std::path::PathBuf, name: &str, unit: LengthUnit| {
        let params = DbAddParams {
            name: Some(name.into()),
            unit: Some(unit),
            ..Default::default()
        };
        add_part_or_file(&db, path.to_str().unwrap(), &params).expect("db add");
    };
    add(recon.join("bun_zipper.ply"), "bunny", LengthUnit::Metre);
    add(
        parts.join("featuretype.STL"),
        "featuretype",
        LengthUnit::Inch,
    );
    add(
        parts.join("idler_riser.STL"),
        "idler_riser",
        LengthUnit::Inch,
    );
    add(
        parts.join("plate_holes.STL"),
        "plate_holes",
        LengthUnit::Millimetre,
    );
    let rec = open_recognizer(&db).expect("open");
    let conf = marr::io::conf::read_conf(&scans.join("bun.conf")).expect("bun.conf");
    let names = [
        "bun000.ply",
        "bun045.ply",
        "bun090.ply",
        "bun180.ply",
        "bun315.ply",
        "top2.ply",
        "ear_back.ply",
        "chin.ply",
    ];
    let (mut named, mut posed) = (0, 0);
    for n in names {
        let doc = marr::io::read_path(&scans.join(n), &Default::default()).expect("scan");
        let q = query_view(doc.geometry).expect("query view");
        let report = recognize_image(&rec, &q.image, &RecognizeOptions::default())
            .expect("recognize")
            .in_input_frame(&q.file_from_query);
        let truth = conf.view(n).expect("in bun.conf").world_from_scan.inverse();
        let best = &report.best;
        let err = best
            .sensor_from_model
            .map(|p| pose_difference(&p, &truth))
            .map(|(a, d)| (a.to_degrees(), d * 1e3));
        eprintln!(
            "{n}: {:?} score {:.3} error {err:.2?} (deg, mm)",
            best.object, best.score
        );
        assert!(
            best.object.is_none() || best.object.as_deref() == Some("bunny"),
            "{n}: named {:?}",
            best.object
        );
        if best.object.is_some() {
            named += 1;
            if err.is_some_and(|(a, d)| a < 2.0 && d < 2.0) {
                posed += 1;
            }
        }
    }
    single_view_with_a_large_face_is_not_split(&rec, &parts);
    let _ = std::fs::remove_file(&db);
    eprintln!("bunny named in {named}/8 scans, within 2 deg / 2 mm in {posed}/8");
    // Measured (320 views an object): named 7/8 (chin rejected), within 2 deg / 2 mm 6/8
    // (bun180 at 1.5 deg / 2.04 mm).
    assert!(named >= 6, "bunny named in {named}/8 scans");
    assert!(posed >= 5, "within 2 deg / 2 mm in {posed}/8 scans");
}

/// An oblique view of the idler riser (a ring on a plate) whose plate passes the support-
/// plane tests: `--clutter auto` removed it as a table and the ring alone scored 0.16 (an
/// Open3D render at this pose). The whole view must be recognised instead.
fn single_view_with_a_large_face_is_not_split(
    rec: &marr_recognize::Recognizer,
    parts: &std::path::Path,
) {
    let m = marr::pipelines::model::load_model(
        parts.join("idler_riser.STL").to_str().expect("utf-8 path"),
        Some(LengthUnit::Inch),
    )
    .expect("idler_riser");
    #[rustfmt::skip]
    let truth = isometry_from_matrix(&nalgebra::Matrix4::new(
        0.2802154282873727, -0.5084625846951139, 0.8142144150743639, -0.01815182401511927,
        -0.641508126489313, -0.7301698926723409, -0.23520044958085023, 0.042429312798309214,
        0.7141054805824528, -0.45641836926226637, -0.5307877492954011, 0.25012880696851325,
        0.0, 0.0, 0.0, 1.0,
    ))
    .expect("rigid");
    let f = 160.0 / 22.5f64.to_radians().tan();
    let sensor = marr_sim::sensor::SimSensor::Pinhole {
        intrinsics: marr_geom::PinholeIntrinsics {
            fx: f,
            fy: f,
            cx: 159.5,
            cy: 159.5,
        },
        width: 320,
        height: 320,
    };
    let noise = marr_sim::sensor::NoiseModel {
        gaussian_sigma_m: 0.2e-3,
        seed: 3,
        ..Default::default()
    };
    let scan = marr_sim::scene::Scene::single(&m.mesh)
        .expect("scene")
        .scan(&sensor, &truth.inverse(), &noise)
        .expect("scan");
    let planes = split_scene(&scan.image, &SplitParams::default()).planes;
    eprintln!(
        "idler view: {} support plane(s) found by the split",
        planes.len()
    );
    let report =
        recognize_image(rec, &scan.image, &RecognizeOptions::default()).expect("recognize");
    let err = report
        .best
        .sensor_from_model
        .map(|p| pose_difference(&p, &truth))
        .map(|(a, d)| (a.to_degrees(), d * 1e3));
    eprintln!(
        "idler view: {:?} score {:.3} error {err:.2?} (deg, mm)",
        report.best.object, report.best.score
    );
    assert!(
        !planes.is_empty(),
        "the view no longer tests the whole-view check"
    );
    assert_eq!(report.best.object.as_deref(), Some("idler_riser"));
    assert!(report.objects.is_none(), "the view was split");
    assert!(err.is_some_and(|(a, d)| a < 2.0 && d < 2.0), "pose {err:?}");
}
