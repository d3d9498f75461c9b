//! The Hoover et al. (1996) evaluation of `segment_range_image` on simulated range images of
//! real CAD parts (ABC sample, `featuretype`) and built-in parts, ABW-like and
//! Perceptron-like noise, several views each; prints a table per image, the averages and
//! the failure modes. Protocol: `tests/evaluation_support/mod.rs`.
//!
//! `cargo run --release -p marr-segment --example evaluate -- [--views N] [--max-px N] [--noise abw|perceptron|both] [--elevation DEG] [--parts a,b]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/evaluation_support/mod.rs"]
mod evaluation_support;

use evaluation_support::*;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let views: usize = get("--views").and_then(|v| v.parse().ok()).unwrap_or(4);
    let max_px: usize = get("--max-px").and_then(|v| v.parse().ok()).unwrap_or(200);
    let noises = match get("--noise").as_deref() {
        Some("abw") => vec![Noise::AbwLike],
        Some("perceptron") => vec![Noise::PerceptronLike],
        _ => vec![Noise::AbwLike, Noise::PerceptronLike],
    };
    let elevation_deg: f64 = get("--elevation")
        .and_then(|v| v.parse().ok())
        .unwrap_or(50.0);
    let view = ViewParams {
        max_px,
        elevation_deg,
        ..Default::default()
    };
    let mut parts = Vec::new();
    parts.extend(abc_part());
    parts.extend(featuretype_part());
    for n in [
        "block-holes",
        "stepped-shaft",
        "cone",
        "sphere",
        "l-bracket",
    ] {
        parts.push(builtin_part(n));
    }
    if let Some(only) = get("--parts") {
        let only: Vec<&str> = only.split(',').collect();
        parts.retain(|p| only.contains(&p.name.as_str()));
    }
    for noise in noises {
        let mut results = Vec::new();
        for part in &parts {
            for k in 0..views {
                let az = 30.0 + 360.0 * k as f64 / views as f64;
                results.push(evaluate_view(part, noise, az, &view, 7 + k as u64));
            }
        }
        println!("== {} noise ==", noise.name());
        print!("{}", table(&results));
        print!("{}", failure_table(&results));
        if std::env::var("EVAL_VERBOSE").is_ok() {
            for r in &results {
                println!("{}: gt {:?}", r.name, r.scores.gt);
                println!("   seg {:?}", r.scores.seg);
                println!("   failures {:?}", r.failures);
                for c in &r.composition {
                    println!("   region {} {} {} px: gt {:?}", c.0, c.1, c.2, c.3);
                }
            }
        }
    }
}
