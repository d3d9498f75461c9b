//! Edge-based grasps, the contour EGAs of seed 004 §5.1 (Fig. 11(a)): pairs of contours that
//! are co-planar and co-colour are "likely to originate from the same surface"; the grasp
//! closes across the two contours within their common plane and approaches against the
//! plane's normal (toward the plane, from the sensor side).
//!
//! The paper thresholds its coplanarity relation `R_p` and colour relation `R_c` with `t1`,
//! `t2` without giving values; here two contours are co-planar when their directions agree
//! within `contour_max_angle_rad` and one's direction lies within that angle of the plane
//! through the other's line and its centre, and co-colour when their middle colours differ
//! by at most `contour_max_delta_e` (ΔE*94). Contours come from the colour image: without
//! colour there are none.

use super::{GraspParams, GraspType, GraspView, Hypothesis};
use marr_ecv::color::delta_e94;
use marr_ecv::Hierarchy;

/// Hypotheses from pairs of contours.
pub fn hypotheses(h: &Hierarchy, view: &GraspView<'_>, p: &GraspParams) -> Vec<Hypothesis> {
    let cs = &h.edges.contours;
    let mut out = Vec::new();
    for i in 0..cs.len() {
        for j in i + 1..cs.len() {
            let (a, b) = (&cs[i], &cs[j]);
            let (da, db) = (a.direction.into_inner(), b.direction.into_inner());
            if da.dot(&db).abs() < p.contour_max_angle_rad.cos() {
                continue;
            }
            let l = b.position - a.position;
            // Separation across the contours.
            let across = l - da * l.dot(&da);
            let width = across.norm();
            if width < p.min_width_m || width > p.max_width_m {
                continue;
            }
            let pn = da.cross(&across).normalize();
            if db.dot(&pn).abs() > p.contour_max_angle_rad.sin() {
                continue;
            }
            if delta_e94(a.colors[1], b.colors[1]) > p.contour_max_delta_e {
                continue;
            }
            let centre = a.position + l / 2.0;
            let toward = view.img.sensor.toward_sensor(&centre);
            let n = if pn.dot(&toward) < 0.0 { -pn } else { pn };
            let px: Vec<usize> = a
                .primitives
                .iter()
                .chain(&b.primitives)
                .filter_map(|&k| h.edges.primitives.get(k))
                .filter_map(|e| e.position)
                .filter_map(|q| view.pixel_at(&q))
                .collect();
            let Some(object) = view.object_of(px.into_iter()) else {
                continue;
            };
            let m = across / width;
            out.push(Hypothesis {
                grasp_type: GraspType::Edge,
                centre,
                approach: -n,
                fingers: vec![-m, m],
                origins: None,
                object,
                source: vec![i, j],
            });
        }
    }
    out
}
