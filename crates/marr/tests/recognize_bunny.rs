//! Recognition of the real Stanford bunny scans (Cyberware range grids) against a view
//! database holding the bunny reconstruction and three machined parts, scored against
//! `bun.conf`: the true `sensor_from_model` of a scan is the inverse of its `bun.conf` pose
//! (`bun_zipper.ply` lies in `bun.conf`'s world frame).

use marr::io::LengthUnit;
use marr::pipelines::db::{add_part_or_file, DbAddParams};
use marr::pipelines::recognize::{open_recognizer, query_view, recognize_image, RecognizeOptions};
use marr_geom::transform::pose_difference;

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
    let _ = std::fs::remove_file(&db);
    eprintln!("bunny named in {named}/8 scans, within 2 deg / 2 mm in {posed}/8");
    // Measured (320 views an object): named 7/8 (chin rejected), within 2 deg / 2 mm 6/8
    // (bun180 at 1.5 deg / 2.04 mm).
    assert!(named >= 6, "bunny named in {named}/8 scans");
    assert!(posed >= 5, "within 2 deg / 2 mm in {posed}/8 scans");
}
