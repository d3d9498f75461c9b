//! The interactive 3D viewer of marr's HTML pages: a scene model (layers of points,
//! triangles and line segments, each with per-element colourings and their legends, pose
//! axes as line layers) and its emission as a data script plus the HTML that shows it in a
//! WebGL view (three.js, vendored in `assets/`, see `assets/README.md`).
//!
//! **In**: [`ViewerScene`] of [`Layer`]s in metres (any one frame the caller names; pose
//! axes drawn with [`Layer::pose_axes`] from a `frame_from_pose` isometry). **Out**:
//! [`ViewerData`] (the text of a `<script>` data file and what was shown), the HTML
//! fragment of one view ([`viewer_fragment`]), a standalone page ([`viewer_page`]) and the
//! files every page needs beside it ([`ASSET_FILES`]). Writing the files is the caller's job
//! (the facade and the CLI write through `marr-io`), so nothing here touches the disk.
//!
//! ## Display budget
//! A page shows at most [`ViewerScene::point_budget`] points (default
//! [`DEFAULT_POINT_BUDGET`] = 250,000) over all its point layers: when the finite points of
//! all point layers exceed it, each layer keeps the share `budget * n_layer / n_total`
//! (rounded down), evenly spaced through its points in their stored order, so the
//! decimation is deterministic. Meshes of more than [`ViewerScene::face_budget`] triangles
//! (default [`DEFAULT_FACE_BUDGET`] = 1,000,000) are shown as their vertices, which then
//! count against the point budget. Points with a NaN or infinite coordinate are dropped
//! from the display (and counted in [`ViewerData::dropped_non_finite`]), as are triangles
//! and segments touching one. The page states the budget and the numbers shown, and links
//! the full data ([`ViewerScene::links`]).
//!
//! ## Why the data is a script
//! Chromium blocks `fetch()` and ES modules on pages opened from `file://`, and reports must
//! open offline from a folder. So the viewer and three.js are classic scripts, and a scene
//! is a script setting `window.MARR_SCENES[id]` with base64 little-endian `Float32` (xyz in
//! metres, relative to [`ViewerData::origin`] so that `f32` keeps sub-millimetre precision
//! far from the origin) and `Uint8` RGB arrays.
//!
//! ## Test hooks
//! Pages record JavaScript errors and `console.error` calls into the `data-errors`
//! attribute of `<html>` and a `#marr-errors` element, and set `data-rendered` (number of
//! views) and `data-render-ms` (milliseconds since navigation start) on `<html>` once every
//! view drew its first frame; `chromium --headless --dump-dom` shows all three.

use crate::colormap::{normal_colors, robust_range, ColorMap};
use crate::error::VizError;
use crate::labels::label_color;
use crate::legend::LegendEntry;
use marr_geom::{Isometry3, Point3, PointCloud, Rgba, TriangleMesh};

/// Default display budget of a page: points shown over all point layers (250,000). Chosen
/// for the page of a 1M-point cloud to open in about 2 s in headless Chromium, whose
/// software renderer (SwiftShader) takes most of that time drawing the points; a GPU draws
/// them in milliseconds, so `--budget` can go much higher for people.
pub const DEFAULT_POINT_BUDGET: usize = 250_000;

/// Default number of triangles above which a mesh is shown as its vertices (1,000,000).
pub const DEFAULT_FACE_BUDGET: usize = 1_000_000;

/// Colour of a value without a colour (NaN scalar, undefined normal): mid grey.
pub const NO_VALUE: [u8; 3] = [128, 128, 128];

/// Most entries a categorical legend lists; the rest are summed up in one last entry.
pub const MAX_LEGEND_ENTRIES: usize = 40;

/// The three.js bundle (three + OrbitControls as one IIFE setting the global `THREE`).
pub const THREE_JS: &str = include_str!("../assets/three-viewer.js");
/// The viewer script (reads `window.MARR_SCENES`, fills every `.marr-viewer` element).
pub const VIEWER_JS: &str = include_str!("../assets/marr-viewer.js");
/// three.js's MIT licence, shipped beside its bundle.
pub const THREE_LICENSE: &str = include_str!("../assets/THREE-LICENSE");

/// The files every page with a view needs in its folder: (file name, contents).
pub const ASSET_FILES: [(&str, &str); 3] = [
    ("three-viewer.js", THREE_JS),
    ("marr-viewer.js", VIEWER_JS),
    ("three-LICENSE.txt", THREE_LICENSE),
];

/// How the view's camera starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ViewFrame {
    /// Sensor (optical) convention: x right, y down, z forward; the camera looks along +z
    /// with y down, as the sensor saw the scene.
    Optical,
    /// World convention with z up; the camera looks at the scene obliquely from above.
    #[default]
    ZUp,
}

/// What a colouring's colours mean, shown beside the view.
#[derive(Debug, Clone, PartialEq)]
pub enum Legend {
    /// One swatch and name per class (labels, views).
    Categorical(Vec<LegendEntry>),
    /// A colour ramp from `range.0` to `range.1` in `unit`.
    Ramp {
        /// The colour map.
        map: ColorMap,
        /// Values at the ramp's ends (in `unit`).
        range: (f64, f64),
        /// Unit of the values (`1/m`, `m`, ...; empty when unitless).
        unit: String,
    },
}

/// The colours of one colouring.
#[derive(Debug, Clone, PartialEq)]
pub enum ColorValues {
    /// One colour for the whole layer.
    Uniform([u8; 3]),
    /// One colour per point, per mesh vertex or per segment end (two per segment).
    PerVertex(Vec<[u8; 3]>),
    /// One colour per triangle (triangle layers only).
    PerFace(Vec<[u8; 3]>),
}

/// One way to colour a layer: a name for the colour-by selector, colours, a legend.
#[derive(Debug, Clone, PartialEq)]
pub struct Coloring {
    /// Name in the colour-by selector (`label`, `curvature`, `view`, `error`, `rgb`, ...);
    /// layers sharing a name switch together.
    pub name: String,
    /// The colours.
    pub values: ColorValues,
    /// The legend, if the colours mean something beyond themselves (`rgb` has none).
    pub legend: Option<Legend>,
}

impl Coloring {
    /// Colours by integer label ([`label_color`], 0 = black = no label) with a categorical
    /// legend of the labels present (at most [`MAX_LEGEND_ENTRIES`] listed). Per vertex.
    pub fn labels(name: &str, labels: &[u32]) -> Self {
        let mut c = Self::labels_per_face(name, labels);
        if let ColorValues::PerFace(v) = c.values {
            c.values = ColorValues::PerVertex(v);
        }
        c
    }

    /// As [`Coloring::labels`], one label per triangle.
    pub fn labels_per_face(name: &str, labels: &[u32]) -> Self {
        let colors = labels.iter().map(|&l| label_color(l).0).collect();
        let mut present = labels.to_vec();
        present.sort_unstable();
        present.dedup();
        let mut entries: Vec<LegendEntry> = present
            .iter()
            .take(MAX_LEGEND_ENTRIES)
            .map(|&l| {
                let text = if l == 0 {
                    "0 (no label)".to_string()
                } else {
                    format!("{name} {l}")
                };
                LegendEntry::new(label_color(l).0, text)
            })
            .collect();
        if present.len() > MAX_LEGEND_ENTRIES {
            entries.push(LegendEntry::new(
                [220, 220, 220],
                format!("... and {} more", present.len() - MAX_LEGEND_ENTRIES),
            ));
        }
        Self {
            name: name.to_string(),
            values: ColorValues::PerFace(colors),
            legend: Some(Legend::Categorical(entries)),
        }
    }

    /// Colours by a scalar in `unit` through `map` over the values' [`robust_range`]
    /// (2nd to 98th percentile; symmetric about zero for [`ColorMap::Diverging`]);
    /// non-finite values are [`NO_VALUE`] grey. Per vertex.
    pub fn scalar(name: &str, values: &[f64], map: ColorMap, unit: &str) -> Self {
        let range = robust_range(values, map);
        let colors = values
            .iter()
            .map(|&v| {
                if v.is_finite() {
                    map.color(v, range).0
                } else {
                    NO_VALUE
                }
            })
            .collect();
        Self {
            name: name.to_string(),
            values: ColorValues::PerVertex(colors),
            legend: Some(Legend::Ramp {
                map,
                range: map.displayed_range(range),
                unit: unit.to_string(),
            }),
        }
    }

    /// The stored colours of points or vertices (alpha dropped), named `rgb`, no legend.
    pub fn rgb(colors: &[Rgba]) -> Self {
        Self {
            name: "rgb".to_string(),
            values: ColorValues::PerVertex(colors.iter().map(|c| [c[0], c[1], c[2]]).collect()),
            legend: None,
        }
    }

    /// Unit normals as colours (`RGB = (1 - n) / 2`, [`normal_colors`]; undefined normals
    /// grey), named `normal`, no legend.
    pub fn normals(normals: &[marr_geom::Vector3<f64>]) -> Self {
        Self {
            name: "normal".to_string(),
            values: ColorValues::PerVertex(
                normal_colors(normals)
                    .into_iter()
                    .map(|c| c.unwrap_or(NO_VALUE))
                    .collect(),
            ),
            legend: None,
        }
    }

    /// One colour for the whole layer, with a one-entry legend `legend_name` (e.g. colour
    /// by `view`: each view's layer gets its own colour and name).
    pub fn uniform(name: &str, color: [u8; 3], legend_name: &str) -> Self {
        Self {
            name: name.to_string(),
            values: ColorValues::Uniform(color),
            legend: Some(Legend::Categorical(vec![LegendEntry::new(
                color,
                legend_name,
            )])),
        }
    }
}

/// The geometry of a layer (metres, in the scene's frame).
#[derive(Debug, Clone, PartialEq)]
pub enum LayerGeometry {
    /// A point cloud.
    Points(Vec<Point3<f64>>),
    /// A triangle mesh (flat-shaded; normals are computed in the page, so none are needed).
    Triangles {
        /// Vertex positions (metres).
        vertices: Vec<Point3<f64>>,
        /// Vertex indices of each triangle.
        faces: Vec<[u32; 3]>,
    },
    /// Line segments (pose axes, edges, correspondences).
    Lines(Vec<[Point3<f64>; 2]>),
}

/// One togglable layer of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Name beside its checkbox and in the pick readout.
    pub name: String,
    /// What is drawn.
    pub geometry: LayerGeometry,
    /// The ways to colour it; the first is the default. None: light grey.
    pub colorings: Vec<Coloring>,
    /// Labels reported when a point (per point) or triangle (per triangle) is picked.
    pub labels: Option<Vec<u32>>,
    /// Whether the layer is shown when the page opens.
    pub visible: bool,
}

impl Layer {
    /// A point layer of positions only (metres).
    pub fn points(name: &str, points: Vec<Point3<f64>>) -> Self {
        Self {
            name: name.to_string(),
            geometry: LayerGeometry::Points(points),
            colorings: Vec::new(),
            labels: None,
            visible: true,
        }
    }

    /// A point layer of a cloud with a colouring for each attribute it has, in this order
    /// (the first is the default): `rgb` (stored colours), `label`, one per scalar field
    /// (named as the field; the diverging map when the field takes both signs, else Turbo;
    /// the unit from [`unit_of_field`]), `normal`, and always `z` (the z coordinate, m).
    /// Its labels are reported when a point is picked.
    pub fn from_cloud(name: &str, cloud: &PointCloud) -> Self {
        let mut layer = Self::points(name, cloud.points.clone());
        if let Some(c) = &cloud.colors {
            layer.colorings.push(Coloring::rgb(c));
        }
        if let Some(l) = &cloud.labels {
            layer.colorings.push(Coloring::labels("label", l));
            layer.labels = Some(l.clone());
        }
        for s in &cloud.scalars {
            layer.colorings.push(scalar_coloring(&s.name, &s.values));
        }
        if let Some(n) = &cloud.normals {
            layer.colorings.push(Coloring::normals(n));
        }
        let z: Vec<f64> = cloud.points.iter().map(|p| p.z).collect();
        layer
            .colorings
            .push(Coloring::scalar("z", &z, ColorMap::Turbo, "m"));
        layer
    }

    /// A triangle layer of a mesh with a colouring for each attribute it has: `label` (per
    /// face, e.g. B-rep face ids), `rgb` (vertex colours), one per vertex scalar, and
    /// always `shaded` (uniform light grey). Face labels are reported when picked.
    pub fn from_mesh(name: &str, mesh: &TriangleMesh) -> Self {
        let mut layer = Self {
            name: name.to_string(),
            geometry: LayerGeometry::Triangles {
                vertices: mesh.vertices.clone(),
                faces: mesh.faces.clone(),
            },
            colorings: Vec::new(),
            labels: None,
            visible: true,
        };
        if let Some(l) = &mesh.face_labels {
            layer.colorings.push(Coloring::labels_per_face("label", l));
            layer.labels = Some(l.clone());
        }
        if let Some(c) = &mesh.vertex_colors {
            layer.colorings.push(Coloring::rgb(c));
        }
        for s in &mesh.vertex_scalars {
            layer.colorings.push(scalar_coloring(&s.name, &s.values));
        }
        layer.colorings.push(Coloring::uniform(
            "shaded",
            [200, 200, 205],
            &format!("{name} (shaded)"),
        ));
        layer
    }

    /// Axes of a pose as three segments of `length_m` metres from the pose's origin along
    /// its x (red), y (green) and z (blue) axes; `scene_from_pose` maps the pose's frame
    /// into the scene's frame (e.g. `world_from_sensor`).
    pub fn pose_axes(name: &str, scene_from_pose: &Isometry3<f64>, length_m: f64) -> Self {
        let o = scene_from_pose * Point3::origin();
        let ends = [
            Point3::new(length_m, 0.0, 0.0),
            Point3::new(0.0, length_m, 0.0),
            Point3::new(0.0, 0.0, length_m),
        ];
        let mut colors = Vec::with_capacity(6);
        for c in [[230, 30, 30], [30, 170, 30], [30, 60, 230]] {
            colors.push(c);
            colors.push(c);
        }
        Self {
            name: name.to_string(),
            geometry: LayerGeometry::Lines(ends.iter().map(|e| [o, scene_from_pose * e]).collect()),
            colorings: vec![Coloring {
                name: "axes".to_string(),
                values: ColorValues::PerVertex(colors),
                legend: None,
            }],
            labels: None,
            visible: true,
        }
    }

    /// The layer with `coloring` added first (so it is the default).
    pub fn with_default_coloring(mut self, coloring: Coloring) -> Self {
        self.colorings.insert(0, coloring);
        self
    }

    /// The layer with `coloring` added last.
    pub fn with_coloring(mut self, coloring: Coloring) -> Self {
        self.colorings.push(coloring);
        self
    }

    /// The layer hidden when the page opens (its checkbox unticked).
    pub fn hidden(mut self) -> Self {
        self.visible = false;
        self
    }

    /// Elements the colours of a colouring are given for: (vertices, triangles).
    fn counts(&self) -> (usize, usize) {
        match &self.geometry {
            LayerGeometry::Points(p) => (p.len(), 0),
            LayerGeometry::Triangles { vertices, faces } => (vertices.len(), faces.len()),
            LayerGeometry::Lines(s) => (2 * s.len(), 0),
        }
    }

    /// Checks colour, label and index counts.
    fn validate(&self) -> Result<(), VizError> {
        let bad = |reason: String| VizError::Viewer {
            layer: self.name.clone(),
            reason,
        };
        let (nv, nf) = self.counts();
        let is_mesh = matches!(self.geometry, LayerGeometry::Triangles { .. });
        if let LayerGeometry::Triangles { faces, .. } = &self.geometry {
            if let Some((i, f)) = faces
                .iter()
                .enumerate()
                .find(|(_, f)| f.iter().any(|&v| v as usize >= nv))
            {
                return Err(bad(format!(
                    "triangle {i} has vertex index {:?} but there are {nv} vertices",
                    f
                )));
            }
        }
        for c in &self.colorings {
            match &c.values {
                ColorValues::Uniform(_) => {}
                ColorValues::PerVertex(v) if v.len() != nv => {
                    return Err(bad(format!(
                        "colouring `{}` has {} colours for {nv} vertices",
                        c.name,
                        v.len()
                    )))
                }
                ColorValues::PerFace(_) if !is_mesh => {
                    return Err(bad(format!(
                        "colouring `{}` is per triangle but the layer has no triangles",
                        c.name
                    )))
                }
                ColorValues::PerFace(v) if v.len() != nf => {
                    return Err(bad(format!(
                        "colouring `{}` has {} colours for {nf} triangles",
                        c.name,
                        v.len()
                    )))
                }
                _ => {}
            }
        }
        if let Some(l) = &self.labels {
            let want = if is_mesh { nf } else { nv };
            if l.len() != want {
                return Err(bad(format!(
                    "{} labels for {want} {}",
                    l.len(),
                    if is_mesh { "triangles" } else { "points" }
                )));
            }
        }
        Ok(())
    }
}

/// The unit of a scalar field by its usual name: curvatures `1/m` (`k1`, `k2`,
/// `mean_curvature`, `curvedness`, ...), Gaussian curvature `1/m^2`, distances and errors
/// `m`, and empty (unitless or unknown) otherwise.
pub fn unit_of_field(name: &str) -> &'static str {
    let n = name.to_ascii_lowercase();
    if n.contains("gauss") || n == "k" {
        "1/m^2"
    } else if n.contains("shape_index") || n.contains("shapeindex") {
        ""
    } else if n == "k1"
        || n == "k2"
        || n.contains("curvature")
        || n.contains("curvedness")
        || n == "h"
        || n == "mean"
    {
        "1/m"
    } else if n.contains("error") || n.contains("dist") || n.contains("residual") || n == "range" {
        "m"
    } else {
        ""
    }
}

fn scalar_coloring(name: &str, values: &[f64]) -> Coloring {
    let (lo, hi) = values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let map = if lo < 0.0 && hi > 0.0 {
        ColorMap::Diverging
    } else {
        ColorMap::Turbo
    };
    Coloring::scalar(name, values, map, unit_of_field(name))
}

/// A scene for one view: layers, how the camera starts, links to the full data, budgets.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewerScene {
    /// Title drawn over the view.
    pub title: String,
    /// The layers, drawn in order.
    pub layers: Vec<Layer>,
    /// How the camera starts.
    pub frame: ViewFrame,
    /// Links to the full data (href relative to the page, text).
    pub links: Vec<(String, String)>,
    /// Most points shown over all point layers (default [`DEFAULT_POINT_BUDGET`]).
    pub point_budget: usize,
    /// Most triangles of a mesh shown as triangles (default [`DEFAULT_FACE_BUDGET`]).
    pub face_budget: usize,
}

impl ViewerScene {
    /// An empty scene with the default budgets.
    pub fn new(title: &str, frame: ViewFrame) -> Self {
        Self {
            title: title.to_string(),
            layers: Vec::new(),
            frame,
            links: Vec::new(),
            point_budget: DEFAULT_POINT_BUDGET,
            face_budget: DEFAULT_FACE_BUDGET,
        }
    }

    /// Adds a layer.
    pub fn push(&mut self, layer: Layer) -> &mut Self {
        self.layers.push(layer);
        self
    }

    /// Adds a link to the full data (`href` relative to the page).
    pub fn link(&mut self, href: &str, text: &str) -> &mut Self {
        self.links.push((href.to_string(), text.to_string()));
        self
    }

    /// The data script of the scene under `id` (letters, digits, `-` and `_`): the text of
    /// the file `{id}.js` that [`viewer_fragment`] loads, after dropping non-finite points
    /// and decimating to the budgets (see the module docs).
    ///
    /// # Errors
    /// [`VizError::Viewer`] for an invalid `id`, a zero point budget, or a layer whose
    /// colour, label or index counts do not match its geometry.
    ///
    /// # Example
    /// ```
    /// use marr_viz::viewer::{Layer, ViewFrame, ViewerScene};
    /// use marr_geom::Point3;
    /// let mut scene = ViewerScene::new("two points", ViewFrame::ZUp);
    /// scene.push(Layer::points("cloud", vec![Point3::origin(), Point3::new(1.0, 0.0, f64::NAN)]));
    /// let data = scene.to_data_script("scene-1").unwrap();
    /// assert_eq!((data.shown_points, data.dropped_non_finite), (1, 1));
    /// assert!(data.script.contains("MARR_SCENES"));
    /// ```
    pub fn to_data_script(&self, id: &str) -> Result<ViewerData, VizError> {
        check_id(id)?;
        if self.point_budget == 0 {
            return Err(VizError::Viewer {
                layer: String::new(),
                reason: "the point budget must be at least 1".into(),
            });
        }
        for l in &self.layers {
            l.validate()?;
        }
        let finite = |p: &Point3<f64>| p.coords.iter().all(|c| c.is_finite());
        // Layers as shown: big meshes become their vertices; finite elements only.
        let mut prepared: Vec<Prepared> = Vec::with_capacity(self.layers.len());
        let mut dropped = 0usize;
        for l in &self.layers {
            let p = prepare(l, self.face_budget, &finite);
            dropped += p.dropped;
            prepared.push(p);
        }
        let total_points: usize = prepared
            .iter()
            .filter(|p| p.kind == "points")
            .map(|p| p.keep.len())
            .sum();
        let budget = self.point_budget;
        for p in prepared.iter_mut().filter(|p| p.kind == "points") {
            if total_points > budget {
                let n = p.keep.len();
                let k = ((budget as u128 * n as u128) / total_points as u128) as usize;
                p.keep = (0..k).map(|j| p.keep[j * n / k.max(1)]).collect();
            }
        }
        let shown_points: usize = prepared
            .iter()
            .filter(|p| p.kind == "points")
            .map(|p| p.keep.len())
            .sum();
        let shown_triangles: usize = prepared
            .iter()
            .filter(|p| p.kind == "triangles")
            .map(|p| p.keep.len())
            .sum();
        // Origin: centre of the finite positions' bounding box.
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &prepared {
            for &i in &p.keep {
                for v in &p.positions[i] {
                    for k in 0..3 {
                        lo[k] = lo[k].min(v[k]);
                        hi[k] = hi[k].max(v[k]);
                    }
                }
            }
        }
        let origin = if lo[0].is_finite() {
            [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]))
        } else {
            [0.0; 3]
        };
        let mut layers_json = Vec::with_capacity(prepared.len());
        for p in &prepared {
            layers_json.push(p.to_json(&origin));
        }
        let scene = serde_json::json!({
            "title": self.title,
            "budget": budget,
            "shown": shown_points,
            "total": total_points,
            "triangles": shown_triangles,
            "frame": match self.frame { ViewFrame::Optical => "optical", ViewFrame::ZUp => "z_up" },
            "origin": origin,
            "links": self.links.iter().map(|(h, t)| serde_json::json!({"href": h, "text": t})).collect::<Vec<_>>(),
            "layers": layers_json,
        });
        let script =
            format!("(window.MARR_SCENES = window.MARR_SCENES || {{}})[\"{id}\"] = {scene};\n");
        Ok(ViewerData {
            script,
            shown_points,
            total_points,
            shown_triangles,
            dropped_non_finite: dropped,
            origin,
        })
    }
}

/// A scene's data script and what it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewerData {
    /// The text of the data file (`{id}.js`).
    pub script: String,
    /// Points shown over all point layers (at most the budget).
    pub shown_points: usize,
    /// Finite points of all point layers before decimation.
    pub total_points: usize,
    /// Triangles shown over all mesh layers (those with finite corners).
    pub shown_triangles: usize,
    /// Points (and mesh vertices) dropped for a non-finite coordinate.
    pub dropped_non_finite: usize,
    /// The point the stored `f32` positions are relative to (metres, scene frame).
    pub origin: [f64; 3],
}

/// A layer reduced to what is drawn: `positions[e]` are the vertices of element `e` (one
/// point, three triangle corners or two segment ends); `keep` the elements shown.
struct Prepared<'a> {
    layer: &'a Layer,
    kind: &'static str,
    positions: Vec<Vec<Point3<f64>>>,
    /// Per element: the vertex indices into the layer's vertex colours (`PerVertex`).
    vertex_ids: Vec<Vec<usize>>,
    keep: Vec<usize>,
    dropped: usize,
    /// Triangles shown as points: per vertex, a triangle using it (for `PerFace` colours).
    face_of_vertex: Option<Vec<Option<usize>>>,
}

fn prepare<'a>(
    layer: &'a Layer,
    face_budget: usize,
    finite: &dyn Fn(&Point3<f64>) -> bool,
) -> Prepared<'a> {
    let mut p = Prepared {
        layer,
        kind: "points",
        positions: Vec::new(),
        vertex_ids: Vec::new(),
        keep: Vec::new(),
        dropped: 0,
        face_of_vertex: None,
    };
    match &layer.geometry {
        LayerGeometry::Points(pts) => {
            p.positions = pts.iter().map(|q| vec![*q]).collect();
            p.vertex_ids = (0..pts.len()).map(|i| vec![i]).collect();
            p.keep = (0..pts.len()).filter(|&i| finite(&pts[i])).collect();
            p.dropped = pts.len() - p.keep.len();
        }
        LayerGeometry::Triangles { vertices, faces } if faces.len() > face_budget => {
            let mut fov = vec![None; vertices.len()];
            for (fi, f) in faces.iter().enumerate() {
                for &v in f {
                    fov[v as usize].get_or_insert(fi);
                }
            }
            p.face_of_vertex = Some(fov);
            p.positions = vertices.iter().map(|q| vec![*q]).collect();
            p.vertex_ids = (0..vertices.len()).map(|i| vec![i]).collect();
            p.keep = (0..vertices.len())
                .filter(|&i| finite(&vertices[i]))
                .collect();
            p.dropped = vertices.len() - p.keep.len();
        }
        LayerGeometry::Triangles { vertices, faces } => {
            p.kind = "triangles";
            p.positions = faces
                .iter()
                .map(|f| f.iter().map(|&v| vertices[v as usize]).collect())
                .collect();
            p.vertex_ids = faces
                .iter()
                .map(|f| f.iter().map(|&v| v as usize).collect())
                .collect();
            p.keep = (0..faces.len())
                .filter(|&i| p.positions[i].iter().all(finite))
                .collect();
            p.dropped = vertices.iter().filter(|q| !finite(q)).count();
        }
        LayerGeometry::Lines(segs) => {
            p.kind = "lines";
            p.positions = segs.iter().map(|s| s.to_vec()).collect();
            p.vertex_ids = (0..segs.len()).map(|i| vec![2 * i, 2 * i + 1]).collect();
            p.keep = (0..segs.len())
                .filter(|&i| segs[i].iter().all(finite))
                .collect();
        }
    }
    p
}

impl Prepared<'_> {
    fn to_json(&self, origin: &[f64; 3]) -> serde_json::Value {
        let per = match self.kind {
            "triangles" => 3,
            "lines" => 2,
            _ => 1,
        };
        let mut pos = Vec::with_capacity(self.keep.len() * per * 12);
        for &e in &self.keep {
            for q in &self.positions[e] {
                for k in 0..3 {
                    pos.extend_from_slice(&((q[k] - origin[k]) as f32).to_le_bytes());
                }
            }
        }
        let colorings: Vec<serde_json::Value> = self
            .layer
            .colorings
            .iter()
            .map(|c| {
                let colors = match &c.values {
                    ColorValues::Uniform(u) => {
                        return serde_json::json!({
                            "name": c.name, "uniform": u, "legend": legend_json(c.legend.as_ref()),
                        })
                    }
                    ColorValues::PerVertex(v) => {
                        let mut out = Vec::with_capacity(self.keep.len() * per * 3);
                        for &e in &self.keep {
                            for &vi in &self.vertex_ids[e] {
                                out.extend_from_slice(&v[vi]);
                            }
                        }
                        out
                    }
                    ColorValues::PerFace(v) => {
                        let mut out = Vec::with_capacity(self.keep.len() * per * 3);
                        for &e in &self.keep {
                            match &self.face_of_vertex {
                                Some(fov) => {
                                    out.extend_from_slice(&fov[e].map_or(NO_VALUE, |f| v[f]))
                                }
                                None => {
                                    for _ in 0..per {
                                        out.extend_from_slice(&v[e]);
                                    }
                                }
                            }
                        }
                        out
                    }
                };
                serde_json::json!({
                    "name": c.name, "colors": base64(&colors), "legend": legend_json(c.legend.as_ref()),
                })
            })
            .collect();
        let labels = self.layer.labels.as_ref().and_then(|l| {
            // Per point, or per triangle when drawn as triangles; a mesh shown as points
            // reports no label (its labels are per triangle).
            if self.face_of_vertex.is_some() {
                return None;
            }
            let mut b = Vec::with_capacity(self.keep.len() * 4);
            for &e in &self.keep {
                b.extend_from_slice(&l[e].to_le_bytes());
            }
            Some(base64(&b))
        });
        let total = match self.kind {
            "points" => self.positions.len() - self.dropped,
            _ => self.positions.len(),
        };
        let mut v = serde_json::json!({
            "name": self.layer.name,
            "kind": self.kind,
            "visible": self.layer.visible,
            "shown": self.keep.len(),
            "total": total,
            "positions": base64(&pos),
            "colorings": colorings,
        });
        if let Some(l) = labels {
            v["labels"] = serde_json::Value::String(l);
        }
        v
    }
}

fn legend_json(legend: Option<&Legend>) -> serde_json::Value {
    match legend {
        None => serde_json::Value::Null,
        Some(Legend::Categorical(entries)) => serde_json::json!({
            "type": "categorical",
            "entries": entries.iter().map(|e| serde_json::json!([e.color[0], e.color[1], e.color[2], e.name])).collect::<Vec<_>>(),
        }),
        Some(Legend::Ramp { map, range, unit }) => {
            let stops: Vec<[u8; 3]> = (0..=10)
                .map(|i| {
                    let v = range.0 + (range.1 - range.0) * i as f64 / 10.0;
                    map.color(v, *range).0
                })
                .collect();
            serde_json::json!({
                "type": "ramp", "stops": stops, "min": range.0, "max": range.1, "unit": unit,
            })
        }
    }
}

fn check_id(id: &str) -> Result<(), VizError> {
    if id.is_empty()
        || !id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(VizError::Viewer {
            layer: String::new(),
            reason: format!("scene id `{id}` must be letters, digits, `-` or `_`"),
        });
    }
    Ok(())
}

/// Standard base64 (RFC 4648, with padding).
fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        out.push(A[(n >> 18) as usize & 63] as char);
        out.push(A[(n >> 12) as usize & 63] as char);
        out.push(if chunk.len() > 1 {
            A[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if chunk.len() > 2 {
            A[n as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

/// Escapes `&`, `<`, `>` and `"` for HTML text and attributes.
pub(crate) fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// What goes in a page's `<head>` for its views: the error hook (JavaScript errors, failed
/// script loads and `console.error` recorded into `<html data-errors>` and `#marr-errors`)
/// and the viewer's style sheet.
pub const VIEWER_HEAD: &str = r#"<script>
window.__marrErrors = [];
function __marrMark() {
  document.documentElement.setAttribute("data-errors", String(window.__marrErrors.length));
  var p = document.getElementById("marr-errors");
  if (p) { p.textContent = window.__marrErrors.join("\n"); p.style.display = "block"; }
}
window.addEventListener("error", function (e) {
  var t = e.target && e.target !== window && (e.target.src || e.target.href);
  window.__marrErrors.push(t ? "failed to load " + t : String(e.message) + " at " + e.filename + ":" + e.lineno);
  __marrMark();
}, true);
document.addEventListener("DOMContentLoaded", function () {
  if (window.__marrErrors.length) __marrMark();
});
(function () {
  var ce = console.error;
  console.error = function () {
    window.__marrErrors.push(Array.prototype.map.call(arguments, String).join(" "));
    __marrMark();
    return ce.apply(console, arguments);
  };
})();
</script>
<style>
.marr-viewer{position:relative;width:100%;height:560px;border:1px solid #ccc;margin:8px 0;background:#f4f4f4;overflow:hidden;font:12px sans-serif}
.marr-viewer canvas{display:block}
.marr-panel{position:absolute;top:6px;left:6px;background:rgba(255,255,255,.88);padding:6px 8px;border-radius:4px;max-width:45%;max-height:70%;overflow:auto}
.marr-title{font-weight:bold;margin-bottom:2px}.marr-budget{color:#555;margin-bottom:4px}
.marr-layers label,.marr-size{display:block;white-space:nowrap}
.marr-legend{position:absolute;top:6px;right:6px;background:rgba(255,255,255,.88);padding:6px 8px;border-radius:4px;max-height:70%;overflow:auto}
.marr-swatch{display:inline-block;width:12px;height:10px;border:1px solid #5a5a5a;vertical-align:middle}
.marr-bar{width:160px;height:12px;border:1px solid #5a5a5a}.marr-ends{display:flex;justify-content:space-between;width:162px}
.marr-pick{position:absolute;bottom:6px;left:6px;background:rgba(255,255,255,.88);padding:3px 6px;border-radius:4px;font-family:monospace}
#marr-errors{display:none;color:#b00;white-space:pre-wrap;border:1px solid #b00;padding:4px}
</style>
"#;

/// What goes at the end of a page's `<body>` for its views: the error readout and the
/// three.js and viewer scripts ([`ASSET_FILES`], beside the page).
pub const VIEWER_SCRIPTS: &str = "<pre id=\"marr-errors\"></pre>\n<script src=\"three-viewer.js\"></script>\n<script src=\"marr-viewer.js\"></script>\n";

/// The HTML of one view of the scene `id` whose data file is `{id}.js` beside the page:
/// a `.marr-viewer` element, a line stating the display budget and a classic script tag
/// loading the data. A page holding fragments needs [`VIEWER_HEAD`] in its head and
/// [`VIEWER_SCRIPTS`] after the last fragment ([`viewer_page`] does both).
pub fn viewer_fragment(id: &str, data: &ViewerData, budget: usize) -> String {
    let triangles = if data.shown_triangles > 0 {
        format!(" and {} triangles", data.shown_triangles)
    } else {
        String::new()
    };
    let note = if data.total_points == 0 && data.shown_triangles > 0 {
        format!(
            "3D view: {} triangles shown; drag to orbit, scroll to zoom, click to pick.",
            data.shown_triangles
        )
    } else if data.shown_points < data.total_points {
        format!(
            "3D view: {} of {} points{triangles} shown (display budget {budget} points, evenly spaced); drag to orbit, scroll to zoom, click to pick.",
            data.shown_points, data.total_points
        )
    } else {
        format!(
            "3D view: all {} points{triangles} shown (display budget {budget} points); drag to orbit, scroll to zoom, click to pick.",
            data.shown_points
        )
    };
    format!(
        "<p class=\"marr-viewer-note\">{}</p>\n<div class=\"marr-viewer\" data-scene=\"{id}\"></div>\n<script src=\"{id}.js\"></script>\n",
        escape(&note)
    )
}

/// A standalone page of views: `title`, then each `(heading, fragment)` from
/// [`viewer_fragment`]. Needs [`ASSET_FILES`] and the data files in its folder.
pub fn viewer_page(title: &str, views: &[(String, String)]) -> String {
    let mut body = String::new();
    for (heading, fragment) in views {
        if !heading.is_empty() {
            body.push_str(&format!("<h2>{}</h2>\n", escape(heading)));
        }
        body.push_str(fragment);
    }
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n{VIEWER_HEAD}<style>body{{font-family:sans-serif;max-width:1400px;margin:1em auto;color:#222}}</style></head><body>\n<h1>{t}</h1>\n{body}{VIEWER_SCRIPTS}</body></html>\n",
        t = escape(title)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_b64(s: &str) -> Vec<u8> {
        let val = |c: u8| match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            _ => 63,
        };
        let mut out = Vec::new();
        for q in s.as_bytes().chunks(4) {
            let n = q
                .iter()
                .map(|&c| if c == b'=' { 0 } else { val(c) as u32 })
                .fold(0u32, |a, v| (a << 6) | v);
            let pad = q.iter().filter(|&&c| c == b'=').count();
            let b = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
            out.extend_from_slice(&b[..3 - pad]);
        }
        out
    }

    fn scene_json(script: &str) -> serde_json::Value {
        let start = script.find("] = ").unwrap() + 4;
        let end = script.rfind(';').unwrap();
        serde_json::from_str(&script[start..end]).unwrap()
    }

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        // RFC 4648 section 10 test vectors.
        for (raw, enc) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(raw.as_bytes()), enc);
            assert_eq!(decode_b64(enc), raw.as_bytes());
        }
    }

    #[test]
    fn decimates_to_the_budget_in_proportion_and_keeps_positions() {
        let a: Vec<Point3<f64>> = (0..3000).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        let b: Vec<Point3<f64>> = (0..1000).map(|i| Point3::new(0.0, i as f64, 1.0)).collect();
        let mut scene = ViewerScene::new("t", ViewFrame::ZUp);
        scene.point_budget = 400;
        scene
            .push(Layer::points("a", a))
            .push(Layer::points("b", b));
        let d = scene.to_data_script("s").unwrap();
        assert_eq!(d.total_points, 4000);
        assert_eq!(d.shown_points, 400, "budget 400 over 4000 points");
        let j = scene_json(&d.script);
        assert_eq!(
            j["layers"][0]["shown"], 300,
            "3/4 of the budget to the 3/4 layer"
        );
        assert_eq!(j["layers"][1]["shown"], 100);
        // Positions decode to the kept points (every 10th) relative to the origin.
        let pos = decode_b64(j["layers"][0]["positions"].as_str().unwrap());
        assert_eq!(pos.len(), 300 * 12);
        let x1 = f32::from_le_bytes(pos[12..16].try_into().unwrap()) as f64 + d.origin[0];
        assert!(
            (x1 - 10.0).abs() < 1e-3,
            "second kept point is x = 10, got {x1}"
        );
    }

    #[test]
    fn no_decimation_under_the_budget_and_nan_points_are_dropped() {
        let mut c = PointCloud::from_points(vec![
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(f64::NAN, 0.0, 1.0),
            Point3::new(1.0, 1.0, 2.0),
        ]);
        c.labels = Some(vec![3, 4, 5]);
        let mut scene = ViewerScene::new("t", ViewFrame::Optical);
        scene.push(Layer::from_cloud("c", &c));
        let d = scene.to_data_script("s").unwrap();
        assert_eq!(
            (d.shown_points, d.total_points, d.dropped_non_finite),
            (2, 2, 1)
        );
        let j = scene_json(&d.script);
        let labels = decode_b64(j["layers"][0]["labels"].as_str().unwrap());
        assert_eq!(
            labels,
            [3u32, 5]
                .iter()
                .flat_map(|l| l.to_le_bytes())
                .collect::<Vec<_>>()
        );
        let names: Vec<&str> = j["layers"][0]["colorings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["name"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["label", "z"]);
        let colors = decode_b64(j["layers"][0]["colorings"][0]["colors"].as_str().unwrap());
        assert_eq!(
            colors[3..6],
            label_color(5).0,
            "second shown point has label 5"
        );
        assert_eq!(j["frame"], "optical");
    }

    #[test]
    fn empty_scenes_and_empty_layers_render() {
        let scene = ViewerScene::new("empty", ViewFrame::ZUp);
        let d = scene.to_data_script("e").unwrap();
        assert_eq!((d.shown_points, d.total_points), (0, 0));
        let mut scene = ViewerScene::new("empty layers", ViewFrame::ZUp);
        scene
            .push(Layer::from_cloud("c", &PointCloud::default()))
            .push(Layer::from_mesh("m", &TriangleMesh::default()));
        let d = scene.to_data_script("e").unwrap();
        assert_eq!(d.origin, [0.0; 3]);
        assert!(scene_json(&d.script)["layers"][0]["positions"] == "");
    }

    #[test]
    fn meshes_without_normals_expand_per_face_labels_to_corners() {
        let mesh = TriangleMesh {
            vertices: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(1.0, 1.0, f64::NAN),
            ],
            faces: vec![[0, 1, 2], [1, 3, 2]],
            face_labels: Some(vec![7, 8]),
            ..Default::default()
        };
        let mut scene = ViewerScene::new("m", ViewFrame::ZUp);
        scene.push(Layer::from_mesh("mesh", &mesh));
        let d = scene.to_data_script("m").unwrap();
        let j = scene_json(&d.script);
        let l = &j["layers"][0];
        assert_eq!(l["kind"], "triangles");
        assert_eq!(
            l["shown"], 1,
            "the triangle touching the NaN vertex is dropped"
        );
        let colors = decode_b64(l["colorings"][0]["colors"].as_str().unwrap());
        assert_eq!(colors.len(), 9, "three corners of one triangle");
        assert!(colors.chunks(3).all(|c| c == label_color(7).0));
        assert_eq!(
            l["colorings"][1]["uniform"],
            serde_json::json!([200, 200, 205])
        );
        // Over the face budget: the mesh becomes its finite vertices, coloured by a face.
        scene.face_budget = 1;
        let j = scene_json(&scene.to_data_script("m").unwrap().script);
        assert_eq!(j["layers"][0]["kind"], "points");
        assert_eq!(j["layers"][0]["shown"], 3);
    }

    #[test]
    fn pose_axes_run_along_the_rotated_axes() {
        let pose = Isometry3::new(
            marr_geom::Vector3::new(1.0, 2.0, 3.0),
            marr_geom::Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let l = Layer::pose_axes("pose", &pose, 0.5);
        let LayerGeometry::Lines(s) = &l.geometry else {
            panic!("axes are lines")
        };
        assert_eq!(s.len(), 3);
        // x axis rotated 90 degrees about z points along +y.
        assert!(
            (s[0][1] - Point3::new(1.0, 2.5, 3.0)).norm() < 1e-12,
            "{:?}",
            s[0]
        );
        let mut scene = ViewerScene::new("p", ViewFrame::ZUp);
        scene.push(l);
        let j = scene_json(&scene.to_data_script("p").unwrap().script);
        assert_eq!(j["layers"][0]["kind"], "lines");
        assert_eq!(
            decode_b64(j["layers"][0]["positions"].as_str().unwrap()).len(),
            72
        );
    }

    #[test]
    fn mismatched_counts_and_bad_ids_are_errors() {
        let layer = Layer::points("p", vec![Point3::origin(); 3])
            .with_coloring(Coloring::labels("label", &[1, 2]));
        let mut scene = ViewerScene::new("bad", ViewFrame::ZUp);
        scene.push(layer);
        let e = scene.to_data_script("s").unwrap_err().to_string();
        assert!(e.contains("2 colours for 3 vertices"), "{e}");
        let bad_mesh = TriangleMesh {
            vertices: vec![Point3::origin()],
            faces: vec![[0, 1, 2]],
            ..Default::default()
        };
        let mut scene = ViewerScene::new("bad", ViewFrame::ZUp);
        scene.push(Layer::from_mesh("m", &bad_mesh));
        assert!(scene.to_data_script("s").is_err());
        let ok = ViewerScene::new("ok", ViewFrame::ZUp);
        assert!(ok.to_data_script("a b").is_err());
        assert!(ok.to_data_script("</script>").is_err());
        let mut zero = ViewerScene::new("zero", ViewFrame::ZUp);
        zero.point_budget = 0;
        assert!(zero.to_data_script("z").is_err());
    }

    #[test]
    fn legends_name_labels_and_ramps_and_cap_the_entries() {
        let labels: Vec<u32> = (0..100).collect();
        let c = Coloring::labels("segment", &labels);
        let Some(Legend::Categorical(e)) = &c.legend else {
            panic!("labels have a categorical legend")
        };
        assert_eq!(e.len(), MAX_LEGEND_ENTRIES + 1);
        assert_eq!(e[0].name, "0 (no label)");
        assert_eq!(e[1].name, "segment 1");
        assert_eq!(e.last().unwrap().name, "... and 60 more");
        let s = Coloring::scalar(
            "mean_curvature",
            &[-2.0, 1.0, f64::NAN],
            ColorMap::Diverging,
            "1/m",
        );
        let ColorValues::PerVertex(v) = &s.values else {
            panic!("per vertex")
        };
        assert_eq!(v[2], NO_VALUE);
        let Some(Legend::Ramp { range, unit, .. }) = &s.legend else {
            panic!("ramp")
        };
        assert_eq!(range.0, -range.1, "diverging ramps are symmetric");
        assert_eq!(unit, "1/m");
        assert_eq!(unit_of_field("gaussian_curvature"), "1/m^2");
        assert_eq!(unit_of_field("k1"), "1/m");
        assert_eq!(unit_of_field("shape_index"), "");
    }

    #[test]
    fn pages_hold_the_hooks_the_scripts_and_the_budget() {
        let mut scene = ViewerScene::new("t", ViewFrame::ZUp);
        scene.point_budget = 2;
        scene.push(Layer::points("p", vec![Point3::origin(); 5]));
        let d = scene.to_data_script("view-1").unwrap();
        let frag = viewer_fragment("view-1", &d, scene.point_budget);
        assert!(
            frag.contains("2 of 5 points shown (display budget 2 points"),
            "{frag}"
        );
        assert!(frag.contains("<script src=\"view-1.js\"></script>"));
        let page = viewer_page("a <page>", &[("h".into(), frag)]);
        assert!(page.contains("a &lt;page&gt;"));
        assert!(page.contains("data-errors"));
        for (name, _) in ASSET_FILES.iter().take(2) {
            assert!(page.contains(&format!("<script src=\"{name}\">")), "{name}");
        }
        assert!(
            THREE_JS.contains("OrbitControls"),
            "the bundle exports OrbitControls"
        );
        assert!(THREE_LICENSE.contains("MIT"));
    }
}
