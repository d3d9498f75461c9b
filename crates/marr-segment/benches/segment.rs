//! 512 x 512 simulated range image (planes, cylinder, sphere; 1 mm pixels, 0.5 mm noise) to
//! segmentation; prints the stage timings. Run: `cargo bench -p marr-segment --bench segment`.
#![allow(clippy::unwrap_used)]

use marr_segment::{segment_range_image, SegmentParams};
use marr_sim::analytic::segmentation_bench_scene;

fn main() {
    let n = 512;
    let scan = segmentation_bench_scene(0.5e-3, 1).unwrap();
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
