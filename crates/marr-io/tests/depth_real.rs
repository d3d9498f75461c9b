//! Depth images on real RGB-D data: Redwood (mm), TUM (x5000), PCL grabber TIFF vs its PCD.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_geom::{PinholeIntrinsics, RangeImage, SensorModel};
use marr_io::depth::read_intrinsics_json;
use marr_io::{read_path, Geometry, IoError, ReadOptions};

fn range(rel: &str, opts: &ReadOptions) -> Option<RangeImage> {
    let p = marr_testkit::data_path(rel)?;
    match read_path(&p, opts)
        .unwrap_or_else(|e| panic!("{rel}: {e}"))
        .geometry
    {
        Geometry::Range(r) => Some(r),
        g => panic!("{rel}: expected a range image, got {}", g.kind()),
    }
}

fn sorted_depths(r: &RangeImage) -> Vec<f64> {
    let mut z: Vec<f64> = r
        .depth_map()
        .into_iter()
        .filter(|z| z.is_finite())
        .collect();
    z.sort_by(f64::total_cmp);
    z
}

#[test]
fn open3d_camera_json() {
    let Some(p) = marr_testkit::data_path("open3d-testdata/camera_primesense.json") else {
        return;
    };
    let cam = read_intrinsics_json(&p).unwrap();
    assert_eq!((cam.width, cam.height), (640, 480));
    assert_eq!(
        cam.intrinsics,
        PinholeIntrinsics {
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5
        }
    );
}

#[test]
fn redwood_depth_frames() {
    let Some(cam) = marr_testkit::data_path("open3d-testdata/camera_primesense.json") else {
        return;
    };
    let cam = read_intrinsics_json(&cam).unwrap();
    let opts = ReadOptions {
        intrinsics: Some(cam.intrinsics),
        ..Default::default()
    };
    // Measured hole fractions of frames 0..3 (PROVENANCE: ~13 %) and depth ranges
    // (PROVENANCE: about 955 to 2700 mm).
    let expect = [
        (0.13044, 0.955, 2.702),
        (0.12849, 0.982, 2.702),
        (0.12701, 1.007, 2.702),
        (0.12559, 1.029, 2.676),
    ];
    for (i, (holes, zmin, zmax)) in expect.into_iter().enumerate() {
        let rel = format!("open3d-testdata/RGBD/depth/0000{i}.png");
        let Some(r) = range(&rel, &opts) else { return };
        assert_eq!((r.width, r.height), (640, 480), "{rel}");
        assert_eq!(r.sensor, SensorModel::Pinhole(cam.intrinsics));
        let z = sorted_depths(&r);
        let hole = 1.0 - z.len() as f64 / r.len() as f64;
        marr_testkit::assert_near!(
            hole,
            holes,
            1e-4,
            "{rel} hole fraction (measured; PROVENANCE 13 %)"
        );
        assert!(
            (0.12..0.14).contains(&hole),
            "{rel}: hole fraction {hole} not ~13 %"
        );
        marr_testkit::assert_near!(z[0], zmin, 1e-9, "{rel} min depth (m, 1 mm steps)");
        marr_testkit::assert_near!(z[z.len() - 1], zmax, 1e-9, "{rel} max depth (m)");
        marr_testkit::assert_near!(
            z[z.len() / 2],
            1.861,
            1e-9,
            "{rel} median depth (m, measured)"
        );
        assert!(
            z.windows(2)
                .all(|w| w[1] - w[0] < 1e-9 || (w[1] - w[0]) >= 0.001 - 1e-9),
            "mm quantisation"
        );
    }
}

#[test]
fn tum_depth_at_5000_per_metre() {
    let opts = ReadOptions {
        depth_units_per_m: 5000.0,
        ..Default::default()
    };
    let Some(r) = range("open3d-testdata/RGBD/other_formats/TUM_depth.png", &opts) else {
        return;
    };
    assert_eq!((r.width, r.height), (640, 480));
    let z = sorted_depths(&r);
    let hole = 1.0 - z.len() as f64 / r.len() as f64;
    // Measured: 19.2 % holes, 1.464 .. 9.331 m, median 2.415 m: a plausible office scene
    // for a Kinect (0.5 to 10 m); read at the mm scale it would be 5x too deep.
    marr_testkit::assert_near!(hole, 0.19189, 1e-4, "TUM hole fraction (measured)");
    marr_testkit::assert_near!(z[0], 1.4638, 1e-3, "TUM min depth (m, measured)");
    marr_testkit::assert_near!(
        z[z.len() / 2],
        2.415,
        1e-3,
        "TUM median depth (m, measured)"
    );
    marr_testkit::assert_near!(z[z.len() - 1], 9.331, 1e-3, "TUM max depth (m, measured)");
}

#[test]
fn grabber_tiff_matches_its_organised_pcd() {
    let k = PinholeIntrinsics {
        fx: 525.0,
        fy: 525.0,
        cx: 320.0,
        cy: 240.0,
    };
    let opts = ReadOptions {
        intrinsics: Some(k),
        ..Default::default()
    };
    let Some(tiff) = range(
        "pcl-test/grabber_sequences/tiff/frame_20121214T142255.814212_depth.tiff",
        &opts,
    ) else {
        return;
    };
    assert_eq!((tiff.width, tiff.height), (640, 480));
    let zero = 1.0 - tiff.valid_count() as f64 / tiff.len() as f64;
    marr_testkit::assert_near!(
        zero,
        0.116,
        5e-4,
        "grabber TIFF zero fraction (PROVENANCE 11.6 %)"
    );

    let Some(pcd_path) =
        marr_testkit::data_path("pcl-test/grabber_sequences/pcd/frame_20121214T142255.814212.pcd")
    else {
        return;
    };
    let pcd = match read_path(&pcd_path, &ReadOptions::default()) {
        Ok(d) => d,
        Err(IoError::Unsupported { what, .. }) => {
            // The PCD reader is another module; until it reads this file the cross-check
            // cannot run. Fail under CI (MARR_REQUIRE_DATA=1), say so loudly otherwise.
            let msg = format!("PCD reader unsupported ({what}): TIFF-vs-PCD cross-check NOT RUN");
            if std::env::var("MARR_REQUIRE_DATA").as_deref() == Ok("1") {
                panic!("{msg}");
            }
            eprintln!("SKIP: {msg}");
            return;
        }
        Err(e) => panic!("{e}"),
    };
    let Geometry::Range(pcd) = pcd.geometry else {
        panic!("organised PCD must read as a range image")
    };
    assert_eq!((pcd.width, pcd.height), (640, 480));
    let (mut both, mut only_tiff, mut only_pcd) = (0usize, 0usize, 0usize);
    let mut dz = Vec::new();
    let mut dxy = Vec::new();
    for i in 0..tiff.len() {
        match (tiff.valid[i], pcd.valid[i]) {
            (true, true) => {
                both += 1;
                let (a, b) = (tiff.points[i], pcd.points[i]);
                dz.push((a.z - b.z).abs());
                dxy.push(((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt());
            }
            (true, false) => only_tiff += 1,
            (false, true) => only_pcd += 1,
            _ => {}
        }
    }
    dz.sort_by(f64::total_cmp);
    dxy.sort_by(f64::total_cmp);
    let med = |v: &[f64]| v[v.len() / 2];
    // Measured: the validity masks are identical and the PCD's float32 points equal the
    // back-projected TIFF to float32 rounding (max |dz| 1.3e-7 m, max |dxy| 1.4e-7 m), which
    // also pins the principal point: with (319.5, 239.5) dxy would reach ~1.6 mm at 1.7 m.
    assert_eq!(
        (only_tiff, only_pcd),
        (0, 0),
        "pixels valid in one image only"
    );
    assert_eq!(both, 271_575, "pixels valid in both (measured)");
    assert!(
        med(&dz) < 1e-6,
        "median |z_tiff - z_pcd| = {} m, expect < 1e-6 (f32)",
        med(&dz)
    );
    assert!(
        dz[dz.len() - 1] < 1e-6,
        "max |dz| = {} m, expect < 1e-6 (f32 rounding)",
        dz[dz.len() - 1]
    );
    assert!(
        dxy[dxy.len() - 1] < 1e-6,
        "max |dxy| = {} m, expect < 1e-6",
        dxy[dxy.len() - 1]
    );
}
