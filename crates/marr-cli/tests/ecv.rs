//! `marr ecv` end to end: a real Redwood RGB-D frame (skipped without ../shared/data), the
//! output set, `--level`, and bad input (exit code 2 with the files named, or an empty level
//! with its reason; never a panic, never a half-written directory).

use marr_testkit::{data_path, temp_dir};
use std::path::Path;
use std::process::{Command, Output};

fn marr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marr"))
        .args(args)
        .output()
        .expect("run marr")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A 16-bit grey PNG of `w x h` depth samples.
fn depth_png(path: &Path, w: u32, h: u32, value: u16) {
    let f = std::fs::File::create(path).expect("create");
    let mut e = png::Encoder::new(f, w, h);
    e.set_color(png::ColorType::Grayscale);
    e.set_depth(png::BitDepth::Sixteen);
    let mut wr = e.write_header().expect("header");
    let data: Vec<u8> = (0..w * h).flat_map(|_| value.to_be_bytes()).collect();
    wr.write_image_data(&data).expect("write");
}

/// An 8-bit RGB PNG.
fn color_png(path: &Path, w: u32, h: u32) {
    let f = std::fs::File::create(path).expect("create");
    let mut e = png::Encoder::new(f, w, h);
    e.set_color(png::ColorType::Rgb);
    e.set_depth(png::BitDepth::Eight);
    let mut wr = e.write_header().expect("header");
    wr.write_image_data(&vec![128u8; (w * h * 3) as usize])
        .expect("write");
}

#[test]
fn redwood_frame_writes_every_level_and_the_report() {
    let (Some(depth), Some(cam)) = (
        data_path("open3d-testdata/RGBD/depth/00000.png"),
        data_path("open3d-testdata/camera_primesense.json"),
    ) else {
        return;
    };
    let dir = temp_dir("ecv_redwood");
    let out = dir.join("ecv");
    let o = marr(&[
        "ecv",
        s(&depth),
        "--intrinsics",
        s(&cam),
        "--out",
        s(&out),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON report");
    assert!(
        rep["counts"]["texlets"].as_u64().unwrap_or(0) > 1500,
        "{rep}"
    );
    assert!(
        rep["counts"]["surflings"].as_u64().unwrap_or(0) > 100,
        "{rep}"
    );
    assert!(
        rep["counts"]["surfaces"].as_u64().unwrap_or(0) >= 1,
        "{rep}"
    );
    assert!(
        rep["has_color"].as_bool().unwrap_or(false),
        "colour from rgbd.match: {rep}"
    );
    assert!(rep["timings"]["texlets_s"].as_f64().is_some());
    assert!(
        rep["counts"]["edge_primitives"].as_u64().unwrap_or(0) > 100,
        "{rep}"
    );
    assert!(rep["counts"]["contours"].as_u64().unwrap_or(0) > 5, "{rep}");
    for f in [
        "report.json",
        "texlets.ply",
        "texlets.png",
        "surflings.ply",
        "surflings.png",
        "surfaces.json",
        "surfaces.png",
        "edges.ply",
        "contours.json",
        "edges.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let ply = std::fs::read(out.join("texlets.ply")).expect("ply");
    let head = String::from_utf8_lossy(&ply[..400]).to_string();
    assert!(
        head.contains("property float size\nproperty float confidence\nend_header"),
        "{head}"
    );
    // A second run without --force refuses and leaves the set alone.
    let o = marr(&["ecv", s(&depth), "--intrinsics", s(&cam), "--out", s(&out)]);
    assert!(!o.status.success());
    // --level texlets writes only the texlet level.
    let out2 = dir.join("tex");
    let o = marr(&[
        "ecv",
        s(&depth),
        "--intrinsics",
        s(&cam),
        "--out",
        s(&out2),
        "--level",
        "texlets",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out2.join("texlets.ply").is_file() && !out2.join("surflings.ply").exists());
}

#[test]
fn colour_of_another_size_exits_2_naming_both_files() {
    let dir = temp_dir("ecv_size_mismatch");
    let (d, c) = (dir.join("d.png"), dir.join("c.png"));
    depth_png(&d, 64, 48, 1000);
    color_png(&c, 32, 24);
    let out = dir.join("out");
    let o = marr(&["ecv", s(&d), "--color", s(&c), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("c.png") && err.contains("d.png") && err.contains("32 x 24"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    assert!(!out.exists(), "no half-written output directory");
}

#[test]
fn missing_association_entry_exits_2() {
    let dir = temp_dir("ecv_assoc");
    std::fs::create_dir_all(dir.join("depth")).expect("mkdir");
    depth_png(&dir.join("depth/00009.png"), 64, 48, 1000);
    std::fs::write(dir.join("rgbd.match"), "depth/00000.png color/00000.jpg\n").expect("write");
    let o = marr(&[
        "ecv",
        s(&dir.join("depth/00009.png")),
        "--out",
        s(&dir.join("out")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("rgbd.match") && err.contains("no entry"),
        "{err}"
    );
}

#[test]
fn all_zero_depth_gives_empty_levels_with_reasons() {
    let dir = temp_dir("ecv_zero");
    let d = dir.join("zero.png");
    depth_png(&d, 64, 48, 0);
    let o = marr(&["ecv", s(&d), "--out", s(&dir.join("out")), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(rep["counts"]["texlets"], 0);
    let reasons = rep["empty_levels"].to_string();
    assert!(reasons.contains("no valid depth"), "{reasons}");
}

/// `marr ecv-pose` on Redwood frames 3 -> 0 (70 mm / 2.2 deg apart) with no initial guess:
/// the JSON pose within 1 deg / 1 cm of `odometry.log`, `--pose-out` written and refused
/// without `--force` on a rerun; a frame without depth exits 2 with a reason.
#[test]
fn ecv_pose_of_two_redwood_frames_matches_the_odometry() {
    let (Some(d3), Some(d0), Some(cam), Some(log)) = (
        data_path("open3d-testdata/RGBD/depth/00003.png"),
        data_path("open3d-testdata/RGBD/depth/00000.png"),
        data_path("open3d-testdata/camera_primesense.json"),
        data_path("open3d-testdata/RGBD/odometry.log"),
    ) else {
        return;
    };
    let dir = temp_dir("cli-ecv-pose");
    let pose = dir.join("p.json");
    let out = marr(&[
        "ecv-pose",
        s(&d3),
        s(&d0),
        "--intrinsics",
        s(&cam),
        "--json",
        "--pose-out",
        s(&pose),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let m: Vec<Vec<f64>> = serde_json::from_value(v["target_from_source"].clone()).unwrap();
    // odometry.log: camera-to-world of frames 0..3, 4 x 4 after a header line each.
    let text = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let world = |k: usize| -> [[f64; 4]; 4] {
        let mut w = [[0.0; 4]; 4];
        for (r, row) in w.iter_mut().enumerate() {
            let vals: Vec<f64> = lines[5 * k + 1 + r]
                .split_whitespace()
                .map(|t| t.parse().unwrap())
                .collect();
            row.copy_from_slice(&vals);
        }
        w
    };
    let (w0, w3) = (world(0), world(3));
    // truth = w0^-1 w3 (rigid inverse: R^T, -R^T t).
    let mut truth = [[0.0; 4]; 3];
    for r in 0..3 {
        for c in 0..4 {
            let mut acc = 0.0;
            for k in 0..3 {
                let rt = w0[k][r];
                acc += rt * if c < 3 { w3[k][c] } else { w3[k][3] - w0[k][3] };
            }
            truth[r][c] = acc;
        }
    }
    let dt: f64 = (0..3)
        .map(|r| (m[r][3] - truth[r][3]).powi(2))
        .sum::<f64>()
        .sqrt();
    // Rotation error from the trace of R_truth^T R.
    let mut tr = 0.0;
    for r in 0..3 {
        for c in 0..3 {
            tr += truth[r][c] * m[r][c];
        }
    }
    let deg = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    assert!(
        deg <= 1.0 && dt <= 0.01,
        "{deg:.3} deg / {:.1} mm off",
        dt * 1e3
    );
    assert!(v["matches"].as_u64().unwrap() > 100 && v["validation"].as_f64().unwrap() > 0.5);
    assert!(v["timings"]["total_s"].as_f64().is_some());
    assert!(pose.exists() && dir.join("p.conf").exists());
    let again = marr(&[
        "ecv-pose",
        s(&d3),
        s(&d0),
        "--intrinsics",
        s(&cam),
        "--pose-out",
        s(&pose),
    ]);
    assert_eq!(
        again.status.code(),
        Some(2),
        "refuses to overwrite --pose-out"
    );
    // All-zero depth: no texlets, exit 2 with the reason.
    let z = dir.join("zero.png");
    depth_png(&z, 640, 480, 0);
    let bad = marr(&["ecv-pose", s(&z), s(&d0), "--intrinsics", s(&cam)]);
    assert_eq!(bad.status.code(), Some(2));
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(
        e.contains("too few 3D texlets") && !e.contains("panicked"),
        "{e}"
    );
}
