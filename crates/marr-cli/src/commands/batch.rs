//! `marr batch`: one per-file command over every file of a folder, in parallel, resumable.
//!
//! Each file is processed by a child `marr` process (this executable), so a file that
//! crashes its run, or runs it out of memory, fails alone and the rest continue. Outputs
//! are named after the input and written by the child's own atomic writers (whole or
//! absent), so an output that exists is a finished one: a rerun skips it. The outcome of
//! every file (ok, failed with the child's message, skipped) is recorded in
//! `OUT/batch.json`, rewritten atomically after every file, so a killed batch leaves a
//! record of what it finished and a rerun does the rest.
//!
//! Parallelism: `--jobs` children at once (default: the cores), each given
//! `cores / jobs` threads (at least one) through `RAYON_NUM_THREADS` unless the caller set
//! it. Many short runs gain most: reading, parsing and writing a file are serial in one
//! run but overlap across runs.

use crate::args::{BatchArgs, BatchCommandArg};
use crate::commands::Exit;
use crate::progress::Progress;
use anyhow::{anyhow, bail, Context, Result};
use serde::Serialize;
use std::ffi::OsString;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

/// Name of the batch record in the output folder.
pub const RECORD: &str = "batch.json";

/// Extensions read by default (every extension marr's readers know).
const DEFAULT_EXTENSIONS: &[&str] = &[
    "ply", "pcd", "obj", "stl", "off", "xyz", "pts", "txt", "xyzn", "xyzrgb", "vtk", "png", "tif",
    "tiff",
];

/// Longest part of a failed run's stderr kept in the record (bytes, the end of it).
const ERROR_TAIL_BYTES: usize = 2000;

/// Where a command's output for one input goes.
#[derive(Debug, Clone, PartialEq)]
enum OutputKind {
    /// A file `OUT/NAME.EXT`, given positionally after the input or with `--out`.
    File { ext: String, flag: bool },
    /// A directory `OUT/NAME` given with `--out`.
    Dir,
    /// The run's `--json` report, captured from stdout into `OUT/NAME.json`.
    Report,
}

/// How `marr batch` runs one command.
#[derive(Debug, Clone)]
struct Spec {
    /// The subcommand's name.
    name: &'static str,
    output: OutputKind,
    /// Whether the subcommand has `--force`.
    has_force: bool,
    /// Exit codes that are results, not failures (`recognize`: 1 = nothing recognised).
    ok_codes: &'static [i32],
}

fn spec(cmd: BatchCommandArg, to: Option<&str>, input_ext: &str) -> Result<Spec> {
    use BatchCommandArg as C;
    let file = |default: &str, flag: bool| OutputKind::File {
        ext: to.unwrap_or(default).trim_start_matches('.').to_string(),
        flag,
    };
    let (name, output, has_force, ok_codes): (_, _, _, &'static [i32]) = match cmd {
        C::Info => ("info", OutputKind::Report, false, &[0]),
        C::Convert => {
            if to.is_none() {
                bail!("marr batch convert needs --to EXT, the output format (ply, pcd, obj, ...)");
            }
            ("convert", file("", false), true, &[0])
        }
        C::Normals => ("normals", file("ply", false), true, &[0]),
        C::Curvature => ("curvature", file("ply", false), true, &[0]),
        C::Downsample => ("downsample", file(input_ext, false), true, &[0]),
        C::Triangulate => ("triangulate", file("ply", true), true, &[0]),
        C::FitSurface => ("fit-surface", file("step", true), true, &[0]),
        C::Segment => ("segment", OutputKind::Dir, true, &[0]),
        C::Ecv => ("ecv", OutputKind::Dir, true, &[0]),
        C::EstimateTau => ("estimate-tau", OutputKind::Report, false, &[0]),
        C::Recognize => ("recognize", OutputKind::Report, true, &[0, 1]),
    };
    if matches!(output, OutputKind::Report) && to.is_some() {
        bail!("marr batch {name} writes JSON reports (NAME.json); --to does not apply");
    }
    Ok(Spec {
        name,
        output,
        has_force,
        ok_codes,
    })
}

/// One file's outcome in `batch.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FileRecord {
    /// Input file name (in the input folder).
    pub input: String,
    /// Output path relative to the output folder (a file or, for segment and ecv, a
    /// directory).
    pub output: String,
    /// `pending` (not run yet, or the batch was stopped), `ok`, `failed` or `skipped`
    /// (its output existed: finished by an earlier run).
    pub status: &'static str,
    /// The run's exit code (absent when it was not run or was killed by a signal).
    pub exit_code: Option<i32>,
    /// Wall-clock seconds of the run.
    pub seconds: Option<f64>,
    /// Why it failed: the end of the run's stderr, or why it could not start.
    pub error: Option<String>,
}

/// The whole record, `OUT/batch.json`.
#[derive(Debug, Clone, Serialize)]
pub struct BatchRecord {
    /// The subcommand run on every file.
    pub command: &'static str,
    /// Arguments given to every run (after the input and output).
    pub args: Vec<String>,
    /// Input folder.
    pub input: String,
    /// Output folder.
    pub out: String,
    /// Runs at once.
    pub jobs: usize,
    /// Threads per run (`RAYON_NUM_THREADS` given to each run; absent when the caller set it).
    pub threads_per_job: Option<usize>,
    /// Files processed successfully by this run.
    pub ok: usize,
    /// Files whose run failed.
    pub failed: usize,
    /// Files skipped because their output existed.
    pub skipped: usize,
    /// Files not run yet.
    pub pending: usize,
    /// Whether every file has been dealt with (false while running and after a kill).
    pub complete: bool,
    /// Wall-clock seconds so far.
    pub seconds: f64,
    /// Every input, by name.
    pub files: Vec<FileRecord>,
}

impl BatchRecord {
    fn recount(&mut self) {
        let count = |s: &str| self.files.iter().filter(|f| f.status == s).count();
        self.ok = count("ok");
        self.failed = count("failed");
        self.skipped = count("skipped");
        self.pending = count("pending");
        self.complete = self.pending == 0;
    }

    fn write(&self, out: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        marr::io::output::write_file(&out.join(RECORD), text.as_bytes(), true)
            .with_context(|| format!("writing {}", out.join(RECORD).display()))
    }
}

/// Whether `name` is an input `marr batch` processes.
fn is_input(name: &str, extensions: &[String]) -> bool {
    if name.starts_with('.') || name == RECORD {
        return false;
    }
    let lower = name.to_ascii_lowercase();
    // `marr scan` writes these label pictures beside every scan it makes.
    if lower.ends_with("_labels.png") || lower.ends_with("_labels_preview.png") {
        return false;
    }
    let Some((_, ext)) = lower.rsplit_once('.') else {
        return false;
    };
    extensions.iter().any(|e| e == ext)
}

/// The inputs of the folder, sorted by name, with the output name of each (the file stem;
/// the whole name with dots as underscores where two inputs share a stem).
fn inputs(dir: &Path, extensions: &[String]) -> Result<Vec<(PathBuf, String)>> {
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("reading the input folder {}", dir.display()))?;
    let mut files = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("reading the input folder {}", dir.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        // Links are followed for inputs (reading through a link is harmless); folders skipped.
        if !e.path().is_file() || !is_input(&name, extensions) {
            continue;
        }
        files.push((e.path(), name));
    }
    files.sort_by(|a, b| a.1.cmp(&b.1));
    let stem = |n: &str| {
        n.rsplit_once('.')
            .map(|(s, _)| s.to_string())
            .unwrap_or_default()
    };
    let named = files
        .iter()
        .map(|(p, n)| {
            let s = stem(n);
            let shared = files.iter().filter(|(_, m)| stem(m) == s).count() > 1;
            let out = if shared { n.replace('.', "_") } else { s };
            (p.clone(), out)
        })
        .collect();
    Ok(named)
}

/// One run to make.
struct Job {
    input: PathBuf,
    /// Where the output goes (file or directory).
    output: PathBuf,
    argv: Vec<OsString>,
    /// Capture stdout into `output` (report commands).
    capture: bool,
    /// Replace an existing captured report (`--force`).
    overwrite: bool,
}

/// The outcome of one run.
struct Outcome {
    index: usize,
    status: &'static str,
    exit_code: Option<i32>,
    seconds: f64,
    error: Option<String>,
}

fn tail(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    let text = text.trim();
    let text = text.strip_prefix("error: ").unwrap_or(text);
    if text.len() <= ERROR_TAIL_BYTES {
        return text.to_string();
    }
    let mut start = text.len() - ERROR_TAIL_BYTES;
    while !text.is_char_boundary(start) {
        start += 1;
    }
    format!("...{}", &text[start..])
}

fn run_job(exe: &Path, job: &Job, spec: &Spec, threads: Option<usize>, index: usize) -> Outcome {
    let t = Instant::now();
    let mut cmd = Command::new(exe);
    cmd.args(&job.argv)
        .stdin(Stdio::null())
        .stdout(if job.capture {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stderr(Stdio::piped());
    if let Some(n) = threads {
        cmd.env("RAYON_NUM_THREADS", n.to_string());
    }
    let fail = |error: String, exit_code: Option<i32>| Outcome {
        index,
        status: "failed",
        exit_code,
        seconds: t.elapsed().as_secs_f64(),
        error: Some(error),
    };
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => return fail(format!("could not start {}: {e}", exe.display()), None),
    };
    // Read stderr on its own thread while stdout is drained here (either pipe filling up
    // would otherwise stall the child).
    let mut stderr_pipe = child.stderr.take();
    let stderr_reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        if let Some(p) = stderr_pipe.as_mut() {
            let _ = p.read_to_end(&mut buf);
        }
        buf
    });
    let mut stdout = Vec::new();
    if let Some(mut p) = child.stdout.take() {
        let _ = p.read_to_end(&mut stdout);
    }
    let status = child.wait();
    let stderr = stderr_reader.join().unwrap_or_default();
    let status = match status {
        Ok(s) => s,
        Err(e) => return fail(format!("waiting for the run: {e}"), None),
    };
    let code = status.code();
    match code {
        Some(c) if spec.ok_codes.contains(&c) => {}
        Some(c) => return fail(tail(&stderr), Some(c)),
        None => {
            return fail(
                format!(
                    "the run was killed by a signal ({status}); {}",
                    tail(&stderr)
                ),
                None,
            )
        }
    }
    if job.capture {
        if let Err(e) = marr::io::output::write_file(&job.output, &stdout, job.overwrite) {
            return fail(format!("writing the report: {e}"), code);
        }
    }
    Outcome {
        index,
        status: "ok",
        exit_code: code,
        seconds: t.elapsed().as_secs_f64(),
        error: None,
    }
}

/// `marr batch` (module docs).
pub fn run(a: &BatchArgs) -> Result<()> {
    let t0 = Instant::now();
    if !a.input.is_dir() {
        bail!(
            "the input folder {} does not exist or is not a folder",
            a.input.display()
        );
    }
    match std::fs::symlink_metadata(&a.out) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => bail!(
            "the output {} exists and is not a folder (or is a link; marr does not write \
             through links)",
            a.out.display()
        ),
        Err(_) => std::fs::create_dir(&a.out).with_context(|| {
            format!(
                "creating the output folder {} (its parent must exist)",
                a.out.display()
            )
        })?,
    }
    let same = match (a.input.canonicalize(), a.out.canonicalize()) {
        (Ok(i), Ok(o)) => i == o,
        _ => false,
    };
    if same {
        bail!(
            "--out must differ from --input ({}): outputs would become inputs",
            a.input.display()
        );
    }
    let jobs_n = match a.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = std::env::var_os("RAYON_NUM_THREADS")
        .is_none()
        .then(|| (cores / jobs_n).max(1));
    let extensions: Vec<String> = if a.ext.is_empty() {
        DEFAULT_EXTENSIONS.iter().map(|s| s.to_string()).collect()
    } else {
        a.ext
            .iter()
            .map(|e| e.trim().trim_start_matches('.').to_ascii_lowercase())
            .collect()
    };
    let files = inputs(&a.input, &extensions)?;
    if files.is_empty() {
        bail!(
            "no input files in {} (extensions {})",
            a.input.display(),
            extensions.join(" ")
        );
    }
    let exe = std::env::current_exe().context("finding the marr executable")?;
    let mut jobs = Vec::new();
    let mut record = BatchRecord {
        command: "",
        args: a
            .args
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect(),
        input: a.input.display().to_string(),
        out: a.out.display().to_string(),
        jobs: jobs_n,
        threads_per_job: threads,
        ok: 0,
        failed: 0,
        skipped: 0,
        pending: 0,
        complete: false,
        seconds: 0.0,
        files: Vec::new(),
    };
    // Index of each pending job's record.
    let mut job_record = Vec::new();
    for (path, name) in &files {
        let input_ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let spec = spec(a.command, a.to.as_deref(), &input_ext)?;
        record.command = spec.name;
        let (output, out_args, capture): (PathBuf, Vec<OsString>, bool) = match &spec.output {
            OutputKind::File { ext, flag } => {
                let o = a.out.join(format!("{name}.{ext}"));
                let args = if *flag {
                    vec!["--out".into(), o.clone().into()]
                } else {
                    vec![o.clone().into()]
                };
                (o, args, false)
            }
            OutputKind::Dir => {
                let o = a.out.join(name);
                (o.clone(), vec!["--out".into(), o.into()], false)
            }
            OutputKind::Report => (
                a.out.join(format!("{name}.json")),
                vec!["--json".into()],
                true,
            ),
        };
        let rel = output
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let input_name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let exists = std::fs::symlink_metadata(&output).is_ok();
        if exists && !a.force {
            record.files.push(FileRecord {
                input: input_name,
                output: rel,
                status: "skipped",
                exit_code: None,
                seconds: None,
                error: None,
            });
            continue;
        }
        let mut argv: Vec<OsString> = vec![spec.name.into(), path.clone().into()];
        argv.extend(out_args);
        if a.force && spec.has_force {
            argv.push("--force".into());
        }
        argv.extend(a.args.iter().cloned());
        job_record.push(record.files.len());
        record.files.push(FileRecord {
            input: input_name,
            output: rel,
            status: "pending",
            exit_code: None,
            seconds: None,
            error: None,
        });
        jobs.push((
            Job {
                input: path.clone(),
                output,
                argv,
                capture,
                overwrite: a.force,
            },
            spec,
        ));
    }
    if record.command.is_empty() {
        record.command = spec(a.command, a.to.as_deref(), "ply")?.name;
    }
    record.recount();
    record.write(&a.out)?;
    let quiet = a.json;
    let progress = Progress::start(
        &format!("batch {}", record.command),
        jobs.len() as u64,
        quiet,
    );
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<Outcome>();
    let write_error = std::thread::scope(|s| -> Result<()> {
        for _ in 0..jobs_n.min(jobs.len()) {
            let tx = tx.clone();
            let (jobs, next, exe) = (&jobs, &next, &exe);
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((job, spec)) = jobs.get(i) else {
                    break;
                };
                if tx.send(run_job(exe, job, spec, threads, i)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        for o in rx {
            let f = &mut record.files[job_record[o.index]];
            f.status = o.status;
            f.exit_code = o.exit_code;
            f.seconds = Some(o.seconds);
            f.error = o.error;
            if f.status == "failed" && !quiet {
                eprintln!(
                    "failed: {}: {}",
                    jobs[o.index].0.input.display(),
                    f.error.as_deref().unwrap_or("")
                );
            }
            record.recount();
            record.seconds = t0.elapsed().as_secs_f64();
            record.write(&a.out)?;
            progress.inc(1);
        }
        Ok(())
    });
    progress.finish();
    write_error?;
    record.recount();
    record.seconds = t0.elapsed().as_secs_f64();
    record.write(&a.out)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&record)?);
    } else {
        outln!(
            "batch {}: {} files: {} ok, {} failed, {} skipped (output existed) in {:.1} s, {} \
             at once; record: {}",
            record.command,
            record.files.len(),
            record.ok,
            record.failed,
            record.skipped,
            record.seconds,
            jobs_n,
            a.out.join(RECORD).display()
        );
    }
    if record.failed > 0 {
        return Err(anyhow!(Exit {
            code: 1,
            message: format!(
                "{} of {} files failed; their messages are in {}",
                record.failed,
                record.files.len(),
                a.out.join(RECORD).display()
            ),
        }));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_leave_out_hidden_files_sidecars_and_other_extensions() {
        let ext: Vec<String> = DEFAULT_EXTENSIONS.iter().map(|s| s.to_string()).collect();
        assert!(is_input("scan.pcd", &ext));
        assert!(is_input("SCAN.PLY", &ext));
        assert!(!is_input(".marr-tmp-1-2-scan.pcd", &ext));
        assert!(!is_input("scan_labels.png", &ext));
        assert!(!is_input("scan_labels_preview.png", &ext));
        assert!(!is_input("notes.md", &ext));
        assert!(!is_input("batch.json", &ext));
        assert!(!is_input("noextension", &ext));
        assert!(is_input("depth.png", &ext));
        assert!(!is_input("depth.png", &["pcd".to_string()]));
    }

    #[test]
    fn shared_stems_get_distinct_output_names() {
        let dir = std::env::temp_dir().join(format!("marr-batch-names-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for n in ["a.ply", "a.pcd", "b.ply", "c.md"] {
            std::fs::write(dir.join(n), b"x").unwrap();
        }
        let ext: Vec<String> = DEFAULT_EXTENSIONS.iter().map(|s| s.to_string()).collect();
        let names: Vec<String> = inputs(&dir, &ext)
            .unwrap()
            .into_iter()
            .map(|x| x.1)
            .collect();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(names, vec!["a_pcd", "a_ply", "b"]);
    }

    #[test]
    fn convert_needs_an_output_format_and_reports_take_none() {
        assert!(spec(BatchCommandArg::Convert, None, "ply").is_err());
        assert!(spec(BatchCommandArg::Info, Some("ply"), "ply").is_err());
        let s = spec(BatchCommandArg::Downsample, None, "pcd").unwrap();
        assert_eq!(
            s.output,
            OutputKind::File {
                ext: "pcd".into(),
                flag: false
            }
        );
        assert_eq!(
            spec(BatchCommandArg::Recognize, None, "pcd")
                .unwrap()
                .ok_codes,
            &[0, 1]
        );
    }
}
