//! Seed 000 Fig. 8: the Coons patch shows a peak, a pit and two saddles in the sign of K;
//! B-spline models are valid and typed errors for bad profiles.
#![allow(clippy::unwrap_used)]

use marr_geom::nurbs::{NurbsCurve, ParametricSurface};
use marr_geom::{Point3, Vector3};
use marr_sim::bspline_parts::{self, CoonsPatchParams};

/// Number of 4-connected components of `mask` on an n x n grid, and for each component
/// whether it contains the cell `probe`.
fn components(mask: &[bool], n: usize, probe: usize) -> (usize, bool) {
    let mut label = vec![usize::MAX; mask.len()];
    let mut count = 0;
    let mut probe_in = false;
    for start in 0..mask.len() {
        if !mask[start] || label[start] != usize::MAX {
            continue;
        }
        let mut stack = vec![start];
        label[start] = count;
        while let Some(c) = stack.pop() {
            if c == probe {
                probe_in = true;
            }
            let (i, j) = (c / n, c % n);
            let mut push = |ii: usize, jj: usize| {
                let d = ii * n + jj;
                if mask[d] && label[d] == usize::MAX {
                    label[d] = count;
                    stack.push(d);
                }
            };
            if i > 0 {
                push(i - 1, j);
            }
            if i + 1 < n {
                push(i + 1, j);
            }
            if j > 0 {
                push(i, j - 1);
            }
            if j + 1 < n {
                push(i, j + 1);
            }
        }
        count += 1;
    }
    (count, probe_in)
}

#[test]
fn coons_patch_has_peak_pit_and_two_saddles() {
    let params = CoonsPatchParams::default();
    let model = bspline_parts::fig8_coons_patch(&params).unwrap();
    let s = &model.patches[0];
    let n = 200;
    let mut z = vec![0.0; n * n];
    let mut k = vec![0.0; n * n];
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let (u, v) = ((i as f64 + 0.5) / n as f64, (j as f64 + 0.5) / n as f64);
            let c = s.principal_curvatures(u, v);
            assert!((c.normal.z) > 0.0, "normal +z");
            z[i * n + j] = s.eval(u, v).z;
            k[i * n + j] = c.gaussian;
            h[i * n + j] = c.mean;
        }
    }
    let argmax = (0..n * n).max_by(|&a, &b| z[a].total_cmp(&z[b])).unwrap();
    let argmin = (0..n * n).min_by(|&a, &b| z[a].total_cmp(&z[b])).unwrap();
    let eps = 1e-9;
    let peak: Vec<bool> = (0..n * n).map(|c| k[c] > eps && h[c] > 0.0).collect();
    let pit: Vec<bool> = (0..n * n).map(|c| k[c] > eps && h[c] < 0.0).collect();
    let saddle: Vec<bool> = (0..n * n).map(|c| k[c] < -eps).collect();
    let (np, peak_has_max) = components(&peak, n, argmax);
    let (nt, pit_has_min) = components(&pit, n, argmin);
    let saddle_probe = (n / 4) * n + 3 * n / 4; // (size/4, 3 size/4)
    let (ns, saddle_has_probe) = components(&saddle, n, saddle_probe);
    assert_eq!(np, 1, "one peak region (K > 0, H > 0)");
    assert_eq!(nt, 1, "one pit region (K > 0, H < 0)");
    assert_eq!(ns, 2, "two saddle regions (K < 0)");
    assert!(peak_has_max && pit_has_min && saddle_has_probe);
    // Peak near (size/4, size/4), pit near (3/4, 3/4) size, within 2 grid cells... of the
    // Schoenberg approximation's shift (measured: 0 cells by symmetry).
    let (pi, pj) = (argmax / n, argmax % n);
    assert!(
        pi.abs_diff(n / 4) <= 2 && pj.abs_diff(n / 4) <= 2,
        "peak at {pi},{pj}"
    );
    let (ti, tj) = (argmin / n, argmin % n);
    assert!(ti.abs_diff(3 * n / 4) <= 2 && tj.abs_diff(3 * n / 4) <= 2);
    // K = 0 along the mid lines (a(x) + a(y): K ∝ a''(x) a''(y), a'' odd about the middle).
    let c = s.principal_curvatures(0.5, 0.3);
    assert!(
        c.gaussian.abs() < 1e-9,
        "K on the zero-crossing line: {}",
        c.gaussian
    );
}

#[test]
fn coons_boundaries_are_the_given_curves() {
    let model = bspline_parts::fig8_coons_patch(&CoonsPatchParams::default()).unwrap();
    let s = &model.patches[0];
    for k in 0..=50 {
        let t = k as f64 / 50.0;
        let bottom = s.eval(t, 0.0);
        let left = s.eval(0.0, t);
        assert!(bottom.y.abs() < 1e-15 && (bottom.x - 0.2 * t).abs() < 1e-12);
        assert!(left.x.abs() < 1e-15 && (left.y - 0.2 * t).abs() < 1e-12);
        // Symmetry of a(x) + a(y).
        assert!((s.eval(t, 0.3).z - s.eval(0.3, t).z).abs() < 1e-12);
    }
}

#[test]
fn bad_profiles_give_errors() {
    let open = NurbsCurve::polyline(&[
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.01, 0.0, 0.0),
        Point3::new(0.01, 0.01, 0.0),
    ])
    .unwrap();
    assert!(bspline_parts::extruded_profile(&open, Vector3::z()).is_err());
    let prof = bspline_parts::example_extrusion_profile().unwrap();
    assert!(bspline_parts::extruded_profile(&prof, Vector3::zeros()).is_err());
    let flat =
        NurbsCurve::polyline(&[Point3::new(0.01, 0.0, 0.0), Point3::new(0.02, 0.0, 0.0)]).unwrap();
    assert!(bspline_parts::revolved_profile(&flat, Point3::origin(), Vector3::z_axis()).is_err());
    assert!(bspline_parts::fig8_coons_patch(&CoonsPatchParams {
        size: -1.0,
        ..Default::default()
    })
    .is_err());
    assert!(bspline_parts::sphere_model(Point3::origin(), f64::NAN).is_err());
}
