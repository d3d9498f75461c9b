//! `marr grasps` end to end: a real Redwood RGB-D frame (skipped without ../shared/data) with
//! the JSON field names of issue 16, the picture, `--force`, `--gripper`, `--max-width`;
//! a flat view (no grasp and a reason, exit 0) and bad flags (exit 2, no panic).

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

/// A 16-bit grey PNG of `w x h` depth samples, all `value`.
fn depth_png(path: &Path, w: u32, h: u32, value: u16) {
    let f = std::fs::File::create(path).expect("create");
    let mut e = png::Encoder::new(f, w, h);
    e.set_color(png::ColorType::Grayscale);
    e.set_depth(png::BitDepth::Sixteen);
    let mut wr = e.write_header().expect("header");
    let data: Vec<u8> = (0..w * h).flat_map(|_| value.to_be_bytes()).collect();
    wr.write_image_data(&data).expect("write");
}

#[test]
fn redwood_frame_grasps_json_has_the_issue_fields_and_out_is_not_overwritten() {
    let (Some(depth), Some(cam)) = (
        data_path("open3d-testdata/RGBD/depth/00000.png"),
        data_path("open3d-testdata/camera_primesense.json"),
    ) else {
        return;
    };
    let dir = temp_dir("grasps_redwood");
    let out = dir.join("g");
    let args = [
        "grasps",
        s(&depth),
        "--intrinsics",
        s(&cam),
        "--out",
        s(&out),
        "--json",
    ];
    let o = marr(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let on_disk: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("grasps.json")).expect("grasps.json"))
            .expect("JSON file");
    assert_eq!(
        rep["grasps"], on_disk["grasps"],
        "stdout and grasps.json agree"
    );
    assert!(out.join("grasps.png").exists());
    let grasps = rep["grasps"].as_array().expect("grasps array");
    assert!(!grasps.is_empty(), "{rep}");
    assert!(rep["reason"].is_null());
    let mut last = f64::INFINITY;
    for g in grasps {
        for key in [
            "type",
            "contacts",
            "contact_normals",
            "approach",
            "width",
            "gripper_pose",
            "score",
        ] {
            assert!(!g[key].is_null(), "field {key} in {g}");
        }
        let contacts = g["contacts"].as_array().unwrap();
        assert_eq!(
            contacts.len(),
            g["contact_normals"].as_array().unwrap().len()
        );
        assert!(contacts.iter().all(|c| c.as_array().unwrap().len() == 3));
        let pose = g["gripper_pose"].as_array().unwrap();
        assert_eq!(pose.len(), 4);
        assert!(pose.iter().all(|r| r.as_array().unwrap().len() == 4));
        assert_eq!(pose[3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
        let score = g["score"].as_f64().unwrap();
        assert!(score <= last, "sorted by score");
        last = score;
        assert!(g["width"].as_f64().unwrap() <= 0.10 + 1e-9);
        let t = g["type"].as_str().unwrap();
        assert!(
            ["edge", "surface", "boundary", "boundary_three_finger"].contains(&t),
            "{t}"
        );
    }
    // Refuses to overwrite without --force (exit 2, outputs untouched) ...
    let before = std::fs::read(out.join("grasps.json")).unwrap();
    let o = marr(&args);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(std::fs::read(out.join("grasps.json")).unwrap(), before);
    // ... and replaces with it; a narrower gripper gives no wider grasp.
    let mut forced = args.to_vec();
    forced.extend([
        "--force",
        "--max-width",
        "0.05",
        "--gripper",
        "three-finger",
    ]);
    let o = marr(&forced);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(rep["gripper"], "three-finger");
    for g in rep["grasps"].as_array().unwrap() {
        assert!(g["width"].as_f64().unwrap() <= 0.05 + 1e-9, "{g}");
    }
}

#[test]
fn a_flat_view_gives_no_grasp_and_a_reason_and_bad_flags_exit_2() {
    let dir = temp_dir("grasps_flat");
    let d = dir.join("flat.png");
    depth_png(&d, 160, 120, 800);
    let out = dir.join("out");
    let o = marr(&["grasps", s(&d), "--out", s(&out), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(rep["grasps"], serde_json::json!([]));
    assert!(
        rep["reason"]
            .as_str()
            .unwrap_or("")
            .contains("no surface large enough"),
        "{rep}"
    );
    let o = marr(&[
        "grasps",
        s(&d),
        "--out",
        s(&dir.join("o2")),
        "--max-width=-1",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("max_width_m") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!dir.join("o2").exists(), "nothing written on bad flags");
}
