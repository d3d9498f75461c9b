//! Multi-view model building on the 8 shared Stanford bunny scans against bun.conf.

use marr_features::normals::{estimate_normals, NormalParams, Orientation};
use marr_geom::transform::pose_difference;
use marr_geom::{PinholeIntrinsics, PointCloud};
use marr_register::multiview::{
    build_model, evaluate_joint, Gauge, JointParams, MultiviewParams, StartSource,
};
use marr_sim::scene::Scene;
use marr_sim::sensor::{NoiseModel, SimSensor};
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
/// The eight shared scans and their bun.conf poses (`world_from_scan`).
fn eight_views(dir: &Path) -> (Vec<PointCloud>, Vec<Isometry3<f64>>) {
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    let views = SCANS.iter().map(|s| load_scan(dir, s)).collect();
    let truth = SCANS
        .iter()
        .map(|s| conf.view(s).expect("in conf").world_from_scan)
        .collect();
    (views, truth)
}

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

/// The zippered bunny mesh (`bun_zipper.ply`, in bun.conf's world frame) as a ray-casting
/// scene, with the centroid of its vertices.
struct ZipperScene {
    scene: Scene,
    centre_w: Point3<f64>,
}

impl ZipperScene {
    fn load(mesh_path: &Path) -> Self {
        let doc = marr_io::read_path(mesh_path, &Default::default()).expect("mesh reads");
        let marr_io::Geometry::Mesh(mesh) = doc.geometry else {
            panic!("bun_zipper is not a mesh")
        };
        let centre_w = Point3::from(
            mesh.vertices.iter().map(|p| p.coords).sum::<Vector3<f64>>()
                / mesh.vertices.len() as f64,
        );
        let mut scene = Scene::new();
        scene
            .add_part(&mesh, Isometry3::identity(), 1)
            .expect("scene");
        Self { scene, centre_w }
    }

    /// A view ray-cast at `world_from_view`, in the view's frame like a real scan: a sensor
    /// 0.5 m in front of the view frame (on its +z through the mesh centroid) looking down the
    /// frame's -z, like the Cyberware; `viewpoint` = `view_from_sensor`, PCA normals facing it.
    fn view(
        &self,
        sensor: &SimSensor,
        world_from_view: &Isometry3<f64>,
        noise: &NoiseModel,
    ) -> PointCloud {
        let c = world_from_view.inverse() * self.centre_w;
        // Sensor z forward = the scan frame's -z; y down = -y.
        let view_from_sensor = Translation3::new(c.x, c.y, c.z + 0.5)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let scan = self
            .scene
            .scan(sensor, &(world_from_view * view_from_sensor), noise)
            .expect("scan");
        let mut cloud = scan.image.to_cloud();
        cloud.transform(&view_from_sensor);
        cloud.viewpoint = Some(view_from_sensor);
        let eye = Point3::from(view_from_sensor.translation.vector);
        let nr = estimate_normals(
            &cloud,
            &NormalParams {
                orientation: Orientation::Viewpoint(eye),
                ..Default::default()
            },
        )
        .expect("normals");
        cloud.normals = Some(nr.normals);
        cloud
    }
}

#[test]
fn bunny_eight_views_from_perturbed_poses() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let (views, truth) = eight_views(&dir);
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
    // The joint objective (same links, gates and Tukey scale) at bun.conf and at the result.
    let jp = mp.joint.expect("joint params");
    let at_truth = evaluate_joint(&views, &truth, &jp).expect("objective at bun.conf");
    let at_result = evaluate_joint(
        &views,
        &r.world_from_view,
        &JointParams {
            fixed_tukey_c_m: Some(at_truth.tukey_c_m),
            ..jp
        },
    )
    .expect("objective at the result");
    let mut objective = format!(
        "joint objective: RMS {:.4} mm at bun.conf, {:.4} mm at the result; robust cost {:.4e} -> {:.4e} m^2 ({} / {} links)\npair RMS (mm) at bun.conf -> result:",
        at_truth.rmse_m * 1e3,
        at_result.rmse_m * 1e3,
        at_truth.robust_cost_m2,
        at_result.robust_cost_m2,
        at_truth.links,
        at_result.links
    );
    for &(i, j, m, rms) in &at_truth.pairs {
        if i < j {
            let after = at_result
                .pairs
                .iter()
                .find(|x| x.0 == i && x.1 == j)
                .map_or(f64::NAN, |x| x.3);
            objective += &format!(
                " {}-{}({m}):{:.3}->{:.3}",
                SCANS[i].trim_end_matches(".ply"),
                SCANS[j].trim_end_matches(".ply"),
                rms * 1e3,
                after * 1e3
            );
        }
    }
    let j = r.joint.as_ref().expect("joint ran");
    eprintln!(
        "{table}{fitted}\n{pair_line}\n{objective}\njoint: {} iterations, rmse {:.4} -> {:.4} mm, {} overlapping ordered pairs, converged {}\nmodel {} points",
        j.iterations, j.rmse_before_m * 1e3, j.rmse_after_m * 1e3, j.overlaps.len(), j.converged, r.model.len()
    );
    // Issue 5 asks for 0.2 deg / 0.5 mm. Measured (this seed): relative to bun000 the worst
    // views are bun180 0.290 deg / 0.395 mm, top2 0.269 / 0.434, ear_back 0.255 / 0.209; all
    // others within 0.10 deg / 0.15 mm (before pair selection and inverse-variance pair
    // weights: bun180 0.384 / 0.532, top2 0.322 / 0.585). The joint refinement STARTED AT
    // bun.conf lands on the same optimum (0.289 / 0.434), so this is the objective's
    // minimum, not a convergence failure, and bun.conf is not a minimiser of it: the
    // assertion below checks that the result fits the shared scans better than bun.conf
    // does (RMS 0.1485 vs 0.1558 mm, robust cost -8 %). Why the back group (bun180, ear_back,
    // top2: consistent among themselves within 0.05-0.15 deg) sits 0.25-0.29 deg off: every
    // strong link between it and the front scans has its own pairwise optimum 0.23-0.29 deg
    // from bun.conf, mostly about the turntable (y) axis (bun090-bun180 0.236, bun090-ear_back
    // 0.289, bun090-top2 0.232, bun045-top2 0.232), and the links that would close the
    // turntable loop in bun.conf (bun270, top3) are not shared. Varied and measured without
    // moving this below 0.29 deg: symmetric objective, 1 mm gate, 10 deg normal gate, wider
    // boundary rejection, incidence weights (worse: 0.34-0.46). In the gauge fitted to all
    // views (bun.conf's frame is itself only defined up to that motion) every view is
    // within 0.185 deg / 0.451 mm. Bounds: the bun000 gauge measured plus margin; the
    // fitted gauge at the 0.2 deg / 0.5 mm. With bun270 and top3 ray-cast from the
    // zippered mesh added (bunny_ten_views_hybrid, explore_* below), the worst real view
    // comes to 0.201-0.210 deg / 0.34-0.36 mm (top3 alone 0.202, bun270 alone 0.248);
    // synthetic views from the eight-view optimum instead leave it at 0.277 deg. Leaving a
    // real scan out moves it to 0.24-0.39 deg (bun090 out: 0.387 at the 30-iteration cap,
    // 0.340 / 1.027 mm converged after 37).
    assert!(
        worst.0 < 0.33 && worst.1 < 0.5,
        "worst view pose error {:.3} deg / {:.3} mm relative to bun000, bound 0.33 deg / 0.5 mm (target 0.2 / 0.5):\n{table}",
        worst.0,
        worst.1
    );
    assert!(
        worst_fit.0 < 0.2 && worst_fit.1 < 0.5,
        "worst view after the best-fit gauge {:.3} deg / {:.3} mm, bound 0.2 deg / 0.5 mm:\n{fitted}",
        worst_fit.0,
        worst_fit.1
    );
    assert!(
        worst_pair < 0.3,
        "worst neighbouring pair {worst_pair:.3} deg, bound 0.3:\n{pair_line}"
    );
    assert!(
        at_result.robust_cost_m2 < at_truth.robust_cost_m2 && at_result.rmse_m < at_truth.rmse_m,
        "the joint optimum must fit the shared scans better than bun.conf:\n{objective}"
    );
    let labels = r.model.labels.as_ref().expect("labels");
    for k in 0..SCANS.len() as u32 {
        assert!(labels.contains(&k), "view {k} contributes to the model");
    }
}

/// `marr merge --poses bun.conf` as a user runs it: every view starts at its bun.conf pose,
/// and the result is compared with bun.conf directly (no gauge fitted by the test). With
/// [`Gauge::FitGiven`] the world frame is the one best fitting all eight given poses, so
/// the comparison is the fitted-gauge one; [`Gauge::FirstView`] keeps bun000 exactly at
/// its start and puts the whole residual of the eight-view optimum into the other views.
#[test]
fn bunny_eight_views_from_bun_conf_stay_in_its_frame() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let (views, truth) = eight_views(&dir);
    let init: Vec<Option<Isometry3<f64>>> = truth.iter().copied().map(Some).collect();
    let mp = MultiviewParams::default();
    assert_eq!(mp.gauge, Gauge::FitGiven, "the default gauge");
    let r = build_model(&views, &init, &mp).expect("model");
    let mut table = String::from("view        absolute (deg,mm)  relative to bun000 (deg,mm)\n");
    let (mut worst, mut worst_rel) = ((0.0f64, 0.0f64), 0.0f64);
    for k in 0..SCANS.len() {
        let (a, d) = pose_difference(&r.world_from_view[k], &truth[k]);
        let (ar, dr) = pose_difference(
            &(r.world_from_view[0].inverse() * r.world_from_view[k]),
            &(truth[0].inverse() * truth[k]),
        );
        table += &format!(
            "{:<12} {:6.3} {:6.3}         {:6.3} {:6.3}\n",
            SCANS[k],
            a.to_degrees(),
            d * 1e3,
            ar.to_degrees(),
            dr * 1e3
        );
        worst = (worst.0.max(a.to_degrees()), worst.1.max(d * 1e3));
        worst_rel = worst_rel.max(ar.to_degrees());
    }
    let g = r.gauge_correction.expect("eight given poses fix the gauge");
    eprintln!(
        "{table}gauge correction {:.3} deg / {:.3} mm",
        g.rotation.angle().to_degrees(),
        g.translation.vector.norm() * 1e3
    );
    // The frame moved off bun000 (bun000 itself is now about 0.1 deg from its start) ...
    assert!(
        g.rotation.angle().to_degrees() > 0.02 && g.rotation.angle().to_degrees() < 0.3,
        "gauge correction {:.3} deg",
        g.rotation.angle().to_degrees()
    );
    // ... and the relative poses are the eight-view optimum's (0.29 deg for bun180 in the
    // bun000 frame, as in bunny_eight_views_from_perturbed_poses).
    assert!(
        worst_rel > 0.2 && worst_rel < 0.33,
        "relative to bun000 {worst_rel:.3} deg:\n{table}"
    );
    // Issue 5's target, 0.2 deg / 0.5 mm per view, met directly against bun.conf.
    assert!(
        worst.0 < 0.2 && worst.1 < 0.5,
        "worst view {:.3} deg / {:.3} mm from bun.conf, bound 0.2 deg / 0.5 mm:\n{table}",
        worst.0,
        worst.1
    );
    // The sequential poses are in the same frame as the final ones.
    let (a, _) = pose_difference(&r.sequential_world_from_view[0], &r.world_from_view[0]);
    assert!(
        a.to_degrees() < 0.3,
        "sequential bun000 {:.3} deg from the final one",
        a.to_degrees()
    );
}

#[test]
#[ignore]
fn explore_joint_variants() {
    use marr_register::multiview::{
        evaluate_joint, joint_refine, JointObjective, JointParams, PairWeighting,
    };
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let (views, truth) = eight_views(&dir);
    let base = JointParams::default();
    let which = std::env::var("VARIANTS").unwrap_or_default();
    let variants: Vec<(&str, JointParams)> = vec![
        ("base", base),
        (
            "dense",
            JointParams {
                sample_voxel_m: 0.001,
                ..base
            },
        ),
        (
            "gate15",
            JointParams {
                max_correspondence_distance_m: 0.0015,
                ..base
            },
        ),
        (
            "symnew",
            JointParams {
                objective: JointObjective::Symmetric,
                ..base
            },
        ),
        (
            "incnew",
            JointParams {
                incidence_weighting: true,
                ..base
            },
        ),
        (
            "rings2",
            JointParams {
                boundary_rings: 2,
                ..base
            },
        ),
        (
            "inc",
            JointParams {
                incidence_weighting: true,
                ..base
            },
        ),
        (
            "inc0.3",
            JointParams {
                min_incidence_cos: 0.3,
                ..base
            },
        ),
        (
            "sym",
            JointParams {
                objective: JointObjective::Symmetric,
                ..base
            },
        ),
        (
            "sqrtbal",
            JointParams {
                pair_weighting: PairWeighting::SqrtBalanced,
                ..base
            },
        ),
        (
            "gate1",
            JointParams {
                max_correspondence_distance_m: 0.001,
                ..base
            },
        ),
        (
            "nrm10",
            JointParams {
                max_normal_angle_rad: 10f64.to_radians(),
                ..base
            },
        ),
        (
            "min1000",
            JointParams {
                min_pairs: 1000,
                ..base
            },
        ),
        (
            "frac05",
            JointParams {
                min_overlap_fraction: 0.05,
                ..base
            },
        ),
        (
            "frac10",
            JointParams {
                min_overlap_fraction: 0.10,
                ..base
            },
        ),
        (
            "frac15",
            JointParams {
                min_overlap_fraction: 0.15,
                ..base
            },
        ),
        (
            "invvar",
            JointParams {
                pair_weighting: PairWeighting::InverseVariance,
                ..base
            },
        ),
        (
            "invvar10",
            JointParams {
                pair_weighting: PairWeighting::InverseVariance,
                min_overlap_fraction: 0.10,
                ..base
            },
        ),
        (
            "min2500",
            JointParams {
                min_pairs: 2500,
                ..base
            },
        ),
        (
            "min1000inc",
            JointParams {
                min_pairs: 1000,
                incidence_weighting: true,
                ..base
            },
        ),
    ];
    for (name, p) in variants {
        if !which.is_empty() && !which.split(',').any(|w| w == name) {
            continue;
        }
        let t0 = std::time::Instant::now();
        let at_truth = evaluate_joint(&views, &truth, &p).expect("eval");
        eprintln!(
            "{name}: pairs {:?}",
            at_truth
                .pairs
                .iter()
                .map(|x| (x.0, x.1, x.2))
                .collect::<Vec<_>>()
        );
        let mut poses = truth.clone();
        let rep = joint_refine(&views, &mut poses, &p).expect("joint");
        let at_opt = evaluate_joint(
            &views,
            &poses,
            &JointParams {
                fixed_tukey_c_m: Some(at_truth.tukey_c_m),
                ..p
            },
        )
        .expect("eval");
        let mut line = format!("{name:<8}");
        let mut worst = (0.0f64, 0.0f64);
        for k in 1..SCANS.len() {
            let (a, d) = pose_difference(&(poses[0].inverse() * poses[k]), &truth[k]);
            line += &format!(" {:.3}/{:.3}", a.to_degrees(), d * 1e3);
            worst = (worst.0.max(a.to_degrees()), worst.1.max(d * 1e3));
        }
        eprintln!(
            "{line} | worst {:.3}/{:.3} | rms truth {:.4} opt {:.4} mm, cost truth {:.5e} opt {:.5e}, it {} {:.1}s",
            worst.0,
            worst.1,
            at_truth.rmse_m * 1e3,
            at_opt.rmse_m * 1e3,
            at_truth.robust_cost_m2,
            at_opt.robust_cost_m2,
            rep.iterations,
            t0.elapsed().as_secs_f64()
        );
    }
}

#[test]
#[ignore]
fn explore_pairwise_optima() {
    use marr_register::multiview::{evaluate_joint, joint_refine, JointParams};
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let (views, truth) = eight_views(&dir);
    let p = JointParams::default();
    let ev = evaluate_joint(&views, &truth, &p).expect("eval");
    for &(i, j, m, rms) in &ev.pairs {
        if i > j {
            continue;
        }
        let two = vec![views[i].clone(), views[j].clone()];
        let mut poses = vec![truth[i], truth[j]];
        let r = joint_refine(&two, &mut poses, &p);
        let Ok(r) = r else { continue };
        let got = poses[0].inverse() * poses[1];
        let (a, d) = pose_difference(&got, &(truth[i].inverse() * truth[j]));
        let wv =
            (poses[1] * truth[j].inverse()).rotation.scaled_axis() * 180.0 / std::f64::consts::PI;
        eprintln!(
            "{:<10} {:<10} links {m:6} rms@truth {:.4} mm -> {:.4} | pairwise optimum vs bun.conf {:.3} deg {:.3} mm | world rot of j (deg) [{:.3} {:.3} {:.3}]",
            SCANS[i],
            SCANS[j],
            rms * 1e3,
            r.rmse_after_m * 1e3,
            a.to_degrees(),
            d * 1e3,
            wv.x,
            wv.y,
            wv.z
        );
    }
}

/// Control for the bun.conf gap: the same pipeline on views ray-cast from the zippered
/// bunny mesh at bun.conf's poses (pinhole 0.5 m in front of each scan frame, looking down
/// its -z like the Cyberware, 0.1 mm Gaussian range noise), started 3 deg / 3 mm off. The
/// views are exactly consistent with their poses, so the joint optimum should lie on them.
#[test]
fn simulated_bunny_views_recover_their_poses() {
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    let truth: Vec<Isometry3<f64>> = SCANS
        .iter()
        .map(|s| conf.view(s).expect("in conf").world_from_scan)
        .collect();
    let zipper = ZipperScene::load(&mesh_path);
    let sensor = SimSensor::Pinhole {
        intrinsics: PinholeIntrinsics {
            fx: 900.0,
            fy: 900.0,
            cx: 200.0,
            cy: 200.0,
        },
        width: 400,
        height: 400,
    };
    let views: Vec<PointCloud> = truth
        .iter()
        .enumerate()
        .map(|(k, world_from_view)| {
            let noise = NoiseModel {
                gaussian_sigma_m: 1e-4,
                seed: 900 + k as u64,
                ..Default::default()
            };
            zipper.view(&sensor, world_from_view, &noise)
        })
        .collect();
    let init: Vec<Option<Isometry3<f64>>> = truth
        .iter()
        .zip(&views)
        .enumerate()
        .map(|(i, (t, v))| Some(perturb(t, v, 3f64.to_radians(), 0.003, 700 + i as u64)))
        .collect();
    let r = build_model(&views, &init, &MultiviewParams::default()).expect("model");
    let mut table = String::from("simulated view   points  sequential(deg,mm)  joint(deg,mm)\n");
    let mut worst = (0.0f64, 0.0f64);
    for k in 1..SCANS.len() {
        let gt = truth[k];
        let rel = |p: &[Isometry3<f64>]| p[0].inverse() * p[k];
        let (a1, d1) = pose_difference(&rel(&r.sequential_world_from_view), &gt);
        let (a, d) = pose_difference(&rel(&r.world_from_view), &gt);
        table += &format!(
            "{:<14} {:7}     {:6.3} {:6.3}       {:6.3} {:6.3}\n",
            SCANS[k],
            views[k].len(),
            a1.to_degrees(),
            d1 * 1e3,
            a.to_degrees(),
            d * 1e3
        );
        worst = (worst.0.max(a.to_degrees()), worst.1.max(d * 1e3));
    }
    eprintln!("{table}");
    // Measured: worst 0.010 deg / 0.023 mm (top2, ear_back), 30x inside the issue target,
    // while the real scans stop at 0.29 deg: the method is not what limits the real case.
    assert!(
        worst.0 < 0.03 && worst.1 < 0.06,
        "simulated views: worst {:.3} deg / {:.3} mm, bound 0.03 deg / 0.06 mm:\n{table}",
        worst.0,
        worst.1
    );
}

/// All ten scans of bun.conf: the eight shared ones (same order as [`SCANS`]) and the two
/// withheld ones (bun270, top3), which the hybrid tests replace by views ray-cast from the
/// zippered mesh.
const TEN: [&str; 10] = [
    "bun000.ply",
    "bun045.ply",
    "bun090.ply",
    "bun180.ply",
    "bun315.ply",
    "chin.ply",
    "ear_back.ply",
    "top2.ply",
    "bun270.ply",
    "top3.ply",
];

/// A pinhole 0.5 m away whose pixels are 0.5 mm x 0.7 mm there, like the real scans' grid
/// (measured: column step 0.500 mm in x, row step 0.69-0.72 mm in y; median neighbour
/// distances 0.56 / 0.82 mm along the grid).
const CYBERWARE_LIKE: SimSensor = SimSensor::Pinhole {
    intrinsics: PinholeIntrinsics {
        fx: 1000.0,
        fy: 714.0,
        cx: 200.0,
        cy: 160.0,
    },
    width: 400,
    height: 320,
};

/// Cyberware-like range noise: Gaussian `sigma_m` along the ray, returns fading from 65
/// degrees of incidence and gone at 85 (the real scans have 10 % of their samples beyond
/// 64 degrees and 1 % beyond 80).
fn cyberware_noise(sigma_m: f64, seed: u64) -> NoiseModel {
    NoiseModel {
        gaussian_sigma_m: sigma_m,
        grazing_dropout: Some(marr_sim::sensor::GrazingDropout {
            start_angle_rad: 70f64.to_radians(),
            full_angle_rad: 88f64.to_radians(),
        }),
        seed,
        ..Default::default()
    }
}

/// Per-view pose errors `(deg, mm)` of a multi-view result against bun.conf.
struct ViewErrors {
    /// Relative to view 0 (bun000), as the issue states the target; index 0 is zero.
    rel: Vec<(f64, f64)>,
    /// After the best rigid gauge motion fitted on the views in `gauge_on`.
    fitted: Vec<(f64, f64)>,
}

impl ViewErrors {
    fn new(
        views: &[PointCloud],
        got: &[Isometry3<f64>],
        truth: &[Isometry3<f64>],
        gauge_on: &[usize],
    ) -> Self {
        let rel = (0..views.len())
            .map(|k| {
                let (a, d) = pose_difference(&(got[0].inverse() * got[k]), &truth[k]);
                (a.to_degrees(), d * 1e3)
            })
            .collect();
        let (mut ps, mut qs) = (Vec::new(), Vec::new());
        for &k in gauge_on {
            for p in views[k].points.iter().step_by(50) {
                ps.push(got[k] * p);
                qs.push(truth[k] * p);
            }
        }
        let g = marr_register::global::fit_rigid(&ps, &qs).expect("gauge fit");
        let fitted = (0..views.len())
            .map(|k| {
                let (a, d) = pose_difference(&(g * got[k]), &truth[k]);
                (a.to_degrees(), d * 1e3)
            })
            .collect();
        Self { rel, fitted }
    }

    /// Worst `(deg, mm)` over `which` (each maximised separately).
    fn worst(errs: &[(f64, f64)], which: impl IntoIterator<Item = usize>) -> (f64, f64) {
        which.into_iter().fold((0.0f64, 0.0f64), |w, k| {
            (w.0.max(errs[k].0), w.1.max(errs[k].1))
        })
    }
}

/// `build_model` with default parameters from bun.conf perturbed 3 deg / 3 mm (seed
/// `500 + id` for the view with id `ids[k]`, so a view starts from the same pose in every
/// experiment), with the wall-clock seconds.
fn run_from_perturbed(
    views: &[PointCloud],
    truth: &[Isometry3<f64>],
    ids: &[usize],
) -> (marr_register::multiview::MultiviewResult, f64) {
    run_from_perturbed_seeded(views, truth, ids, 500)
}

/// As [`run_from_perturbed`] with seeds `seed + id`.
fn run_from_perturbed_seeded(
    views: &[PointCloud],
    truth: &[Isometry3<f64>],
    ids: &[usize],
    seed: u64,
) -> (marr_register::multiview::MultiviewResult, f64) {
    let init: Vec<Option<Isometry3<f64>>> = truth
        .iter()
        .zip(views)
        .zip(ids)
        .map(|((t, v), &id)| Some(perturb(t, v, 3f64.to_radians(), 0.003, seed + id as u64)))
        .collect();
    let t0 = std::time::Instant::now();
    let r = build_model(views, &init, &MultiviewParams::default()).expect("model");
    (r, t0.elapsed().as_secs_f64())
}

/// The eight real scans and two views ray-cast at bun.conf's bun270 / top3 poses from the
/// zippered mesh with `sigma_m` Gaussian noise (seeds `noise_seed + index`), in [`TEN`]'s
/// order, with bun.conf's poses.
fn hybrid_views(
    dir: &Path,
    zipper: &ZipperScene,
    sigma_m: f64,
    noise_seed: u64,
) -> (Vec<PointCloud>, Vec<Isometry3<f64>>) {
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    let truth: Vec<Isometry3<f64>> = TEN
        .iter()
        .map(|s| {
            conf.view(s)
                .expect("every scan is in bun.conf")
                .world_from_scan
        })
        .collect();
    let mut views: Vec<PointCloud> = SCANS.iter().map(|s| load_scan(dir, s)).collect();
    for k in SCANS.len()..TEN.len() {
        views.push(zipper.view(
            &CYBERWARE_LIKE,
            &truth[k],
            &cyberware_noise(sigma_m, noise_seed + k as u64),
        ));
    }
    (views, truth)
}

/// Median nearest-neighbour distance (mm) and the 50/90/99th percentiles of the incidence
/// angle (degrees, PCA normal vs the direction to `eye`, or +z for `None`).
fn spacing_and_incidence(c: &PointCloud, eye: Option<Point3<f64>>) -> (f64, [f64; 3]) {
    let index = marr_geom::neighbors::KdIndex::build(&c.points).expect("index");
    let mut nn: Vec<f64> = c
        .points
        .iter()
        .step_by(7)
        .filter_map(|p| index.knn(p, 2).get(1).map(|n| n.dist_sq.sqrt()))
        .collect();
    nn.sort_by(f64::total_cmp);
    let normals = c.normals.as_ref().expect("normals");
    let mut inc: Vec<f64> = c
        .points
        .iter()
        .zip(normals)
        .map(|(p, n)| {
            let dir = eye.map_or(Vector3::z(), |e| (e - p).normalize());
            n.dot(&dir).abs().min(1.0).acos().to_degrees()
        })
        .collect();
    inc.sort_by(f64::total_cmp);
    let pct = |v: &[f64], q: f64| v[((v.len() - 1) as f64 * q) as usize];
    (
        pct(&nn, 0.5) * 1e3,
        [pct(&inc, 0.5), pct(&inc, 0.9), pct(&inc, 0.99)],
    )
}

/// Issue 5 hybrid experiment: the eight shared scans plus synthetic bun270 and top3 (what
/// closing the turntable loop does), at 0.1 and 0.2 mm noise, against the eight real
/// scans alone; prints the per-view table.
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_ten_view_hybrid`
#[test]
#[ignore]
fn explore_ten_view_hybrid() {
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let zipper = ZipperScene::load(&mesh_path);
    let (views, truth) = hybrid_views(&dir, &zipper, 1e-4, 1100);
    for (k, v) in views.iter().enumerate() {
        let eye = v.viewpoint.filter(|_| k >= SCANS.len());
        let (sp, inc) = spacing_and_incidence(v, eye.map(|e| Point3::from(e.translation.vector)));
        eprintln!(
            "{:<12} {:6} points, median NN {sp:.3} mm, incidence p50/p90/p99 {:.1}/{:.1}/{:.1} deg",
            TEN[k],
            v.len(),
            inc[0],
            inc[1],
            inc[2]
        );
    }
    let ids: Vec<usize> = (0..TEN.len()).collect();
    let (r8, s8) = run_from_perturbed(&views[..8], &truth[..8], &ids[..8]);
    let e8 = ViewErrors::new(&views[..8], &r8.world_from_view, &truth[..8], &ids[..8]);
    let (r10, s10) = run_from_perturbed(&views, &truth, &ids);
    let e10 = ViewErrors::new(&views, &r10.world_from_view, &truth, &ids[..8]);
    let (views2, _) = hybrid_views(&dir, &zipper, 2e-4, 1100);
    let (r20, s20) = run_from_perturbed(&views2, &truth, &ids);
    let e20 = ViewErrors::new(&views2, &r20.world_from_view, &truth, &ids[..8]);
    let mut t = String::from(
        "view          8 real: rel / gauge   10 hybrid 0.1mm: rel / gauge   10 hybrid 0.2mm: rel / gauge\n",
    );
    let cell = |e: &ViewErrors, k: usize| {
        e.rel
            .get(k)
            .zip(e.fitted.get(k))
            .map_or(format!("{:>29}", "-"), |(r, f)| {
                format!("{:.3}/{:.3}  {:.3}/{:.3}", r.0, r.1, f.0, f.1)
            })
    };
    for k in 0..TEN.len() {
        t += &format!(
            "{:<12}  {}   {}   {}\n",
            TEN[k],
            cell(&e8, k),
            cell(&e10, k),
            cell(&e20, k)
        );
    }
    for (name, e, n) in [
        ("8 real", &e8, 8),
        ("10 hybrid 0.1", &e10, 10),
        ("10 hybrid 0.2", &e20, 10),
    ] {
        let wr = ViewErrors::worst(&e.rel, 1..8);
        let wf = ViewErrors::worst(&e.fitted, 0..8);
        let ws = ViewErrors::worst(&e.rel, 8..n);
        t += &format!(
            "{name:<14} worst real view rel {:.3}/{:.3}, gauge {:.3}/{:.3}; synthetic rel {:.3}/{:.3}\n",
            wr.0, wr.1, wf.0, wf.1, ws.0, ws.1
        );
    }
    for (name, r, s) in [
        ("8 real", &r8, s8),
        ("10 hybrid 0.1", &r10, s10),
        ("10 hybrid 0.2", &r20, s20),
    ] {
        let j = r.joint.as_ref().expect("joint");
        t += &format!(
            "{name:<14} {s:.1} s, joint {} iterations, rmse {:.4} mm, {} ordered pairs, converged {}\n",
            j.iterations,
            j.rmse_after_m * 1e3,
            j.overlaps.len(),
            j.converged
        );
    }
    eprintln!("{t}");
}

/// Sensitivity without synthetic data: the eight real scans with one non-anchor scan left
/// out in turn (7 runs, every view from the same start as in the full run): does losing a
/// loop link move the remaining views away from bun.conf?
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_leave_one_out`
#[test]
#[ignore]
fn explore_leave_one_out() {
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let (views, truth) = eight_views(&dir);
    let all: Vec<usize> = (0..SCANS.len()).collect();
    let (r, s) = run_from_perturbed(&views, &truth, &all);
    let full = ViewErrors::new(&views, &r.world_from_view, &truth, &all);
    let w = ViewErrors::worst(&full.rel, 1..SCANS.len());
    let mut t = format!(
        "all 8 ({s:.1} s): worst rel {:.3}/{:.3}\nleft out     worst rel (deg/mm)  vs same views in full run   per view rel deg (full -> without)\n",
        w.0, w.1
    );
    for out in 1..SCANS.len() {
        let ids: Vec<usize> = all.iter().copied().filter(|&k| k != out).collect();
        let v: Vec<PointCloud> = ids.iter().map(|&k| views[k].clone()).collect();
        let tr: Vec<Isometry3<f64>> = ids.iter().map(|&k| truth[k]).collect();
        let (r, s) = run_from_perturbed(&v, &tr, &ids);
        let e = ViewErrors::new(
            &v,
            &r.world_from_view,
            &tr,
            &(0..ids.len()).collect::<Vec<_>>(),
        );
        let w = ViewErrors::worst(&e.rel, 1..ids.len());
        let wf = ViewErrors::worst(&full.rel, ids.iter().copied().skip(1));
        let mut per = String::new();
        for (j, &k) in ids.iter().enumerate().skip(1) {
            per += &format!(
                " {}:{:.3}->{:.3}",
                SCANS[k].trim_end_matches(".ply"),
                full.rel[k].0,
                e.rel[j].0
            );
        }
        let j = r.joint.as_ref().expect("joint");
        t += &format!(
            "{:<12} {:.3}/{:.3}          {:.3}/{:.3}  ({s:.1} s, joint {} it, converged {}) {per}\n",
            SCANS[out], w.0, w.1, wf.0, wf.1, j.iterations, j.converged
        );
    }
    eprintln!("{t}");
}

/// A real scan meshed over its range grid in its own frame: two triangles per 2 x 2 block of
/// valid pixels, none with an edge over 2.5 mm (no bridges across jumps).
fn scan_grid_mesh(dir: &Path, name: &str) -> marr_geom::TriangleMesh {
    let doc = marr_io::read_path(&dir.join(name), &Default::default()).expect("scan reads");
    let marr_io::Geometry::Range(r) = doc.geometry else {
        panic!("{name} is not a range image")
    };
    let mut faces = Vec::new();
    let ok = |a: usize, b: usize| (r.points[a] - r.points[b]).norm() < 2.5e-3;
    for row in 0..r.height.saturating_sub(1) {
        for col in 0..r.width.saturating_sub(1) {
            let [a, b, c, d] = [
                row * r.width + col,
                row * r.width + col + 1,
                (row + 1) * r.width + col,
                (row + 1) * r.width + col + 1,
            ];
            for [x, y, z] in [[a, c, b], [b, c, d]] {
                if r.valid[x] && r.valid[y] && r.valid[z] && ok(x, y) && ok(y, z) && ok(z, x) {
                    faces.push([x as u32, y as u32, z as u32]);
                }
            }
        }
    }
    // Only the valid pixels as vertices (the others hold NaN).
    let mut new_index = vec![u32::MAX; r.len()];
    let mut vertices = Vec::new();
    for (i, p) in r.points.iter().enumerate() {
        if r.valid[i] {
            new_index[i] = vertices.len() as u32;
            vertices.push(*p);
        }
    }
    for f in &mut faces {
        for v in f.iter_mut() {
            *v = new_index[*v as usize];
        }
    }
    marr_geom::TriangleMesh::try_new(vertices, faces).expect("grid mesh")
}

/// The bias control of the hybrid experiment: bun270 and top3 ray-cast (0.1 mm noise) not
/// from the zippered mesh (made at bun.conf's poses, so it pulls every view it overlaps
/// toward bun.conf) but from the eight real scans meshed over their grids and placed at
/// the eight-view joint optimum (in the gauge best fitting bun.conf). Extra views that
/// agree with the eight-view optimum should leave it where it is.
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_ten_views_from_the_eight_view_optimum`
#[test]
#[ignore]
fn explore_ten_views_from_the_eight_view_optimum() {
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let zipper = ZipperScene::load(&mesh_path);
    let (mut views, truth) = hybrid_views(&dir, &zipper, 1e-4, 1100);
    let ids: Vec<usize> = (0..TEN.len()).collect();
    let (r8, _) = run_from_perturbed(&views[..8], &truth[..8], &ids[..8]);
    // Gauge taking the eight-view result to bun.conf's frame.
    let (mut ps, mut qs) = (Vec::new(), Vec::new());
    for k in 0..SCANS.len() {
        for p in views[k].points.iter().step_by(50) {
            ps.push(r8.world_from_view[k] * p);
            qs.push(truth[k] * p);
        }
    }
    let g = marr_register::global::fit_rigid(&ps, &qs).expect("gauge fit");
    let mut scene = Scene::new();
    let mut centre = Vector3::zeros();
    let mut n = 0usize;
    for (k, name) in SCANS.iter().enumerate() {
        let m = scan_grid_mesh(&dir, name);
        let pose = g * r8.world_from_view[k];
        centre += m
            .vertices
            .iter()
            .map(|p| (pose * p).coords)
            .sum::<Vector3<f64>>();
        n += m.vertices.len();
        scene.add_part(&m, pose, k as u32 + 1).expect("scene");
    }
    let layered = ZipperScene {
        scene,
        centre_w: Point3::from(centre / n as f64),
    };
    for k in SCANS.len()..TEN.len() {
        views[k] = layered.view(
            &CYBERWARE_LIKE,
            &truth[k],
            &cyberware_noise(1e-4, 1100 + k as u64),
        );
    }
    let (r10, s10) = run_from_perturbed(&views, &truth, &ids);
    let e8 = ViewErrors::new(&views[..8], &r8.world_from_view, &truth[..8], &ids[..8]);
    let e10 = ViewErrors::new(&views, &r10.world_from_view, &truth, &ids[..8]);
    let mut t = String::from(
        "view          8 real: rel / gauge   10 (synthetic from the 8-view optimum): rel / gauge\n",
    );
    for k in 0..TEN.len() {
        let c8 = e8.rel.get(k).map_or("-".to_string(), |r| {
            format!(
                "{:.3}/{:.3}  {:.3}/{:.3}",
                r.0, r.1, e8.fitted[k].0, e8.fitted[k].1
            )
        });
        t += &format!(
            "{:<12}  {c8:<27}   {:.3}/{:.3}  {:.3}/{:.3}   ({} points)\n",
            TEN[k],
            e10.rel[k].0,
            e10.rel[k].1,
            e10.fitted[k].0,
            e10.fitted[k].1,
            views[k].len()
        );
    }
    let wr = ViewErrors::worst(&e10.rel, 1..8);
    let ws = ViewErrors::worst(&e10.rel, 8..10);
    eprintln!(
        "{t}worst real view rel {:.3}/{:.3}, synthetic {:.3}/{:.3}; {s10:.1} s",
        wr.0, wr.1, ws.0, ws.1
    );
}

/// Spread of the hybrid ten-view result over noise and start seeds (4 runs at 0.1 mm).
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_ten_view_hybrid_seeds`
#[test]
#[ignore]
fn explore_ten_view_hybrid_seeds() {
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let zipper = ZipperScene::load(&mesh_path);
    let ids: Vec<usize> = (0..TEN.len()).collect();
    for (noise_seed, start_seed) in [(1100, 500), (1200, 600), (1300, 700), (1400, 800)] {
        let (views, truth) = hybrid_views(&dir, &zipper, 1e-4, noise_seed);
        let (r, s) = run_from_perturbed_seeded(&views, &truth, &ids, start_seed);
        let e = ViewErrors::new(&views, &r.world_from_view, &truth, &ids[..8]);
        let wr = ViewErrors::worst(&e.rel, 1..8);
        let ws = ViewErrors::worst(&e.rel, 8..10);
        let wf = ViewErrors::worst(&e.fitted, 0..8);
        let per: String = (1..TEN.len())
            .map(|k| format!(" {}:{:.3}", TEN[k].trim_end_matches(".ply"), e.rel[k].0))
            .collect();
        eprintln!(
            "noise seed {noise_seed} start seed {start_seed}: worst real rel {:.3}/{:.3}, synthetic {:.3}/{:.3}, real gauge {:.3}/{:.3} ({s:.1} s) |{per}",
            wr.0, wr.1, ws.0, ws.1, wf.0, wf.1
        );
    }
}

/// Ten views end to end: the eight shared scans plus bun270 and top3 ray-cast from the
/// zippered mesh at their bun.conf poses (Cyberware-like pixels, 0.1 mm noise, grazing
/// dropout), all started 3 deg / 3 mm off. The withheld scans' names resolve in bun.conf,
/// `build_model` places all ten, the synthetic views enter the joint refinement as loop
/// links, and closing the loop moves the worst real view from 0.290 deg (eight views, see
/// `bunny_eight_views_from_perturbed_poses`) to about 0.20 deg.
#[test]
fn bunny_ten_views_hybrid() {
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    // bun270 is the turntable at 270 degrees: a rotation of 90 degrees (its inverse, as
    // bun.conf stores R with p_world = R^T p + t) about y.
    let bun270 = conf
        .view("bun270.ply")
        .expect("bun270 in bun.conf")
        .world_from_scan;
    let axis = bun270.rotation.axis().expect("rotates");
    assert!(
        (bun270.rotation.angle().to_degrees() - 90.0).abs() < 0.5 && axis.y.abs() > 0.999,
        "bun270 pose in bun.conf: {} deg about {:?}, expected 90 deg about y within 0.5 deg",
        bun270.rotation.angle().to_degrees(),
        axis
    );
    assert!(conf.view("top3.ply").is_some(), "top3 in bun.conf");
    let zipper = ZipperScene::load(&mesh_path);
    let (views, truth) = hybrid_views(&dir, &zipper, 1e-4, 1100);
    let ids: Vec<usize> = (0..TEN.len()).collect();
    let (r, secs) = run_from_perturbed(&views, &truth, &ids);
    assert_eq!(r.world_from_view.len(), TEN.len());
    for (k, v) in r.views.iter().enumerate().skip(1) {
        assert_eq!(
            v.start,
            StartSource::Given,
            "{} starts from its pose",
            TEN[k]
        );
    }
    let e = ViewErrors::new(&views, &r.world_from_view, &truth, &ids[..8]);
    let mut table = String::from("view          rel bun000 (deg,mm)  best-fit gauge (deg,mm)\n");
    for k in 0..TEN.len() {
        table += &format!(
            "{:<12}  {:.3} {:.3}          {:.3} {:.3}\n",
            TEN[k], e.rel[k].0, e.rel[k].1, e.fitted[k].0, e.fitted[k].1
        );
    }
    let j = r.joint.as_ref().expect("joint ran");
    let links = |v: usize| {
        j.overlaps
            .iter()
            .filter(|o| o.0 == v || o.1 == v)
            .map(|o| if o.0 == v { o.1 } else { o.0 })
            .collect::<std::collections::BTreeSet<usize>>()
    };
    let (l270, l3) = (links(8), links(9));
    eprintln!(
        "{table}joint: {} iterations, rmse {:.4} mm, {} ordered pairs; bun270 linked to {:?}, top3 to {:?}; {secs:.1} s",
        j.iterations,
        j.rmse_after_m * 1e3,
        j.overlaps.len(),
        l270.iter().map(|&k| TEN[k]).collect::<Vec<_>>(),
        l3.iter().map(|&k| TEN[k]).collect::<Vec<_>>()
    );
    // The turntable loop is closed: bun270 overlaps both its turntable neighbours.
    assert!(
        l270.contains(&3) && l270.contains(&4),
        "bun270 must be linked to bun180 and bun315 in the joint refinement: {l270:?}"
    );
    assert!(!l3.is_empty(), "top3 must be linked to some view");
    // Measured (seeds 1100 / 500): worst real view 0.201 deg / 0.340 mm (bun180; bun090
    // 0.185, ear_back 0.195, top2 0.183), synthetic views 0.171 / 0.260, best-fit gauge over
    // the real views 0.116 / 0.194; three more noise / start seeds 0.202-0.209 deg,
    // 0.343-0.353 mm (explore_ten_view_hybrid_seeds). Bounds: measured plus ~10 %.
    let worst_real = ViewErrors::worst(&e.rel, 1..8);
    let worst_all = ViewErrors::worst(&e.rel, 1..TEN.len());
    let worst_fit = ViewErrors::worst(&e.fitted, 0..8);
    assert!(
        worst_real.0 < 0.23 && worst_real.1 < 0.39,
        "worst real view {:.3} deg / {:.3} mm relative to bun000, bound 0.23 / 0.39 (eight views alone: 0.290 / 0.434):\n{table}",
        worst_real.0,
        worst_real.1
    );
    assert!(
        worst_all.0 < 0.23 && worst_all.1 < 0.39,
        "worst of all ten views {:.3} deg / {:.3} mm, bound 0.23 / 0.39:\n{table}",
        worst_all.0,
        worst_all.1
    );
    assert!(
        worst_fit.0 < 0.13 && worst_fit.1 < 0.22,
        "worst real view after the best-fit gauge {:.3} deg / {:.3} mm, bound 0.13 / 0.22 (eight views alone: 0.185 / 0.451):\n{table}",
        worst_fit.0,
        worst_fit.1
    );
    let labels = r.model.labels.as_ref().expect("labels");
    for k in 0..TEN.len() as u32 {
        assert!(labels.contains(&k), "view {k} contributes to the model");
    }
}

/// What `marr merge data/*.ply --poses bun.conf` would meet with all ten scans: the hybrid
/// views in the shell-glob (alphabetical) order, started 3 deg / 3 mm off and exactly at
/// bun.conf, against [`TEN`]'s order.
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_ten_view_orders`
#[test]
#[ignore]
fn explore_ten_view_orders() {
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let zipper = ZipperScene::load(&mesh_path);
    let (views, truth) = hybrid_views(&dir, &zipper, 1e-4, 1100);
    let mut glob: Vec<usize> = (0..TEN.len()).collect();
    glob.sort_by_key(|&k| TEN[k]);
    let real_in = |order: &[usize]| -> Vec<usize> {
        (0..order.len())
            .filter(|&p| order[p] < SCANS.len())
            .collect()
    };
    for (name, order) in [
        ("TEN order", (0..TEN.len()).collect::<Vec<_>>()),
        ("glob order", glob),
    ] {
        let v: Vec<PointCloud> = order.iter().map(|&k| views[k].clone()).collect();
        let t: Vec<Isometry3<f64>> = order.iter().map(|&k| truth[k]).collect();
        let real = real_in(&order);
        for start in ["perturbed", "at bun.conf"] {
            let t0 = std::time::Instant::now();
            let r = if start == "perturbed" {
                run_from_perturbed(&v, &t, &order).0
            } else {
                let init: Vec<Option<Isometry3<f64>>> = t.iter().copied().map(Some).collect();
                build_model(&v, &init, &MultiviewParams::default()).expect("model")
            };
            let e = ViewErrors::new(&v, &r.world_from_view, &t, &real);
            let wr = ViewErrors::worst(&e.rel, real.iter().copied().skip(1));
            let wa = ViewErrors::worst(&e.rel, 1..v.len());
            let per: String = (1..v.len())
                .map(|p| {
                    format!(
                        " {}:{:.3}",
                        TEN[order[p]].trim_end_matches(".ply"),
                        e.rel[p].0
                    )
                })
                .collect();
            eprintln!(
                "{name:<10} {start:<11}: worst real {:.3}/{:.3}, all {:.3}/{:.3} ({:.1} s) |{per}",
                wr.0,
                wr.1,
                wa.0,
                wa.1,
                t0.elapsed().as_secs_f64()
            );
        }
    }
}

/// Which withheld scan closes the loop: the eight real scans plus only synthetic bun270,
/// and plus only synthetic top3 (0.1 mm noise).
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_nine_view_hybrids`
#[test]
#[ignore]
fn explore_nine_view_hybrids() {
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let zipper = ZipperScene::load(&mesh_path);
    let (views, truth) = hybrid_views(&dir, &zipper, 1e-4, 1100);
    for extra in [8usize, 9] {
        let ids: Vec<usize> = (0..SCANS.len()).chain([extra]).collect();
        let v: Vec<PointCloud> = ids.iter().map(|&k| views[k].clone()).collect();
        let t: Vec<Isometry3<f64>> = ids.iter().map(|&k| truth[k]).collect();
        let (r, s) = run_from_perturbed(&v, &t, &ids);
        let e = ViewErrors::new(
            &v,
            &r.world_from_view,
            &t,
            &(0..SCANS.len()).collect::<Vec<_>>(),
        );
        let wr = ViewErrors::worst(&e.rel, 1..SCANS.len());
        let per: String = (1..v.len())
            .map(|p| {
                format!(
                    " {}:{:.3}/{:.3}",
                    TEN[ids[p]].trim_end_matches(".ply"),
                    e.rel[p].0,
                    e.rel[p].1
                )
            })
            .collect();
        eprintln!(
            "8 real + {:<10}: worst real {:.3}/{:.3} ({s:.1} s) |{per}",
            TEN[extra], wr.0, wr.1
        );
    }
}

/// The bias of the hybrid, measured: how well each pair fits at bun.conf's poses (the
/// joint objective's per-pair RMS). Synthetic views copy the zippered mesh, itself a
/// consensus of the scans at bun.conf, so their pairs should fit bun.conf better than the
/// real pairs do; a real bun270 / top3 would fit like the real pairs.
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_hybrid_pair_fit_at_bun_conf`
#[test]
#[ignore]
fn explore_hybrid_pair_fit_at_bun_conf() {
    use marr_register::multiview::JointParams;
    let (Some(dir), Some(mesh_path)) = (
        marr_testkit::data_path("stanford-bunny/data"),
        marr_testkit::data_path("stanford-bunny/reconstruction/bun_zipper.ply"),
    ) else {
        return;
    };
    let zipper = ZipperScene::load(&mesh_path);
    for sigma in [1e-4, 2e-4] {
        let (views, truth) = hybrid_views(&dir, &zipper, sigma, 1100);
        let ev = evaluate_joint(&views, &truth, &JointParams::default()).expect("eval");
        let (mut real, mut synth) = (Vec::new(), Vec::new());
        let mut line = String::new();
        for &(i, j, m, rms) in &ev.pairs {
            if i >= j {
                continue;
            }
            if j >= SCANS.len() {
                synth.push(rms * 1e3);
                line += &format!(
                    " {}-{}({m}):{:.3}",
                    TEN[i].trim_end_matches(".ply"),
                    TEN[j].trim_end_matches(".ply"),
                    rms * 1e3
                );
            } else {
                real.push(rms * 1e3);
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        eprintln!(
            "sigma {:.1} mm: real-real pairs RMS at bun.conf mean {:.3} mm (n {}, range {:.3}-{:.3}); pairs with a synthetic view mean {:.3} mm (n {}):{line}",
            sigma * 1e3,
            mean(&real),
            real.len(),
            real.iter().copied().fold(f64::INFINITY, f64::min),
            real.iter().copied().fold(0.0, f64::max),
            mean(&synth),
            synth.len()
        );
    }
}

/// The one leave-one-out run whose joint refinement stops at the cap (bun090 left out):
/// is it slow or oscillating? Joint refinement from the sequential poses and from bun.conf
/// with caps 30 and 60. Measured: slow, not oscillating: from the sequential poses it
/// converges after 37 iterations, from bun.conf after 9, both to 0.340 deg / 1.027 mm.
/// `cargo test --release -p marr-register --test multiview_bunny -- --ignored --nocapture explore_without_bun090`
#[test]
#[ignore]
fn explore_without_bun090() {
    use marr_register::multiview::{joint_refine, JointParams};
    let Some(dir) = marr_testkit::data_path("stanford-bunny/data") else {
        return;
    };
    let conf = marr_io::conf::read_conf(&dir.join("bun.conf")).expect("bun.conf");
    let ids: Vec<usize> = (0..SCANS.len()).filter(|&k| k != 2).collect();
    let views: Vec<PointCloud> = ids.iter().map(|&k| load_scan(&dir, SCANS[k])).collect();
    let truth: Vec<Isometry3<f64>> = ids
        .iter()
        .map(|&k| conf.view(SCANS[k]).expect("in conf").world_from_scan)
        .collect();
    let (r, _) = run_from_perturbed(&views, &truth, &ids);
    for (start, name) in [
        (&r.sequential_world_from_view, "sequential"),
        (&truth, "bun.conf"),
    ] {
        for cap in [30usize, 60] {
            let mut poses = start.clone();
            let rep = joint_refine(
                &views,
                &mut poses,
                &JointParams {
                    max_iterations: cap,
                    ..JointParams::default()
                },
            )
            .expect("joint");
            let e = ViewErrors::new(&views, &poses, &truth, &(0..ids.len()).collect::<Vec<_>>());
            let w = ViewErrors::worst(&e.rel, 1..ids.len());
            eprintln!(
                "from {name:<10} cap {cap:3}: {} it, converged {}, rmse {:.4} mm, worst {:.3}/{:.3}, pairs {}",
                rep.iterations,
                rep.converged,
                rep.rmse_after_m * 1e3,
                w.0,
                w.1,
                rep.overlaps.len()
            );
        }
    }
}
