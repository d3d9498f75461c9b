//! Shared loaders for the ICP tests: Stanford bunny scans with normals and bun.conf poses.
#![allow(dead_code)]

use marr_features::normals::{estimate_normals, NormalParams, Orientation};
use marr_geom::PointCloud;
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

/// Neighbouring scan pairs (source, target), chosen by measured overlap at the bun.conf
/// poses (share of the source within 1 mm of the target / of the target within 1 mm of the
/// source): 045->000 0.91/0.89, 090->045 0.64/0.58, 180->090 0.31/0.36 (the 90-degree ring
/// step; bun270 is not shared), 315->000 0.80/0.77, chin->315 0.54/0.63 (chin's best
/// partner), ear_back->180 0.88/0.78, top2->180 0.80/0.79. bun180-bun315 overlap 0.06-0.08
/// (no neighbours without bun270) and are not paired.
pub const PAIRS: [(&str, &str); 7] = [
    ("bun045.ply", "bun000.ply"),
    ("bun090.ply", "bun045.ply"),
    ("bun180.ply", "bun090.ply"),
    ("bun315.ply", "bun000.ply"),
    ("chin.ply", "bun315.ply"),
    ("ear_back.ply", "bun180.ply"),
    ("top2.ply", "bun180.ply"),
];

pub fn bunny_dir() -> Option<PathBuf> {
    marr_testkit::data_path("stanford-bunny/data")
}

/// A scan in its own frame with PCA normals (20 neighbours) facing the scanner, which
/// looks down the scan's -z axis (checked: with the viewpoint at +z, 99-100 % of the
/// overlapping normals of neighbouring scans agree in sign at the bun.conf poses).
pub fn load_scan(dir: &std::path::Path, name: &str) -> PointCloud {
    let doc = marr_io::read_path(&dir.join(name), &Default::default()).expect("scan reads");
    let marr_io::Geometry::Range(r) = doc.geometry else {
        panic!("{name} is not a range image")
    };
    let mut c = r.to_cloud();
    let nr = estimate_normals(
        &c,
        &NormalParams {
            orientation: Orientation::Viewpoint(Point3::new(0.0, 0.0, 1.0)),
            ..Default::default()
        },
    )
    .expect("normals");
    c.normals = Some(nr.normals);
    c
}

/// `target_from_source` from bun.conf.
pub fn truth(dir: &std::path::Path, source: &str, target: &str) -> Isometry3<f64> {
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    let ws = conf.view(source).expect("source in conf").world_from_scan;
    let wt = conf.view(target).expect("target in conf").world_from_scan;
    wt.inverse() * ws
}

/// `truth` moved by `angle_rad` about a seeded random axis through the source centroid
/// (target frame) and by `shift_m` in a seeded random direction.
pub fn perturb(
    truth: &Isometry3<f64>,
    source: &PointCloud,
    angle_rad: f64,
    shift_m: f64,
    seed: u64,
) -> Isometry3<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut dir = || loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return Unit::new_normalize(v);
        }
    };
    let axis = dir();
    let shift = dir().into_inner() * shift_m;
    let n = source.len() as f64;
    let c = truth * Point3::from(source.points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let rot = UnitQuaternion::from_axis_angle(&axis, angle_rad);
    let delta = Translation3::from(c.coords + shift) * rot * Translation3::from(-c.coords);
    delta * truth
}

/// One pair registered from `truth` perturbed by 5 degrees / 5 mm (seed `100 + k`, as every
/// bunny-pair test uses) and from `truth` itself.
pub struct PairRun {
    /// bun.conf's relative pose.
    pub truth: Isometry3<f64>,
    /// The perturbed start.
    pub init: Isometry3<f64>,
    /// ICP from `init`.
    pub from_init: marr_register::icp::IcpResult,
    /// ICP from `truth`.
    pub from_truth: marr_register::icp::IcpResult,
}

/// Runs pair `k` of [`PAIRS`] with `params` (see [`PairRun`]).
pub fn run_pair(
    dir: &std::path::Path,
    k: usize,
    params: &marr_register::icp::IcpParams,
) -> PairRun {
    use marr_register::icp::{register_icp, IcpTarget};
    let (s, t) = PAIRS[k];
    let src = load_scan(dir, s);
    let tgt = load_scan(dir, t);
    let truth = truth(dir, s, t);
    let init = perturb(&truth, &src, 5f64.to_radians(), 0.005, 100 + k as u64);
    let target = IcpTarget::from_cloud(&tgt).expect("target index");
    let from_init = register_icp(&src, &target, &init, params).expect("ICP from the start");
    let from_truth = register_icp(&src, &target, &truth, params).expect("ICP from the truth");
    PairRun {
        truth,
        init,
        from_init,
        from_truth,
    }
}

/// Coarse-to-fine point-to-plane: 2 mm voxels / 15 mm gate (the start is up to ~14 mm off
/// at the bunny's extremities), 1 mm / 5 mm, then every point with a 1.5 mm gate, adaptive
/// Tukey weights and the seed's 10-degree normal test. Final gate measured: 2.0 / 1.5 /
/// 1.0 mm give 0.252 / 0.248 / 0.244 degrees on the worst pair (180->090); 5 or 7 degree
/// normal tests are worse there (0.287 / 0.275) as too many pairs are rejected.
pub fn bunny_plane_params() -> marr_register::icp::IcpParams {
    use marr_register::icp::{IcpMethod, IcpParams, Multiscale, ScaleLevel};
    IcpParams {
        method: IcpMethod::PointToPlane,
        max_correspondence_distance_m: 0.0015,
        relative_error_stop: 1e-4,
        multiscale: Multiscale::Levels(vec![
            ScaleLevel {
                voxel_m: 0.002,
                max_correspondence_distance_m: 0.015,
                max_iterations: 30,
            },
            ScaleLevel {
                voxel_m: 0.001,
                max_correspondence_distance_m: 0.005,
                max_iterations: 30,
            },
            ScaleLevel {
                voxel_m: 0.0,
                max_correspondence_distance_m: 0.0015,
                max_iterations: 50,
            },
        ]),
        ..Default::default()
    }
}
