//! Multi-part scenes: occlusion between parts, the combined label encoding, per-pixel truth
//! consistent with the posed meshes, and random cluttered scenes on a table.
#![allow(clippy::unwrap_used)]

use marr_geom::{Isometry3, PinholeIntrinsics, Point3, Vector3};
use marr_sim::scene::primitives::{box_mesh, icosphere};
use marr_sim::scene::{random_cluttered_scene, Scene};
use marr_sim::sensor::{NoiseModel, SimSensor};

const VGA: SimSensor = SimSensor::Pinhole {
    intrinsics: PinholeIntrinsics {
        fx: 120.0,
        fy: 120.0,
        cx: 79.5,
        cy: 59.5,
    },
    width: 160,
    height: 120,
};

#[test]
fn nearer_part_occludes_and_labels_encode_part_and_surface() {
    let cube = box_mesh(Point3::new(-0.1, -0.1, -0.1), Point3::new(0.1, 0.1, 0.1));
    let mut scene = Scene::new();
    // Part 7 in front (z = 1), part 2 behind it (z = 1.5) and offset so both show.
    let front = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.3, 0.0));
    let back = Isometry3::new(Vector3::new(0.12, 0.0, 1.5), Vector3::zeros());
    scene.add_part(&cube, front, 7).unwrap();
    scene.add_part(&cube, back, 2).unwrap();
    assert!(scene.add_part(&cube, back, 2).is_err(), "repeated id");
    assert!(scene.add_part(&cube, back, 0).is_err(), "id 0 is reserved");
    let scan = scene
        .scan(&VGA, &Isometry3::identity(), &NoiseModel::default())
        .unwrap();
    assert_eq!(scan.label_stride, 1000);
    assert_eq!(scan.part_poses.len(), 2);
    assert_eq!(scan.part_poses[0].world_from_part, front);
    let labels = scan.image.labels.as_ref().unwrap();
    let mut seen = [0usize; 8];
    for i in 0..labels.len() {
        if !scan.image.valid[i] {
            assert_eq!(labels[i], 0);
            continue;
        }
        let part = scan.part[i];
        seen[part as usize] += 1;
        let side = cube.face_labels.as_ref().unwrap()[scan.face[i] as usize];
        assert_eq!(labels[i], part * 1000 + side, "pixel {i}");
        assert_eq!(scan.surface[i], side);
        // The measured point lies on the named face of the posed part.
        let pose = if part == 7 { front } else { back };
        let p_part = pose.inverse() * scan.image.points[i];
        let [a, b, c] = cube.triangle(scan.face[i] as usize);
        let n = (b - a).cross(&(c - a)).normalize();
        assert!(n.dot(&(p_part - a)).abs() < 1e-9, "pixel {i} off its face");
        // The back part is never seen through the front one: the ray toward the back hit
        // must not cross the front cube.
        if part == 2 {
            let d = scan.image.points[i].coords.normalize();
            let mut front_only = Scene::new();
            front_only.add_part(&cube, front, 7).unwrap();
            assert!(
                !front_only.occluded(&Point3::origin(), &d, scan.true_range[i]),
                "pixel {i}: part 2 seen through part 7"
            );
        }
    }
    assert!(
        seen[7] > 200 && seen[2] > 50,
        "both parts visible: {seen:?}"
    );
    // Part 2 is partly hidden: alone it covers more pixels.
    let mut alone = Scene::new();
    alone.add_part(&cube, back, 2).unwrap();
    let solo = alone
        .scan(&VGA, &Isometry3::identity(), &NoiseModel::default())
        .unwrap();
    assert!(
        solo.image.valid_count() > seen[2] + 50,
        "occlusion removed part-2 pixels"
    );
}

#[test]
fn cluttered_scene_is_seeded_non_overlapping_and_resting_on_the_table() {
    let parts = vec![
        box_mesh(
            Point3::new(-0.05, -0.03, -0.02),
            Point3::new(0.05, 0.03, 0.02),
        ),
        icosphere(0.04, 2),
    ];
    let a = random_cluttered_scene(&parts, 6, 123).unwrap();
    let b = random_cluttered_scene(&parts, 6, 123).unwrap();
    let c = random_cluttered_scene(&parts, 6, 124).unwrap();
    assert_eq!(a.placed, b.placed, "same seed, same scene");
    assert_ne!(a.placed, c.placed, "another seed, another scene");
    assert_eq!(a.placed.len(), 6);
    assert_eq!(a.table_part_id, Some(7));
    let mut discs = vec![];
    for p in &a.placed {
        let mesh = &parts[p.model_index];
        let world: Vec<Point3<f64>> = mesh
            .vertices
            .iter()
            .map(|v| p.world_from_part * v)
            .collect();
        let min_z = world.iter().map(|v| v.z).fold(f64::INFINITY, f64::min);
        assert!(
            min_z.abs() < 1e-12,
            "part {} rests on the table: min z {min_z}",
            p.part_id
        );
        let (lo, hi) = world.iter().fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), v| {
                (
                    [lo[0].min(v.x), lo[1].min(v.y)],
                    [hi[0].max(v.x), hi[1].max(v.y)],
                )
            },
        );
        let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
        let r = 0.5 * (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
        discs.push((centre, r));
    }
    for i in 0..discs.len() {
        for j in 0..i {
            let ((ci, ri), (cj, rj)) = (discs[i], discs[j]);
            let d = (ci[0] - cj[0]).hypot(ci[1] - cj[1]);
            assert!(d >= ri + rj, "parts {i} and {j} overlap: {d} < {}", ri + rj);
        }
    }
    // A view from 60 degrees sees several parts and the table.
    let pose = a.view_from_elevation(60f64.to_radians());
    let scan = a.scene.scan(&VGA, &pose, &NoiseModel::default()).unwrap();
    let mut ids: Vec<u32> = scan.part.iter().copied().filter(|&p| p > 0).collect();
    ids.sort_unstable();
    ids.dedup();
    assert!(ids.contains(&7), "the table is seen");
    assert!(ids.len() >= 4, "several parts seen: {ids:?}");
    assert!(random_cluttered_scene(&[], 1, 0).is_err());
}
