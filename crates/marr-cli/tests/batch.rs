//! `marr batch` (issue 17 item 4) as a user runs it: every file processed as a single run
//! would process it, failures recorded while the rest continue, reruns that skip finished
//! outputs, and a batch killed at any moment that leaves only whole outputs and a readable
//! record.
#![allow(clippy::unwrap_used)]

use marr_testkit::temp_dir;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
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
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn record(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("batch.json")).unwrap()).unwrap()
}

/// `n` simulated scans (160 x 120, ABW noise, built-in parts from several sides) in `dir`,
/// with the label pictures `marr scan` writes beside them.
fn scans(dir: &Path, n: usize) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    let parts = ["block", "cylinder", "block-holes", "sphere"];
    (0..n)
        .map(|i| {
            let part = parts[i % parts.len()];
            let out = dir.join(format!("{part}_{i}.pcd"));
            let pose = format!("{},{},0.16", i * 47 % 360, 25 + (i * 13) % 40);
            let o = out.to_str().unwrap();
            ok(&["scan", part, "--pose", &pose, "--size", "160x120"]
                .into_iter()
                .chain(["--noise", "abw", "--seed", &i.to_string(), "--out", o])
                .collect::<Vec<_>>());
            out
        })
        .collect()
}

/// Outputs equal single runs byte for byte; a broken file fails alone and is recorded with
/// its message; a rerun skips what is finished and retries the failure; --force reruns all.
#[test]
fn batch_normals_equals_single_runs_records_failures_and_resumes() {
    let dir = temp_dir("batch-normals");
    let input = dir.join("in");
    let files = scans(&input, 5);
    std::fs::write(
        input.join("broken.ply"),
        b"ply\nformat ascii 1.0\nelement vertex 9\n",
    )
    .unwrap();
    std::fs::write(input.join("notes.md"), b"not an input").unwrap();
    let out = dir.join("out");
    let r = marr(
        &["batch", "normals", "--input", input.to_str().unwrap()]
            .into_iter()
            .chain(["--out", out.to_str().unwrap(), "--jobs", "2"])
            .collect::<Vec<_>>(),
    );
    assert_eq!(r.status.code(), Some(1), "one file fails: exit 1");
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("broken.ply"), "{stderr}");
    let rec = record(&out);
    assert_eq!(rec["command"], "normals");
    assert_eq!(
        (rec["ok"].as_u64(), rec["failed"].as_u64()),
        (Some(5), Some(1))
    );
    assert_eq!(rec["complete"], true);
    let listed: Vec<&str> = rec["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["input"].as_str().unwrap())
        .collect();
    assert_eq!(
        listed.len(),
        6,
        "the label pictures and notes.md are not inputs: {listed:?}"
    );
    let broken = rec["files"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["input"] == "broken.ply")
        .unwrap();
    assert_eq!(broken["status"], "failed");
    assert!(
        broken["error"].as_str().unwrap().contains("broken.ply"),
        "{broken}"
    );
    // Byte-identical to a single run of each file (a thread per run in the batch, all
    // cores in the single run).
    let single = dir.join("single");
    std::fs::create_dir_all(&single).unwrap();
    for f in &files {
        let stem = f.file_stem().unwrap().to_str().unwrap();
        let one = single.join(format!("{stem}.ply"));
        ok(&["normals", f.to_str().unwrap(), one.to_str().unwrap()]);
        assert_eq!(
            std::fs::read(&one).unwrap(),
            std::fs::read(out.join(format!("{stem}.ply"))).unwrap(),
            "{stem}: batch output differs from a single run"
        );
    }
    // Rerun: finished outputs skipped, the failure retried (and failing again).
    let before = std::fs::metadata(out.join("block_0.ply"))
        .unwrap()
        .modified()
        .unwrap();
    let r = marr(
        &[
            "batch",
            "normals",
            "--input",
            input.to_str().unwrap(),
            "--out",
        ]
        .into_iter()
        .chain([out.to_str().unwrap()])
        .collect::<Vec<_>>(),
    );
    assert_eq!(r.status.code(), Some(1));
    let rec = record(&out);
    assert_eq!(
        (rec["skipped"].as_u64(), rec["failed"].as_u64()),
        (Some(5), Some(1))
    );
    let after = std::fs::metadata(out.join("block_0.ply"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after, "a finished output was rewritten by a rerun");
    // The broken file fixed (removed): the batch completes; --force reruns everything.
    std::fs::remove_file(input.join("broken.ply")).unwrap();
    ok(&[
        "batch",
        "normals",
        "--input",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = ok(&["batch", "normals", "--input", input.to_str().unwrap()]
        .into_iter()
        .chain(["--out", out.to_str().unwrap(), "--force", "--json"])
        .collect::<Vec<_>>());
    let rec: serde_json::Value = serde_json::from_str(&s).unwrap();
    assert_eq!(
        (rec["ok"].as_u64(), rec["skipped"].as_u64()),
        (Some(5), Some(0))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Report commands capture the run's --json; passed-through arguments reach every run;
/// bad batch arguments are refused before any work.
#[test]
fn batch_reports_pass_arguments_and_refuse_bad_folders() {
    let dir = temp_dir("batch-reports");
    let input = dir.join("in");
    let files = scans(&input, 3);
    let out = dir.join("info");
    ok(&[
        "batch",
        "info",
        "--input",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for f in &files {
        let stem = f.file_stem().unwrap().to_str().unwrap();
        let got: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join(format!("{stem}.json"))).unwrap())
                .unwrap();
        let want: serde_json::Value =
            serde_json::from_str(&ok(&["info", f.to_str().unwrap(), "--json"])).unwrap();
        assert_eq!(got, want, "{stem}");
    }
    // Arguments after `--` reach every run: downsampled clouds are smaller than the scans.
    let small = dir.join("small");
    ok(&[
        "batch",
        "downsample",
        "--input",
        input.to_str().unwrap(),
        "--out",
    ]
    .into_iter()
    .chain([
        small.to_str().unwrap(),
        "--ext",
        "pcd",
        "--",
        "--voxel",
        "0.004",
    ])
    .collect::<Vec<_>>());
    for f in &files {
        let name = f.file_name().unwrap();
        let n = |p: &Path| -> u64 {
            let v: serde_json::Value =
                serde_json::from_str(&ok(&["info", p.to_str().unwrap(), "--json"])).unwrap();
            v["points"].as_u64().unwrap()
        };
        let (a, b) = (n(f), n(&small.join(name)));
        assert!(
            b > 0 && b < a / 2,
            "{name:?}: {a} points -> {b} after a 4 mm voxel"
        );
    }
    let refuse = |args: &[&str], why: &str| {
        let r = marr(args);
        assert_eq!(r.status.code(), Some(1), "{args:?}");
        let e = String::from_utf8_lossy(&r.stderr);
        assert!(e.contains(why), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{e}");
    };
    let i = input.to_str().unwrap();
    refuse(
        &["batch", "normals", "--input", i, "--out", i],
        "must differ",
    );
    refuse(
        &[
            "batch",
            "convert",
            "--input",
            i,
            "--out",
            out.to_str().unwrap(),
        ],
        "--to",
    );
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    refuse(
        &[
            "batch",
            "normals",
            "--input",
            empty.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        "no input files",
    );
    refuse(
        &[
            "batch",
            "normals",
            "--input",
            i,
            "--out",
            dir.join("no/such").to_str().unwrap(),
        ],
        "parent must exist",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A batch killed at any moment (with its runs, as Ctrl-C kills the process group) leaves
/// every output directory whole or absent and a batch.json that parses (first runs and
/// --force reruns); a rerun finishes the rest, and every segmentation equals an
/// uninterrupted batch's.
#[test]
fn killed_batch_leaves_whole_outputs_and_a_rerun_finishes() {
    use std::os::unix::process::CommandExt as _;
    let dir = temp_dir("batch-kill");
    let input = dir.join("in");
    scans(&input, 6);
    let reference = dir.join("reference");
    let t = std::time::Instant::now();
    ok(&["batch", "segment", "--input", input.to_str().unwrap()]
        .into_iter()
        .chain(["--out", reference.to_str().unwrap(), "--ext", "pcd"])
        .collect::<Vec<_>>());
    let run_s = t.elapsed().as_secs_f64();
    let out = dir.join("out");
    let mut interrupted = 0;
    for k in 0..6 {
        // After the first, --force reruns: each run has the whole folder to do again, and
        // replaces finished outputs (whole old or whole new).
        let force: &[&str] = if k == 0 { &[] } else { &["--force"] };
        let mut child = Command::new(env!("CARGO_BIN_EXE_marr"))
            .args(["batch", "segment", "--input", input.to_str().unwrap()])
            .args(["--out", out.to_str().unwrap(), "--ext", "pcd"])
            .args(force)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap();
        let wait = run_s * (0.05 + 0.15 * k as f64);
        std::thread::sleep(std::time::Duration::from_secs_f64(wait));
        let running = child.try_wait().unwrap().is_none();
        interrupted += usize::from(running);
        // The whole group, as a terminal's Ctrl-C or a job scheduler's kill would. Only
        // while the batch runs: `try_wait` reaps a finished one, and its number may then
        // name another process group.
        // Spelled `-s KILL -- -PGID`: procps-ng 4.0.2's `kill -9 -PGID` calls kill(-1,
        // SIGKILL), which ends every process of the user (strace shows it; it killed
        // three CI runs here at this test).
        if running {
            let group = format!("-{}", child.id());
            assert!(child.id() > 1, "no process group to kill");
            let _ = Command::new("kill")
                .args(["-s", "KILL", "--", &group])
                .status();
        }
        let _ = child.wait();
        if out.join("batch.json").exists() {
            let rec = record(&out);
            assert!(
                rec["files"].as_array().is_some(),
                "batch.json after a kill: {rec}"
            );
        }
        for e in std::fs::read_dir(&out).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() && !e.file_name().to_string_lossy().starts_with('.') {
                assert!(
                    p.join("report.json").exists() && p.join("labels.png").exists(),
                    "killed after {wait:.2} s: {} is not a whole output",
                    p.display()
                );
            }
        }
    }
    assert!(
        interrupted >= 3,
        "only {interrupted} of 6 kills hit a running batch"
    );
    ok(&["batch", "segment", "--input", input.to_str().unwrap()]
        .into_iter()
        .chain(["--out", out.to_str().unwrap(), "--ext", "pcd"])
        .collect::<Vec<_>>());
    let rec = record(&out);
    assert_eq!(rec["complete"], true);
    assert_eq!(rec["failed"].as_u64(), Some(0), "{rec}");
    for e in std::fs::read_dir(&reference).unwrap().flatten() {
        if !e.path().is_dir() {
            continue;
        }
        let name = e.file_name();
        assert_eq!(
            std::fs::read(e.path().join("labels.png")).unwrap(),
            std::fs::read(out.join(&name).join("labels.png")).unwrap(),
            "{name:?}: labels differ from the uninterrupted batch"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
