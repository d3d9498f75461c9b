//! Issue 19 (reliability), run as a user would run the `marr` binary: outputs that are
//! whole or absent, no writes through links, one pose rule, degenerate input refused,
//! outputs checked before the work, `db add` validation and bounded per-part output.
#![allow(clippy::unwrap_used)]

use marr_testkit::{data_path, temp_dir};
use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

fn marr<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marr"))
        .args(args)
        .output()
        .expect("run marr")
}

fn ok<S: AsRef<OsStr> + std::fmt::Debug>(args: &[S]) -> String {
    let out = marr(args);
    assert!(
        out.status.success(),
        "marr {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
}

fn fails<S: AsRef<OsStr> + std::fmt::Debug>(args: &[S]) -> String {
    let out = marr(args);
    assert!(!out.status.success(), "marr {args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!err.contains("panicked"), "marr {args:?} panicked: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

const SEGMENT_FILES: [&str; 12] = [
    "labels.png",
    "labels_preview.png",
    "overlay.png",
    "segments.ply",
    "brep.json",
    "model.step",
    "report.json",
    // The report page, its view's data and the viewer's assets.
    "index.html",
    "view.js",
    "three-viewer.js",
    "marr-viewer.js",
    "three-LICENSE.txt",
];

/// Every file of the set is there, non-empty, and `report.json` parses and lists them.
fn assert_whole_set(out: &Path, when: &str) {
    for f in SEGMENT_FILES {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{when}: {f} missing or empty in {}", out.display());
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap())
            .unwrap_or_else(|e| panic!("{when}: report.json: {e}"));
    assert_eq!(
        report["outputs"].as_array().map(Vec::len),
        Some(SEGMENT_FILES.len()),
        "{when}"
    );
}

/// No staging directory or temporary file of marr's is left beside `out`.
fn assert_no_temporaries(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!n.contains("marr-tmp"), "temporary left: {n}");
    }
}

/// A finished set's files as `(name, bytes)`, sorted by name.
type SetFiles = Vec<(String, Vec<u8>)>;

/// The files of a finished set, by name (without `report.json` and `brep.json`'s `timings`,
/// which differ from run to run).
fn set_files(dir: &Path) -> SetFiles {
    let mut v: SetFiles = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_name() != "report.json")
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let mut bytes = std::fs::read(e.path()).unwrap();
            if name == "brep.json" {
                let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                if let Some(m) = v.as_object_mut() {
                    m.remove("timings");
                }
                bytes = v.to_string().into_bytes();
            }
            (name, bytes)
        })
        .collect();
    v.sort();
    v
}

/// `out` holds exactly one of the `refs` sets (named by its `report.json`'s input), or, when
/// `may_be_absent`, nothing at all.
fn assert_one_whole_set(out: &Path, refs: &[(String, SetFiles)], when: &str) {
    if !out.exists() {
        return;
    }
    assert_whole_set(out, when);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let input = report["input"].as_str().unwrap_or_default();
    let (_, want) = refs
        .iter()
        .find(|(i, _)| i == input)
        .unwrap_or_else(|| panic!("{when}: report.json names {input}"));
    assert!(
        set_files(out) == *want,
        "{when}: the files are not all from the run on {input} (a mixed set)"
    );
}

#[test]
fn segment_outputs_are_whole_or_absent_even_when_killed() {
    let dir = temp_dir("rel-segment-kill");
    let pcd = dir.join("block.pcd");
    ok(&["scan", "block", "--size", "160x120", "--out", s(&pcd)]);
    let other = dir.join("bracket.pcd");
    ok(&["scan", "l-bracket", "--size", "160x120", "--out", s(&other)]);
    // A failed first run leaves no (empty) output directory behind.
    let cloud = dir.join("cloud.xyz");
    std::fs::write(&cloud, "0 0 1\n1 0 1\n0 1 1\n").unwrap();
    let none = dir.join("none");
    fails(&["segment", s(&cloud), "--out", s(&none)]);
    assert!(!none.exists(), "a failed segment left {}", none.display());
    // The two sets a rerun may leave, one per input.
    let mut refs = Vec::new();
    let mut run_s: f64 = 0.0;
    for (k, input) in [&pcd, &other].into_iter().enumerate() {
        let r = dir.join(format!("ref{k}"));
        let t = std::time::Instant::now();
        ok(&["segment", s(input), "--out", s(&r)]);
        run_s = run_s.max(t.elapsed().as_secs_f64());
        assert_whole_set(&r, "reference run");
        refs.push((input.display().to_string(), set_files(&r)));
    }
    assert!(refs[0].1 != refs[1].1, "the two inputs give different sets");
    // A whole first set, then a failing --force rerun leaves it as it was.
    let out = dir.join("seg");
    ok(&["segment", s(&pcd), "--out", s(&out)]);
    let report = std::fs::read(out.join("report.json")).unwrap();
    fails(&["segment", s(&cloud), "--out", s(&out), "--force"]);
    assert_one_whole_set(&out, &refs, "after a failed --force rerun");
    assert_eq!(std::fs::read(out.join("report.json")).unwrap(), report);
    // kill -9 at moments spread over a run, alternating the input: the directory always
    // holds one whole set (before: a 0-byte overlay.png and no report.json in 8 of 8
    // tries, and a new labels.png beside an old report.json).
    let fresh = dir.join("fresh");
    for k in 0..16 {
        let input = if k % 2 == 0 { &other } else { &pcd };
        let target = if k < 4 { &fresh } else { &out };
        let mut child = Command::new(env!("CARGO_BIN_EXE_marr"))
            .args(["segment", s(input), "--out", s(target), "--force"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let wait = run_s * (0.4 + 0.06 * (k % 12) as f64);
        std::thread::sleep(std::time::Duration::from_secs_f64(wait));
        let _ = child.kill();
        let _ = child.wait();
        // A first run into a new directory leaves it absent or whole.
        assert_one_whole_set(target, &refs, &format!("killed after {wait:.2} s"));
    }
    // The next run cleans what the killed ones left (staging directories, temporaries).
    ok(&["segment", s(&pcd), "--out", s(&out), "--force"]);
    assert_one_whole_set(&out, &refs, "after the kills");
    assert_no_temporaries(&dir);
    assert_no_temporaries(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn segment_never_writes_through_a_link() {
    let dir = temp_dir("rel-segment-links");
    let pcd = dir.join("block.pcd");
    ok(&["scan", "block", "--size", "160x120", "--out", s(&pcd)]);
    let out = dir.join("seg");
    std::fs::create_dir(&out).unwrap();
    let outside = dir.join("outside.png");
    std::fs::write(&outside, b"precious").unwrap();
    std::os::unix::fs::symlink(&outside, out.join("labels.png")).unwrap();
    let ghost = dir.join("ghost.step");
    std::os::unix::fs::symlink(&ghost, out.join("model.step")).unwrap();
    // Links are existing outputs: refused without --force, and a dangling one's target is
    // not created.
    let err = fails(&["segment", s(&pcd), "--out", s(&out)]);
    assert!(err.contains("refusing to overwrite"), "{err}");
    assert!(!ghost.exists(), "the dangling link's target was created");
    // With --force the links themselves are replaced; what they pointed at is untouched.
    ok(&["segment", s(&pcd), "--out", s(&out), "--force"]);
    assert_eq!(std::fs::read(&outside).unwrap(), b"precious");
    assert!(!ghost.exists(), "the dangling link's target was created");
    for f in ["labels.png", "model.step"] {
        let m = std::fs::symlink_metadata(out.join(f)).unwrap();
        assert!(m.is_file(), "{f} is a regular file now");
    }
    assert_whole_set(&out, "after --force over links");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_255_byte_output_name_is_written() {
    let dir = temp_dir("rel-long-name");
    let input = dir.join("in.xyz");
    std::fs::write(&input, "0 0 0\n1 0 0\n0 1 0\n").unwrap();
    let name = "n".repeat(251) + ".ply";
    let out = dir.join(&name);
    ok(&["convert", s(&input), s(&out)]);
    assert!(out.is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn scan_pose_and_register_init_share_one_rigid_rule() {
    let dir = temp_dir("rel-pose");
    let good = dir.join("good.json");
    // A rigid pose (0.3 m back along -z, looking along +z) is accepted.
    std::fs::write(
        &good,
        r#"{"world_from_sensor": [[1,0,0,0],[0,1,0,0],[0,0,1,-0.3],[0,0,0,1]]}"#,
    )
    .unwrap();
    ok(&[
        "scan",
        "block",
        "--size",
        "64x48",
        "--pose",
        s(&good),
        "--out",
        s(&dir.join("good.pcd")),
    ]);
    let cloud = dir.join("c.xyz");
    std::fs::write(&cloud, "0 0 0\n1 0 0\n0 1 0\n0 0 1\n").unwrap();
    for (name, m) in [
        ("scale", "[[2,0,0,0],[0,2,0,0],[0,0,2,0.3],[0,0,0,1]]"),
        ("shear", "[[1,0.3,0,0],[0,1,0,0],[0,0,1,0.3],[0,0,0,1]]"),
    ] {
        let p = dir.join(format!("{name}.json"));
        std::fs::write(&p, m).unwrap();
        let out = dir.join(format!("{name}.pcd"));
        let err = fails(&[
            "scan",
            "block",
            "--size",
            "64x48",
            "--pose",
            s(&p),
            "--out",
            s(&out),
        ]);
        assert!(err.contains("not orthonormal"), "scan --pose {name}: {err}");
        assert!(!out.exists());
        let err = fails(&["register", s(&cloud), s(&cloud), "--init", s(&p)]);
        assert!(
            err.contains("not orthonormal"),
            "register --init {name}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn degenerate_input_fails_instead_of_writing_degenerate_output() {
    let dir = temp_dir("rel-degenerate");
    // 20 collinear points along 374 mm with 15 nm of scatter.
    let line: String = (0..20)
        .map(|i| {
            format!(
                "{} {} 0\n",
                0.374 * i as f64 / 19.0,
                1.5e-8 * (i % 2) as f64
            )
        })
        .collect();
    let xyz = dir.join("line.xyz");
    std::fs::write(&xyz, line).unwrap();
    let igs = dir.join("line.igs");
    let err = fails(&["fit-surface", s(&xyz), "--out", s(&igs)]);
    assert!(err.contains("collinear or coincident"), "{err}");
    assert!(!igs.exists(), "no degenerate patch written");
    // An organised cloud of identical points.
    let mut pcd = String::from(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
         WIDTH 4\nHEIGHT 4\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 16\nDATA ascii\n",
    );
    pcd.push_str(&"0.1 0.2 1\n".repeat(16));
    let same = dir.join("same.pcd");
    std::fs::write(&same, pcd).unwrap();
    let mesh = dir.join("same.ply");
    let err = fails(&["triangulate", s(&same), "--out", s(&mesh)]);
    assert!(err.contains("collinear or coincident"), "{err}");
    assert!(!mesh.exists(), "no zero-area triangles written");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn outputs_are_checked_before_the_work_and_parents_are_never_created() {
    let dir = temp_dir("rel-parents");
    let cloud = dir.join("c.xyz");
    let grid: String = (0..100)
        .map(|i| format!("{} {} 0\n", (i % 10) as f64 * 1e-3, (i / 10) as f64 * 1e-3))
        .collect();
    std::fs::write(&cloud, grid).unwrap();
    let missing = dir.join("missing");
    for args in [
        vec!["convert", s(&cloud), "MISSING/out.ply"],
        vec!["fit-surface", s(&cloud), "--out", "MISSING/out.igs"],
        vec![
            "register",
            s(&cloud),
            s(&cloud),
            "--pose-out",
            "MISSING/p.json",
        ],
        vec!["triangulate", s(&cloud), "--out", "MISSING/m.ply"],
        vec!["segment", s(&cloud), "--out", "MISSING/seg"],
    ] {
        let owned: Vec<String> = args
            .iter()
            .map(|a| a.replace("MISSING", s(&missing)))
            .collect();
        let out = marr(&owned);
        let err = String::from_utf8_lossy(&out.stderr);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(!out.status.success(), "{owned:?} should fail");
        assert!(err.contains("does not exist"), "{owned:?}: {err}");
        // Refused before reading or computing: nothing was registered or fitted.
        assert!(stdout.is_empty(), "{owned:?} printed {stdout}");
        assert!(!missing.exists(), "{owned:?} created {}", missing.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_small_inputs_get_clear_errors() {
    let dir = temp_dir("rel-inputs");
    let one = dir.join("one.xyz");
    std::fs::write(&one, "1\n2\n3\n4\n").unwrap();
    let err = fails(&["info", s(&one)]);
    assert!(
        err.contains("1 column") && !err.contains("empty file"),
        "{err}"
    );
    // A 64 x 48 depth image (a wall at 1 m) with intrinsics for another size.
    let png = dir.join("v.png");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&png).unwrap());
        let mut enc = png::Encoder::new(f, 64, 48);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut w = enc.write_header().unwrap();
        let data: Vec<u8> = (0..64 * 48).flat_map(|_| 1000u16.to_be_bytes()).collect();
        w.write_image_data(&data).unwrap();
    }
    let cam = |w: u32, h: u32| {
        format!(
            r#"{{"width": {w}, "height": {h}, "intrinsic_matrix": [52.5, 0, 0, 0, 52.5, 0, 31.5, 23.5, 1]}}"#
        )
    };
    let wrong = dir.join("wrong.json");
    std::fs::write(&wrong, cam(640, 480)).unwrap();
    let err = fails(&["info", s(&png), "--intrinsics", s(&wrong)]);
    assert!(
        err.contains("64 x 48") && err.contains("640 x 480"),
        "{err}"
    );
    let right = dir.join("right.json");
    std::fs::write(&right, cam(64, 48)).unwrap();
    ok(&["info", s(&png), "--intrinsics", s(&right)]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A binary STL of `n` separate triangles, 1 cm apart.
fn separate_triangles_stl(n: u32) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&n.to_le_bytes());
    for i in 0..n {
        let x = (i % 64) as f32 * 0.01;
        let y = (i / 64) as f32 * 0.01;
        for v in [
            [0.0f32, 0.0, 1.0],
            [x, y, 0.0],
            [x + 0.005, y, 0.0],
            [x, y + 0.005, 0.0],
        ] {
            for c in v {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

#[test]
fn db_add_validates_first_and_bounds_per_part_output() {
    let dir = temp_dir("rel-db");
    let db = dir.join("m.sqlite");
    // NaN vertices: refused on validation, before any database is created.
    let nan = dir.join("nan.obj");
    std::fs::write(&nan, "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n").unwrap();
    let err = fails(&["db", "add", s(&nan), "--views", "0", "--db", s(&db)]);
    assert!(err.contains("finite"), "{err}");
    assert!(!db.exists(), "the database was created for a refused mesh");
    // A device is not a database, and no journal is left beside it.
    let had_journal = Path::new("/dev/null-journal").exists();
    let tri = dir.join("tri.stl");
    std::fs::write(&tri, separate_triangles_stl(1)).unwrap();
    let err = fails(&["db", "add", s(&tri), "--views", "0", "--db", "/dev/null"]);
    assert!(err.contains("not a regular file"), "{err}");
    if !had_journal {
        assert!(!Path::new("/dev/null-journal").exists());
    }
    // A file name that is not UTF-8 is accepted, as by the other commands.
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let odd = dir.join(OsStr::from_bytes(b"tri\xff.stl"));
        std::fs::write(&odd, separate_triangles_stl(1)).unwrap();
        let tail = ["--views", "0", "--db", s(&db)];
        let args: Vec<&OsStr> = ["db", "add"]
            .iter()
            .map(OsStr::new)
            .chain([odd.as_os_str()])
            .chain(tail.iter().map(OsStr::new))
            .collect();
        ok(&args);
    }
    // 4,000 separate triangles: bounded part EGIs, said in a warning (before: 2 GB and a
    // 125 MB database, one EGI per part).
    let many = dir.join("many.stl");
    std::fs::write(&many, separate_triangles_stl(4000)).unwrap();
    let t = std::time::Instant::now();
    let text = ok(&["db", "add", s(&many), "--views", "0", "--db", s(&db)]);
    assert!(
        text.contains("egi-parts:") && text.contains("4000 parts"),
        "{text}"
    );
    let size = std::fs::metadata(&db).unwrap().len();
    assert!(size < 20 << 20, "database {size} bytes");
    eprintln!(
        "db add of 4,000 separate triangles: {:.1} s, database {size} bytes",
        t.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn db_add_of_a_10000_corner_polygon_is_bounded() {
    let dir = temp_dir("rel-polygon");
    let n = 10_000;
    let mut obj = String::new();
    for k in 0..n {
        let a = std::f64::consts::TAU * k as f64 / n as f64;
        obj.push_str(&format!("v {} {} 0\n", 0.05 * a.cos(), 0.05 * a.sin()));
    }
    obj.push('f');
    for k in 1..=n {
        obj.push_str(&format!(" {k}"));
    }
    obj.push('\n');
    let p = dir.join("disc.obj");
    std::fs::write(&p, obj).unwrap();
    let db = dir.join("d.sqlite");
    let t = std::time::Instant::now();
    let out = marr(&["db", "add", s(&p), "--views", "0", "--db", s(&db)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("memory allocation"),
        "{err}"
    );
    assert!(out.status.success(), "{err}");
    let secs = t.elapsed().as_secs_f64();
    assert!(secs < 60.0, "{secs:.1} s for a 10,000-corner face");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Removes every `key` of a JSON value, at any depth.
fn remove_key(v: &mut serde_json::Value, key: &str) {
    match v {
        serde_json::Value::Object(m) => {
            m.remove(key);
            m.values_mut().for_each(|x| remove_key(x, key));
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(|x| remove_key(x, key)),
        _ => {}
    }
}

/// A directory's files as `(name, bytes)`, sorted; in the JSON file `json` the run-dependent
/// `key` (timings) is removed at any depth.
fn set_without(dir: &Path, json: &str, key: &str) -> SetFiles {
    let mut v: SetFiles = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let mut bytes = std::fs::read(e.path()).unwrap();
            if name == json {
                let mut j: serde_json::Value = serde_json::from_slice(&bytes)
                    .unwrap_or_else(|e| panic!("{json} does not parse: {e}"));
                remove_key(&mut j, key);
                bytes = j.to_string().into_bytes();
            }
            (name, bytes)
        })
        .collect();
    v.sort();
    v
}

/// Runs `marr` with `args(k, target)` and kills it after `run_s * (start + step * (k % 10))`
/// seconds, 12 times: the first 4 into the new directory `fresh`, the rest into `out`
/// (`--force` reruns), the input alternating with `k`. After each kill the target must be
/// absent or hold exactly one of `refs` (as `snapshot` reads it), and at least 4 kills must
/// hit a running process.
fn kill_loop(
    args: &dyn Fn(usize, &Path) -> Vec<String>,
    snapshot: &dyn Fn(&Path) -> SetFiles,
    refs: &[SetFiles],
    run_s: f64,
    (start, step): (f64, f64),
    fresh: &Path,
    out: &Path,
) {
    let mut interrupted = 0;
    for k in 0..12 {
        let target = if k < 4 { fresh } else { out };
        let mut child = Command::new(env!("CARGO_BIN_EXE_marr"))
            .args(args(k, target))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let wait = run_s * (start + step * (k % 10) as f64);
        std::thread::sleep(std::time::Duration::from_secs_f64(wait));
        interrupted += usize::from(child.try_wait().unwrap().is_none());
        let _ = child.kill();
        let _ = child.wait();
        if target.exists() {
            let got = snapshot(target);
            assert!(
                refs.contains(&got),
                "killed after {wait:.2} s: {} holds {:?}, not one whole set",
                target.display(),
                got.iter().map(|f| &f.0).collect::<Vec<_>>()
            );
        }
    }
    assert!(
        interrupted >= 4,
        "only {interrupted} of 12 kills hit a running process"
    );
}

/// `represent --out` writes ten files as one set: killed at any moment of a run (a first run
/// or a `--force` rerun on another part), the directory is absent or holds exactly one
/// earlier run's whole set.
#[test]
fn represent_outputs_are_whole_or_absent_even_when_killed() {
    let dir = temp_dir("rel-represent-kill");
    let parts = ["stepped-shaft", "block-holes"];
    let args = |part: &str, out: &Path| {
        vec![
            "represent".to_string(),
            part.to_string(),
            "--egi".into(),
            "3".into(),
            "--gc".into(),
            "--edges".into(),
            "--decompose".into(),
            "--out".into(),
            s(out).to_string(),
            "--force".into(),
        ]
    };
    let snapshot = |d: &Path| set_without(d, "summary.json", "timings");
    let mut refs = Vec::new();
    let mut run_s: f64 = 0.0;
    for (k, part) in parts.iter().enumerate() {
        let r = dir.join(format!("ref{k}"));
        let t = std::time::Instant::now();
        ok(&args(part, &r));
        run_s = run_s.max(t.elapsed().as_secs_f64());
        let set = snapshot(&r);
        assert_eq!(
            set.len(),
            10,
            "{part}: {:?}",
            set.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        refs.push(set);
    }
    assert!(refs[0] != refs[1], "the two parts give different sets");
    let out = dir.join("rep");
    kill_loop(
        &|k, target| args(parts[k % 2], target),
        &snapshot,
        &refs,
        run_s,
        (0.2, 0.08),
        &dir.join("fresh"),
        &out,
    );
    ok(&args(parts[0], &out));
    assert!(snapshot(&out) == refs[0], "after the kills");
    assert_no_temporaries(&dir);
    assert_no_temporaries(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `recognize --out` writes `recognized.png` and `recognition.json` as one set: killed at any
/// moment (first runs and `--force` reruns on another query), the directory is absent or
/// holds one earlier run's whole set.
#[test]
fn recognize_outputs_are_whole_or_absent_even_when_killed() {
    let dir = temp_dir("rel-recognize-kill");
    let db = dir.join("r.sqlite");
    for part in ["l-bracket", "stepped-shaft"] {
        ok(&["db", "add", part, "--views", "40", "--db", s(&db)]);
    }
    let mut queries = Vec::new();
    for part in ["l-bracket", "stepped-shaft"] {
        let q = dir.join(format!("{part}.pcd"));
        let pose = "30,40,0.25";
        ok(&[
            "scan",
            part,
            "--sensor",
            "pinhole",
            "--pose",
            pose,
            "--out",
            s(&q),
        ]);
        queries.push(q);
    }
    let args = |q: &Path, out: &Path| {
        vec![
            "recognize".to_string(),
            s(q).to_string(),
            "--db".into(),
            s(&db).to_string(),
            "--out".into(),
            s(out).to_string(),
            "--force".into(),
        ]
    };
    let snapshot = |d: &Path| set_without(d, "recognition.json", "seconds");
    let mut refs = Vec::new();
    let mut run_s: f64 = 0.0;
    for (k, q) in queries.iter().enumerate() {
        let r = dir.join(format!("ref{k}"));
        let t = std::time::Instant::now();
        ok(&args(q, &r));
        run_s = run_s.max(t.elapsed().as_secs_f64());
        let set = snapshot(&r);
        let names: Vec<&str> = set.iter().map(|f| f.0.as_str()).collect();
        assert_eq!(
            names,
            [
                "index.html",
                "marr-viewer.js",
                "recognition.json",
                "recognized.png",
                "three-LICENSE.txt",
                "three-viewer.js",
                "view.js"
            ]
        );
        // The same query gives the same set (so a set can be told by its content).
        let again = dir.join(format!("again{k}"));
        ok(&args(q, &again));
        assert!(snapshot(&again) == set, "recognize is deterministic");
        refs.push(set);
    }
    assert!(refs[0] != refs[1], "the two queries give different sets");
    let out = dir.join("rec");
    kill_loop(
        &|k, target| args(&queries[k % 2], target),
        &snapshot,
        &refs,
        run_s,
        (0.3, 0.07),
        &dir.join("fresh"),
        &out,
    );
    ok(&args(&queries[0], &out));
    assert!(snapshot(&out) == refs[0], "after the kills");
    assert_no_temporaries(&dir);
    assert_no_temporaries(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `ecv --out` writes ten files as one set: killed at any moment (first runs and `--force`
/// reruns on another Redwood frame), the directory is absent or holds one earlier run's
/// whole set.
#[test]
fn ecv_outputs_are_whole_or_absent_even_when_killed() {
    let (Some(d0), Some(d1), Some(cam)) = (
        data_path("open3d-testdata/RGBD/depth/00000.png"),
        data_path("open3d-testdata/RGBD/depth/00001.png"),
        data_path("open3d-testdata/camera_primesense.json"),
    ) else {
        return;
    };
    let dir = temp_dir("rel-ecv-kill");
    let frames = [d0, d1];
    let args = |frame: &Path, out: &Path| {
        vec![
            "ecv".to_string(),
            s(frame).to_string(),
            "--intrinsics".into(),
            s(&cam).to_string(),
            "--out".into(),
            s(out).to_string(),
            "--force".into(),
        ]
    };
    // The report's seconds differ from run to run; everything else is the set's content.
    let snapshot = |d: &Path| {
        let mut set = set_without(d, "report.json", "timings");
        for (name, bytes) in &mut set {
            if name == "report.json" {
                let mut j: serde_json::Value = serde_json::from_slice(bytes).unwrap();
                remove_key(&mut j, "read_s");
                *bytes = j.to_string().into_bytes();
            }
        }
        set
    };
    let mut refs = Vec::new();
    let mut run_s: f64 = 0.0;
    for (k, f) in frames.iter().enumerate() {
        let r = dir.join(format!("ref{k}"));
        let t = std::time::Instant::now();
        ok(&args(f, &r));
        run_s = run_s.max(t.elapsed().as_secs_f64());
        let set = snapshot(&r);
        assert_eq!(
            set.len(),
            15,
            "{:?}",
            set.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        let again = dir.join(format!("again{k}"));
        ok(&args(f, &again));
        assert!(snapshot(&again) == set, "ecv is deterministic");
        refs.push(set);
    }
    assert!(refs[0] != refs[1], "the two frames give different sets");
    let out = dir.join("ecv");
    kill_loop(
        &|k, target| args(&frames[k % 2], target),
        &snapshot,
        &refs,
        run_s,
        (0.3, 0.07),
        &dir.join("fresh"),
        &out,
    );
    ok(&args(&frames[0], &out));
    assert!(snapshot(&out) == refs[0], "after the kills");
    assert_no_temporaries(&dir);
    assert_no_temporaries(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `demo --out` writes its 25 files as one set: killed at four moments of a run (two first
/// runs, two `--force` reruns over a finished set), the directory is absent or holds every
/// file of the set. The demo's files carry timings (the HTML report, the summary, the
/// database's timestamps), so sets are compared by their file names; the demo takes tens
/// of seconds, so four kills instead of the other commands' twelve.
#[test]
fn demo_outputs_are_whole_or_absent_even_when_killed() {
    let dir = temp_dir("rel-demo-kill");
    let names = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    let reference = dir.join("ref");
    let t = std::time::Instant::now();
    ok(&["demo", "--out", s(&reference)]);
    let run_s = t.elapsed().as_secs_f64();
    let want = names(&reference);
    assert!(want.len() >= 20, "{want:?}");
    // The reruns go over the reference set itself.
    let out = reference;
    let mut interrupted = 0;
    for (k, frac) in [0.3, 0.7, 0.4, 0.85].into_iter().enumerate() {
        let target = if k < 2 {
            dir.join(format!("fresh{k}"))
        } else {
            out.clone()
        };
        let mut child = Command::new(env!("CARGO_BIN_EXE_marr"))
            .args(["demo", "--out", s(&target), "--force"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_secs_f64(frac * run_s));
        interrupted += usize::from(child.try_wait().unwrap().is_none());
        let _ = child.kill();
        let _ = child.wait();
        if target.exists() {
            assert_eq!(names(&target), want, "killed at {frac} of a run");
        }
    }
    assert!(
        interrupted >= 2,
        "only {interrupted} of 4 kills hit a running demo"
    );
    ok(&["demo", "--out", s(&out), "--force"]);
    assert_eq!(names(&out), want, "after the kills");
    assert_no_temporaries(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// What a reader drops to read a file is said: every command that reads the file prints it
/// on stderr, and `info --json` lists it in `warnings`.
#[test]
fn dropped_parts_of_a_file_are_reported() {
    let dir = temp_dir("rel-warnings");
    let obj = dir.join("w.obj");
    // A face with normal indices but no `vn`, a 2-corner face, a good face.
    std::fs::write(
        &obj,
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1//1 2//2 3//3\nf 1// 2//\nf 2 4 3\n",
    )
    .unwrap();
    let text = ok(&["info", s(&obj)]);
    assert!(text.contains("faces:      2"), "{text}");
    assert!(text.matches("warning:").count() >= 2, "{text}");
    let out = marr(&["info", s(&obj), "--json"]);
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let w = j["warnings"].as_array().unwrap();
    assert!(w.len() >= 2, "{j}");
    assert!(
        w.iter().any(|m| m.as_str().unwrap().contains("line 6")),
        "the 2-corner face's line is named: {j}"
    );
    let out = marr(&["convert", s(&obj), s(&dir.join("w.ply"))]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("warning:") && err.contains("w.obj"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
