//! Real Kinect / stereo frames (PCL test data): the table plane must be one region.
#![allow(clippy::unwrap_used)]

use marr_io::{read_path, Geometry, ReadOptions};
use marr_segment::fit::SurfaceModel;
use marr_segment::preprocess::PreprocessParams;
use marr_segment::seeds::SeedParams;
use marr_segment::{segment_range_image, SegmentParams};

/// Kinect-scale parameters: tau 1 cm (Kinect v1 depth noise is ~1.4 mm z^2 plus 1/8-pixel
/// disparity quantisation, ~3 mm steps at 1 m, more at the table's far edge), curvature
/// thresholds for metre-scale objects.
fn kinect_params() -> SegmentParams {
    SegmentParams {
        tau_m: 0.01,
        theta_rad: 30f64.to_radians(),
        min_region_px: 200,
        preprocess: PreprocessParams {
            spike_threshold_m: 0.0,
            spike_threshold_rel: 0.02,
            diffusion_k_m: 5e-3,
            depth_jump_rel: 0.03,
            ..Default::default()
        },
        seeds: SeedParams {
            h_inner: 1.0,
            h_outer: 3.0,
            k_inner: 3.0,
            k_outer: 10.0,
            min_seed_px: 100,
            depth_jump_rel: 0.02,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn check(rel: &str, min_px: usize, params: &SegmentParams) -> Option<marr_segment::Segmentation> {
    let path = marr_testkit::data_path(rel)?;
    let doc = read_path(&path, &ReadOptions::default()).unwrap();
    let Geometry::Range(img) = doc.geometry else {
        panic!("{rel}: expected an organised cloud")
    };
    assert_eq!((img.width, img.height), (640, 480));
    let seg = segment_range_image(&img, params).unwrap();
    let big = seg.partition.largest_region().unwrap();
    eprintln!(
        "{rel}: {} regions, largest {} px ({}), rms {:.2} mm, timings {:?}",
        seg.partition.regions.len(),
        big.pixels.len(),
        big.surface.kind(),
        big.rms_residual_m * 1e3,
        seg.timings
    );
    let SurfaceModel::Plane { normal, .. } = big.surface else {
        panic!("{rel}: largest region is not a plane")
    };
    eprintln!("{rel}: table normal {normal:?}");
    assert!(
        big.pixels.len() >= min_px,
        "{rel}: table region {} px < {min_px}",
        big.pixels.len()
    );
    assert!(
        big.rms_residual_m < 5e-3,
        "{rel}: table plane rms {:.2} mm >= 5 mm",
        big.rms_residual_m * 1e3
    );
    Some(seg)
}

#[test]
fn table_scene_mug_table_is_one_plane() {
    check(
        "pcl-test/table_scene_mug_stereo_textured.pcd",
        100_000,
        &kinect_params(),
    ); // measured 119 699 px, rms 0.80 mm
}

#[test]
fn grabber_frame_table_is_one_plane() {
    check(
        "pcl-test/grabber_sequences/pcd/frame_20121214T142255.814212.pcd",
        150_000,
        &kinect_params(),
    ); // measured 187 473 px, rms 2.21 mm
}

/// With the default parameters (tuned for ABW-like 0.5 mm noise) `tau` comes from the
/// image: both frames store quantised depth (51 % and 80 % of neighbour pairs equal), so
/// `tau` is 1.5 far-range steps (5.2 mm and 10.1 mm measured). Before, `tau` stayed at
/// 0.6 mm and the stereo table came out in pieces (largest region 118,572 px of a
/// fragmented table and 50.9 % of the pixels labelled; the grabber table 49,956 px).
#[test]
fn default_parameters_find_the_quantisation_and_the_table() {
    let p = SegmentParams::default();
    if let Some(seg) = check("pcl-test/table_scene_mug_stereo_textured.pcd", 110_000, &p) {
        // Measured 121,940 px; step 3.5 mm at the far range.
        let d = seg.diagnostics;
        assert!(d.depth_step_far_m > 1e-3, "{d:?}");
        assert!(d.tau_used_m > 3e-3 && d.tau_used_m < 8e-3, "{d:?}");
        assert!(
            d.labelled_pixels as f64 > 0.9 * d.valid_pixels as f64,
            "{d:?}"
        );
    }
    if let Some(seg) = check(
        "pcl-test/grabber_sequences/pcd/frame_20121214T142255.814212.pcd",
        180_000,
        &p,
    ) {
        // Measured 192,157 px.
        let d = seg.diagnostics;
        assert!(d.tau_used_m > 6e-3 && d.tau_used_m < 15e-3, "{d:?}");
    }
}
