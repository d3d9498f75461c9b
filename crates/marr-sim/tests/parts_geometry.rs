//! Built-in parts against their analytic geometry: watertightness, orientation, Euler
//! characteristic, vertices on the true surfaces, face normals, volumes and areas per label.

#![allow(clippy::unwrap_used)]

use marr_geom::{Isometry3, Point3, TriangleMesh, Vector3};
use marr_sim::parts::{
    by_name, library, names, Part, PartSpec, PocketShape, Resolution, SurfaceKind,
};
use std::collections::{HashMap, HashSet};
use std::f64::consts::PI;

fn build(name: &str) -> Part {
    by_name(name).unwrap().build().unwrap()
}

/// Signed volume (divergence theorem); positive for outward-oriented closed meshes.
fn signed_volume(m: &TriangleMesh) -> f64 {
    (0..m.faces.len())
        .map(|f| {
            let [a, b, c] = m.triangle(f);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum()
}

/// Mesh area by face label.
fn area_by_label(m: &TriangleMesh) -> HashMap<u32, f64> {
    let mut out = HashMap::new();
    let labels = m.face_labels.as_ref().unwrap();
    for f in 0..m.faces.len() {
        *out.entry(labels[f]).or_insert(0.0) += 0.5 * m.face_cross(f).norm();
    }
    out
}

/// Analytic volume and area by surface name of a part built from `spec`.
fn analytic(spec: &PartSpec) -> (f64, HashMap<String, f64>) {
    let mut a = HashMap::new();
    let mut put = |k: &str, v: f64| {
        a.insert(k.to_string(), v);
    };
    let vol = match spec {
        PartSpec::Block(p) => {
            let (l, w, h) = (p.length, p.width, p.height);
            for (k, v) in [
                ("bottom", l * w),
                ("top", l * w),
                ("side -y", l * h),
                ("side +y", l * h),
                ("side -x", w * h),
                ("side +x", w * h),
            ] {
                put(k, v);
            }
            l * w * h
        }
        PartSpec::BlockHoles(p) => {
            let (l, w, h) = (p.length, p.width, p.height);
            let disks: f64 = p.holes.iter().map(|h| PI * h.radius * h.radius).sum();
            for (k, v) in [
                ("bottom", l * w - disks),
                ("top", l * w - disks),
                ("side -y", l * h),
                ("side +y", l * h),
                ("side -x", w * h),
                ("side +x", w * h),
            ] {
                put(k, v);
            }
            for (i, hole) in p.holes.iter().enumerate() {
                put(&format!("hole {}", i + 1), 2.0 * PI * hole.radius * h);
            }
            (l * w - disks) * h
        }
        PartSpec::BlockPocket(p) => {
            let (l, w, h, d) = (p.length, p.width, p.height, p.depth);
            for (k, v) in [
                ("bottom", l * w),
                ("side -y", l * h),
                ("side +y", l * h),
                ("side -x", w * h),
                ("side +x", w * h),
            ] {
                put(k, v);
            }
            let opening = match p.pocket {
                PocketShape::Rectangular { length, width } => {
                    put("pocket wall -y", length * d);
                    put("pocket wall +y", length * d);
                    put("pocket wall -x", width * d);
                    put("pocket wall +x", width * d);
                    length * width
                }
                PocketShape::Circular { radius } => {
                    put("pocket wall", 2.0 * PI * radius * d);
                    PI * radius * radius
                }
            };
            put("top", l * w - opening);
            put("pocket floor", opening);
            l * w * h - opening * d
        }
        PartSpec::SteppedShaft(p) => {
            let c = p.chamfer;
            let n = p.steps.len();
            let mut vol = 0.0;
            for (i, s) in p.steps.iter().enumerate() {
                vol += PI * s.radius * s.radius * s.length;
                let mut len = s.length;
                if i == 0 {
                    len -= c;
                }
                if i + 1 == n {
                    len -= c;
                }
                put(&format!("cylinder {}", i + 1), 2.0 * PI * s.radius * len);
                if i + 1 < n {
                    let r2 = p.steps[i + 1].radius;
                    put(
                        &format!("shoulder {}", i + 1),
                        PI * (s.radius * s.radius - r2 * r2).abs(),
                    );
                }
            }
            let (r0, r1) = (p.steps[0].radius, p.steps[n - 1].radius);
            put("bottom end", PI * (r0 - c) * (r0 - c));
            put("top end", PI * (r1 - c) * (r1 - c));
            for (name, r) in [("bottom chamfer", r0), ("top chamfer", r1)] {
                // Frustum of radii r - c and r, height c: lateral area pi (R1 + R2) slant.
                put(name, PI * (2.0 * r - c) * c * 2f64.sqrt());
                // Removed: cylinder of height c minus the frustum.
                vol -= PI * r * r * c - PI * c / 3.0 * (r * r + r * (r - c) + (r - c) * (r - c));
            }
            vol
        }
        PartSpec::Cylinder(p) => {
            let (r, h) = (p.radius, p.height);
            put("bottom end", PI * r * r);
            put("top end", PI * r * r);
            put("cylinder 1", 2.0 * PI * r * h);
            PI * r * r * h
        }
        PartSpec::Cone(p) => {
            let (r, t, h) = (p.base_radius, p.top_radius, p.height);
            put("base", PI * r * r);
            if t > 0.0 {
                put("top", PI * t * t);
            }
            put("cone", PI * (r + t) * ((r - t).powi(2) + h * h).sqrt());
            PI * h / 3.0 * (r * r + r * t + t * t)
        }
        PartSpec::Sphere(p) => {
            let r = p.radius;
            put("sphere", 4.0 * PI * r * r);
            4.0 / 3.0 * PI * r.powi(3)
        }
        PartSpec::Torus(p) => {
            let (big, small) = (p.major, p.minor);
            put("torus", 4.0 * PI * PI * big * small);
            2.0 * PI * PI * big * small * small
        }
        PartSpec::LBracket(p) => {
            let (l, h, w, t) = (p.length, p.height, p.width, p.thickness);
            let base: f64 = p.base_holes.iter().map(|h| PI * h.radius * h.radius).sum();
            let up: f64 = p
                .upright_holes
                .iter()
                .map(|h| PI * h.radius * h.radius)
                .sum();
            let profile = l * t + t * (h - t);
            for (k, v) in [
                ("end -y", profile),
                ("end +y", profile),
                ("bottom", l * w - base),
                ("base end", t * w),
                ("base top", (l - t) * w - base),
                ("upright inner", (h - t) * w - up),
                ("upright top", t * w),
                ("back", h * w - up),
            ] {
                put(k, v);
            }
            for (i, hole) in p.base_holes.iter().enumerate() {
                put(&format!("base hole {}", i + 1), 2.0 * PI * hole.radius * t);
            }
            for (i, hole) in p.upright_holes.iter().enumerate() {
                put(
                    &format!("upright hole {}", i + 1),
                    2.0 * PI * hole.radius * t,
                );
            }
            profile * w - (base + up) * t
        }
    };
    (vol, a)
}

/// Relative volume error and the largest relative area error over the labels.
fn errors(spec: &PartSpec) -> (f64, f64) {
    let part = spec.build().unwrap();
    let (vol, areas) = analytic(spec);
    let v = signed_volume(&part.mesh);
    let got = area_by_label(&part.mesh);
    assert_eq!(
        areas.len(),
        part.surfaces.len(),
        "{}: every surface has an analytic area",
        part.name
    );
    let mut worst: f64 = 0.0;
    for s in &part.surfaces {
        let want = areas[&s.name];
        let have = got.get(&s.label).copied().unwrap_or(0.0);
        worst = worst.max((have - want).abs() / want);
    }
    ((v - vol).abs() / vol, worst)
}

#[test]
fn library_lists_the_named_parts() {
    let n = names();
    for want in [
        "block",
        "block-holes",
        "block-pocket",
        "block-round-pocket",
        "stepped-shaft",
        "cylinder",
        "cone",
        "frustum",
        "sphere",
        "torus",
        "l-bracket",
    ] {
        assert!(n.contains(&want), "{want} missing from {n:?}");
        assert_eq!(by_name(want).unwrap().name(), want);
        assert_eq!(build(want).name, want);
    }
    assert_eq!(n.len(), 11);
    assert!(by_name("no-such-part").is_none());
}

#[test]
fn every_part_is_watertight_with_euler_characteristic_2_minus_2g() {
    let genus: HashMap<&str, i64> = [("block-holes", 2), ("torus", 1), ("l-bracket", 4)].into();
    for e in library() {
        let part = e.spec.build().unwrap();
        let m = &part.mesh;
        m.validate().unwrap();
        let r = m.watertight_report();
        assert!(r.watertight, "{}: {r:?}", e.name);
        assert_eq!(r.degenerate_faces, 0, "{}: degenerate faces", e.name);
        let g = genus.get(e.name).copied().unwrap_or(0);
        assert_eq!(part.genus as i64, g, "{}: genus", e.name);
        let chi = m.vertices.len() as i64 - r.edges as i64 + m.faces.len() as i64;
        assert_eq!(chi, 2 - 2 * g, "{}: V - E + F", e.name);
        // Every vertex is used.
        let used: HashSet<u32> = m.faces.iter().flatten().copied().collect();
        assert_eq!(used.len(), m.vertices.len(), "{}: unused vertices", e.name);
    }
}

#[test]
fn labels_are_one_based_and_every_surface_has_faces() {
    for e in library() {
        let part = e.spec.build().unwrap();
        let labels = part.mesh.face_labels.as_ref().unwrap();
        assert_eq!(labels.len(), part.mesh.faces.len());
        let set: HashSet<u32> = labels.iter().copied().collect();
        assert!(!set.contains(&0), "{}: label 0 used", e.name);
        for (i, s) in part.surfaces.iter().enumerate() {
            assert_eq!(s.label as usize, i + 1, "{}", e.name);
            assert!(
                set.contains(&s.label),
                "{}: {} has no faces",
                e.name,
                s.name
            );
            assert_eq!(part.surface(s.label), Some(s));
        }
        assert_eq!(set.len(), part.surfaces.len(), "{}", e.name);
        assert!(part.surface(0).is_none());
    }
}

#[test]
fn vertices_lie_on_their_surfaces() {
    for e in library() {
        let part = e.spec.build().unwrap();
        let m = &part.mesh;
        let labels = m.face_labels.as_ref().unwrap();
        let mut worst_plane: f64 = 0.0;
        let mut worst_curved: f64 = 0.0;
        for (f, face) in m.faces.iter().enumerate() {
            let s = part.surface(labels[f]).unwrap();
            for &v in face {
                let d = s.kind.distance(&m.vertices[v as usize]).unwrap();
                match s.kind {
                    SurfaceKind::Plane { .. } => worst_plane = worst_plane.max(d),
                    _ => worst_curved = worst_curved.max(d),
                }
            }
        }
        assert!(
            worst_plane <= 1e-12,
            "{}: plane distance {worst_plane:e} > 1e-12 m",
            e.name
        );
        assert!(
            worst_curved <= 1e-9,
            "{}: curved distance {worst_curved:e} > 1e-9 m",
            e.name
        );
    }
}

#[test]
fn face_normals_agree_with_the_analytic_outward_normals() {
    // The tessellation angle of a triangle: the largest angle between the analytic outward
    // normals at its corners. The face normal must lie within it of every corner normal
    // (planes: within 1e-9 rad), and no triangle turns by more than 2 pi / 16.
    for e in library() {
        let part = e.spec.build().unwrap();
        let m = &part.mesh;
        let labels = m.face_labels.as_ref().unwrap();
        let normals = m.face_normals();
        let mut worst_turn: f64 = 0.0;
        for (f, face) in m.faces.iter().enumerate() {
            let s = part.surface(labels[f]).unwrap();
            let corner: Vec<Vector3<f64>> = face
                .iter()
                .filter_map(|&v| s.outward_normal_at(&m.vertices[v as usize]))
                .map(|u| u.into_inner())
                .collect();
            assert!(
                corner.len() >= 2,
                "{}: face {f} lacks corner normals",
                e.name
            );
            let mut turn: f64 = 0.0;
            for a in &corner {
                for b in &corner {
                    turn = turn.max(a.angle(b));
                }
            }
            worst_turn = worst_turn.max(turn);
            for n in &corner {
                let ang = normals[f].angle(n);
                assert!(
                    ang <= turn + 1e-9,
                    "{}: face {f} ({}) normal {ang} rad from the analytic normal, tessellation angle {turn}",
                    e.name,
                    s.name
                );
                assert!(normals[f].dot(n) > 0.0, "{}: face {f} inward", e.name);
            }
        }
        assert!(
            worst_turn <= 2.0 * PI / 16.0,
            "{}: tessellation angle {worst_turn} rad > 2 pi / 16",
            e.name
        );
    }
}

#[test]
fn volumes_and_areas_match_the_analytic_values_at_the_default_resolution() {
    // Inscribed polygons fall short by 1 - sin(x)/x, x = 2 pi / n, n >= 20 here: < 1.7 %
    // of a hole's disk, well under 1 % of any face or solid.
    for e in library() {
        let part = e.spec.build().unwrap();
        let v = signed_volume(&part.mesh);
        assert!(v > 0.0, "{}: signed volume {v} must be positive", e.name);
        let (dv, da) = errors(&e.spec);
        assert!(dv < 0.01, "{}: volume error {dv} >= 1 %", e.name);
        assert!(
            da < 0.01,
            "{}: worst per-label area error {da} >= 1 %",
            e.name
        );
    }
    // The brief's example: a block with two through-holes of radius r.
    let p = build("block-holes");
    let (a, b, c, r) = (0.10, 0.06, 0.03, 0.008);
    let want = a * b * c - 2.0 * PI * r * r * c;
    let got = signed_volume(&p.mesh);
    assert!(
        (got - want).abs() / want < 0.01,
        "block-holes volume {got} vs {want}"
    );
    // Planar-only parts are exact.
    let (dv, da) = errors(&by_name("block").unwrap());
    assert!(
        dv < 1e-12 && da < 1e-12,
        "block: volume {dv}, area {da} not exact"
    );
    let (dv, da) = errors(&by_name("block-pocket").unwrap());
    assert!(
        dv < 1e-12 && da < 1e-12,
        "block-pocket: volume {dv}, area {da} not exact"
    );
}

#[test]
fn errors_shrink_with_the_resolution() {
    // Inscribed polygons lose the factor x^2 / 6 = 1.004e-4 of a disk (x = 2 pi / n,
    // n = 256), a quarter of that on a cylinder wall; the latitude-longitude sphere loses it
    // in both directions (measured 2.51e-4 in volume, 1.26e-4 in area). At n = 16 the same
    // factors are 100 times larger, below 7 %.
    for e in library() {
        let fine = e
            .spec
            .clone()
            .with_resolution(Resolution::SegmentsPerCircle(256));
        let (dv, da) = errors(&fine);
        assert!(dv < 2.6e-4, "{}: volume error {dv} at n = 256", e.name);
        assert!(da < 1.3e-4, "{}: area error {da} at n = 256", e.name);
        let coarse = e
            .spec
            .clone()
            .with_resolution(Resolution::SegmentsPerCircle(16));
        let (cv, ca) = errors(&coarse);
        assert!(
            cv < 0.07 && ca < 0.07,
            "{}: errors {cv}, {ca} at n = 16 above 7 %",
            e.name
        );
        if cv > 1e-12 {
            assert!(
                dv < cv / 50.0,
                "{}: volume error {dv} at n = 256 not below {cv} / 50",
                e.name
            );
        }
    }
}

#[test]
fn chordal_tolerance_sets_the_segment_count() {
    let r = 0.04;
    for tol in [1e-3, 1e-4, 1e-5] {
        let n = Resolution::ChordalTolerance(tol).segments(r);
        // The sagitta of one segment must not exceed the tolerance; one fewer would.
        let sag = |n: usize| r * (1.0 - (PI / n as f64).cos());
        assert!(n >= 16);
        assert!(
            sag(n) <= tol * (1.0 + 1e-12),
            "n = {n}, sagitta {} > {tol}",
            sag(n)
        );
        if n > 16 {
            assert!(sag(n - 1) > tol, "n = {n} not minimal for {tol}");
        }
    }
    let sphere = build("sphere");
    let m = &sphere.mesh;
    // 63 segments around, 31 bands: 2 poles + 30 rings.
    assert_eq!(m.vertices.len(), 2 + 30 * 63);
    assert_eq!(m.faces.len(), 2 * 63 * 30);
}

#[test]
fn transformed_parts_keep_their_truth() {
    let part = build("l-bracket");
    let iso = Isometry3::new(Vector3::new(0.3, -0.1, 0.5), Vector3::new(0.4, -0.7, 1.1));
    let moved = part.transformed(&iso);
    let labels = moved.mesh.face_labels.as_ref().unwrap();
    let mut worst: f64 = 0.0;
    for (f, face) in moved.mesh.faces.iter().enumerate() {
        let s = moved.surface(labels[f]).unwrap();
        for &v in face {
            worst = worst.max(s.kind.distance(&moved.mesh.vertices[v as usize]).unwrap());
        }
    }
    assert!(
        worst < 1e-12,
        "moved vertices {worst:e} m off their moved surfaces"
    );
    let dv = signed_volume(&moved.mesh) - signed_volume(&part.mesh);
    assert!(dv.abs() < 1e-15, "volume changed by {dv}");
    let p: Point3<f64> = iso * part.mesh.vertices[0];
    assert!((moved.mesh.vertices[0] - p).norm() < 1e-15);
}

#[test]
#[ignore = "timing; run with --ignored --nocapture"]
fn build_throughput() {
    for n in [64u32, 1024] {
        let t = std::time::Instant::now();
        let mut faces = 0;
        for e in library() {
            let spec = e.spec.with_resolution(Resolution::SegmentsPerCircle(n));
            faces += spec.build().unwrap().mesh.faces.len();
        }
        let s = t.elapsed().as_secs_f64();
        eprintln!(
            "n = {n}: all {} parts, {faces} triangles in {:.1} ms ({:.2} M triangles/s)",
            names().len(),
            s * 1e3,
            faces as f64 / s / 1e6
        );
        assert!(faces > 0);
    }
}
