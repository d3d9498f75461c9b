//! `marr view FILE...`: an interactive 3D page of any files marr reads.

use crate::args::ViewArgs;
use anyhow::{bail, Context, Result};
use marr::io;
use marr::pipelines::view::{scene_of_geometries, view_page, ViewInput};
use std::path::Path;

/// Reads the files, writes `OUT/index.html` with its data and assets, prints the path and
/// opens it unless `--no-open` (a missing opener is not an error).
pub fn run(a: &ViewArgs) -> Result<()> {
    if a.budget == 0 {
        bail!("--budget must be at least 1 point");
    }
    // Nothing a user passes in is overwritten without asking: a non-empty folder needs
    // --force (then only the page's own files are replaced, others are kept).
    if !a.force {
        if let Ok(mut entries) = std::fs::read_dir(&a.out) {
            if entries.next().is_some() {
                bail!(
                    "{} exists and is not empty; pass --force to replace the page in it, or name another folder with --out",
                    a.out.display()
                );
            }
        }
    }
    let names = marr::pipelines::view::ViewFiles::names(&["view"]);
    let all: Vec<&str> = std::iter::once("index.html")
        .chain(names.iter().map(String::as_str))
        .collect();
    let set = io::output::OutputDir::begin(&a.out, &all, a.force)?;
    let t = std::time::Instant::now();
    let mut docs = Vec::with_capacity(a.files.len());
    for f in &a.files {
        let doc = super::read_input(f, &a.input, a.json)
            .with_context(|| format!("cannot read {}", f.display()))?;
        docs.push(doc);
    }
    let read_s = t.elapsed().as_secs_f64();
    let labels: Vec<(String, String)> = a
        .files
        .iter()
        .map(|f| {
            let name = f
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| f.display().to_string());
            (name, file_url(f))
        })
        .collect();
    let inputs: Vec<ViewInput<'_>> = docs
        .iter()
        .zip(&labels)
        .map(|(d, (name, href))| ViewInput {
            name,
            href,
            geometry: &d.geometry,
        })
        .collect();
    let title = format!(
        "marr view: {}",
        labels
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let t = std::time::Instant::now();
    let scene = scene_of_geometries(&title, &inputs, a.budget);
    let page = view_page(&scene)?;
    for (name, bytes) in &page.files {
        std::fs::write(set.path(name), bytes)
            .with_context(|| format!("writing {}", set.final_path(name).display()))?;
    }
    let dir = set.commit()?;
    let write_s = t.elapsed().as_secs_f64();
    let index = dir.join("index.html");
    let d = &page.data[0];
    if a.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "page": index.display().to_string(),
                "files": a.files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
                "points_shown": d.shown_points,
                "points_total": d.total_points,
                "non_finite_dropped": d.dropped_non_finite,
                "budget": a.budget,
                "read_seconds": read_s,
                "write_seconds": write_s,
            }))?
        );
    } else {
        eprintln!(
            "{} of {} points shown (display budget {}){}; read in {read_s:.2} s, page written in {write_s:.2} s",
            d.shown_points,
            d.total_points,
            a.budget,
            if d.dropped_non_finite > 0 {
                format!(", {} non-finite points left out", d.dropped_non_finite)
            } else {
                String::new()
            }
        );
        outln!("{}", index.display());
    }
    if !a.no_open {
        open(&index, a.json);
    }
    Ok(())
}

/// Starts `xdg-open` on the page without waiting; says so when there is no opener.
fn open(page: &Path, quiet: bool) {
    match std::process::Command::new("xdg-open")
        .arg(page)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
    {
        Ok(_) => {}
        Err(_) if quiet => {}
        Err(_) => eprintln!(
            "no browser opener (xdg-open) found: open {} yourself",
            page.display()
        ),
    }
}

/// A `file://` URL of `path` (absolute; bytes outside `A-Za-z0-9-._~/` percent-encoded).
pub(crate) fn file_url(path: &Path) -> String {
    let abs = std::fs::canonicalize(path)
        .or_else(|_| std::path::absolute(path))
        .unwrap_or_else(|_| path.to_path_buf());
    let mut url = String::from("file://");
    for b in abs.to_string_lossy().bytes() {
        if b.is_ascii_alphanumeric() || b"-._~/".contains(&b) {
            url.push(b as char);
        } else {
            url.push_str(&format!("%{b:02X}"));
        }
    }
    url
}
