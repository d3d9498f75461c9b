//! `marr view` and the 3D views of the HTML reports: scenes of what marr reads, and the
//! files of a page that shows them ([`marr_viz::viewer`] over the vendored three.js).
//!
//! A page folder holds the page, one data script per view (`{id}.js`) and the viewer's
//! assets ([`marr_viz::viewer::ASSET_FILES`]); it opens offline, from the folder, in any
//! browser with WebGL.

use crate::render::viewer::{viewer_page, Coloring, Layer, ViewFrame, ViewerScene};
use crate::render::{label_color, VizError};
use marr_geom::{Isometry3, Point3, PointCloud};
use marr_io::Geometry;
pub use marr_viz::view_files::{view_files, ViewFiles};

/// One input of [`scene_of_geometries`]: what was read and how to name and link it.
#[derive(Debug, Clone, Copy)]
pub struct ViewInput<'a> {
    /// Layer name (the file name).
    pub name: &'a str,
    /// Link to the full data from the page (a relative path or a `file://` URL).
    pub href: &'a str,
    /// The geometry as read (metres, in the file's frame).
    pub geometry: &'a Geometry,
}

/// A scene of everything read, one layer per input in its own coordinates (metres, as
/// stored): a cloud or a range image's valid pixels as points ([`Layer::from_cloud`]: its
/// colours, labels, scalars, normals and z), a mesh as triangles ([`Layer::from_mesh`]),
/// the sensor pose of a cloud or range image as axes when it is not the identity (a tenth
/// of the data's bounding-box diagonal long), and, for more than one input, a `view`
/// colouring giving each input its own colour. The camera starts as the sensor saw the data
/// ([`ViewFrame::Optical`]) when any input is a range image or a cloud with a viewpoint
/// other than the identity (PCD files always carry one), else obliquely from above with z
/// up. Every input is linked as full data.
pub fn scene_of_geometries(
    title: &str,
    inputs: &[ViewInput<'_>],
    point_budget: usize,
) -> ViewerScene {
    let optical = inputs.iter().any(|i| match i.geometry {
        Geometry::Range(_) => true,
        Geometry::Cloud(c) => c.viewpoint.is_some_and(|v| v != Isometry3::identity()),
        Geometry::Mesh(_) => false,
    });
    let mut scene = ViewerScene::new(
        title,
        if optical {
            ViewFrame::Optical
        } else {
            ViewFrame::ZUp
        },
    );
    scene.point_budget = point_budget;
    let diag = diagonal(inputs);
    for (k, input) in inputs.iter().enumerate() {
        let (mut layer, pose) = match input.geometry {
            Geometry::Cloud(c) => (Layer::from_cloud(input.name, c), c.viewpoint),
            Geometry::Range(r) => (
                Layer::from_cloud(input.name, &r.to_cloud()),
                Some(r.world_from_sensor),
            ),
            Geometry::Mesh(m) => (Layer::from_mesh(input.name, m), None),
        };
        if inputs.len() > 1 {
            layer = layer.with_coloring(Coloring::uniform(
                "view",
                label_color(k as u32 + 1).0,
                input.name,
            ));
        }
        scene.push(layer);
        if let Some(p) = pose.filter(|p| *p != Isometry3::identity()) {
            scene.push(Layer::pose_axes(
                &format!("{} sensor pose", input.name),
                &p,
                0.1 * diag,
            ));
        }
        scene.link(input.href, input.name);
    }
    scene
}

/// Bounding-box diagonal of the finite points of all inputs (metres; 1 when there is none).
fn diagonal(inputs: &[ViewInput<'_>]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut add = |p: &Point3<f64>| {
        if p.coords.iter().all(|c| c.is_finite()) {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    };
    for i in inputs {
        match i.geometry {
            Geometry::Cloud(PointCloud { points, .. }) => points.iter().for_each(&mut add),
            Geometry::Range(r) => r
                .points
                .iter()
                .zip(&r.valid)
                .filter(|(_, v)| **v)
                .for_each(|(p, _)| add(p)),
            Geometry::Mesh(m) => m.vertices.iter().for_each(&mut add),
        }
    }
    let d = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    if d.is_finite() && d > 0.0 {
        d
    } else {
        1.0
    }
}

/// A standalone page (`index.html`, put first in the files) of one view of `scene`, for
/// `marr view`.
///
/// # Errors
/// As [`view_files`].
pub fn view_page(scene: &ViewerScene) -> Result<ViewFiles, VizError> {
    let mut files = view_files(&[("view", scene)])?;
    let html = viewer_page(&scene.title, &[(String::new(), files.fragments[0].clone())]);
    files
        .files
        .insert(0, ("index.html".to_string(), html.into_bytes()));
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{RangeImage, TriangleMesh};

    #[test]
    fn scenes_have_a_layer_per_input_view_colours_and_pose_axes() {
        let mut cloud = PointCloud::from_points(vec![Point3::new(0.0, 0.0, 1.0); 4]);
        cloud.viewpoint = Some(Isometry3::translation(0.0, 0.0, -1.0));
        let mesh = TriangleMesh {
            vertices: vec![
                Point3::origin(),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
            ],
            faces: vec![[0, 1, 2]],
            ..Default::default()
        };
        let (a, b) = (Geometry::Cloud(cloud), Geometry::Mesh(mesh));
        let scene = scene_of_geometries(
            "t",
            &[
                ViewInput {
                    name: "a.pcd",
                    href: "a.pcd",
                    geometry: &a,
                },
                ViewInput {
                    name: "b.stl",
                    href: "b.stl",
                    geometry: &b,
                },
            ],
            100,
        );
        let names: Vec<&str> = scene.layers.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["a.pcd", "a.pcd sensor pose", "b.stl"]);
        assert_eq!(scene.frame, ViewFrame::Optical, "a cloud with a viewpoint");
        assert!(scene.layers[0].colorings.iter().any(|c| c.name == "view"));
        assert_eq!(scene.links.len(), 2);
        assert_eq!(scene.point_budget, 100);
        let files = view_page(&scene).unwrap();
        let names: Vec<&str> = files.files.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "index.html",
                "three-viewer.js",
                "marr-viewer.js",
                "three-LICENSE.txt",
                "view.js"
            ]
        );
        assert_eq!(ViewFiles::names(&["view"]), names[1..]);
        assert_eq!(files.data[0].shown_points, 4);
    }

    #[test]
    fn an_empty_range_image_views_without_panic() {
        let r = Geometry::Range(RangeImage::new(
            4,
            3,
            marr_geom::SensorModel::Pinhole(marr_geom::PinholeIntrinsics::PRIMESENSE),
        ));
        let scene = scene_of_geometries(
            "e",
            &[ViewInput {
                name: "e",
                href: "e",
                geometry: &r,
            }],
            10,
        );
        let files = view_page(&scene).unwrap();
        assert_eq!(files.data[0].total_points, 0);
    }
}
