//! The interactive 3D pages (`marr view`, `marr demo`'s report) in headless Chromium
//! (Debian's `chromium`, which `.ci/run` installs): each page loads without a JavaScript or
//! console error, every view draws its first frame (`<html data-rendered>`), and the
//! screenshot is not blank. Without Chromium these tests fail when `MARR_REQUIRE_DATA=1`
//! (as CI sets) and skip with a printed message otherwise.

use marr::geom::{Point3, PointCloud};
use marr::io::{self, Document, Geometry, WriteOptions};
use marr_testkit::{data_path, temp_dir};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::Instant;

/// One Chromium (or `marr demo`) at a time: the machine has 2 cores, and timings need them.
static CHROMIUM: Mutex<()> = Mutex::new(());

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

/// The Chromium binary, or `None` after a loud SKIP (a panic when `MARR_REQUIRE_DATA=1`).
fn chromium() -> Option<PathBuf> {
    for name in ["chromium", "chromium-browser"] {
        if let Ok(out) = Command::new("which").arg(name).output() {
            if out.status.success() {
                let p = String::from_utf8_lossy(&out.stdout).trim().to_string();
                if !p.is_empty() {
                    return Some(PathBuf::from(p));
                }
            }
        }
    }
    if std::env::var("MARR_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!("chromium is not installed (MARR_REQUIRE_DATA=1): apt-get install chromium");
    }
    eprintln!("SKIP: chromium not found (apt-get install chromium); the page was not rendered");
    None
}

/// What headless Chromium made of a page.
struct Rendered {
    /// The DOM after the page ran (`--dump-dom`).
    dom: String,
    /// The screenshot (800 x 600).
    shot: image::RgbImage,
    /// Wall-clock seconds of the `--dump-dom` run (start, load, first frame, exit).
    dump_seconds: f64,
}

impl Rendered {
    /// The value of attribute `name` on the `<html>` element.
    fn root_attr(&self, name: &str) -> Option<String> {
        let start = self.dom.find("<html")?;
        let tag = &self.dom[start..start + self.dom[start..].find('>')?];
        let key = format!("{name}=\"");
        let at = tag.find(&key)? + key.len();
        Some(tag[at..at + tag[at..].find('"')?].to_string())
    }

    /// The text of the `#marr-errors` element.
    fn errors(&self) -> String {
        let Some(at) = self.dom.find("id=\"marr-errors\"") else {
            return String::new();
        };
        let rest = &self.dom[at..];
        let open = rest.find('>').map_or(0, |i| i + 1);
        rest[open..rest.find("</pre>").unwrap_or(open)].to_string()
    }
}

/// Runs Chromium on `page` with a virtual-time budget of 20 s (so timers and frames run
/// to completion, fast-forwarded when idle).
fn run_chromium(chrome: &Path, page: &Path, extra: &[&str], profile: &Path) -> (Output, f64) {
    let mut args = vec!["--virtual-time-budget=20000"];
    args.extend_from_slice(extra);
    run_chromium_plain(chrome, page, &args, profile)
}

/// Runs Chromium on `page` in real time: `--dump-dom` then prints the DOM right after the
/// load event (the viewer draws and finishes its first frame before it).
fn run_chromium_plain(chrome: &Path, page: &Path, extra: &[&str], profile: &Path) -> (Output, f64) {
    let url = format!("file://{}", page.display());
    let t = Instant::now();
    let out = Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--window-size=800,600",
            "--hide-scrollbars",
            "--no-first-run",
            &format!("--user-data-dir={}", profile.display()),
        ])
        .args(extra)
        .arg(&url)
        .output()
        .expect("run chromium");
    (out, t.elapsed().as_secs_f64())
}

/// Loads `page` in headless Chromium twice: once for the DOM, once for a screenshot.
fn render(chrome: &Path, page: &Path) -> Rendered {
    let _one = CHROMIUM.lock().unwrap_or_else(|e| e.into_inner());
    let folder = page
        .parent()
        .and_then(Path::file_name)
        .expect("a page inside a named folder");
    let profile = temp_dir(&format!("viewer-profile-{}", folder.to_string_lossy()));
    let (out, dump_seconds) = run_chromium(chrome, page, &["--dump-dom"], &profile);
    assert!(
        out.status.success(),
        "chromium --dump-dom {}: {}",
        page.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let dom = String::from_utf8_lossy(&out.stdout).into_owned();
    let shot_path = profile.join("shot.png");
    let (out, _) = run_chromium(
        chrome,
        page,
        &[&format!("--screenshot={}", shot_path.display())],
        &profile,
    );
    assert!(
        out.status.success() && shot_path.exists(),
        "chromium --screenshot {}: {}",
        page.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let shot = image::open(&shot_path).expect("screenshot PNG").into_rgb8();
    let _ = std::fs::remove_dir_all(&profile);
    Rendered {
        dom,
        shot,
        dump_seconds,
    }
}

/// Pixel statistics of a screenshot: the standard deviation of the luminance (0-255) and
/// the share of strongly coloured pixels (max - min channel > 40: points and meshes in
/// label, Turbo or view colours; the page's greys, white and black text are not).
fn pixel_stats(img: &image::RgbImage) -> (f64, f64) {
    let n = (img.width() * img.height()) as f64;
    let (mut sum, mut sum_sq, mut coloured) = (0.0, 0.0, 0usize);
    for p in img.pixels() {
        let [r, g, b] = p.0;
        let y = 0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64;
        sum += y;
        sum_sq += y * y;
        if r.max(g).max(b) - r.min(g).min(b) > 40 {
            coloured += 1;
        }
    }
    let mean = sum / n;
    (
        (sum_sq / n - mean * mean).max(0.0).sqrt(),
        coloured as f64 / n,
    )
}

/// Asserts the page ran cleanly, drew `views` views and shows something.
fn assert_renders(r: &Rendered, page: &Path, views: usize) {
    assert_eq!(
        r.root_attr("data-errors"),
        None,
        "{}: JavaScript errors: {}",
        page.display(),
        r.errors()
    );
    assert_eq!(
        r.root_attr("data-rendered").as_deref(),
        Some(views.to_string().as_str()),
        "{}: every view draws its first frame (errors: {})",
        page.display(),
        r.errors()
    );
    let (sd, coloured) = pixel_stats(&r.shot);
    // Measured on the pages of these tests: luminance sd 20-60, coloured share 4-30 %; a
    // blank canvas (the negative control below) has no coloured pixel.
    assert!(
        sd > 8.0 && coloured > 0.01,
        "{}: screenshot looks blank: luminance sd {sd:.1} (want > 8), coloured share {:.2} % (want > 1 %)",
        page.display(),
        100.0 * coloured
    );
}

/// A labelled cloud: a sphere (label 1) over a plane (label 2), with NaN points.
fn labelled_cloud(n: usize) -> PointCloud {
    let mut points = Vec::with_capacity(n);
    let mut labels = Vec::with_capacity(n);
    let side = (n as f64 / 2.0).sqrt() as usize;
    for i in 0..n {
        if i % 2 == 0 {
            // Fibonacci sphere of radius 0.3 m centred 0.4 m above the plane.
            let k = i / 2;
            let m = n / 2;
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / m as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = k as f64 * 2.399_963_229_728_653;
            points.push(Point3::new(
                0.3 * r * phi.cos(),
                0.3 * r * phi.sin(),
                0.4 + 0.3 * z,
            ));
            labels.push(1);
        } else {
            let k = i / 2;
            let (u, v) = ((k % side) as f64, (k / side) as f64);
            points.push(Point3::new(
                -0.5 + u / side as f64,
                -0.5 + v / side as f64,
                0.0,
            ));
            labels.push(2);
        }
    }
    for p in points.iter_mut().step_by(97) {
        p.x = f64::NAN;
    }
    PointCloud {
        points,
        labels: Some(labels),
        ..Default::default()
    }
}

fn write_cloud(cloud: &PointCloud, path: &Path) {
    io::write_path(
        &Document::new(Geometry::Cloud(cloud.clone())),
        path,
        &WriteOptions::default(),
    )
    .expect("write the cloud");
}

#[test]
fn view_of_a_generated_cloud_renders_without_errors() {
    let dir = temp_dir("viewer-generated");
    let ply = dir.join("spheres.ply");
    write_cloud(&labelled_cloud(20_000), &ply);
    let out = dir.join("page");
    let v: serde_json::Value = serde_json::from_str(&ok(&[
        "view",
        s(&ply),
        "--out",
        s(&out),
        "--no-open",
        "--json",
    ]))
    .unwrap();
    let nan = 20_000usize.div_ceil(97);
    assert_eq!(v["points_total"], 20_000 - nan, "NaN points are left out");
    assert_eq!(v["non_finite_dropped"], nan);
    assert_eq!(
        v["points_shown"],
        20_000 - nan,
        "under the budget: all shown"
    );
    for f in [
        "index.html",
        "view.js",
        "three-viewer.js",
        "marr-viewer.js",
        "three-LICENSE.txt",
    ] {
        assert!(out.join(f).is_file(), "{f} in the page folder");
    }
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(
        html.contains("display budget 250000 points"),
        "the budget is stated"
    );
    let data = std::fs::read_to_string(out.join("view.js")).unwrap();
    assert!(data.contains("spheres.ply"), "the full file is linked");
    assert!(
        data.contains("\"name\":\"label\""),
        "colour by label offered"
    );
    let Some(chrome) = chromium() else { return };
    let r = render(&chrome, &out.join("index.html"));
    assert_renders(&r, &out.join("index.html"), 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_broken_page_is_caught_by_the_checks() {
    // Negative control: the same checks flag a page whose data file is missing and one
    // whose three.js bundle is missing, and a blank picture fails the pixel statistics.
    let blank = image::RgbImage::from_pixel(800, 600, image::Rgb([244, 244, 244]));
    let (sd, coloured) = pixel_stats(&blank);
    assert!(
        sd < 1.0 && coloured == 0.0,
        "blank: sd {sd}, coloured {coloured}"
    );
    let dir = temp_dir("viewer-broken");
    let ply = dir.join("c.ply");
    write_cloud(&labelled_cloud(2_000), &ply);
    let out = dir.join("page");
    ok(&["view", s(&ply), "--out", s(&out), "--no-open"]);
    let Some(chrome) = chromium() else { return };
    std::fs::remove_file(out.join("view.js")).unwrap();
    let r = render(&chrome, &out.join("index.html"));
    assert!(
        r.root_attr("data-errors").is_some() && r.errors().contains("view.js"),
        "a missing data file is reported: {}",
        r.errors()
    );
    assert_eq!(r.root_attr("data-rendered"), None, "nothing was drawn");
    std::fs::remove_file(out.join("three-viewer.js")).unwrap();
    let r = render(&chrome, &out.join("index.html"));
    assert!(
        r.errors().contains("three-viewer.js"),
        "a missing bundle is reported: {}",
        r.errors()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn view_of_real_files_a_scan_and_a_cad_mesh_renders() {
    let (Some(bun), Some(stl)) = (
        data_path("pcl-test/bun0.pcd"),
        data_path("trimesh-cad-parts/featuretype.STL"),
    ) else {
        return;
    };
    let dir = temp_dir("viewer-real");
    let out = dir.join("page");
    let v: serde_json::Value = serde_json::from_str(&ok(&[
        "view",
        s(&bun),
        "--out",
        s(&out),
        "--no-open",
        "--json",
    ]))
    .unwrap();
    assert_eq!(v["points_total"], 397, "bun0.pcd holds 397 points");
    let mesh = dir.join("mesh");
    ok(&["view", s(&stl), "--out", s(&mesh), "--no-open"]);
    let data = std::fs::read_to_string(mesh.join("view.js")).unwrap();
    assert!(
        data.contains("\"kind\":\"triangles\""),
        "an STL is shown as a mesh"
    );
    let Some(chrome) = chromium() else { return };
    for page in [out.join("index.html"), mesh.join("index.html")] {
        let r = render(&chrome, &page);
        if page.starts_with(&mesh) {
            // A shaded grey mesh has few saturated pixels: check it is drawn at all.
            assert_eq!(r.root_attr("data-errors"), None, "{}", r.errors());
            assert_eq!(r.root_attr("data-rendered").as_deref(), Some("1"));
            let (sd, _) = pixel_stats(&r.shot);
            assert!(sd > 8.0, "mesh screenshot luminance sd {sd:.1} (want > 8)");
        } else {
            assert_renders(&r, &page, 1);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn view_refuses_a_non_empty_folder_and_unreadable_files() {
    let dir = temp_dir("viewer-refuse");
    let ply = dir.join("c.ply");
    write_cloud(&labelled_cloud(100), &ply);
    let out = dir.join("page");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let r = marr(&["view", s(&ply), "--out", s(&out), "--no-open"]);
    assert!(!r.status.success(), "a non-empty folder needs --force");
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("not empty") && err.contains("--force"),
        "{err}"
    );
    assert!(!out.join("index.html").exists());
    ok(&["view", s(&ply), "--out", s(&out), "--no-open", "--force"]);
    assert!(out.join("index.html").exists());
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine",
        "other files are kept"
    );
    let missing = dir.join("missing.ply");
    let r = marr(&[
        "view",
        s(&missing),
        "--out",
        s(&dir.join("p2")),
        "--no-open",
    ]);
    assert_eq!(r.status.code(), Some(2), "unreadable input: exit 2");
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("missing.ply") && !err.contains("panicked"),
        "{err}"
    );
    let junk = dir.join("junk.ply");
    std::fs::write(&junk, "not a ply file").unwrap();
    let r = marr(&["view", s(&junk), "--out", s(&dir.join("p3")), "--no-open"]);
    assert_eq!(r.status.code(), Some(2), "unparsable input: exit 2");
    assert!(!dir.join("p3").exists(), "no page for a failed read");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The target: the page of a 1M-point cloud opens in < 2 s in headless Chromium.
/// This prints the measured times (a benchmark, not an assertion on speed) and checks the
/// page renders with the default budget of 250,000 points.
#[test]
fn view_of_a_million_points_renders_within_the_budget_and_is_timed() {
    let dir = temp_dir("viewer-1m");
    let ply = dir.join("million.ply");
    write_cloud(&labelled_cloud(1_000_000), &ply);
    let out = dir.join("page");
    let t = Instant::now();
    let v: serde_json::Value = serde_json::from_str(&ok(&[
        "view",
        s(&ply),
        "--out",
        s(&out),
        "--no-open",
        "--json",
    ]))
    .unwrap();
    let marr_s = t.elapsed().as_secs_f64();
    assert_eq!(
        v["points_shown"], 250_000,
        "decimated to the default budget"
    );
    let Some(chrome) = chromium() else { return };
    // Baseline: Chromium on an empty page with the same flags.
    let empty = dir.join("empty.html");
    std::fs::write(&empty, "<!DOCTYPE html><html><body></body></html>").unwrap();
    let profile = temp_dir("viewer-1m-profile");
    let page = out.join("index.html");
    let r = render(&chrome, &page);
    assert_renders(&r, &page, 1);
    // Real time (no virtual clock): Chromium's start to the DOM after the load event, for
    // the page and for an empty page; the viewer's first frame is drawn before the load.
    let (page_s, base_s, dom) = {
        let _one = CHROMIUM.lock().unwrap_or_else(|e| e.into_inner());
        let (_, base_s) = run_chromium_plain(&chrome, &empty, &["--dump-dom"], &profile);
        let (out, page_s) = run_chromium_plain(&chrome, &page, &["--dump-dom"], &profile);
        (
            page_s,
            base_s,
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    };
    let plain = Rendered {
        dom,
        shot: image::RgbImage::new(1, 1),
        dump_seconds: page_s,
    };
    assert_eq!(
        plain.root_attr("data-rendered").as_deref(),
        Some("1"),
        "first frame drawn before the load event (errors: {})",
        plain.errors()
    );
    let data_mb = std::fs::metadata(out.join("view.js")).unwrap().len() as f64 / 1e6;
    println!(
        "BENCH viewer 1M points (250,000 shown): marr view {marr_s:.2} s (read + page); data file \
         {data_mb:.1} MB; headless Chromium start to loaded DOM {page_s:.2} s, empty page \
         {base_s:.2} s: the page costs {:.2} s over Chromium's start; first frame drawn \
         {} ms after navigation start (page clock); virtual-time run {:.2} s",
        page_s - base_s,
        plain.root_attr("data-render-ms").unwrap_or_default(),
        r.dump_seconds
    );
    let _ = std::fs::remove_dir_all(&profile);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_report_shows_its_3d_views_and_links_pictures_to_full_size() {
    let dir = temp_dir("viewer-demo");
    let out = dir.join("demo");
    {
        // The demo's work would disturb the 1M-point page's timing: not at the same time.
        let _one = CHROMIUM.lock().unwrap_or_else(|e| e.into_inner());
        ok(&["demo", "--out", s(&out)]);
    }
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    for id in [
        "scene-labels",
        "curvature",
        "clutter-segments",
        "registration",
    ] {
        assert!(
            html.contains(&format!("data-scene=\"{id}\""))
                && out.join(format!("{id}.js")).is_file(),
            "view {id} in the report"
        );
    }
    assert!(
        html.contains("<a href=\"depth.png\"><img src=\"depth.png\""),
        "pictures link to full size"
    );
    assert!(html.contains("display budget 150000 points"));
    let data = std::fs::read_to_string(out.join("registration.js")).unwrap();
    for name in [
        "\"name\":\"view\"",
        "\"name\":\"error\"",
        "\"kind\":\"lines\"",
    ] {
        assert!(data.contains(name), "registration view has {name}");
    }
    let data = std::fs::read_to_string(out.join("curvature.js")).unwrap();
    assert!(data.contains("\"name\":\"curvature\""));
    let Some(chrome) = chromium() else { return };
    let page = out.join("index.html");
    let r = render(&chrome, &page);
    assert_renders(&r, &page, 4);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn recognize_out_page_shows_the_query_and_the_posed_model() {
    let dir = temp_dir("viewer-recognize");
    let db = dir.join("r.sqlite");
    ok(&["db", "add", "l-bracket", "--views", "40", "--db", s(&db)]);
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
    let out = dir.join("rec");
    let text = ok(&["recognize", s(&q), "--db", s(&db), "--out", s(&out)]);
    assert!(text.contains("index.html"), "the page is named: {text}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("l-bracket, score"), "the answer is stated");
    assert!(
        html.contains("<a href=\"recognized.png\"><img src=\"recognized.png\""),
        "the picture links to full size"
    );
    let data = std::fs::read_to_string(out.join("view.js")).unwrap();
    for name in [
        "\"name\":\"query\"",
        "l-bracket at its pose",
        "\"kind\":\"triangles\"",
        "\"name\":\"distance to the model\"",
    ] {
        assert!(data.contains(name), "the view has {name}");
    }
    let Some(chrome) = chromium() else { return };
    let page = out.join("index.html");
    let r = render(&chrome, &page);
    assert_renders(&r, &page, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ecv_page_shows_the_levels_of_a_redwood_frame() {
    let (Some(depth), Some(cam)) = (
        data_path("open3d-testdata/RGBD/depth/00000.png"),
        data_path("open3d-testdata/camera_primesense.json"),
    ) else {
        return;
    };
    let dir = temp_dir("viewer-ecv");
    let out = dir.join("ecv");
    ok(&["ecv", s(&depth), "--intrinsics", s(&cam), "--out", s(&out)]);
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    for f in ["texlets.png", "surfaces.png", "edges.png"] {
        assert!(
            html.contains(&format!("<a href=\"{f}\"><img src=\"{f}\"")),
            "{f} links to full size"
        );
    }
    assert!(html.contains("surfaces</th>"), "the counts are stated");
    let data = std::fs::read_to_string(out.join("view.js")).unwrap();
    for name in ["texlets.ply", "surflings.ply", "edges.ply"] {
        assert!(data.contains(name), "layer {name}");
    }
    let Some(chrome) = chromium() else { return };
    let page = out.join("index.html");
    let r = render(&chrome, &page);
    assert_eq!(r.root_attr("data-errors"), None, "{}", r.errors());
    assert_eq!(r.root_attr("data-rendered").as_deref(), Some("1"));
    // About 3,500 sparse texlets and edge points: measured luminance sd 47-49 and a
    // coloured share of 0.7 % (a blank canvas: sd < 1, no coloured pixel).
    let (sd, coloured) = pixel_stats(&r.shot);
    assert!(
        sd > 8.0 && coloured > 0.003,
        "screenshot looks blank: sd {sd:.1}, coloured {:.2} %",
        100.0 * coloured
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The scene JSON of a page's `view.js` (`window.MARR_SCENES[id] = {...};`).
fn scene_json(dir: &Path) -> serde_json::Value {
    let script = std::fs::read_to_string(dir.join("view.js")).expect("view.js");
    let start = script.find("] = ").expect("a scene assignment") + 4;
    let end = script.rfind(';').expect("a closing semicolon");
    serde_json::from_str(&script[start..end]).expect("the scene is JSON")
}

/// The layer named `name` of a scene.
fn layer<'a>(scene: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    scene["layers"]
        .as_array()
        .expect("layers")
        .iter()
        .find(|l| l["name"] == name)
        .unwrap_or_else(|| {
            let names: Vec<&serde_json::Value> = scene["layers"]
                .as_array()
                .expect("layers")
                .iter()
                .map(|l| &l["name"])
                .collect();
            panic!("no layer {name} in {names:?}")
        })
}

/// The colouring named `name` of a layer.
fn coloring<'a>(layer: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    layer["colorings"]
        .as_array()
        .expect("colorings")
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("layer {} has no colouring {name}", layer["name"]))
}

/// The legend names of a colouring.
fn legend_names(c: &serde_json::Value) -> Vec<String> {
    c["legend"]["entries"]
        .as_array()
        .map(|e| {
            e.iter()
                .map(|x| x[3].as_str().unwrap_or_default().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// The files of a page folder, sorted.
fn folder_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("the page folder")
        .map(|e| {
            e.expect("a folder entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    v.sort();
    v
}

/// Every file of the folder is linked from its page (by name, or as a picture), and the
/// page loads the viewer's scripts and its data from the folder.
fn assert_links_every_file(dir: &Path) {
    let html = std::fs::read_to_string(dir.join("index.html")).expect("index.html");
    for f in folder_files(dir) {
        if f == "index.html" {
            continue;
        }
        let linked =
            html.contains(&format!("href=\"{f}\"")) || html.contains(&format!("src=\"{f}\""));
        assert!(linked, "{}: {f} is not linked from the page", dir.display());
    }
}

#[test]
fn segment_page_shows_a_redwood_frame_by_segment_with_surfaces_and_curves() {
    let (Some(depth), Some(cam), Some(milk)) = (
        data_path("open3d-testdata/RGBD/depth/00000.png"),
        data_path("open3d-testdata/camera_primesense.json"),
        data_path("pcl-test/milk.pcd"),
    ) else {
        return;
    };
    let dir = temp_dir("viewer-segment");
    let out = dir.join("seg");
    let text = {
        // Segmenting a 640 x 480 frame would disturb the 1M-point page's timing.
        let _one = CHROMIUM.lock().unwrap_or_else(|e| e.into_inner());
        ok(&[
            "segment",
            s(&depth),
            "--intrinsics",
            s(&cam),
            "--depth-preset",
            "redwood",
            "--tau",
            "0.004",
            "--out",
            s(&out),
        ])
    };
    assert!(text.contains("index.html"), "the page is named: {text}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    for f in ["overlay.png", "labels_preview.png"] {
        assert!(
            html.contains(&format!("<a href=\"{f}\"><img src=\"{f}\"")),
            "{f} links to full size"
        );
    }
    assert!(html.contains("tau used</th><td>4.000 mm"), "tau is stated");
    let surfaces = report["surfaces"].as_array().unwrap();
    let planes = surfaces.iter().filter(|s| s["kind"] == "plane").count();
    assert!(planes > 0, "the floor at least is a plane");
    assert!(
        html.contains(&format!("surfaces</th><td>{} (", surfaces.len()))
            && html.contains(&format!("{planes} plane")),
        "the surfaces are counted by kind ({planes} planes)"
    );
    assert!(
        html.contains("display budget 250000 points"),
        "the budget is stated"
    );
    assert_links_every_file(&out);
    // Every file of the set is in report.json's outputs, the page's among them.
    let outputs = report["outputs"].as_array().unwrap();
    assert_eq!(outputs.len(), folder_files(&out).len(), "{outputs:?}");
    let scene = scene_json(&out);
    assert_eq!(scene["frame"], "optical", "as the sensor saw it");
    let points = layer(&scene, "range image points");
    assert_eq!(
        points["colorings"][0]["name"], "segment",
        "by segment first"
    );
    let legend = legend_names(coloring(points, "segment"));
    let first = surfaces[0]["label"].as_u64().unwrap();
    let kind = surfaces[0]["kind"].as_str().unwrap();
    assert!(
        legend.contains(&format!("{first} {kind}")),
        "the legend names label {first} a {kind}: {legend:?}"
    );
    assert_eq!(
        points["total"].as_u64(),
        report["valid_pixels"].as_u64(),
        "every valid pixel is a point"
    );
    assert!(
        points["shown"].as_u64().unwrap() <= 250_000,
        "decimated to the budget"
    );
    let brep = layer(&scene, "B-rep surfaces (fitted, over their pixels)");
    assert_eq!(brep["kind"], "triangles");
    assert!(brep["shown"].as_u64().unwrap() > 1000, "{}", brep["shown"]);
    assert_eq!(brep["visible"], false, "toggled on by the user");
    assert_eq!(layer(&scene, "B-rep curves")["kind"], "lines");
    // An unorganised cloud gets its page too.
    let cloud_out = dir.join("milk");
    ok(&["segment", s(&milk), "--out", s(&cloud_out)]);
    let cscene = scene_json(&cloud_out);
    let cpoints = layer(&cscene, "segmented points");
    assert!(legend_names(coloring(cpoints, "segment"))
        .iter()
        .any(|n| n.ends_with(" plane")));
    assert_links_every_file(&cloud_out);
    let Some(chrome) = chromium() else { return };
    for page in [out.join("index.html"), cloud_out.join("index.html")] {
        let r = render(&chrome, &page);
        assert_renders(&r, &page, 1);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The uniform `view` colour of a layer.
fn view_colour(layer: &serde_json::Value) -> serde_json::Value {
    coloring(layer, "view")["uniform"].clone()
}

#[test]
fn register_report_shows_source_before_and_after_and_target() {
    let Some(d) = data_path("stanford-bunny/data") else {
        return;
    };
    let dir = temp_dir("viewer-register");
    let (a, b) = (d.join("bun045.ply"), d.join("bun000.ply"));
    let out = dir.join("reg");
    let text = ok(&[
        "register",
        s(&a),
        s(&b),
        "--init",
        s(&d.join("bun.conf")),
        "--report",
        s(&out),
    ]);
    assert!(text.contains("index.html"), "the page is named: {text}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    for fact in [
        "stop reason</th><td>converged",
        "RMSE</th><td>",
        "fitness (inlier fraction)</th>",
        "target_from_source</th><td class=\"rows\">[",
        "verdict</th><td>no failure",
    ] {
        assert!(html.contains(fact), "fact {fact} on the page");
    }
    let pose: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("pose.json")).unwrap()).unwrap();
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["stop_reason"], "converged");
    assert_eq!(
        pose["target_from_source"], summary["target_from_source"],
        "pose.json holds the pose found"
    );
    let scene = scene_json(&out);
    let target = layer(&scene, "target bun000.ply");
    let before = layer(&scene, "source bun045.ply before (initial pose)");
    let after = layer(&scene, "source bun045.ply after (found pose)");
    let error = coloring(after, "error");
    assert_eq!(
        error["legend"]["unit"], "m",
        "the source after by error, in metres"
    );
    let colours = [view_colour(target), view_colour(before), view_colour(after)];
    assert!(
        colours[0] != colours[1] && colours[1] != colours[2] && colours[0] != colours[2],
        "three colours: {colours:?}"
    );
    // bun045's points (40,097) are all shown under the budget, before and after.
    assert_eq!(before["total"], after["total"]);
    let links = scene["links"].as_array().unwrap();
    assert!(
        links.iter().any(
            |l| l["text"] == "bun045.ply" && l["href"].as_str().unwrap().starts_with("file://")
        ),
        "the inputs are linked: {links:?}"
    );
    assert_links_every_file(&out);
    // An existing report is refused before any work without --force, and kept.
    let before_html = std::fs::read(out.join("index.html")).unwrap();
    let r = marr(&["register", s(&a), s(&b), "--report", s(&out)]);
    assert!(!r.status.success(), "an existing report needs --force");
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("refusing to overwrite"), "{err}");
    assert_eq!(std::fs::read(out.join("index.html")).unwrap(), before_html);
    // A registration that must not be used still gets its page, which says so.
    let far = dir.join("far.json");
    std::fs::write(&far, "[[1,0,0,5],[0,1,0,0],[0,0,1,0],[0,0,0,1]]").unwrap();
    let failed = dir.join("failed");
    let r = marr(&[
        "register",
        s(&a),
        s(&b),
        "--init",
        s(&far),
        "--report",
        s(&failed),
    ]);
    assert!(!r.status.success(), "a failed registration exits non-zero");
    let html = std::fs::read_to_string(failed.join("index.html")).unwrap();
    assert!(
        html.contains("verdict</th><td>FAILED") && html.contains("must not be used"),
        "the verdict is on the page"
    );
    // --global writes its page too, replacing the old one with --force.
    let v: serde_json::Value = serde_json::from_str(&ok(&[
        "register",
        s(&a),
        s(&b),
        "--global",
        "--report",
        s(&out),
        "--force",
        "--json",
    ]))
    .unwrap();
    assert_eq!(v["found"], true, "{v}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(
        html.contains("global alignment</th><td>found"),
        "the global facts"
    );
    assert!(html.contains("initial pose</th><td>identity"));
    let Some(chrome) = chromium() else { return };
    let page = out.join("index.html");
    let r = render(&chrome, &page);
    assert_renders(&r, &page, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn merge_report_shows_each_view_at_its_pose_and_the_model() {
    let Some(d) = data_path("stanford-bunny/data") else {
        return;
    };
    let dir = temp_dir("viewer-merge");
    let views = ["bun000.ply", "bun045.ply", "bun090.ply"];
    let paths: Vec<PathBuf> = views.iter().map(|v| d.join(v)).collect();
    let model = dir.join("merged.ply");
    let out = dir.join("page");
    let conf = d.join("bun.conf");
    let mut args: Vec<&str> = vec!["merge"];
    args.extend(paths.iter().map(|p| s(p)));
    args.extend(["--poses", s(&conf), "--out", s(&model), "--report", s(&out)]);
    let text = ok(&args);
    assert!(text.contains("index.html"), "the page is named: {text}");
    assert!(
        model.exists(),
        "the model is still written where --out says"
    );
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(
        html.contains("<a href=\"views.png\"><img src=\"views.png\""),
        "the views picture links to full size"
    );
    for v in views {
        assert!(html.contains(&format!("<th>{v}</th>")), "facts of {v}");
    }
    assert!(
        html.contains("world_from_view of every view"),
        "the poses are named"
    );
    let poses: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("poses.json")).unwrap()).unwrap();
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(model.with_extension("poses.json")).unwrap())
            .unwrap();
    assert_eq!(poses, written, "the page's poses are the merge's");
    let scene = scene_json(&out);
    let mut colours: Vec<String> = views
        .iter()
        .map(|v| view_colour(layer(&scene, &format!("{v} at its pose"))).to_string())
        .collect();
    colours.sort();
    colours.dedup();
    assert_eq!(colours.len(), 3, "one colour per view");
    let model_layer = scene["layers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["name"].as_str().unwrap().starts_with("merged model ("))
        .expect("the merged model is a layer");
    assert_eq!(
        legend_names(coloring(model_layer, "view")),
        views,
        "the model by view, the views named"
    );
    assert_links_every_file(&out);
    let Some(chrome) = chromium() else { return };
    let page = out.join("index.html");
    let r = render(&chrome, &page);
    assert_renders(&r, &page, 1);
    let _ = std::fs::remove_dir_all(&dir);
}
