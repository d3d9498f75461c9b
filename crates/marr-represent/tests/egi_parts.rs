//! The representations on every part of the `marr_sim::parts` library: EGI mass and
//! centroid, one EGI per labelled surface, Gauss-Bonnet for the Gauss-map curvature, edges
//! and sampling counts.
#![allow(clippy::unwrap_used)]

use marr_represent::edges::{detect_edges, EdgeParams};
use marr_represent::egi::{egi_per_label, EgiParams, ExtendedGaussianImage};
use marr_represent::gauss_map::{gauss_map_curvature, GaussMapParams};
use marr_represent::sampling::{sample_surface, SamplingParams};
use std::f64::consts::PI;

#[test]
fn representations_of_every_library_part() {
    for entry in marr_sim::parts::library() {
        let part = entry.spec.build().unwrap();
        let m = &part.mesh;
        let name = entry.name;
        let area = m.area();
        let egi = ExtendedGaussianImage::from_mesh(m, &EgiParams::default()).unwrap();
        assert!(
            (egi.total_mass() - area).abs() <= 1e-9 * area,
            "{name}: EGI mass {} vs area {area}",
            egi.total_mass()
        );
        assert!(
            egi.mass_centroid().norm() <= 1e-6 * area,
            "{name}: EGI centroid {} m^2, area {area}",
            egi.mass_centroid().norm()
        );
        let parts = egi_per_label(m, &EgiParams::default()).unwrap();
        assert_eq!(
            parts.len(),
            part.surfaces.len(),
            "{name}: one EGI per labelled surface"
        );
        let sum: f64 = parts.iter().map(|p| p.egi.total_mass()).sum();
        assert!(
            (sum - area).abs() <= 1e-9 * area,
            "{name}: part EGIs add up to the area"
        );

        let k = gauss_map_curvature(m, &GaussMapParams::default()).unwrap();
        let total: f64 = k.vertex_gauss_map_area.iter().sum();
        let chi = 2.0 - 2.0 * part.genus as f64;
        assert!(
            (total - 2.0 * PI * chi).abs() < 1e-6,
            "{name}: Gauss-Bonnet {total} vs 2 pi chi = {}",
            2.0 * PI * chi
        );

        let e = detect_edges(m, &EdgeParams::default()).unwrap();
        assert!(
            e.boundary_edges.is_empty() && e.non_manifold_edges.is_empty(),
            "{name}: closed manifold"
        );
        if name == "block-pocket" {
            assert!(
                e.concave_count() > 0,
                "block-pocket has concave pocket edges"
            );
        }

        let h = (area / 20_000.0).sqrt();
        let s = sample_surface(
            m,
            &SamplingParams {
                resolution_m: h,
                ..Default::default()
            },
        )
        .unwrap();
        let rel = s.cloud.len() as f64 / 20_000.0 - 1.0;
        eprintln!(
            "{name}: {} faces, {} feature edges ({} concave), {} samples ({rel:+.4})",
            m.faces.len(),
            e.edges.len(),
            e.concave_count(),
            s.cloud.len()
        );
        // 20,000 expected points: Bernoulli spread 0.7% for fine tessellations, perimeter
        // effects below that for coarse ones; measured worst +1.2% (stepped-shaft slivers).
        assert!(
            rel.abs() < 0.03,
            "{name}: {} samples vs 20,000",
            s.cloud.len()
        );
    }
}

/// 4,000 separate triangles (4,000 connected parts) give at most `max_parts` part EGIs, the
/// rest counted (issue 19: one EGI per part took 2 GB and a 125 MB database).
#[test]
fn part_egis_are_bounded_by_the_cap_not_the_part_count() {
    use marr_geom::{Point3, TriangleMesh};
    use marr_represent::egi::{egi_per_label_bounded, PartEgiLimits};
    let n = 4000u32;
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    let mut labels = Vec::new();
    for i in 0..n {
        let x = f64::from(i) * 0.01;
        // One big triangle first, then 3,999 small ones.
        let s = if i == 0 { 1.0 } else { 0.001 };
        vertices.extend([
            Point3::new(x, 0.0, 0.0),
            Point3::new(x + s, 0.0, 0.0),
            Point3::new(x, s, 0.0),
        ]);
        faces.push([3 * i, 3 * i + 1, 3 * i + 2]);
        labels.push(i);
    }
    let mut m = TriangleMesh::try_new(vertices, faces).unwrap();
    m.face_labels = Some(labels);
    let limits = PartEgiLimits {
        max_parts: 10,
        min_area_rel: 0.0,
    };
    let t = std::time::Instant::now();
    let r = egi_per_label_bounded(&m, &EgiParams::default(), &limits).unwrap();
    assert_eq!(r.parts.len(), 10);
    assert_eq!(r.total_parts, 4000);
    assert_eq!(r.skipped_over_cap, 3990);
    assert_eq!(r.parts[0].label, 0, "the largest part is kept");
    assert!(t.elapsed().as_secs_f64() < 5.0, "{:?}", t.elapsed());
    // With the default area floor (0.1 % of the area) only the big triangle is kept.
    let r = egi_per_label_bounded(&m, &EgiParams::default(), &PartEgiLimits::default()).unwrap();
    assert_eq!(r.parts.len(), 1);
    assert_eq!(r.skipped_small, 3999);
    assert!(r.skipped_area_rel > 0.0 && r.skipped_area_rel < 0.01);
}
