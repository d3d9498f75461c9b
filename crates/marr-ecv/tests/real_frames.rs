//! The hierarchy on real RGB-D frames from `../shared/data` (skipped with a `SKIP:` line when
//! the data is absent; a failure with `MARR_REQUIRE_DATA=1`): Open3D's Redwood frame 0
//! (PrimeSense depth PNG + JPEG colour paired by `rgbd.match`) and PCL's organised XYZRGB
//! Kinect frame. Issue 15's target: texlets lie on the measured surface (median < 5 mm from
//! the depth at their pixel) and face the sensor.

#![allow(clippy::unwrap_used)]

use marr_ecv::{build_hierarchy, EcvLevel, EcvParams};
use marr_io::rgbd::{read_rgbd_frame, ColorSource};
use marr_io::ReadOptions;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median |z(texlet) - z(depth at the texlet's pixel)| (metres) and the fraction of texlets
/// whose normal faces the sensor.
fn on_surface(img: &marr_geom::RangeImage, h: &marr_ecv::Hierarchy) -> (f64, f64) {
    let mut d = Vec::new();
    let mut facing = 0usize;
    for t in &h.texlets.texlets {
        let px = img.pixel_of(&t.position).unwrap();
        let (c, r) = (px.x.round() as usize, px.y.round() as usize);
        if let Some(p) = img.get(r, c) {
            if img.valid[img.index(r, c)] && p.z.is_finite() {
                d.push((t.position.z - p.z).abs());
            }
        }
        if t.normal.dot(&img.sensor.toward_sensor(&t.position)) > 0.0 {
            facing += 1;
        }
    }
    (median(d), facing as f64 / h.texlets.texlets.len() as f64)
}

#[test]
fn redwood_frame_texlets_lie_on_the_depth_and_face_the_sensor() {
    let (Some(depth), Some(cam)) = (
        marr_testkit::data_path("open3d-testdata/RGBD/depth/00000.png"),
        marr_testkit::data_path("open3d-testdata/camera_primesense.json"),
    ) else {
        return;
    };
    let k = marr_io::depth::read_intrinsics_json(&cam).unwrap();
    let opts = ReadOptions {
        intrinsics: Some(k.intrinsics),
        intrinsics_size: Some((k.width, k.height)),
        ..Default::default()
    };
    let f = read_rgbd_frame(&depth, None, &opts).unwrap();
    assert!(
        matches!(f.color_source, ColorSource::Associated { .. }),
        "colour from rgbd.match: {:?}",
        f.color_source
    );
    let h = build_hierarchy(&f.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let (md, facing) = on_surface(&f.image, &h);
    let c = h.counts();
    eprintln!(
        "redwood 00000: {c:?}; median |dz| {:.2} mm, facing {:.1} %, {:.3} s ({:?})",
        md * 1e3,
        facing * 100.0,
        h.timings.total_s,
        h.timings
    );
    assert!(
        c.texlets > 1500,
        "texlets on a 640 x 480 Kinect frame with 13 % holes: {}",
        c.texlets
    );
    assert!(
        md < 5e-3,
        "median distance to the depth {md} m (target 5 mm)"
    );
    assert_eq!(facing, 1.0, "every texlet faces the sensor");
    assert!(c.surflings.unwrap() > 100 && c.surfaces.unwrap() >= 1);
    // Navigation: every surfling's texlets point back to it, every surface's surflings too.
    let sl = h.surflings.as_ref().unwrap();
    for (k, s) in sl.surflings.iter().enumerate() {
        assert!(s
            .texlets
            .iter()
            .all(|&t| h.texlets.texlets[t].surfling == Some(k)));
        let surf = s.surface.unwrap();
        assert!(h.surfaces.as_ref().unwrap().surfaces[surf]
            .surflings
            .contains(&k));
    }
    for t in &h.texlets.texlets {
        assert_eq!(
            h.texlets.texlets2d[t.texlet2d]
                .texlet
                .map(|i| &h.texlets.texlets[i]),
            Some(t)
        );
    }
}

#[test]
fn pcl_organised_xyzrgb_kinect_frame() {
    let Some(path) =
        marr_testkit::data_path("pcl-test/grabber_sequences/pcd/frame_20121214T142255.814212.pcd")
    else {
        return;
    };
    let f = read_rgbd_frame(&path, None, &ReadOptions::default()).unwrap();
    assert_eq!(f.color_source, ColorSource::InFrame);
    let h = build_hierarchy(&f.image, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
    let (md, facing) = on_surface(&f.image, &h);
    eprintln!(
        "pcl grabber frame: {:?}; median |dz| {:.2} mm, facing {:.1} %, {:.3} s",
        h.counts(),
        md * 1e3,
        facing * 100.0,
        h.timings.total_s
    );
    assert!(h.texlets.texlets.len() > 1000);
    assert!(
        md < 5e-3,
        "median distance to the depth {md} m (target 5 mm)"
    );
    assert_eq!(facing, 1.0);
}
