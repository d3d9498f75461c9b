//! The edge domain for RGB-D (§3): 2D edge primitives from the colour image, 3D edge
//! primitives from the depth beside them (occluding edges where the depth jumps), and
//! contours by linking.
//!
//! **2D edge primitives** `π^e = (G^e, A^e, Σ^e, B^e)` are made at the grid cells the texture
//! test found edge-like (intrinsic dimensionality i1D, [`crate::texlet`]), so the two domains
//! share one hexagonal grid. In the patch, the edge is the line through the gradient-energy
//! weighted centroid of the pixels, across the dominant gradient direction (the structure
//! tensor's major eigenvector); the primitive's position is the point of that line nearest the
//! cell centre, its direction `d^e` the line's (sign: the brighter side on the right, image
//! axes). The colours `c^l`, `c^r` are the mean colours of samples 1.5-3.5 px to the left
//! and right of the line within 3 px along it, `c^m`
//! that of the samples on it. The paper's
//! phase comes from quadrature filters (its reference [16, 42]); marr classifies the grey
//! profile across the line instead: a step (`ω = ±π/2`, `+` dark to bright left to right) when
//! the middle band lies between the sides, a line (`ω = 0` bright, `π` dark) when it lies
//! beyond both. The confidence `B^e` is the i1D confidence. The 4 x 4 covariance is not
//! computed (absent).
//!
//! **3D edge primitives** `Π^E`: each side's depth at the line, from the median depths at
//! 1.5-4.5 px beside it extrapolated linearly to the line (so that slanted surfaces show no
//! jump). When the sides differ by more than `jump_sigmas` standard deviations of the depth
//! noise (and at least `min_jump_m`), the edge is **occluding**: it lies on the nearer side's
//! surface. Otherwise it is a **surface** edge (texture or orientation change) at the mean
//! depth. The direction is that of the back-projected points 3 px along the line on either
//! side. A side without depth leaves the primitive 2D only.
//!
//! **Contours** `Ψ^C`: 3D edge primitives in neighbouring (or next-but-one) grid cells are
//! linked when their directions agree within `link_angle_rad` and the line joining them runs
//! along both within the same angle; linked sets of at least `min_primitives` primitives are
//! contours, with the PCA line of the member positions (centroid and direction), their length
//! along it, and the mean colours and phase.
//!
//! Written by hand from the paper's definitions (the linking is union-find).

use crate::grouping::UnionFind;
use crate::noise::KinectNoise;
use crate::texlet::{CellStatus, TexletLevel};
use crate::EcvError;
use marr_features::eigen::symmetric_eigen3;
use marr_geom::median::median_upper;
use marr_geom::{Matrix3, Point3, RangeImage, UnitVector3, Vector3};
use serde::Serialize;

/// Parameters of [`extract_edges`] (the paper gives none of these values).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EdgeParams {
    /// Patch radius (pixels), as the texlets'.
    pub patch_radius_px: f64,
    /// A depth jump across the edge over this many noise standard deviations is occluding.
    pub jump_sigmas: f64,
    /// ... and at least this many metres.
    pub min_jump_m: f64,
    /// Depth noise model.
    pub noise: KinectNoise,
    /// Largest angle between linked primitives and their joining line (radians).
    pub link_angle_rad: f64,
    /// Fewest primitives in a contour.
    pub min_primitives: usize,
}

impl Default for EdgeParams {
    fn default() -> Self {
        Self {
            patch_radius_px: 6.0,
            jump_sigmas: 6.0,
            min_jump_m: 0.02,
            noise: KinectNoise::default(),
            link_angle_rad: 25f64.to_radians(),
            min_primitives: 3,
        }
    }
}

impl EdgeParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`EcvError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), EcvError> {
        for (name, v) in [
            ("patch_radius_px", self.patch_radius_px),
            ("jump_sigmas", self.jump_sigmas),
            ("link_angle_rad", self.link_angle_rad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(EcvError::InvalidParameter {
                    name,
                    reason: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        if !(self.min_jump_m.is_finite() && self.min_jump_m >= 0.0) {
            return Err(EcvError::InvalidParameter {
                name: "min_jump_m",
                reason: format!("must be >= 0, got {}", self.min_jump_m),
            });
        }
        self.noise.validate()
    }
}

/// What a 3D edge primitive separates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeKind {
    /// The depth jumps across it: the nearer surface occludes the farther one.
    Occluding,
    /// The depth is continuous: a texture or colour edge, or a fold, on one surface.
    Surface,
}

/// A 2D edge primitive `π^e` with its 3D primitive `Π^E` when the depth allows one.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EdgePrimitive {
    /// The grid cell.
    pub cell: usize,
    /// Sub-pixel position on the edge line `(x, y)` (pixels).
    pub pixel: [f64; 2],
    /// Unit direction in the image `(d1, d2)`; the brighter side is on the right.
    pub direction_2d: [f64; 2],
    /// Phase `ω` in `[-pi, pi)`: `±pi/2` step, `0` bright line, `pi` dark line (module docs).
    pub phase: f64,
    /// Mean colour left of the edge (sRGB 0-255).
    pub color_left: [f64; 3],
    /// Mean colour on the edge (within one pixel of the line).
    pub color_middle: [f64; 3],
    /// Mean colour right of the edge.
    pub color_right: [f64; 3],
    /// Confidence `B^e` (the i1D confidence).
    pub confidence: f64,
    /// 3D position (sensor frame, metres), when there is depth.
    pub position: Option<Point3<f64>>,
    /// 3D direction (sensor frame), when there is depth on the line.
    pub direction: Option<UnitVector3<f64>>,
    /// Occluding or surface edge, when there is depth on both sides.
    pub kind: Option<EdgeKind>,
    /// Depth jump from the left side to the right (metres), when both have depth.
    pub depth_jump_m: Option<f64>,
    /// The contour it belongs to.
    pub contour: Option<usize>,
}

/// A contour `Ψ^C` (3D, sensor frame, metres).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contour {
    /// Member primitives (indices into [`EdgeLevel::primitives`]), sorted.
    pub primitives: Vec<usize>,
    /// Centroid of the member positions.
    pub position: Point3<f64>,
    /// Direction of the PCA line through them.
    pub direction: UnitVector3<f64>,
    /// Extent along the direction (metres).
    pub length_m: f64,
    /// Mean left, middle and right colours.
    pub colors: [[f64; 3]; 3],
    /// Mean phase (circular mean).
    pub phase: f64,
    /// Members that are occluding edges.
    pub occluding: usize,
}

/// The edge level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EdgeLevel {
    /// Edge primitives (2D, with 3D where possible).
    pub primitives: Vec<EdgePrimitive>,
    /// Contours.
    pub contours: Vec<Contour>,
}

fn grey(c: &[u8; 4]) -> f64 {
    0.299 * f64::from(c[0]) + 0.587 * f64::from(c[1]) + 0.114 * f64::from(c[2])
}

/// The 2D primitive of one edge-like cell, `None` when its patch has no gradient.
fn primitive_2d(
    img: &RangeImage,
    colors: &[[u8; 4]],
    cell: usize,
    center: [f64; 2],
    r: f64,
    conf: f64,
) -> Option<EdgePrimitive> {
    let (w, h) = (img.width as isize, img.height as isize);
    let (cx, cy) = (center[0].round() as isize, center[1].round() as isize);
    let ri = r.floor() as isize;
    let g = |x: isize, y: isize| grey(&colors[(y * w + x) as usize]);
    let (mut jxx, mut jxy, mut jyy, mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if ((dx * dx + dy * dy) as f64) > r * r {
                continue;
            }
            let (x, y) = (cx + dx, cy + dy);
            if x < 1 || y < 1 || x + 1 >= w || y + 1 >= h {
                continue;
            }
            let gx = 0.5 * (g(x + 1, y) - g(x - 1, y));
            let gy = 0.5 * (g(x, y + 1) - g(x, y - 1));
            let e = gx * gx + gy * gy;
            jxx += gx * gx;
            jxy += gx * gy;
            jyy += gy * gy;
            sw += e;
            sx += e * x as f64;
            sy += e * y as f64;
        }
    }
    if sw <= 0.0 {
        return None;
    }
    let (mx, my) = (sx / sw, sy / sw);
    // Major eigenvector of [[jxx, jxy], [jxy, jyy]]: the gradient direction.
    let theta = 0.5 * (2.0 * jxy).atan2(jxx - jyy);
    let (mut nx, mut ny) = (theta.cos(), theta.sin());
    // Point the normal from dark to bright.
    let probe = |s: f64| {
        let (x, y) = (
            (mx + s * nx).round() as isize,
            (my + s * ny).round() as isize,
        );
        (x >= 0 && y >= 0 && x < w && y < h).then(|| g(x, y))
    };
    if let (Some(a), Some(b)) = (probe(2.0), probe(-2.0)) {
        if a < b {
            nx = -nx;
            ny = -ny;
        }
    }
    // Edge line: points q with (q - m) . n = 0. In image axes (x right, y down) the right of
    // a direction d is (-d_y, d_x); d = (n_y, -n_x) puts the bright side (+n) on the right.
    let d = [ny, -nx];
    let t = (center[0] - mx) * d[0] + (center[1] - my) * d[1];
    let pixel = [mx + t * d[0], my + t * d[1]];
    // Colours beside the edge point: samples 1.5-3.5 px to either side of the line and on
    // it, within 3 px along it (the patch alone may not reach across the line).
    let mut acc = [[0.0f64; 4]; 3];
    let mut grey_acc = [[0.0f64; 2]; 3];
    for along in [-3.0, -1.5, 0.0, 1.5, 3.0] {
        for (k, offs) in [
            (0usize, [-1.5, -2.5, -3.5]),
            (1, [0.0, 0.0, 0.0]),
            (2, [1.5, 2.5, 3.5]),
        ] {
            for off in offs {
                let x = (pixel[0] + along * d[0] + off * nx).round() as isize;
                let y = (pixel[1] + along * d[1] + off * ny).round() as isize;
                if x < 0 || y < 0 || x >= w || y >= h {
                    continue;
                }
                let c = colors[(y * w + x) as usize];
                for q in 0..3 {
                    acc[k][q] += f64::from(c[q]);
                }
                acc[k][3] += 1.0;
                grey_acc[k][0] += grey(&c);
                grey_acc[k][1] += 1.0;
            }
        }
    }
    let mean = |k: usize| {
        let n = acc[k][3].max(1.0);
        [acc[k][0] / n, acc[k][1] / n, acc[k][2] / n]
    };
    let gm = |k: usize| grey_acc[k][0] / grey_acc[k][1].max(1.0);
    let (gl, gmid, gr) = (gm(0), gm(1), gm(2));
    let phase = if gmid > gl.max(gr) + 0.5 * (gr - gl).abs() {
        0.0
    } else if gmid < gl.min(gr) - 0.5 * (gr - gl).abs() {
        -std::f64::consts::PI
    } else {
        std::f64::consts::FRAC_PI_2
    };
    Some(EdgePrimitive {
        cell,
        pixel,
        direction_2d: d,
        phase,
        color_left: mean(0),
        color_middle: mean(1),
        color_right: mean(2),
        confidence: conf,
        position: None,
        direction: None,
        kind: None,
        depth_jump_m: None,
        contour: None,
    })
}

/// The median of a non-empty profile sample ([`median_upper`]).
fn median(mut v: Vec<f64>) -> Option<f64> {
    (!v.is_empty()).then(|| median_upper(&mut v))
}

/// Lifts a 2D primitive to 3D from the depth beside it (module docs).
fn lift(img: &RangeImage, e: &mut EdgePrimitive, params: &EdgeParams) {
    let (w, h) = (img.width as isize, img.height as isize);
    // The right of d in image axes, the bright side.
    let n = [-e.direction_2d[1], e.direction_2d[0]];
    let depth_at = |x: f64, y: f64| -> Option<f64> {
        let (xi, yi) = (x.round() as isize, y.round() as isize);
        if xi < 0 || yi < 0 || xi >= w || yi >= h {
            return None;
        }
        let i = (yi * w + xi) as usize;
        let p = img.points[i];
        (img.valid[i] && p.z.is_finite() && p.z > 0.0).then_some(p.z)
    };
    // Each side's depth at the line: the median depth per offset, extrapolated to offset 0
    // by a straight line (a slanted surface has no jump; a floor seen at 2 m changes by
    // ~45 mm over these 6 px, which a plain median took for an occlusion).
    let side = |sign: f64| {
        let mut prof: Vec<(f64, f64)> = Vec::new();
        for off in [1.5, 2.5, 3.5, 4.5] {
            let mut v = Vec::new();
            for along in [-3.0, -1.5, 0.0, 1.5, 3.0] {
                let x = e.pixel[0] + along * e.direction_2d[0] + sign * off * n[0];
                let y = e.pixel[1] + along * e.direction_2d[1] + sign * off * n[1];
                if let Some(z) = depth_at(x, y) {
                    v.push(z);
                }
            }
            if let Some(m) = median(v) {
                prof.push((off, m));
            }
        }
        match prof.len() {
            0 => None,
            1 => Some(prof[0].1),
            _ => {
                let k = prof.len() as f64;
                let (mo, mz) = (
                    prof.iter().map(|p| p.0).sum::<f64>() / k,
                    prof.iter().map(|p| p.1).sum::<f64>() / k,
                );
                let sxx: f64 = prof.iter().map(|p| (p.0 - mo).powi(2)).sum();
                let sxz: f64 = prof.iter().map(|p| (p.0 - mo) * (p.1 - mz)).sum();
                let slope = if sxx > 0.0 { sxz / sxx } else { 0.0 };
                Some(mz - slope * mo)
            }
        }
    };
    // Left is -n (dark side), right is +n (bright side).
    let (zl, zr) = (side(-1.0), side(1.0));
    let z = match (zl, zr) {
        (Some(a), Some(b)) => {
            let sigma = params.noise.sigma_m(a.min(b), 0.0);
            let jump = b - a;
            e.depth_jump_m = Some(jump);
            if jump.abs() > (params.jump_sigmas * sigma).max(params.min_jump_m) {
                e.kind = Some(EdgeKind::Occluding);
                a.min(b)
            } else {
                e.kind = Some(EdgeKind::Surface);
                0.5 * (a + b)
            }
        }
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => return,
    };
    let back = |x: f64, y: f64, z: f64| img.sensor.unproject(x, y, z);
    e.position = back(e.pixel[0], e.pixel[1], z);
    let a = back(
        e.pixel[0] - 3.0 * e.direction_2d[0],
        e.pixel[1] - 3.0 * e.direction_2d[1],
        z,
    );
    let b = back(
        e.pixel[0] + 3.0 * e.direction_2d[0],
        e.pixel[1] + 3.0 * e.direction_2d[1],
        z,
    );
    if let (Some(a), Some(b)) = (a, b) {
        let v = b - a;
        if v.norm() > 0.0 {
            e.direction = Some(UnitVector3::new_normalize(v));
        }
    }
}

/// Extracts the edge primitives at the texlet level's edge-like cells and links them into
/// contours (module docs). Without colour there are no edge primitives (an empty level).
///
/// # Errors
/// [`EcvError::InvalidParameter`] for bad parameters.
pub fn extract_edges(
    img: &RangeImage,
    texlets: &TexletLevel,
    params: &EdgeParams,
) -> Result<EdgeLevel, EcvError> {
    params.validate()?;
    let Some(colors) = img.colors.as_ref().filter(|c| c.len() == img.len()) else {
        return Ok(EdgeLevel {
            primitives: Vec::new(),
            contours: Vec::new(),
        });
    };
    let grid = &texlets.grid;
    let mut primitives = Vec::new();
    let mut of_cell = vec![None; grid.len()];
    for cell in 0..grid.len() {
        if texlets.cell_status[cell] != CellStatus::EdgeLike {
            continue;
        }
        let (r, c) = grid.row_col(cell);
        let conf = texlets.edge_confidence[cell];
        if let Some(mut e) = primitive_2d(
            img,
            colors,
            cell,
            grid.center(r, c),
            params.patch_radius_px,
            conf,
        ) {
            lift(img, &mut e, params);
            of_cell[cell] = Some(primitives.len());
            primitives.push(e);
        }
    }
    // Links between 3D primitives in neighbouring or next-but-one cells.
    let cos_max = params.link_angle_rad.cos();
    let mut uf = UnionFind::new(primitives.len());
    for (i, e) in primitives.iter().enumerate() {
        let (Some(p), Some(d)) = (e.position, e.direction) else {
            continue;
        };
        let mut near: Vec<usize> = grid.neighbors(e.cell).collect();
        let ring: Vec<usize> = near.iter().flat_map(|&n| grid.neighbors(n)).collect();
        near.extend(ring);
        for n in near {
            let Some(j) = of_cell[n] else { continue };
            if j <= i {
                continue;
            }
            let (Some(q), Some(f)) = (primitives[j].position, primitives[j].direction) else {
                continue;
            };
            let l = q - p;
            let len = l.norm();
            if len <= 0.0 {
                continue;
            }
            let l = l / len;
            if d.dot(&f).abs() >= cos_max
                && l.dot(&d).abs() >= cos_max
                && l.dot(&f).abs() >= cos_max
            {
                uf.union(i, j);
            }
        }
    }
    let mut contours = Vec::new();
    for set in uf.sets() {
        if set.len() < params.min_primitives || primitives[set[0]].position.is_none() {
            continue;
        }
        let pts: Vec<Vector3<f64>> = set
            .iter()
            .filter_map(|&i| primitives[i].position.map(|p| p.coords))
            .collect();
        let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
        let mut cov = Matrix3::zeros();
        for p in &pts {
            let d = p - c;
            cov += d * d.transpose();
        }
        let dir = symmetric_eigen3(&(cov / pts.len() as f64)).vectors[2];
        let proj: Vec<f64> = pts.iter().map(|p| (p - c).dot(&dir)).collect();
        let len = proj.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - proj.iter().copied().fold(f64::INFINITY, f64::min);
        let mut colors = [[0.0; 3]; 3];
        let (mut ps, mut pc) = (0.0, 0.0);
        for &i in &set {
            let e = &primitives[i];
            for q in 0..3 {
                colors[0][q] += e.color_left[q] / set.len() as f64;
                colors[1][q] += e.color_middle[q] / set.len() as f64;
                colors[2][q] += e.color_right[q] / set.len() as f64;
            }
            ps += e.phase.sin();
            pc += e.phase.cos();
        }
        let k = contours.len();
        for &i in &set {
            primitives[i].contour = Some(k);
        }
        contours.push(Contour {
            occluding: set
                .iter()
                .filter(|&&i| primitives[i].kind == Some(EdgeKind::Occluding))
                .count(),
            primitives: set,
            position: Point3::from(c),
            direction: UnitVector3::new_normalize(dir),
            length_m: len,
            colors,
            phase: ps.atan2(pc),
        });
    }
    Ok(EdgeLevel {
        primitives,
        contours,
    })
}
