//! `marr register --json` reports the geometric stability of the final ICP pairs
//! (Gelfand et al. 2003) and warns, without failing, when the overlap leaves the pose
//! weakly constrained.

use marr_testkit::temp_dir;
use std::path::Path;
use std::process::Command;

/// Writes `points` as an `.xyz` file (metres).
fn write_xyz(path: &Path, points: &[[f64; 3]]) {
    let text: String = points
        .iter()
        .map(|p| format!("{:.9} {:.9} {:.9}\n", p[0], p[1], p[2]))
        .collect();
    std::fs::write(path, text).expect("write xyz");
}

/// An `n x n` grid over `[0, 0.2]^2` (offset by `offset` steps) of the height field `h`,
/// moved by a rotation of `angle_rad` about z through (0.1, 0.1, 0) and the shift `t`.
fn grid(
    n: usize,
    offset: f64,
    h: &dyn Fn(f64, f64) -> f64,
    angle_rad: f64,
    t: [f64; 3],
) -> Vec<[f64; 3]> {
    let step = 0.2 / n as f64;
    let (c, s) = (angle_rad.cos(), angle_rad.sin());
    let mut out = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let (x, y) = ((i as f64 + offset) * step, (j as f64 + offset) * step);
            let z = h(x, y);
            let (dx, dy) = (x - 0.1, y - 0.1);
            out.push([
                0.1 + c * dx - s * dy + t[0],
                0.1 + s * dx + c * dy + t[1],
                z + t[2],
            ]);
        }
    }
    out
}

fn register_json(
    dir: &Path,
    name: &str,
    h: &dyn Fn(f64, f64) -> f64,
    method: &str,
) -> (serde_json::Value, String) {
    let tgt = dir.join(format!("{name}_target.xyz"));
    let src = dir.join(format!("{name}_source.xyz"));
    write_xyz(&tgt, &grid(70, 0.0, h, 0.0, [0.0; 3]));
    // Sampled half a step off the target's grid, turned 0.3 deg and shifted 2-3 mm.
    write_xyz(
        &src,
        &grid(50, 0.5, h, 0.3f64.to_radians(), [0.003, -0.002, 0.0]),
    );
    let out = Command::new(env!("CARGO_BIN_EXE_marr"))
        .args([
            "register",
            src.to_str().expect("utf-8 path"),
            tgt.to_str().expect("utf-8 path"),
            "--method",
            method,
            "--json",
        ])
        .output()
        .expect("run marr");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "marr register ({name}, {method}) must succeed (a warning keeps exit 0): {stderr}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    (v, stderr)
}

/// A nearly flat patch (curvatures 0.4 and 0.2 1/m over 0.2 m) registered point-to-point:
/// the JSON carries the stability numbers, `weakly_constrained` is true, the warning names
/// a weak motion and suggests point-to-plane; the exit code stays 0. A well-curved patch
/// (the ICP tests' surface) under the same command is not flagged.
#[test]
fn register_json_reports_a_weakly_constrained_pose() {
    let dir = temp_dir("cli-register-stability");
    let flat = |x: f64, y: f64| 1.0 + 0.2 * (x - 0.1).powi(2) + 0.1 * (y - 0.1).powi(2);
    let (v, stderr) = register_json(&dir, "flat", &flat, "point-to-point");
    let st = &v["stability"];
    let cond = st["condition"]
        .as_f64()
        .expect("stability.condition in the JSON");
    let eig = st["eigenvalues"].as_array().expect("stability.eigenvalues");
    assert_eq!(eig.len(), 6, "{st}");
    assert!(
        (eig[5].as_f64().unwrap() - 1.0).abs() < 1e-12,
        "normalised so the largest is 1: {st}"
    );
    assert_eq!(st["weakly_constrained"], true, "flat patch: {st}");
    assert!(cond < st["min_condition"].as_f64().unwrap(), "{st}");
    let warnings: Vec<&str> = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|w| w.as_str())
        .collect();
    let w = warnings
        .iter()
        .find(|w| w.contains("weakly constrained"))
        .unwrap_or_else(|| panic!("no stability warning in {warnings:?}"));
    assert!(
        (w.contains("translation along") || w.contains("rotation about"))
            && w.contains("point-to-plane"),
        "the warning names the weak motion and suggests point-to-plane: {w}"
    );
    assert!(stderr.contains("weakly constrained"), "stderr: {stderr}");
    assert!(v["failure"].is_null(), "a warning, not a failure: {v}");
    println!("flat patch: condition {cond:.2e}; {w}");

    let curved = |x: f64, y: f64| {
        1.0 + 0.02 * (x / 0.03).sin() * (y / 0.05).cos() + 3.0 * x * x * y + 0.5 * y * y
    };
    let (v, _) = register_json(&dir, "curved", &curved, "point-to-point");
    let st = &v["stability"];
    println!(
        "curved patch: condition {:.3e}",
        st["condition"].as_f64().unwrap_or(f64::NAN)
    );
    assert_eq!(st["weakly_constrained"], false, "curved patch: {st}");
    assert!(
        !v["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().is_some_and(|w| w.contains("weakly constrained"))),
        "{v}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
