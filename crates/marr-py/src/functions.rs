//! The module-level functions: each calls the pipeline `marr-cli` calls for the same
//! command, with the GIL released.

use crate::convert::{pose_array, to_python};
use crate::errors::{Failure, Outcome};
use crate::types::{optional_pose, Geometry, Segmentation};
use marr::io::{self, Document, Encoding, LengthUnit, ReadOptions, WriteOptions};
use marr::register::icp::{IcpMethod, IcpParams};
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use std::path::{Path, PathBuf};

/// `"m"`, `"mm"`, `"cm"`, `"in"` or None.
pub fn parse_unit(unit: Option<&str>) -> Outcome<Option<LengthUnit>> {
    unit.map(|u| {
        LengthUnit::parse(u).ok_or_else(|| {
            Failure::argument(format!(
                "unit must be \"m\", \"mm\", \"cm\" or \"in\", got {u:?}"
            ))
        })
    })
    .transpose()
}

fn file_name(path: &Path) -> String {
    marr::pipelines::merge::view_name(path)
}

/// Reads any file marr reads (format from the content; `unit` for formats without one).
#[pyfunction]
#[pyo3(signature = (path, unit=None))]
pub fn read(py: Python<'_>, path: PathBuf, unit: Option<&str>) -> PyResult<Geometry> {
    let opts = ReadOptions {
        unit: parse_unit(unit)?,
        ..Default::default()
    };
    let r: Outcome<_> = py.detach(|| Ok(io::read_path(&path, &opts)?));
    Ok(Geometry::new(r?.geometry, Some(file_name(&path))))
}

/// Writes a geometry (format from the extension), as `marr convert` does.
#[pyfunction]
#[pyo3(signature = (path, geometry, encoding="binary", overwrite=false))]
pub fn write(
    py: Python<'_>,
    path: PathBuf,
    geometry: &Geometry,
    encoding: &str,
    overwrite: bool,
) -> PyResult<()> {
    let encoding = match encoding {
        "ascii" => Encoding::Ascii,
        "binary" => Encoding::BinaryLittleEndian,
        "binary-be" => Encoding::BinaryBigEndian,
        "compressed" => Encoding::BinaryCompressed,
        other => {
            return Err(Failure::argument(format!(
                "encoding must be \"ascii\", \"binary\", \"binary-be\" or \"compressed\", got {other:?}"
            ))
            .into())
        }
    };
    let opts = WriteOptions {
        encoding,
        overwrite,
        ..Default::default()
    };
    let r: Outcome<()> = py.detach(|| {
        let doc = Document::new(geometry.inner.clone());
        Ok(io::write_path(&doc, &path, &opts)?)
    });
    Ok(r?)
}

/// Normals (`marr normals`): returns `(geometry with normals, summary dict)`.
#[pyfunction]
#[pyo3(signature = (geometry, k=None, radius=None, viewpoint=None, robust=false))]
pub fn estimate_normals<'py>(
    py: Python<'py>,
    geometry: &Geometry,
    k: Option<usize>,
    radius: Option<f64>,
    viewpoint: Option<[f64; 3]>,
    robust: bool,
) -> PyResult<Bound<'py, PyTuple>> {
    use marr::pipelines::normals::{normals_for, NormalsRequest};
    let req = NormalsRequest {
        k,
        radius_m: radius,
        robust,
        viewpoint: viewpoint.map(|[x, y, z]| marr::geom::Point3::new(x, y, z)),
    };
    let name = geometry.display_name();
    let r: Outcome<_> = py.detach(|| {
        normals_for(&geometry.inner, &req)
            .map_err(|e| Failure::from(e).context(&format!("normals of {name}")))
    });
    let (g, summary) = r?;
    let g = Geometry::new(g, geometry.name.clone());
    PyTuple::new(
        py,
        [g.into_pyobject(py)?.into_any(), to_python(py, &summary)?],
    )
}

/// Curvature (`marr curvature`): returns `(cloud with normals and the scalar fields k1 k2 H
/// K shape_index shape_index_cosmos curvedness, (H, W) uint8 HK class codes or None, summary)`.
#[pyfunction]
#[pyo3(signature = (geometry, estimator=None, smooth=15, k=20, planar_threshold=None))]
pub fn curvature<'py>(
    py: Python<'py>,
    geometry: &Geometry,
    estimator: Option<&str>,
    smooth: usize,
    k: usize,
    planar_threshold: Option<f64>,
) -> PyResult<Bound<'py, PyTuple>> {
    use marr::pipelines::curvature::{curvature_for, CurvatureRequest, Estimator};
    let estimator = match estimator {
        None => None,
        Some("bicubic") => Some(Estimator::Bicubic),
        Some("quadric") => Some(Estimator::Quadric),
        Some("finite-difference") => Some(Estimator::FiniteDifference),
        Some("cloud-quadric") => Some(Estimator::CloudQuadric),
        Some("mesh") => Some(Estimator::Mesh),
        Some(other) => {
            return Err(Failure::argument(format!(
                "estimator must be one of \"bicubic\", \"quadric\", \"finite-difference\", \
                 \"cloud-quadric\", \"mesh\", got {other:?}"
            ))
            .into())
        }
    };
    let mut req = CurvatureRequest {
        estimator,
        smooth_iterations: smooth,
        k,
        ..Default::default()
    };
    if let Some(t) = planar_threshold {
        req.planar_threshold = t;
    }
    let name = geometry.display_name();
    let r: Outcome<_> = py.detach(|| {
        curvature_for(&geometry.inner, &req)
            .map_err(|e| Failure::from(e).context(&format!("curvature of {name}")))
    });
    let out = r?;
    // HK classes as codes into `HK_CLASSES` (a NumPy array of 200,000 Python strings
    // cost 40 ms, 15 % of the whole call on bun000).
    let hk = match (&out.hk, &geometry.inner) {
        (Some(hk), io::Geometry::Range(img)) => {
            use marr::pipelines::curvature::HK_CLASSES;
            let codes: Vec<u8> = hk
                .classes
                .iter()
                .map(|c| {
                    HK_CLASSES
                        .iter()
                        .position(|k| k == c)
                        .unwrap_or(HK_CLASSES.len() - 1) as u8
                })
                .collect();
            crate::convert::image_array(py, img.width, img.height, codes)?.into_any()
        }
        _ => py.None().into_bound(py),
    };
    let g = Geometry::new(io::Geometry::Cloud(out.cloud), geometry.name.clone());
    PyTuple::new(
        py,
        [
            g.into_pyobject(py)?.into_any(),
            hk,
            to_python(py, &out.summary)?,
        ],
    )
}

fn icp_method(m: &str) -> Outcome<IcpMethod> {
    Ok(match m {
        "point-to-point" => IcpMethod::PointToPoint,
        "point-to-plane" => IcpMethod::PointToPlane,
        "point-to-triangle" => IcpMethod::PointToTriangle,
        other => {
            return Err(Failure::argument(format!(
                "method must be \"point-to-point\", \"point-to-plane\" or \"point-to-triangle\", got {other:?}"
            )))
        }
    })
}

/// ICP from an initial pose (`marr register`): returns `(summary dict, aligned source)`.
/// `init` is a `(4, 4)` target_from_source or a pose file (JSON or `.conf`, read with the
/// two geometries' file names as `--init` is).
#[pyfunction]
#[pyo3(signature = (source, target, method="point-to-plane", init=None, init_file=None, max_distance=None, iterations=None))]
#[allow(clippy::too_many_arguments)]
pub fn register<'py>(
    py: Python<'py>,
    source: &Geometry,
    target: &Geometry,
    method: &str,
    init: Option<PyReadonlyArray2<'_, f64>>,
    init_file: Option<PathBuf>,
    max_distance: Option<f64>,
    iterations: Option<usize>,
) -> PyResult<Bound<'py, PyTuple>> {
    use marr::pipelines::register::{read_init_pose, register_geometries, RegisterRequest};
    let mut params = IcpParams {
        method: icp_method(method)?,
        ..Default::default()
    };
    if let Some(d) = max_distance {
        params.max_correspondence_distance_m = d;
    }
    if let Some(n) = iterations {
        params.max_iterations = n;
    }
    let init = match (optional_pose(init, "init")?, init_file) {
        (Some(p), None) => Some(p),
        (None, Some(f)) => Some(
            read_init_pose(
                &f,
                Path::new(&source.display_name()),
                Path::new(&target.display_name()),
            )
            .map_err(Failure::from)?,
        ),
        (None, None) => None,
        (Some(_), Some(_)) => {
            return Err(Failure::argument("give init or init_file, not both").into())
        }
    };
    let (sn, tn) = (source.display_name(), target.display_name());
    let r: Outcome<_> = py.detach(|| {
        register_geometries(
            &source.inner,
            &target.inner,
            &RegisterRequest { params, init },
        )
        .map_err(|e| Failure::from(e).context(&format!("registering {sn} onto {tn}")))
    });
    let out = r?;
    let aligned = Geometry::new(io::Geometry::Cloud(out.aligned), source.name.clone());
    PyTuple::new(
        py,
        [
            to_python(py, &out.summary)?,
            aligned.into_pyobject(py)?.into_any(),
        ],
    )
}

/// Global alignment, then ICP (`marr register --global`): returns `(summary dict, aligned
/// source)`.
#[pyfunction]
#[pyo3(signature = (source, target, method="point-to-plane", voxel=None, max_distance=None, iterations=None))]
pub fn register_global<'py>(
    py: Python<'py>,
    source: &Geometry,
    target: &Geometry,
    method: &str,
    voxel: Option<f64>,
    max_distance: Option<f64>,
    iterations: Option<usize>,
) -> PyResult<Bound<'py, PyTuple>> {
    use marr::pipelines::merge::{
        register_global_geometries, GlobalRegisterParams, RefineOverrides,
    };
    let params = GlobalRegisterParams {
        voxel_size_m: voxel,
        refine: RefineOverrides {
            method: Some(icp_method(method)?),
            max_correspondence_distance_m: max_distance,
            max_iterations: iterations,
        },
        ..Default::default()
    };
    let (sn, tn) = (source.display_name(), target.display_name());
    let r: Outcome<_> = py.detach(|| {
        register_global_geometries(
            (source.inner.clone(), Path::new(&sn)),
            (target.inner.clone(), Path::new(&tn)),
            &params,
        )
        .map_err(|e| Failure::from(e).context(&format!("registering {sn} onto {tn}")))
    });
    let out = r?;
    let aligned = Geometry::new(io::Geometry::Cloud(out.aligned), source.name.clone());
    PyTuple::new(
        py,
        [
            to_python(py, &out.summary)?,
            aligned.into_pyobject(py)?.into_any(),
        ],
    )
}

/// Merges views into one model (`marr merge`): returns `(summary dict, model cloud, list of
/// (4, 4) world_from_view)`. `poses` is a pose file (`.conf`, JSON, Redwood `.log`) naming
/// the views by their file names.
#[pyfunction]
#[pyo3(signature = (views, poses=None, gauge="fit-given"))]
pub fn merge<'py>(
    py: Python<'py>,
    views: Vec<PyRef<'py, Geometry>>,
    poses: Option<PathBuf>,
    gauge: &str,
) -> PyResult<Bound<'py, PyTuple>> {
    use marr::pipelines::merge::{merge_geometries, read_view_poses, MergeParams};
    use marr::register::multiview::{Gauge, MultiviewParams};
    let params = MergeParams {
        multiview: MultiviewParams {
            gauge: match gauge {
                "fit-given" => Gauge::FitGiven,
                "first-view" => Gauge::FirstView,
                other => {
                    return Err(Failure::argument(format!(
                        "gauge must be \"fit-given\" or \"first-view\", got {other:?}"
                    ))
                    .into())
                }
            },
            ..Default::default()
        },
        ..Default::default()
    };
    let named: Vec<(io::Geometry, String)> = views
        .iter()
        .enumerate()
        .map(|(k, g)| {
            (
                g.inner.clone(),
                g.name.clone().unwrap_or_else(|| format!("view{k}")),
            )
        })
        .collect();
    let r: Outcome<_> = py.detach(|| {
        let names: Vec<String> = named.iter().map(|(_, n)| n.clone()).collect();
        let given = match &poses {
            Some(p) => read_view_poses(p, &names)?,
            None => vec![None; names.len()],
        };
        Ok(merge_geometries(named, &given, &params)?)
    });
    let m = r?;
    let poses: Vec<Bound<'py, PyAny>> = m
        .world_from_view
        .iter()
        .map(|p| pose_array(py, p).into_any())
        .collect();
    let model = Geometry::new(io::Geometry::Cloud(m.model), None);
    PyTuple::new(
        py,
        [
            to_python(py, &m.summary)?,
            model.into_pyobject(py)?.into_any(),
            pyo3::types::PyList::new(py, poses)?.into_any(),
        ],
    )
}

/// Segmentation and B-rep of a range image (`marr segment`).
#[pyfunction]
#[pyo3(signature = (image, tau=None, params=None))]
pub fn segment(
    py: Python<'_>,
    image: &Geometry,
    tau: Option<f64>,
    params: Option<String>,
) -> PyResult<Segmentation> {
    use marr::pipelines::segment::{segment_image, segment_params};
    if let Some(t) = tau {
        if !(t.is_finite() && t > 0.0) {
            return Err(Failure::argument(format!(
                "tau must be a positive distance in metres, got {t}"
            ))
            .into());
        }
    }
    let io::Geometry::Range(img) = &image.inner else {
        return Err(Failure::argument(format!(
            "{}: expected a range image (organised PCD, PLY scan, depth image or an (H, W, 3) grid), got a {}",
            image.display_name(),
            image.inner.kind().replace('_', " ")
        ))
        .into());
    };
    let name = image
        .name
        .as_deref()
        .and_then(|n| Path::new(n).file_stem())
        .map_or_else(|| "marr".to_string(), |s| s.to_string_lossy().into_owned());
    let img = img.clone();
    let r: Outcome<_> = py.detach(|| {
        let (seg, brep) = segment_params(params.as_deref().map(|t| (t, Path::new("params"))), tau)?;
        Ok(segment_image(img, &seg, &brep)?)
    });
    Ok(Segmentation {
        segmented: r?,
        name,
    })
}

/// The names of the HK classes, in the order of the codes `curvature` returns.
#[pyfunction]
pub fn hk_classes() -> Vec<&'static str> {
    marr::pipelines::curvature::HK_CLASSES
        .iter()
        .map(|c| marr::pipelines::curvature::hk_name(*c))
        .collect()
}

/// The built-in part names (`marr db parts`).
#[pyfunction]
pub fn part_names() -> Vec<String> {
    marr::sim::parts::names()
        .into_iter()
        .map(|s| s.to_string())
        .collect()
}

/// Simulates a range scan of a model (`marr scan`): returns `(range image, (H, W) uint16
/// labels, summary dict)`.
#[pyfunction]
#[pyo3(signature = (model, sensor="pinhole", size=None, spacing=None, noise="none", sigma=None, seed=1, world_from_sensor=None, view=None, unit=None))]
#[allow(clippy::too_many_arguments)]
pub fn scan<'py>(
    py: Python<'py>,
    model: std::ffi::OsString,
    sensor: &str,
    size: Option<(usize, usize)>,
    spacing: Option<f64>,
    noise: &str,
    sigma: Option<f64>,
    seed: u64,
    world_from_sensor: Option<PyReadonlyArray2<'_, f64>>,
    view: Option<[f64; 3]>,
    unit: Option<&str>,
) -> PyResult<Bound<'py, PyTuple>> {
    use marr::pipelines::scan::{
        noise_model, orbit_pose, scan_mesh, sim_sensor, NoiseKind, ScanRequest, SensorKind,
    };
    let kind = match sensor {
        "pinhole" => SensorKind::Pinhole,
        "ortho" => SensorKind::Orthographic,
        "triangulation" => SensorKind::Triangulation,
        other => {
            return Err(Failure::argument(format!(
                "sensor must be \"pinhole\", \"ortho\" or \"triangulation\", got {other:?}"
            ))
            .into())
        }
    };
    let noise = match noise {
        "none" => NoiseKind::None,
        "abw" => NoiseKind::Abw,
        "perceptron" => NoiseKind::Perceptron,
        other => {
            return Err(Failure::argument(format!(
                "noise must be \"none\", \"abw\" or \"perceptron\", got {other:?}"
            ))
            .into())
        }
    };
    let unit = parse_unit(unit)?;
    let pose = optional_pose(world_from_sensor, "world_from_sensor")?;
    if pose.is_some() && view.is_some() {
        return Err(Failure::argument("give world_from_sensor or view, not both").into());
    }
    let r: Outcome<_> = py.detach(|| {
        let loaded = marr::pipelines::model::load_model(&model, unit)?;
        let bounds = loaded
            .mesh
            .bounding_box()
            .ok_or_else(|| Failure::library("the model has no finite vertex"))?;
        let sensor = sim_sensor(kind, size, spacing, &bounds)?;
        let noise = noise_model(noise, seed, sigma)?;
        let world_from_sensor = match (pose, view) {
            (Some(p), _) => Some(p),
            (None, Some([az, el, d])) => Some(orbit_pose(az, el, d, &bounds)?),
            (None, None) => None,
        };
        let req = ScanRequest {
            sensor,
            world_from_sensor,
            noise,
        };
        Ok(scan_mesh(&loaded.mesh, &req)?)
    });
    let out = r?;
    let (w, h) = (out.scan.image.width, out.scan.image.height);
    let labels = crate::convert::image_array(py, w, h, out.label_image)?;
    let image = Geometry::new(io::Geometry::Range(out.scan.image), None);
    PyTuple::new(
        py,
        [
            image.into_pyobject(py)?.into_any(),
            labels.into_any(),
            to_python(py, &out.summary)?,
        ],
    )
}
