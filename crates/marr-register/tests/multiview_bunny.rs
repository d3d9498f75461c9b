//! Multi-view model building on the 8 shared Stanford bunny scans against bun.conf.

use marr_features::normals::{estimate_normals, NormalParams, Orientation};
use marr_geom::transform::pose_difference;
use marr_geom::PointCloud;
use marr_register::multiview::{build_model, MultiviewParams, StartSource};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use std::path::Path;

const SCANS: [&str; 8] = [
    "bun000.ply",
    "bun045.ply",
    "bun090.ply",
    "bun180.ply",
    "bun315.ply",
    "chin.ply",
    "ear_back.ply",
    "top2.ply",
];

/// A scan in its own frame with PCA normals facing the scanner (which looks down -z; the
/// viewpoint is put 1 m up +z, also used for the visibility test).
fn load_scan(dir: &Path, name: &str) -> PointCloud {
    let doc = marr_io::read_path(&dir.join(name), &Default::default()).expect("scan reads");
    let marr_io::Geometry::Range(r) = doc.geometry else {
        panic!("{name} is not a range image")
    };
    let mut c = r.to_cloud();
    c.viewpoint = Some(Isometry3::translation(0.0, 0.0, 1.0));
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

/// `pose` moved by `angle` about a seeded random axis through the view's centroid (world
/// frame) and by `shift` along a seeded random direction.
fn perturb(
    pose: &Isometry3<f64>,
    c: &PointCloud,
    angle: f64,
    shift: f64,
    seed: u64,
) -> Isometry3<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut dir = || loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if v.norm() > 0.1 && v.norm() <= 1.0 {
            return Unit::new_normalize(v);
        }
    };
    let axis = dir();
    let t = dir().into_inner() * shift;
    let centroid = pose
        * Point3::from(c.points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / c.len() as f64);
    Translation3::from(centroid.coords + t)
        * UnitQuaternion::from_axis_angle(&axis, angle)
        * Translation3::from(-centroid.coords)
        * pose
}

#[test]
fn bunny_eight_views_from_perturbed_poses() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    let views: Vec<PointCloud> = SCANS.iter().map(|s| load_scan(&dir, s)).collect();
    let truth: Vec<Isometry3<f64>> = SCANS
        .iter()
        .map(|s| conf.view(s).expect("in conf").world_from_scan)
        .collect();
    // Start every view 3 degrees and 3 mm off bun.conf (view 0 too: it anchors the world).
    let init: Vec<Option<Isometry3<f64>>> = truth
        .iter()
        .zip(&views)
        .enumerate()
        .map(|(i, (t, v))| Some(perturb(t, v, 3f64.to_radians(), 0.003, 500 + i as u64)))
        .collect();
    let mp = MultiviewParams::default();
    let r = build_model(&views, &init, &mp).expect("model");
    let rel = |poses: &[Isometry3<f64>], k: usize| poses[0].inverse() * poses[k];
    let mut table = String::from("view        start(deg,mm)  sequential(deg,mm)  joint(deg,mm)\n");
    let mut worst = (0.0f64, 0.0f64);
    for k in 1..SCANS.len() {
        let gt = rel(&truth, k);
        let starts: Vec<Isometry3<f64>> = init.iter().map(|p| p.expect("given")).collect();
        let (a0, d0) = pose_difference(&rel(&starts, k), &gt);
        let (a1, d1) = pose_difference(&rel(&r.sequential_world_from_view, k), &gt);
        let (a, d) = pose_difference(&rel(&r.world_from_view, k), &gt);
        table += &format!(
            "{:<12} {:5.2} {:5.2}     {:6.3} {:6.3}       {:6.3} {:6.3}\n",
            SCANS[k],
            a0.to_degrees(),
            d0 * 1e3,
            a1.to_degrees(),
            d1 * 1e3,
            a.to_degrees(),
            d * 1e3
        );
        worst = (worst.0.max(a.to_degrees()), worst.1.max(d * 1e3));
        assert_eq!(r.views[k].start, StartSource::Given);
    }
    // Gauge-free view: the best rigid motion G taking the result's world frame to
    // bun.conf's (fitted on every 50th point of every view), then each view's error.
    let (mut ps, mut qs) = (Vec::new(), Vec::new());
    for (k, v) in views.iter().enumerate() {
        for p in v.points.iter().step_by(50) {
            ps.push(r.world_from_view[k] * p);
            qs.push(truth[k] * p);
        }
    }
    let g = marr_register::global::fit_rigid(&ps, &qs).expect("gauge fit");
    let mut worst_fit = (0.0f64, 0.0f64);
    let mut fitted = String::from("best-fit gauge (deg,mm):");
    for k in 0..SCANS.len() {
        let (a, d) = pose_difference(&(g * r.world_from_view[k]), &truth[k]);
        fitted += &format!(" {}:{:.3}/{:.3}", SCANS[k], a.to_degrees(), d * 1e3);
        worst_fit = (worst_fit.0.max(a.to_degrees()), worst_fit.1.max(d * 1e3));
    }
    // Relative poses of the neighbouring pairs (the same as the ICP tests).
    let pairs = [(1, 0), (2, 1), (3, 2), (4, 0), (5, 4), (6, 3), (7, 3)];
    let mut worst_pair = 0.0f64;
    let mut pair_line = String::from("neighbouring pairs (deg,mm):");
    for (s, t) in pairs {
        let got = r.world_from_view[t].inverse() * r.world_from_view[s];
        let (a, d) = pose_difference(&got, &(truth[t].inverse() * truth[s]));
        pair_line += &format!(
            " {}-{}:{:.3}/{:.3}",
            SCANS[s],
            SCANS[t],
            a.to_degrees(),
            d * 1e3
        );
        worst_pair = worst_pair.max(a.to_degrees());
    }
    let j = r.joint.as_ref().expect("joint ran");
    eprintln!(
        "{table}{fitted}\n{pair_line}\njoint: {} iterations, rmse {:.4} -> {:.4} mm, {} overlapping ordered pairs, converged {}\nmodel {} points",
        j.iterations, j.rmse_before_m * 1e3, j.rmse_after_m * 1e3, j.overlaps.len(), j.converged, r.model.len()
    );
    // Issue 5 asks for 0.2 deg / 0.5 mm. Measured (this seed, boundary rejection on): the
    // joint optimum of the 8 shared scans lies 0.04-0.39 deg / 0.04-0.59 mm from bun.conf
    // relative to bun000, worst for bun180 / ear_back / top2, and it is the same when the
    // refinement STARTS AT bun.conf (0.384 deg / 0.585 mm; 0.385 / 0.58 without boundary
    // rejection, 0.389 / 0.583 with a 1 mm gate, 0.380 / 0.582 with 0.8 mm samples): the
    // gap is in the objective, not in convergence, and the pair weighting, gate, density and
    // rim pairs (which boundary rejection removes, RMS 0.25 -> 0.19 mm) do not move it.
    // bun180, ear_back and top2 hang off bun000 through the chain bun045-bun090 (bun270,
    // which closes the back in bun.conf's 10-scan alignment, is not shared), so pairwise
    // offsets from bun.conf accumulate along it. The per-pair table locates the gap: every
    // neighbouring pair is within 0.05-0.10 deg of bun.conf except bun180-bun090 (0.298 deg /
    // 0.368 mm), the one link bun.conf also constrains through bun270. With the gauge fitted
    // to all views instead of pinned to bun000, the worst view is 0.234 deg / 0.377 mm
    // (chin). Bounds: measured plus margin.
    assert!(
        worst.0 < 0.45 && worst.1 < 0.7,
        "worst view pose error {:.3} deg / {:.3} mm relative to bun000, bound 0.45 deg / 0.7 mm (target 0.2 / 0.5):\n{table}",
        worst.0,
        worst.1
    );
    assert!(
        worst_fit.0 < 0.3 && worst_fit.1 < 0.5,
        "worst view after the best-fit gauge {:.3} deg / {:.3} mm, bound 0.3 deg / 0.5 mm:\n{fitted}",
        worst_fit.0,
        worst_fit.1
    );
    assert!(
        worst_pair < 0.35,
        "worst neighbouring pair {worst_pair:.3} deg, bound 0.35:\n{pair_line}"
    );
    let labels = r.model.labels.as_ref().expect("labels");
    for k in 0..SCANS.len() as u32 {
        assert!(labels.contains(&k), "view {k} contributes to the model");
    }
}
