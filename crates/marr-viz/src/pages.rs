//! The `index.html` report pages of `marr segment`, `marr register --report` and
//! `marr merge --report` (and the page files `recognize --out` and `ecv` write): a page's
//! files as bytes ([`report_page_files`], for the caller to write into its staged output
//! directory) and the 3D scenes of each command's result.
//!
//! A page is `index.html` ([`crate::report_page`]: facts, pictures linked full
//! size, one 3D view, the files of the folder linked by name), its view's data script
//! `view.js` and the viewer's assets ([`crate::viewer::ASSET_FILES`]); the whole
//! folder opens offline. Points are decimated for display to the scene's point budget
//! ([`crate::viewer::DEFAULT_POINT_BUDGET`] unless the caller sets another), as
//! `marr view` does.
//!
//! Nothing here computes a result: the scenes show what the pipelines returned. The one
//! geometric step is for display only: [`segment_scene`]'s surfaces layer puts each
//! labelled pixel on its region's fitted surface ([`marr_segment::specialize::Specialised::project`])
//! and joins neighbouring pixels of one region into triangles, so the fitted surfaces are
//! seen bounded by the pixels they explain.

use crate::legend::LegendEntry;
use crate::report_page::{report_page, ReportPicture};
use crate::view_files::{view_files, ViewFiles};
use crate::viewer::{ColorValues, Coloring, Layer, LayerGeometry, Legend, ViewFrame, ViewerScene};
use crate::{label_color, ColorMap, VizError};
use marr_geom::{Isometry3, Point3, PointCloud, RangeImage};
use marr_segment::brep::Brep;

/// The id of a report page's one 3D view: its data file is `view.js`.
pub const PAGE_VIEW_ID: &str = "view";

/// Every file [`report_page_files`] returns (the page, its view's data and the viewer's
/// assets), for checking an output directory before the work.
pub fn page_file_names() -> Vec<String> {
    std::iter::once("index.html".to_string())
        .chain(ViewFiles::names(&[PAGE_VIEW_ID]))
        .collect()
}

/// What a report page shows.
#[derive(Debug, Clone)]
pub struct ReportPage<'a> {
    /// Its title.
    pub title: String,
    /// (what, value) lines; a value may hold line breaks (shown as such).
    pub facts: Vec<(String, String)>,
    /// The PNGs beside it, shown 380 px wide and linked full size.
    pub pictures: Vec<ReportPicture>,
    /// The 3D view's heading.
    pub heading: String,
    /// The 3D view.
    pub scene: &'a ViewerScene,
    /// The other files of the folder, linked by name.
    pub files: Vec<String>,
}

/// The files of `page` as `(name, bytes)`: the viewer's assets, `view.js` and `index.html`
/// (the names of [`page_file_names`]). The page lists `page.files` and three.js's licence.
///
/// # Errors
/// [`VizError::Viewer`] for a scene whose layers are inconsistent (colour or label counts).
pub fn report_page_files(page: &ReportPage<'_>) -> Result<Vec<(String, Vec<u8>)>, VizError> {
    let vf = view_files(&[(PAGE_VIEW_ID, page.scene)])?;
    // The folder's files are all linked: the data and viewer scripts by the page's script
    // tags, three.js's licence in the list.
    let mut files = page.files.clone();
    let licence = crate::viewer::ASSET_FILES[2].0.to_string();
    if !files.contains(&licence) {
        files.push(licence);
    }
    let html = report_page(
        &page.title,
        &page.facts,
        &page.pictures,
        &[(page.heading.clone(), vf.fragments[0].clone())],
        &files,
    );
    let mut files = vf.files;
    files.push(("index.html".to_string(), html.into_bytes()));
    Ok(files)
}

/// The colour of view `k` (0-based) in the register and merge pages: the label palette's
/// colour `k + 1`.
fn view_color(k: usize) -> [u8; 3] {
    label_color(k as u32 + 1).0
}

/// Bounding-box diagonal of the finite points (metres; 1 when there is none).
fn diagonal<'a>(points: impl IntoIterator<Item = &'a Point3<f64>>) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        if p.coords.iter().all(|c| c.is_finite()) {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    let d = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    if d.is_finite() && d > 0.0 {
        d
    } else {
        1.0
    }
}

/// A categorical colouring named `name`, one colour per element from `labels` by the label
/// palette (0 = black), with the legend `entries`; per triangle when `per_face`.
fn label_coloring(
    name: &str,
    labels: &[u32],
    entries: Vec<LegendEntry>,
    per_face: bool,
) -> Coloring {
    let colors: Vec<[u8; 3]> = labels.iter().map(|&l| label_color(l).0).collect();
    Coloring {
        name: name.to_string(),
        values: if per_face {
            ColorValues::PerFace(colors)
        } else {
            ColorValues::PerVertex(colors)
        },
        legend: Some(Legend::Categorical(entries)),
    }
}

/// The legend of segment labels: `0 (no surface)` when present, then `LABEL KIND` per
/// label present (`kind_of` names the surface of a label).
fn segment_legend(labels: &[u32], kind_of: impl Fn(u32) -> &'static str) -> Vec<LegendEntry> {
    let present: std::collections::BTreeSet<u32> = labels.iter().copied().collect();
    let mut entries: Vec<LegendEntry> = present
        .iter()
        .take(crate::viewer::MAX_LEGEND_ENTRIES)
        .map(|&l| {
            let text = if l == 0 {
                "0 (no surface)".to_string()
            } else {
                format!("{l} {}", kind_of(l))
            };
            LegendEntry::new(label_color(l).0, text)
        })
        .collect();
    if present.len() > crate::viewer::MAX_LEGEND_ENTRIES {
        entries.push(LegendEntry::new(
            [220, 220, 220],
            format!(
                "... and {} more",
                present.len() - crate::viewer::MAX_LEGEND_ENTRIES
            ),
        ));
    }
    entries
}

/// The 3D view of `marr segment` on a range image, in the sensor frame as the sensor saw
/// it: the valid pixels' points coloured by `segment` (label and surface kind in the
/// legend, 0 = no surface, black) or by depth `z`; the B-rep surfaces (hidden at first):
/// each labelled pixel put on its region's fitted surface and neighbouring pixels of one
/// region joined into two triangles per grid cell, coloured by `segment` or shaded; and
/// the B-rep curves (intersection and boundary edges, hole circles) as dark lines. Picking
/// reports the label. `labels` holds one label per pixel, row-major.
pub fn segment_scene(title: &str, image: &RangeImage, labels: &[u32], brep: &Brep) -> ViewerScene {
    let kind_of = |l: u32| {
        brep.surfaces
            .iter()
            .find(|s| s.label == l)
            .map_or("region", |s| s.surface.kind())
    };
    let mut scene = ViewerScene::new(title, ViewFrame::Optical);
    // The valid pixels, coloured by segment.
    let mut pts = Vec::new();
    let mut labs = Vec::new();
    for (i, p) in image.points.iter().enumerate() {
        if image.valid.get(i) == Some(&true) {
            pts.push(*p);
            labs.push(labels.get(i).copied().unwrap_or(0));
        }
    }
    let legend = segment_legend(&labs, kind_of);
    let z: Vec<f64> = pts.iter().map(|p| p.z).collect();
    let mut points = Layer::points("range image points", pts)
        .with_coloring(label_coloring("segment", &labs, legend, false))
        .with_coloring(Coloring::scalar("z", &z, ColorMap::Turbo, "m"));
    points.labels = Some(labs);
    scene.push(points);
    // The fitted surfaces over their regions.
    let (w, h) = if labels.len() == image.width * image.height {
        (image.width, image.height)
    } else {
        (0, 0)
    };
    let mut vertex_of = vec![u32::MAX; w * h];
    let mut vertices = Vec::new();
    for (i, &l) in labels.iter().enumerate().take(w * h) {
        if l == 0 || image.valid.get(i) != Some(&true) {
            continue;
        }
        let Some(s) = brep.surfaces.iter().find(|s| s.label == l) else {
            continue;
        };
        if let Some(q) = s.surface.project(&image.points[i]) {
            if q.coords.iter().all(|c| c.is_finite()) {
                vertex_of[i] = vertices.len() as u32;
                vertices.push(q);
            }
        }
    }
    let mut faces = Vec::new();
    let mut face_labels = Vec::new();
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            let (a, b, c, d) = (
                y * w + x,
                y * w + x + 1,
                (y + 1) * w + x,
                (y + 1) * w + x + 1,
            );
            let l = labels[a];
            for tri in [[a, c, b], [b, c, d]] {
                if tri
                    .iter()
                    .all(|&i| vertex_of[i] != u32::MAX && labels[i] == l)
                {
                    faces.push(tri.map(|i| vertex_of[i]));
                    face_labels.push(l);
                }
            }
        }
    }
    if !faces.is_empty() {
        let legend = segment_legend(&face_labels, kind_of);
        scene.push(Layer {
            name: "B-rep surfaces (fitted, over their pixels)".to_string(),
            geometry: LayerGeometry::Triangles { vertices, faces },
            colorings: vec![
                label_coloring("segment", &face_labels, legend, true),
                Coloring::uniform("shaded", [200, 200, 205], "B-rep surfaces (shaded)"),
            ],
            labels: Some(face_labels),
            visible: false,
        });
    }
    // The B-rep curves.
    let segments: Vec<[Point3<f64>; 2]> = brep
        .curves
        .iter()
        .flat_map(|c| c.points.windows(2).map(|w| [w[0], w[1]]))
        .collect();
    if !segments.is_empty() {
        scene.push(Layer {
            name: "B-rep curves".to_string(),
            geometry: LayerGeometry::Lines(segments),
            colorings: vec![Coloring::uniform(
                "segment",
                [30, 30, 30],
                "B-rep curves (edges, hole circles)",
            )],
            labels: None,
            visible: true,
        });
    }
    scene
}

/// The 3D view of `marr segment` on an unorganised cloud: its points coloured by
/// `segment` (label and surface kind in the legend, 0 = no surface) or by `z`; `kinds`
/// gives the surface kind of each label (`(label, kind)`).
pub fn cloud_segment_scene(
    title: &str,
    cloud: &PointCloud,
    labels: &[u32],
    kinds: &[(u32, &'static str)],
) -> ViewerScene {
    let optical = cloud.viewpoint.is_some_and(|v| v != Isometry3::identity());
    let mut scene = ViewerScene::new(
        title,
        if optical {
            ViewFrame::Optical
        } else {
            ViewFrame::ZUp
        },
    );
    let kind_of = |l: u32| {
        kinds
            .iter()
            .find(|(k, _)| *k == l)
            .map_or("region", |(_, kind)| *kind)
    };
    let legend = segment_legend(labels, kind_of);
    let z: Vec<f64> = cloud.points.iter().map(|p| p.z).collect();
    let mut layer = Layer::points("segmented points", cloud.points.clone())
        .with_coloring(label_coloring("segment", labels, legend, false))
        .with_coloring(Coloring::scalar("z", &z, ColorMap::Turbo, "m"));
    layer.labels = Some(labels.to_vec());
    scene.push(layer);
    scene
}

/// Distance of each point to the nearest finite point of `target` (metres; NaN when the
/// target has none).
fn nearest_distances(points: &[Point3<f64>], target: &[Point3<f64>]) -> Vec<f64> {
    let finite: Vec<Point3<f64>> = target
        .iter()
        .filter(|p| p.coords.iter().all(|c| c.is_finite()))
        .copied()
        .collect();
    match marr_geom::neighbors::KdIndex::build(&finite) {
        Ok(index) if !index.is_empty() => points
            .iter()
            .map(|p| {
                if p.coords.iter().all(|c| c.is_finite()) {
                    index.nearest(p).dist_sq.sqrt()
                } else {
                    f64::NAN
                }
            })
            .collect(),
        _ => vec![f64::NAN; points.len()],
    }
}

/// One input of [`registration_scene`]: a cloud's name and points (metres).
#[derive(Debug, Clone, Copy)]
pub struct NamedPoints<'a> {
    /// Its name (the file name).
    pub name: &'a str,
    /// Its points.
    pub points: &'a [Point3<f64>],
}

/// The 3D view of `marr register`, in the target's frame: the target, the source before
/// registration (at `target_from_initial`, the starting pose: the identity or `--init`;
/// hidden at first) and after it (at `target_from_source`), each in its own colour
/// (colouring `view`, named in the legend); the source after can also be coloured by
/// `error`, the distance to the nearest target point (m). Axes mark the target's frame and
/// the found pose. `frame` is how the camera starts.
pub fn registration_scene(
    title: &str,
    source: NamedPoints<'_>,
    target: NamedPoints<'_>,
    target_from_initial: &Isometry3<f64>,
    target_from_source: &Isometry3<f64>,
    frame: ViewFrame,
) -> ViewerScene {
    let mut scene = ViewerScene::new(title, frame);
    let before: Vec<Point3<f64>> = source
        .points
        .iter()
        .map(|p| target_from_initial * p)
        .collect();
    let after: Vec<Point3<f64>> = source
        .points
        .iter()
        .map(|p| target_from_source * p)
        .collect();
    let error = nearest_distances(&after, target.points);
    let diag = diagonal(target.points.iter().chain(&after));
    let t_name = format!("target {}", target.name);
    let b_name = format!("source {} before (initial pose)", source.name);
    let a_name = format!("source {} after (found pose)", source.name);
    scene
        .push(
            Layer::points(&t_name, target.points.to_vec()).with_coloring(Coloring::uniform(
                "view",
                view_color(1),
                &t_name,
            )),
        )
        .push(
            Layer::points(&b_name, before)
                .with_coloring(Coloring::uniform("view", view_color(2), &b_name))
                .hidden(),
        )
        .push(
            Layer::points(&a_name, after)
                .with_coloring(Coloring::uniform("view", view_color(0), &a_name))
                .with_coloring(Coloring::scalar("error", &error, ColorMap::Turbo, "m")),
        )
        .push(Layer::pose_axes(
            "target frame",
            &Isometry3::identity(),
            0.15 * diag,
        ))
        .push(Layer::pose_axes(
            "source frame at the found pose",
            target_from_source,
            0.15 * diag,
        ));
    scene
}

/// One view of [`merge_scene`]: its name, its points in its own frame (metres) and its
/// final `world_from_view` pose.
#[derive(Debug, Clone, Copy)]
pub struct PlacedView<'a> {
    /// Its name (the file name).
    pub name: &'a str,
    /// Its points, in the view's frame.
    pub points: &'a [Point3<f64>],
    /// Its final pose.
    pub world_from_view: &'a Isometry3<f64>,
}

/// The 3D view of `marr merge`, in the world frame: each view's points at its final pose in
/// its own colour (colouring `view`, the file names in the legend), the axes of each view's
/// pose (hidden at first), and the merged model (hidden at first) coloured by `view` (the
/// view each point's voxel came from most, the model's labels as `marr_register::multiview`
/// sets them: the 0-based view index) or by `z`.
pub fn merge_scene(title: &str, views: &[PlacedView<'_>], model: &PointCloud) -> ViewerScene {
    let mut scene = ViewerScene::new(title, ViewFrame::ZUp);
    let diag = diagonal(&model.points);
    for (k, v) in views.iter().enumerate() {
        let placed: Vec<Point3<f64>> = v.points.iter().map(|p| v.world_from_view * p).collect();
        scene.push(
            Layer::points(&format!("{} at its pose", v.name), placed)
                .with_coloring(Coloring::uniform("view", view_color(k), v.name)),
        );
    }
    for v in views {
        scene.push(
            Layer::pose_axes(&format!("{} pose", v.name), v.world_from_view, 0.1 * diag).hidden(),
        );
    }
    let view_of: Vec<u32> = match &model.labels {
        Some(l) if l.len() == model.len() => l.iter().map(|&i| i + 1).collect(),
        _ => vec![0; model.len()],
    };
    let entries: Vec<LegendEntry> = views
        .iter()
        .enumerate()
        .map(|(k, v)| LegendEntry::new(view_color(k), v.name))
        .collect();
    let z: Vec<f64> = model.points.iter().map(|p| p.z).collect();
    scene.push(
        Layer::points(
            &format!("merged model ({} points)", model.len()),
            model.points.clone(),
        )
        .with_coloring(label_coloring("view", &view_of, entries, false))
        .with_coloring(Coloring::scalar("z", &z, ColorMap::Turbo, "m"))
        .hidden(),
    );
    scene
}

/// The 4 x 4 matrix `m` as four lines of bracketed rows (8 decimals), for a page's facts.
pub fn matrix_text(m: &[[f64; 4]; 4]) -> String {
    m.iter()
        .map(|r| {
            format!(
                "[{:>12.8} {:>12.8} {:>12.8} {:>12.8}]",
                r[0], r[1], r[2], r[3]
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// `"3 plane, 1 cylinder"`: how many of each kind, in name order.
pub fn kind_counts<'a>(kinds: impl IntoIterator<Item = &'a str>) -> String {
    let mut n: std::collections::BTreeMap<&str, usize> = Default::default();
    for k in kinds {
        *n.entry(k).or_default() += 1;
    }
    if n.is_empty() {
        return "none".to_string();
    }
    n.iter()
        .map(|(k, c)| format!("{c} {k}"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn page_files_match_their_names() {
        let mut scene = ViewerScene::new("t", ViewFrame::ZUp);
        scene.push(Layer::points("p", vec![Point3::origin(); 3]));
        let files = report_page_files(&ReportPage {
            title: "t".into(),
            facts: vec![("pose".into(), matrix_text(&[[1.0; 4]; 4]))],
            pictures: vec![],
            heading: "h".into(),
            scene: &scene,
            files: vec!["a.json".into()],
        })
        .unwrap();
        let mut got: Vec<String> = files.iter().map(|(n, _)| n.clone()).collect();
        let mut want = page_file_names();
        got.sort();
        want.sort();
        assert_eq!(got, want);
        let html = String::from_utf8(files.last().unwrap().1.clone()).unwrap();
        assert!(html.contains("<a href=\"a.json\">a.json</a>"));
        assert_eq!(
            kind_counts(["plane", "cylinder", "plane"]),
            "1 cylinder, 2 plane"
        );
        assert_eq!(kind_counts([]), "none");
    }

    #[test]
    fn segment_scenes_put_pixels_on_their_surfaces_and_join_only_one_region() {
        use marr_segment::specialize::Specialised;
        // A 3 x 2 image: pixels 0, 1, 3, 4 are region 1 (a plane z = 1 the points lie 1 cm
        // off), pixels 2 and 5 region 2 without a B-rep surface.
        let mut image = RangeImage::new(
            3,
            2,
            marr_geom::SensorModel::Pinhole(marr_geom::PinholeIntrinsics::PRIMESENSE),
        );
        for y in 0..2 {
            for x in 0..3 {
                let i = y * 3 + x;
                image.points[i] = Point3::new(x as f64 * 0.01, y as f64 * 0.01, 1.01);
                image.valid[i] = true;
            }
        }
        let labels = [1, 1, 2, 1, 1, 2];
        let mut brep = Brep::default();
        brep.surfaces.push(marr_segment::brep::BrepSurface {
            id: 0,
            label: 1,
            surface: Specialised::Plane {
                normal: marr_geom::UnitVector3::new_normalize(marr_geom::Vector3::z()),
                d: 1.0,
            },
            class: marr_segment::specialize::QuadricClass::Plane,
            specialised: true,
            area_px: 4,
            rms_m: 0.01,
            max_m: 0.01,
        });
        let scene = segment_scene("s", &image, &labels, &brep);
        let pts = &scene.layers[0];
        assert_eq!(pts.labels.as_deref(), Some(&labels[..]));
        let LayerGeometry::Triangles { vertices, faces } = &scene.layers[1].geometry else {
            panic!("the surfaces are triangles")
        };
        assert_eq!(vertices.len(), 4, "region 1's pixels, on its plane");
        assert!(vertices.iter().all(|v| (v.z - 1.0).abs() < 1e-12));
        assert_eq!(faces.len(), 2, "one cell of region 1, none across regions");
        let Some(Legend::Categorical(e)) = &pts.colorings[0].legend else {
            panic!("a legend")
        };
        let names: Vec<&str> = e.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["1 plane", "2 region"]);
        scene.to_data_script("s").unwrap();
    }

    #[test]
    fn registration_and_merge_scenes_place_the_points() {
        let src = [Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0)];
        let tgt = [Point3::new(0.0, 0.0, 1.0), Point3::new(1.0, 0.0, 1.0)];
        let pose = Isometry3::translation(0.0, 0.0, 1.0);
        let scene = registration_scene(
            "r",
            NamedPoints {
                name: "s.ply",
                points: &src,
            },
            NamedPoints {
                name: "t.ply",
                points: &tgt,
            },
            &Isometry3::identity(),
            &pose,
            ViewFrame::ZUp,
        );
        let LayerGeometry::Points(after) = &scene.layers[2].geometry else {
            panic!("points")
        };
        assert_eq!(after[1], tgt[1], "the source after is at the found pose");
        let error = scene.layers[2]
            .colorings
            .iter()
            .find(|c| c.name == "error")
            .unwrap();
        let Some(Legend::Ramp { unit, .. }) = &error.legend else {
            panic!("a ramp")
        };
        assert_eq!(unit, "m");
        assert!(!scene.layers[1].visible, "the source before starts hidden");
        scene.to_data_script("r").unwrap();

        let mut model = PointCloud::from_points(tgt.to_vec());
        model.labels = Some(vec![0, 1]);
        let scene = merge_scene(
            "m",
            &[
                PlacedView {
                    name: "a.ply",
                    points: &src,
                    world_from_view: &pose,
                },
                PlacedView {
                    name: "b.ply",
                    points: &tgt,
                    world_from_view: &Isometry3::identity(),
                },
            ],
            &model,
        );
        let LayerGeometry::Points(a) = &scene.layers[0].geometry else {
            panic!("points")
        };
        assert_eq!(a[0], tgt[0], "view a at its pose");
        let last = scene.layers.last().unwrap();
        let ColorValues::PerVertex(c) = &last.colorings[0].values else {
            panic!("per vertex")
        };
        assert_eq!(
            c[1],
            view_color(1),
            "model point of view 1 in view 1's colour"
        );
        scene.to_data_script("m").unwrap();
    }
}
