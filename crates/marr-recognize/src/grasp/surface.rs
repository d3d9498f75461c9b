//! Surface-based grasps, the PCA method of seed 004 §5.1: PCA of the positions of a surface's
//! surflings gives its main directions; the hand approaches along the surface normal
//! (against it: toward the surface) and closes across the short principal axis, and, as a
//! second hypothesis, across the long one (the paper generates grasps "with respect to the
//! main directions"; which of the two fits the gripper is left to placement and the width
//! limit). Besides the centred grasp, two more slide along the other axis by a third of its
//! half extent each way (more places to hold a long surface). The fingers stop at the surface's rim or at whatever of the object sticks out
//! further in the finger slab ([`super::place`]).

use super::{GraspParams, GraspType, GraspView, Hypothesis};
use marr_ecv::Hierarchy;
use marr_geom::{Matrix3, Vector3};

/// PCA hypotheses of every graspable `(surface, object)`.
pub fn hypotheses(
    h: &Hierarchy,
    view: &GraspView<'_>,
    p: &GraspParams,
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
        // Extent along each axis (the PCA rectangle's half sizes, 2 sigma as the paper's
        // surfling sizes l = 4 sqrt(E)).
        let half = |a: &Vector3<f64>| {
            let var = pts.iter().map(|q| (q - c).dot(a).powi(2)).sum::<f64>() / pts.len() as f64;
            2.0 * var.sqrt()
        };
        for (axis, along, id) in [(v, u, 0usize), (u, v, 1)] {
            // Centred, and slid along the other axis by a third of its half extent each way:
            // the fingers close across `axis` at three places along the surface.
            let h = half(&along);
            for (k, off) in [0.0, -h / 1.5, h / 1.5].into_iter().enumerate() {
                if k > 0 && h < 2.0 * p.finger_width_m {
                    continue;
                }
                out.push(Hypothesis {
                    grasp_type: GraspType::Surface,
                    centre: (c + along * off).into(),
                    approach: -n,
                    fingers: vec![-axis, axis],
                    origins: None,
                    object,
                    source: vec![si, id],
                });
            }
        }
    }
    out
}
