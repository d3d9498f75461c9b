//! `marr info`: what a file holds.

use marr_geom::{Aabb, ScalarField, SensorModel};
use marr_io::{Document, Geometry};
use serde::Serialize;

/// A summary of a document: counts, fields, bounding box, unit, organisation, sensor model.
/// Serialised as the JSON of `marr info --json` (lengths in metres).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct InfoReport {
    /// Detected format (`ply`, `pcd`, ...).
    pub format: String,
    /// Encoding found (`ascii`, `binary_little_endian`, ...), if the format has one.
    pub encoding: Option<String>,
    /// `cloud`, `range_image` or `mesh`.
    pub kind: String,
    /// Number of points (clouds), pixels with a return (range images) or vertices (meshes).
    pub points: usize,
    /// Triangles (meshes only).
    pub faces: Option<usize>,
    /// Grid width x height (range images only).
    pub width: Option<usize>,
    /// Grid height (range images only).
    pub height: Option<usize>,
    /// Fraction of grid pixels without a return (range images only).
    pub invalid_fraction: Option<f64>,
    /// Whether the data is organised on a sensor grid.
    pub organised: bool,
    /// Sensor model (`pinhole`, `orthographic`, `scanner`), for range images.
    pub sensor: Option<SensorReport>,
    /// Per-point fields present (`normals`, `colors`, `labels`, then scalar names).
    pub fields: Vec<String>,
    /// Bounding box of the finite points (metres), `None` if there is none.
    pub bounding_box: Option<BoxReport>,
    /// Unit the file was read in (`m` unless `--unit` said otherwise).
    pub unit: String,
    /// Points with a NaN or infinite coordinate (clouds and meshes).
    pub non_finite_points: usize,
    /// Watertightness summary (meshes only).
    pub watertight: Option<marr_geom::WatertightReport>,
    /// Comment lines of the file.
    pub comments: Vec<String>,
    /// PLY `obj_info` lines.
    pub obj_info: Vec<String>,
    /// What the reader dropped or repaired to read the file (OBJ faces with fewer than 3
    /// corners or normal indices without `vn`, surplus values of ASCII PLY rows), each with
    /// the line it was first seen on; empty for a clean file.
    pub warnings: Vec<String>,
}

/// The sensor model part of an [`InfoReport`].
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SensorReport {
    /// `pinhole`, `orthographic` or `scanner`.
    pub model: String,
    /// fx, fy, cx, cy (pixels) for pinhole; x0, y0, dx, dy (metres) for orthographic.
    pub parameters: Vec<f64>,
    /// Scanner description, if any.
    pub description: Option<String>,
}

/// An axis-aligned box with its extent (metres).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BoxReport {
    /// Minimum corner.
    pub min: [f64; 3],
    /// Maximum corner.
    pub max: [f64; 3],
    /// Edge lengths.
    pub extent: [f64; 3],
}

impl From<Aabb> for BoxReport {
    fn from(b: Aabb) -> Self {
        let e = b.extent();
        Self {
            min: b.min.coords.into(),
            max: b.max.coords.into(),
            extent: e.into(),
        }
    }
}

fn field_names(normals: bool, colors: bool, labels: bool, scalars: &[ScalarField]) -> Vec<String> {
    let mut f = vec!["x".to_string(), "y".into(), "z".into()];
    if normals {
        f.push("normals".into());
    }
    if colors {
        f.push("colors".into());
    }
    if labels {
        f.push("labels".into());
    }
    f.extend(scalars.iter().map(|s| s.name.clone()));
    f
}

fn non_finite(points: &[marr_geom::Point3<f64>]) -> usize {
    points
        .iter()
        .filter(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
        .count()
}

/// Summarises a document.
///
/// # Example
/// ```
/// use marr::pipelines::info::describe;
/// use marr::geom::{PointCloud, Point3};
/// use marr::io::{Document, Geometry};
/// let doc = Document::new(Geometry::Cloud(PointCloud::from_points(vec![Point3::origin()])));
/// assert_eq!(describe(&doc).points, 1);
/// ```
pub fn describe(doc: &Document) -> InfoReport {
    let meta = &doc.meta;
    let mut r = InfoReport {
        format: meta
            .format
            .map(|f| f.name().to_string())
            .unwrap_or_else(|| "unknown".into()),
        encoding: meta.encoding.map(|e| {
            match e {
                marr_io::Encoding::Ascii => "ascii",
                marr_io::Encoding::BinaryLittleEndian => "binary_little_endian",
                marr_io::Encoding::BinaryBigEndian => "binary_big_endian",
                marr_io::Encoding::BinaryCompressed => "binary_compressed",
            }
            .to_string()
        }),
        kind: doc.geometry.kind().to_string(),
        points: 0,
        faces: None,
        width: None,
        height: None,
        invalid_fraction: None,
        organised: false,
        sensor: None,
        fields: Vec::new(),
        bounding_box: None,
        unit: meta.unit.unwrap_or_default().name().to_string(),
        non_finite_points: 0,
        watertight: None,
        comments: meta.comments.clone(),
        obj_info: meta.obj_info.clone(),
        warnings: meta.warnings.clone(),
    };
    match &doc.geometry {
        Geometry::Cloud(c) => {
            r.points = c.len();
            r.fields = field_names(
                c.normals.is_some(),
                c.colors.is_some(),
                c.labels.is_some(),
                &c.scalars,
            );
            r.bounding_box = c.bounding_box().map(Into::into);
            r.non_finite_points = non_finite(&c.points);
        }
        Geometry::Range(img) => {
            r.points = img.valid_count();
            r.width = Some(img.width);
            r.height = Some(img.height);
            r.organised = true;
            r.invalid_fraction =
                (!img.is_empty()).then(|| 1.0 - img.valid_count() as f64 / img.len() as f64);
            r.fields = field_names(
                false,
                img.colors.is_some(),
                img.labels.is_some(),
                &img.scalars,
            );
            r.bounding_box = img.bounding_box().map(Into::into);
            r.sensor = Some(match &img.sensor {
                SensorModel::Pinhole(k) => SensorReport {
                    model: "pinhole".into(),
                    parameters: vec![k.fx, k.fy, k.cx, k.cy],
                    description: None,
                },
                SensorModel::Orthographic { x0, y0, dx, dy } => SensorReport {
                    model: "orthographic".into(),
                    parameters: vec![*x0, *y0, *dx, *dy],
                    description: None,
                },
                SensorModel::Scanner { description } => SensorReport {
                    model: "scanner".into(),
                    parameters: vec![],
                    description: Some(description.clone()),
                },
                other => SensorReport {
                    model: other.kind().into(),
                    parameters: vec![],
                    description: None,
                },
            });
        }
        Geometry::Mesh(m) => {
            r.points = m.vertices.len();
            r.faces = Some(m.faces.len());
            r.fields = field_names(
                m.vertex_normals.is_some(),
                m.vertex_colors.is_some(),
                m.face_labels.is_some(),
                &m.vertex_scalars,
            );
            r.bounding_box = m.bounding_box().map(Into::into);
            r.non_finite_points = non_finite(&m.vertices);
            r.watertight = Some(m.watertight_report());
        }
    }
    r
}

/// The summary of a cloud read in chunks ([`marr_io::ply::VertexChunks`]): the report of the
/// first chunk (format, fields, comments), with the points, the non-finite points and the
/// bounding box of every chunk. Equals [`describe`] of the whole file.
#[derive(Debug, Clone, Default)]
pub struct ChunkedInfo {
    report: Option<InfoReport>,
}

impl ChunkedInfo {
    /// Adds one chunk.
    pub fn add(&mut self, chunk: &Document) {
        let r = describe(chunk);
        let Some(acc) = &mut self.report else {
            self.report = Some(r);
            return;
        };
        acc.points += r.points;
        acc.non_finite_points += r.non_finite_points;
        acc.bounding_box = match (acc.bounding_box.take(), r.bounding_box) {
            (Some(a), Some(b)) => {
                let min: [f64; 3] = std::array::from_fn(|k| a.min[k].min(b.min[k]));
                let max: [f64; 3] = std::array::from_fn(|k| a.max[k].max(b.max[k]));
                Some(BoxReport {
                    min,
                    max,
                    extent: std::array::from_fn(|k| max[k] - min[k]),
                })
            }
            (a, b) => a.or(b),
        };
    }

    /// The report, `None` when no chunk was added.
    pub fn finish(self) -> Option<InfoReport> {
        self.report
    }
}
