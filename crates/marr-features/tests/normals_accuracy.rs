//! Issue acceptance: on a sphere, a cylinder, a plane and a saddle, sampled both as a range
//! image (exact ray casting, `marr_sim::analytic::scan_range_image`) and as an unorganised
//! cloud (`sample_cloud`), with Gaussian noise of 0.1 % of the object size
//! (`AnalyticSurface::size()`: the radius, `1/max|k|` for the saddle, 1 m for the plane), the
//! median angle between estimated and true normal (signed: the estimate must face the sensor)
//! is under 1 degree.
//!
//! Measured medians (seeded, so reproducible): range images (200 x 150, f = 160 px, 5x5
//! PCA) sphere 0.43, cylinder 0.38, plane 0.63, saddle 0.45 degrees; clouds (5000 points,
//! k = 20) sphere 0.64, cylinder 0.62, plane 0.93, saddle 0.95 degrees. The cloud error
//! scales like noise / (neighbourhood radius * sqrt(k)): with 20000 points on the same
//! patches the neighbourhoods shrink and the sphere reaches 1.08 degrees.

use marr_features::normals::{
    estimate_normals, estimate_normals_range_image, NormalParams, OrientationUsed,
    RangeNormalParams,
};
use marr_geom::{PinholeIntrinsics, Point3, SensorModel, Vector3};
use marr_sim::analytic::{sample_cloud, scan_range_image, AnalyticScanParams, AnalyticSurface};

fn surfaces() -> Vec<(&'static str, AnalyticSurface)> {
    vec![
        (
            "sphere",
            AnalyticSurface::Sphere {
                center: Point3::new(0.05, -0.03, 2.0),
                radius: 0.4,
            },
        ),
        (
            "cylinder",
            AnalyticSurface::Cylinder {
                axis_point: Point3::new(0.0, 0.0, 2.2),
                axis: Vector3::new(0.1, 1.0, 0.0),
                radius: 0.4,
            },
        ),
        (
            "plane",
            AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, 2.0),
                normal: Vector3::new(0.2, -0.3, -1.0),
            },
        ),
        (
            "saddle",
            AnalyticSurface::Saddle {
                center: Point3::new(0.0, 0.0, 2.0),
                k1: 1.0,
                k2: -1.0,
            },
        ),
    ]
}

fn median_deg(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty());
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b) / (a.norm() * b.norm()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn range_image_normals_median_error_under_one_degree() {
    // 200 x 150 pinhole, f = 160 px: about 1.25 cm pixels at 2 m.
    let k = PinholeIntrinsics {
        fx: 160.0,
        fy: 160.0,
        cx: 99.5,
        cy: 74.5,
    };
    for (name, s) in surfaces() {
        let sigma = 1e-3 * s.size();
        let params = AnalyticScanParams {
            width: 200,
            height: 150,
            sensor: SensorModel::Pinhole(k),
            noise_sigma_m: sigma,
            seed: 11,
            ..Default::default()
        };
        let scan = scan_range_image(&s, &params).expect("scan");
        let r = estimate_normals_range_image(&scan.image, &RangeNormalParams::default())
            .expect("normals");
        let errs: Vec<f64> = (0..scan.image.len())
            .filter_map(|i| {
                let t = scan.truth[i].as_ref()?;
                let n = r.normals[i];
                n.x.is_finite().then(|| angle_deg(&n, &t.normal))
            })
            .collect();
        let hits = scan.truth.iter().filter(|t| t.is_some()).count();
        assert!(
            errs.len() * 10 >= hits * 9,
            "{name}: normals at {} of {hits} pixels",
            errs.len()
        );
        let m = median_deg(errs);
        eprintln!("range image {name}: sigma {sigma} m, 5x5 PCA, median error {m:.3} deg");
        assert!(m < 1.0, "{name} range image (noise {sigma} m, 5x5 window): median normal error {m} deg >= 1 deg");
    }
}

#[test]
fn cloud_normals_median_error_under_one_degree() {
    for (name, s) in surfaces() {
        let sigma = 1e-3 * s.size();
        let sample = sample_cloud(&s, 5_000, sigma, 5).expect("sample");
        let r = estimate_normals(&sample.cloud, &NormalParams::default()).expect("normals");
        assert!(
            matches!(r.orientation_used, OrientationUsed::Viewpoint(_)),
            "Auto uses the cloud's viewpoint"
        );
        let errs: Vec<f64> = r
            .normals
            .iter()
            .zip(&sample.truth)
            .map(|(n, t)| angle_deg(n, &t.normal))
            .collect();
        let m = median_deg(errs);
        eprintln!("cloud {name}: sigma {sigma} m, k = 20 PCA, median error {m:.3} deg");
        assert!(m < 1.0, "{name} cloud (5k points, noise {sigma} m, k = 20): median normal error {m} deg >= 1 deg");
    }
}

#[test]
fn range_image_windows_do_not_mix_across_depth_steps() {
    // Orthographic 40 x 40 grid, 1 cm pixels: two fronto-parallel planes, z = 1.0 m on the
    // left half and z = 1.3 m on the right. Truth: n = (0, 0, -1) everywhere (facing the
    // sensor, which looks along +z).
    let s = SensorModel::Orthographic {
        x0: 0.0,
        y0: 0.0,
        dx: 0.01,
        dy: 0.01,
    };
    let depth: Vec<f64> = (0..1600)
        .map(|i| if i % 40 < 20 { 1.0 } else { 1.3 })
        .collect();
    let img = marr_geom::RangeImage::from_depth(40, 40, &depth, s).expect("image");
    let r = estimate_normals_range_image(&img, &RangeNormalParams::default()).expect("normals");
    let worst = r
        .normals
        .iter()
        .map(|n| angle_deg(n, &Vector3::new(0.0, 0.0, -1.0)))
        .fold(0.0f64, f64::max);
    assert_eq!(r.estimated, 1600);
    assert!(
        worst < 1e-6,
        "with the depth-jump test no window mixes the planes: worst {worst} deg"
    );
    // Without it (threshold 1 m) the pixels next to the step tilt: the test can fail.
    let loose = RangeNormalParams {
        max_depth_jump_m: 1.0,
        ..Default::default()
    };
    let r = estimate_normals_range_image(&img, &loose).expect("normals");
    let worst = r
        .normals
        .iter()
        .map(|n| angle_deg(n, &Vector3::new(0.0, 0.0, -1.0)))
        .fold(0.0f64, f64::max);
    assert!(
        worst > 45.0,
        "mixing both planes tilts the normals at the step: worst {worst} deg"
    );
}
