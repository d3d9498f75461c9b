//! `marr classify` end to end (seed 004 §5.2): a database of built-in parts, the forest
//! trained on first use and kept, dropped by `marr db add`, multi-view queries with poses,
//! and the bad inputs (one object, no poses for several views, missing files).

use marr_testkit::temp_dir;
use std::path::Path;
use std::process::{Command, Output};

fn marr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marr"))
        .args(args)
        .output()
        .expect("run marr")
}

fn ok(args: &[&str]) -> String {
    let out = marr(args);
    assert!(
        out.status.success(),
        "marr {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn classify(args: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let out = marr(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!err.contains("panicked"), "marr {args:?} panicked: {err}");
    let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code(), v, err)
}

#[test]
fn classify_trains_on_first_use_keeps_the_forest_and_retrains_after_db_add() {
    let dir = temp_dir("cli-classify");
    let db = dir.join("c.sqlite");
    let one = dir.join("one.sqlite");
    ok(&["db", "add", "l-bracket", "--views", "40", "--db", s(&one)]);
    // One object: nothing to discriminate (exit 2, says why).
    let q = dir.join("q.pcd");
    ok(&[
        "scan",
        "l-bracket",
        "--sensor",
        "pinhole",
        "--pose",
        "30,40,0.25",
        "--out",
        s(&q),
    ]);
    let (code, _, err) = classify(&["classify", s(&q), "--db", s(&one)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("at least 2 objects"), "{err}");

    for part in ["l-bracket", "stepped-shaft", "block-holes"] {
        ok(&["db", "add", part, "--views", "40", "--db", s(&db)]);
    }
    let (code, v, err) = classify(&["classify", s(&q), "--db", s(&db), "--json"]);
    assert!(code == Some(0) || code == Some(1), "{err}");
    assert_eq!(v["object"], "l-bracket", "{v}");
    let probs = v["probabilities"].as_array().expect("probabilities");
    assert_eq!(probs.len(), 3);
    let sum: f64 = probs
        .iter()
        .map(|p| p["probability"].as_f64().unwrap())
        .sum();
    assert!((sum - 1.0).abs() < 1e-9, "vote shares sum to 1: {sum}");
    assert_eq!(probs[0]["object"], "l-bracket");
    let rel = v["relations"].as_array().expect("relations");
    assert_eq!(rel.len(), 3, "depth only: the three geometric blocks: {v}");
    assert!(rel[0]["importance"].as_f64() >= rel[2]["importance"].as_f64());
    assert_eq!(v["forest"]["origin"]["trained_now"], true);
    assert_eq!(v["used_color"], false);

    // Second run: the stored forest, same answer.
    let (_, v2, _) = classify(&["classify", s(&q), "--db", s(&db), "--json"]);
    assert_eq!(v2["forest"]["origin"]["trained_now"], false, "{v2}");
    assert_eq!(v2["probabilities"], v["probabilities"]);

    // db add drops it: the next query trains on four objects.
    ok(&["db", "add", "cylinder", "--views", "40", "--db", s(&db)]);
    let (_, v3, _) = classify(&["classify", s(&q), "--db", s(&db), "--json"]);
    assert_eq!(v3["forest"]["origin"]["trained_now"], true, "{v3}");
    assert_eq!(v3["forest"]["classes"].as_array().map(|c| c.len()), Some(4));

    // Text output names the object and the relations.
    let text = String::from_utf8(marr(&["classify", s(&q), "--db", s(&db)]).stdout).unwrap();
    assert!(
        text.contains("l-bracket") && text.contains("relations that mattered most"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn classify_combines_registered_views_and_refuses_bad_input() {
    let dir = temp_dir("cli-classify-multi");
    let db = dir.join("c.sqlite");
    for part in ["l-bracket", "stepped-shaft"] {
        ok(&["db", "add", part, "--views", "30", "--db", s(&db)]);
    }
    // Three cameras 120 degrees apart, 30 degrees up, 0.25 m from the part's centre.
    let mesh = marr::sim::parts::by_name("stepped-shaft")
        .expect("built-in part")
        .build()
        .expect("builds")
        .mesh;
    let c = mesh.bounding_box().expect("extent").center();
    let mut files = Vec::new();
    let mut poses = serde_json::Map::new();
    for k in 0..3 {
        let (az, el) = ((20.0 + 120.0 * k as f64).to_radians(), 30f64.to_radians());
        let dir3 = marr::geom::Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let pose = marr::sim::analytic::look_at(&(c + dir3 * 0.25), &c, &marr::geom::Vector3::z());
        let m = pose.to_homogeneous();
        let rows: Vec<Vec<f64>> = (0..4)
            .map(|r| (0..4).map(|q| m[(r, q)]).collect())
            .collect();
        let p = dir.join(format!("v{k}.pose.json"));
        std::fs::write(
            &p,
            serde_json::json!({ "world_from_sensor": rows }).to_string(),
        )
        .unwrap();
        let f = dir.join(format!("v{k}.pcd"));
        ok(&[
            "scan",
            "stepped-shaft",
            "--sensor",
            "pinhole",
            "--pose",
            s(&p),
            "--out",
            s(&f),
        ]);
        poses.insert(format!("v{k}.pcd"), serde_json::json!(rows));
        files.push(f);
    }
    let poses_file = dir.join("poses.json");
    std::fs::write(&poses_file, serde_json::Value::Object(poses).to_string()).unwrap();
    let mut args = vec!["classify"];
    args.extend(files.iter().map(|f| s(f)));
    // Several views need their poses.
    let (code, _, err) = classify(&[&args[..], &["--db", s(&db)]].concat());
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--poses"), "{err}");
    let (code, v, err) = classify(
        &[
            &args[..],
            &["--db", s(&db), "--poses", s(&poses_file), "--json"],
        ]
        .concat(),
    );
    assert!(code == Some(0) || code == Some(1), "{err}");
    assert_eq!(v["views"], 3, "{v}");
    assert_eq!(v["object"], "stepped-shaft", "{v}");
    // A missing database and a missing query are errors (exit 2), not panics.
    let (code, _, err) = classify(&[
        "classify",
        s(&files[0]),
        "--db",
        s(&dir.join("none.sqlite")),
    ]);
    assert_eq!(code, Some(2), "{err}");
    let (code, _, err) = classify(&["classify", s(&dir.join("none.pcd")), "--db", s(&db)]);
    assert_eq!(code, Some(2), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
