//! The Python classes: `Geometry`, `Segmentation`, `ModelDb`.

use crate::convert::{
    grid_from, image_array, isometry_from, points_array, points_from, pose_array, to_python,
    vector_array, vectors_array, vectors_from,
};
use crate::errors::{Failure, Outcome};
use marr::geom::{PointCloud, RangeImage, SensorModel, TriangleMesh};
use marr::io::Geometry as RustGeometry;
use numpy::{PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// What a file holds, or what a function made: a point cloud, a range image (an organised
/// grid with its sensor model) or a triangle mesh. Lengths in metres; a range image's points
/// are in its sensor frame (x right, y down, z forward).
#[pyclass(module = "marr", frozen)]
#[derive(Debug, Clone)]
pub struct Geometry {
    /// The geometry.
    pub inner: RustGeometry,
    /// The file name it was read from (names the view in pose files and errors).
    pub name: Option<String>,
}

impl Geometry {
    /// Wraps a geometry.
    pub fn new(inner: RustGeometry, name: Option<String>) -> Self {
        Self { inner, name }
    }

    /// The name to use in errors and pose files (`"<memory>"` without a file).
    pub fn display_name(&self) -> String {
        self.name.clone().unwrap_or_else(|| "<memory>".into())
    }
}

fn colors_array<'py>(py: Python<'py>, c: &[[u8; 4]]) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let flat: Vec<u8> = c.iter().flat_map(|c| [c[0], c[1], c[2]]).collect();
    let n = c.len();
    numpy::ndarray::Array2::from_shape_vec((n, 3), flat)
        .map(|a| numpy::IntoPyArray::into_pyarray(a, py))
        .map_err(|e| Failure::library(e.to_string()).into())
}

#[pymethods]
impl Geometry {
    /// A point cloud from an `(N, 3)` float64 array of points (metres), with optional
    /// `(N, 3)` normals and `(N, 3)` uint8 RGB colours.
    #[staticmethod]
    #[pyo3(signature = (points, normals=None, colors=None))]
    fn from_points(
        points: PyReadonlyArray2<'_, f64>,
        normals: Option<PyReadonlyArray2<'_, f64>>,
        colors: Option<PyReadonlyArray2<'_, u8>>,
    ) -> PyResult<Self> {
        let pts = points_from(points.as_array(), "points")?;
        let mut c = PointCloud::from_points(pts);
        if let Some(n) = normals {
            let n = vectors_from(n.as_array(), "normals")?;
            if n.len() != c.len() {
                return Err(Failure::argument(format!(
                    "{} normals for {} points",
                    n.len(),
                    c.len()
                ))
                .into());
            }
            c.normals = Some(n);
        }
        if let Some(col) = colors {
            let a = col.as_array();
            if a.ncols() != 3 || a.nrows() != c.len() {
                return Err(Failure::argument(format!(
                    "colors must have shape ({}, 3), got {:?}",
                    c.len(),
                    a.shape()
                ))
                .into());
            }
            c.colors = Some(
                a.rows()
                    .into_iter()
                    .map(|r| [r[0], r[1], r[2], 255])
                    .collect(),
            );
        }
        Ok(Self::new(RustGeometry::Cloud(c), None))
    }

    /// A range image from an `(H, W, 3)` float64 grid of points (metres, sensor frame; a
    /// pixel with a NaN coordinate has no return). The sensor model is unknown (a scanner);
    /// `marr.segment` recovers a pinhole or orthographic model from the points when they fit
    /// one, as `marr segment` does for an organised PCD.
    #[staticmethod]
    fn from_grid(grid: PyReadonlyArray3<'_, f64>) -> PyResult<Self> {
        let (w, h, pts) = grid_from(grid.as_array())?;
        let img = RangeImage::from_points(
            w,
            h,
            pts,
            SensorModel::Scanner {
                description: String::new(),
            },
        )
        .map_err(Failure::from)?;
        Ok(Self::new(RustGeometry::Range(img), None))
    }

    /// A triangle mesh from `(V, 3)` float64 vertices (metres) and `(F, 3)` integer faces
    /// (vertex indices, counter-clockwise seen from outside).
    #[staticmethod]
    fn from_mesh(
        vertices: PyReadonlyArray2<'_, f64>,
        faces: PyReadonlyArray2<'_, i64>,
    ) -> PyResult<Self> {
        let v = points_from(vertices.as_array(), "vertices")?;
        let fa = faces.as_array();
        if fa.ncols() != 3 {
            return Err(Failure::argument(format!(
                "faces must have shape (F, 3), got {:?}",
                fa.shape()
            ))
            .into());
        }
        let mut faces = Vec::with_capacity(fa.nrows());
        for r in fa.rows() {
            let mut f = [0u32; 3];
            for k in 0..3 {
                f[k] = u32::try_from(r[k]).map_err(|_| {
                    Failure::argument(format!("face index {} is not a vertex index", r[k]))
                })?;
            }
            faces.push(f);
        }
        let m = TriangleMesh::try_new(v, faces).map_err(Failure::from)?;
        Ok(Self::new(RustGeometry::Mesh(m), None))
    }

    /// `"cloud"`, `"range_image"` or `"mesh"`.
    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind()
    }

    /// The file name it was read from, or None.
    #[getter]
    fn name(&self) -> Option<String> {
        self.name.clone()
    }

    /// `(N, 3)` float64 points (metres): a cloud's points, a mesh's vertices, a range image's
    /// valid pixels in row-major order (their pixels: `pixel_of_point`).
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        match &self.inner {
            RustGeometry::Cloud(c) => points_array(py, &c.points),
            RustGeometry::Mesh(m) => points_array(py, &m.vertices),
            RustGeometry::Range(r) => {
                let pts: Vec<_> = r
                    .points
                    .iter()
                    .zip(&r.valid)
                    .filter(|(_, v)| **v)
                    .map(|(p, _)| *p)
                    .collect();
                points_array(py, &pts)
            }
        }
    }

    /// `(N, 3)` float64 unit normals per point of `points`, or None (a range image's come
    /// from its normal fields, NaN where a pixel has none).
    #[getter]
    fn normals<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        match &self.inner {
            RustGeometry::Cloud(c) => c.normals.as_deref().map(|n| vectors_array(py, n)),
            RustGeometry::Mesh(m) => m.vertex_normals.as_deref().map(|n| vectors_array(py, n)),
            RustGeometry::Range(r) => r.normals().map(|n| {
                let v: Vec<_> = n
                    .into_iter()
                    .zip(&r.valid)
                    .filter(|(_, v)| **v)
                    .map(|(n, _)| n)
                    .collect();
                vectors_array(py, &v)
            }),
        }
    }

    /// `(N, 3)` uint8 RGB colours per point of `points`, or None.
    #[getter]
    fn colors<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<u8>>>> {
        let c: Option<Vec<[u8; 4]>> = match &self.inner {
            RustGeometry::Cloud(c) => c.colors.clone(),
            RustGeometry::Mesh(m) => m.vertex_colors.clone(),
            RustGeometry::Range(r) => r.colors.as_ref().map(|c| {
                c.iter()
                    .zip(&r.valid)
                    .filter(|(_, v)| **v)
                    .map(|(c, _)| *c)
                    .collect()
            }),
        };
        c.map(|c| colors_array(py, &c)).transpose()
    }

    /// `(N,)` uint32 labels per point of `points` (a file's `label` field), or None.
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Option<Bound<'py, numpy::PyArray1<u32>>> {
        match &self.inner {
            RustGeometry::Cloud(c) => c.labels.clone().map(|l| vector_array(py, l)),
            RustGeometry::Mesh(_) => None,
            RustGeometry::Range(r) => r.labels.as_ref().map(|l| {
                let v: Vec<u32> = l
                    .iter()
                    .zip(&r.valid)
                    .filter(|(_, v)| **v)
                    .map(|(l, _)| *l)
                    .collect();
                vector_array(py, v)
            }),
        }
    }

    /// `(F, 3)` int64 vertex indices of a mesh's triangles, or None.
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<i64>>>> {
        let RustGeometry::Mesh(m) = &self.inner else {
            return Ok(None);
        };
        let flat: Vec<i64> = m.faces.iter().flat_map(|f| f.map(i64::from)).collect();
        numpy::ndarray::Array2::from_shape_vec((m.faces.len(), 3), flat)
            .map(|a| Some(numpy::IntoPyArray::into_pyarray(a, py)))
            .map_err(|e| Failure::library(e.to_string()).into())
    }

    /// `(H, W, 3)` float64 grid of a range image's points (metres, sensor frame; NaN where
    /// a pixel has no return), or None for clouds and meshes.
    #[getter]
    fn grid<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray3<f64>>> {
        let RustGeometry::Range(r) = &self.inner else {
            return None;
        };
        Some(crate::convert::grid_array(
            py,
            r.width,
            r.height,
            r.points.iter().zip(&r.valid).map(
                |(p, v)| {
                    if *v {
                        [p.x, p.y, p.z]
                    } else {
                        [f64::NAN; 3]
                    }
                },
            ),
        ))
    }

    /// `(H, W, 3)` float64 per-pixel unit normals of a range image (NaN where none), or None.
    #[getter]
    fn grid_normals<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray3<f64>>> {
        let RustGeometry::Range(r) = &self.inner else {
            return None;
        };
        // Straight from the normal fields (no intermediate vector of normals).
        let [ix, iy, iz] = r.normal_field_indices()?;
        let (x, y, z) = (
            &r.scalars[ix].values,
            &r.scalars[iy].values,
            &r.scalars[iz].values,
        );
        Some(crate::convert::grid_array(
            py,
            r.width,
            r.height,
            (0..r.len()).map(|i| {
                if r.valid[i] {
                    [x[i], y[i], z[i]]
                } else {
                    [f64::NAN; 3]
                }
            }),
        ))
    }

    /// `(H, W)` bool: which pixels of a range image have a return, or None.
    #[getter]
    fn valid<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<bool>>>> {
        let RustGeometry::Range(r) = &self.inner else {
            return Ok(None);
        };
        image_array(py, r.width, r.height, r.valid.clone()).map(Some)
    }

    /// `(N,)` int64 row-major pixel index of each point of a range image (`row * W + col`),
    /// or None.
    #[getter]
    fn pixel_of_point<'py>(&self, py: Python<'py>) -> Option<Bound<'py, numpy::PyArray1<i64>>> {
        let RustGeometry::Range(r) = &self.inner else {
            return None;
        };
        let v: Vec<i64> = r
            .valid
            .iter()
            .enumerate()
            .filter(|(_, v)| **v)
            .map(|(i, _)| i as i64)
            .collect();
        Some(vector_array(py, v))
    }

    /// The sensor model of a range image as a dict (`{"Pinhole": {"fx": .., "fy": ..,
    /// "cx": .., "cy": ..}}` in pixels, `{"Orthographic": {"x0", "y0", "dx", "dy"}}` in
    /// metres, `{"Scanner": {"description": ..}}`), or None.
    #[getter]
    fn sensor<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        match &self.inner {
            RustGeometry::Range(r) => to_python(py, &r.sensor).map(Some),
            _ => Ok(None),
        }
    }

    /// `(4, 4)` pose of the sensor in the world (`world_from_sensor`, metres) of a range
    /// image, a cloud's viewpoint, or None.
    #[getter]
    fn world_from_sensor<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        match &self.inner {
            RustGeometry::Range(r) => Some(pose_array(py, &r.world_from_sensor)),
            RustGeometry::Cloud(c) => c.viewpoint.as_ref().map(|p| pose_array(py, p)),
            RustGeometry::Mesh(_) => None,
        }
    }

    /// `{name: (N,) float64}`: the scalar fields per point of `points` (curvature output
    /// holds `k1 k2 H K shape_index shape_index_cosmos curvedness`).
    #[getter]
    fn scalars<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let (fields, mask): (&[marr::geom::ScalarField], Option<&[bool]>) = match &self.inner {
            RustGeometry::Cloud(c) => (&c.scalars, None),
            RustGeometry::Mesh(m) => (&m.vertex_scalars, None),
            RustGeometry::Range(r) => (&r.scalars, Some(&r.valid)),
        };
        for f in fields {
            let v: Vec<f64> = match mask {
                None => f.values.clone(),
                Some(m) => f
                    .values
                    .iter()
                    .zip(m)
                    .filter(|(_, v)| **v)
                    .map(|(x, _)| *x)
                    .collect(),
            };
            d.set_item(&f.name, vector_array(py, v))?;
        }
        Ok(d)
    }

    /// The same geometry as a point cloud (a range image's valid pixels, a mesh's vertices).
    fn to_cloud(&self) -> Self {
        Self::new(
            RustGeometry::Cloud(self.inner.to_cloud()),
            self.name.clone(),
        )
    }

    /// Number of points (valid pixels of a range image, vertices of a mesh).
    fn __len__(&self) -> usize {
        match &self.inner {
            RustGeometry::Cloud(c) => c.len(),
            RustGeometry::Mesh(m) => m.vertices.len(),
            RustGeometry::Range(r) => r.valid_count(),
        }
    }

    fn __repr__(&self) -> String {
        let name = self
            .name
            .as_ref()
            .map(|n| format!(" from {n:?}"))
            .unwrap_or_default();
        match &self.inner {
            RustGeometry::Cloud(c) => format!("<marr.Geometry cloud of {} points{name}>", c.len()),
            RustGeometry::Mesh(m) => format!(
                "<marr.Geometry mesh of {} vertices, {} faces{name}>",
                m.vertices.len(),
                m.faces.len()
            ),
            RustGeometry::Range(r) => format!(
                "<marr.Geometry range_image {} x {}, {} valid pixels{name}>",
                r.width,
                r.height,
                r.valid_count()
            ),
        }
    }
}

/// The outcome of `marr.segment`: labels per pixel, the surfaces and the B-rep (seed 003).
#[pyclass(module = "marr", frozen)]
pub struct Segmentation {
    /// The segmented image (with a recovered sensor model).
    pub segmented: marr::pipelines::segment::SegmentedImage,
    /// The name of the STEP shell (the input's file stem).
    pub name: String,
}

#[pymethods]
impl Segmentation {
    /// `(H, W)` int32 labels (0 = no surface; surface `k` has label `k`).
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i32>>> {
        let img = &self.segmented.image;
        let v: Vec<i32> = self
            .segmented
            .segmentation
            .partition
            .labels
            .iter()
            .map(|&l| i32::try_from(l).unwrap_or(i32::MAX))
            .collect();
        image_array(py, img.width, img.height, v)
    }

    /// One dict per B-rep surface: `id`, `label`, `kind` (`plane`, `cylinder`, `cone`,
    /// `sphere`, ...), `area_px`, `rms_m`, `max_m` (as `report.json` of `marr segment`).
    #[getter]
    fn surfaces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s: Vec<marr::pipelines::segment::SurfaceReport> = self
            .segmented
            .brep
            .surfaces
            .iter()
            .map(|s| marr::pipelines::segment::SurfaceReport {
                id: s.id,
                label: s.label,
                kind: s.surface.kind(),
                area_px: s.area_px,
                rms_m: s.rms_m,
                max_m: s.max_m,
            })
            .collect();
        to_python(py, &s)
    }

    /// The B-rep as a dict (the schema of `brep.json`, metres, sensor frame).
    #[getter]
    fn brep<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.segmented.brep)
    }

    /// The segmentation's diagnostics as a dict (`tau_used_m`, seeds, regions, ...).
    #[getter]
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.segmented.segmentation.diagnostics)
    }

    /// The distance threshold tau the segmentation used (metres).
    #[getter]
    fn tau(&self) -> f64 {
        self.segmented.segmentation.diagnostics.tau_used_m
    }

    /// The image segmented, as a `Geometry` (its sensor model recovered from the points
    /// when the input had none).
    #[getter]
    fn image(&self) -> Geometry {
        Geometry::new(RustGeometry::Range(self.segmented.image.clone()), None)
    }

    /// Writes the surfaces as an AP214 STEP face set (`model.step` of `marr segment`); returns
    /// the number of faces written. Refuses to replace an existing file unless `overwrite`.
    #[pyo3(signature = (path, overwrite=false))]
    fn write_step(&self, py: Python<'_>, path: PathBuf, overwrite: bool) -> PyResult<usize> {
        let r: Outcome<usize> = py.detach(|| {
            use marr::io::step_write::{step_shell_to_string, StepWriteOptions};
            let s = &self.segmented;
            let export = marr::pipelines::segment::step_export(
                &s.brep,
                &s.image,
                &s.segmentation.partition.labels,
                &self.name,
            );
            let n = export.shell.faces.len();
            if n == 0 {
                return Err(Failure::library(format!(
                    "no STEP face to write: none of the {} surfaces could be exported as a \
                     bounded STEP face",
                    s.brep.surfaces.len()
                )));
            }
            let text = step_shell_to_string(&export.shell, &StepWriteOptions::default(), &path)?;
            marr::io::output::write_file(&path, text.as_bytes(), overwrite)?;
            Ok(n)
        });
        Ok(r?)
    }

    fn __repr__(&self) -> String {
        format!(
            "<marr.Segmentation {} surfaces, {} labelled pixels, tau {:.3} mm>",
            self.segmented.brep.surfaces.len(),
            self.segmented.segmentation.partition.labelled_count(),
            self.segmented.segmentation.diagnostics.tau_used_m * 1e3
        )
    }
}

/// The SQLite model database (`marr db`): add models, list them, recognise views.
#[pyclass(module = "marr", frozen)]
pub struct ModelDb {
    path: PathBuf,
    recognizer: Mutex<Option<Arc<marr::recognize::Recognizer>>>,
}

impl ModelDb {
    fn recognizer(&self) -> Outcome<Arc<marr::recognize::Recognizer>> {
        let mut slot = self
            .recognizer
            .lock()
            .map_err(|_| Failure::library("the recognizer cache was poisoned"))?;
        if let Some(r) = slot.as_ref() {
            return Ok(r.clone());
        }
        let r = Arc::new(marr::pipelines::recognize::open_recognizer(&self.path)?);
        *slot = Some(r.clone());
        Ok(r)
    }

    fn forget(&self) {
        if let Ok(mut s) = self.recognizer.lock() {
            *s = None;
        }
    }
}

#[pymethods]
impl ModelDb {
    /// Opens (or, on the first `add`, creates) the database at `path`.
    #[new]
    fn py_new(path: PathBuf) -> Self {
        Self {
            path,
            recognizer: Mutex::new(None),
        }
    }

    /// The database file.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// Adds a model (a built-in part name, `marr.part_names()`, or a mesh file in `unit`)
    /// with all its representations and `views` rendered views (default 320), as `marr db
    /// add`; returns the report as a dict.
    #[pyo3(signature = (model, name=None, unit=None, views=None))]
    fn add<'py>(
        &self,
        py: Python<'py>,
        model: std::ffi::OsString,
        name: Option<String>,
        unit: Option<&str>,
        views: Option<usize>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let unit = crate::functions::parse_unit(unit)?;
        let mut params = marr::pipelines::db::DbAddParams {
            name,
            unit,
            ..Default::default()
        };
        if let Some(v) = views {
            params.views = v;
        }
        let r: Outcome<_> = py.detach(|| {
            Ok(marr::pipelines::db::add_part_or_file(
                &self.path, &model, &params,
            )?)
        });
        self.forget();
        to_python(py, &r?)
    }

    /// The objects stored, one dict each (as `marr db list --json`).
    fn list<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let r: Outcome<_> = py.detach(|| Ok(marr::pipelines::db::list(&self.path)?));
        to_python(py, &r?)
    }

    /// One object's record as a dict (as `marr db show NAME --json`).
    fn show<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        let r: Outcome<_> = py.detach(|| Ok(marr::pipelines::db::show(&self.path, name)?));
        to_python(py, &r?)
    }

    /// Removes an object with its representations and views (as `marr db remove`).
    fn remove<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        let r: Outcome<_> = py.detach(|| Ok(marr::pipelines::db::remove(&self.path, name)?));
        self.forget();
        to_python(py, &r?)
    }

    /// Recognises the objects in a view (see `marr.recognize`); returns the report as a dict
    /// (the JSON of `marr recognize --json`: poses `sensor_from_model` in the input's frame).
    #[pyo3(signature = (view, clutter="auto", coarse="patches", top=5))]
    fn recognize<'py>(
        &self,
        py: Python<'py>,
        view: &Geometry,
        clutter: &str,
        coarse: &str,
        top: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        use marr::pipelines::recognize::{
            query_view, recognize_image, ClutterMode, RecognizeOptions,
        };
        let mut opts = RecognizeOptions {
            clutter: match clutter {
                "auto" => ClutterMode::Auto,
                "on" => ClutterMode::On,
                "off" => ClutterMode::Off,
                other => {
                    return Err(Failure::argument(format!(
                        "clutter must be \"auto\", \"on\" or \"off\", got {other:?}"
                    ))
                    .into())
                }
            },
            ..Default::default()
        };
        opts.params.coarse = match coarse {
            "patches" => marr::recognize::CoarseMethod::Patches,
            "egi" => marr::recognize::CoarseMethod::Egi,
            other => {
                return Err(Failure::argument(format!(
                    "coarse must be \"patches\" or \"egi\", got {other:?}"
                ))
                .into())
            }
        };
        let geometry = view.inner.clone();
        let name = view.display_name();
        let r: Outcome<_> = py.detach(|| {
            let q = query_view(geometry)
                .map_err(|e| Failure::from(e).context(&format!("{name}: as a query")))?;
            let t = std::time::Instant::now();
            let rec = self.recognizer()?;
            let load_s = t.elapsed().as_secs_f64();
            let mut report = recognize_image(&rec, &q.image, &opts)?;
            report.best.seconds.load = load_s;
            report.best.candidates.truncate(top.max(1));
            if let Some(objs) = &mut report.objects {
                for o in objs.iter_mut() {
                    o.candidates.truncate(top.max(1));
                }
            }
            Ok(report.in_input_frame(&q.file_from_query))
        });
        to_python(py, &r?)
    }

    fn __repr__(&self) -> String {
        format!("<marr.ModelDb {}>", self.path.display())
    }
}

/// Checks an optional `(4, 4)` pose argument.
pub fn optional_pose(
    a: Option<PyReadonlyArray2<'_, f64>>,
    what: &str,
) -> Outcome<Option<marr::geom::Isometry3<f64>>> {
    a.map(|a| isometry_from(a.as_array(), what)).transpose()
}
