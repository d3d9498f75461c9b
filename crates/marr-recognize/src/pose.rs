//! Coarse poses of a query view relative to a stored model view (seed 001 §4.2.2: "we
//! estimate the coarse pose of the input object by aligning the surface normals of
//! corresponding patch-groups").
//!
//! Every function here returns `query_sensor_from_view_sensor`: it maps points of the
//! stored view's sensor frame into the query's sensor frame. Composed with the stored view's
//! `sensor_from_model` it gives the coarse `sensor_from_model` of the query, which ICP
//! then refines against the model surface.

use crate::patch_match::MatchedPair;
use marr_geom::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use nalgebra::{Rotation3, Unit};

/// The rotation `R` maximising `Σ w_i b_iᵀ R a_i` (Kabsch / Horn on direction pairs) or
/// `None` when the pairs leave it undetermined (fewer than two independent directions).
fn kabsch(h: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let sv = svd.singular_values;
    let mut sorted = [sv[0], sv[1], sv[2]];
    sorted.sort_by(|a, b| b.total_cmp(a));
    if sorted[0].is_nan() || sorted[0] <= 0.0 || sorted[1] < 1e-3 * sorted[0] {
        return None;
    }
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    r.iter()
        .all(|v| v.is_finite())
        .then(|| Rotation3::from_matrix_unchecked(r))
}

/// Coarse pose from matched patch groups: the rotation aligning the groups' normals and
/// their centroid offsets (normalised by `extent_m`; both weighted by area), the
/// translation mapping the weighted model centroid onto the query's. `None` with fewer than
/// two pairs or when the directions are degenerate (one plane, say).
pub fn from_patch_pairs(pairs: &[MatchedPair], extent_m: f64) -> Option<Isometry3<f64>> {
    if pairs.len() < 2 {
        return None;
    }
    let ext = extent_m.max(1e-9);
    let (mut wsum, mut cq, mut cm) = (0.0, Vector3::zeros(), Vector3::zeros());
    for p in pairs {
        let w = 0.5 * (p.query.area + p.model.area) * p.goodness.max(1e-6);
        wsum += w;
        cq += p.query.centroid.coords * w;
        cm += p.model.centroid.coords * w;
    }
    if wsum <= 0.0 {
        return None;
    }
    cq /= wsum;
    cm /= wsum;
    let mut h = Matrix3::zeros();
    for p in pairs {
        let w = 0.5 * (p.query.area + p.model.area) * p.goodness.max(1e-6);
        h += p.model.normal * p.query.normal.transpose() * w;
        let dm = (p.model.centroid.coords - cm) / ext;
        let dq = (p.query.centroid.coords - cq) / ext;
        h += dm * dq.transpose() * w;
    }
    let r = kabsch(&h)?;
    let q = UnitQuaternion::from_rotation_matrix(&r);
    let t = cq - q * cm;
    Some(Isometry3::from_parts(Translation3::from(t), q))
}

/// Coarse poses that turn the stored view about its line of sight: the rotation taking the
/// view's direction to its centroid (`view_axis`) onto the query's (`query_axis`), then
/// `n` rolls about that axis (`k 2π/n`), each moving `view_centroid` onto
/// `query_centroid`. Orthographic views pass `z` for both axes.
pub fn roll_hypotheses(
    view_centroid: &Point3<f64>,
    view_axis: &Vector3<f64>,
    query_centroid: &Point3<f64>,
    query_axis: &Vector3<f64>,
    n: usize,
) -> Vec<Isometry3<f64>> {
    let (Some(a), Some(b)) = (
        Unit::try_new(*view_axis, 1e-12),
        Unit::try_new(*query_axis, 1e-12),
    ) else {
        return Vec::new();
    };
    let align = UnitQuaternion::rotation_between_axis(&a, &b).unwrap_or_else(|| {
        // Opposite axes: turn half a turn about any perpendicular.
        let perp = a
            .cross(&Vector3::x())
            .try_normalize(1e-9)
            .unwrap_or(Vector3::y());
        UnitQuaternion::from_axis_angle(&Unit::new_normalize(perp), std::f64::consts::PI)
    });
    (0..n.max(1))
        .map(|k| {
            let roll = UnitQuaternion::from_axis_angle(
                &b,
                std::f64::consts::TAU * k as f64 / n.max(1) as f64,
            );
            let q = roll * align;
            let t = query_centroid.coords - q * view_centroid.coords;
            Isometry3::from_parts(Translation3::from(t), q)
        })
        .collect()
}

/// Coarse poses aligning the principal axes of the view's visible surface with the
/// query's: the four proper rotations that map axis `k` of the view onto `±` axis `k` of
/// the query, each moving the view's centroid onto the query's. Empty when either frame is
/// not finite.
pub fn principal_axes_hypotheses(
    view_axes: &[[f64; 3]; 3],
    view_centroid: &Point3<f64>,
    query_axes: &[[f64; 3]; 3],
    query_centroid: &Point3<f64>,
) -> Vec<Isometry3<f64>> {
    let mv = Matrix3::from_columns(&view_axes.map(Vector3::from));
    let mq = Matrix3::from_columns(&query_axes.map(Vector3::from));
    if !(mv.iter().chain(mq.iter()).all(|v| v.is_finite()))
        || mv.determinant().abs() < 0.5
        || mq.determinant().abs() < 0.5
    {
        return Vec::new();
    }
    [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
        .iter()
        .filter_map(|&(s0, s1)| {
            let mut q = mq;
            q.set_column(0, &(mq.column(0) * s0));
            q.set_column(1, &(mq.column(1) * s1));
            let c2 = q.column(0).cross(&q.column(1));
            q.set_column(2, &c2);
            let mut v = mv;
            let v2 = v.column(0).cross(&v.column(1));
            v.set_column(2, &v2);
            let r = q * v.transpose();
            let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
            let t = query_centroid.coords - rot * view_centroid.coords;
            t.iter()
                .all(|x| x.is_finite())
                .then(|| Isometry3::from_parts(Translation3::from(t), rot))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::patch_match::Group;

    fn group(n: Vector3<f64>, c: Point3<f64>) -> Group {
        Group {
            patches: vec![1],
            area: 0.3,
            shape_index: 2.0,
            curvedness: 0.0,
            normal: n.normalize(),
            centroid: c,
        }
    }

    #[test]
    fn patch_pairs_recover_a_known_motion() {
        let truth = Isometry3::new(
            Vector3::new(0.01, -0.02, 0.05),
            Vector3::new(0.1, -0.2, 0.9),
        );
        let model = [
            (Vector3::new(0.0, 0.0, -1.0), Point3::new(0.0, 0.0, 0.5)),
            (Vector3::new(1.0, 0.0, -1.0), Point3::new(0.05, 0.0, 0.52)),
            (Vector3::new(0.0, 1.0, -1.0), Point3::new(0.0, 0.04, 0.51)),
        ];
        let pairs: Vec<MatchedPair> = model
            .iter()
            .map(|(n, c)| MatchedPair {
                query: group(truth.rotation * n, truth * c),
                model: group(*n, *c),
                goodness: 1.0,
            })
            .collect();
        let est = from_patch_pairs(&pairs, 0.1).unwrap();
        let (ang, dist) = marr_geom::transform::pose_difference(&est, &truth);
        assert!(ang < 1e-9 && dist < 1e-9, "{ang} rad {dist} m");
        assert!(
            from_patch_pairs(&pairs[..1], 0.1).is_none(),
            "one pair leaves the roll free"
        );
    }

    #[test]
    fn roll_hypotheses_contain_the_true_roll() {
        let vc = Point3::new(0.0, 0.0, 0.6);
        let qc = Point3::new(0.1, 0.05, 0.8);
        let hyps = roll_hypotheses(&vc, &vc.coords, &qc, &qc.coords, 8);
        assert_eq!(hyps.len(), 8);
        for h in &hyps {
            assert!((h * vc - qc).norm() < 1e-12, "centroid maps onto centroid");
            let axis = h.rotation * vc.coords.normalize();
            assert!(
                (axis - qc.coords.normalize()).norm() < 1e-12,
                "line of sight kept"
            );
        }
    }
}
