//! Surfaces (§4.3): groups of surflings with their principal curvatures, and the boundary
//! surflings with their boundary normals (§4.2.1, Fig. 7).
//!
//! **Links.** Surflings whose texlets are grid neighbours (or neighbours across one
//! edge-like cell) are linked when their distance is
//! below `m^S (s_i + s_j) / 2` (`s^SL = (l_X + l_Y) / 2`) and their coplanarity
//! dissimilarity `1 - R_cs` is below `t^S` (read as in [`crate::surfling`]); colour is not
//! used. Links are closed transitively (union-find).
//!
//! **Curvature.** The positions of the surface's texlets are taken into the PCA frame of those
//! positions (origin at the centroid, `w` along the normal toward the sensor) and fitted with
//! `w = a u^2 + b u v + c v^2 + d u + e v + f` by least squares; the principal curvatures are
//! those of this graph at `u = v = 0`, in marr's sign convention (positive where the surface
//! curves away from the normal toward the sensor: `+1/r` on a sphere seen from outside).
//!
//! **Boundary.** A surfling is on the boundary when one of its texlets has a grid neighbour
//! that is off the grid, without depth, without a plane, or a texlet of another surface (or
//! of none); an edge-like neighbour (no texlet because its patch is an edge) is looked
//! through: its own neighbours decide. The boundary normal follows Fig. 7(a-iii): with the
//! nearest boundary surfling `b1` and the nearest `b2` on the other side, `V1 = p_b1 - p_b`,
//! `V2 = p_b - p_b2`, `V'' = V1' + V2'` projected into the surfling plane, `d_b = V'' x z`,
//! signed to point away from the surface (against the direction from the surfling's texlets
//! to their in-surface neighbours).
//!
//! Written by hand: the 6 x 6 normal equations are solved by nalgebra's LU.

use crate::grouping::UnionFind;
use crate::relations::coplanarity;
use crate::surfling::{toward_sensor, SurflingLevel};
use crate::texlet::{CellStatus, TexletLevel};
use crate::EcvError;
use marr_features::eigen::symmetric_eigen3;
use marr_geom::{Matrix3, Point3, SensorModel, UnitVector3, Vector3};
use nalgebra::{Matrix6, Vector6};
use serde::Serialize;

/// Parameters of [`build_surfaces`] (§4.3; the paper gives no values for `m^S`, `t^S`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurfaceParams {
    /// `m^S`: distance factor on the mean surfling size. Neighbouring surflings of seven
    /// texlets are about `l` apart, so 2 admits elongated surflings too.
    pub m_distance: f64,
    /// `t^S`: largest coplanarity dissimilarity `1 - R_cs` of linked surflings (0.1 admits
    /// about 15 degrees between neighbouring surflings).
    pub t_coplanarity: f64,
    /// Fewest texlets for the curvature fit (6 unknowns).
    pub min_texlets_for_curvature: usize,
    /// Support of the curvature fit: texlets within `curvature_support / max(|k1|, |k2|)` of
    /// the centre (module docs; 0 = the whole surface, as the paper).
    pub curvature_support: f64,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        Self {
            m_distance: 2.0,
            t_coplanarity: 0.1,
            min_texlets_for_curvature: 12,
            curvature_support: 0.5,
        }
    }
}

impl SurfaceParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`EcvError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), EcvError> {
        for (name, v) in [
            ("m_distance", self.m_distance),
            ("t_coplanarity", self.t_coplanarity),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(EcvError::InvalidParameter {
                    name,
                    reason: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        if !(self.curvature_support.is_finite() && self.curvature_support >= 0.0) {
            return Err(EcvError::InvalidParameter {
                name: "curvature_support",
                reason: format!("must be finite and >= 0, got {}", self.curvature_support),
            });
        }
        if self.min_texlets_for_curvature < 6 {
            return Err(EcvError::InvalidParameter {
                name: "min_texlets_for_curvature",
                reason: format!(
                    "a quadratic has 6 coefficients, got {}",
                    self.min_texlets_for_curvature
                ),
            });
        }
        Ok(())
    }
}

/// Principal curvatures at a surface's frame centre (1/m; `k1 >= k2`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SurfaceCurvature {
    /// Larger principal curvature (1/m).
    pub k1: f64,
    /// Smaller principal curvature (1/m).
    pub k2: f64,
    /// Direction of `k1` (sensor frame).
    pub dir1: UnitVector3<f64>,
    /// Direction of `k2` (sensor frame).
    pub dir2: UnitVector3<f64>,
}

/// A surface `S^S` (§4.3), sensor frame, metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Surface {
    /// Member surflings (indices into the surfling level), sorted.
    pub surflings: Vec<usize>,
    /// Texlets of the member surflings.
    pub texlet_count: usize,
    /// Centroid of those texlets (the origin of the local frame).
    pub centroid: Point3<f64>,
    /// Local `u` axis (largest extent).
    pub u_axis: UnitVector3<f64>,
    /// Local `v` axis.
    pub v_axis: UnitVector3<f64>,
    /// Local `w` axis: the surface normal at the centre, toward the sensor.
    pub normal: UnitVector3<f64>,
    /// `[a, b, c, d, e, f]` of `w = a u^2 + b u v + c v^2 + d u + e v + f` (metres).
    pub quadratic: Option<[f64; 6]>,
    /// RMS residual of the quadratic fit (metres).
    pub rms_residual_m: Option<f64>,
    /// Principal curvatures at the centre.
    pub curvature: Option<SurfaceCurvature>,
    /// Mean colour of the members (sRGB 0-255), if there is colour.
    pub color: Option<[f64; 3]>,
    /// Member surflings on the boundary.
    pub boundary_surflings: Vec<usize>,
}

/// The surface level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurfaceLevel {
    /// Surfaces, ordered by their smallest surfling.
    pub surfaces: Vec<Surface>,
    /// Links `(i, j)` between surflings, `i < j`.
    pub links: Vec<(usize, usize)>,
}

/// Principal curvatures of the graph `w(u, v)` at the origin from its derivatives there, in
/// marr's convention for the normal `(-w_u, -w_v, 1)` (positive where the graph bends away
/// from it). Returns `(k1, k2, dir1, dir2)` with directions as `(du, dv)` tangent coordinates.
fn graph_curvature(
    fu: f64,
    fv: f64,
    fuu: f64,
    fuv: f64,
    fvv: f64,
) -> (f64, f64, [f64; 2], [f64; 2]) {
    let wn = (1.0 + fu * fu + fv * fv).sqrt();
    let (e, f, g) = (1.0 + fu * fu, fu * fv, 1.0 + fv * fv);
    let (l, m, n) = (fuu / wn, fuv / wn, fvv / wn);
    // Shape operator S = I^-1 II, negated for marr's sign.
    let det_i = e * g - f * f;
    let s = [
        [-(g * l - f * m) / det_i, -(g * m - f * n) / det_i],
        [-(e * m - f * l) / det_i, -(e * n - f * m) / det_i],
    ];
    let h = 0.5 * (s[0][0] + s[1][1]);
    let k = s[0][0] * s[1][1] - s[0][1] * s[1][0];
    let disc = (h * h - k).max(0.0).sqrt();
    let (k1, k2) = (h + disc, h - disc);
    let dir = |kk: f64| {
        // (S - k I) x = 0.
        let a = [s[0][0] - kk, s[0][1]];
        let b = [s[1][0], s[1][1] - kk];
        let (x, y) = if a[0].abs() + a[1].abs() >= b[0].abs() + b[1].abs() {
            (-a[1], a[0])
        } else {
            (-b[1], b[0])
        };
        let len = x.hypot(y);
        if len < 1e-15 {
            [1.0, 0.0]
        } else {
            [x / len, y / len]
        }
    };
    let d1 = dir(k1);
    let mut d2 = dir(k2);
    if disc < 1e-12 {
        d2 = [-d1[1], d1[0]];
    }
    (k1, k2, d1, d2)
}

type QuadraticFit = (
    Point3<f64>,
    [Vector3<f64>; 3],
    [f64; 6],
    f64,
    SurfaceCurvature,
);

/// The quadratic fit on a support shrunk to `support / max|k|` around the centre, repeated
/// until the support holds every remaining point (at most four rounds) or would hold fewer
/// than `min_points`.
fn fit_quadratic_local(
    points: &[Point3<f64>],
    sensor: &SensorModel,
    support: f64,
    min_points: usize,
) -> Option<QuadraticFit> {
    let mut fit = fit_quadratic(points, sensor)?;
    if support <= 0.0 {
        return Some(fit);
    }
    let mut kept = points.len();
    for _ in 0..4 {
        let kmax = fit.4.k1.abs().max(fit.4.k2.abs());
        if kmax <= 0.0 {
            break;
        }
        let radius = support / kmax;
        let c = fit.0;
        let w = fit.1[2];
        let sub: Vec<Point3<f64>> = points
            .iter()
            .filter(|p| {
                let d = *p - c;
                (d - w * d.dot(&w)).norm() <= radius
            })
            .copied()
            .collect();
        if sub.len() < min_points || sub.len() == kept {
            break;
        }
        kept = sub.len();
        match fit_quadratic(&sub, sensor) {
            Some(f) => fit = f,
            None => break,
        }
    }
    Some(fit)
}

/// Fits the quadratic and its curvature to points (module docs). `None` when the points do
/// not determine a quadratic.
fn fit_quadratic(points: &[Point3<f64>], sensor: &SensorModel) -> Option<QuadraticFit> {
    let n = points.len() as f64;
    let c = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - c;
        cov += d * d.transpose();
    }
    let e = symmetric_eigen3(&(cov / n));
    let centroid = Point3::from(c);
    let w_axis = toward_sensor(sensor, &centroid, e.vectors[0]);
    let u_axis = e.vectors[2];
    let v_axis = w_axis.cross(&u_axis);
    let mut ata = Matrix6::<f64>::zeros();
    let mut atb = Vector6::<f64>::zeros();
    let rows: Vec<(Vector6<f64>, f64)> = points
        .iter()
        .map(|p| {
            let d = p.coords - c;
            let (u, v, w) = (d.dot(&u_axis), d.dot(&v_axis), d.dot(&w_axis));
            (Vector6::new(u * u, u * v, v * v, u, v, 1.0), w)
        })
        .collect();
    for (a, w) in &rows {
        ata += a * a.transpose();
        atb += a * *w;
    }
    let q = ata.lu().solve(&atb)?;
    if !q.iter().all(|v| v.is_finite()) {
        return None;
    }
    let rms = (rows
        .iter()
        .map(|(a, w)| (a.dot(&q) - w).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let (k1, k2, d1, d2) = graph_curvature(q[3], q[4], 2.0 * q[0], q[1], 2.0 * q[2]);
    let lift = |d: [f64; 2]| {
        let t = u_axis * d[0] + v_axis * d[1] + w_axis * (q[3] * d[0] + q[4] * d[1]);
        UnitVector3::new_normalize(t)
    };
    Some((
        centroid,
        [u_axis, v_axis, w_axis],
        [q[0], q[1], q[2], q[3], q[4], q[5]],
        rms,
        SurfaceCurvature {
            k1,
            k2,
            dir1: lift(d1),
            dir2: lift(d2),
        },
    ))
}

/// Builds the surfaces of a surfling level (module docs), sets each surfling's `surface`,
/// `boundary` and `boundary_normal`.
///
/// # Errors
/// [`EcvError::InvalidParameter`] for bad parameters.
pub fn build_surfaces(
    texlets: &TexletLevel,
    surflings: &mut SurflingLevel,
    sensor: &SensorModel,
    params: &SurfaceParams,
) -> Result<SurfaceLevel, EcvError> {
    params.validate()?;
    let sl = &surflings.surflings;
    // Candidate pairs: surflings with neighbouring texlets, also across one edge-like cell
    // (a colour edge leaves a row of cells without texlets between two surflings of one
    // surface; colour is not a surface criterion).
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    let mut push = |a: Option<usize>, b: Option<usize>| {
        if let (Some(a), Some(b)) = (a, b) {
            if a != b {
                pairs.push((a.min(b), a.max(b)));
            }
        }
    };
    for t in &texlets.texlets {
        for n in texlets.grid.neighbors(t.cell) {
            match texlets.cell_status[n] {
                CellStatus::Texlet(j) => push(t.surfling, texlets.texlets[j].surfling),
                CellStatus::EdgeLike => {
                    for m in texlets.grid.neighbors(n) {
                        if let CellStatus::Texlet(j) = texlets.cell_status[m] {
                            push(t.surfling, texlets.texlets[j].surfling);
                        }
                    }
                }
                _ => {}
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let links: Vec<(usize, usize)> = pairs
        .into_iter()
        .filter(|&(i, j)| {
            let (a, b) = (&sl[i], &sl[j]);
            let d = (a.position - b.position).norm();
            d < params.m_distance * 0.5 * (a.mean_size_m() + b.mean_size_m())
                && 1.0 - coplanarity(&a.position, &a.normal, &b.position, &b.normal)
                    < params.t_coplanarity
        })
        .collect();
    let mut uf = UnionFind::new(sl.len());
    for &(i, j) in &links {
        uf.union(i, j);
    }
    let sets = uf.sets();
    let mut surface_of_surfling = vec![0usize; sl.len()];
    for (k, s) in sets.iter().enumerate() {
        for &i in s {
            surface_of_surfling[i] = k;
        }
    }
    let surface_of_texlet = |t: usize| texlets.texlets[t].surfling.map(|s| surface_of_surfling[s]);
    let mut surfaces = Vec::with_capacity(sets.len());
    for (k, members) in sets.iter().enumerate() {
        let tex: Vec<usize> = members
            .iter()
            .flat_map(|&s| sl[s].texlets.iter().copied())
            .collect();
        let points: Vec<Point3<f64>> = tex.iter().map(|&t| texlets.texlets[t].position).collect();
        let color = members
            .iter()
            .map(|&s| sl[s].color)
            .collect::<Option<Vec<_>>>()
            .map(|cs| {
                let tot: usize = members.iter().map(|&s| sl[s].texlets.len()).sum();
                let mut acc = [0.0; 3];
                for (c, &s) in cs.iter().zip(members) {
                    for q in 0..3 {
                        acc[q] += c[q] * sl[s].texlets.len() as f64;
                    }
                }
                acc.map(|v| v / tot as f64)
            });
        let fit = (points.len() >= params.min_texlets_for_curvature)
            .then(|| {
                fit_quadratic_local(
                    &points,
                    sensor,
                    params.curvature_support,
                    params.min_texlets_for_curvature,
                )
            })
            .flatten();
        let (centroid, axes, quadratic, rms, curvature) = match fit {
            Some((c, ax, q, r, cu)) => (c, ax, Some(q), Some(r), Some(cu)),
            None => {
                let s0 = &sl[members[0]];
                let c = Point3::from(
                    points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64,
                );
                (
                    c,
                    [
                        s0.x_axis.into_inner(),
                        s0.y_axis.into_inner(),
                        s0.normal.into_inner(),
                    ],
                    None,
                    None,
                    None,
                )
            }
        };
        // Boundary surflings.
        let mut boundary = Vec::new();
        for &s in members {
            let is_boundary = sl[s].texlets.iter().any(|&t| {
                let cell = texlets.texlets[t].cell;
                let outside = |n: usize| match texlets.cell_status[n] {
                    CellStatus::Texlet(j) => surface_of_texlet(j) != Some(k),
                    CellStatus::NoDepth | CellStatus::NoPlane => true,
                    CellStatus::EdgeLike => false,
                };
                texlets.grid.on_border(cell)
                    || texlets
                        .grid
                        .neighbors(cell)
                        .any(|n| match texlets.cell_status[n] {
                            CellStatus::EdgeLike => {
                                texlets.grid.on_border(n) || texlets.grid.neighbors(n).any(outside)
                            }
                            _ => outside(n),
                        })
            });
            if is_boundary {
                boundary.push(s);
            }
        }
        surfaces.push(Surface {
            surflings: members.clone(),
            texlet_count: tex.len(),
            centroid,
            u_axis: UnitVector3::new_normalize(axes[0]),
            v_axis: UnitVector3::new_normalize(axes[1]),
            normal: UnitVector3::new_normalize(axes[2]),
            quadratic,
            rms_residual_m: rms,
            curvature,
            color,
            boundary_surflings: boundary,
        });
    }
    // Boundary normals.
    let mut normals: Vec<(usize, Option<UnitVector3<f64>>)> = Vec::new();
    for (k, surf) in surfaces.iter().enumerate() {
        for &b in &surf.boundary_surflings {
            let me = &sl[b];
            let z = me.normal.into_inner();
            // Inward: from the surfling's texlets toward their in-surface neighbours.
            let mut inward = Vector3::zeros();
            for &t in &me.texlets {
                let tt = &texlets.texlets[t];
                for n in texlets.grid.neighbors(tt.cell) {
                    if let CellStatus::Texlet(j) = texlets.cell_status[n] {
                        if surface_of_texlet(j) == Some(k) {
                            inward += texlets.texlets[j].position - tt.position;
                        }
                    }
                }
            }
            if inward.norm() < 1e-12 {
                inward = surf.centroid - me.position;
            }
            let mut near: Vec<(f64, usize)> = surf
                .boundary_surflings
                .iter()
                .filter(|&&o| o != b)
                .map(|&o| ((sl[o].position - me.position).norm(), o))
                .collect();
            near.sort_by(|x, y| x.0.total_cmp(&y.0));
            let tangent = match near.first() {
                Some(&(_, b1)) => {
                    let v1 = (sl[b1].position - me.position).normalize();
                    let b2 = near
                        .iter()
                        .skip(1)
                        .find(|(_, o)| (sl[*o].position - me.position).dot(&v1) < 0.0);
                    match b2 {
                        Some(&(_, b2)) => {
                            let v2 = (me.position - sl[b2].position).normalize();
                            v1 + v2
                        }
                        None => v1,
                    }
                }
                None => inward.cross(&z),
            };
            let vp = tangent - z * tangent.dot(&z);
            let mut d = vp.cross(&z);
            if d.dot(&inward) > 0.0 {
                d = -d;
            }
            let n = d.norm();
            normals.push((b, (n > 1e-12).then(|| UnitVector3::new_normalize(d))));
        }
    }
    for (s, &k) in surface_of_surfling.iter().enumerate() {
        surflings.surflings[s].surface = Some(k);
    }
    for (b, n) in normals {
        surflings.surflings[b].boundary = true;
        surflings.surflings[b].boundary_normal = n;
    }
    Ok(SurfaceLevel { surfaces, links })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn graph_curvature_of_a_paraboloid_and_a_cylinder() {
        // w = -(u^2 / r1 + v^2 / r2) / 2 bends away from +w: k = 1/r1, 1/r2.
        let (k1, k2, d1, _) = graph_curvature(0.0, 0.0, -1.0 / 0.2, 0.0, -1.0 / 0.5);
        assert!((k1 - 5.0).abs() < 1e-12 && (k2 - 2.0).abs() < 1e-12);
        assert!(d1[0].abs() > 0.999, "k1 along u: {d1:?}");
        let (k1, k2, _, d2) = graph_curvature(0.0, 0.0, 0.0, 0.0, 4.0);
        assert!(k1.abs() < 1e-12 && (k2 + 4.0).abs() < 1e-12);
        assert!(d2[1].abs() > 0.999);
    }

    #[test]
    fn quadratic_fit_recovers_a_sampled_sphere_cap() {
        let r = 0.3;
        let mut pts = Vec::new();
        for i in -5..=5 {
            for j in -5..=5 {
                let (x, y) = (i as f64 * 0.01, j as f64 * 0.01);
                pts.push(Point3::new(x, y, 1.0 - (r * r - x * x - y * y).sqrt() + r));
            }
        }
        let sensor = SensorModel::Pinhole(marr_geom::PinholeIntrinsics::PRIMESENSE);
        let (_, _, _, rms, cu) = fit_quadratic(&pts, &sensor).unwrap();
        // A quadratic misses the sphere's quartic term u^4 / (8 r^3): over this +-5 cm cap
        // the fitted curvature is 1.3 % high (measured 3.376 against 3.333); 2 % bounds it.
        assert!(
            (cu.k1 - 1.0 / r).abs() < 0.02 / r,
            "k1 {} vs {}",
            cu.k1,
            1.0 / r
        );
        assert!(
            (cu.k2 - 1.0 / r).abs() < 0.02 / r,
            "k2 {} vs {}",
            cu.k2,
            1.0 / r
        );
        assert!(rms < 2e-4, "rms {rms}");
    }
}
