//! Times the texlet level with and without its Monte Carlo and RANSAC work on the
//! benchmark's kind of frame (for tuning; `cargo run --release -p marr-ecv --example
//! ecv_timing`).

#![allow(clippy::unwrap_used)]

use marr_ecv::{build_hierarchy, EcvLevel, EcvParams, TexletParams};
use marr_geom::{Point3, Vector3};
use marr_sim::analytic::{scan_scene, AnalyticScanParams, AnalyticSurface, ScenePatch};
use marr_sim::appearance::{colorize_scan, SurfaceAppearance, Texture};
use std::time::Instant;

/// CPU seconds of this process so far (user + system, from /proc/self/stat; Linux only).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let patches = [ScenePatch {
        surface: AnalyticSurface::Plane {
            point: Point3::new(0.0, 0.0, 1.8),
            normal: Vector3::new(0.0, 0.3, -1.0),
        },
        clip: None,
        label: 1,
    }];
    let mut scan = scan_scene(
        &patches,
        &AnalyticScanParams {
            noise_sigma_m: 4e-3,
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    colorize_scan(
        &mut scan,
        &[SurfaceAppearance {
            label: 1,
            albedo: [200, 190, 170],
            texture: Texture::Uniform,
        }],
        [0, 0, 0, 255],
    );
    let img = scan.image;
    let run = |name: &str, t: TexletParams| {
        let p = EcvParams {
            texlets: t,
            ..Default::default()
        };
        let _ = build_hierarchy(&img, &p, EcvLevel::Texlets).unwrap();
        // The fastest of 15 runs: the machine is shared, the minimum is the least disturbed.
        let mut s = f64::INFINITY;
        let mut n = 0;
        let c0 = cpu_seconds();
        for _ in 0..15 {
            let t0 = Instant::now();
            n = build_hierarchy(&img, &p, EcvLevel::Texlets)
                .unwrap()
                .texlets
                .texlets
                .len();
            s = s.min(t0.elapsed().as_secs_f64());
        }
        let cpu = (cpu_seconds() - c0) / 15.0;
        println!(
            "{name}: {n} texlets, fastest {:.1} ms ({:.1} Hz), CPU {:.1} ms per frame (2 cores: {:.1} Hz)",
            s * 1e3,
            1.0 / s,
            cpu * 1e3,
            2.0 / cpu
        );
    };
    run("default", TexletParams::default());
    run(
        "no monte carlo",
        TexletParams {
            monte_carlo_samples: 0,
            ..Default::default()
        },
    );
    run(
        "1 ransac iteration, no mc",
        TexletParams {
            monte_carlo_samples: 0,
            ransac_iterations: 1,
            ..Default::default()
        },
    );
    let mut no_color = img.clone();
    no_color.colors = None;
    let p = EcvParams::default();
    let t0 = Instant::now();
    let _ = build_hierarchy(&no_color, &p, EcvLevel::Texlets).unwrap();
    println!("depth only: {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
}
