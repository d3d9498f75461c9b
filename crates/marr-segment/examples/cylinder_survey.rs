//! The cylinder-strip survey of issue 14 item 2: lying cylinders of radii 20-200 mm at fine
//! and coarse pixels with noise, a Kinect-like bottle on a table, and planar controls
//! (prisms with 90-170 degree folds), each segmented with the default parameters as a
//! range image and as an unorganised cloud; prints per scene how many regions the cylinder
//! (or each face) came out in, whether it is correctly detected at T = 0.8, and the
//! specialised surface and radius. Scenes: `tests/cylinder_support/mod.rs`. `--tables`: the
//! simulated table scenes of `marr demo` (12 scenes); `--bench`: the 512 x 512 bench image
//! to B-rep and its shuffled cloud.
//!
//! `cargo run --release -p marr-segment --example cylinder_survey -- [--no-cloud] [--only NAME] [--tables] [--bench]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/cylinder_support/mod.rs"]
mod cylinder_support;

use cylinder_support::*;
use marr_segment::cloud::{segment_cloud, CloudSegmentParams};
use marr_segment::{segment_range_image, SegmentParams};
use marr_sim::analytic::{unorganised_cloud, AnalyticScan};
use std::time::Instant;

fn line(
    name: &str,
    path: &str,
    tau: f64,
    part: &marr_segment::Partition,
    pts: &[marr_geom::Point3<f64>],
    gt: &[u32],
    cyl: Option<f64>,
    secs: f64,
) {
    let (ok, total) = correct_count(gt, part, 50);
    let path = format!("{path} tau {:.2}", tau * 1e3);
    let path = path.as_str();
    match cyl {
        Some(r_true) => {
            let r = report(gt, part, pts, CYLINDER, 50);
            let (k, rad) = r.surface.as_ref().map_or(("none", f64::NAN), kind_radius);
            println!(
                "{name:<34} {path:<15} correct {ok}/{total}  cylinder pieces {:>2} correct {:<5} largest {k:<8} r {:>7.2} mm (true {:.1}, err {:+.2} %)  regions {:>3}  {secs:.2} s",
                r.pieces,
                r.correct.is_some(),
                rad * 1e3,
                r_true * 1e3,
                100.0 * (rad - r_true) / r_true,
                part.regions.len()
            );
        }
        None => {
            let kinds: Vec<&str> = part.regions.iter().map(|r| r.surface.kind()).collect();
            let quads = kinds.iter().filter(|k| **k == "quadric").count();
            println!(
                "{name:<34} {path:<15} correct {ok}/{total}  regions {:>3} ({quads} quadrics)  {secs:.2} s",
                part.regions.len()
            );
        }
    }
}

fn run(name: &str, scan: &AnalyticScan, cyl: Option<f64>, cloud: bool) {
    let t = Instant::now();
    let seg = segment_range_image(&scan.image, &SegmentParams::default()).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let gt = scan.image.labels.clone().unwrap();
    line(
        name,
        "range",
        seg.diagnostics.tau_used_m,
        &seg.partition,
        &scan.image.points,
        &gt,
        cyl,
        secs,
    );
    if cloud {
        let c = unorganised_cloud(scan, 7);
        let t = Instant::now();
        let cs = segment_cloud(&c, &CloudSegmentParams::default()).unwrap();
        let secs = t.elapsed().as_secs_f64();
        let gt = c.labels.clone().unwrap();
        line(
            name,
            "cloud",
            cs.diagnostics.tau_used_m,
            &cs.partition,
            &c.points,
            &gt,
            cyl,
            secs,
        );
    }
}

/// The 512 x 512 bench scene (`marr_sim::analytic::segmentation_bench_scene`, 0.5 mm noise,
/// seed 1) to B-rep with the default parameters (as `marr segment` without flags) and with
/// tau = 1 mm (the segmentation bench), best of 5; and its shuffled cloud, best of 3.
fn bench() {
    use marr_segment::brep::{build_brep, BrepParams};
    let scan = marr_sim::analytic::segmentation_bench_scene(0.5e-3, 1).unwrap();
    let gt = scan.image.labels.clone().unwrap();
    for (name, p) in [
        ("default", SegmentParams::default()),
        ("tau 1 mm", SegmentParams::with_tau(1e-3)),
    ] {
        let mut best = (f64::INFINITY, 0.0, 0.0);
        let mut regions = 0;
        let mut ok = (0, 0);
        for _ in 0..5 {
            let t = Instant::now();
            let seg = segment_range_image(&scan.image, &p).unwrap();
            let t_seg = t.elapsed().as_secs_f64();
            let bp = BrepParams::with_tau(seg.diagnostics.tau_used_m);
            let _ = build_brep(&scan.image, &seg.partition, &bp).unwrap();
            let total = t.elapsed().as_secs_f64();
            if total < best.0 {
                best = (total, t_seg, seg.timings.merge_s);
            }
            regions = seg.partition.regions.len();
            ok = correct_count(&gt, &seg.partition, 200);
        }
        println!(
            "bench 512x512 {name}: image to B-rep {:.3} s (segment {:.3} s, merge {:.3} s), {regions} regions, correct {}/{}",
            best.0, best.1, best.2, ok.0, ok.1
        );
    }
    let c = unorganised_cloud(&scan, 7);
    let gt = c.labels.clone().unwrap();
    let mut best = f64::INFINITY;
    let mut ok = (0, 0);
    for _ in 0..3 {
        let t = Instant::now();
        let cs = segment_cloud(&c, &CloudSegmentParams::default()).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        ok = correct_count(&gt, &cs.partition, 200);
    }
    println!(
        "bench cloud 262,144 pts: segment_cloud {best:.3} s, correct {}/{}",
        ok.0, ok.1
    );
}

/// The simulated table scenes of `marr demo` (six built-in parts dropped on a table,
/// PrimeSense VGA pinhole, ABW-like noise) for placement / noise seeds 1-6 at 55 and 35
/// degrees of elevation; Hoover correct detections at T = 0.8 (ground truth >= 200 px),
/// with the demo's tau = 2 sigma and with the defaults.
fn tables() {
    use marr_sim::sensor::{NoiseModel, SimSensor};
    let names = [
        "block-holes",
        "stepped-shaft",
        "cone",
        "sphere",
        "l-bracket",
        "torus",
        "block-pocket",
        "cylinder",
    ];
    let meshes: Vec<marr_geom::TriangleMesh> = names
        .iter()
        .map(|n| marr_sim::parts::by_name(n).unwrap().build().unwrap().mesh)
        .collect();
    let mut sum = [(0, 0); 2];
    for el in [55.0f64, 35.0] {
        for seed in 1..=6u64 {
            let clutter = marr_sim::scene::random_cluttered_scene(&meshes, 6, seed).unwrap();
            let pose = clutter.view_from_elevation(el.to_radians());
            let noise = NoiseModel::abw_like(seed);
            let scan = clutter
                .scene
                .scan(&SimSensor::PRIMESENSE_VGA, &pose, &noise)
                .unwrap();
            let gt = scan.image.labels.clone().unwrap();
            let mut out = Vec::new();
            for (k, p) in [
                SegmentParams {
                    tau_m: 2.0 * noise.gaussian_sigma_m,
                    ..Default::default()
                },
                SegmentParams::default(),
            ]
            .iter()
            .enumerate()
            {
                let seg = segment_range_image(&scan.image, p).unwrap();
                let ok = correct_count(&gt, &seg.partition, 200);
                sum[k].0 += ok.0;
                sum[k].1 += ok.1;
                out.push(format!(
                    "{}/{} ({} regions)",
                    ok.0,
                    ok.1,
                    seg.partition.regions.len()
                ));
            }
            println!(
                "table seed {seed} elevation {el:.0}: tau 2 sigma {}, defaults {}",
                out[0], out[1]
            );
        }
    }
    println!(
        "tables total: tau 2 sigma {}/{}, defaults {}/{}",
        sum[0].0, sum[0].1, sum[1].0, sum[1].1
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--tables") {
        tables();
        return;
    }
    if args.iter().any(|a| a == "--bench") {
        bench();
        return;
    }
    let cloud = !args.iter().any(|a| a == "--no-cloud");
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
        .cloned();
    let want = |n: &str| only.as_deref().is_none_or(|o| n.contains(o));
    for r_mm in [20.0, 40.0, 80.0, 120.0, 200.0] {
        let r = r_mm * 1e-3;
        // Fine pixels: 0.5 mm (up to r = 80 mm) or 1 mm; coarse: 4x that. Noise 0.5 mm
        // (ABW-like) on fine pixels, 1 mm on coarse ones.
        let fine = if r_mm <= 80.0 { 0.5e-3 } else { 1e-3 };
        for (tag, px, noise) in [("fine", fine, 0.5e-3), ("coarse", 4.0 * fine, 1e-3)] {
            let name = format!(
                "cyl r={r_mm:.0}mm {tag} px={:.1}mm n={:.1}mm",
                px * 1e3,
                noise * 1e3
            );
            if want(&name) {
                run(&name, &lying_cylinder(r, px, noise, 3), Some(r), cloud);
            }
        }
    }
    for (r_mm, dist) in [
        (35.0, 1.0),
        (50.0, 1.0),
        (35.0, 1.6),
        (35.0, 2.2),
        (50.0, 2.2),
    ] {
        let name = format!("kinect bottle r={r_mm:.0}mm at {dist:.1}m");
        if want(&name) {
            run(
                &name,
                &kinect_bottle(r_mm * 1e-3, dist, 5),
                Some(r_mm * 1e-3),
                cloud,
            );
        }
    }
    for fold in [90.0, 140.0, 160.0, 170.0, 175.0] {
        for (face, px, noise) in [(0.1, 1e-3, 0.5e-3), (0.04, 0.5e-3, 0.3e-3)] {
            let name = format!(
                "fold {fold:.0}deg face={:.0}mm px={:.1}mm",
                face * 1e3,
                px * 1e3
            );
            if want(&name) {
                run(&name, &folded_planes(fold, face, px, noise, 4), None, cloud);
            }
        }
    }
}
