//! `marr bench icp`: point-to-plane ICP on a Stanford bunny pair against Open3D's
//! `registration_icp`, in the same run, from the same start (5 degrees and 5 mm off
//! `bun.conf`, the seed-002 set-up), with the same gate and iteration limit.

use marr::features::normals::{estimate_normals, NormalParams, Orientation};
use marr::geom::{
    Isometry3, Point3, PointCloud, Translation3, UnitQuaternion, UnitVector3, Vector3,
};
use marr::io::Geometry;
use marr::register::icp::bench::{compare_with_open3d, IcpBenchReport};
use marr::register::icp::{IcpParams, Multiscale};
use std::path::Path;

/// Errors of [`bench_icp`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchIcpError {
    /// A scan or `bun.conf` could not be read.
    #[error(transparent)]
    Io(#[from] marr::io::IoError),
    /// The file is not a range scan.
    #[error("{0}: expected a Stanford range scan")]
    NotAScan(String),
    /// `bun.conf` lacks a view.
    #[error("bun.conf has no pose for {0}")]
    NoPose(String),
    /// Normals or ICP failed.
    #[error("{0}")]
    Failed(String),
}

fn load(dir: &Path, name: &str) -> Result<PointCloud, BenchIcpError> {
    let doc = marr::io::read_path(&dir.join(name), &Default::default())?;
    let Geometry::Range(r) = doc.geometry else {
        return Err(BenchIcpError::NotAScan(name.into()));
    };
    let mut c = r.to_cloud();
    // The scans' sensor origin lies inside the bunny; a viewpoint on +z faces every scan.
    let params = NormalParams {
        orientation: Orientation::Viewpoint(Point3::new(0.0, 0.0, 1.0)),
        ..Default::default()
    };
    c.normals = Some(
        estimate_normals(&c, &params)
            .map_err(|e| BenchIcpError::Failed(e.to_string()))?
            .normals,
    );
    Ok(c)
}

/// Runs the comparison on `source` onto `target` (file names in `dir`, which holds
/// `bun.conf`): `repeat` timed runs each, 5 mm gate, 30 iterations, no multi-scale.
///
/// # Errors
/// [`BenchIcpError`] for missing data; a missing Open3D is reported in the result instead.
pub fn bench_icp(
    dir: &Path,
    source: &str,
    target: &str,
    repeat: usize,
    python: &str,
) -> Result<IcpBenchReport, BenchIcpError> {
    let conf = marr::io::conf::read_conf(&dir.join("bun.conf"))?;
    let pose = |n: &str| {
        conf.view(n)
            .map(|v| v.world_from_scan)
            .ok_or_else(|| BenchIcpError::NoPose(n.into()))
    };
    let truth = pose(target)?.inverse() * pose(source)?;
    let src = load(dir, source)?;
    let tgt = load(dir, target)?;
    // 5 degrees about a fixed oblique axis through the source centroid, 5 mm along another.
    let n = src.len().max(1) as f64;
    let c = truth * Point3::from(src.points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let axis = UnitVector3::new_normalize(Vector3::new(0.3, -0.8, 0.52));
    let shift = Vector3::new(0.6, 0.48, -0.64).normalize() * 0.005;
    let delta = Translation3::from(c.coords + shift)
        * UnitQuaternion::from_axis_angle(&axis, 5f64.to_radians())
        * Translation3::from(-c.coords);
    let init: Isometry3<f64> = delta * truth;
    let params = IcpParams {
        max_correspondence_distance_m: 0.005,
        max_iterations: 30,
        multiscale: Multiscale::Off,
        ..Default::default()
    };
    compare_with_open3d(
        &src,
        &tgt,
        &dir.join(source),
        &dir.join(target),
        &init,
        &truth,
        &params,
        repeat,
        python,
    )
    .map_err(|e| BenchIcpError::Failed(e.to_string()))
}
