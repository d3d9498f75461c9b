//! 512 x 512 simulated range image (planes, cylinder, sphere; 1 mm pixels, 0.5 mm noise) to
//! segmentation; prints the stage timings. Run: `cargo bench -p marr-segment --bench segment`.
#![allow(clippy::unwrap_used)]

use marr_geom::{Aabb, SensorModel};
use marr_segment::{segment_range_image, SegmentParams};
use marr_sim::analytic::{scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use nalgebra::{Point3, Vector3};

fn main() {
    let n = 512;
    let z0 = 1.0;
    let t = 20f64.to_radians();
    let patches = vec![
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(0.0, 0.0, z0),
                normal: -Vector3::z(),
            },
            clip: None,
            label: 1,
        },
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(-0.1, -0.1, z0 - 0.06),
                normal: Vector3::new(-t.sin(), 0.0, -t.cos()),
            },
            clip: Some(Aabb {
                min: Point3::new(-0.22, -0.22, 0.0),
                max: Point3::new(-0.1, 0.0, 2.0),
            }),
            label: 2,
        },
        ScenePatch {
            surface: AnalyticSurface::Plane {
                point: Point3::new(-0.1, -0.1, z0 - 0.06),
                normal: Vector3::new(t.sin(), 0.0, -t.cos()),
            },
            clip: Some(Aabb {
                min: Point3::new(-0.1, -0.22, 0.0),
                max: Point3::new(0.0, 0.0, 2.0),
            }),
            label: 3,
        },
        ScenePatch {
            surface: AnalyticSurface::Cylinder {
                axis_point: Point3::new(0.0, 0.12, z0 - 0.03),
                axis: Vector3::x(),
                radius: 0.04,
            },
            clip: Some(Aabb {
                min: Point3::new(-0.2, 0.05, 0.0),
                max: Point3::new(0.2, 0.2, 2.0),
            }),
            label: 4,
        },
        ScenePatch {
            surface: AnalyticSurface::Sphere {
                center: Point3::new(0.12, -0.1, z0 - 0.02),
                radius: 0.06,
            },
            clip: None,
            label: 5,
        },
    ];
    let sensor = SensorModel::Orthographic {
        x0: -0.256,
        y0: -0.256,
        dx: 1e-3,
        dy: 1e-3,
    };
    let p = AnalyticScanParams {
        width: n,
        height: n,
        sensor,
        noise_sigma_m: 0.5e-3,
        seed: 1,
        ..Default::default()
    };
    let scan = scan_scene(&patches, &p).unwrap();
    let params = SegmentParams::with_tau(1e-3);
    // The same image without merging planar strips into quadrics, alternated with the
    // defaults so that both see the same load.
    let no_strips = SegmentParams {
        merge_strip_angle_rad: 0.0,
        ..params
    };
    let _ = segment_range_image(&scan.image, &params).unwrap();
    let mut best = [f64::INFINITY; 2];
    for _ in 0..3 {
        for (k, (name, p)) in [("default", &params), ("no strip merge", &no_strips)]
            .into_iter()
            .enumerate()
        {
            let seg = segment_range_image(&scan.image, p).unwrap();
            best[k] = best[k].min(seg.timings.total_s);
            println!(
                "{n}x{n} {name}: {} regions; {:?}",
                seg.partition.regions.len(),
                seg.timings
            );
        }
    }
    println!(
        "best total {:.3} s (no strip merge {:.3} s)",
        best[0], best[1]
    );
}
