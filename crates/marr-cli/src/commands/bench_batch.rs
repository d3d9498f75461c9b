//! `marr bench batch`: `marr batch` against a serial loop of the same single runs.
//!
//! The scans are simulated (`marr scan` of the built-in parts from several sides, 320 x 240,
//! ABW noise, fixed seeds) into a temporary folder; then, for `normals` and `segment`, the
//! serial loop runs `marr CMD FILE OUT` once per file, one after the other, each run with
//! every core (what a shell `for` loop does), and `marr batch CMD` runs the same files with
//! its defaults. Both time the whole command lines, process starts included; the outputs
//! must be byte-identical.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

const PARTS: [&str; 10] = [
    "block",
    "block-holes",
    "block-pocket",
    "block-round-pocket",
    "stepped-shaft",
    "cylinder",
    "cone",
    "frustum",
    "sphere",
    "torus",
];

fn marr_run(exe: &Path, args: &[&std::ffi::OsStr]) -> Result<()> {
    let out = Command::new(exe)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .context("running marr")?;
    if !out.status.success() {
        bail!(
            "marr {:?} failed: {}",
            args,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

/// `v` without its timings (keys `seconds` or ending in `_s`), which differ run to run.
fn without_timings(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| k != "seconds" && !k.ends_with("_s"));
            m.values_mut().for_each(without_timings);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(without_timings),
        _ => {}
    }
}

/// Every regular file under `dir` (recursively), as relative paths with their bytes (JSON
/// without its timings and with `dir` cut from the paths it names), sorted; `batch.json`
/// left out.
fn contents(dir: &Path) -> Result<Vec<(PathBuf, Vec<u8>)>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d)? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n != "batch.json") {
                let rel = p.strip_prefix(dir)?.to_path_buf();
                let mut bytes = std::fs::read(&p)?;
                if p.extension().is_some_and(|e| e == "json") {
                    if let Ok(mut v) = serde_json::from_slice::<serde_json::Value>(&bytes) {
                        without_timings(&mut v);
                        // Paths of the outputs name the folder they were written to.
                        let root = dir.display().to_string();
                        bytes = serde_json::to_string(&v)?.replace(&root, "").into_bytes();
                    }
                }
                out.push((rel, bytes));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// `marr bench batch` (module docs).
pub fn run(files: usize, json: bool) -> Result<()> {
    if files == 0 {
        bail!("--files must be positive");
    }
    let exe = std::env::current_exe()?;
    let dir = std::env::temp_dir().join(format!("marr-bench-batch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let input = dir.join("scans");
    std::fs::create_dir_all(&input)?;
    if !json {
        eprintln!(
            "simulating {files} scans (320 x 240) -> {}",
            input.display()
        );
    }
    for i in 0..files {
        let part = PARTS[i % PARTS.len()];
        let out = input.join(format!("{part}_{i:03}.pcd"));
        let pose = format!("{},{},0.16", (i * 37) % 360, 20 + i % 50);
        let seed = i.to_string();
        marr_run(
            &exe,
            &[
                "scan".as_ref(),
                part.as_ref(),
                "--pose".as_ref(),
                pose.as_ref(),
                "--size".as_ref(),
                "320x240".as_ref(),
                "--noise".as_ref(),
                "abw".as_ref(),
                "--seed".as_ref(),
                seed.as_ref(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
        )?;
    }
    let mut scans: Vec<PathBuf> = std::fs::read_dir(&input)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "pcd"))
        .collect();
    scans.sort();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut rows = Vec::new();
    for cmd in ["normals", "segment"] {
        let serial = dir.join(format!("serial-{cmd}"));
        std::fs::create_dir_all(&serial)?;
        let t = Instant::now();
        for f in &scans {
            let stem = f.file_stem().unwrap_or_default().to_string_lossy();
            if cmd == "normals" {
                let o = serial.join(format!("{stem}.ply"));
                marr_run(&exe, &[cmd.as_ref(), f.as_os_str(), o.as_os_str()])?;
            } else {
                let o = serial.join(stem.as_ref());
                marr_run(
                    &exe,
                    &[cmd.as_ref(), f.as_os_str(), "--out".as_ref(), o.as_os_str()],
                )?;
            }
        }
        let serial_s = t.elapsed().as_secs_f64();
        let batch = dir.join(format!("batch-{cmd}"));
        let t = Instant::now();
        marr_run(
            &exe,
            &[
                "batch".as_ref(),
                cmd.as_ref(),
                "--input".as_ref(),
                input.as_os_str(),
                "--out".as_ref(),
                batch.as_os_str(),
                "--ext".as_ref(),
                "pcd".as_ref(),
            ],
        )?;
        let batch_s = t.elapsed().as_secs_f64();
        let same = contents(&serial)? == contents(&batch)?;
        if !json {
            eprintln!(
                "{cmd}: serial loop {serial_s:.2} s, marr batch {batch_s:.2} s, {:.2}x{}",
                serial_s / batch_s,
                if same { "" } else { " (OUTPUTS DIFFER)" }
            );
        }
        rows.push(serde_json::json!({
            "command": cmd,
            "files": scans.len(),
            "serial_seconds": serial_s,
            "batch_seconds": batch_s,
            "speedup": serial_s / batch_s,
            "identical_outputs": same,
        }));
    }
    let report = serde_json::json!({
        "bench": "batch",
        "cores": cores,
        "rows": rows,
        "note": "wall clock of whole command lines (process starts included), shared machine",
    });
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        outln!("bench batch: {} scans, {cores} cores", scans.len());
        outln!("  command    serial loop s   marr batch s   speedup   identical");
        for r in &rows {
            outln!(
                "  {:<10} {:>13.2} {:>14.2} {:>8.2}x   {}",
                r["command"].as_str().unwrap_or(""),
                r["serial_seconds"].as_f64().unwrap_or(f64::NAN),
                r["batch_seconds"].as_f64().unwrap_or(f64::NAN),
                r["speedup"].as_f64().unwrap_or(f64::NAN),
                r["identical_outputs"]
            );
        }
    }
    Ok(())
}
