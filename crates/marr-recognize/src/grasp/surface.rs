//! Surface-based grasps, the PCA method of seed 004 §5.1: PCA of the positions of a surface's
//! surflings gives its main directions; the hand approaches along the surface normal
//! (against it: toward the surface) and closes across the short principal axis, and, as a
//! second hypothesis, across the long one (the paper generates grasps "with respect to the
//! main directions"; which of the two fits the gripper is left to placement and the width
//! limit). The fingers stop at the surface's rim or at whatever of the object sticks out
//! further in the finger slab ([`super::place`]).

use super::{GraspParams, GraspType, GraspView, Hypothesis};
use marr_ecv::Hierarchy;
use marr_geom::{Matrix3, Vector3};

/// PCA hypotheses of every graspable `(surface, object)`.
pub fn hypotheses(
    h: &Hierarchy,
    view: &GraspView<'_>,
    _p: &GraspParams,
    surfaces: &[(usize, usize)],
) -> Vec<Hypothesis> {
    let (Some(sl), Some(sf)) = (&h.surflings, &h.surfaces) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for &(si, object) in surfaces {
        let s = &sf.surfaces[si];
        // Surfling positions; with fewer than three, the texlets' positions.
        let mut pts: Vec<Vector3<f64>> = s
            .surflings
            .iter()
            .filter_map(|&i| sl.surflings.get(i))
            .map(|x| x.position.coords)
            .collect();
        if pts.len() < 3 {
            pts = s
                .surflings
                .iter()
                .filter_map(|&i| sl.surflings.get(i))
                .flat_map(|x| x.texlets.iter())
                .filter_map(|&t| h.texlets.texlets.get(t))
                .map(|t| t.position.coords)
                .collect();
        }
        if pts.len() < 3 {
            continue;
        }
        let c = pts.iter().fold(Vector3::zeros(), |a, b| a + b) / pts.len() as f64;
        let mut cov = Matrix3::zeros();
        for q in &pts {
            let d = q - c;
            cov += d * d.transpose();
        }
        let eig = cov.symmetric_eigen();
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let major: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned();
        let n = s.normal.into_inner();
        // The in-plane axes orthogonal to the surface normal.
        let u = (major - n * major.dot(&n)).normalize();
        let v = n.cross(&u);
        let _ = view;
        for (axis, id) in [(v, 0usize), (u, 1)] {
            out.push(Hypothesis {
                grasp_type: GraspType::Surface,
                centre: c.into(),
                approach: -n,
                fingers: vec![-axis, axis],
                object,
                source: vec![si, id],
            });
        }
    }
    out
}
