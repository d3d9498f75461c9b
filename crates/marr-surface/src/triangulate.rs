//! 2.5-D Delaunay triangulation of range data refined to a tolerance (seed 002 §3.2).
//!
//! # Algorithm
//! The domain is 2-D: the pixel grid `(u, v) = (column, row)` for a [`RangeImage`] (any
//! sensor model, the Cyberware `Scanner` one included), or the coordinates in the best-fit
//! (PCA) plane for a [`PointCloud`]. The 3-D points are the "heights" over that domain.
//!
//! 1. **Start** from the convex hull of the valid domain points (a Delaunay triangulation of
//!    the hull vertices; spade's [`ConstrainedDelaunayTriangulation`]).
//! 2. **Greedy refinement**: every triangle keeps its worst point (largest error) in a
//!    priority queue; the worst point over all triangles is inserted while its error exceeds
//!    `tolerance`. After an insertion only the triangles of the new vertex's star (the only
//!    ones Delaunay insertion changes) are re-scanned; stale queue entries are recognised by
//!    their vertex triple.
//! 3. **Decimation**: vertices are tried for removal in increasing order of their distance
//!    to the least-squares plane of their neighbours; a removal stands only if every input
//!    point inside the re-triangulated star stays within `tolerance` (and the star creates no
//!    triangle over a discontinuity); otherwise the vertex is re-inserted. A final
//!    refinement pass over all triangles restores the tolerance wherever a re-insertion
//!    produced a different (co-circular) diagonal, so the guarantee below always holds.
//!
//! # Error measure
//! The error of an input point is the exact **3-D Euclidean (perpendicular) distance** from
//! the point to the 3-D triangle whose domain triangle contains the point (the seed's
//! "L2 norm between points and triangles"). That is an upper bound of the distance to the
//! mesh, so [`TriangulationStats::max_error_m`] `<= tolerance` means every covered input
//! point lies within `tolerance` of the mesh.
//!
//! # Discontinuities and invalid pixels
//! For range images, two 4-neighbouring valid pixels are separated by a **depth jump** when
//! their 3-D distance exceeds the [`JumpThreshold`]. Pixels are grouped into smooth
//! components (union-find over non-jump links). A triangle is *hazardous* when its vertices
//! lie in different components, or its closed domain triangle contains an invalid pixel or
//! both pixels of a jump pair. Hazardous triangles get priority insertions (the not-yet-used
//! valid pixel nearest the centroid, pixels next to a jump or hole first) until they contain
//! no unused valid pixel; what remains hazardous is **cut** from the output. The cut
//! triangles are exactly the ones that would bridge a jump or span a hole, so the output
//! never bridges a depth step (this is the seed's "edges are not allowed to cross
//! discontinuities", realised by marking and cutting rather than by constraint edges).
//! Points whose every triangle was cut (isolated pixels, one-pixel-wide strips) are counted
//! in [`TriangulationStats::uncovered_points`]. Clouds get no jump detection.
//!
//! # Height fields
//! A cloud must be a height field over its best-fit plane: PCA normals (12 neighbours) are
//! estimated, and if more than `max_steep_fraction` of the points have a normal more than
//! `max_slope_deg` from the plane normal, [`SurfaceError::NotHeightField`] is returned.
//! Points whose plane coordinates coincide are merged (the first one is kept).
//!
//! # Written by hand
//! The refinement/decimation driver, the exact integer scan conversion of pixel triangles and
//! the point-triangle distance; the Delaunay kernel is `spade`.

use crate::SurfaceError;
use marr_features::normals::{estimate_normals, fit_plane_pca, Neighborhood, NormalParams};
use marr_geom::{Point3, PointCloud, RangeImage, SensorModel, TriangleMesh, Vector3};
use spade::handles::{FixedFaceHandle, InnerTag};
use spade::{
    ConstrainedDelaunayTriangulation, HasPosition, HierarchyHintGenerator, Point2,
    Triangulation as _,
};
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::time::Instant;

/// When two neighbouring pixels are separated by a depth discontinuity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JumpThreshold {
    /// A jump when the 3-D distance of two 4-neighbours exceeds this multiple of the median
    /// 4-neighbour distance of the image (scale free; default 8).
    RelativeToMedianSpacing(f64),
    /// A jump when the 3-D distance of two 4-neighbours exceeds this many metres.
    Absolute(f64),
    /// No jump detection (invalid pixels are still never covered).
    Off,
}

/// Parameters of [`triangulate_range_image`] and [`triangulate_cloud`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulateParams {
    /// Largest allowed distance of an input point from its triangle (metres; default
    /// 0.0005 = 0.5 mm, the figure the issue asks for on the bunny scans).
    pub tolerance: f64,
    /// Depth-discontinuity rule for range images (default 8 x median spacing).
    pub jump: JumpThreshold,
    /// Decimation passes after the refinement (default 1; 0 = none).
    pub decimation_passes: usize,
    /// Clouds only: a normal more than this far from the plane normal is "steep" (degrees,
    /// default 80).
    pub max_slope_deg: f64,
    /// Clouds only: fraction of steep points tolerated before the cloud is rejected as not
    /// a height field (default 0.01).
    pub max_steep_fraction: f64,
}

impl Default for TriangulateParams {
    fn default() -> Self {
        Self {
            tolerance: 0.0005,
            jump: JumpThreshold::RelativeToMedianSpacing(8.0),
            decimation_passes: 1,
            max_slope_deg: 80.0,
            max_steep_fraction: 0.01,
        }
    }
}

impl TriangulateParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`SurfaceError::InvalidParameter`] for a non-positive tolerance or jump threshold, a
    /// slope outside (0, 90] degrees or a fraction outside [0, 1].
    pub fn validate(&self) -> Result<(), SurfaceError> {
        let bad = |name, reason: String| Err(SurfaceError::InvalidParameter { name, reason });
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad("tolerance", format!("{} m is not positive", self.tolerance));
        }
        match self.jump {
            JumpThreshold::RelativeToMedianSpacing(f) | JumpThreshold::Absolute(f)
                if !(f.is_finite() && f > 0.0) =>
            {
                return bad("jump", format!("{f} is not a positive threshold"));
            }
            _ => {}
        }
        if !(self.max_slope_deg > 0.0 && self.max_slope_deg <= 90.0) {
            return bad(
                "max_slope_deg",
                format!("{} is outside (0, 90]", self.max_slope_deg),
            );
        }
        if !(0.0..=1.0).contains(&self.max_steep_fraction) {
            return bad(
                "max_steep_fraction",
                format!("{} is outside [0, 1]", self.max_steep_fraction),
            );
        }
        Ok(())
    }
}

/// Counts and errors of one triangulation.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct TriangulationStats {
    /// Valid input points (pixels or cloud points after merging coincident ones).
    pub input_points: usize,
    /// Output vertices.
    pub vertices: usize,
    /// Output triangles.
    pub triangles: usize,
    /// Triangles of the full pixel grid, `2 (W - 1)(H - 1)` (0 for clouds).
    pub grid_triangles: usize,
    /// Triangles the pixel grid has over valid pixels only (per 2 x 2 cell: 2 with four
    /// valid corners, 1 with three; 0 for clouds): the mesh a plain grid triangulation
    /// would write, the fair size to compare [`Self::triangles`] with.
    pub valid_grid_triangles: usize,
    /// Delaunay triangles cut because they bridged a jump or spanned invalid pixels.
    pub cut_triangles: usize,
    /// Valid input points not covered by any output triangle.
    pub uncovered_points: usize,
    /// Largest point-to-triangle distance over covered points (metres).
    pub max_error_m: f64,
    /// Mean point-to-triangle distance over covered points (metres).
    pub mean_error_m: f64,
    /// Vertex insertions (refinement).
    pub insertions: usize,
    /// Vertex removals that stood (decimation).
    pub removals: usize,
    /// Wall-clock time (seconds).
    pub seconds: f64,
}

/// A triangulation with its 2-D domain.
#[derive(Debug, Clone, PartialEq)]
pub struct Triangulation {
    /// The mesh: 3-D vertices in the frame of the input points (a range image's sensor
    /// frame), faces oriented toward the sensor (for clouds: toward the plane normal, which
    /// points to the cloud's viewpoint when it has one).
    pub mesh: TriangleMesh,
    /// Domain coordinates of each mesh vertex: `(column, row)` pixels for range images,
    /// best-fit-plane coordinates (metres) for clouds.
    pub domain: Vec<nalgebra::Point2<f64>>,
    /// Input index of each mesh vertex (row-major pixel index or cloud point index).
    pub source_index: Vec<u32>,
    /// Counts, errors and time.
    pub stats: TriangulationStats,
}

// ---------------------------------------------------------------------------------------
// Domains

/// What a triangle's scan found besides its points.
#[derive(Debug, Clone, Copy, Default)]
struct Hazard {
    invalid: bool,
    jump: bool,
}

trait Domain: Sync {
    fn len(&self) -> usize;
    fn coord(&self, i: u32) -> Point2<f64>;
    fn point(&self, i: u32) -> Point3<f64>;
    fn component(&self, i: u32) -> u32;
    fn boundary(&self, i: u32) -> bool;
    /// Visits the valid points in the closed domain triangle.
    fn scan(&self, tri: [u32; 3], visit: &mut dyn FnMut(u32)) -> Hazard;
}

struct GridDomain<'a> {
    img: &'a RangeImage,
    w: i64,
    h: i64,
    jump_right: Vec<bool>,
    jump_down: Vec<bool>,
    comp: Vec<u32>,
    boundary: Vec<bool>,
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[parent[x as usize] as usize];
        parent[x as usize] = p;
        x = p;
    }
    x
}

impl<'a> GridDomain<'a> {
    fn new(img: &'a RangeImage, jump: JumpThreshold) -> Self {
        let (w, h) = (img.width, img.height);
        let n = w * h;
        let ok = |i: usize| img.valid[i];
        let dist = |a: usize, b: usize| (img.points[a] - img.points[b]).norm();
        let threshold = match jump {
            JumpThreshold::Absolute(t) => t,
            JumpThreshold::Off => f64::INFINITY,
            JumpThreshold::RelativeToMedianSpacing(f) => {
                let mut d = Vec::new();
                for r in 0..h {
                    for c in 0..w {
                        let i = r * w + c;
                        if !ok(i) {
                            continue;
                        }
                        if c + 1 < w && ok(i + 1) {
                            d.push(dist(i, i + 1));
                        }
                        if r + 1 < h && ok(i + w) {
                            d.push(dist(i, i + w));
                        }
                    }
                }
                if d.is_empty() {
                    f64::INFINITY
                } else {
                    let m = d.len() / 2;
                    d.select_nth_unstable_by(m, f64::total_cmp);
                    f * d[m]
                }
            }
        };
        let mut jump_right = vec![false; n];
        let mut jump_down = vec![false; n];
        let mut boundary = vec![false; n];
        let mut parent: Vec<u32> = (0..n as u32).collect();
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                if !ok(i) {
                    continue;
                }
                let mut nb = |j: usize, flag: &mut bool, boundary: &mut [bool]| {
                    if !ok(j) {
                        boundary[i] = true;
                    } else if dist(i, j) > threshold {
                        *flag = true;
                        boundary[i] = true;
                        boundary[j] = true;
                    } else {
                        let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j as u32));
                        if a != b {
                            parent[a.max(b) as usize] = a.min(b);
                        }
                    }
                };
                if c + 1 < w {
                    nb(i + 1, &mut jump_right[i], &mut boundary);
                }
                if r + 1 < h {
                    nb(i + w, &mut jump_down[i], &mut boundary);
                }
                if c > 0 && !ok(i - 1) || r > 0 && !ok(i - w) {
                    boundary[i] = true;
                }
            }
        }
        let comp = (0..n as u32).map(|i| find(&mut parent, i)).collect();
        Self {
            img,
            w: w as i64,
            h: h as i64,
            jump_right,
            jump_down,
            comp,
            boundary,
        }
    }
}

/// Column span `[lo, hi]` of row `y` inside the CCW integer triangle (empty if lo > hi).
fn row_span(v: &[(i64, i64); 3], y: i64, w: i64) -> (i64, i64) {
    let (mut lo, mut hi) = (0i64, w - 1);
    for k in 0..3 {
        let (ax, ay) = v[k];
        let (bx, by) = v[(k + 1) % 3];
        // E(x, y) = (bx - ax)(y - ay) - (by - ay)(x - ax) >= 0 inside (CCW).
        let a = ay - by;
        let rest = (bx - ax) * (y - ay) - a * ax;
        // a * x + rest >= 0
        match a.cmp(&0) {
            Ordering::Greater => {
                let n = -rest;
                lo = lo.max(-((-n).div_euclid(a)));
            }
            Ordering::Less => {
                hi = hi.min(rest.div_euclid(-a));
            }
            Ordering::Equal => {
                if rest < 0 {
                    return (1, 0);
                }
            }
        }
    }
    (lo, hi)
}

impl Domain for GridDomain<'_> {
    fn len(&self) -> usize {
        self.img.points.len()
    }
    fn coord(&self, i: u32) -> Point2<f64> {
        let w = self.w as u32;
        Point2::new((i % w) as f64, (i / w) as f64)
    }
    fn point(&self, i: u32) -> Point3<f64> {
        self.img.points[i as usize]
    }
    fn component(&self, i: u32) -> u32 {
        self.comp[i as usize]
    }
    fn boundary(&self, i: u32) -> bool {
        self.boundary[i as usize]
    }
    fn scan(&self, tri: [u32; 3], visit: &mut dyn FnMut(u32)) -> Hazard {
        let w = self.w;
        let mut v = tri.map(|i| ((i as i64) % w, (i as i64) / w));
        let area2 = (v[1].0 - v[0].0) * (v[2].1 - v[0].1) - (v[1].1 - v[0].1) * (v[2].0 - v[0].0);
        if area2 < 0 {
            v.swap(1, 2);
        }
        let y0 = v.iter().map(|p| p.1).min().unwrap_or(0).max(0);
        let y1 = v.iter().map(|p| p.1).max().unwrap_or(-1).min(self.h - 1);
        let mut hz = Hazard::default();
        let mut prev: Option<(i64, i64)> = None;
        for y in y0..=y1 {
            let (lo, hi) = row_span(&v, y, w);
            if lo <= hi {
                for x in lo..=hi {
                    let i = (y * w + x) as usize;
                    if !self.img.valid[i] {
                        hz.invalid = true;
                        continue;
                    }
                    if x < hi && self.jump_right[i] {
                        hz.jump = true;
                    }
                    visit(i as u32);
                }
                if let Some((plo, phi)) = prev {
                    let (a, b) = (lo.max(plo), hi.min(phi));
                    for x in a..=b {
                        let i = ((y - 1) * w + x) as usize;
                        if self.jump_down[i] {
                            hz.jump = true;
                            break;
                        }
                    }
                }
                prev = Some((lo, hi));
            } else {
                prev = None;
            }
        }
        hz
    }
}

struct CloudDomain {
    coords: Vec<Point2<f64>>,
    points: Vec<Point3<f64>>,
    origin: (f64, f64),
    cell: f64,
    nx: usize,
    ny: usize,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
}

impl CloudDomain {
    fn new(coords: Vec<Point2<f64>>, points: Vec<Point3<f64>>) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for c in &coords {
            x0 = x0.min(c.x);
            y0 = y0.min(c.y);
            x1 = x1.max(c.x);
            y1 = y1.max(c.y);
        }
        let n = coords.len().max(1);
        let area = ((x1 - x0) * (y1 - y0)).max(1e-300);
        let mut cell = (2.0 * area / n as f64).sqrt().max(1e-12);
        let mut nx = ((x1 - x0) / cell).floor() as usize + 1;
        let mut ny = ((y1 - y0) / cell).floor() as usize + 1;
        while nx.saturating_mul(ny) > 4 * n + 16 {
            cell *= 2.0;
            nx = ((x1 - x0) / cell).floor() as usize + 1;
            ny = ((y1 - y0) / cell).floor() as usize + 1;
        }
        let cell_of = |c: &Point2<f64>| {
            let cx = (((c.x - x0) / cell) as usize).min(nx - 1);
            let cy = (((c.y - y0) / cell) as usize).min(ny - 1);
            cy * nx + cx
        };
        let mut count = vec![0u32; nx * ny + 1];
        for c in &coords {
            count[cell_of(c) + 1] += 1;
        }
        for k in 1..count.len() {
            count[k] += count[k - 1];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; coords.len()];
        for (i, c) in coords.iter().enumerate() {
            let k = cell_of(c);
            items[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        Self {
            coords,
            points,
            origin: (x0, y0),
            cell,
            nx,
            ny,
            cell_start: count,
            cell_items: items,
        }
    }
}

fn orient(a: Point2<f64>, b: Point2<f64>, p: Point2<f64>) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

impl Domain for CloudDomain {
    fn len(&self) -> usize {
        self.coords.len()
    }
    fn coord(&self, i: u32) -> Point2<f64> {
        self.coords[i as usize]
    }
    fn point(&self, i: u32) -> Point3<f64> {
        self.points[i as usize]
    }
    fn component(&self, _i: u32) -> u32 {
        0
    }
    fn boundary(&self, _i: u32) -> bool {
        false
    }
    fn scan(&self, tri: [u32; 3], visit: &mut dyn FnMut(u32)) -> Hazard {
        let mut v = tri.map(|i| self.coords[i as usize]);
        if orient(v[0], v[1], v[2]) < 0.0 {
            v.swap(1, 2);
        }
        let scale = (0..3)
            .map(|k| {
                let (a, b) = (v[k], v[(k + 1) % 3]);
                (b.x - a.x).abs() + (b.y - a.y).abs()
            })
            .fold(0.0, f64::max);
        let eps = -1e-12 * scale * scale;
        let (x0, y0) = self.origin;
        let xs = v.map(|p| p.x);
        let ys = v.map(|p| p.y);
        let lo =
            |z: f64, o: f64, n: usize| (((z - o) / self.cell).floor().max(0.0) as usize).min(n - 1);
        let cx0 = lo(xs.iter().copied().fold(f64::MAX, f64::min), x0, self.nx);
        let cx1 = lo(xs.iter().copied().fold(f64::MIN, f64::max), x0, self.nx);
        let cy0 = lo(ys.iter().copied().fold(f64::MAX, f64::min), y0, self.ny);
        let cy1 = lo(ys.iter().copied().fold(f64::MIN, f64::max), y0, self.ny);
        for cy in cy0..=cy1 {
            for cx in cx0..=cx1 {
                let k = cy * self.nx + cx;
                let (s, e) = (self.cell_start[k] as usize, self.cell_start[k + 1] as usize);
                for &i in &self.cell_items[s..e] {
                    let p = self.coords[i as usize];
                    if orient(v[0], v[1], p) >= eps
                        && orient(v[1], v[2], p) >= eps
                        && orient(v[2], v[0], p) >= eps
                    {
                        visit(i);
                    }
                }
            }
        }
        Hazard::default()
    }
}

// ---------------------------------------------------------------------------------------
// Geometry

/// Exact Euclidean distance from `p` to the closed triangle `(a, b, c)` (Ericson, Real-Time
/// Collision Detection §5.1.5); degenerate triangles fall back to their edges.
pub fn point_triangle_distance(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> f64 {
    (p - closest_point_on_triangle(p, a, b, c)).norm()
}

pub use marr_geom::mesh::closest_point_on_triangle;

// ---------------------------------------------------------------------------------------
// Engine

#[derive(Debug, Clone, Copy, PartialEq)]
struct Vtx {
    pos: Point2<f64>,
    idx: u32,
}

impl HasPosition for Vtx {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.pos
    }
}

type Cdt = ConstrainedDelaunayTriangulation<Vtx, (), (), (), HierarchyHintGenerator<f64>>;

#[derive(Debug, Clone, Copy)]
struct FaceEval {
    worst: Option<u32>,
    worst_err: f64,
    hazardous: bool,
    candidate: Option<u32>,
}

struct Entry {
    key: f64,
    face: FixedFaceHandle<InnerTag>,
    tri: [u32; 3],
    insert: u32,
}

impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        self.key
            .total_cmp(&o.key)
            .then_with(|| o.insert.cmp(&self.insert))
    }
}

fn sorted(mut t: [u32; 3]) -> [u32; 3] {
    t.sort_unstable();
    t
}

struct Engine<'a, D: Domain> {
    d: &'a D,
    cdt: Cdt,
    is_vertex: Vec<bool>,
    tol: f64,
    heap: BinaryHeap<Entry>,
    insertions: usize,
}

impl<'a, D: Domain> Engine<'a, D> {
    fn evaluate(&self, tri: [u32; 3]) -> FaceEval {
        let [a, b, c] = tri.map(|i| self.d.point(i));
        let comp = tri.map(|i| self.d.component(i));
        let centroid = {
            let q = tri.map(|i| self.d.coord(i));
            Point2::new(
                (q[0].x + q[1].x + q[2].x) / 3.0,
                (q[0].y + q[1].y + q[2].y) / 3.0,
            )
        };
        let mut ev = FaceEval {
            worst: None,
            worst_err: 0.0,
            hazardous: comp[0] != comp[1] || comp[1] != comp[2],
            candidate: None,
        };
        let mut cand_key = (true, f64::INFINITY);
        let hz = self.d.scan(tri, &mut |i| {
            if self.is_vertex[i as usize] {
                return;
            }
            let e = point_triangle_distance(&self.d.point(i), &a, &b, &c);
            if ev.worst.is_none() || e > ev.worst_err {
                ev.worst = Some(i);
                ev.worst_err = e;
            }
            let q = self.d.coord(i);
            let key = (
                !self.d.boundary(i),
                (q.x - centroid.x).powi(2) + (q.y - centroid.y).powi(2),
            );
            if key < cand_key {
                cand_key = key;
                ev.candidate = Some(i);
            }
        });
        ev.hazardous |= hz.invalid || hz.jump;
        ev
    }

    fn push(&mut self, face: FixedFaceHandle<InnerTag>) {
        let tri = self.cdt.face(face).vertices().map(|v| v.data().idx);
        let ev = self.evaluate(tri);
        let entry = if ev.hazardous {
            ev.candidate.map(|c| (f64::INFINITY, c))
        } else if ev.worst_err > self.tol {
            ev.worst.map(|w| (ev.worst_err, w))
        } else {
            None
        };
        if let Some((key, insert)) = entry {
            self.heap.push(Entry {
                key,
                face,
                tri: sorted(tri),
                insert,
            });
        }
    }

    fn insert(&mut self, i: u32) -> Result<spade::handles::FixedVertexHandle, SurfaceError> {
        let h = self
            .cdt
            .insert(Vtx {
                pos: self.d.coord(i),
                idx: i,
            })
            .map_err(|e| SurfaceError::Triangulation {
                index: i as usize,
                reason: format!("{e:?}"),
            })?;
        self.is_vertex[i as usize] = true;
        Ok(h)
    }

    fn star_faces(&self, h: spade::handles::FixedVertexHandle) -> Vec<FixedFaceHandle<InnerTag>> {
        self.cdt
            .vertex(h)
            .out_edges()
            .filter_map(|e| e.face().as_inner().map(|f| f.fix()))
            .collect()
    }

    fn refine(&mut self) -> Result<(), SurfaceError> {
        while let Some(e) = self.heap.pop() {
            let current = sorted(self.cdt.face(e.face).vertices().map(|v| v.data().idx));
            if current != e.tri || self.is_vertex[e.insert as usize] {
                continue;
            }
            let h = self.insert(e.insert)?;
            self.insertions += 1;
            for f in self.star_faces(h) {
                self.push(f);
            }
        }
        Ok(())
    }

    fn push_all(&mut self) {
        self.heap.clear();
        let faces: Vec<_> = self.cdt.fixed_inner_faces().collect();
        for f in faces {
            self.push(f);
        }
    }

    /// One decimation pass; returns the removals that stood.
    fn decimate(&mut self) -> Result<usize, SurfaceError> {
        // Candidates: interior (non-hull) vertices, ordered by distance to their ring plane.
        let mut cands: Vec<(f64, u32)> = Vec::new();
        for v in self.cdt.vertices() {
            let mut ring = Vec::new();
            let mut on_hull = false;
            for e in v.out_edges() {
                if e.face().is_outer() {
                    on_hull = true;
                    break;
                }
                ring.push(self.d.point(e.to().data().idx));
            }
            if on_hull || ring.len() < 3 {
                continue;
            }
            let p = self.d.point(v.data().idx);
            let est = fit_plane_pca(&ring)
                .map(|pl| (p - pl.centroid).dot(&pl.normal).abs())
                .unwrap_or(f64::INFINITY);
            cands.push((est, v.data().idx));
        }
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut removed = 0;
        for &(_, idx) in &cands {
            let pos = self.d.coord(idx);
            let Some(h) = self.cdt.locate_vertex(pos).map(|v| v.fix()) else {
                continue;
            };
            let mut ring: Vec<u32> = Vec::new();
            let mut skip = false;
            for e in self.cdt.vertex(h).out_edges() {
                if e.face().is_outer() {
                    skip = true;
                    break;
                }
                ring.push(e.to().data().idx);
            }
            // A vertex next to a cut (hazardous) triangle stays: its star defines the cut.
            if !skip {
                for f in self.star_faces(h) {
                    let tri = self.cdt.face(f).vertices().map(|v| v.data().idx);
                    let c = tri.map(|i| self.d.component(i));
                    if c[0] != c[1] || c[1] != c[2] || self.evaluate(tri).hazardous {
                        skip = true;
                        break;
                    }
                }
            }
            if skip {
                continue;
            }
            self.cdt.remove(h);
            self.is_vertex[idx as usize] = false;
            let mut ok = true;
            let mut seen: Vec<[u32; 3]> = Vec::new();
            'ring: for &w in &ring {
                let Some(wh) = self.cdt.locate_vertex(self.d.coord(w)) else {
                    ok = false;
                    break;
                };
                for e in wh.out_edges() {
                    let Some(f) = e.face().as_inner() else {
                        continue;
                    };
                    let tri = f.vertices().map(|v| v.data().idx);
                    if !tri.iter().all(|t| ring.contains(t)) {
                        continue;
                    }
                    let key = sorted(tri);
                    if seen.contains(&key) {
                        continue;
                    }
                    seen.push(key);
                    let ev = self.evaluate(tri);
                    if ev.hazardous || ev.worst_err > self.tol {
                        ok = false;
                        break 'ring;
                    }
                }
            }
            if ok {
                removed += 1;
            } else {
                self.insert(idx)?;
            }
        }
        Ok(removed)
    }
}

fn hull_2d(mut pts: Vec<(f64, f64, u32)>) -> Vec<u32> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup_by(|a, b| a.0 == b.0 && a.1 == b.1);
    if pts.len() < 3 {
        return pts.iter().map(|p| p.2).collect();
    }
    let cross = |o: &(f64, f64, u32), a: &(f64, f64, u32), b: &(f64, f64, u32)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64, u32)> = Vec::with_capacity(2 * pts.len());
    for p in pts.iter() {
        while hull.len() >= 2 && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(*p);
    }
    let lower = hull.len() + 1;
    for p in pts.iter().rev().skip(1) {
        while hull.len() >= lower && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(*p);
    }
    hull.pop();
    hull.iter().map(|p| p.2).collect()
}

/// Which way output faces should face.
enum Facing {
    /// Toward the origin of the points' frame (pinhole, scanners other than Cyberware grids).
    Origin,
    /// Toward `-z` (orthographic rays along `+z`).
    MinusZ,
    /// Along this direction (clouds; `+z` for Cyberware grids).
    Along(Vector3<f64>),
}

fn run<D: Domain>(
    d: &D,
    hull_candidates: Vec<u32>,
    input_points: usize,
    params: &TriangulateParams,
    facing: Facing,
    start: Instant,
) -> Result<Triangulation, SurfaceError> {
    let hull = hull_2d(
        hull_candidates
            .iter()
            .map(|&i| {
                let q = d.coord(i);
                (q.x, q.y, i)
            })
            .collect(),
    );
    if hull.len() < 3 {
        return Err(SurfaceError::NotEnoughPoints {
            what: "a triangulation (non-collinear domain points)",
            need: 3,
            got: hull.len(),
        });
    }
    let mut eng = Engine {
        d,
        cdt: Cdt::new(),
        is_vertex: vec![false; d.len()],
        tol: params.tolerance,
        heap: BinaryHeap::new(),
        insertions: 0,
    };
    for &i in &hull {
        eng.insert(i)?;
    }
    eng.push_all();
    eng.refine()?;
    let mut removals = 0;
    for _ in 0..params.decimation_passes {
        let r = eng.decimate()?;
        removals += r;
        eng.push_all();
        eng.refine()?;
        if r == 0 {
            break;
        }
    }

    // Collect kept faces and per-point errors.
    let mut err = vec![f64::INFINITY; d.len()];
    let mut kept: Vec<[u32; 3]> = Vec::new();
    let mut cut = 0usize;
    for f in eng.cdt.inner_faces() {
        let tri = f.vertices().map(|v| v.data().idx);
        let ev = eng.evaluate(tri);
        if ev.hazardous {
            cut += 1;
            continue;
        }
        let [a, b, c] = tri.map(|i| d.point(i));
        d.scan(tri, &mut |i| {
            let e = if eng.is_vertex[i as usize] {
                0.0
            } else {
                point_triangle_distance(&d.point(i), &a, &b, &c)
            };
            if e < err[i as usize] {
                err[i as usize] = e;
            }
        });
        for &i in &tri {
            err[i as usize] = 0.0;
        }
        kept.push(tri);
    }
    let (mut max_e, mut sum_e, mut covered) = (0.0f64, 0.0, 0usize);
    for e in err.iter().filter(|e| e.is_finite()) {
        max_e = max_e.max(*e);
        sum_e += e;
        covered += 1;
    }
    // Compact vertices.
    let mut map = vec![u32::MAX; d.len()];
    let mut vertices = Vec::new();
    let mut domain = Vec::new();
    let mut source = Vec::new();
    let mut faces = Vec::with_capacity(kept.len());
    for tri in &kept {
        let mut f = [0u32; 3];
        for (k, &i) in tri.iter().enumerate() {
            if map[i as usize] == u32::MAX {
                map[i as usize] = vertices.len() as u32;
                vertices.push(d.point(i));
                let q = d.coord(i);
                domain.push(nalgebra::Point2::new(q.x, q.y));
                source.push(i);
            }
            f[k] = map[i as usize];
        }
        faces.push(f);
    }
    // Orientation: spade faces are CCW in the domain; flip all if most face away.
    let mut votes = 0i64;
    for f in &faces {
        let [a, b, c] = f.map(|i| vertices[i as usize]);
        let n = (b - a).cross(&(c - a));
        let centroid = (a.coords + b.coords + c.coords) / 3.0;
        let s = match &facing {
            Facing::Origin => -n.dot(&centroid),
            Facing::MinusZ => -n.z,
            Facing::Along(dir) => n.dot(dir),
        };
        votes += if s >= 0.0 { 1 } else { -1 };
    }
    if votes < 0 {
        for f in &mut faces {
            f.swap(1, 2);
        }
    }
    let stats = TriangulationStats {
        input_points,
        vertices: vertices.len(),
        triangles: faces.len(),
        grid_triangles: 0,
        valid_grid_triangles: 0,
        cut_triangles: cut,
        uncovered_points: input_points.saturating_sub(covered),
        max_error_m: max_e,
        mean_error_m: if covered > 0 {
            sum_e / covered as f64
        } else {
            0.0
        },
        insertions: eng.insertions,
        removals,
        seconds: 0.0,
    };
    let mesh = TriangleMesh {
        vertices,
        faces,
        ..Default::default()
    };
    let mut out = Triangulation {
        mesh,
        domain,
        source_index: source,
        stats,
    };
    out.stats.seconds = start.elapsed().as_secs_f64();
    Ok(out)
}

/// Triangulates a range image over its pixel grid to `params.tolerance` (see the module
/// docs for the algorithm, the error measure and the handling of depth jumps).
///
/// # Errors
/// [`SurfaceError::InvalidParameter`] for bad parameters, [`SurfaceError::Geom`] for an
/// inconsistent image, [`SurfaceError::NotEnoughPoints`] when the valid pixels do not span
/// a triangle, [`SurfaceError::NoPlane`] when their points are identical or collinear.
///
/// # Example
/// ```
/// use marr_geom::{RangeImage, SensorModel, PinholeIntrinsics};
/// use marr_surface::triangulate::{triangulate_range_image, TriangulateParams};
/// let k = PinholeIntrinsics { fx: 100.0, fy: 100.0, cx: 16.0, cy: 12.0 };
/// let img = RangeImage::from_depth(32, 24, &[2.0; 32 * 24], SensorModel::Pinhole(k)).unwrap();
/// let t = triangulate_range_image(&img, &TriangulateParams::default()).unwrap();
/// assert_eq!(t.stats.triangles, 2); // a wall needs only its four corners
/// assert!(t.stats.max_error_m < 1e-12);
/// ```
pub fn triangulate_range_image(
    img: &RangeImage,
    params: &TriangulateParams,
) -> Result<Triangulation, SurfaceError> {
    let start = Instant::now();
    params.validate()?;
    img.validate()?;
    if img.width.max(img.height) > (1 << 20) || img.len() > u32::MAX as usize / 2 {
        return Err(SurfaceError::InvalidParameter {
            name: "image",
            reason: format!("{} x {} pixels is too large", img.width, img.height),
        });
    }
    // A grid of identical (or collinear) points would give zero-area triangles.
    let valid_points = img
        .points
        .iter()
        .zip(&img.valid)
        .filter(|(_, v)| **v)
        .map(|(p, _)| p);
    if img.valid_count() >= 3 && !crate::spans_plane(valid_points) {
        return Err(SurfaceError::NoPlane {
            points: img.valid_count(),
        });
    }
    let d = GridDomain::new(img, params.jump);
    // Hull candidates: the first and last valid pixel of every row.
    let mut hc = Vec::new();
    for r in 0..img.height {
        let row = r * img.width;
        let first = (0..img.width).find(|&c| img.valid[row + c]);
        let last = (0..img.width).rev().find(|&c| img.valid[row + c]);
        if let (Some(a), Some(b)) = (first, last) {
            hc.push((row + a) as u32);
            if b != a {
                hc.push((row + b) as u32);
            }
        }
    }
    // Toward the sensor by `SensorModel::toward_sensor`'s rule: a Cyberware grid (the
    // Stanford scans) looks along -z from far away, so its faces face +z (before: toward the
    // origin, inside the bunny, so point-to-triangle ICP's normal test rejected every pair).
    let facing = match img.sensor {
        SensorModel::Orthographic { .. } => Facing::MinusZ,
        ref s if s.is_cyberware() => Facing::Along(Vector3::z()),
        _ => Facing::Origin,
    };
    let n_valid = img.valid_count();
    let mut t = run(&d, hc, n_valid, params, facing, start)?;
    t.stats.grid_triangles = 2 * img.width.saturating_sub(1) * img.height.saturating_sub(1);
    t.stats.valid_grid_triangles = (1..img.height)
        .flat_map(|r| (1..img.width).map(move |c| (r, c)))
        .map(|(r, c)| {
            let corners = [(r - 1, c - 1), (r - 1, c), (r, c - 1), (r, c)];
            match corners
                .iter()
                .filter(|&&(y, x)| img.get(y, x).is_some())
                .count()
            {
                4 => 2,
                3 => 1,
                _ => 0,
            }
        })
        .sum();
    t.stats.seconds = start.elapsed().as_secs_f64();
    Ok(t)
}

/// Triangulates an unorganised cloud over its best-fit (PCA) plane to `params.tolerance`.
///
/// Non-finite points are skipped; points with identical plane coordinates are merged (the
/// first is kept). `source_index` refers to the input cloud.
///
/// # Errors
/// [`SurfaceError::NotHeightField`] when the cloud folds over the plane (see the module
/// docs), [`SurfaceError::NotEnoughPoints`] for fewer than 3 non-collinear points,
/// [`SurfaceError::Feature`] from the normal estimation, [`SurfaceError::InvalidParameter`].
pub fn triangulate_cloud(
    cloud: &PointCloud,
    params: &TriangulateParams,
) -> Result<Triangulation, SurfaceError> {
    let start = Instant::now();
    params.validate()?;
    let finite: Vec<usize> = cloud.finite_indices();
    if finite.len() < 3 {
        return Err(SurfaceError::NotEnoughPoints {
            what: "a cloud triangulation",
            need: 3,
            got: finite.len(),
        });
    }
    let pts: Vec<Point3<f64>> = finite.iter().map(|&i| cloud.points[i]).collect();
    let plane = fit_plane_pca(&pts).ok_or(SurfaceError::NoPlane { points: pts.len() })?;
    let mut normal = plane.normal.normalize();
    if let Some(vp) = &cloud.viewpoint {
        if normal.dot(&(vp.translation.vector - plane.centroid.coords)) < 0.0 {
            normal = -normal;
        }
    }
    // Height-field check on PCA normals.
    let sub = PointCloud::from_points(pts.clone());
    let k = 12.min(pts.len());
    if k >= 3 {
        let nr = estimate_normals(
            &sub,
            &NormalParams {
                neighborhood: Neighborhood::Knn(k),
                orientation: marr_features::normals::Orientation::Viewpoint(
                    plane.centroid + normal * 1e6,
                ),
                ..Default::default()
            },
        )?;
        let cos_max = params.max_slope_deg.to_radians().cos();
        let steep = nr
            .normals
            .iter()
            .filter(|n| n.x.is_finite() && n.dot(&normal).abs() < cos_max)
            .count();
        let allowed = (params.max_steep_fraction * pts.len() as f64).floor() as usize;
        if steep > allowed {
            return Err(SurfaceError::NotHeightField {
                steep,
                total: pts.len(),
                max_angle_deg: params.max_slope_deg,
                allowed,
            });
        }
    }
    let (e1, e2) = {
        let a = if normal.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = normal.cross(&a).normalize();
        (e1, normal.cross(&e1))
    };
    let mut order: Vec<(Point2<f64>, usize)> = pts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let q = p - plane.centroid;
            (Point2::new(q.dot(&e1), q.dot(&e2)), i)
        })
        .collect();
    order.sort_by(|a, b| {
        a.0.x
            .total_cmp(&b.0.x)
            .then(a.0.y.total_cmp(&b.0.y))
            .then(a.1.cmp(&b.1))
    });
    order.dedup_by(|a, b| a.0 == b.0);
    order.sort_by_key(|o| o.1);
    let coords: Vec<Point2<f64>> = order.iter().map(|o| o.0).collect();
    let kept_pts: Vec<Point3<f64>> = order.iter().map(|o| pts[o.1]).collect();
    let src: Vec<u32> = order.iter().map(|o| finite[o.1] as u32).collect();
    let n = coords.len();
    let d = CloudDomain::new(coords, kept_pts);
    let mut t = run(
        &d,
        (0..n as u32).collect(),
        n,
        params,
        Facing::Along(normal),
        start,
    )?;
    for s in &mut t.source_index {
        *s = src[*s as usize];
    }
    t.stats.seconds = start.elapsed().as_secs_f64();
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_span_matches_brute_force() {
        let tris = [
            [(0i64, 0i64), (9, 2), (3, 7)],
            [(5, 0), (6, 9), (0, 4)],
            [(0, 0), (10, 1), (10, 0)],
        ];
        for t in tris {
            let mut v = t;
            let a2 = (v[1].0 - v[0].0) * (v[2].1 - v[0].1) - (v[1].1 - v[0].1) * (v[2].0 - v[0].0);
            if a2 < 0 {
                v.swap(1, 2);
            }
            for y in 0..10 {
                let (lo, hi) = row_span(&v, y, 20);
                for x in 0..20 {
                    let inside = (0..3).all(|k| {
                        let (ax, ay) = v[k];
                        let (bx, by) = v[(k + 1) % 3];
                        (bx - ax) * (y - ay) - (by - ay) * (x - ax) >= 0
                    });
                    assert_eq!(inside, x >= lo && x <= hi, "tri {t:?} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn closest_point_regions() {
        let a = Point3::new(0.0, 0.0, 0.0);
        let b = Point3::new(1.0, 0.0, 0.0);
        let c = Point3::new(0.0, 1.0, 0.0);
        let d = |p: Point3<f64>| point_triangle_distance(&p, &a, &b, &c);
        assert!((d(Point3::new(0.2, 0.2, 0.5)) - 0.5).abs() < 1e-15);
        assert!((d(Point3::new(-1.0, -1.0, 0.0)) - 2f64.sqrt()).abs() < 1e-15);
        assert!((d(Point3::new(1.0, 1.0, 0.0)) - 0.5f64.sqrt()).abs() < 1e-15);
        assert!((d(Point3::new(0.5, -2.0, 0.0)) - 2.0).abs() < 1e-15);
    }
}
