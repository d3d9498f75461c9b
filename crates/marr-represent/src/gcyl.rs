//! Generalized cylinders by the **iterative splitting method** of seed 000 (Bhanu & Ho,
//! "Generalized sweep representation"):
//!
//! 1. the major axis of inertia (the one with the minimum moment of inertia, i.e. the
//!    eigenvector of the largest eigenvalue of the area-weighted surface covariance) and the
//!    extrema of the object along it;
//! 2. the cross sections near these extrema perpendicular to that axis (at
//!    [`GcParams::end_offset_rel`] of the extent inside the extrema); their centroids are the
//!    first approximation of the axis;
//! 3. the cross section through the midpoint of the current axis chord, perpendicular to the
//!    chord; its centroid splits the axis and the object (the faces on either side of the
//!    plane; faces crossing it go to both pieces) into two pieces;
//! 4. step 3 recursively on each piece until the chord is no longer than the resolution, the
//!    depth limit is reached, or the new cross section is not a closed curve within its piece
//!    (it runs into the cut of another cross section, the open boundary of the mesh or a
//!    non-manifold edge);
//! 5. the adjustment: every section is re-cut perpendicular to the local tangent of the
//!    centroid curve (central difference of neighbouring centroids) through its centroid,
//!    using the faces of the piece it was cut from, and the centroid recomputed; repeated
//!    [`GcParams::adjust_iterations`] times.
//!
//! Sections are plane sections of the mesh ([`slice`]: exact edge-keyed chaining), centroids
//! come from Green's theorem in the plane ([`slice::green_moments`]). Within a plane the
//! section is the closed loop containing the plane's origin (else the nearest one), minus the
//! negatively oriented loops inside it (holes).
//!
//! # Segments (the seed's refinement)
//! The seed notes that "a refined GC representation is obtained by including an angle test
//! along the axis and a similarity test by moments on adjacent cross sections". The ordered
//! sections are split into [`GcSegment`]s where the axis turns by more than
//! [`GcParams::max_bend_angle`] at a section (an L-shaped part becomes two segments sharing
//! the corner section); a first or last piece shorter than its largest equivalent diameter
//! is dropped as an oblique end cap (counted in [`GcDiagnostics::dropped_end_sections`]).
//! The turn and the tangents are measured over a stencil reaching at
//! least one equivalent radius along the axis on either side, not between adjacent
//! centroids: near the tip of the bent ellipsoid of the tests the first splitting leaves
//! centroids 3 mm apart that jitter by 2-3 mm (the end sections are perpendicular to the
//! inertia axis, 38° off the true tangent there), which gave 60° adjacent-chord turns and an
//! undamped adjustment that diverged (last-pass shift 4.7 mm, normals 75° off); with the
//! stencil and [`GcParams::adjust_step`] = 0.5 the last pass moves 0.4 mm and the normals
//! end within 4.2° of the axis. The similarity test guards the adjustment: a re-cut section is accepted only if it is closed,
//! its centroid moves by at most [`GcParams::max_adjust_shift_rel`] of its equivalent radius
//! and its area changes by at most a factor [`GcParams::max_adjust_area_ratio`]; otherwise the
//! previous section is kept (counted in [`GcDiagnostics::adjust_rejected`]). Without it, a
//! re-cut next to the corner of an L runs along the other arm and its centroid jumps by half
//! an arm length.
//!
//! Written by hand: no Rust crate computes generalized cylinders; the eigen-decomposition is
//! [`marr_features::eigen::symmetric_eigen3`].

pub mod slice;

use crate::RepresentError;
use marr_features::eigen::symmetric_eigen3;
use marr_geom::{Matrix3, Point3, TriangleMesh, Vector3};
use serde::{Deserialize, Serialize};
pub use slice::SectionLoop;

/// Parameters of [`generalized_cylinder`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GcParams {
    /// Splitting stops when an axis chord is no longer than this (metres); `None` uses
    /// [`GcParams::resolution_rel`] times the extent along the axis of inertia.
    pub resolution_m: Option<f64>,
    /// Resolution relative to the extent along the axis of inertia when `resolution_m` is
    /// `None` (default 1/32: about 33 sections on a straight object).
    pub resolution_rel: f64,
    /// Maximum recursion depth of the splitting (default 8: at most 257 sections).
    pub max_depth: usize,
    /// Offset of the two end sections inside the extrema, relative to the extent (default
    /// 0.02). Doubled up to four times if the section there is empty.
    pub end_offset_rel: f64,
    /// Vertex weld tolerance relative to the bounding-box diagonal, applied to a copy of the
    /// mesh before slicing so that triangle soups chain into loops (default 1e-9).
    pub weld_tolerance_rel: f64,
    /// Number of adjustment passes (step 5; default 3).
    pub adjust_iterations: usize,
    /// Largest accepted centroid move of an adjusted section, relative to its equivalent
    /// radius (default 0.5).
    pub max_adjust_shift_rel: f64,
    /// Largest accepted area ratio (either way) of an adjusted section (default 1.5).
    pub max_adjust_area_ratio: f64,
    /// Fraction of the way each adjustment pass turns a section plane toward the axis
    /// tangent (default 0.5; 1 turns it fully).
    pub adjust_step: f64,
    /// A turn of the axis larger than this at a section starts a new segment (radians;
    /// default 0.7, about 40 degrees).
    pub max_bend_angle: f64,
}

impl Default for GcParams {
    fn default() -> Self {
        Self {
            resolution_m: None,
            resolution_rel: 1.0 / 32.0,
            max_depth: 8,
            end_offset_rel: 0.02,
            weld_tolerance_rel: 1e-9,
            adjust_iterations: 20,
            max_adjust_shift_rel: 0.5,
            max_adjust_area_ratio: 1.5,
            adjust_step: 0.5,
            max_bend_angle: 0.7,
        }
    }
}

impl GcParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`RepresentError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), RepresentError> {
        let bad = |name: &'static str, reason: String| {
            Err(RepresentError::InvalidParameter { name, reason })
        };
        if let Some(r) = self.resolution_m {
            if !(r.is_finite() && r > 0.0) {
                return bad("resolution_m", format!("must be positive, got {r}"));
            }
        }
        if !(self.resolution_rel.is_finite() && self.resolution_rel > 0.0) {
            return bad(
                "resolution_rel",
                format!("must be positive, got {}", self.resolution_rel),
            );
        }
        if self.max_depth > 20 {
            return bad("max_depth", format!("at most 20, got {}", self.max_depth));
        }
        if !(self.end_offset_rel.is_finite()
            && self.end_offset_rel > 0.0
            && self.end_offset_rel < 0.25)
        {
            return bad(
                "end_offset_rel",
                format!("must be in (0, 0.25), got {}", self.end_offset_rel),
            );
        }
        if !(self.weld_tolerance_rel.is_finite() && self.weld_tolerance_rel >= 0.0) {
            return bad(
                "weld_tolerance_rel",
                format!("must be >= 0, got {}", self.weld_tolerance_rel),
            );
        }
        if !(self.max_adjust_shift_rel.is_finite() && self.max_adjust_shift_rel >= 0.0) {
            return bad(
                "max_adjust_shift_rel",
                format!("must be >= 0, got {}", self.max_adjust_shift_rel),
            );
        }
        if !(self.max_adjust_area_ratio.is_finite() && self.max_adjust_area_ratio >= 1.0) {
            return bad(
                "max_adjust_area_ratio",
                format!("must be >= 1, got {}", self.max_adjust_area_ratio),
            );
        }
        if !(self.adjust_step > 0.0 && self.adjust_step <= 1.0) {
            return bad(
                "adjust_step",
                format!("must be in (0, 1], got {}", self.adjust_step),
            );
        }
        if !(self.max_bend_angle.is_finite() && self.max_bend_angle > 0.0) {
            return bad(
                "max_bend_angle",
                format!("must be positive, got {}", self.max_bend_angle),
            );
        }
        Ok(())
    }
}

/// A planar cross section of the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrossSection {
    /// A point of the slicing plane (metres): where it was asked to pass.
    pub origin: Point3<f64>,
    /// Unit normal of the slicing plane (points along the axis direction of travel).
    pub normal: Vector3<f64>,
    /// The loops making up the section: the outer loop first, then its holes.
    pub loops: Vec<SectionLoop>,
    /// Section area (m^2): outer loop minus holes, from Green's theorem.
    pub area: f64,
    /// Centroid of the section region (metres), from Green's theorem in the plane's 2D frame.
    pub centroid: Point3<f64>,
    /// Whether every loop of the section is a closed curve.
    pub closed: bool,
    /// Loops of the plane section that belong to other parts of the object (not used).
    pub other_loops: usize,
}

impl CrossSection {
    /// Equivalent radius `sqrt(area / pi)` (metres).
    pub fn equivalent_radius(&self) -> f64 {
        (self.area.abs() / std::f64::consts::PI).sqrt()
    }
}

/// One generalized cylinder: an axis through the centroids of its cross sections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GcSegment {
    /// The axis: polyline of the section centroids (metres), in order.
    pub axis: Vec<Point3<f64>>,
    /// The cross sections, one per axis point.
    pub cross_sections: Vec<CrossSection>,
    /// Equivalent radius `sqrt(area / pi)` of each section (metres).
    pub radius_profile: Vec<f64>,
    /// Axis length (metres).
    pub length: f64,
}

/// Why a splitting node did not split further.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SplitStop {
    /// The node was split into two children.
    Split,
    /// The chord is no longer than the resolution.
    Resolution,
    /// The depth limit was reached.
    MaxDepth,
    /// The section at the chord midpoint is not a closed curve within the piece (or empty).
    NotClosed,
}

/// One node of the splitting recursion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitNode {
    /// Recursion depth (0 for the first chord between the end sections).
    pub depth: usize,
    /// Centroid at the chord start (metres).
    pub start: Point3<f64>,
    /// Centroid at the chord end (metres).
    pub end: Point3<f64>,
    /// Centroid of the midpoint section if it split (metres).
    pub split_at: Option<Point3<f64>>,
    /// Number of faces in the piece.
    pub faces: usize,
    /// Outcome.
    pub stop: SplitStop,
}

/// What [`generalized_cylinder`] measured on the way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GcDiagnostics {
    /// Area-weighted surface centroid (metres).
    pub centroid: Point3<f64>,
    /// Major axis of inertia (unit).
    pub principal_axis: Vector3<f64>,
    /// Surface covariance eigenvalues, ascending (m^2).
    pub inertia_eigenvalues: [f64; 3],
    /// Extent of the object along the principal axis (metres).
    pub extent_m: f64,
    /// Resolution used (metres).
    pub resolution_m: f64,
    /// Number of splits performed.
    pub splits: usize,
    /// Deepest recursion level reached.
    pub depth_reached: usize,
    /// Nodes that stopped on a non-closed midpoint section.
    pub not_closed_stops: usize,
    /// Largest centroid move in the last adjustment pass (metres).
    pub adjust_last_shift_m: f64,
    /// Re-cut sections rejected by the similarity test (all passes).
    pub adjust_rejected: usize,
    /// Sections dropped as oblique end caps (module doc, "Segments").
    pub dropped_end_sections: usize,
    /// Largest angle between a section normal and the axis tangent at its centroid after the
    /// adjustment (radians).
    pub max_normal_tangent_angle: f64,
}

/// Result of [`generalized_cylinder`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneralizedCylinder {
    /// The generalized cylinders, in axis order.
    pub segments: Vec<GcSegment>,
    /// The splitting recursion, in pre-order.
    pub split_tree: Vec<SplitNode>,
    /// Measurements.
    pub diagnostics: GcDiagnostics,
}

/// A section of the ordered axis.
struct Work {
    section: CrossSection,
}

struct Ctx<'a> {
    mesh: &'a TriangleMesh,
    merge_tol: f64,
    resolution: f64,
    max_depth: usize,
    tree: Vec<SplitNode>,
    splits: usize,
    depth_reached: usize,
    not_closed: usize,
}

/// The section of `faces` by the plane `(origin, normal)`: the closed loop containing
/// `origin` (else the nearest loop) with its holes.
fn section(
    mesh: &TriangleMesh,
    faces: &[u32],
    origin: &Point3<f64>,
    normal: &Vector3<f64>,
    merge_tol: f64,
) -> Option<CrossSection> {
    let loops = slice::slice_faces(mesh, faces, origin, normal, merge_tol);
    if loops.is_empty() {
        return None;
    }
    let containing = loops
        .iter()
        .enumerate()
        .filter(|(_, l)| {
            l.closed && l.signed_area > 0.0 && slice::contains(&l.points, origin, normal)
        })
        .min_by(|a, b| a.1.signed_area.total_cmp(&b.1.signed_area))
        .map(|(i, _)| i);
    let outer = containing.or_else(|| {
        loops
            .iter()
            .enumerate()
            .filter(|(_, l)| !l.points.is_empty())
            .min_by(|a, b| {
                let da = (a.1.centroid - origin).norm_squared();
                let db = (b.1.centroid - origin).norm_squared();
                da.total_cmp(&db)
            })
            .map(|(i, _)| i)
    })?;
    let o = &loops[outer];
    let mut chosen = vec![outer];
    if o.closed && o.signed_area > 0.0 {
        for (i, l) in loops.iter().enumerate() {
            if i != outer
                && l.signed_area < 0.0
                && l.points
                    .first()
                    .is_some_and(|p| slice::contains(&o.points, p, normal))
            {
                chosen.push(i);
            }
        }
    }
    let mut area = 0.0;
    let mut moment = Vector3::zeros();
    for &i in &chosen {
        area += loops[i].signed_area;
        moment += loops[i].centroid.coords * loops[i].signed_area;
    }
    let closed = chosen.iter().all(|&i| loops[i].closed) && area > 0.0;
    let centroid = if area.abs() > 0.0 {
        Point3::from(moment / area)
    } else {
        o.centroid
    };
    let other_loops = loops.len() - chosen.len();
    let mut parts = Vec::with_capacity(chosen.len());
    for &i in &chosen {
        parts.push(loops[i].clone());
    }
    Some(CrossSection {
        origin: *origin,
        normal: *normal,
        loops: parts,
        area: area.abs(),
        centroid,
        closed,
        other_loops,
    })
}

/// The faces of `faces` with a vertex on the negative (`left`) or non-negative side.
fn split_faces(
    mesh: &TriangleMesh,
    faces: &[u32],
    origin: &Point3<f64>,
    normal: &Vector3<f64>,
) -> (Vec<u32>, Vec<u32>) {
    let (mut left, mut right) = (Vec::new(), Vec::new());
    for &fi in faces {
        let f = mesh.faces[fi as usize];
        let d = f.map(|v| (mesh.vertices[v as usize] - origin).dot(normal));
        if d.iter().any(|&x| x < 0.0) {
            left.push(fi);
        }
        if d.iter().any(|&x| x >= 0.0) {
            right.push(fi);
        }
    }
    (left, right)
}

impl Ctx<'_> {
    /// Step 3-4 on the piece `faces` between the sections `p` and `q`; pushes the sections
    /// strictly between them, in order, to `out`.
    fn refine(
        &mut self,
        faces: &[u32],
        p: &CrossSection,
        q: &CrossSection,
        depth: usize,
        out: &mut Vec<Work>,
    ) {
        self.depth_reached = self.depth_reached.max(depth);
        let chord = q.centroid - p.centroid;
        let len = chord.norm();
        let node = self.tree.len();
        self.tree.push(SplitNode {
            depth,
            start: p.centroid,
            end: q.centroid,
            split_at: None,
            faces: faces.len(),
            stop: SplitStop::Resolution,
        });
        if len <= self.resolution {
            return;
        }
        if depth >= self.max_depth {
            self.tree[node].stop = SplitStop::MaxDepth;
            return;
        }
        let dir = chord / len;
        let mid = p.centroid + chord * 0.5;
        let m = match section(self.mesh, faces, &mid, &dir, self.merge_tol) {
            Some(m) if m.closed => m,
            _ => {
                self.tree[node].stop = SplitStop::NotClosed;
                self.not_closed += 1;
                return;
            }
        };
        self.tree[node].stop = SplitStop::Split;
        self.tree[node].split_at = Some(m.centroid);
        self.splits += 1;
        let (left, right) = split_faces(self.mesh, faces, &m.centroid, &dir);
        self.refine(&left, p, &m, depth + 1, out);
        out.push(Work { section: m.clone() });
        self.refine(&right, &m, q, depth + 1, out);
    }
}

/// Area-weighted surface centroid and covariance (exact for each triangle: the edge-midpoint
/// rule integrates quadratics exactly).
fn surface_moments(mesh: &TriangleMesh) -> (f64, Point3<f64>, Matrix3<f64>) {
    let mut area = 0.0;
    let mut first = Vector3::zeros();
    let mut second = Matrix3::zeros();
    for fi in 0..mesh.faces.len() {
        let [a, b, c] = mesh.triangle(fi);
        let ar = 0.5 * mesh.face_cross(fi).norm();
        if !ar.is_finite() || ar <= 0.0 {
            continue;
        }
        area += ar;
        for m in [
            nalgebra::center(&a, &b),
            nalgebra::center(&b, &c),
            nalgebra::center(&c, &a),
        ] {
            first += m.coords * (ar / 3.0);
            second += m.coords * m.coords.transpose() * (ar / 3.0);
        }
    }
    if area <= 0.0 {
        return (0.0, Point3::origin(), Matrix3::zeros());
    }
    let mean = first / area;
    let cov = second / area - mean * mean.transpose();
    (area, Point3::from(mean), cov)
}

/// Generalized-cylinder approximation of `mesh` by the iterative splitting method (module
/// doc). The mesh should be closed; an open mesh gives sections reported not closed where
/// they run into the boundary (and fewer, shorter segments), never a panic.
///
/// # Errors
/// [`RepresentError::InvalidParameter`] from [`GcParams::validate`];
/// [`RepresentError::Geom`] for a face index out of range; [`RepresentError::EmptyMesh`] for
/// a mesh without a non-degenerate triangle; [`RepresentError::Degenerate`] for non-finite
/// coordinates, a flat mesh (smallest surface-covariance eigenvalue below 1e-10 of the
/// largest: no enclosed volume) or a mesh whose end sections are empty.
///
/// # Example
/// ```
/// use marr_geom::{Point3, TriangleMesh};
/// use marr_represent::gcyl::{generalized_cylinder, GcParams};
/// // A box 0.2 x 0.04 x 0.04 m (12 triangles).
/// let (l, w) = (0.2, 0.04);
/// let v: Vec<Point3<f64>> = (0..8)
///     .map(|i| Point3::new(if i & 1 == 0 { 0.0 } else { l }, if i & 2 == 0 { 0.0 } else { w },
///                          if i & 4 == 0 { 0.0 } else { w }))
///     .collect();
/// let f = vec![[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
///              [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]];
/// let gc = generalized_cylinder(&TriangleMesh::try_new(v, f).unwrap(), &GcParams::default())
///     .unwrap();
/// assert_eq!(gc.segments.len(), 1);
/// let s = &gc.segments[0];
/// assert!(s.cross_sections.iter().all(|c| (c.area - w * w).abs() < 1e-9));
/// ```
pub fn generalized_cylinder(
    mesh: &TriangleMesh,
    params: &GcParams,
) -> Result<GeneralizedCylinder, RepresentError> {
    params.validate()?;
    mesh.validate()?;
    const WHAT: &str = "generalized cylinder";
    if mesh
        .vertices
        .iter()
        .any(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(RepresentError::Degenerate {
            what: WHAT,
            reason: "non-finite vertex coordinates".into(),
        });
    }
    let mut m = mesh.clone();
    let diag = m.bounding_box().map_or(0.0, |b| (b.max - b.min).norm());
    m.weld(params.weld_tolerance_rel * diag);
    // Inward-oriented input: flip, so section outer loops run counter-clockwise.
    let signed_volume: f64 = (0..m.faces.len())
        .map(|f| {
            let [a, b, c] = m.triangle(f);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum();
    if signed_volume < 0.0 {
        for f in &mut m.faces {
            f.swap(1, 2);
        }
    }
    let (area, centroid, cov) = surface_moments(&m);
    if area <= 0.0 || m.faces.is_empty() {
        return Err(RepresentError::EmptyMesh { what: WHAT });
    }
    let eig = symmetric_eigen3(&cov);
    if eig.values[0].is_nan() || eig.values[0] <= 1e-10 * eig.values[2] {
        return Err(RepresentError::Degenerate {
            what: WHAT,
            reason: format!(
                "flat mesh (no enclosed volume): surface covariance eigenvalues {:.3e}, {:.3e}, {:.3e} m^2",
                eig.values[0], eig.values[1], eig.values[2]
            ),
        });
    }
    let axis = eig.vectors[2];
    let all: Vec<u32> = (0..m.faces.len() as u32).collect();
    let mut used = vec![false; m.vertices.len()];
    for f in &m.faces {
        for &v in f {
            used[v as usize] = true;
        }
    }
    let (mut tmin, mut tmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for (p, _) in m.vertices.iter().zip(&used).filter(|(_, u)| **u) {
        let t = (p - centroid).dot(&axis);
        tmin = tmin.min(t);
        tmax = tmax.max(t);
    }
    let extent = tmax - tmin;
    let resolution = params
        .resolution_m
        .unwrap_or(params.resolution_rel * extent);
    let merge_tol = (params.weld_tolerance_rel * diag).max(1e-12 * diag);
    let end_section = |t_end: f64, inward: f64| -> Option<CrossSection> {
        let mut off = params.end_offset_rel * extent;
        for _ in 0..5 {
            let o = centroid + axis * (t_end + inward * off);
            if let Some(s) = section(&m, &all, &o, &axis, merge_tol) {
                if s.area > 0.0 {
                    return Some(s);
                }
            }
            off *= 2.0;
        }
        None
    };
    let (Some(s0), Some(s1)) = (end_section(tmin, 1.0), end_section(tmax, -1.0)) else {
        return Err(RepresentError::Degenerate {
            what: WHAT,
            reason: format!("no cross section near the extrema of the {extent:.3e} m long axis"),
        });
    };
    let mut ctx = Ctx {
        mesh: &m,
        merge_tol,
        resolution,
        max_depth: params.max_depth,
        tree: Vec::new(),
        splits: 0,
        depth_reached: 0,
        not_closed: 0,
    };
    let mut work = vec![Work {
        section: s0.clone(),
    }];
    ctx.refine(&all, &s0, &s1, 0, &mut work);
    work.push(Work { section: s1 });

    // Segment boundaries: sharp bends (the seed's angle test), measured over the same
    // radius-wide stencil as the tangents; each run of sections above the threshold splits
    // once, at its sharpest turn.
    let n = work.len();
    let cents: Vec<Point3<f64>> = work.iter().map(|w| w.section.centroid).collect();
    let radii: Vec<f64> = work.iter().map(|w| w.section.equivalent_radius()).collect();
    let turn: Vec<f64> = (0..n).map(|i| stencil_turn(&cents, &radii, i)).collect();
    let mut cuts = Vec::new();
    let mut i = 1;
    while i + 1 < n {
        if turn[i] > params.max_bend_angle {
            let mut best = i;
            while i + 1 < n && turn[i] > params.max_bend_angle {
                if turn[i] > turn[best] {
                    best = i;
                }
                i += 1;
            }
            cuts.push(best);
        }
        i += 1;
    }
    let mut ranges: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    for &c in &cuts {
        ranges.push((start, c));
        start = c;
    }
    ranges.push((start, n - 1));
    // End caps: a first or last piece shorter than its largest equivalent diameter is the
    // end of the object cut obliquely (e.g. the corner of a box arm's end face cut by the
    // inertia-axis planes), not a generalized cylinder.
    let short = |&(a, b): &(usize, usize)| {
        let len: f64 = (a..b).map(|i| (cents[i + 1] - cents[i]).norm()).sum();
        let d = 2.0 * radii[a..=b].iter().cloned().fold(0.0, f64::max);
        len < d
    };
    let mut dropped_end_sections = 0;
    while ranges.len() > 1 && ranges.first().is_some_and(short) {
        let (a, b) = ranges.remove(0);
        dropped_end_sections += b - a;
    }
    while ranges.len() > 1 && ranges.last().is_some_and(short) {
        if let Some((a, b)) = ranges.pop() {
            dropped_end_sections += b - a;
        }
    }

    // Step 5: adjustment within each segment.
    let mut last_shift = 0.0f64;
    let mut rejected = 0usize;
    let mut segments = Vec::with_capacity(ranges.len());
    let mut max_angle = 0.0f64;
    for &(a, b) in &ranges {
        let mut secs: Vec<CrossSection> = work[a..=b].iter().map(|w| w.section.clone()).collect();
        if secs.len() >= 2 {
            for _ in 0..params.adjust_iterations {
                last_shift = 0.0;
                let cents: Vec<Point3<f64>> = secs.iter().map(|s| s.centroid).collect();
                let radii: Vec<f64> = secs.iter().map(CrossSection::equivalent_radius).collect();
                for i in 0..secs.len() {
                    let Some(t) = stencil_tangent(&cents, &radii, i) else {
                        continue;
                    };
                    // Half step toward the tangent (damped: near a tip the section centroid
                    // is very sensitive to the plane's tilt).
                    let t = (secs[i].normal * (1.0 - params.adjust_step) + t * params.adjust_step)
                        .try_normalize(1e-300)
                        .unwrap_or(t);
                    let old = &secs[i];
                    let accept = section(&m, &all, &cents[i], &t, merge_tol).filter(|s| {
                        let r = old.equivalent_radius();
                        let ratio = s.area / old.area;
                        s.closed
                            && (s.centroid - old.centroid).norm() <= params.max_adjust_shift_rel * r
                            && ratio <= params.max_adjust_area_ratio
                            && ratio >= 1.0 / params.max_adjust_area_ratio
                    });
                    match accept {
                        Some(s) => {
                            last_shift = last_shift.max((s.centroid - old.centroid).norm());
                            secs[i] = s;
                        }
                        None => rejected += 1,
                    }
                }
                if last_shift <= 1e-6 * extent {
                    break;
                }
            }
            let cents: Vec<Point3<f64>> = secs.iter().map(|s| s.centroid).collect();
            let radii: Vec<f64> = secs.iter().map(CrossSection::equivalent_radius).collect();
            for (i, s) in secs.iter().enumerate() {
                if let Some(t) = stencil_tangent(&cents, &radii, i) {
                    max_angle = max_angle.max(s.normal.angle(&t).min(std::f64::consts::PI));
                }
            }
        }
        let axis_pts: Vec<Point3<f64>> = secs.iter().map(|s| s.centroid).collect();
        let length = axis_pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        segments.push(GcSegment {
            radius_profile: secs.iter().map(CrossSection::equivalent_radius).collect(),
            axis: axis_pts,
            cross_sections: secs,
            length,
        });
    }
    Ok(GeneralizedCylinder {
        segments,
        split_tree: ctx.tree,
        diagnostics: GcDiagnostics {
            centroid,
            principal_axis: axis,
            inertia_eigenvalues: eig.values,
            extent_m: extent,
            resolution_m: resolution,
            splits: ctx.splits,
            depth_reached: ctx.depth_reached,
            not_closed_stops: ctx.not_closed,
            adjust_last_shift_m: last_shift,
            adjust_rejected: rejected,
            dropped_end_sections,
            max_normal_tangent_angle: max_angle,
        },
    })
}

/// Turning angle of the centroid polyline at `i` over the stencil of [`stencil_tangent`]
/// (radians; 0 at the ends).
fn stencil_turn(c: &[Point3<f64>], radii: &[f64], i: usize) -> f64 {
    let n = c.len();
    if i == 0 || i + 1 >= n {
        return 0.0;
    }
    let r = radii[i];
    let mut a = i - 1;
    while a > 0 && (c[i] - c[a]).norm() < r {
        a -= 1;
    }
    let mut b = i + 1;
    while b + 1 < n && (c[b] - c[i]).norm() < r {
        b += 1;
    }
    let (u, v) = (c[i] - c[a], c[b] - c[i]);
    if u.norm() > 0.0 && v.norm() > 0.0 {
        u.angle(&v)
    } else {
        0.0
    }
}

/// Unit tangent of the centroid polyline at `i`: the chord between the nearest centroids
/// at least the section's equivalent radius `radii[i]` away on either side (or the polyline
/// ends), so closely spaced, jittery centroids near a tip do not tilt the plane.
fn stencil_tangent(c: &[Point3<f64>], radii: &[f64], i: usize) -> Option<Vector3<f64>> {
    let n = c.len();
    if n < 2 {
        return None;
    }
    let r = radii[i];
    let mut a = i;
    while a > 0 && (c[i] - c[a]).norm() < r {
        a -= 1;
    }
    let mut b = i;
    while b + 1 < n && (c[b] - c[i]).norm() < r {
        b += 1;
    }
    if a == b {
        return None;
    }
    (c[b] - c[a]).try_normalize(1e-300)
}
