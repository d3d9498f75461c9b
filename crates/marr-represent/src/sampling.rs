//! Surface points and normals at a chosen resolution (seed 000, "Surface points and normals
//! representation", Fig. 6): polygon interior sampling along scan lines, with normals
//! interpolated from the vertex normals.
//!
//! Each triangle is filled along scan lines in its own plane: a frame with `u` along its
//! shortest edge and `v = n x u`, rows at `v = (j + o_v) h`, and points on a
//! row at `u = (i + o_u) h` inside the row's span (`h` = [`SamplingParams::resolution_m`]).
//! The lattice offsets `(o_u, o_v)` in `[0, 1)` are drawn per face from a hash of
//! `(seed, face index)`: a lattice shifted by a uniform random offset puts, in expectation,
//! exactly `area / h^2` points in any region, so the count is unbiased whatever the
//! triangle size (a fixed offset would give tiny triangles no points at all, or one each).
//!
//! **No duplicates across shared edges:** a point is kept only when it lies strictly inside
//! its triangle (all three barycentric coordinates > 0); open triangle interiors of a valid
//! mesh are disjoint, so no point is produced twice. Lattice points exactly on an edge (a
//! measure-zero event under the random offsets) are dropped by both faces.
//!
//! The normal at a point is the barycentric interpolation of the mesh's vertex normals,
//! renormalised (the seed interpolates "normals of the adjacent vertices"); without vertex
//! normals, or where the interpolation vanishes, the face normal. Each point carries the
//! face label (or the face index when the mesh has no labels).
//!
//! Written by hand: scan-line filling of a triangle is a few lines; no crate does it on
//! marr's types.

use marr_geom::{GeomError, Point3, PointCloud, TriangleMesh, Vector3};
use serde::{Deserialize, Serialize};

/// Errors of [`sample_surface`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SamplingError {
    /// The mesh is invalid.
    #[error("invalid mesh: {0}")]
    Geom(#[from] GeomError),
    /// A parameter is out of range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The requested resolution would produce more points than allowed.
    #[error("sampling area {area_m2} m^2 at {resolution_m} m would give about {expected} points, above max_points {max_points}")]
    TooManyPoints {
        /// Mesh area (m^2).
        area_m2: f64,
        /// Requested spacing (m).
        resolution_m: f64,
        /// Expected point count.
        expected: f64,
        /// The limit.
        max_points: usize,
    },
}

/// Parameters of [`sample_surface`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SamplingParams {
    /// Spacing of the scan lines and of the points along them (metres). Default 2.54 mm,
    /// the 0.1-inch resolution of seed 000 Fig. 6a.
    pub resolution_m: f64,
    /// Seed of the per-face lattice offsets.
    pub seed: u64,
    /// Refuse to produce more than this many points (expected count `area / h^2`).
    /// Default 50,000,000.
    pub max_points: usize,
}

impl Default for SamplingParams {
    fn default() -> Self {
        Self {
            resolution_m: 0.1 * 0.0254,
            seed: 0,
            max_points: 50_000_000,
        }
    }
}

impl SamplingParams {
    /// Checks the resolution is finite and positive.
    ///
    /// # Errors
    /// [`SamplingError::InvalidParameter`].
    pub fn validate(&self) -> Result<(), SamplingError> {
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return Err(SamplingError::InvalidParameter {
                name: "resolution_m",
                reason: format!("{} is not finite and positive", self.resolution_m),
            });
        }
        Ok(())
    }
}

/// Result of [`sample_surface`].
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceSamples {
    /// The points with unit normals and labels (face label, or face index without labels).
    pub cloud: PointCloud,
    /// The face each point was sampled on.
    pub face_of_point: Vec<u32>,
    /// Surface area each point stands for (m^2): `resolution_m^2`.
    pub area_per_point: f64,
}

/// SplitMix64: a well-mixed 64-bit hash of `x`.
fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

fn unit_from_bits(x: u64) -> f64 {
    (x >> 11) as f64 / (1u64 << 53) as f64
}

/// Samples the mesh surface along scan lines (see the module doc).
///
/// # Errors
/// [`SamplingError::Geom`], [`SamplingError::InvalidParameter`],
/// [`SamplingError::TooManyPoints`].
///
/// # Example
/// ```
/// use marr_geom::{Point3, TriangleMesh};
/// use marr_represent::sampling::{sample_surface, SamplingParams};
/// let square = TriangleMesh::try_new(
///     vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0),
///          Point3::new(1.0, 1.0, 0.0), Point3::new(0.0, 1.0, 0.0)],
///     vec![[0, 1, 2], [0, 2, 3]],
/// ).unwrap();
/// let s = sample_surface(&square, &SamplingParams { resolution_m: 0.01, ..Default::default() }).unwrap();
/// assert!((s.cloud.len() as f64 - 10_000.0).abs() < 300.0);
/// ```
pub fn sample_surface(
    mesh: &TriangleMesh,
    params: &SamplingParams,
) -> Result<SurfaceSamples, SamplingError> {
    params.validate()?;
    mesh.validate()?;
    let h = params.resolution_m;
    let area = mesh.area();
    let expected = area / (h * h);
    if !expected.is_finite() || expected > params.max_points as f64 {
        return Err(SamplingError::TooManyPoints {
            area_m2: area,
            resolution_m: h,
            expected,
            max_points: params.max_points,
        });
    }
    let cap = (expected * 1.1) as usize + 16;
    let mut points = Vec::with_capacity(cap);
    let mut normals = Vec::with_capacity(cap);
    let mut labels = Vec::with_capacity(cap);
    let mut face_of_point = Vec::with_capacity(cap);
    for (f, face) in mesh.faces.iter().enumerate() {
        // Rotate the corners (keeping their orientation) so that the scan lines run along
        // the shortest edge: a sliver is then crossed by many short rows instead of being
        // hit or missed whole by one long row, which keeps the count's variance low.
        let tri = mesh.triangle(f);
        let len = |k: usize| (tri[(k + 1) % 3] - tri[k]).norm_squared();
        let r = (0..3).fold(0, |best, k| if len(k) < len(best) { k } else { best });
        let corner = [r, (r + 1) % 3, (r + 2) % 3];
        let [p0, p1, p2] = corner.map(|k| tri[k]);
        let cross = (p1 - p0).cross(&(p2 - p0));
        let twice = cross.norm();
        let e01 = (p1 - p0).norm();
        if !(twice.is_finite() && twice > 0.0 && e01 > 0.0) {
            continue;
        }
        let n = cross / twice;
        let u = (p1 - p0) / e01;
        let v = n.cross(&u);
        // Local 2D corners: (0, 0), (l, 0), (x2, y2) with y2 > 0.
        let l = e01;
        let (x2, y2) = ((p2 - p0).dot(&u), (p2 - p0).dot(&v));
        if y2.is_nan() || y2 <= 0.0 {
            continue;
        }
        let bits = splitmix64(params.seed ^ splitmix64(f as u64));
        let (ou, ov) = (unit_from_bits(bits), unit_from_bits(splitmix64(bits)));
        let vn = mesh
            .vertex_normals
            .as_ref()
            .map(|vn| corner.map(|k| vn[face[k] as usize]));
        let label = mesh.face_labels.as_ref().map_or(f as u32, |ls| ls[f]);
        let area2 = l * y2; // twice the area in local coordinates
        let mut j = 0i64;
        loop {
            let y = (j as f64 + ov) * h;
            if y >= y2 {
                break;
            }
            j += 1;
            if y <= 0.0 {
                continue;
            }
            let t = y / y2;
            let (xl, xr) = (x2 * t, l + (x2 - l) * t);
            let i0 = (xl / h - ou).floor() as i64;
            let i1 = (xr / h - ou).ceil() as i64;
            for i in i0..=i1 {
                let x = (i as f64 + ou) * h;
                // Barycentric coordinates in the local frame.
                let b2 = y / y2;
                let b1 = (x * y2 - y * x2) / area2;
                let b0 = 1.0 - b1 - b2;
                if !(b0 > 0.0 && b1 > 0.0 && b2 > 0.0) {
                    continue;
                }
                let p: Point3<f64> = p0 + u * x + v * y;
                let normal = vn
                    .map(|[na, nb, nc]| na * b0 + nb * b1 + nc * b2)
                    .filter(|m: &Vector3<f64>| m.norm() > 1e-12 && m.iter().all(|c| c.is_finite()))
                    .map_or(n, |m| m.normalize());
                points.push(p);
                normals.push(normal);
                labels.push(label);
                face_of_point.push(f as u32);
            }
        }
    }
    Ok(SurfaceSamples {
        cloud: PointCloud {
            points,
            normals: Some(normals),
            labels: Some(labels),
            ..Default::default()
        },
        face_of_point,
        area_per_point: h * h,
    })
}

/// Samples of a parametric (B-spline / NURBS) surface taken from the surface itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ParametricSamples {
    /// Points (metres) with the exact unit normals `su x sv`; a scalar field `area` holds
    /// the surface area each point stands for (m^2), `k1` and `k2` the exact principal
    /// curvatures (1/m).
    pub cloud: PointCloud,
    /// The `(u, v)` parameters of each point.
    pub parameters: Vec<[f64; 2]>,
    /// Grid size in u and v.
    pub grid: [usize; 2],
}

/// Parameters at which the chord length along an iso-curve is uniform: `n + 1` values from
/// `t0` to `t1`, placed by inverting the cumulative chord length of a fine polyline.
fn arc_length_parameters(
    t0: f64,
    t1: f64,
    n: usize,
    point: impl Fn(f64) -> Point3<f64>,
) -> (Vec<f64>, f64) {
    const FINE: usize = 512;
    let ts: Vec<f64> = (0..=FINE)
        .map(|i| t0 + (t1 - t0) * i as f64 / FINE as f64)
        .collect();
    let mut cum = vec![0.0; FINE + 1];
    for i in 1..=FINE {
        cum[i] = cum[i - 1] + (point(ts[i]) - point(ts[i - 1])).norm();
    }
    let total = cum[FINE];
    if !(total.is_finite() && total > 0.0) || n == 0 {
        return (
            (0..=n)
                .map(|i| t0 + (t1 - t0) * i as f64 / n.max(1) as f64)
                .collect(),
            total,
        );
    }
    let mut out = Vec::with_capacity(n + 1);
    let mut j = 0;
    for i in 0..=n {
        let s = total * i as f64 / n as f64;
        while j + 1 < FINE && cum[j + 1] < s {
            j += 1;
        }
        let span = cum[j + 1] - cum[j];
        let f = if span > 0.0 {
            ((s - cum[j]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(ts[j] + f * (ts[j + 1] - ts[j]));
    }
    (out, total)
}

/// Surface points and normals of a B-spline / NURBS surface at a chosen resolution, taken
/// from the surface directly (seed 000: points and normals "from the B-spline" rather than
/// from its polygons): a grid whose spacing along the middle u and v iso-curves is
/// `resolution_m` of arc length, with exact positions, normals and principal curvatures.
///
/// The grid is uniform in arc length along the two middle iso-curves only; where the
/// parameterisation stretches elsewhere the spacing varies, and each point's `area` scalar
/// (`|su x sv| du dv`) says how much surface it stands for.
///
/// # Errors
/// [`SamplingError::InvalidParameter`] for a bad resolution,
/// [`SamplingError::TooManyPoints`] when the grid would exceed `max_points`.
pub fn sample_parametric<S: marr_geom::nurbs::ParametricSurface>(
    surface: &S,
    params: &SamplingParams,
) -> Result<ParametricSamples, SamplingError> {
    params.validate()?;
    let ([u0, u1], [v0, v1]) = surface.domain();
    let (um, vm) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
    let (_, lu) = arc_length_parameters(u0, u1, 1, |u| surface.eval(u, vm));
    let (_, lv) = arc_length_parameters(v0, v1, 1, |v| surface.eval(um, v));
    let h = params.resolution_m;
    let (nu, nv) = ((lu / h).ceil().max(1.0), (lv / h).ceil().max(1.0));
    let expected = (nu + 1.0) * (nv + 1.0);
    if !expected.is_finite() || expected > params.max_points as f64 {
        return Err(SamplingError::TooManyPoints {
            area_m2: lu * lv,
            resolution_m: h,
            expected,
            max_points: params.max_points,
        });
    }
    let (us, _) = arc_length_parameters(u0, u1, nu as usize, |u| surface.eval(u, vm));
    let (vs, _) = arc_length_parameters(v0, v1, nv as usize, |v| surface.eval(um, v));
    let step = |t: &[f64], i: usize| {
        let a = if i == 0 {
            t[0]
        } else {
            0.5 * (t[i - 1] + t[i])
        };
        let b = if i + 1 == t.len() {
            t[i]
        } else {
            0.5 * (t[i] + t[i + 1])
        };
        b - a
    };
    let n = us.len() * vs.len();
    let (mut points, mut normals, mut area, mut k1, mut k2, mut uv) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for (j, &v) in vs.iter().enumerate() {
        for (i, &u) in us.iter().enumerate() {
            let d = surface.derivatives(u, v);
            let cross = d.su.cross(&d.sv);
            let scale = (d.su.norm() + d.sv.norm()).powi(2);
            // At a singular point of the parameterisation (the pole of a sphere of
            // revolution) `su x sv` is rounding noise: take the limit normal from a point
            // nudged 1e-7 of the domain toward its centre.
            let (un, vn) = if cross.norm() <= 1e-12 * scale {
                (
                    u + 1e-7 * (um - u).signum() * (u1 - u0),
                    v + 1e-7 * (vm - v).signum() * (v1 - v0),
                )
            } else {
                (u, v)
            };
            let pc = surface.principal_curvatures(un, vn);
            points.push(d.p);
            normals.push(surface.normal(un, vn));
            area.push(cross.norm() * step(&us, i) * step(&vs, j));
            k1.push(pc.k1);
            k2.push(pc.k2);
            uv.push([u, v]);
        }
    }
    let mut cloud = PointCloud::from_points(points);
    cloud.normals = Some(normals);
    cloud.scalars = vec![
        marr_geom::ScalarField::new("area", area),
        marr_geom::ScalarField::new("k1", k1),
        marr_geom::ScalarField::new("k2", k2),
    ];
    Ok(ParametricSamples {
        cloud,
        parameters: uv,
        grid: [us.len(), vs.len()],
    })
}

#[cfg(test)]
mod parametric_tests {
    use super::*;
    use marr_geom::nurbs::construct;

    #[test]
    fn nurbs_sphere_samples_are_exact_and_cover_its_area() {
        let r = 0.05;
        let sphere = construct::sphere(Point3::new(0.1, -0.2, 0.3), r).unwrap();
        let s = sample_parametric(
            &sphere,
            &SamplingParams {
                resolution_m: 0.002,
                ..Default::default()
            },
        )
        .unwrap();
        let c = Point3::new(0.1, -0.2, 0.3);
        let mut worst: f64 = 0.0;
        let mut singular = 0;
        for (p, n) in s.cloud.points.iter().zip(s.cloud.normals.as_ref().unwrap()) {
            assert!(
                ((p - c).norm() - r).abs() < 1e-12,
                "points lie on the sphere"
            );
            if n.norm() > 0.5 {
                let e = (n - (p - c) / r).norm();
                worst = worst.max(e);
            } else {
                singular += 1;
            }
        }
        assert_eq!(singular, 0, "poles get their limit normal");
        // Away from the poles the normal is exact to rounding; the limit normal at the poles
        // is taken 1e-7 of the domain away: measured 3e-7.
        assert!(worst < 1e-5, "exact outward normals: worst {worst}");
        let area: f64 = s.cloud.scalar("area").unwrap().values.iter().sum();
        let truth = 4.0 * std::f64::consts::PI * r * r;
        // Midpoint-rule area of a 2 mm grid on a 5 cm sphere: measured 0.05% off.
        assert!(
            (area - truth).abs() < 0.01 * truth,
            "area {area} vs {truth}"
        );
        let k: Vec<f64> = s
            .cloud
            .scalar("k1")
            .unwrap()
            .values
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        let bad = k.iter().filter(|v| (*v - 1.0 / r).abs() > 1e-6 / r).count();
        let worst = k
            .iter()
            .map(|v| (v - 1.0 / r).abs() * r)
            .fold(0.0, f64::max);
        // Exact to 1e-6 relative away from the poles; on the rows next to the two poles the
        // fundamental forms of the revolved rational arc are ill-conditioned. Measured
        // 2026-12-13: 169 of 12,720 samples above 1e-6, worst 3.2% (at a pole).
        assert!(
            bad * 50 < k.len() && worst < 0.05,
            "k1 = 1/r from the B-spline: {bad} bad, worst {worst}"
        );
    }

    #[test]
    fn resolution_controls_the_count_and_is_validated() {
        let cyl = construct::cylinder(Point3::origin(), Vector3::z_axis(), 0.02, 0.1).unwrap();
        let a = sample_parametric(
            &cyl,
            &SamplingParams {
                resolution_m: 0.004,
                ..Default::default()
            },
        )
        .unwrap();
        let b = sample_parametric(
            &cyl,
            &SamplingParams {
                resolution_m: 0.002,
                ..Default::default()
            },
        )
        .unwrap();
        let ratio = b.cloud.len() as f64 / a.cloud.len() as f64;
        assert!(
            (3.0..5.0).contains(&ratio),
            "halving the spacing about quadruples the count: {ratio}"
        );
        assert!(sample_parametric(
            &cyl,
            &SamplingParams {
                resolution_m: 0.0,
                ..Default::default()
            }
        )
        .is_err());
        assert!(matches!(
            sample_parametric(
                &cyl,
                &SamplingParams {
                    resolution_m: 1e-7,
                    max_points: 1000,
                    ..Default::default()
                }
            ),
            Err(SamplingError::TooManyPoints { .. })
        ));
    }
}
