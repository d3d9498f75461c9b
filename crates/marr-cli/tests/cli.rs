//! End-to-end tests of the `marr` binary, run as a user would run it.

use marr_testkit::{data_path, temp_dir};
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

fn fails(args: &[&str]) -> String {
    let out = marr(args);
    assert!(!out.status.success(), "marr {args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!err.contains("panicked"), "marr {args:?} panicked: {err}");
    err
}

fn json(args: &[&str]) -> serde_json::Value {
    serde_json::from_str(&ok(args)).expect("valid JSON")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Checks the coloured preview beside a 16-bit label PNG: same size, each pixel the label
/// palette's colour of its label (0 black, every other label not black), distinct labels in
/// distinct colours. Returns the number of distinct non-zero labels.
fn assert_label_preview(labels_png: &Path) -> usize {
    let preview_png = marr::render::preview_path(labels_png);
    let labels = image::open(labels_png)
        .unwrap_or_else(|e| panic!("{}: {e}", labels_png.display()))
        .into_luma16();
    let preview = image::open(&preview_png)
        .unwrap_or_else(|e| {
            panic!(
                "{} beside {}: {e}",
                preview_png.display(),
                labels_png.display()
            )
        })
        .into_rgb8();
    assert_eq!(
        preview.dimensions(),
        labels.dimensions(),
        "{}: same size as its labels",
        preview_png.display()
    );
    let mut color_of = std::collections::BTreeMap::new();
    for (x, y, l) in labels.enumerate_pixels() {
        let l = u32::from(l.0[0]);
        let c = preview.get_pixel(x, y).0;
        assert_eq!(c, marr::render::label_color(l).0, "({x}, {y}) label {l}");
        if l > 0 {
            assert_ne!(c, [0, 0, 0], "({x}, {y}): label {l} is not black");
        }
        color_of.insert(l, c);
    }
    let distinct: std::collections::BTreeSet<_> = color_of.values().collect();
    assert_eq!(
        distinct.len(),
        color_of.len(),
        "{}: one colour per label",
        preview_png.display()
    );
    color_of.keys().filter(|&&l| l > 0).count()
}

/// Whether `img` holds, at or right of column `x0`, a solid legend swatch of `color`.
fn has_swatch(img: &image::RgbImage, x0: u32, color: [u8; 3]) -> bool {
    let (sw, sh) = marr::render::legend::SWATCH_PX;
    let (w, h) = img.dimensions();
    (x0..w.saturating_sub(sw)).any(|x| {
        (0..h.saturating_sub(sh))
            .any(|y| (0..sh).all(|dy| (0..sw).all(|dx| img.get_pixel(x + dx, y + dy).0 == color)))
    })
}

/// Checks the colour bar right of a `width x height` false-colour picture drawn with `map`
/// (and `swatches` extra colours under the ramp): columns are added, the ramp's middle
/// column holds the map's colours of monotone values from the maximum (top) to the minimum,
/// and the title and the three value labels have ink.
fn assert_color_bar(
    png: &Path,
    width: u32,
    height: u32,
    map: marr::render::ColorMap,
    swatches: usize,
) {
    use marr::render::ColorBar;
    let img = image::open(png)
        .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
        .into_rgb8();
    assert!(
        img.width() > width && img.height() == height,
        "{}: {:?}, columns added to {width} x {height}",
        png.display(),
        img.dimensions()
    );
    // The ramp's rows and the labels' positions do not depend on the values (only the strip
    // width does): a bar over any range gives them.
    let mut bar = ColorBar::new(map, (-1.0, 1.0), "", "");
    bar.swatches = vec![marr::render::LegendEntry::new([0; 3], ""); swatches];
    let layout = bar.layout(width, height);
    let x = (layout.bar_x.start + layout.bar_x.end) / 2;
    let samples: Vec<(f64, [u8; 3])> = (0..=2000)
        .map(|k| {
            let v = -1.0 + k as f64 / 1000.0;
            (v, map.color(v, (-1.0, 1.0)).0)
        })
        .collect();
    let values: Vec<f64> = layout
        .bar_y
        .clone()
        .map(|y| {
            let c = img.get_pixel(x, y).0;
            let (v, e) = samples
                .iter()
                .map(|(v, d)| {
                    (
                        *v,
                        (0..3)
                            .map(|i| (d[i] as i32 - c[i] as i32).abs())
                            .sum::<i32>(),
                    )
                })
                .min_by_key(|&(_, e)| e)
                .expect("2001 samples");
            assert!(
                e <= 3,
                "{}: row {y} {c:?} is a colour of {map:?}",
                png.display()
            );
            v
        })
        .collect();
    for pair in values.windows(2) {
        assert!(
            pair[1] <= pair[0] + 0.02,
            "{}: monotone ramp {pair:?}",
            png.display()
        );
    }
    assert!(
        values[0] > 0.95 && values[values.len() - 1] < -0.95,
        "{}: the ramp spans the range ({} .. {})",
        png.display(),
        values[0],
        values[values.len() - 1]
    );
    let ink = |x0: u32, y0: u32, y1: u32| {
        (x0..img.width())
            .flat_map(|x| (y0..y1).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == [0, 0, 0])
            .count()
    };
    assert!(ink(width, 4, 12) > 15, "{}: title drawn", png.display());
    for ty in layout.tick_text_y {
        assert!(
            ink(layout.text_x, ty, ty + 8) > 8,
            "{}: value label at row {ty}",
            png.display()
        );
    }
}

#[test]
fn info_reports_counts_of_real_files() {
    let Some(bun0) = data_path("pcl-test/bun0.pcd") else {
        return;
    };
    let v = json(&["info", s(&bun0), "--json"]);
    assert_eq!(v["points"], 397);
    assert_eq!(v["kind"], "cloud");
    assert!(v["fields"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f == "normals"));
    let Some(office) = data_path("pcl-test/office1.pcd") else {
        return;
    };
    let v = json(&["info", s(&office), "--json"]);
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(v["organised"], true);
    let f = v["invalid_fraction"].as_f64().unwrap();
    assert!(
        (f - 0.17).abs() < 0.01,
        "office1 has 17% NaN pixels (PROVENANCE), got {f}"
    );
    let Some(scan) = data_path("stanford-bunny/data/bun000.ply") else {
        return;
    };
    let v = json(&["info", s(&scan), "--json"]);
    assert_eq!(v["points"], 40256, "bun000 vertex count (PROVENANCE)");
    assert_eq!(v["sensor"]["model"], "scanner");
    let Some(stl) = data_path("trimesh-cad-parts/featuretype.STL") else {
        return;
    };
    let v = json(&["info", s(&stl), "--json", "--unit", "in"]);
    assert_eq!(v["faces"], 3476);
    let ext = v["bounding_box"]["extent"][0].as_f64().unwrap();
    assert!(
        (ext - 5.0 * 0.0254).abs() < 1e-6,
        "5 in = 0.127 m, got {ext}"
    );
    let text = ok(&["info", s(&stl)]);
    assert!(text.contains("faces:      3476"), "{text}");
}

#[test]
fn bad_inputs_give_clear_errors_and_nonzero_exit() {
    let dir = temp_dir("cli-bad");
    let err = fails(&["info", s(&dir)]);
    assert!(err.contains("is a directory"), "{err}");
    let err = fails(&["info", s(&dir.join("nope.ply"))]);
    assert!(err.contains("nope.ply"), "{err}");
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, [0u8, 159, 146, 150, 1, 2, 3]).unwrap();
    let err = fails(&["info", s(&junk)]);
    assert!(err.contains("unknown format"), "{err}");
    let trunc = dir.join("trunc.ply");
    std::fs::write(
        &trunc,
        b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nproperty float y\nproperty float z\nend_header\n\x00\x00\x80\x3f",
    )
    .unwrap();
    let err = fails(&["info", s(&trunc)]);
    assert!(err.contains("trunc.ply") && err.contains("byte"), "{err}");
    let huge = dir.join("huge.ply");
    std::fs::write(&huge, b"ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n").unwrap();
    let err = fails(&["info", s(&huge)]);
    assert!(err.contains("huge.ply"), "{err}");
    let err = fails(&["normals", s(&huge), s(&dir.join("o.ply")), "--k", "2"]);
    assert!(err.contains("error"), "{err}");
    let empty = dir.join("empty.xyz");
    std::fs::write(&empty, b"").unwrap();
    let err = fails(&["normals", s(&empty), s(&dir.join("o.ply"))]);
    assert!(err.contains("error"), "{err}");
}

#[test]
fn convert_round_trips_and_never_overwrites_without_force() {
    let Some(bun0) = data_path("pcl-test/bun0.pcd") else {
        return;
    };
    let dir = temp_dir("cli-convert");
    let ply = dir.join("bun0.ply");
    ok(&["convert", s(&bun0), s(&ply)]);
    let err = fails(&["convert", s(&bun0), s(&ply)]);
    assert!(err.contains("refusing to overwrite"), "{err}");
    ok(&[
        "convert",
        s(&bun0),
        s(&ply),
        "--force",
        "--encoding",
        "ascii",
    ]);
    let back = dir.join("back.pcd");
    let summary = json(&[
        "convert",
        s(&ply),
        s(&back),
        "--encoding",
        "compressed",
        "--json",
    ]);
    let a = json(&["info", s(&bun0), "--json"]);
    assert_eq!(summary["format"], "pcd");
    assert_eq!(summary["points"], a["points"], "convert --json: {summary}");
    let b = json(&["info", s(&back), "--json"]);
    assert_eq!(a["points"], b["points"]);
    assert_eq!(
        a["bounding_box"], b["bounding_box"],
        "positions survive PCD -> PLY -> PCD"
    );
    let mm = dir.join("bun0_mm.xyz");
    ok(&["convert", s(&bun0), s(&mm), "--out-unit", "mm"]);
    let c = json(&["info", s(&mm), "--json", "--unit", "mm"]);
    let (e1, e2) = (
        a["bounding_box"]["extent"][0].as_f64().unwrap(),
        c["bounding_box"]["extent"][0].as_f64().unwrap(),
    );
    assert!(
        (e1 - e2).abs() < 1e-9,
        "writing mm and reading as mm is the identity: {e1} vs {e2}"
    );
}

#[test]
fn normals_curvature_downsample_on_real_data() {
    let Some(bun0) = data_path("pcl-test/bun0.pcd") else {
        return;
    };
    let dir = temp_dir("cli-features");
    let out = dir.join("n.ply");
    let v = json(&[
        "normals",
        s(&bun0),
        s(&out),
        "--k",
        "10",
        "--viewpoint",
        "0,0,1",
        "--json",
    ]);
    assert_eq!(v["points"], 397);
    assert_eq!(v["estimated"], 397);
    let info = json(&["info", s(&out), "--json"]);
    assert!(info["fields"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f == "normals"));
    let robust = dir.join("r.ply");
    let v = json(&["normals", s(&bun0), s(&robust), "--robust", "--json"]);
    assert_eq!(v["estimator"], "mcd");
    let c = dir.join("c.ply");
    let v = json(&["curvature", s(&bun0), s(&c), "--json"]);
    assert_eq!(v["estimator"], "cloud-quadric");
    let info = json(&["info", s(&c), "--json"]);
    for f in ["k1", "k2", "H", "K", "shape_index", "curvedness"] {
        assert!(
            info["fields"].as_array().unwrap().iter().any(|x| x == f),
            "missing {f}"
        );
    }
    let d = dir.join("d.pcd");
    let v = json(&["downsample", s(&bun0), s(&d), "--voxel", "0.01", "--json"]);
    let n = v["output_points"].as_u64().unwrap();
    assert!(
        n > 10 && n < 397,
        "1 cm voxels thin the 397-point bunny: {n}"
    );
    let err = fails(&[
        "downsample",
        s(&bun0),
        s(&dir.join("e.pcd")),
        "--voxel",
        "-1",
    ]);
    assert!(err.contains("voxel"), "{err}");
}

/// Issue 14 item 6: `normals` keeps an organised input's grid (so its output feeds
/// `curvature` and `segment`) and a mesh's faces.
#[test]
fn normals_keep_the_grid_of_a_range_image_and_the_faces_of_a_mesh() {
    let dir = temp_dir("cli-normals-kept");
    let scan = dir.join("block.pcd");
    ok(&["scan", "block", "--size", "160x120", "--out", s(&scan)]);
    let valid = json(&["info", s(&scan), "--json"])["points"]
        .as_u64()
        .unwrap();
    for (name, extra) in [("grid.pcd", vec![]), ("knn.ply", vec!["--k", "12"])] {
        let n = dir.join(name);
        let mut args = vec!["normals", s(&scan), s(&n), "--json"];
        args.extend(extra);
        let v = json(&args);
        assert_eq!(v["points"].as_u64(), Some(valid), "{name}");
        let info = json(&["info", s(&n), "--json"]);
        assert_eq!(info["kind"], "range_image", "{name}: {info}");
        assert_eq!(
            (info["width"].as_u64(), info["height"].as_u64()),
            (Some(160), Some(120)),
            "{name}"
        );
        let doc = marr::io::read_path(&n, &Default::default()).unwrap();
        let cloud = doc.geometry.to_cloud();
        let normals = cloud.normals.as_ref().expect("normals read back");
        let (mut toward, mut total) = (0, 0);
        for (p, nv) in cloud.points.iter().zip(normals) {
            if nv.iter().all(|x| x.is_finite()) {
                total += 1;
                assert!((nv.norm() - 1.0).abs() < 1e-3, "{name}: unit normals");
                toward += usize::from(nv.dot(&p.coords) < 0.0);
            }
        }
        assert!(total as u64 > valid * 9 / 10, "{name}: {total} of {valid}");
        assert!(
            toward * 100 > total * 99,
            "{name}: {toward}/{total} face the sensor"
        );
        ok(&["curvature", s(&n), s(&dir.join(format!("{name}.k.pcd")))]);
        ok(&[
            "segment",
            s(&n),
            "--out",
            s(&dir.join(format!("{name}.seg"))),
        ]);
    }
    let Some(stl) = data_path("trimesh-cad-parts/box.STL") else {
        return;
    };
    let faces = json(&["info", s(&stl), "--json"])["faces"]
        .as_u64()
        .unwrap();
    let n = dir.join("box.ply");
    ok(&["normals", s(&stl), s(&n)]);
    let info = json(&["info", s(&n), "--json"]);
    assert_eq!(info["faces"].as_u64(), Some(faces), "{info}");
    assert!(info["fields"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f == "normals"));
    // A format without faces gets the vertices with their normals.
    let xyz = dir.join("box.pcd");
    ok(&["normals", s(&stl), s(&xyz)]);
    let info = json(&["info", s(&xyz), "--json"]);
    assert_eq!(info["kind"], "cloud");
}

#[test]
fn curvature_of_a_range_image_writes_pictures() {
    let dir = temp_dir("cli-range");
    let demo = dir.join("demo");
    ok(&["demo", "--out", s(&demo)]);
    let err = fails(&["demo", "--out", s(&demo)]);
    assert!(err.contains("refusing to overwrite"), "{err}");
    let scene = demo.join("scene.pcd");
    let info = json(&["info", s(&scene), "--json"]);
    assert_eq!(info["kind"], "range_image");
    let out = dir.join("curv.ply");
    let v = json(&["curvature", s(&scene), s(&out), "--smooth", "15", "--json"]);
    assert_eq!(v["estimator"], "bicubic");
    for p in [
        "curv_H.png",
        "curv_K.png",
        "curv_shape_index.png",
        "curv_hk.png",
    ] {
        assert!(dir.join(p).exists(), "{p} written");
    }
    let counts = v["hk_counts"].as_array().unwrap();
    let peak = counts.iter().find(|c| c[0] == "peak").unwrap()[1]
        .as_u64()
        .unwrap();
    assert!(
        peak > 20_000,
        "the sphere patch reads as peak: {peak} pixels"
    );
    // Issue 14 item 8b: false-colour pictures of the 640 x 480 scene carry a colour bar,
    // class pictures a legend of exactly the classes present.
    use marr::render::ColorMap;
    let planar = marr::pipelines::curvature::PLANAR_COLOR;
    for (png, map, swatches) in [
        (dir.join("curv_H.png"), ColorMap::Diverging, 0),
        (dir.join("curv_K.png"), ColorMap::Diverging, 0),
        (dir.join("curv_shape_index.png"), ColorMap::Turbo, 1),
        (demo.join("depth.png"), ColorMap::Turbo, 0),
        (demo.join("mean_curvature.png"), ColorMap::Diverging, 0),
        (demo.join("shape_index.png"), ColorMap::Turbo, 1),
    ] {
        assert_color_bar(&png, 640, 480, map, swatches);
        let img = image::open(&png).unwrap().into_rgb8();
        assert_eq!(
            has_swatch(&img, 640, planar),
            swatches == 1,
            "{}: a planar swatch only on shape index pictures",
            png.display()
        );
    }
    let hk = image::open(dir.join("curv_hk.png")).unwrap().into_rgb8();
    assert_eq!(hk.height(), 480, "legend only adds columns");
    let mut listed = 0;
    for class in marr::pipelines::curvature::HK_CLASSES {
        let name = marr::pipelines::curvature::hk_name(class);
        let n = counts.iter().find(|c| c[0] == name).unwrap()[1]
            .as_u64()
            .unwrap();
        assert_eq!(
            has_swatch(&hk, 640, class.color()),
            n > 0,
            "curv_hk.png lists {name} exactly when it has pixels ({n})"
        );
        listed += usize::from(n > 0);
    }
    assert!(
        listed >= 4,
        "peak, ridge, flat, saddle ridge at least: {listed}"
    );
    // The demo's patch picture is already in colour (not a 16-bit label image): its legend
    // names the four patches, in their label colours.
    let truth = image::open(demo.join("labels_truth.png")).unwrap();
    assert_eq!(truth.color(), image::ColorType::Rgb8);
    let truth = truth.into_rgb8();
    assert!(truth.width() > 640 && truth.height() == 480);
    for l in 1..=4 {
        assert!(
            has_swatch(&truth, 640, marr::render::label_color(l).0),
            "patch {l}"
        );
    }
    assert!(!has_swatch(&truth, 640, marr::render::label_color(5).0));
}

#[test]
fn demo_meets_its_accuracy_on_the_analytic_scene() {
    let dir = temp_dir("cli-demo");
    let v = json(&["demo", "--out", s(&dir), "--force", "--json"]);
    for f in [
        "index.html",
        "summary.json",
        "scene.pcd",
        "curvature.ply",
        "hk_classes.png",
        "depth.png",
        "models.sqlite",
        "clutter.pcd",
        "clutter_segments.png",
        "stepped-shaft_egi.png",
        "stepped-shaft_gc.png",
    ] {
        assert!(dir.join(f).exists(), "{f} written");
    }
    let cad = &v["cad"];
    assert_eq!(
        cad["database"].as_array().unwrap().len(),
        8,
        "8 parts in the database"
    );
    let (c, g) = (
        cad["correctly_detected"].as_u64().unwrap(),
        cad["gt_regions"].as_u64().unwrap(),
    );
    // Measured 2026-12-13, seed 3: 9 of 10 surfaces correctly detected at T = 0.8.
    assert!(
        g >= 8 && c * 10 >= g * 7,
        "segmentation of the cluttered scan: {c}/{g}"
    );
    // Registration stage: two views of the l-bracket from the identity (measured 0.053 deg /
    // 0.27 mm after ICP, RANSAC 0.53 deg / 2.6 mm).
    let reg = &v["registration"];
    let fin = reg["final_error_deg_mm"].as_array().unwrap();
    let (deg, mm) = (fin[0].as_f64().unwrap(), fin[1].as_f64().unwrap());
    assert!(
        deg < 0.25 && mm < 0.5,
        "registration error {deg} deg / {mm} mm"
    );
    let v = &v["analytic"];
    for p in v["patches"].as_array().unwrap() {
        let name = p["patch"].as_str().unwrap();
        let hk = p["hk_accuracy"].as_f64().unwrap();
        let n = p["normal_error_median_deg"].as_f64().unwrap();
        // Measured 2026-12-13 at 0.3 mm noise, seed 1: HK 94.3-100%, normals 0.67-0.98 deg.
        assert!(hk >= 0.93, "{name}: HK accuracy {hk} (measured >= 0.943)");
        assert!(
            n < 1.2,
            "{name}: median normal error {n} deg (measured < 1.0)"
        );
    }
}

#[test]
fn scan_represent_and_db_on_built_in_parts_and_real_cad() {
    let dir = temp_dir("cli-cad");
    let pcd = dir.join("bh.pcd");
    let v = json(&[
        "scan",
        "block-holes",
        "--out",
        s(&pcd),
        "--noise",
        "abw",
        "--json",
    ]);
    assert!(
        v["valid"].as_u64().unwrap() > 10_000,
        "the part fills part of the view: {v}"
    );
    assert!(dir.join("bh_labels.png").exists());
    let faces = assert_label_preview(&dir.join("bh_labels.png"));
    assert!(faces >= 2, "block-holes shows several faces: {faces}");
    let err = fails(&["scan", "block-holes", "--out", s(&pcd)]);
    assert!(err.contains("refusing to overwrite"), "{err}");
    // The preview is an output like the others: an existing one is refused before the work.
    let lone = dir.join("solo_labels_preview.png");
    std::fs::write(&lone, "keep").unwrap();
    let err = fails(&["scan", "block-holes", "--out", s(&dir.join("solo.pcd"))]);
    assert!(
        err.contains("refusing to overwrite") && err.contains("solo_labels_preview.png"),
        "{err}"
    );
    assert!(!dir.join("solo.pcd").exists() && !dir.join("solo_labels.png").exists());
    assert_eq!(std::fs::read_to_string(&lone).unwrap(), "keep");
    let info = json(&["info", s(&pcd), "--json"]);
    assert_eq!(
        (info["width"].as_u64(), info["height"].as_u64()),
        (Some(640), Some(480))
    );
    let v = json(&[
        "scan",
        "torus",
        "--sensor",
        "triangulation",
        "--pose",
        "30,60,0.5",
        "--out",
        s(&dir.join("t.pcd")),
        "--json",
    ]);
    assert_eq!(v["sensor"], "scanner");
    let err = fails(&["scan", "no-such-part", "--out", s(&dir.join("x.pcd"))]);
    assert!(err.contains("block-holes"), "lists the known parts: {err}");

    let rep = dir.join("rep");
    let v = json(&[
        "represent",
        "stepped-shaft",
        "--egi",
        "2",
        "--gc",
        "--edges",
        "--out",
        s(&rep),
        "--json",
    ]);
    assert_eq!(v["egi"]["cells"], 320, "level 2 has 20 * 4^2 cells");
    let area = v["area_m2"].as_f64().unwrap();
    assert!(
        (v["egi"]["total_mass_m2"].as_f64().unwrap() - area).abs() < 1e-9 * area,
        "EGI mass = area"
    );
    assert!(v["gc"]["segments"].as_u64().unwrap() >= 1);
    for f in [
        "egi.png",
        "gc.png",
        "edges.png",
        "model.png",
        "egi.json",
        "gc.json",
        "summary.json",
    ] {
        assert!(rep.join(f).exists(), "{f} written");
    }
    let Some(stl) = data_path("trimesh-cad-parts/featuretype.STL") else {
        return;
    };
    let v = json(&[
        "represent",
        s(&stl),
        "--unit",
        "in",
        "--edges",
        "--out",
        s(&dir.join("ft")),
        "--json",
    ]);
    assert_eq!(
        v["watertight"], true,
        "featuretype closes after the tolerance weld"
    );

    let db = dir.join("m.sqlite");
    let v = json(&[
        "db",
        "add",
        "block-holes",
        "--views",
        "3",
        "--db",
        s(&db),
        "--json",
    ]);
    assert_eq!(v["views"], 3, "three simulated views stored: {v}");
    let v = json(&[
        "db",
        "add",
        s(&stl),
        "--unit",
        "in",
        "--views",
        "20",
        "--db",
        s(&db),
        "--json",
    ]);
    assert_eq!(v["triangle_count"], 3476);
    let err = fails(&["db", "add", "block-holes", "--db", s(&db)]);
    assert!(
        err.contains("block-holes"),
        "duplicate names are refused: {err}"
    );
    let list = json(&["db", "list", "--db", s(&db), "--json"]);
    assert_eq!(list.as_array().unwrap().len(), 2);
    let bh = list
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["name"] == "block-holes")
        .unwrap();
    assert_eq!(bh["view_count"], 3, "{bh}");
    let shown = json(&["db", "show", "featuretype", "--db", s(&db), "--json"]);
    assert!(shown.to_string().contains("egi"), "{shown}");
    ok(&["db", "remove", "featuretype", "--db", s(&db)]);
    let list = json(&["db", "list", "--db", s(&db), "--json"]);
    assert_eq!(list.as_array().unwrap().len(), 1);
    let err = fails(&["db", "list", "--db", s(&stl)]);
    assert!(
        err.contains("featuretype.STL"),
        "a non-database file is refused by name: {err}"
    );
}

#[test]
fn register_triangulate_and_merge_bunny_scans() {
    let Some(d) = data_path("stanford-bunny/data") else {
        return;
    };
    let dir = temp_dir("cli-register");
    let (a, b) = (d.join("bun045.ply"), d.join("bun000.ply"));
    let v = json(&[
        "register",
        s(&a),
        s(&b),
        "--global",
        "--aligned",
        s(&dir.join("al.ply")),
        "--json",
    ]);
    assert_eq!(v["found"], true, "{v}");
    let m = &v["target_from_source"];
    // bun.conf: bun045 is turned 34.28 degrees (quaternion w = 0.955586) relative to bun000.
    let cos = (m[0][0].as_f64().unwrap() + m[1][1].as_f64().unwrap() + m[2][2].as_f64().unwrap()
        - 1.0)
        / 2.0;
    let angle = cos.clamp(-1.0, 1.0).acos().to_degrees();
    assert!(
        (angle - 34.28).abs() < 0.5,
        "global alignment + ICP finds the turn: {angle}"
    );
    assert!(dir.join("al.ply").exists());
    let default_iterations = v["icp_iterations"].as_u64().unwrap();
    // --global passes --iterations and --max-distance on to its ICP refinement (they were
    // ignored): one iteration at each of the multiscale ICP's 3 levels.
    let v1 = json(&[
        "register",
        s(&a),
        s(&b),
        "--global",
        "--iterations",
        "1",
        "--max-distance",
        "0.002",
        "--json",
    ]);
    assert_eq!(v1["icp_stop_reason"], "max-iterations", "{v1}");
    let one = v1["icp_iterations"].as_u64().unwrap();
    assert!(one <= 3 && one < default_iterations, "{v1}");
    // --init with the whole bun.conf picks the two scans' lines by file name.
    let v = json(&[
        "register",
        s(&a),
        s(&b),
        "--init",
        s(&d.join("bun.conf")),
        "--json",
    ]);
    assert_eq!(v["stop_reason"], "converged", "{v}");
    assert!(
        v["failure"].is_null() && v["warnings"].as_array().unwrap().is_empty(),
        "{v}"
    );
    let m = &v["target_from_source"];
    let cos = (m[0][0].as_f64().unwrap() + m[1][1].as_f64().unwrap() + m[2][2].as_f64().unwrap()
        - 1.0)
        / 2.0;
    let angle = cos.clamp(-1.0, 1.0).acos().to_degrees();
    assert!(
        (angle - 34.28).abs() < 0.5,
        "ICP from bun.conf keeps the turn: {angle}"
    );
    // A conf without the target's name is an error that lists what it holds.
    let conf = dir.join("one_view.conf");
    std::fs::write(
        &conf,
        "bmesh bun045.ply 0 0 0 0 0 0 1\nbmesh bun090.ply 0 0 0 0 0 0 1\n",
    )
    .unwrap();
    let err = fails(&["register", s(&a), s(&b), "--init", s(&conf)]);
    assert!(
        err.contains("bun000.ply") && err.contains("bun090.ply"),
        "{err}"
    );
    // Clouds 5 m apart: no correspondence within the gate is a failure, exit non-zero.
    let far = dir.join("far.json");
    std::fs::write(&far, "[[1,0,0,5],[0,1,0,0],[0,0,1,0],[0,0,0,1]]").unwrap();
    let err = fails(&["register", s(&a), s(&b), "--init", s(&far)]);
    assert!(err.contains("must not be used"), "{err}");
    let t = json(&[
        "triangulate",
        s(&b),
        "--tolerance",
        "0.0005",
        "--out",
        s(&dir.join("tri.ply")),
        "--json",
    ]);
    let st = &t["stats"];
    assert!(
        st["max_error_m"].as_f64().unwrap() <= 0.0005 + 1e-12,
        "{st}"
    );
    // Measured: 3,255 triangles for the 79,312 grid triangles over valid pixels (4.1%).
    assert_eq!(st["valid_grid_triangles"].as_u64(), Some(79_312), "{st}");
    assert!(st["triangles"].as_u64().unwrap() < 5000, "{st}");
    let out = dir.join("merged.ply");
    let v = json(&[
        "merge",
        s(&b),
        s(&a),
        "--poses",
        s(&d.join("bun.conf")),
        "--out",
        s(&out),
        "--json",
    ]);
    assert!(
        out.exists()
            && out.with_extension("conf").exists()
            && out.with_extension("poses.json").exists()
    );
    assert_eq!(v["views"].as_array().map(|x| x.len()), Some(2), "{v}");
    // The default world frame is fitted to both given poses: each view ends near its
    // bun.conf pose (the pair's optimum differs from bun.conf by about 0.1 deg), and the
    // correction from bun000's frame is reported.
    assert_eq!(v["gauge"], "fit-given", "{v}");
    // The second view's ICP is well constrained (measured condition 0.107).
    let second = &v["views"][1];
    assert!(second["icp_condition"].as_f64().unwrap() > 0.01, "{v}");
    assert!(second["icp_weak_motions"].is_null(), "{v}");
    assert!(
        v["gauge_correction_deg_mm"][0].as_f64().unwrap() < 0.3,
        "{v}"
    );
    for view in v["views"].as_array().unwrap() {
        let from = &view["from_given_deg_mm"];
        assert!(
            from[0].as_f64().unwrap() < 0.3 && from[1].as_f64().unwrap() < 0.5,
            "{v}"
        );
    }
    // `--gauge first-view` keeps the first posed view exactly at its given pose.
    let first = json(&[
        "merge",
        s(&b),
        s(&a),
        "--poses",
        s(&d.join("bun.conf")),
        "--out",
        s(&dir.join("merged-first.ply")),
        "--gauge",
        "first-view",
        "--json",
    ]);
    assert_eq!(first["gauge"], "first-view", "{first}");
    assert!(first["gauge_correction_deg_mm"].is_null(), "{first}");
    let anchor = &first["views"][0]["from_given_deg_mm"];
    assert!(
        anchor[0].as_f64().unwrap() < 1e-9 && anchor[1].as_f64().unwrap() < 1e-9,
        "{first}"
    );
    let err = fails(&["merge", s(&b), "--out", s(&dir.join("one.ply"))]);
    assert!(err.contains("error") || err.contains("required"), "{err}");
}

#[test]
fn segment_a_simulated_scan_and_score_it_against_ground_truth() {
    let dir = temp_dir("cli-segment");
    let pcd = dir.join("lb.pcd");
    let scanned = ok(&[
        "scan",
        "l-bracket",
        "--noise",
        "abw",
        "--size",
        "320x240",
        "--pose",
        "30,45,0.2",
        "--out",
        s(&pcd),
    ]);
    assert!(
        scanned.contains("lb_labels_preview.png"),
        "scan names the preview it wrote: {scanned}"
    );
    let err = fails(&["segment", s(&pcd), "--out", s(&dir.join("bad")), "--tau=-1"]);
    assert!(err.contains("--tau"), "names the bad flag: {err}");
    let out = dir.join("seg");
    let human = ok(&["segment", s(&pcd), "--out", s(&out), "--tau", "0.0015"]);
    assert!(human.contains("surfaces:"), "human summary: {human}");
    assert!(
        human.contains("labels_preview.png"),
        "the wrote line names the preview: {human}"
    );
    for f in [
        "labels.png",
        "labels_preview.png",
        "overlay.png",
        "segments.ply",
        "brep.json",
        "model.step",
        "report.json",
    ] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    let err = fails(&["segment", s(&pcd), "--out", s(&out)]);
    assert!(err.contains("refusing to overwrite"), "{err}");
    let report = json(&[
        "segment",
        s(&pcd),
        "--out",
        s(&out),
        "--tau",
        "0.0015",
        "--force",
        "--json",
    ]);
    assert_eq!(report["params"]["segment"]["tau_m"], 0.0015, "{report}");
    // Issue 14 item 8b: both 16-bit label images have their labels in colour beside them,
    // and the overlay a legend of the labels present.
    let scanned = assert_label_preview(&dir.join("lb_labels.png"));
    let segmented = assert_label_preview(&out.join("labels.png"));
    assert!(
        scanned >= 3 && segmented >= 3,
        "faces in view: {scanned} simulated, {segmented} segmented"
    );
    assert!(report["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .any(|o| o.as_str().unwrap().ends_with("labels_preview.png")));
    let labels = image::open(out.join("labels.png")).unwrap().into_luma16();
    let present: std::collections::BTreeSet<u32> = labels
        .pixels()
        .map(|p| u32::from(p.0[0]))
        .filter(|&l| l > 0)
        .collect();
    let overlay = image::open(out.join("overlay.png")).unwrap().into_rgb8();
    assert!(overlay.width() > 320, "legend columns added");
    let max = present.iter().max().copied().unwrap_or(0);
    for l in 1..=max + 2 {
        assert_eq!(
            has_swatch(&overlay, 320, marr::render::label_color(l).0),
            present.contains(&l),
            "overlay legend lists label {l} exactly when present"
        );
    }
    // Hoover et al. against the simulator's face labels: every face of at least 200 px
    // (the bracket's two flanges and its end face from this view) is correctly detected.
    let v = json(&[
        "eval-seg",
        "--gt",
        s(&dir.join("lb_labels.png")),
        "--seg",
        s(&out.join("labels.png")),
        "--range",
        s(&pcd),
        "--min-region-px",
        "200",
        "--json",
    ]);
    let sc = &v["scores"];
    let gt = sc["gt_regions"].as_u64().unwrap();
    assert!(gt >= 3, "three faces of >= 200 px in view: {sc}");
    assert_eq!(
        sc["correct"].as_u64(),
        Some(gt),
        "all correctly detected: {sc}"
    );
    let angle = sc["angle_error_mean_deg"].as_f64().unwrap();
    assert!(
        angle < 1.0,
        "angle error between adjacent planes {angle} deg < 1 deg"
    );
}

#[test]
fn segment_reads_a_depth_image_with_intrinsics() {
    let (Some(depth), Some(cam)) = (
        data_path("open3d-testdata/RGBD/depth/00000.png"),
        data_path("open3d-testdata/camera_primesense.json"),
    ) else {
        return;
    };
    let dir = temp_dir("cli-segment-depth");
    let out = dir.join("seg");
    let v = json(&[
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
        "--json",
    ]);
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64()),
        (Some(640), Some(480))
    );
    // PROVENANCE: 13 % of the 640 x 480 pixels hold no depth.
    let valid = v["valid_pixels"].as_u64().unwrap();
    assert!((250_000..275_000).contains(&valid), "valid pixels {valid}");
    // The floor of the Redwood living room fills the lower part of the frame: the largest
    // surface is a plane of at least 10 % of the valid pixels.
    let largest = v["surfaces"]
        .as_array()
        .unwrap()
        .iter()
        .max_by_key(|s| s["area_px"].as_u64().unwrap())
        .unwrap();
    assert_eq!(largest["kind"], "plane", "{largest}");
    assert!(
        largest["area_px"].as_u64().unwrap() * 10 >= valid,
        "{largest}"
    );
}

#[test]
fn scan_of_a_real_cad_mesh_labels_its_step_faces() {
    let (Some(stl), Some(step)) = (
        data_path("trimesh-cad-parts/featuretype.STL"),
        data_path("trimesh-cad-parts/featuretype.STEP"),
    ) else {
        return;
    };
    let dir = temp_dir("cli-scan-step");
    let pcd = dir.join("ft.pcd");
    ok(&[
        "scan",
        s(&stl),
        "--unit",
        "in",
        "--labels-from",
        s(&step),
        "--size",
        "320x240",
        "--out",
        s(&pcd),
    ]);
    let img = image::open(dir.join("ft_labels.png"))
        .unwrap()
        .into_luma16();
    let mut labels: Vec<u16> = img.pixels().map(|p| p.0[0]).filter(|&l| l > 0).collect();
    labels.sort_unstable();
    labels.dedup();
    // The STEP B-rep has 96 faces (49 planes, 46 cylinders, 1 B-spline); one view from +z
    // sees a few dozen of them. Without --labels-from every triangle is its own label
    // (QA measured 1,105 labels).
    assert!(
        (10..=96).contains(&labels.len()) && labels.iter().all(|&l| l <= 96),
        "{} distinct labels, max {:?}",
        labels.len(),
        labels.last()
    );
    let err = fails(&[
        "scan",
        s(&stl),
        "--labels-from",
        s(&step),
        "--out",
        s(&dir.join("wrong_unit.pcd")),
    ]);
    assert!(
        err.contains("--unit"),
        "read in metres the mesh misses its B-rep: {err}"
    );
}

#[test]
fn register_pose_out_writes_json_and_conf_whatever_the_extension() {
    let dir = temp_dir("cli-pose-out");
    let scan = dir.join("a.pcd");
    ok(&[
        "scan",
        "block-holes",
        "--size",
        "160x120",
        "--noise",
        "abw",
        "--out",
        s(&scan),
    ]);
    // `--pose-out P.conf`: the .conf is P itself, the JSON goes beside it (it used to write
    // the JSON into P.conf and then refuse to write the .conf over it).
    let conf = dir.join("p.conf");
    ok(&["register", s(&scan), s(&scan), "--pose-out", s(&conf)]);
    let text = std::fs::read_to_string(&conf).expect("p.conf");
    assert!(text.starts_with("bmesh a.pcd "), "a Stanford .conf: {text}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("p.json")).expect("p.json"))
            .expect("JSON pose");
    for i in 0..4 {
        for k in 0..4 {
            let want = if i == k { 1.0 } else { 0.0 };
            let got = j["target_from_source"][i][k].as_f64().unwrap();
            assert!(
                (got - want).abs() < 1e-6,
                "a scan onto itself is the identity within 1e-6: ({i}, {k}) = {got}"
            );
        }
    }
    // Both files are checked before any work: a second run refuses and leaves them alone.
    let err = fails(&["register", s(&scan), s(&scan), "--pose-out", s(&conf)]);
    assert!(err.contains("exists"), "{err}");
    // Only the .conf beside the JSON exists: still refused up front, the JSON not written.
    let lone = dir.join("q.conf");
    std::fs::write(&lone, "keep").unwrap();
    let err = fails(&[
        "register",
        s(&scan),
        s(&scan),
        "--pose-out",
        s(&dir.join("q.json")),
    ]);
    assert!(err.contains("q.conf") && err.contains("exists"), "{err}");
    assert!(
        !dir.join("q.json").exists(),
        "nothing written after the refusal"
    );
    assert_eq!(std::fs::read_to_string(&lone).unwrap(), "keep");
    // --global writes the .conf beside the JSON too, as --help says.
    let g = dir.join("g.json");
    ok(&[
        "register",
        s(&scan),
        s(&scan),
        "--global",
        "--pose-out",
        s(&g),
    ]);
    assert!(g.exists() && dir.join("g.conf").exists(), "JSON and .conf");
    let text = std::fs::read_to_string(dir.join("g.conf")).unwrap();
    assert!(text.starts_with("bmesh a.pcd "), "{text}");
}

#[test]
fn segment_names_only_the_files_it_wrote() {
    let dir = temp_dir("cli-segment-outputs");
    // An organised 4 x 2 image without a valid pixel: no surface, so no model.step.
    let empty = dir.join("nan.pcd");
    let mut pcd = String::from(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
         WIDTH 4\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 8\nDATA ascii\n",
    );
    pcd.push_str(&"nan nan nan\n".repeat(8));
    std::fs::write(&empty, pcd).unwrap();
    let scan = dir.join("block.pcd");
    ok(&["scan", "block", "--size", "160x120", "--out", s(&scan)]);
    for (input, step_expected) in [(&empty, false), (&scan, true)] {
        let out_dir = dir.join(input.file_stem().unwrap());
        let out = marr(&["segment", s(input), "--out", s(&out_dir)]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let wrote = stdout
            .lines()
            .find(|l| l.starts_with("wrote "))
            .unwrap_or_else(|| panic!("a 'wrote' line: {stdout}"));
        for f in [
            "labels.png",
            "labels_preview.png",
            "overlay.png",
            "segments.ply",
            "brep.json",
            "model.step",
            "report.json",
        ] {
            assert_eq!(
                wrote.contains(f),
                out_dir.join(f).exists(),
                "the summary names {f} exactly when it exists: {wrote}"
            );
        }
        assert_eq!(
            out_dir.join("model.step").exists(),
            step_expected,
            "{}: {stdout}",
            input.display()
        );
        assert_eq!(
            stderr.contains("no model.step written"),
            !step_expected,
            "the user is told when model.step is missing: {stderr}"
        );
    }
}

#[test]
fn merge_refuses_existing_pose_files_before_merging() {
    let dir = temp_dir("cli-merge-refuse");
    let (a, b) = (dir.join("a.pcd"), dir.join("b.pcd"));
    ok(&["scan", "block-holes", "--size", "160x120", "--out", s(&a)]);
    // An unreadable second view: the refusal must come before any view is read or merged
    // (it used to come only after the whole merge, so this run reported the bad view).
    std::fs::write(&b, "").unwrap();
    // The model does not exist but its .poses.json does: refused, nothing written.
    let model = dir.join("m.ply");
    std::fs::write(dir.join("m.poses.json"), "keep").unwrap();
    let err = fails(&["merge", s(&a), s(&b), "--out", s(&model)]);
    assert!(
        err.contains("m.poses.json") && err.contains("exists"),
        "{err}"
    );
    assert!(
        !model.exists() && !dir.join("m.conf").exists(),
        "nothing written"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("m.poses.json")).unwrap(),
        "keep"
    );
}

/// `marr register` point-to-point and point-to-triangle (onto a range-image target,
/// triangulated over its grid) from 5 deg / 5.8 mm off bun.conf (bun090 -> bun045). QA found
/// point-to-point "converged" 4.65 deg off with a rising error, and point-to-triangle refused
/// the range image with a garbled message. Measured: point-to-point 0.10 deg / 0.10 mm in 30
/// iterations, point-to-triangle 0.09 deg / 0.09 mm in 7.
#[test]
fn register_point_to_point_and_point_to_triangle_on_bunny_scans_from_5_degrees() {
    let Some(d) = data_path("stanford-bunny/data") else {
        return;
    };
    let dir = temp_dir("cli-register-p2p");
    let (a, b) = (d.join("bun090.ply"), d.join("bun045.ply"));
    // bun.conf's world_from_bun045^-1 * world_from_bun090, and that pose turned 5.0 degrees
    // about a random axis through the bunny and shifted by 5.8 mm.
    let truth = [
        [0.560569115, 0.005194130, 0.828091352, 0.036897162],
        [0.006916391, 0.999916085, -0.010953875, -0.000290267],
        [-0.828078759, 0.011867808, 0.560486150, 0.038273455],
    ];
    let init = dir.join("init.json");
    std::fs::write(
        &init,
        "[[0.495740369, -0.023020808, 0.868165611, 0.034297573], \
          [0.049853135, 0.998754590, -0.001983578, 0.003742997], \
          [-0.867038725, 0.044264117, 0.496270628, 0.035011926], [0, 0, 0, 1]]",
    )
    .unwrap();
    // Rotation angle (degrees) and translation distance (mm) of a result from `truth`.
    let off = |v: &serde_json::Value| {
        let m = &v["target_from_source"];
        let g = |i: usize, j: usize| m[i][j].as_f64().unwrap();
        // trace(R_truth^T R) = 1 + 2 cos(angle).
        let tr: f64 = (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| truth[i][j] * g(i, j))
            .sum();
        let angle = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        let dist = (0..3)
            .map(|i| (g(i, 3) - truth[i][3]).powi(2))
            .sum::<f64>()
            .sqrt();
        (angle, dist * 1e3)
    };
    for (method, max_deg, max_mm) in [
        ("point-to-point", 0.25, 0.4),
        ("point-to-triangle", 0.25, 0.4),
    ] {
        let v = json(&[
            "register",
            s(&a),
            s(&b),
            "--method",
            method,
            "--init",
            s(&init),
            "--json",
        ]);
        let (deg, mm) = off(&v);
        assert_eq!(v["stop_reason"], "converged", "{method}: {v}");
        assert!(
            deg < max_deg && mm < max_mm,
            "{method}: {deg:.3} deg / {mm:.3} mm off bun.conf (want < {max_deg} deg / {max_mm} mm)"
        );
    }
}

/// The new user's path through issue 4 with default parameters: an orthographic scan from
/// a chosen `--pose` is framed on the part (the grid was anchored at the optical axis, so
/// the part sat in a corner with 15 % of the image valid), `segment` measures `tau` from
/// the image (about 1 mm at 0.5 mm noise), and `eval-seg` scores connected patches by
/// default (`--gt-as-labels` keeps labels whole). Measured on this view: l-bracket 7 of 9
/// regions correct; block-holes 5 of 5; tau 0.99 mm.
#[test]
fn ortho_pose_scan_default_segment_and_eval_seg() {
    let dir = temp_dir("cli-ortho-eval");
    let pcd = dir.join("bh.pcd");
    let summary = json(&[
        "scan",
        "block-holes",
        "--sensor",
        "ortho",
        "--noise",
        "abw",
        "--pose",
        "30,50,1",
        "--size",
        "256x256",
        "--out",
        s(&pcd),
        "--json",
    ]);
    let valid = summary["valid"].as_u64().unwrap();
    assert!(
        valid > 256 * 256 / 4,
        "the part fills the image: {valid} valid pixels (measured 32,464)"
    );
    let out = dir.join("seg");
    let rep = json(&["segment", s(&pcd), "--out", s(&out), "--json"]);
    let tau = rep["tau_used_m"].as_f64().unwrap();
    assert!(
        (0.8e-3..1.3e-3).contains(&tau),
        "tau measured from 0.5 mm noise: {tau} m (measured 0.99 mm)"
    );
    let gt = dir.join("bh_labels.png");
    let v = json(&[
        "eval-seg",
        "--gt",
        s(&gt),
        "--seg",
        s(&out.join("labels.png")),
        "--range",
        s(&pcd),
        "--json",
    ]);
    let sc = &v["scores"];
    assert_eq!(sc["gt_regions"].as_u64(), Some(5), "{sc}");
    assert_eq!(sc["correct"].as_u64(), Some(5), "all five faces: {sc}");
    let w = json(&[
        "eval-seg",
        "--gt",
        s(&gt),
        "--seg",
        s(&out.join("labels.png")),
        "--gt-as-labels",
        "--json",
    ]);
    // Every face of this view is one patch, so both readings agree (measured 5 and 5/5);
    // the split case is `eval_seg::tests::ground_truth_regions_are_connected_patches`.
    assert_eq!(
        w["scores"]["gt_regions"].as_u64(),
        Some(5),
        "{}",
        w["scores"]
    );
    assert_eq!(w["scores"]["correct"].as_u64(), Some(5), "{}", w["scores"]);
}

/// `fit-surface` on a noisy (ABW-like, 0.5 mm) top view of block-holes at a 1 mm tolerance,
/// under the noise's largest excursions: the plane is not bent into the noise (a 4 x 4
/// control mesh; the plain rule grows 64 x 64), the exit is non-zero with the measured noise
/// and the tolerance that would pass, and that tolerance does pass.
#[test]
fn fit_surface_reports_a_tolerance_below_the_noise() {
    let dir = temp_dir("cli-fit-noise");
    let pcd = dir.join("bh.pcd");
    ok(&[
        "scan",
        "block-holes",
        "--sensor",
        "ortho",
        "--noise",
        "abw",
        "--size",
        "200x200",
        "--out",
        s(&pcd),
    ]);
    let step = dir.join("bh.step");
    let err = fails(&[
        "fit-surface",
        s(&pcd),
        "--tolerance",
        "0.001",
        "--out",
        s(&step),
    ]);
    assert!(
        err.contains("noise") && err.contains("--tolerance 0.00"),
        "names the noise and a passing tolerance: {err}"
    );
    assert!(step.exists(), "the surface is written anyway");
    // The suggested tolerance, parsed from the message, passes and keeps the plane simple.
    let t = err
        .split("--tolerance ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .expect("suggested tolerance");
    let v = json(&[
        "fit-surface",
        s(&pcd),
        "--tolerance",
        t,
        "--out",
        s(&dir.join("bh2.igs")),
        "--json",
    ]);
    let sigma = v["noise_sigma_m"].as_f64().unwrap();
    assert!(
        (sigma - 5e-4).abs() < 5e-5,
        "measured noise {sigma} m, ABW-like 0.5 mm (10 %)"
    );
    assert_eq!(v["converged"], true, "{v}");
    let mesh = v["control_mesh"].as_array().unwrap();
    assert!(
        mesh.iter().all(|c| c.as_u64().unwrap() <= 8),
        "a plane needs no more than 8 x 8 controls, got {mesh:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `marr segment` on an orthographic PCD written by `marr scan` (no sensor model in the
/// file): the grid is recovered, so B-rep boundaries follow the rays, and the surfaces whose
/// shared loops fold get their pixel boundary: every surface of block-round-pocket (3
/// planes, the pocket's cylinder and floor) is a face, all valid in OpenCASCADE (measured:
/// 5 of 5, 2 pixel-bounded; 2 of 5 before).
#[test]
fn segment_writes_every_elementary_surface_of_an_ortho_scan_as_a_valid_face() {
    let dir = temp_dir("cli-seg-faces");
    let pcd = dir.join("rp.pcd");
    ok(&[
        "scan",
        "block-round-pocket",
        "--sensor",
        "ortho",
        "--noise",
        "abw",
        "--pose",
        "30,40,0.5",
        "--size",
        "256x256",
        "--out",
        s(&pcd),
    ]);
    let out = dir.join("seg");
    let rep = json(&["segment", s(&pcd), "--out", s(&out), "--json"]);
    assert!(
        rep["fitted_orthographic"].is_object(),
        "{}",
        rep["fitted_orthographic"]
    );
    let surfaces = rep["surfaces"].as_array().unwrap().len() as u64;
    let faces = rep["step_faces"].as_u64().unwrap();
    let non_elementary = rep["step_skipped_reasons"]["non_elementary"]
        .as_u64()
        .unwrap();
    assert_eq!(
        faces + non_elementary,
        surfaces,
        "every elementary surface is a face: {}",
        rep["step_skipped_reasons"]
    );
    if let Some((n, bad, valid)) = marr_testkit::occ_face_validity(&out.join("model.step"), true) {
        assert!(
            n >= faces as usize && bad == 0 && valid,
            "OCC: {n} faces, {bad} invalid, shape valid {valid}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A `.conf` whose name for a view is misspelt: the view is placed by global alignment,
/// and `merge` says so (naming the view and what the file lists) before merging.
#[test]
fn merge_warns_about_views_the_pose_file_does_not_name() {
    let Some(d) = data_path("stanford-bunny/data") else {
        return;
    };
    let dir = temp_dir("cli-merge-typo");
    let conf = std::fs::read_to_string(d.join("bun.conf")).unwrap();
    let typo = dir.join("typo.conf");
    std::fs::write(&typo, conf.replace("bun045.ply", "bun045x.ply")).unwrap();
    let out = marr(&[
        "merge",
        s(&d.join("bun000.ply")),
        s(&d.join("bun045.ply")),
        "--poses",
        s(&typo),
        "--out",
        s(&dir.join("m.ply")),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("no pose for bun045.ply") && err.contains("bun045x.ply"),
        "warns and lists the file's names: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--aligned` into a format that cannot hold a point cloud is refused before ICP runs.
#[test]
fn register_refuses_an_aligned_output_that_cannot_hold_a_cloud() {
    let Some(d) = data_path("stanford-bunny/data") else {
        return;
    };
    let dir = temp_dir("cli-aligned-stl");
    for ext in ["stl", "vtk", "png"] {
        let out = dir.join(format!("a.{ext}"));
        let err = fails(&[
            "register",
            s(&d.join("bun045.ply")),
            s(&d.join("bun000.ply")),
            "--aligned",
            s(&out),
        ]);
        assert!(
            err.contains(".ply, .pcd"),
            "{ext}: names usable formats: {err}"
        );
        assert!(!out.exists(), "{ext}: nothing written");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Millimetre clouds: without `--unit` the register command warns that they span hundreds
/// of "metres"; with `--unit mm` the global path reads them in millimetres too (it used to
/// ignore `--unit`) and recovers bun045 -> bun000 (about 34 deg) to within 2 deg.
#[test]
fn register_reads_millimetre_clouds_with_unit_mm_on_both_paths() {
    let Some(d) = data_path("stanford-bunny/data") else {
        return;
    };
    let dir = temp_dir("cli-register-mm");
    let to_mm_xyz = |name: &str| {
        let text = std::fs::read_to_string(d.join(name)).unwrap();
        let body = text.split("end_header").nth(1).unwrap();
        let n: usize = text
            .lines()
            .find_map(|l| l.trim().strip_prefix("element vertex "))
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        let out: String = body
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .take(n)
            .map(|l| {
                let v: Vec<f64> = l
                    .split_whitespace()
                    .take(3)
                    .map(|x| x.parse().unwrap())
                    .collect();
                format!("{} {} {}\n", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3)
            })
            .collect();
        let p = dir.join(name.replace(".ply", "_mm.xyz"));
        std::fs::write(&p, out).unwrap();
        p
    };
    let (src, dst) = (to_mm_xyz("bun045.ply"), to_mm_xyz("bun000.ply"));
    let out = marr(&["register", s(&src), s(&dst)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--unit mm"), "hints at the unit: {err}");
    let v = json(&[
        "register",
        s(&src),
        s(&dst),
        "--global",
        "--unit",
        "mm",
        "--json",
    ]);
    let m = &v["target_from_source"];
    let r00 = m[0][0].as_f64().unwrap();
    let (r11, r22) = (m[1][1].as_f64().unwrap(), m[2][2].as_f64().unwrap());
    let angle = ((r00 + r11 + r22 - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    // bun.conf: bun045 is turned 34.3 deg about y from bun000.
    assert!(
        (angle - 34.3).abs() < 2.0,
        "rotation {angle:.2} deg, bun.conf 34.3: {v}"
    );
    let t = m[0][3].as_f64().unwrap().abs() + m[2][3].as_f64().unwrap().abs();
    assert!(t < 0.2, "translation in metres (read as mm), got {t}: {v}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `marr recognize` end to end: a database of two parts, a scan of one of them recognised
/// (exit 0) with its pose, a part not in the database rejected (exit 1, "object": null),
/// and bad input refused (exit 2).
#[test]
fn recognize_names_a_scanned_part_and_rejects_an_unknown_one() {
    let dir = temp_dir("cli-recognize");
    let db = dir.join("r.sqlite");
    for part in ["l-bracket", "stepped-shaft"] {
        ok(&["db", "add", part, "--views", "60", "--db", s(&db)]);
    }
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
    let out = marr(&[
        "recognize",
        s(&q),
        "--db",
        s(&db),
        "--json",
        "--out",
        s(&dir.join("rec")),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(out.status.code(), Some(0), "{v}");
    assert_eq!(v["object"], "l-bracket", "{v}");
    assert_eq!(v["sensor_from_model"].as_array().map(|a| a.len()), Some(4));
    assert!(v["examined_views"].as_u64().unwrap() <= v["database_views"].as_u64().unwrap());
    assert!(v["candidates"][0]["score"].as_f64().unwrap() > 0.5, "{v}");
    assert!(dir.join("rec/recognized.png").exists());
    // A small query's picture is enlarged to 480 px on its long side.
    let small = dir.join("small.pcd");
    let pose = "30,40,0.25";
    ok(&[
        "scan",
        "l-bracket",
        "--sensor",
        "pinhole",
        "--pose",
        pose,
        "--size",
        "160x120",
        "--out",
        s(&small),
    ]);
    let _ = marr(&[
        "recognize",
        s(&small),
        "--db",
        s(&db),
        "--out",
        s(&dir.join("rec_small")),
    ]);
    let pic = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(dir.join("rec_small/recognized.png")).unwrap(),
    ))
    .read_info()
    .unwrap();
    let (pw, ph) = (pic.info().width, pic.info().height);
    assert_eq!((pw, ph), (480, 360), "recognized.png of a 160 x 120 query");
    // Not in the database: exit 1 and a null object with the nearest candidates.
    let t = dir.join("t.pcd");
    ok(&[
        "scan",
        "block-round-pocket",
        "--sensor",
        "pinhole",
        "--pose",
        "30,40,0.25",
        "--out",
        s(&t),
    ]);
    let out = marr(&["recognize", s(&t), "--db", s(&db), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(out.status.code(), Some(1), "{v}");
    assert!(v["object"].is_null(), "{v}");
    // Errors: exit 2.
    let out = marr(&["recognize", s(&q), "--db", s(&dir.join("missing.sqlite"))]);
    assert_eq!(out.status.code(), Some(2));
    let mesh = dir.join("m.stl");
    std::fs::write(
        &mesh,
        "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n",
    )
    .unwrap();
    let out = marr(&["recognize", s(&mesh), "--db", s(&db)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("mesh"));
}

/// Issue 14 item 7: `segment`, `estimate-tau` and `eval-seg` take unorganised clouds.
#[test]
fn segment_estimate_tau_and_eval_seg_take_unorganised_clouds() {
    let (Some(milk), Some(plane)) = (
        data_path("pcl-test/milk.pcd"),
        data_path("pcl-test/sac_plane_test.pcd"),
    ) else {
        return;
    };
    let dir = temp_dir("cli-segment-cloud");
    let out = dir.join("milk");
    let human = ok(&["segment", s(&milk), "--out", s(&out)]);
    assert!(
        human.contains("unorganised") && human.contains("measured"),
        "says it is a cloud and where tau came from: {human}"
    );
    assert!(out.join("segments.ply").is_file() && out.join("report.json").is_file());
    assert!(
        !out.join("labels.png").exists(),
        "no pixel pictures for a cloud"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["tau"]["source"], "measured", "{report}");
    let regions = report["regions"].as_array().unwrap();
    assert!(
        regions.len() >= 6,
        "a carton has at least 6 faces in view: {report}"
    );
    assert!(regions.iter().all(|r| r["points"].as_u64().unwrap() > 0));
    // The labelled cloud scored against itself: every region correct.
    let seg = out.join("segments.ply");
    let v = json(&["eval-seg", "--gt", s(&seg), "--seg", s(&seg), "--json"]);
    let sc = &v["scores"];
    assert_eq!(sc["correct"], sc["gt_regions"], "{sc}");
    assert_eq!(v["height"], 1, "point labels: {v}");
    // PCL's RANSAC plane test cloud as a calibration plane.
    let t = json(&["estimate-tau", s(&plane), "--json"]);
    let tau = t["tau_m"].as_f64().unwrap();
    assert!(tau > 0.0 && tau.is_finite(), "{t}");
    assert_eq!(t["n_points"], 3283, "{t}");
}
