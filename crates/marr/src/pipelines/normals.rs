//! `marr normals`: normals for whatever a file holds.
//!
//! Range images use their pixel grid (5 x 5 windows, no tree, normals facing the sensor)
//! unless a k-NN or radius neighbourhood is asked for; clouds and mesh vertices use a k-d
//! tree. The output keeps what the input was (issue 14 item 6): a range image stays a grid
//! with its normals in the fields `normal_x/y/z` ([`RangeImage::set_normals`]; NaN where a
//! pixel has none), so the output feeds `segment` and `curvature`; a mesh keeps its faces
//! and gets vertex normals; a cloud gets normals.

use marr_features::normals::{
    estimate_normals, estimate_normals_range_image, McdParams, Neighborhood, NormalParams,
    Orientation, OrientationUsed, RangeNormalParams, TangentEstimator,
};
use marr_features::FeatureError;
use marr_geom::{Point3, RangeImage, Vector3};
use marr_io::Geometry;
use serde::Serialize;

/// What the caller asked for (the CLI flags).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NormalsRequest {
    /// `k` nearest neighbours (default 20 for clouds).
    pub k: Option<usize>,
    /// Radius neighbourhood (metres).
    pub radius_m: Option<f64>,
    /// Robust MCD tangent planes (seed 002 §3.3).
    pub robust: bool,
    /// Orient toward this point (the input's frame).
    pub viewpoint: Option<Point3<f64>>,
}

/// Summary of a normals run (the JSON of `marr normals --json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct NormalsSummary {
    /// Input points (valid pixels for range images).
    pub points: usize,
    /// Points that received a normal.
    pub estimated: usize,
    /// `grid window 5x5`, `knn 20`, `radius 0.01 m`.
    pub neighborhood: String,
    /// `pca` or `mcd`.
    pub estimator: String,
    /// `sensor`, `viewpoint x,y,z` or `propagated (n components)`.
    pub orientation: String,
    /// Seconds spent estimating.
    pub seconds: f64,
}

/// Estimates normals for a geometry and returns the geometry carrying them, of the input's
/// kind (module docs); [`Geometry::to_cloud`] gives the points with their normals.
///
/// # Errors
/// [`FeatureError`] for invalid parameters or an input with no finite point.
pub fn normals_for(
    geometry: &Geometry,
    req: &NormalsRequest,
) -> Result<(Geometry, NormalsSummary), FeatureError> {
    let t = std::time::Instant::now();
    let estimator = if req.robust {
        TangentEstimator::Mcd(McdParams::default())
    } else {
        TangentEstimator::Pca
    };
    let est_name = if req.robust { "mcd" } else { "pca" }.to_string();
    if let (Geometry::Range(img), None, None, None) = (geometry, req.k, req.radius_m, req.viewpoint)
    {
        let params = RangeNormalParams {
            estimator,
            ..Default::default()
        };
        let r = estimate_normals_range_image(img, &params)?;
        let mut out = img.clone();
        set_grid_normals(&mut out, r.normals)?;
        let summary = NormalsSummary {
            points: img.valid_count(),
            estimated: r.estimated,
            neighborhood: format!("grid window {w}x{w}", w = 2 * params.half_window + 1),
            estimator: est_name,
            orientation: "sensor".into(),
            seconds: t.elapsed().as_secs_f64(),
        };
        return Ok((Geometry::Range(out), summary));
    }
    let mut cloud = geometry.to_cloud();
    if let Geometry::Range(_) = geometry {
        // The valid pixels are points of the sensor frame, so the sensor is at the origin
        // of the cloud's frame (`to_cloud` keeps `world_from_sensor` as the viewpoint, which
        // would orient the normals toward the sensor's world position: all of them away
        // from the sensor on a simulated scan).
        cloud.viewpoint = Some(marr_geom::Isometry3::identity());
    }
    let neighborhood = match (req.k, req.radius_m) {
        (Some(k), Some(r)) => Neighborhood::KnnRadius { k, radius: r },
        (None, Some(r)) => Neighborhood::Radius(r),
        (k, None) => Neighborhood::Knn(k.unwrap_or(20)),
    };
    let orientation = match req.viewpoint {
        Some(v) => Orientation::Viewpoint(v),
        None => Orientation::Auto,
    };
    let params = NormalParams {
        neighborhood,
        estimator,
        orientation,
    };
    let r = estimate_normals(&cloud, &params)?;
    let orientation = match &r.orientation_used {
        OrientationUsed::Viewpoint(p) => format!("viewpoint {},{},{}", p.x, p.y, p.z),
        OrientationUsed::Propagated(rep) => format!(
            "propagated over a spanning tree ({} components, {} flipped)",
            rep.components, rep.flipped
        ),
    };
    let points = cloud.len();
    let out = match geometry {
        Geometry::Range(img) => {
            // k-NN or radius normals of the valid pixels, put back on the grid.
            let mut grid = vec![Vector3::repeat(f64::NAN); img.len()];
            for (p, n) in cloud.pixel_of_point.iter().flatten().zip(&r.normals) {
                grid[*p as usize] = *n;
            }
            let mut img = img.clone();
            set_grid_normals(&mut img, grid)?;
            Geometry::Range(img)
        }
        Geometry::Mesh(m) => {
            let mut m = m.clone();
            m.vertex_normals = Some(r.normals);
            Geometry::Mesh(m)
        }
        Geometry::Cloud(_) => {
            cloud.normals = Some(r.normals);
            Geometry::Cloud(cloud)
        }
    };
    let summary = NormalsSummary {
        points,
        estimated: r.estimated,
        neighborhood: match neighborhood {
            Neighborhood::Knn(k) => format!("knn {k}"),
            Neighborhood::Radius(r) => format!("radius {r} m"),
            Neighborhood::KnnRadius { k, radius } => format!("knn {k} within {radius} m"),
        },
        estimator: est_name,
        orientation,
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok((out, summary))
}

/// Stores per-pixel normals on `img` (invalid pixels get NaN).
fn set_grid_normals(
    img: &mut RangeImage,
    mut normals: Vec<Vector3<f64>>,
) -> Result<(), FeatureError> {
    for (n, v) in normals.iter_mut().zip(&img.valid) {
        if !*v || !n.iter().all(|x| x.is_finite()) {
            *n = Vector3::repeat(f64::NAN);
        }
    }
    Ok(img.set_normals(&normals)?)
}
