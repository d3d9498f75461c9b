//! Surface reconstruction of a whole object (a merged multi-view model) to a tolerance:
//! the 3D Delaunay triangulation of a subset of the points restricted to the surface, refined
//! by adding points until every input point lies within the tolerance (seed 002 §3.2).
//!
//! **In:** a cloud in metres (any frame) with outward normals (estimated and oriented when
//! absent). **Out:** a [`TriangleMesh`] in the same frame, faces counter-clockwise seen from
//! outside, vertices a subset of the input points, and a report of what was skipped.
//!
//! # Algorithm
//! 1. Outliers (mean distance to the 8 nearest neighbours beyond
//!    [`ReconstructParams::outlier_spacing_factor`] median spacings) are removed and
//!    reported; they take no further part.
//! 2. A sparse subset (one point per voxel of [`ReconstructParams::initial_spacing_factor`]
//!    times the median point spacing, the point nearest the voxel's mean) is inserted into a
//!    3D Delaunay triangulation ([`crate::delaunay3`], exact predicates).
//! 3. The surface is the implicit zero set of `f(x) = n_v · (x - p_v)`, `p_v` the vertex
//!    nearest `x` (Hoppe et al. 1992, over the inserted samples). A Delaunay face belongs to
//!    the *restricted* Delaunay triangulation when its dual Voronoi edge crosses the
//!    surface, i.e. when `f` has opposite signs at the circumcentres (Voronoi vertices) of
//!    its two tetrahedra; at a Voronoi vertex the nearest samples are the tetrahedron's own
//!    four vertices, so `f` there is the mean of their four tangent-plane distances (O(1) a
//!    tetrahedron; the nearest input point instead costs a k-d query that degenerates to a
//!    scan at medial-axis points, 68 % of the run on a sphere). Labelling each tetrahedron
//!    inside (`f(circumcentre) < 0`; outside when the circumcentre leaves the data's
//!    bounding box) or outside, the restricted faces are exactly the faces between an inside
//!    and an outside tetrahedron, oriented from inside to outside: the output is the
//!    oriented boundary of a union of tetrahedra, so no triangle is flipped and the mesh is
//!    closed wherever the data is.
//! 4. Where the data does not close (the bunny's base, holes between views), `f` extends
//!    past the data; a face is kept only when an input point lies within
//!    [`ReconstructParams::coverage_factor`] median spacings of its centroid, which leaves a
//!    boundary there. Around an edge shared by more than two faces the labels alternate
//!    more than twice; the ring's tetrahedra smaller (by circumradius) than its median take
//!    the ring's majority label ([`ReconstructParams::repair_passes`]); faces still on such
//!    edges are dropped (reported), as are connected pieces of fewer than
//!    [`ReconstructParams::min_component_faces`].
//! 5. Every input point's distance to its nearest triangle is measured; each triangle with
//!    points beyond the tolerance takes its farthest one (the seed's candidates for
//!    addition), points with no triangle near take one per voxel (size halved every round
//!    from the initial spacing, no smaller than twice the median spacing), and steps 3-5
//!    repeat until every point is within the tolerance or [`ReconstructParams::max_rounds`]
//!    is reached. Points still beyond the tolerance are reported as uncovered, never
//!    silently dropped.
//!
//! Setting `MARR_TRACE_RESTRICTED=1` prints the time of each stage and round on stderr.
//!
//! # Known limit
//! The orientation is consistent across every edge, but where thin tetrahedra near the
//! surface are labelled against their neighbours the surface folds: on the merged bunny
//! 2.7 % of the faces (0.9 % of the area) face against the scans' normals
//! (`crates/marr/tests/triangulate_bunny.rs`).
//!
//! # Deviation from the paper
//! The seed also removes vertices whose removal keeps the tolerance. Vertex deletion from a
//! 3D Delaunay triangulation is not implemented here; instead the refinement starts sparse
//! and inserts only the worst point per triangle per round, so few vertices are needed (on the
//! 8 merged bunny scans at 0.5 mm, fewer than 10 % of the points; see the README).

use crate::delaunay3::{Delaunay3, Insertion};
use crate::SurfaceError;
use marr_features::normals::{estimate_normals, NormalParams, Orientation};
use marr_geom::mesh::closest_point_on_triangle;
use marr_geom::neighbors::{median_spacing, KdIndex};
use marr_geom::{Point3, PointCloud, TriangleMesh, Vector3, WatertightReport};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::HashMap;

/// Outward-facing vertex orders of the face opposite vertex `i` of a positively oriented
/// tetrahedron (`robust::orient3d > 0`).
const FACES: [[usize; 3]; 4] = [[1, 3, 2], [0, 2, 3], [0, 3, 1], [0, 1, 2]];

/// Parameters of [`reconstruct_surface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconstructParams {
    /// Largest allowed distance of a (non-outlier) input point from the mesh (metres;
    /// default 0.0005 = 0.5 mm, the figure of issue 18 for the bunny).
    pub tolerance: f64,
    /// Spacing of the initial sparse subset, in median point spacings (default 8).
    pub initial_spacing_factor: f64,
    /// A face is kept only when an input point lies within this many median spacings of its
    /// centroid (default 4; the rest are gaps in the data and leave a boundary).
    pub coverage_factor: f64,
    /// Refinement rounds at most (default 24).
    pub max_rounds: usize,
    /// Connected pieces with fewer faces are dropped and reported (default 20).
    pub min_component_faces: usize,
    /// Passes of the label repair at non-manifold edges (module docs, step 4; default 3,
    /// 0 = drop their faces at once).
    pub repair_passes: usize,
    /// A point is an outlier when the mean distance to its 8 nearest neighbours exceeds
    /// this many median spacings (default 10; `None` keeps all). A scale-aware rule: the
    /// statistical filter (mean + 3 standard deviations of the same means) removed 599 of
    /// the merged bunny's 203,369 points, most of them real samples of its sparsely scanned
    /// underside, which the mesh then bridged 2-5 mm off the zippered mesh.
    pub outlier_spacing_factor: Option<f64>,
    /// Neighbours for normals when the cloud has none (default 20, PCA, orientation by
    /// spanning-tree propagation, then outward).
    pub normal_k: usize,
}

impl Default for ReconstructParams {
    fn default() -> Self {
        Self {
            tolerance: 0.0005,
            initial_spacing_factor: 8.0,
            coverage_factor: 4.0,
            max_rounds: 24,
            min_component_faces: 20,
            repair_passes: 3,
            outlier_spacing_factor: Some(10.0),
            normal_k: 20,
        }
    }
}

impl ReconstructParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`SurfaceError::InvalidParameter`] for a non-positive tolerance or factor, zero
    /// rounds or `normal_k < 3`.
    pub fn validate(&self) -> Result<(), SurfaceError> {
        let bad = |name, reason: String| Err(SurfaceError::InvalidParameter { name, reason });
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad("tolerance", format!("{} m is not positive", self.tolerance));
        }
        if !(self.initial_spacing_factor.is_finite() && self.initial_spacing_factor >= 1.0) {
            return bad(
                "initial_spacing_factor",
                format!("{} is not >= 1", self.initial_spacing_factor),
            );
        }
        if !(self.coverage_factor.is_finite() && self.coverage_factor > 0.0) {
            return bad(
                "coverage_factor",
                format!("{} is not positive", self.coverage_factor),
            );
        }
        if self.max_rounds == 0 {
            return bad("max_rounds", "at least one round".into());
        }
        if self.normal_k < 3 {
            return bad(
                "normal_k",
                format!("a plane needs >= 3, got {}", self.normal_k),
            );
        }
        if let Some(f) = self.outlier_spacing_factor {
            if !(f.is_finite() && f > 0.0) {
                return bad("outlier_spacing_factor", format!("{f} is not positive"));
            }
        }
        Ok(())
    }
}

/// Counts, errors and what was skipped in one reconstruction.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ReconstructionStats {
    /// Finite input points.
    pub input_points: usize,
    /// Points removed by the outlier filter.
    pub outliers: usize,
    /// Whether normals were estimated (the cloud had none).
    pub normals_estimated: bool,
    /// Median point spacing (metres).
    pub median_spacing_m: f64,
    /// Mesh vertices (a subset of the input points).
    pub vertices: usize,
    /// Mesh triangles.
    pub triangles: usize,
    /// Points inserted into the 3D Delaunay triangulation.
    pub delaunay_points: usize,
    /// Refinement rounds run.
    pub rounds: usize,
    /// Non-outlier points farther than the tolerance from the mesh at the end (not covered
    /// or not reached within the rounds).
    pub uncovered_points: usize,
    /// Largest distance from a covered non-outlier point to the mesh (metres).
    pub max_error_m: f64,
    /// Mean distance of the covered non-outlier points to the mesh (metres).
    pub mean_error_m: f64,
    /// Restricted faces dropped because no input point lies near them (data gaps).
    pub gap_faces: usize,
    /// Faces dropped on edges shared by more than two faces.
    pub non_manifold_faces: usize,
    /// Faces dropped in pieces smaller than `min_component_faces`.
    pub small_piece_faces: usize,
    /// Edges, boundary edges, orientation and watertightness of the output.
    pub topology: WatertightReport,
    /// Seconds spent.
    pub seconds: f64,
}

/// The mesh and its report.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// The surface (vertex normals set from the input normals, outward).
    pub mesh: TriangleMesh,
    /// Input index of every mesh vertex.
    pub source_index: Vec<u32>,
    /// Counts, errors and skipped parts.
    pub stats: ReconstructionStats,
}

/// Normals of `points`, oriented outward: by spanning-tree propagation, then flipped as a
/// whole when the six extreme points (min and max along x, y, z) mostly face inward.
fn outward_normals(points: &[Point3<f64>], k: usize) -> Result<Vec<Vector3<f64>>, SurfaceError> {
    let cloud = PointCloud::from_points(points.to_vec());
    let mut n = estimate_normals(
        &cloud,
        &NormalParams {
            neighborhood: marr_features::normals::Neighborhood::Knn(k),
            orientation: Orientation::Propagate { k: 10 },
            ..Default::default()
        },
    )?
    .normals;
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len() as f64;
    let mut votes = 0i32;
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let best = (0..points.len())
                .filter(|&i| n[i].iter().all(|v| v.is_finite()))
                .max_by(|&a, &b| (sign * points[a][axis]).total_cmp(&(sign * points[b][axis])));
            if let Some(i) = best {
                votes += if n[i].dot(&(points[i].coords - c)) >= 0.0 {
                    1
                } else {
                    -1
                };
            }
        }
    }
    if votes < 0 {
        n.iter_mut().for_each(|v| *v = -*v);
    }
    Ok(n)
}

/// Reconstructs the surface of `cloud` to `params.tolerance` (module docs).
///
/// # Errors
/// [`SurfaceError::InvalidParameter`] for bad parameters, [`SurfaceError::NotEnoughPoints`]
/// for fewer than 4 usable points, [`SurfaceError::NoPlane`] when they span no volume or
/// plane, and the feature layer's errors when normals must be estimated.
///
/// # Example
/// ```
/// use marr_geom::{Point3, PointCloud};
/// use marr_surface::restricted::{reconstruct_surface, ReconstructParams};
/// // A sphere of radius 0.1 m sampled all round (Fibonacci spiral), no normals.
/// let pts: Vec<Point3<f64>> = (0..4000).map(|i| {
///     let z = 1.0 - 2.0 * (i as f64 + 0.5) / 4000.0;
///     let a = i as f64 * 2.399963;
///     let r = (1.0 - z * z).sqrt();
///     Point3::new(0.1 * r * a.cos(), 0.1 * r * a.sin(), 0.1 * z)
/// }).collect();
/// let rec = reconstruct_surface(&PointCloud::from_points(pts), &ReconstructParams {
///     tolerance: 0.001, ..Default::default() }).unwrap();
/// assert!(rec.stats.topology.watertight);
/// assert!(rec.stats.max_error_m <= 0.001);
/// ```
pub fn reconstruct_surface(
    cloud: &PointCloud,
    params: &ReconstructParams,
) -> Result<Reconstruction, SurfaceError> {
    let t0 = std::time::Instant::now();
    params.validate()?;
    // Finite points (with their input indices).
    let finite: Vec<usize> = cloud.finite_indices();
    let input_points = finite.len();
    if input_points < 4 {
        return Err(SurfaceError::NotEnoughPoints {
            what: "surface reconstruction",
            need: 4,
            got: input_points,
        });
    }
    if !crate::spans_plane(finite.iter().map(|&i| &cloud.points[i])) {
        return Err(SurfaceError::NoPlane {
            points: input_points,
        });
    }
    let trace = |what: &str| {
        if std::env::var_os("MARR_TRACE_RESTRICTED").is_some() {
            eprintln!("{what}: {:.3} s", t0.elapsed().as_secs_f64());
        }
    };
    let mut work = cloud.select(&finite);
    let mut keep: Vec<usize> = (0..work.len()).collect();
    let mut outliers = 0;
    if let Some(factor) = params.outlier_spacing_factor {
        let spacing = median_spacing(&work.points, 2000).unwrap_or(0.0);
        let index = KdIndex::build(&work.points)?;
        let limit = factor * spacing;
        let mean_d: Vec<f64> = work
            .points
            .par_iter()
            .map_init(Vec::new, |nb, p| {
                index.knn_into(p, 9, nb);
                let d: f64 = nb.iter().skip(1).map(|n| n.dist_sq.sqrt()).sum();
                d / (nb.len().max(2) - 1) as f64
            })
            .collect();
        keep = (0..work.len()).filter(|&i| mean_d[i] <= limit).collect();
        outliers = work.len() - keep.len();
        work = work.select(&keep);
    }
    // `orig[i]`: index into `cloud` of work point i.
    let orig: Vec<u32> = keep.iter().map(|&k| finite[k] as u32).collect();
    let points = work.points;
    let has_normals = work.normals.as_ref().is_some_and(|n| {
        n.iter().filter(|v| v.iter().all(|c| c.is_finite())).count() * 2 > n.len()
    });
    let normals = if has_normals {
        work.normals.unwrap_or_default()
    } else {
        outward_normals(&points, params.normal_k)?
    };
    // Points with a usable normal define the field.
    let oriented: Vec<usize> = (0..points.len())
        .filter(|&i| normals[i].iter().all(|c| c.is_finite()) && normals[i].norm_squared() > 0.0)
        .collect();
    if oriented.len() < 4 {
        return Err(SurfaceError::NotEnoughPoints {
            what: "surface reconstruction (points with normals)",
            need: 4,
            got: oriented.len(),
        });
    }
    let unit: Vec<Vector3<f64>> = normals
        .iter()
        .map(|n| {
            let l = n.norm();
            if l.is_finite() && l > 0.0 {
                n / l
            } else {
                Vector3::repeat(f64::NAN)
            }
        })
        .collect();
    trace("normals");
    let all_index = KdIndex::build(&points)?;
    let spacing = median_spacing(&points, 2000).unwrap_or(params.tolerance);
    let coverage = params.coverage_factor * spacing;

    // Initial subset.
    let bb = marr_geom::Aabb::from_points(points.iter()).ok_or(SurfaceError::NoPlane {
        points: input_points,
    })?;
    let mut del = Delaunay3::new(bb.min, bb.max);
    let mut vertex_source: Vec<u32> = vec![u32::MAX; 4];
    let mut inserted = vec![false; points.len()];
    let h0 = params.initial_spacing_factor * spacing;
    let initial = voxel_representatives(&points, &(0..points.len()).collect::<Vec<_>>(), h0, None);
    insert_points(
        &mut del,
        &points,
        &initial,
        &mut vertex_source,
        &mut inserted,
    );

    let mut rounds = 0;
    let (mut mesh, mut src, mut dropped);
    let mut dist: Vec<f64>;
    loop {
        rounds += 1;
        let tr = std::time::Instant::now();
        (mesh, src, dropped) = extract(
            &bb,
            &del,
            &vertex_source,
            &points,
            &unit,
            &all_index,
            coverage,
            params,
        );
        if std::env::var_os("MARR_TRACE_RESTRICTED").is_some() {
            eprintln!("  extract {:.3} s", tr.elapsed().as_secs_f64());
        }
        let near = nearest_faces(&mesh, &points);
        dist = near.iter().map(|n| n.0).collect();
        if std::env::var_os("MARR_TRACE_RESTRICTED").is_some() {
            eprintln!(
                "round {rounds}: {} vertices, {} faces, {:.3} s",
                mesh.vertices.len(),
                mesh.faces.len(),
                tr.elapsed().as_secs_f64()
            );
        }
        // The seed's rule: a point farther than the tolerance from its nearest triangle is
        // a candidate; each triangle takes its farthest candidate per round. Points with no
        // triangle near (data gaps, pieces not yet meshed) take one per voxel instead, the
        // voxel halving every round from the initial spacing.
        let mut worst: HashMap<u32, usize> = HashMap::new();
        let mut loose = Vec::new();
        for (i, &(d, f)) in near.iter().enumerate() {
            if d <= params.tolerance || inserted[i] {
                continue;
            }
            if f == u32::MAX {
                loose.push(i);
                continue;
            }
            let e = worst.entry(f).or_insert(i);
            if near[*e].0 < d {
                *e = i;
            }
        }
        if (worst.is_empty() && loose.is_empty()) || rounds >= params.max_rounds {
            break;
        }
        let h = (h0 * 0.5f64.powi(rounds as i32)).max(2.0 * spacing);
        let mut pick = voxel_representatives(&points, &loose, h, Some(&dist));
        // Worst first, and no two insertions in edge-adjacent triangles in one round: an
        // insertion reshapes its neighbours, which often brings them within tolerance too.
        let mut per_face: Vec<(u32, usize)> = worst.into_iter().collect();
        per_face.sort_unstable_by(|a, b| near[b.1].0.total_cmp(&near[a.1].0).then(a.0.cmp(&b.0)));
        let adjacency = mesh.face_adjacency();
        let mut blocked = vec![false; mesh.faces.len()];
        for (f, i) in per_face {
            if blocked[f as usize] {
                continue;
            }
            blocked[f as usize] = true;
            for g in adjacency[f as usize].iter().flatten() {
                blocked[*g as usize] = true;
            }
            pick.push(i);
        }
        let before = del.vertex_count();
        insert_points(&mut del, &points, &pick, &mut vertex_source, &mut inserted);
        if del.vertex_count() == before {
            break;
        }
    }
    let covered: Vec<f64> = dist
        .iter()
        .copied()
        .filter(|d| *d <= params.tolerance)
        .collect();
    let uncovered = dist.len() - covered.len();
    let max_error_m = covered.iter().copied().fold(0.0, f64::max);
    let mean_error_m = covered.iter().sum::<f64>() / covered.len().max(1) as f64;
    mesh.vertex_normals = Some(src.iter().map(|&i| normals[i as usize]).collect());
    let source_index: Vec<u32> = src.iter().map(|&i| orig[i as usize]).collect();
    let topology = mesh.watertight_report();
    let stats = ReconstructionStats {
        input_points,
        outliers,
        normals_estimated: !has_normals,
        median_spacing_m: spacing,
        vertices: mesh.vertices.len(),
        triangles: mesh.faces.len(),
        delaunay_points: del.vertex_count() - 4,
        rounds,
        uncovered_points: uncovered,
        max_error_m,
        mean_error_m,
        gap_faces: dropped.gap,
        non_manifold_faces: dropped.non_manifold,
        small_piece_faces: dropped.small,
        topology,
        seconds: t0.elapsed().as_secs_f64(),
    };
    Ok(Reconstruction {
        mesh,
        source_index,
        stats,
    })
}

/// One point per voxel of size `h` among `subset`: the farthest by `score` when given,
/// else the one nearest the voxel's mean; returned in Morton order for short walks.
fn voxel_representatives(
    points: &[Point3<f64>],
    subset: &[usize],
    h: f64,
    score: Option<&[f64]>,
) -> Vec<usize> {
    let key = |p: &Point3<f64>| {
        (
            (p.x / h).floor() as i64,
            (p.y / h).floor() as i64,
            (p.z / h).floor() as i64,
        )
    };
    // Per voxel: coordinate sum, count, chosen point, its score.
    type Cell = (Vector3<f64>, usize, usize, f64);
    let mut cells: HashMap<(i64, i64, i64), Cell> = HashMap::new();
    for &i in subset {
        let e = cells
            .entry(key(&points[i]))
            .or_insert((Vector3::zeros(), 0, i, f64::NEG_INFINITY));
        e.0 += points[i].coords;
        e.1 += 1;
        if let Some(s) = score {
            if s[i] > e.3 {
                e.2 = i;
                e.3 = s[i];
            }
        }
    }
    if score.is_none() {
        for &i in subset {
            let e = cells.get_mut(&key(&points[i])).expect("cell exists");
            let mean = e.0 / e.1 as f64;
            let d = -(points[i].coords - mean).norm_squared();
            if d > e.3 {
                e.2 = i;
                e.3 = d;
            }
        }
    }
    let mut out: Vec<usize> = cells.values().map(|e| e.2).collect();
    out.sort_unstable();
    let sel: Vec<Point3<f64>> = out.iter().map(|&i| points[i]).collect();
    marr_features::normals::morton_sorted_indices(&sel)
        .into_iter()
        .map(|k| out[k as usize])
        .collect()
}

fn insert_points(
    del: &mut Delaunay3,
    points: &[Point3<f64>],
    which: &[usize],
    vertex_source: &mut Vec<u32>,
    inserted: &mut [bool],
) {
    for &i in which {
        inserted[i] = true;
        if let Insertion::Inserted(v) = del.insert(points[i]) {
            debug_assert_eq!(v as usize, vertex_source.len());
            vertex_source.push(i as u32);
        }
    }
}

/// Faces dropped by [`extract`].
#[derive(Debug, Default, Clone, Copy)]
struct Dropped {
    gap: usize,
    non_manifold: usize,
    small: usize,
}

/// The restricted Delaunay faces (module docs, steps 3-4) as a compact mesh, with the work
/// index of each vertex.
#[allow(clippy::too_many_arguments)]
fn extract(
    bounds: &marr_geom::Aabb,
    del: &Delaunay3,
    vertex_source: &[u32],
    points: &[Point3<f64>],
    unit: &[Vector3<f64>],
    all_index: &KdIndex,
    coverage: f64,
    params: &ReconstructParams,
) -> (TriangleMesh, Vec<u32>, Dropped) {
    let ids: Vec<u32> = del.tets().map(|(t, _)| t).collect();
    let cap = ids.iter().copied().max().map_or(0, |m| m as usize + 1);
    let mut labels: Vec<(u32, bool)> = ids
        .par_iter()
        .map(|&t| {
            // Beyond the data's bounding box is outside the object.
            if !del.is_finite_tet(t) {
                return (t, false);
            }
            let x = del.circumcenter(t).unwrap_or_else(|| {
                let v = del.tet(t).v;
                Point3::from(
                    v.iter()
                        .fold(Vector3::zeros(), |a, &w| a + del.point(w).coords)
                        / 4.0,
                )
            });
            if !bounds.contains(&x) {
                return (t, false);
            }
            // The field at a Voronoi vertex: its nearest samples are the tetrahedron's four
            // vertices (empty sphere), so f is the mean of their tangent-plane distances.
            let (mut f, mut m) = (0.0, 0);
            for &w in &del.tet(t).v {
                let s = vertex_source[w as usize] as usize;
                let n = unit[s];
                if n.x.is_finite() {
                    f += n.dot(&(x - points[s]));
                    m += 1;
                }
            }
            (t, m > 0 && f < 0.0)
        })
        .collect();
    let mut inside = vec![false; cap];
    for &(t, l) in &labels {
        inside[t as usize] = l;
    }
    let mut faces = boundary_faces(del, &labels, &inside);
    // Non-manifold edges (more than two faces: the labels alternate more than twice around
    // the edge, typically thin tetrahedra near the surface whose circumcentre fell on the
    // wrong side by noise): the tetrahedra of the edge's ring with the smaller circumradius
    // than the ring's median take the ring's majority label, a few passes; faces still on
    // such edges are dropped below and reported.
    for _ in 0..params.repair_passes {
        let bad = non_manifold_edges(&faces);
        if bad.is_empty() {
            break;
        }
        let mut rings: HashMap<(u32, u32), Vec<u32>> = HashMap::with_capacity(bad.len());
        for &(t, _) in &labels {
            let v = del.tet(t).v;
            for a in 0..4 {
                for b in a + 1..4 {
                    let e = (v[a].min(v[b]), v[a].max(v[b]));
                    if bad.contains(&e) {
                        rings.entry(e).or_default().push(t);
                    }
                }
            }
        }
        let mut flips: Vec<(u32, bool)> = Vec::new();
        let mut keys: Vec<_> = rings.keys().copied().collect();
        keys.sort_unstable();
        for e in keys {
            let ring = &rings[&e];
            let ins = ring.iter().filter(|&&t| inside[t as usize]).count();
            let majority = ins * 2 > ring.len();
            let radius = |t: u32| {
                del.circumcenter(t)
                    .map_or(f64::INFINITY, |c| (c - del.point(del.tet(t).v[0])).norm())
            };
            let mut r: Vec<f64> = ring.iter().map(|&t| radius(t)).collect();
            let mid = r.len() / 2;
            r.select_nth_unstable_by(mid, f64::total_cmp);
            let median = r[mid];
            for &t in ring {
                if inside[t as usize] != majority && radius(t) <= median {
                    flips.push((t, majority));
                }
            }
        }
        if flips.is_empty() {
            break;
        }
        for (t, l) in flips {
            inside[t as usize] = l;
        }
        for l in labels.iter_mut() {
            l.1 = inside[l.0 as usize];
        }
        faces = boundary_faces(del, &labels, &inside);
    }
    let mut dropped = Dropped::default();
    // Data gaps.
    let before = faces.len();
    faces.retain(|f| {
        let c = Point3::from(
            f.iter()
                .fold(Vector3::zeros(), |a, &v| a + del.point(v).coords)
                / 3.0,
        );
        all_index.nearest(&c).dist_sq <= coverage * coverage
    });
    dropped.gap = before - faces.len();
    // Non-manifold edges.
    let mut edge_count: HashMap<(u32, u32), u32> = HashMap::with_capacity(faces.len() * 2);
    for f in &faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *edge_count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    let before = faces.len();
    faces.retain(|f| {
        (0..3).all(|k| {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            edge_count[&(a.min(b), a.max(b))] <= 2
        })
    });
    dropped.non_manifold = before - faces.len();
    // Small pieces (connected through shared edges).
    let n = faces.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    let mut first: HashMap<(u32, u32), usize> = HashMap::with_capacity(n * 2);
    for (fi, f) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if let Some(&g) = first.get(&(a.min(b), a.max(b))) {
                let (ra, rb) = (find(&mut parent, fi), find(&mut parent, g));
                parent[ra] = rb;
            } else {
                first.insert((a.min(b), a.max(b)), fi);
            }
        }
    }
    let mut size = vec![0usize; n];
    for fi in 0..n {
        let r = find(&mut parent, fi);
        size[r] += 1;
    }
    let mut kept = Vec::with_capacity(n);
    for fi in 0..n {
        let r = find(&mut parent, fi);
        if size[r] >= params.min_component_faces {
            kept.push(faces[fi]);
        }
    }
    dropped.small = n - kept.len();
    // Compact.
    let mut map: HashMap<u32, u32> = HashMap::new();
    let mut vertices = Vec::new();
    let mut src = Vec::new();
    let faces: Vec<[u32; 3]> = kept
        .iter()
        .map(|f| {
            f.map(|v| {
                *map.entry(v).or_insert_with(|| {
                    let s = vertex_source[v as usize];
                    vertices.push(points[s as usize]);
                    src.push(s);
                    (vertices.len() - 1) as u32
                })
            })
        })
        .collect();
    let mesh = TriangleMesh {
        vertices,
        faces,
        ..Default::default()
    };
    (mesh, src, dropped)
}

/// The faces between inside and outside tetrahedra, oriented outward, super corners left
/// out.
fn boundary_faces(del: &Delaunay3, labels: &[(u32, bool)], inside: &[bool]) -> Vec<[u32; 3]> {
    labels
        .par_iter()
        .filter(|(_, l)| *l)
        .flat_map_iter(|&(t, _)| {
            let tet = *del.tet(t);
            (0..4).filter_map(move |i| {
                let nb = tet.n[i];
                if nb != u32::MAX && inside[nb as usize] {
                    return None;
                }
                let f = FACES[i].map(|k| tet.v[k]);
                f.iter().all(|&v| del.is_real(v)).then_some(f)
            })
        })
        .collect()
}

/// Edges used by more than two of `faces`.
fn non_manifold_edges(faces: &[[u32; 3]]) -> std::collections::HashSet<(u32, u32)> {
    let mut count: HashMap<(u32, u32), u32> = HashMap::with_capacity(faces.len() * 2);
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    count
        .into_iter()
        .filter(|&(_, c)| c > 2)
        .map(|(e, _)| e)
        .collect()
}

/// Distance of every point to `mesh` (metres; infinite when the mesh has no face): the
/// nearest of the faces around the 8 mesh vertices nearest each point. Never below the true
/// distance (equal to it whenever the closest face touches one of those vertices), so a
/// tolerance test on it errs on the safe side.
pub fn distances_to_mesh(mesh: &TriangleMesh, points: &[Point3<f64>]) -> Vec<f64> {
    nearest_faces(mesh, points)
        .into_iter()
        .map(|n| n.0)
        .collect()
}

/// [`distances_to_mesh`] with the face reaching it ([`u32::MAX`] when none).
fn nearest_faces(mesh: &TriangleMesh, points: &[Point3<f64>]) -> Vec<(f64, u32)> {
    let none = (f64::INFINITY, u32::MAX);
    if mesh.faces.is_empty() {
        return vec![none; points.len()];
    }
    let Ok(index) = KdIndex::build(&mesh.vertices) else {
        return vec![none; points.len()];
    };
    let mut start = vec![0u32; mesh.vertices.len() + 1];
    for f in &mesh.faces {
        for &v in f {
            start[v as usize + 1] += 1;
        }
    }
    for i in 0..mesh.vertices.len() {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut incident = vec![0u32; mesh.faces.len() * 3];
    for (fi, f) in mesh.faces.iter().enumerate() {
        for &v in f {
            incident[fill[v as usize] as usize] = fi as u32;
            fill[v as usize] += 1;
        }
    }
    points
        .par_iter()
        .map_init(Vec::new, |nb, p| {
            index.knn_into(p, 8, nb);
            let mut best = none;
            for n in nb.iter() {
                let (a, b) = (start[n.index] as usize, start[n.index + 1] as usize);
                for &fi in &incident[a..b] {
                    let [x, y, z] = mesh.triangle(fi as usize);
                    let d = (p - closest_point_on_triangle(p, &x, &y, &z)).norm();
                    if d < best.0 {
                        best = (d, fi);
                    }
                }
            }
            best
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(n: usize, r: f64) -> Vec<Point3<f64>> {
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let a = i as f64 * 2.399963;
                let s = (1.0 - z * z).sqrt();
                Point3::new(r * s * a.cos(), r * s * a.sin(), r * z)
            })
            .collect()
    }

    #[test]
    fn closed_sphere_is_watertight_outward_and_within_tolerance() {
        let pts = sphere(20_000, 0.1);
        let rec = reconstruct_surface(
            &PointCloud::from_points(pts.clone()),
            &ReconstructParams {
                tolerance: 0.0005,
                ..Default::default()
            },
        )
        .unwrap();
        let s = &rec.stats;
        eprintln!("{s:?}");
        assert!(s.topology.watertight, "closed sphere: {:?}", s.topology);
        assert_eq!(s.uncovered_points, 0, "every point within 0.5 mm");
        assert!(s.max_error_m <= 0.0005);
        // A point's own distance to the mesh, measured here again.
        let d = distances_to_mesh(&rec.mesh, &pts);
        assert!(d.iter().all(|&x| x <= 0.0005), "independent check");
        assert!(s.vertices * 10 < pts.len(), "{} vertices", s.vertices);
        // Outward: every face normal points away from the centre.
        let out = rec
            .mesh
            .face_normals()
            .iter()
            .enumerate()
            .filter(|(f, n)| {
                let [a, b, c] = rec.mesh.triangle(*f);
                n.dot(&((a.coords + b.coords + c.coords) / 3.0)) > 0.0
            })
            .count();
        assert_eq!(out, rec.mesh.faces.len(), "all faces outward");
    }
}
