//! The geometric-stability diagnostic of ICP's final pairs (Gelfand et al. 2003; see
//! `marr_register::icp::stability`) on the overlaps that calibrate its threshold: smooth,
//! planar and cylindrical synthetic overlaps (sampled by `marr_sim`, fixed seeds) must be
//! flagged as weakly constrained; the Stanford bunny's neighbouring pairs and Open3D's
//! `cloud_bin` fragments must not.
mod icp_common;

use icp_common::*;
use marr_geom::transform::pose_difference;
use marr_geom::PointCloud;
use marr_register::icp::stability::{WeakMotion, DEFAULT_WEAK_CONSTRAINT_CONDITION};
use marr_register::icp::{
    register_icp, IcpMethod, IcpParams, IcpResult, IcpTarget, Multiscale, Stability, StopReason,
};
use marr_sim::analytic::{sample_cloud_with, AnalyticSurface, CloudSampleParams};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// `n` points of `surface` seen from the origin (seed `seed`, noise-free unless `sigma`),
/// half extent `half_m`, with the exact normals when `normals`.
fn sample(
    surface: &AnalyticSurface,
    n: usize,
    seed: u64,
    half_m: f64,
    sigma: f64,
    normals: bool,
) -> PointCloud {
    let s = sample_cloud_with(
        surface,
        &CloudSampleParams {
            n,
            noise_sigma_m: sigma,
            seed,
            half_extent_m: Some(half_m),
            ..Default::default()
        },
    )
    .expect("valid surface");
    let mut c = s.cloud;
    if normals {
        c.normals = Some(s.truth.iter().map(|t| t.normal).collect());
    }
    c
}

/// A motion of `angle_deg` about `axis` through `centre` and a shift `t` (metres).
fn motion(
    centre: &Point3<f64>,
    axis: Vector3<f64>,
    angle_deg: f64,
    t: Vector3<f64>,
) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(axis),
        angle_deg.to_radians(),
    );
    Translation3::from(centre.coords + t) * rot * Translation3::from(-centre.coords)
}

fn moved(c: &PointCloud, m: &Isometry3<f64>) -> PointCloud {
    let mut out = c.clone();
    out.transform(m);
    out
}

/// Registers `source` (= `target` sampled anew, moved by `truth^-1`) from the identity.
fn run(source: &PointCloud, target: &PointCloud, params: &IcpParams) -> IcpResult {
    let t = IcpTarget::from_cloud(target).expect("target");
    register_icp(source, &t, &Isometry3::identity(), params).expect("ICP runs")
}

fn stability(r: &IcpResult, what: &str) -> Stability {
    r.stability
        .clone()
        .unwrap_or_else(|| panic!("{what}: no stability analysis ({:?})", r.stop_reason))
}

/// Eigenvalues as `[1.2e-3, ...]`.
/// Prints one synthetic case: stop, error from the truth, condition, eigenvalues, weak motions.
fn report(what: &str, r: &IcpResult, s: &Stability, truth: &Isometry3<f64>) {
    let (a, d) = pose_difference(&r.target_from_source, truth);
    println!(
        "{what}: {:?}, {:.3} deg / {:.3} mm off; condition {:.2e}, eigenvalues {}; weak: {}",
        r.stop_reason,
        a.to_degrees(),
        d * 1e3,
        s.condition,
        eig(&s.eigenvalues),
        s.describe_weak()
    );
}

fn eig(l: &[f64; 6]) -> String {
    let v: Vec<String> = l.iter().map(|x| format!("{x:.2e}")).collect();
    format!("[{}]", v.join(", "))
}

fn p2p() -> IcpParams {
    IcpParams {
        method: IcpMethod::PointToPoint,
        ..Default::default()
    }
}

/// QA's case: a smooth, gently curved patch (paraboloid with curvatures 2 and 1 1/m, radii
/// 0.5 and 1 m, over a 0.2 m square; the source sampled anew) registered point-to-point
/// from 3.6 mm / 0.5 degrees off. The overlap slides along itself: wherever the run stops
/// (measured: see the printout), the stability analysis must flag the pose and name a
/// weak motion, with and without normals on the clouds (target normals / PCA estimates).
#[test]
fn smooth_patch_point_to_point_is_flagged() {
    let surface = AnalyticSurface::Paraboloid {
        center: Point3::new(0.0, 0.0, 1.0),
        k1: 2.0,
        k2: 1.0,
    };
    for normals in [true, false] {
        let target = sample(&surface, 6000, 1, 0.1, 0.0, normals);
        let truth = motion(
            &Point3::new(0.0, 0.0, 1.0),
            Vector3::new(0.3, -0.5, 1.0),
            0.5,
            Vector3::new(0.003, -0.002, 0.001),
        );
        let source = moved(
            &sample(&surface, 3000, 2, 0.1, 0.0, normals),
            &truth.inverse(),
        );
        let r = run(&source, &target, &p2p());
        let (a, d) = pose_difference(&r.target_from_source, &truth);
        let s = stability(&r, "smooth patch");
        println!(
            "smooth patch p2p (normals {normals}): {:?} after {} it, {:.3} deg / {:.3} mm from \
             the truth; condition {:.2e}, eigenvalues {}, normals {:?}; weak: {}",
            r.stop_reason,
            r.iterations,
            a.to_degrees(),
            d * 1e3,
            s.condition,
            eig(&s.eigenvalues),
            s.normals,
            s.describe_weak()
        );
        assert!(
            s.weakly_constrained && s.condition < DEFAULT_WEAK_CONSTRAINT_CONDITION,
            "smooth patch (normals {normals}): condition {:.2e} not below {:.0e}",
            s.condition,
            DEFAULT_WEAK_CONSTRAINT_CONDITION
        );
        assert!(!s.weak_motions.is_empty());
        assert_eq!(
            s.normals,
            if normals {
                marr_register::icp::stability::NormalSource::Target
            } else {
                marr_register::icp::stability::NormalSource::Estimated
            }
        );
    }
}

/// A plane overlap and a long cylinder (r = 0.3 m, 0.6 m of axis, a 90-degree band) under
/// point-to-point: Horn's estimate is well posed (the points are not collinear), so ICP
/// runs and stops, but the plane leaves two translations and a rotation free and the
/// cylinder its axis translation and rotation: both flagged with exact-zero eigenvalues,
/// and the cylinder's weak motions are those about and along its axis.
#[test]
fn plane_and_cylinder_overlaps_are_flagged_under_point_to_point() {
    let plane = AnalyticSurface::Plane {
        point: Point3::new(0.0, 0.0, 1.0),
        normal: Vector3::new(0.0, 0.2, -1.0),
    };
    let target = sample(&plane, 5000, 3, 0.1, 0.0, false);
    let truth = motion(
        &Point3::new(0.0, 0.0, 1.0),
        Vector3::new(1.0, 0.0, 0.2),
        0.4,
        Vector3::new(0.002, 0.002, -0.001),
    );
    let source = moved(&sample(&plane, 3000, 4, 0.1, 0.0, false), &truth.inverse());
    let r = run(&source, &target, &p2p());
    let s = stability(&r, "plane");
    report("plane p2p", &r, &s, &truth);
    // PCA normals of an exact plane: zero eigenvalues up to rounding.
    assert!(
        s.weakly_constrained && s.eigenvalues[2] < 1e-9,
        "{:?}",
        s.eigenvalues
    );
    assert!(
        s.eigenvalues[3] > 0.1,
        "only three free motions: {:?}",
        s.eigenvalues
    );
    assert_eq!(s.weak_motions.len(), 3);

    let axis = Vector3::new(1.0, 0.1, 0.0).normalize();
    let cylinder = AnalyticSurface::Cylinder {
        axis_point: Point3::new(0.0, 0.0, 1.5),
        axis,
        radius: 0.3,
    };
    let cyl = |n, seed| {
        sample_cloud_with(
            &cylinder,
            &CloudSampleParams {
                n,
                seed,
                half_extent_m: Some(0.3),
                max_angle_rad: 45f64.to_radians(),
                ..Default::default()
            },
        )
        .expect("cylinder")
        .cloud
    };
    let target = cyl(8000, 5);
    let truth = motion(
        &Point3::new(0.0, 0.0, 1.2),
        Vector3::new(0.0, 1.0, 0.3),
        0.4,
        Vector3::new(0.003, 0.001, -0.001),
    );
    let source = moved(&cyl(4000, 6), &truth.inverse());
    let r = run(&source, &target, &p2p());
    let s = stability(&r, "cylinder");
    report("cylinder p2p", &r, &s, &truth);
    // PCA normals of the sampled cylinder: its two free motions measured 2.0e-5 and 8.3e-5
    // (exact normals give rounding-level zeros).
    assert!(
        s.weakly_constrained && s.eigenvalues[1] < 1e-4,
        "{:?}",
        s.eigenvalues
    );
    assert!(
        s.weak_motions.iter().any(|m| matches!(m,
        WeakMotion::Translation { direction } if direction.dot(&axis).abs() > 0.999)),
        "the axis translation is among the weak motions: {:?}",
        s.weak_motions
    );
    assert!(
        s.weak_motions.iter().any(|m| matches!(m,
        WeakMotion::Rotation { axis: ax, .. } if ax.dot(&axis).abs() > 0.999)),
        "the axis rotation is among the weak motions: {:?}",
        s.weak_motions
    );
}

/// Point-to-plane on a near-plane (paraboloid with curvature radii 1 and 2 m over a 0.2 m
/// square, exact normals) from 3 mm / 0.3 degrees off: its normal equations pass the
/// solver's rank test (`MIN_CONDITION` = 1e-7; the same surface with radii 5 and 10 m
/// measured 1.1e-8 and stops `Degenerate`), so the run ends normally, but the overlap
/// barely pins the in-plane motions: flagged.
#[test]
fn near_plane_point_to_plane_is_flagged() {
    let surface = AnalyticSurface::Paraboloid {
        center: Point3::new(0.0, 0.0, 1.0),
        k1: 1.0,
        k2: 0.5,
    };
    let target = sample(&surface, 6000, 7, 0.1, 0.0, true);
    let truth = motion(
        &Point3::new(0.0, 0.0, 1.0),
        Vector3::new(0.2, 1.0, 0.4),
        0.3,
        Vector3::new(0.002, 0.001, 0.002),
    );
    let source = moved(&sample(&surface, 3000, 8, 0.1, 0.0, true), &truth.inverse());
    let r = run(&source, &target, &IcpParams::default());
    let s = stability(&r, "near-plane");
    report("near-plane p2plane", &r, &s, &truth);
    assert!(
        s.weakly_constrained,
        "near-plane: condition {:.2e} not below {:.0e}",
        s.condition, DEFAULT_WEAK_CONSTRAINT_CONDITION
    );
}

/// The seven neighbouring bunny pairs (5 deg / 5 mm starts, seeds 100-106 as every bunny
/// test) under point-to-plane and point-to-point: a well-curved object, never flagged.
#[test]
fn bunny_pairs_are_not_flagged() {
    let Some(dir) = bunny_dir() else { return };
    let mut worst = (f64::INFINITY, String::new());
    let mut flagged = Vec::new();
    for (k, (s, t)) in PAIRS.iter().enumerate() {
        let src = load_scan(&dir, s);
        let tgt = load_scan(&dir, t);
        let gt = truth(&dir, s, t);
        let init = perturb(&gt, &src, 5f64.to_radians(), 0.005, 100 + k as u64);
        let target = IcpTarget::from_cloud(&tgt).expect("target");
        for (name, params) in [
            ("point-to-plane", bunny_plane_params()),
            ("point-to-point", p2p()),
        ] {
            let r = register_icp(&src, &target, &init, &params).expect("ICP");
            let st = stability(&r, s);
            let (a, d) = pose_difference(&r.target_from_source, &gt);
            println!(
                "{s:>12}->{t:<12} {name}: {:?}, {:.3} deg / {:.3} mm; condition {:.4}, {} pairs, \
                 eigenvalues {}; weakest: {}",
                r.stop_reason,
                a.to_degrees(),
                d * 1e3,
                st.condition,
                st.pairs,
                eig(&st.eigenvalues),
                st.weakest
            );
            if st.condition < worst.0 {
                worst = (st.condition, format!("{s}->{t} {name}"));
            }
            if st.weakly_constrained {
                flagged.push(format!("{s}->{t} {name}: condition {:.4}", st.condition));
            }
        }
    }
    println!("lowest bunny condition: {:.4} ({})", worst.0, worst.1);
    assert!(
        flagged.is_empty(),
        "bunny pairs flagged as weakly constrained (threshold {DEFAULT_WEAK_CONSTRAINT_CONDITION}): {flagged:?}"
    );
}

/// Open3D's `cloud_bin_0` -> `cloud_bin_1` indoor fragments (as `tests/icp_bunny.rs`: from
/// the identity, 5 cm gate, point-to-plane with the files' normals): not flagged.
#[test]
fn open3d_cloud_bin_pair_is_not_flagged() {
    let (Some(p0), Some(p1)) = (
        marr_testkit::data_path("open3d-testdata/Feature/cloud_bin_0.pcd"),
        marr_testkit::data_path("open3d-testdata/Feature/cloud_bin_1.pcd"),
    ) else {
        return;
    };
    let read = |p: &std::path::Path| match marr_io::read_path(p, &Default::default())
        .expect("reads")
        .geometry
    {
        marr_io::Geometry::Cloud(c) => c,
        marr_io::Geometry::Range(r) => r.to_cloud(),
        marr_io::Geometry::Mesh(_) => panic!("unexpected mesh"),
    };
    let (src, tgt) = (read(&p0), read(&p1));
    for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
        let params = IcpParams {
            method,
            max_correspondence_distance_m: 0.05,
            multiscale: Multiscale::Off,
            ..Default::default()
        };
        let r = run(&src, &tgt, &params);
        let s = stability(&r, "cloud_bin");
        println!(
            "cloud_bin_0 -> cloud_bin_1 {}: {:?}; condition {:.4}, {} pairs, eigenvalues {}; weakest: {}",
            method.name(),
            r.stop_reason,
            s.condition,
            s.pairs,
            eig(&s.eigenvalues),
            s.weakest
        );
        assert_eq!(r.stop_reason, StopReason::Converged);
        assert!(
            !s.weakly_constrained,
            "cloud_bin {}: condition {:.4} flagged (threshold {DEFAULT_WEAK_CONSTRAINT_CONDITION})",
            method.name(),
            s.condition
        );
    }
}
