//! Simulator acceptance (issue 3): exact depth on planes, hits on the sphere mesh's own
//! triangles within its chordal error, labels = hit faces, each noise model measured against
//! its setting, triangulation shadows at a step, and seeded thread-count independence.
#![allow(clippy::unwrap_used)]

use marr_geom::{Isometry3, PinholeIntrinsics, Point3, TriangleMesh, Vector3};
use marr_sim::scene::primitives::{box_mesh, icosphere, rectangle};
use marr_sim::scene::{Scene, SimScan};
use marr_sim::sensor::{
    DepthProportionalNoise, GrazingDropout, MixedPixels, NoiseModel, PixelStatus, SimSensor,
    TriangulationSensor,
};

const K: PinholeIntrinsics = PinholeIntrinsics {
    fx: 60.0,
    fy: 60.0,
    cx: 39.5,
    cy: 29.5,
};

fn pinhole(w: usize, h: usize) -> SimSensor {
    SimSensor::Pinhole {
        intrinsics: K,
        width: w,
        height: h,
    }
}

fn ortho(n: usize, spacing: f64) -> SimSensor {
    let x0 = -spacing * (n as f64 - 1.0) / 2.0;
    SimSensor::Orthographic {
        x0,
        y0: x0,
        dx: spacing,
        dy: spacing,
        width: n,
        height: n,
    }
}

fn std_dev(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

#[test]
fn plane_depth_is_analytic_to_1e9_and_labels_name_the_face() {
    // The rectangle z = 1.5 (sensor frame), split along its diagonal into faces 0 and 1.
    let (x0, x1, y0, y1) = (-2.0, 2.0, -1.5, 1.5);
    let scene = Scene::single(&rectangle(x0, x1, y0, y1, 1.5)).unwrap();
    let scan = scene
        .scan(
            &pinhole(80, 60),
            &Isometry3::identity(),
            &NoiseModel::default(),
        )
        .unwrap();
    assert_eq!(scan.image.valid_count(), 80 * 60);
    let labels = scan.image.labels.as_ref().unwrap();
    for (i, p) in scan.image.points.iter().enumerate() {
        assert!((p.z - 1.5).abs() < 1e-9, "pixel {i}: depth {} vs 1.5", p.z);
        let (r, c) = (i / 80, i % 80);
        let want = SimSensor::Pinhole {
            intrinsics: K,
            width: 80,
            height: 60,
        }
        .sensor_model()
        .unproject(c as f64, r as f64, 1.5)
        .unwrap();
        assert!((p - want).norm() < 1e-9, "pixel {i}: {p} vs {want}");
        // Face 0 = [v0, v1, v2] holds the points below the diagonal from v0 to v2.
        let below = (p.x - x0) / (x1 - x0) >= (p.y - y0) / (y1 - y0);
        let face = if below { 0 } else { 1 };
        let on_diagonal = ((p.x - x0) / (x1 - x0) - (p.y - y0) / (y1 - y0)).abs() < 1e-12;
        if !on_diagonal {
            assert_eq!(scan.face[i], face, "pixel {i} at {p}");
        }
        assert_eq!(
            labels[i],
            1000 + scan.face[i],
            "label = part 1 * 1000 + face label"
        );
        assert_eq!(scan.part[i], 1);
        assert!((scan.normal[i] - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }
    // A tilted plane seen by a posed sensor: t from the closed-form ray-plane distance.
    let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.2, -0.1, 0.05));
    let n = Vector3::new(0.3, -0.2, 1.0).normalize();
    let c = Point3::new(0.0, 0.0, 2.0);
    let (u, v) = (
        n.cross(&Vector3::x()).normalize(),
        n.cross(&Vector3::y()).normalize(),
    );
    let big = 20.0;
    let tilted = TriangleMesh::try_new(
        vec![
            c + (u + v) * big,
            c + (u - v) * big,
            c + (-u - v) * big,
            c + (-u + v) * big,
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    let scene = Scene::single(&tilted).unwrap();
    for sensor in [pinhole(80, 60), ortho(40, 0.02)] {
        let scan = scene.scan(&sensor, &pose, &NoiseModel::default()).unwrap();
        assert_eq!(scan.image.valid_count(), sensor.size().0 * sensor.size().1);
        for (i, p) in scan.image.points.iter().enumerate() {
            let (o_s, d_s) = sensor.ray(i / sensor.size().0, i % sensor.size().0);
            let o = pose * o_s;
            let d = pose.rotation * d_s;
            let t = n.dot(&(c - o)) / n.dot(&d);
            assert!(
                (scan.true_range[i] - t).abs() < 1e-9,
                "pixel {i}: range {} vs analytic {t}",
                scan.true_range[i]
            );
            assert!(((o_s + d_s * t) - p).norm() < 1e-9);
        }
    }
}

#[test]
fn sphere_hits_lie_on_their_triangles_within_the_chordal_error() {
    let r = 0.5;
    let mesh = icosphere(r, 5);
    let center = Point3::new(0.05, -0.03, 2.0);
    let mut scene = Scene::new();
    scene
        .add_part(
            &mesh,
            Isometry3::translation(center.x, center.y, center.z),
            3,
        )
        .unwrap();
    let scan = scene
        .scan(
            &pinhole(80, 60),
            &Isometry3::identity(),
            &NoiseModel::default(),
        )
        .unwrap();
    // Faces have no labels: the surface label is the face index, stride 100000 > 20480.
    assert_eq!(scan.label_stride, 100_000);
    let labels = scan.image.labels.as_ref().unwrap();
    // Chordal error: a face's plane lies at most r - sqrt(r^2 - R_f^2) inside the sphere.
    let mut hits = 0;
    let mut worst_rel = 0.0f64;
    for (i, p) in scan.image.points.iter().enumerate() {
        if !scan.image.valid[i] {
            assert_eq!(scan.status[i], PixelStatus::NoHit);
            continue;
        }
        hits += 1;
        let f = scan.face[i] as usize;
        assert_eq!(
            labels[i],
            3 * 100_000 + f as u32,
            "label names the hit face"
        );
        let [a, b, c] = mesh.triangle(f).map(|q| q + center.coords);
        let nrm = (b - a).cross(&(c - a));
        let plane_dist = nrm.normalize().dot(&(p - a));
        assert!(
            plane_dist.abs() < 1e-9,
            "pixel {i}: {plane_dist} m off face {f}'s plane"
        );
        // Barycentric coordinates of the point in the face.
        let area = nrm.norm();
        let wa = (b - p).cross(&(c - p)).dot(&nrm) / (area * area);
        let wb = (c - p).cross(&(a - p)).dot(&nrm) / (area * area);
        let wc = 1.0 - wa - wb;
        for w in [wa, wb, wc] {
            assert!(
                (-1e-9..=1.0 + 1e-9).contains(&w),
                "barycentric {w} outside face {f}"
            );
        }
        // Circumradius of the face.
        let (la, lb, lc) = ((b - c).norm(), (c - a).norm(), (a - b).norm());
        let circ = la * lb * lc / (2.0 * area);
        let chordal = r - (r * r - circ * circ).sqrt();
        let dev = r - (p - center).norm();
        assert!(
            dev >= -1e-12 && dev <= chordal + 1e-12,
            "pixel {i}: {dev} m inside the sphere, chordal error {chordal}"
        );
        worst_rel = worst_rel.max(dev / chordal);
        // Truth normal: the face normal turned toward the sensor (outward on this side).
        let tn = scan.normal[i];
        assert!(
            tn.cross(&nrm.normalize()).norm() < 1e-9,
            "normal of face {f}"
        );
        assert!(tn.dot(&p.coords) < 0.0 && tn.dot(&(p - center)) > 0.0);
    }
    // Projected radius ~ 60 px * 0.5 / 2 = 15 px: ~700 pixels.
    assert!(hits > 600, "the sphere covers {hits} pixels");
    assert!(
        worst_rel > 0.1,
        "hits span the chordal band: worst {worst_rel}"
    );
}

#[test]
fn gaussian_noise_sigma_within_5_percent_on_100k_pixels() {
    let scene = Scene::single(&rectangle(-5.0, 5.0, -5.0, 5.0, 1.0)).unwrap();
    let sensor = ortho(320, 0.01);
    let sigma = 1e-3;
    let noise = NoiseModel {
        gaussian_sigma_m: sigma,
        seed: 42,
        ..Default::default()
    };
    let scan = scene.scan(&sensor, &Isometry3::identity(), &noise).unwrap();
    let dz: Vec<f64> = scan.image.points.iter().map(|p| p.z - 1.0).collect();
    assert_eq!(dz.len(), 102_400);
    let s = std_dev(&dz);
    assert!(
        (s / sigma - 1.0).abs() < 0.05,
        "measured sigma {s} vs {sigma}"
    );
    let mean = dz.iter().sum::<f64>() / dz.len() as f64;
    assert!(
        mean.abs() < 5.0 * sigma / (dz.len() as f64).sqrt(),
        "bias {mean}"
    );
    // Depth-proportional (Kinect-like) noise at z = 2 through a pinhole: sigma_z = b z^2.
    let scene = Scene::single(&rectangle(-50.0, 50.0, -50.0, 50.0, 2.0)).unwrap();
    let noise = NoiseModel {
        depth_proportional: Some(DepthProportionalNoise::KINECT_V1),
        seed: 1,
        ..Default::default()
    };
    let sensor = SimSensor::Pinhole {
        intrinsics: PinholeIntrinsics::PRIMESENSE,
        width: 320,
        height: 320,
    };
    let scan = scene.scan(&sensor, &Isometry3::identity(), &noise).unwrap();
    let dz: Vec<f64> = scan.image.points.iter().map(|p| p.z - 2.0).collect();
    let want = 1.425e-3 * 4.0;
    let s = std_dev(&dz);
    assert!(
        (s / want - 1.0).abs() < 0.05,
        "Kinect-like sigma_z {s} vs {want}"
    );
}

#[test]
fn quantisation_rounds_depth_to_the_step() {
    let q = 2e-3;
    let n = Vector3::new(0.2, 0.1, 1.0).normalize();
    let c = Point3::new(0.0, 0.0, 1.0);
    let (u, v) = (
        n.cross(&Vector3::x()).normalize(),
        n.cross(&Vector3::y()).normalize(),
    );
    let plane = TriangleMesh::try_new(
        vec![
            c + (u + v) * 9.0,
            c + (u - v) * 9.0,
            c + (-u - v) * 9.0,
            c + (-u + v) * 9.0,
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    let scene = Scene::single(&plane).unwrap();
    let noise = NoiseModel {
        quantisation_m: q,
        ..Default::default()
    };
    for sensor in [pinhole(80, 60), ortho(100, 0.01)] {
        let scan = scene.scan(&sensor, &Isometry3::identity(), &noise).unwrap();
        let mut levels = std::collections::BTreeSet::new();
        for (i, p) in scan.image.points.iter().enumerate() {
            let k = p.z / q;
            assert!(
                (k - k.round()).abs() < 1e-6,
                "pixel {i}: z {} not a multiple of {q}",
                p.z
            );
            let (_, d) = sensor.ray(i / sensor.size().0, i % sensor.size().0);
            let z_true = scan.true_range[i] * d.z;
            assert!(
                (p.z - z_true).abs() <= q / 2.0 + 1e-12,
                "rounded by more than half a step"
            );
            levels.insert(k.round() as i64);
        }
        assert!(
            levels.len() > 10,
            "a tilted plane spans many steps: {}",
            levels.len()
        );
    }
}

#[test]
fn grazing_dropout_rate_rises_with_incidence_angle() {
    let g = GrazingDropout {
        start_angle_rad: 60f64.to_radians(),
        full_angle_rad: 80f64.to_radians(),
    };
    let noise = NoiseModel {
        grazing_dropout: Some(g),
        seed: 9,
        ..Default::default()
    };
    let sensor = ortho(100, 0.01);
    let mut last = -1.0;
    for deg in [30.0f64, 62.0, 65.0, 70.0, 75.0, 79.0, 85.0] {
        // A plane whose normal makes `deg` with the +z viewing rays.
        let a = deg.to_radians();
        let n = Vector3::new(a.sin(), 0.0, -a.cos());
        let e1 = Vector3::y();
        let e2 = n.cross(&e1).normalize();
        let c = Point3::new(0.0, 0.0, 20.0);
        let plane = TriangleMesh::try_new(
            vec![
                c + (e1 + e2) * 50.0,
                c + (e1 - e2) * 50.0,
                c + (-e1 - e2) * 50.0,
                c + (-e1 + e2) * 50.0,
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap();
        let scan = Scene::single(&plane)
            .unwrap()
            .scan(&sensor, &Isometry3::identity(), &noise)
            .unwrap();
        let counts = scan.status_counts();
        assert_eq!(counts[PixelStatus::NoHit as usize], 0);
        let rate = counts[PixelStatus::GrazingDropout as usize] as f64 / 10_000.0;
        let want = ((deg - 60.0) / 20.0).clamp(0.0, 1.0);
        // Binomial standard error on 10^4 pixels is at most 0.005; allow 4 of them.
        assert!(
            (rate - want).abs() <= 0.02,
            "{deg} deg: dropout rate {rate} vs {want}"
        );
        assert!(rate >= last, "rate must not fall with the angle");
        last = rate;
        assert_eq!(
            scan.image.valid_count() + counts[PixelStatus::GrazingDropout as usize],
            10_000
        );
    }
}

#[test]
fn mixed_pixels_appear_only_at_depth_edges() {
    // A near square (z = 1) in front of a far wall (z = 1.5).
    let mut scene = Scene::new();
    scene
        .add_part(
            &rectangle(-0.2, 0.2, -0.2, 0.2, 1.0),
            Isometry3::identity(),
            1,
        )
        .unwrap();
    scene
        .add_part(
            &rectangle(-9.0, 9.0, -9.0, 9.0, 1.5),
            Isometry3::identity(),
            2,
        )
        .unwrap();
    let sensor = ortho(101, 0.01);
    let m = MixedPixels {
        probability: 0.5,
        edge_threshold_m: 0.1,
    };
    let noise = NoiseModel {
        mixed_pixels: Some(m),
        seed: 5,
        ..Default::default()
    };
    let clean = scene
        .scan(&sensor, &Isometry3::identity(), &NoiseModel::default())
        .unwrap();
    let scan = scene.scan(&sensor, &Isometry3::identity(), &noise).unwrap();
    let (w, h) = (101usize, 101usize);
    let z = clean.image.depth_map();
    let is_edge = |i: usize| {
        let (r, c) = (i / w, i % w);
        let mut nb = vec![];
        if r > 0 {
            nb.push(i - w)
        }
        if r + 1 < h {
            nb.push(i + w)
        }
        if c > 0 {
            nb.push(i - 1)
        }
        if c + 1 < w {
            nb.push(i + 1)
        }
        nb.into_iter().any(|j| (z[j] - z[i]).abs() > 0.1)
    };
    let mut edges = 0;
    let mut mixed = 0;
    for i in 0..w * h {
        let changed = (scan.image.points[i].z - z[i]).abs() > 1e-12;
        assert_eq!(changed, scan.status[i] == PixelStatus::Mixed, "pixel {i}");
        if is_edge(i) {
            edges += 1;
        } else {
            assert!(!changed, "pixel {i} away from an edge was mixed");
        }
        if changed {
            mixed += 1;
            let zz = scan.image.points[i].z;
            assert!(
                zz > 1.0 && zz < 1.5,
                "a mixed depth {zz} lies between the two surfaces"
            );
        }
    }
    assert!(edges > 150, "the square's outline has {edges} edge pixels");
    // Binomial(edges, 0.5): within 4 standard deviations.
    let sd = (edges as f64 * 0.25).sqrt();
    assert!(
        (mixed as f64 - 0.5 * edges as f64).abs() < 4.0 * sd,
        "{mixed} mixed of {edges} edge pixels at probability 0.5"
    );
}

/// Floor z = 1 and a block over `y < 0.1` with its top at z = 0.8 (sensor frame).
fn step_scene() -> Scene {
    let mut s = Scene::new();
    s.add_part(
        &rectangle(-2.0, 2.0, -2.0, 2.0, 1.0),
        Isometry3::identity(),
        1,
    )
    .unwrap();
    s.add_part(
        &box_mesh(Point3::new(-2.0, -2.0, 0.8), Point3::new(2.0, 0.1, 1.0)),
        Isometry3::identity(),
        2,
    )
    .unwrap();
    s
}

fn floor_points(scan: &SimScan) -> Vec<(usize, Point3<f64>)> {
    (0..scan.status.len())
        .filter(|&i| scan.part[i] == 1)
        .map(|i| {
            let (o, d) = (Point3::origin(), scan_dir(scan, i));
            (i, o + d * scan.true_range[i].max(0.0))
        })
        .collect()
}

fn scan_dir(scan: &SimScan, i: usize) -> Vector3<f64> {
    let t = TriangulationSensor {
        baseline_m: 0.2,
        ..Default::default()
    };
    SimSensor::Triangulation(t)
        .ray(i / scan.image.width, i % scan.image.width)
        .1
}

#[test]
fn triangulation_shows_laser_and_camera_shadows_at_a_step() {
    let scene = step_scene();
    // Camera on the far side of the edge (+y): the laser cannot light the floor band
    // y in [0.1, 0.125) (behind the block's top edge as seen from the laser at y = 0), which
    // the camera does see; no point may be measured there.
    let t = TriangulationSensor {
        baseline_m: 0.2,
        ..Default::default()
    };
    let scan = scene
        .scan(
            &SimSensor::Triangulation(t),
            &Isometry3::identity(),
            &NoiseModel::default(),
        )
        .unwrap();
    let measured_y: Vec<f64> = (0..scan.status.len())
        .filter(|&i| scan.image.valid[i] && (scan.image.points[i].z - 1.0).abs() < 1e-9)
        .map(|i| scan.image.points[i].y)
        .collect();
    assert!(
        measured_y
            .iter()
            .all(|&y| !(0.1..0.125 - 1e-9).contains(&y)),
        "laser-shadowed floor measured"
    );
    assert!(
        measured_y.iter().any(|&y| (0.125..0.135).contains(&y)),
        "floor right after the shadow is lit"
    );
    // ... and a plain camera at the triangulation camera's position does see that band.
    let cam = Isometry3::translation(0.0, 0.2, 0.0);
    let view = scene
        .scan(&pinhole(80, 60), &cam, &NoiseModel::default())
        .unwrap();
    let band = (0..view.status.len())
        .filter(|&i| view.image.valid[i] && view.part[i] == 1)
        .map(|i| cam * view.image.points[i])
        .filter(|p| (0.1..0.125).contains(&p.y))
        .count();
    assert!(
        band > 0,
        "the camera sees the laser-shadow band ({band} pixels)"
    );
    assert_eq!(
        scan.status_counts()[PixelStatus::CameraShadow as usize],
        0,
        "no camera shadow this way round"
    );

    // Camera on the near side (-y): the block hides the lit floor y in [0.125, 0.175)
    // from the camera: those pixels are camera shadows, beyond 0.175 they are measured.
    let t = TriangulationSensor {
        baseline_m: -0.2,
        ..Default::default()
    };
    let scan = scene
        .scan(
            &SimSensor::Triangulation(t),
            &Isometry3::identity(),
            &NoiseModel::default(),
        )
        .unwrap();
    let mut shadowed = 0;
    for (i, p) in floor_points(&scan) {
        if p.y > 0.125 + 1e-6 && p.y < 0.175 - 1e-6 {
            assert_eq!(
                scan.status[i],
                PixelStatus::CameraShadow,
                "floor at y = {}",
                p.y
            );
            assert!(!scan.image.valid[i] && scan.image.points[i].x.is_nan());
            shadowed += 1;
        } else if p.y > 0.175 + 1e-6 {
            assert_eq!(
                scan.status[i],
                PixelStatus::Measured,
                "floor at y = {}",
                p.y
            );
        }
    }
    assert!(shadowed > 100, "{shadowed} camera-shadow pixels");
}

fn bits(scan: &SimScan) -> Vec<u64> {
    scan.image
        .points
        .iter()
        .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .chain(scan.status.iter().map(|&s| s as u64))
        .collect()
}

#[test]
fn noisy_scans_are_seeded_and_independent_of_thread_count() {
    let mut scene = Scene::new();
    scene
        .add_part(&icosphere(0.3, 4), Isometry3::translation(0.0, 0.0, 1.2), 1)
        .unwrap();
    scene
        .add_part(
            &rectangle(-3.0, 3.0, -3.0, 3.0, 1.6),
            Isometry3::identity(),
            2,
        )
        .unwrap();
    let sensor = pinhole(80, 60);
    let noise = NoiseModel {
        quantisation_m: 1e-4,
        ..NoiseModel::perceptron_like(77)
    };
    let run = |threads: usize, noise: NoiseModel| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| scene.scan(&sensor, &Isometry3::identity(), &noise).unwrap())
    };
    let one = run(1, noise);
    let two = run(2, noise);
    let four = run(4, noise);
    assert_eq!(bits(&one), bits(&two), "1 vs 2 threads");
    assert_eq!(bits(&one), bits(&four), "1 vs 4 threads");
    let counts = one.status_counts();
    assert!(
        counts[PixelStatus::Mixed as usize] > 0,
        "the sphere outline mixes: {counts:?}"
    );
    assert!(
        counts[PixelStatus::GrazingDropout as usize] > 0,
        "the sphere rim drops: {counts:?}"
    );
    let other = run(2, NoiseModel { seed: 78, ..noise });
    assert_ne!(bits(&one), bits(&other), "another seed gives another image");
}

#[test]
fn invalid_sensors_and_noise_are_typed_errors() {
    let scene = Scene::single(&rectangle(-1.0, 1.0, -1.0, 1.0, 1.0)).unwrap();
    let id = Isometry3::identity();
    let bad_sensors = [
        pinhole(0, 10),
        SimSensor::Pinhole {
            intrinsics: PinholeIntrinsics { fx: f64::NAN, ..K },
            width: 4,
            height: 4,
        },
        SimSensor::Orthographic {
            x0: 0.0,
            y0: 0.0,
            dx: 0.0,
            dy: 1.0,
            width: 4,
            height: 4,
        },
        SimSensor::Triangulation(TriangulationSensor {
            baseline_m: 0.0,
            ..Default::default()
        }),
        SimSensor::Triangulation(TriangulationSensor {
            fan_half_angle_rad: 2.0,
            ..Default::default()
        }),
    ];
    for s in bad_sensors {
        assert!(
            scene.scan(&s, &id, &NoiseModel::default()).is_err(),
            "{s:?}"
        );
    }
    let bad_noise = [
        NoiseModel {
            gaussian_sigma_m: -1.0,
            ..Default::default()
        },
        NoiseModel {
            quantisation_m: f64::NAN,
            ..Default::default()
        },
        NoiseModel {
            grazing_dropout: Some(GrazingDropout {
                start_angle_rad: 1.0,
                full_angle_rad: 0.5,
            }),
            ..Default::default()
        },
        NoiseModel {
            mixed_pixels: Some(MixedPixels {
                probability: 1.5,
                edge_threshold_m: 0.1,
            }),
            ..Default::default()
        },
    ];
    for n in bad_noise {
        assert!(scene.scan(&pinhole(4, 4), &id, &n).is_err(), "{n:?}");
    }
    let nan_pose = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(scene
        .scan(&pinhole(4, 4), &nan_pose, &NoiseModel::default())
        .is_err());
}
