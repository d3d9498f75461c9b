//! Boundary-based grasps (seed 004 §5.1, the "surface boundary method"): boundary surflings
//! `Ψ_b^SL` and their boundary normals `d_b` (§4.2.1) propose contact points; pairs give
//! two-finger grasps, triplets three-finger grasps.
//!
//! - **Pairs on one surface** (the paper's Fig. 7(b)): two boundary surflings whose boundary
//!   normals point away from each other (within 40 degrees, one reversed, and of the line
//!   joining them); the hand approaches against the surface normal and closes along their
//!   mean direction.
//! - **Pairs at an occluding contour**: from one view the far side of an object is not seen;
//!   where a surface turns away from the sensor (a cylinder's sides), its boundary surflings
//!   are seen almost edge-on and their own normals, roughly perpendicular to the viewing
//!   ray, are the outward normals of touchable surface. Two such surflings of one object
//!   whose normals oppose each other along their joining line propose a grasp closing along
//!   it, approaching along the viewing direction made orthogonal to it. This extends the
//!   paper, which pairs surflings of one surface only: it is the case the issue calls key.
//! - **Triplets on one surface**: three boundary surflings whose boundary normals surround
//!   the surface (no gap between them wider than 185 degrees); each finger sweeps out from
//!   its surfling along its boundary normal to the rim.

use super::{GraspParams, GraspType, GraspView, Hypothesis};
use marr_ecv::Hierarchy;
use marr_geom::Vector3;

/// A boundary surfling seen almost edge-on: its normal is at least this far (cos) from the
/// viewing ray (|cos| below 0.5, i.e. more than 60 degrees).
const GRAZING_COS: f64 = 0.5;

/// Largest angle between the boundary normals of a pair (one reversed) and between their
/// mean direction and the line joining the pair (radians; 40 deg). Looser than the final
/// test (20 deg between the placed contacts' normals): boundary normals of a few surflings
/// are coarse, and placement measures the real contacts.
const PAIR_ANGLE_RAD: f64 = 40.0 * std::f64::consts::PI / 180.0;

/// Boundary surflings of the graspable surfaces: `(surfling, surface, object)`.
fn boundary_surflings(h: &Hierarchy, surfaces: &[(usize, usize)]) -> Vec<(usize, usize, usize)> {
    let Some(sf) = &h.surfaces else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for &(si, o) in surfaces {
        for &b in &sf.surfaces[si].boundary_surflings {
            out.push((b, si, o));
        }
    }
    out
}

/// Two-finger hypotheses from pairs of boundary surflings.
pub fn hypotheses(
    h: &Hierarchy,
    view: &GraspView<'_>,
    p: &GraspParams,
    surfaces: &[(usize, usize)],
) -> Vec<Hypothesis> {
    let (Some(sl), Some(sf)) = (&h.surflings, &h.surfaces) else {
        return Vec::new();
    };
    let b = boundary_surflings(h, surfaces);
    let cone = p.friction_mu.atan();
    let mut out = Vec::new();
    for (x, &(i, si, oi)) in b.iter().enumerate() {
        for &(j, sj, oj) in &b[x + 1..] {
            if oi != oj {
                continue;
            }
            let (a, c) = (&sl.surflings[i], &sl.surflings[j]);
            let l = c.position - a.position;
            let dist = l.norm();
            if dist < p.min_width_m * 0.5 || dist > p.max_width_m {
                continue;
            }
            let l = l / dist;
            let centre = a.position + (c.position - a.position) / 2.0;
            // Same surface: boundary normals pointing away from each other; the fingers close
            // along their mean direction (the joining line of two surfling centres, half a
            // surfling inside the rim, is a poorer guide than the normals themselves).
            if si == sj {
                if let (Some(da), Some(dc)) = (a.boundary_normal, c.boundary_normal) {
                    let (da, dc) = (da.into_inner(), dc.into_inner());
                    let close = dc - da;
                    if super::quality::angle(&da, &-dc) <= PAIR_ANGLE_RAD
                        && close.norm() > 1e-9
                        && super::quality::angle(&close, &l) <= PAIR_ANGLE_RAD
                    {
                        let close = close.normalize();
                        out.push(Hypothesis {
                            grasp_type: GraspType::Boundary,
                            centre,
                            approach: -sf.surfaces[si].normal.into_inner(),
                            fingers: vec![-close, close],
                            origins: None,
                            object: oi,
                            source: vec![i, j],
                        });
                    }
                }
            }
            // Occluding contour: grazing surfling normals.
            let ray =
                |s: &marr_ecv::Surfling| -view.img.sensor.toward_sensor(&s.position).normalize();
            let (ra, rc) = (ray(a), ray(c));
            let (na, nc) = (a.normal.into_inner(), c.normal.into_inner());
            if na.dot(&ra).abs() < GRAZING_COS
                && nc.dot(&rc).abs() < GRAZING_COS
                && super::quality::angle(&na, &-l) <= cone
                && super::quality::angle(&nc, &l) <= cone
            {
                let v: Vector3<f64> = (ra + rc).normalize();
                let ap = v - l * v.dot(&l);
                if ap.norm() > 1e-6 {
                    out.push(Hypothesis {
                        grasp_type: GraspType::Boundary,
                        centre,
                        approach: ap.normalize(),
                        fingers: vec![-l, l],
                        origins: None,
                        object: oi,
                        source: vec![i, j],
                    });
                }
            }
        }
    }
    out
}

/// Three-finger hypotheses from triplets of boundary surflings of one surface.
pub fn three_finger_hypotheses(
    h: &Hierarchy,
    _view: &GraspView<'_>,
    p: &GraspParams,
    surfaces: &[(usize, usize)],
) -> Vec<Hypothesis> {
    let (Some(sl), Some(sf)) = (&h.surflings, &h.surfaces) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for &(si, o) in surfaces {
        let s = &sf.surfaces[si];
        let n = s.normal.into_inner();
        let bs: Vec<usize> = s
            .boundary_surflings
            .iter()
            .copied()
            .filter(|&b| sl.surflings[b].boundary_normal.is_some())
            .collect();
        for x in 0..bs.len() {
            for y in x + 1..bs.len() {
                for z in y + 1..bs.len() {
                    let t = [bs[x], bs[y], bs[z]];
                    let d: Vec<Vector3<f64>> = t
                        .iter()
                        .filter_map(|&k| sl.surflings[k].boundary_normal)
                        .map(|u| {
                            let v = u.into_inner();
                            (v - n * v.dot(&n)).normalize()
                        })
                        .collect();
                    // The three boundary normals must surround the surface: no angular gap
                    // between consecutive ones wider than 185 degrees (180 + a margin the
                    // friction cones cover; the positive-span test decides).
                    let e1 = super::any_orthogonal(&n);
                    let e2 = n.cross(&e1);
                    let mut ang: Vec<f64> =
                        d.iter().map(|v| v.dot(&e2).atan2(v.dot(&e1))).collect();
                    ang.sort_by(f64::total_cmp);
                    let tau = 2.0 * std::f64::consts::PI;
                    let gap = (ang[1] - ang[0])
                        .max(ang[2] - ang[1])
                        .max(ang[0] + tau - ang[2]);
                    if d.len() != 3 || gap > 185f64.to_radians() {
                        continue;
                    }
                    let c = t.iter().fold(Vector3::zeros(), |a, &k| {
                        a + sl.surflings[k].position.coords
                    }) / 3.0;
                    let far = t
                        .iter()
                        .map(|&k| (sl.surflings[k].position.coords - c).norm())
                        .fold(0.0, f64::max);
                    if far > p.max_width_m {
                        continue;
                    }
                    // Each finger sweeps out from its surfling along its boundary normal (the
                    // paper: contacts from boundary surflings' positions and normals).
                    let fingers = d.clone();
                    let origins = Some(t.iter().map(|&k| sl.surflings[k].position).collect());
                    out.push(Hypothesis {
                        grasp_type: GraspType::BoundaryThreeFinger,
                        centre: c.into(),
                        approach: -n,
                        fingers,
                        origins,
                        object: o,
                        source: t.to_vec(),
                    });
                }
            }
        }
    }
    out
}
