//! Issue 4, "Geometric accuracy" (seed 003, Tables 1 and 2 and Figs. 13-15), measured over
//! several viewpoints at ABW-like noise (0.5 mm Gaussian along the rays, grazing dropouts
//! 60-80 degrees), `tau = 1 mm`, sensors sampling at 1 mm (the seed's X-Y sampling).
//! Targets: hole radii within 0.3 mm median, cylinder radii within 0.2 mm, plane angles
//! within 0.2 degrees. Run with `--nocapture` for the tables.
//!
//! Holes (`hole_radii_over_viewpoints`): the seed's Fig. 13 plate (15 holes of 7.5 mm on a
//! 40 mm grid, 10 mm thick) tilted 0/20/35/50 degrees about three in-plane axes
//! (orthographic) and one (pinhole, 1 mm pixels at 0.5 m). Measured median |radius error|
//! per view (mm), before -> after leaving out the wall-facing rim where the wall is not its
//! own surface (`fit_hole_along_rays`), same segmentation:
//! ```text
//! tilt  ortho az0      ortho az30     ortho az90     pinhole az30
//!  0    0.015          0.016          0.016          0.025 -> 0.033
//! 20    0.071 -> 0.065 0.093 -> 0.062 0.113 -> 0.041 0.120 -> 0.050
//! 35    0.074 -> 0.056 0.108 -> 0.090 0.149 -> 0.089 0.123 -> 0.099
//! 50    0.132 -> 0.129 0.121 -> 0.121 0.091 -> 0.091 0.069 -> 0.069
//! ```
//! Later (seeds at the noise scale, tau from patches, the rim retry of
//! `fit_hole_along_rays`) at 50 degrees: 0.094, 0.119, 0.074, 0.044, 15 of 15 holes in
//! every view (max single hole 0.75 mm).
//! (holes found 13-15 -> 14-15 of 15; at 20 degrees the centres sat 0.13-0.17 mm toward the
//! eye, now 0.03-0.05 mm.) Worst single hole 0.46 mm.
//!
//! Cylinders, planes and holes of the parts (`cylinder_radii_and_plane_angles_over_viewpoints`):
//! block-holes, stepped shaft, cylinder, block, L-bracket and the ABC plate (0.5 mm pixels)
//! from azimuths 30/150/270 at elevations 30/60 (orthographic, 1 mm), B-rep surfaces
//! matched to the ground-truth surface of >= 80 % of their pixels (>= 300 px). Medians of
//! |error|, "geometric" = the segmentation's plane / the unweighted refit of the same region,
//! "now" = the B-rep's refit along the rays (start of this work in brackets, other
//! segmentation): cylinder radius 0.068 -> 0.045 mm, max 0.31 mm, 20 of 20 specialised
//! [0.057 mm, 17 of 21]; plane-plane angle 0.059 (mean 0.59, max 8.8) -> 0.029 (mean 0.09,
//! max 0.67) degrees, planes >= 1000 px max 0.17 -> 0.11 degrees [0.043, max 1.5];
//! plane-axis 0.059 -> 0.036 degrees; hole radii (holes >= 2 mm, 25 holes) median 0.133 mm,
//! max 0.85 mm (block-holes' 30 mm deep holes seen at 60 degrees: -0.3 to -0.85 mm). The
//! worst plane pairs involve 6.5-8 mm edge strips (~400 px): fitted along the rays their
//! normals err 0.25-0.67 degrees, about the noise floor of 0.5 mm on a 4-8 px wide strip
//! (the segmentation's planes err 1.5-8.8 degrees there: the total-least-squares bias under
//! range noise and border pixels of the neighbouring face).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use marr_segment::brep::{build_brep, Brep, BrepParams};
use marr_segment::specialize::{specialise_surface, SpecialiseParams, Specialised};
use marr_segment::{segment_range_image, Partition, SegmentParams};
use marr_sim::analytic::look_at;
use marr_sim::parts::{by_name, BlockHolesParams, Hole, Resolution, SurfaceKind};
use marr_sim::scene::{Scene, SimScan};
use marr_sim::sensor::{NoiseModel, PixelStatus, SimSensor};
use nalgebra::{Isometry3, Point3, Vector3};
use std::collections::BTreeMap;

/// Scans `mesh` with `sensor` at `world_from_sensor`, segments and builds the B-rep.
fn scan_brep(
    mesh: &marr_geom::TriangleMesh,
    sensor: &SimSensor,
    world_from_sensor: &Isometry3<f64>,
    seed: u64,
) -> (SimScan, Partition, Brep) {
    let scene = Scene::single(mesh).unwrap();
    let scan = scene
        .scan(sensor, world_from_sensor, &NoiseModel::abw_like(seed))
        .unwrap();
    let seg = segment_range_image(&scan.image, &SegmentParams::with_tau(1e-3)).unwrap();
    let brep = build_brep(&scan.image, &seg.partition, &BrepParams::with_tau(1e-3)).unwrap();
    (scan, seg.partition, brep)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The seed's Fig. 13 test object: 15 holes of 7.5 mm radius on a 40 mm grid through a
/// 10 mm plate.
fn hole_plate() -> (marr_geom::TriangleMesh, Vec<[f64; 2]>, f64) {
    let mut holes = Vec::new();
    for iy in -1..=1 {
        for ix in -2..=2 {
            holes.push(Hole {
                center: [ix as f64 * 0.04, iy as f64 * 0.04],
                radius: 0.0075,
            });
        }
    }
    let centres = holes.iter().map(|h| h.center).collect();
    let height = 0.01;
    let part = BlockHolesParams {
        length: 0.22,
        width: 0.13,
        height,
        holes,
        resolution: Resolution::SegmentsPerCircle(360),
    }
    .build()
    .unwrap();
    (part.mesh, centres, height)
}

/// One row of the hole table.
struct HoleRow {
    tilt_deg: f64,
    found: usize,
    median_err_mm: f64,
    median_signed_mm: f64,
    max_err_mm: f64,
    median_centre_mm: f64,
    /// Signed centre offset toward the side the eye leans to (the near rim).
    median_centre_toward_eye_mm: f64,
}

/// The hole plate seen with its normal tilted by `tilt_deg` from the view direction (about
/// an axis turned 30 degrees from the plate's x axis, so that no row of holes lines up with
/// the pixel grid), 1 mm sensor sampling.
fn measure_holes(tilt_deg: f64, azimuth_deg: f64, pinhole: bool, seed: u64) -> HoleRow {
    let (mesh, centres, height) = hole_plate();
    let t = tilt_deg.to_radians();
    let az = azimuth_deg.to_radians();
    // Tilt axis in the plate; the eye leans away from the normal perpendicular to it.
    let lean = Vector3::new(-az.sin(), az.cos(), 0.0);
    let target = Point3::new(0.0, 0.0, height);
    let eye = target + (Vector3::z() * t.cos() + lean * t.sin()) * 0.5;
    let a = 7f64.to_radians();
    let up = Vector3::new(-a.sin(), a.cos(), 0.0);
    let up = if tilt_deg.abs() < 1e-9 {
        up
    } else {
        Vector3::z()
    };
    let world_from_sensor = look_at(&eye, &target, &up);
    let (w, h) = (250usize, 200usize);
    let sensor = if pinhole {
        // 1 mm pixels at the plate's centre, 0.5 m away; rays up to 14 degrees off axis.
        SimSensor::Pinhole {
            intrinsics: marr_geom::PinholeIntrinsics {
                fx: 500.0,
                fy: 500.0,
                cx: 0.5 * (w as f64 - 1.0) + 0.37,
                cy: 0.5 * (h as f64 - 1.0) + 0.21,
            },
            width: w,
            height: h,
        }
    } else {
        SimSensor::Orthographic {
            x0: -(w as f64) * 0.5e-3 + 0.37e-3,
            y0: -(h as f64) * 0.5e-3 + 0.21e-3,
            dx: 1e-3,
            dy: 1e-3,
            width: w,
            height: h,
        }
    };
    let (_, _, brep) = scan_brep(&mesh, &sensor, &world_from_sensor, seed);
    eprintln!(
        "tilt {tilt_deg} az {azimuth_deg}: {} holes, surfaces {:?}",
        brep.holes.len(),
        brep.surfaces
            .iter()
            .filter(|s| s.area_px > 100)
            .map(|s| (s.surface.kind(), s.area_px))
            .collect::<Vec<_>>()
    );
    let mut errs = Vec::new();
    let mut signed = Vec::new();
    let mut centre_errs = Vec::new();
    let mut lean_off = Vec::new();
    for hole in &brep.holes {
        let c = world_from_sensor * hole.center;
        let (best, d) = centres
            .iter()
            .map(|t| (t, ((c.x - t[0]).powi(2) + (c.y - t[1]).powi(2)).sqrt()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        if d > 3e-3 || (c.z - height).abs() > 3e-3 {
            continue;
        }
        errs.push((hole.radius - 0.0075).abs() * 1e3);
        signed.push((hole.radius - 0.0075) * 1e3);
        centre_errs.push(d * 1e3);
        lean_off.push(((c.x - best[0]) * lean.x + (c.y - best[1]) * lean.y) * 1e3);
    }
    let max = errs.iter().copied().fold(0.0, f64::max);
    HoleRow {
        tilt_deg,
        found: errs.len(),
        median_err_mm: median(&mut errs.clone()),
        median_signed_mm: median(&mut signed),
        max_err_mm: max,
        median_centre_mm: median(&mut centre_errs),
        median_centre_toward_eye_mm: median(&mut lean_off),
    }
}

/// Target (issue 4): median hole radius error within 0.3 mm; measured at every tilt.
#[test]
fn hole_radii_over_viewpoints() {
    let mut rows = Vec::new();
    for (k, &t) in [0.0, 20.0, 35.0, 50.0].iter().enumerate() {
        for (j, &az) in [1e-7, 30.0, 90.0].iter().enumerate() {
            rows.push((
                format!("ortho az {az:.0}"),
                measure_holes(t, az, false, 11 + (3 * k + j) as u64),
            ));
        }
        rows.push((
            "pinhole az 30".to_string(),
            measure_holes(t, 30.0, true, 31 + k as u64),
        ));
    }
    println!("view           tilt_deg holes_found median_|err|_mm median_signed_mm max_|err|_mm median_centre_mm toward_eye_mm");
    for (az, r) in &rows {
        println!(
            "{:<14} {:>8.0} {:>11} {:>15.3} {:>16.3} {:>12.3} {:>16.3} {:>12.3}",
            az,
            r.tilt_deg,
            r.found,
            r.median_err_mm,
            r.median_signed_mm,
            r.max_err_mm,
            r.median_centre_mm,
            r.median_centre_toward_eye_mm
        );
    }
    for (az, r) in &rows {
        // Measured 15 of 15 in every view. (The 50 deg orthographic view at azimuth 0 found
        // 13 while two rims bordering ~100 px wall regions fitted as a cone and a quadric
        // failed the runs test; `fit_hole_along_rays` now retries such a rim as a jump.)
        let need = 14;
        assert!(
            r.found >= need,
            "tilt {} {az}: {} of 15 holes modelled as circles (want >= {need}; measured 15)",
            r.tilt_deg,
            r.found
        );
        assert!(
            r.median_err_mm < 0.3,
            "tilt {} {az}: median hole radius error {:.3} mm (issue 4 target 0.3 mm)",
            r.tilt_deg,
            r.median_err_mm
        );
        assert!(
            r.median_centre_mm < 0.5,
            "tilt {} {az}: median hole centre error {:.3} mm (tolerance 0.5 mm)",
            r.tilt_deg,
            r.median_centre_mm
        );
    }
}

/// A part to measure: mesh with 1-based `face_labels` and the exact surface of each label
/// (`gt[label - 1]`, world frame = part frame).
struct GtPart {
    name: String,
    mesh: marr_geom::TriangleMesh,
    gt: Vec<Option<SurfaceKind>>,
    up: Vector3<f64>,
    /// Pixel spacing (metres).
    spacing: f64,
}

fn builtin(name: &str, resolution: Resolution) -> GtPart {
    let part = by_name(name)
        .unwrap()
        .with_resolution(resolution)
        .build()
        .unwrap();
    let mut gt = vec![None; part.surfaces.len()];
    for s in &part.surfaces {
        gt[s.label as usize - 1] = Some(s.kind);
    }
    GtPart {
        name: name.into(),
        mesh: part.mesh,
        gt,
        up: Vector3::z(),
        spacing: 1e-3,
    }
}

/// The ABC sample plate labelled by its YAML surfaces (`None` = data missing, loud skip).
fn abc_gt_part() -> Option<GtPart> {
    use marr_io::{abc, Geometry, LengthUnit, ReadOptions};
    use marr_sim::cad_labels::{label_mesh_by_surfaces, surfaces_from_abc, LabelGeometry};
    const ABC: &str = "abc-sample/00000050_80d90bfdd2e74e709956122a";
    let stl = marr_testkit::data_path(&format!("{ABC}_trimesh_000.stl"))?;
    let yml = marr_testkit::data_path(&format!("{ABC}_features_000.yml"))?;
    let doc = marr_io::read_path(
        &stl,
        &ReadOptions {
            unit: Some(LengthUnit::Metre),
            ..Default::default()
        },
    )
    .unwrap();
    let Geometry::Mesh(mut mesh) = doc.geometry else {
        panic!("ABC STL is not a mesh");
    };
    let features = abc::read_features_path(&yml).unwrap();
    let surfaces = surfaces_from_abc(&features);
    let r = label_mesh_by_surfaces(&mesh, &surfaces, &Default::default()).unwrap();
    mesh.face_labels = Some(r.labels);
    let gt = surfaces
        .iter()
        .map(|s| match &s.geometry {
            LabelGeometry::Analytic(k) => Some(*k),
            _ => None,
        })
        .collect();
    Some(GtPart {
        name: "abc-00000050".into(),
        mesh,
        gt,
        up: Vector3::y(),
        // A 65 x 118 mm plate whose cylinders have radii of 0.9-5 mm: 0.5 mm pixels.
        spacing: 0.5e-3,
    })
}

/// An orthographic view of `part` from azimuth / elevation (degrees, about `part.up`),
/// `part.spacing` pixels, the image fitted to the projected bounding box (at most 260 px a
/// side).
fn view_of(part: &GtPart, azimuth_deg: f64, elevation_deg: f64) -> (Isometry3<f64>, SimSensor) {
    let bb = part.mesh.bounding_box().unwrap();
    let c = bb.center();
    let up = part.up.normalize();
    let e1 = if up.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (e1 - up * up.dot(&e1)).normalize();
    let e2 = up.cross(&e1);
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    let dir = up * el.sin() + (e1 * az.cos() + e2 * az.sin()) * el.cos();
    let eye = c + dir * (0.5 * bb.diagonal() + 0.5);
    // An up vector never parallel to the view direction.
    let up_hint = if el.sin().abs() > 0.99 { e2 } else { up };
    let pose = look_at(&eye, &c, &up_hint);
    let (ex, ey) = (pose.rotation * Vector3::x(), pose.rotation * Vector3::y());
    let (mut xr, mut yr) = ((f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
    for k in 0..8 {
        let p = Point3::new(
            if k & 1 == 0 { bb.min.x } else { bb.max.x },
            if k & 2 == 0 { bb.min.y } else { bb.max.y },
            if k & 4 == 0 { bb.min.z } else { bb.max.z },
        );
        let (x, y) = ((p - eye).dot(&ex), (p - eye).dot(&ey));
        xr = (xr.0.min(x), xr.1.max(x));
        yr = (yr.0.min(y), yr.1.max(y));
    }
    let s = part.spacing;
    let wn = (((xr.1 - xr.0) / s).ceil() as usize + 6).min(260);
    let hn = (((yr.1 - yr.0) / s).ceil() as usize + 6).min(260);
    let sensor = SimSensor::Orthographic {
        x0: 0.5 * (xr.0 + xr.1) - 0.5 * (wn as f64 - 1.0) * s + 0.31e-3,
        y0: 0.5 * (yr.0 + yr.1) - 0.5 * (hn as f64 - 1.0) * s + 0.17e-3,
        dx: s,
        dy: s,
        width: wn,
        height: hn,
    };
    (pose, sensor)
}

/// A B-rep surface matched to a ground-truth surface.
struct Matched {
    /// The same region specialised with geometric residuals (the fit before rays).
    geometric: Option<Specialised>,
    gt: SurfaceKind,
    label: u32,
    got: Specialised,
    class: String,
    px: usize,
}

/// Matches every B-rep surface of at least `min_px` pixels to the ground-truth label of at
/// least 80 % of its measured pixels (the largest such surface per label); ground truth in
/// the sensor frame.
fn match_surfaces(
    part: &GtPart,
    scan: &SimScan,
    partition: &Partition,
    brep: &Brep,
    min_px: usize,
) -> Vec<Matched> {
    let sensor_from_world = scan.world_from_sensor.inverse();
    let mut best: BTreeMap<u32, Matched> = BTreeMap::new();
    for s in &brep.surfaces {
        let Some(region) = partition.regions.get(s.id) else {
            continue;
        };
        if region.pixels.len() < min_px {
            continue;
        }
        let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
        for &i in &region.pixels {
            let g = scan.surface[i as usize];
            if g != u32::MAX && scan.status[i as usize] == PixelStatus::Measured {
                *counts.entry(g).or_default() += 1;
            }
        }
        let Some((&g, &n)) = counts.iter().max_by_key(|(_, n)| **n) else {
            continue;
        };
        if (n as f64) < 0.8 * region.pixels.len() as f64 {
            continue;
        }
        let Some(Some(kind)) = part.gt.get((g as usize).wrapping_sub(1)) else {
            continue;
        };
        if best.get(&g).is_some_and(|m| m.px >= n) {
            continue;
        }
        let pts: Vec<Point3<f64>> = region
            .pixels
            .iter()
            .filter(|&&i| scan.image.valid[i as usize])
            .map(|&i| scan.image.points[i as usize])
            .collect();
        let geometric = specialise_surface(&region.surface, &pts, &SpecialiseParams::default())
            .ok()
            .filter(|x| x.accepted)
            .map(|x| x.surface);
        best.insert(
            g,
            Matched {
                geometric,
                gt: kind.transformed(&sensor_from_world),
                label: g,
                got: s.surface.clone(),
                class: format!(
                    "{:?}, {:.0}% own",
                    s.class,
                    100.0 * n as f64 / region.pixels.len() as f64
                ),
                px: n,
            },
        );
    }
    best.into_values().collect()
}

/// Acute angle between two lines (degrees).
fn line_angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b).abs() / (a.norm() * b.norm()))
        .min(1.0)
        .acos()
        .to_degrees()
}

/// One measurement: truth, the B-rep's value, and the value of the geometric refit of the
/// same region (without the sensor rays; NaN when not specialised).
#[derive(Clone, Debug)]
struct Meas {
    what: String,
    truth: f64,
    got: f64,
    geometric: f64,
    px: usize,
}

fn plane_n(k: &SurfaceKind) -> Option<Vector3<f64>> {
    match k {
        SurfaceKind::Plane { normal, .. } => Some(normal.into_inner()),
        _ => None,
    }
}

fn got_n(s: Option<&Specialised>) -> Option<Vector3<f64>> {
    match s {
        Some(Specialised::Plane { normal, .. }) => Some(normal.into_inner()),
        _ => None,
    }
}

fn got_cyl(s: Option<&Specialised>) -> Option<(f64, Vector3<f64>)> {
    match s {
        Some(Specialised::Cylinder { radius, axis, .. }) => Some((*radius, axis.into_inner())),
        _ => None,
    }
}

/// Per-view accuracy figures.
#[derive(Default)]
struct ViewAccuracy {
    /// Cylinder radii (metres).
    radii: Vec<Meas>,
    /// Acute angles between plane normals (degrees), with the smaller plane's pixels.
    plane_pairs: Vec<Meas>,
    /// Acute angles between a plane normal and a cylinder axis (degrees).
    plane_axis: Vec<Meas>,
    /// Hole radii (metres) against the ground-truth cylinder whose axis passes within 2 mm
    /// of the hole's centre along its normal (`geometric` unused: NaN).
    holes: Vec<Meas>,
}

fn measure_view(part: &GtPart, az: f64, el: f64, seed: u64, min_px: usize) -> ViewAccuracy {
    let (pose, sensor) = view_of(part, az, el);
    let (scan, partition, brep) = scan_brep(&part.mesh, &sensor, &pose, seed);
    let m = match_surfaces(part, &scan, &partition, &brep, min_px);
    let mut out = ViewAccuracy::default();
    let nan = f64::NAN;
    let sensor_from_world = scan.world_from_sensor.inverse();
    for h in &brep.holes {
        let best = part
            .gt
            .iter()
            .enumerate()
            .filter_map(
                |(k, g)| match g.map(|g| g.transformed(&sensor_from_world)) {
                    Some(SurfaceKind::Cylinder {
                        axis_point,
                        axis,
                        radius,
                        // Holes below the detector's smallest radius (2 mm) would be measured only
                        // when overestimated: left out.
                    }) if axis.dot(&h.normal).abs() > 0.98
                        && radius >= BrepParams::default().hole_min_radius_m =>
                    {
                        let v = h.center - axis_point;
                        let off = (v - axis.into_inner() * v.dot(&axis)).norm();
                        (off < 2e-3).then_some((k + 1, radius, off))
                    }
                    _ => None,
                },
            )
            .min_by(|a, b| a.2.total_cmp(&b.2));
        if let Some((label, radius, _)) = best {
            out.holes.push(Meas {
                what: format!("hole at cylinder {label}"),
                truth: radius,
                got: h.radius,
                geometric: nan,
                px: h.points,
            });
        }
    }
    for x in &m {
        if let SurfaceKind::Cylinder { radius, .. } = &x.gt {
            out.radii.push(Meas {
                what: format!("cylinder {} ({})", x.label, x.class),
                truth: *radius,
                got: got_cyl(Some(&x.got)).map_or(nan, |c| c.0),
                geometric: got_cyl(x.geometric.as_ref()).map_or(nan, |c| c.0),
                px: x.px,
            });
        }
    }
    for i in 0..m.len() {
        for j in 0..m.len() {
            if i == j {
                continue;
            }
            let (a, b) = (&m[i], &m[j]);
            if let (Some(na), Some(nb)) = (plane_n(&a.gt), plane_n(&b.gt)) {
                if i < j {
                    let f = |x: Option<Vector3<f64>>, y: Option<Vector3<f64>>| match (x, y) {
                        (Some(x), Some(y)) => line_angle_deg(&x, &y),
                        _ => nan,
                    };
                    out.plane_pairs.push(Meas {
                        what: format!("planes {}-{}", a.label, b.label),
                        truth: line_angle_deg(&na, &nb),
                        got: f(got_n(Some(&a.got)), got_n(Some(&b.got))),
                        geometric: f(got_n(a.geometric.as_ref()), got_n(b.geometric.as_ref())),
                        px: a.px.min(b.px),
                    });
                }
            }
            if let (Some(na), SurfaceKind::Cylinder { axis, .. }) = (plane_n(&a.gt), &b.gt) {
                let f = |x: Option<Vector3<f64>>, y: Option<(f64, Vector3<f64>)>| match (x, y) {
                    (Some(x), Some((_, y))) => line_angle_deg(&x, &y),
                    _ => nan,
                };
                out.plane_axis.push(Meas {
                    what: format!("plane {} - axis {}", a.label, b.label),
                    truth: line_angle_deg(&na, axis),
                    got: f(got_n(Some(&a.got)), got_cyl(Some(&b.got))),
                    geometric: f(got_n(a.geometric.as_ref()), got_cyl(b.geometric.as_ref())),
                    px: a.px.min(b.px),
                });
            }
        }
    }
    out
}

const VIEWS: [(f64, f64); 6] = [
    (30.0, 30.0),
    (150.0, 30.0),
    (270.0, 30.0),
    (30.0, 60.0),
    (150.0, 60.0),
    (270.0, 60.0),
];

/// Errors (`got - truth`, scaled) of the finite entries; `(n, median |e|, mean |e|, max |e|)`.
fn stats(v: &[f64]) -> (usize, f64, f64, f64) {
    let mut a: Vec<f64> = v
        .iter()
        .filter(|x| x.is_finite())
        .map(|x| x.abs())
        .collect();
    let n = a.len();
    let mean = a.iter().sum::<f64>() / n.max(1) as f64;
    let max = a.iter().copied().fold(0.0, f64::max);
    (n, median(&mut a), mean, max)
}

/// Every view of every part: `(part, az, el, measurement)` per kind.
fn survey(parts: &[GtPart], min_px: usize) -> [Vec<(String, Meas)>; 4] {
    let mut out: [Vec<(String, Meas)>; 4] = Default::default();
    for part in parts {
        for (k, &(az, el)) in VIEWS.iter().enumerate() {
            let v = measure_view(part, az, el, 100 + k as u64, min_px);
            let tag = format!("{} az{az:.0} el{el:.0}", part.name);
            out[0].extend(v.radii.into_iter().map(|m| (tag.clone(), m)));
            out[1].extend(v.plane_pairs.into_iter().map(|m| (tag.clone(), m)));
            out[2].extend(v.plane_axis.into_iter().map(|m| (tag.clone(), m)));
            out[3].extend(v.holes.into_iter().map(|m| (tag.clone(), m)));
        }
    }
    for (kind, rows, scale, unit) in [
        ("cylinder radius", &out[0], 1e3, "mm"),
        ("plane-plane angle", &out[1], 1.0, "deg"),
        ("plane-axis angle", &out[2], 1.0, "deg"),
        ("hole radius (px = rim points)", &out[3], 1e3, "mm"),
    ] {
        println!(
            "-- {kind} ({unit}): view, what, px, truth, geometric refit (err), along rays (err)"
        );
        for (tag, m) in rows {
            println!(
                "{tag:<28} {:<28} {:>5} {:>9.3} {:>9.3} ({:+.3}) {:>9.3} ({:+.3})",
                m.what,
                m.px,
                m.truth * scale,
                m.geometric * scale,
                (m.geometric - m.truth) * scale,
                m.got * scale,
                (m.got - m.truth) * scale
            );
        }
    }
    out
}

fn errs(rows: &[(String, Meas)], scale: f64, min_px: usize) -> (Vec<f64>, Vec<f64>, usize) {
    let sel: Vec<&Meas> = rows
        .iter()
        .map(|r| &r.1)
        .filter(|m| m.px >= min_px)
        .collect();
    let unspecialised = sel.iter().filter(|m| !m.got.is_finite()).count();
    (
        sel.iter()
            .map(|m| (m.geometric - m.truth) * scale)
            .collect(),
        sel.iter().map(|m| (m.got - m.truth) * scale).collect(),
        unspecialised,
    )
}

#[test]
fn cylinder_radii_and_plane_angles_over_viewpoints() {
    // The counts asserted below (15 holes, 16 cylinders, ...) were measured with the ABC
    // plate among the parts: without the shared data the whole test is skipped (the
    // built-in parts alone have 14 holes), loudly, and fails under MARR_REQUIRE_DATA=1.
    let Some(abc) = abc_gt_part() else {
        eprintln!(
            "SKIP: cylinder_radii_and_plane_angles_over_viewpoints needs the ABC plate of \
             the shared data"
        );
        return;
    };
    let fine = Resolution::ChordalTolerance(1e-5);
    let mut parts = vec![
        builtin("block-holes", fine),
        builtin("stepped-shaft", fine),
        builtin("cylinder", fine),
        builtin("block", fine),
        builtin("l-bracket", fine),
    ];
    parts.push(abc);
    let rows = survey(&parts, 300);
    println!(
        "measure                    n  median   mean    max   (geometric refit -> along rays)"
    );
    for (name, k, scale, min_px) in [
        ("cylinder |dr| mm", 0usize, 1e3, 300usize),
        ("plane-plane deg", 1, 1.0, 300),
        ("plane-plane deg, >=1000px", 1, 1.0, 1000),
        ("plane-axis deg", 2, 1.0, 300),
        ("hole |dr| mm", 3, 1e3, 0),
    ] {
        let (before, after, unspec) = errs(&rows[k], scale, min_px);
        let (nb, mb, ab, xb) = stats(&before);
        let (na, ma, aa, xa) = stats(&after);
        println!(
            "{name:<26} {nb:>3} {mb:>6.3} {ab:>6.3} {xb:>6.3} -> {na:>3} {ma:>6.3} {aa:>6.3} {xa:>6.3}  ({unspec} not specialised)"
        );
    }
    // Issue 4 targets: cylinder radii within 0.2 mm, plane angles within 0.2 degrees.
    let (_, radii, unspec) = errs(&rows[0], 1e3, 300);
    let (n, med, _, _) = stats(&radii);
    assert!(
        n >= 16 && unspec <= 2,
        "{n} specialised cylinders, {unspec} of the matched not specialised (measured 20 and 0)"
    );
    assert!(
        med < 0.2,
        "median cylinder radius error {med:.3} mm over {n} (target 0.2 mm)"
    );
    let (_, pp, _) = errs(&rows[1], 1.0, 300);
    let (n, med, _, _) = stats(&pp);
    assert!(n >= 20, "{n} plane pairs");
    assert!(
        med < 0.2,
        "median plane-plane angle error {med:.3} deg over {n} (target 0.2)"
    );
    // The seed's Table 2 compares the largest planes: every such pair within the target.
    let (_, pp, _) = errs(&rows[1], 1.0, 1000);
    let (n, _, _, max) = stats(&pp);
    assert!(
        n >= 10 && max < 0.2,
        "largest plane error {max:.3} deg over {n} pairs of planes >= 1000 px (target 0.2)"
    );
    let (_, hr, _) = errs(&rows[3], 1e3, 0);
    let (n, med, _, _) = stats(&hr);
    assert!(
        n >= 15 && med < 0.3,
        "median hole radius error {med:.3} mm over {n} holes of the parts (target 0.3 mm)"
    );
    let (_, pa, _) = errs(&rows[2], 1.0, 300);
    let (n, med, _, _) = stats(&pa);
    assert!(
        n >= 4 && med < 0.2,
        "median plane-axis angle error {med:.3} deg over {n} (target 0.2)"
    );
}
