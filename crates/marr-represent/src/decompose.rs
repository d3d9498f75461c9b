//! Part decomposition of a mesh at the **zero crossings of Gaussian curvature** and the
//! **extrema of the principal curvatures** (seed 000, "Object decomposition and hierarchical
//! representation": "for surface-based decomposition, we use the zero crossings of the
//! Gaussian curvature and the extrema of the principal curvatures"), giving a part graph.
//!
//! # What is implemented, exactly
//! 1. **Curvature per vertex.** `K`, `H` and `k2 = H - sqrt(max(H² - K, 0))` from the
//!    discrete operators of [`marr_features::curvature::mesh::curvature_mesh`] (angle deficit
//!    and cotangent Laplacian; `K` satisfies Gauss-Bonnet exactly); the direction of `k2`
//!    from the tangent-frame quadric fit [`marr_features::curvature::cloud::curvature_cloud`]
//!    over the [`DecomposeParams::curvature_neighbors`] nearest vertices, with the outward
//!    vertex normals (turned to the outward normal: convex positive). The fit's own `k2` is
//!    not used: next to the pole of a UV sphere (64 vertices on a 2 mm ring) the 20 nearest
//!    vertices lie on one or two rings, the quadric is ill-conditioned and its `k2` came out
//!    below `-1/L` (a false crease on a sphere), while the discrete `k2` stays positive.
//! 2. **Smoothing.** `K` and `k2` are averaged over each vertex's one-ring
//!    [`DecomposeParams::smoothing_iterations`] times (uniform weights; NaN values skipped).
//! 3. **Zero crossings of K.** Each face takes the sign class of the mean `K` of its corners
//!    with a dead band: elliptic (`K L² > ε`), hyperbolic (`K L² < -ε`), parabolic/flat
//!    otherwise, with `L = sqrt(A / 4π)` the radius of the sphere of the mesh's area `A` (so
//!    the band is scale-free) and `ε` = [`DecomposeParams::gaussian_dead_band`]. Adjacent
//!    faces of different classes are not connected: the cuts run along the zero crossings
//!    of `K` (and along the edges of flat/parabolic zones, where `K` vanishes).
//! 4. **Extrema of the principal curvatures: the minima rule** (Hoffman & Richards, *Parts of
//!    recognition*, 1984). A vertex is a crease vertex when its `k2` is negative,
//!    `k2 L < -`[`DecomposeParams::minima_threshold`], and it is a local minimum of `k2`
//!    along its own principal direction: no larger than `k2` at every one-ring neighbour
//!    lying within 60° of `±dir2`, with at least one such neighbour on each side. These are
//!    the negative minima of the smaller principal curvature along its line of curvature,
//!    i.e. the concave creases where two parts meet; it is the part of the seed's "extrema of
//!    principal curvatures" criterion that marks part boundaries (the maxima of `k1` mark
//!    convex ridges, which the seed's Fig. 9 shows as features inside parts, so they are not
//!    cut). The faces touching a crease vertex form the cut band.
//! 5. **Regions.** Connected components of the face graph over faces of one sign class,
//!    excluding the cut band. Regions smaller than [`DecomposeParams::min_part_area_rel`] of
//!    the mesh area are merged, smallest first, into the neighbour with which they share the
//!    longest boundary; the cut-band faces then join the nearest region (breadth-first over
//!    the face graph, ties to the lower face index).
//! 6. **Part graph.** Parts are numbered by decreasing area; two parts are adjacent when
//!    they share an edge, weighted by the total length of the shared edges.
//!
//! Written by hand (no crate segments meshes by curvature); curvature comes from
//! `marr_features`.

use crate::RepresentError;
use marr_features::curvature::cloud::{curvature_cloud, CloudCurvatureParams, CloudNeighborhood};
use marr_features::curvature::mesh::curvature_mesh;
use marr_geom::{PointCloud, TriangleMesh, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};

/// Parameters of [`decompose_mesh`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DecomposeParams {
    /// Nearest vertices of the quadric fit for `k2` and its direction (default 20).
    pub curvature_neighbors: usize,
    /// One-ring averaging passes over `K` and `k2` (default 2).
    pub smoothing_iterations: usize,
    /// Dead band of the sign of `K`, in units of `1/L²` (`L = sqrt(area / 4π)`; default 0.1:
    /// a sphere has `K L² = 1`).
    pub gaussian_dead_band: f64,
    /// A crease needs `k2 < -minima_threshold / L` (default 1.0: concave at least as
    /// strongly as the area-equivalent sphere is convex).
    pub minima_threshold: f64,
    /// Regions smaller than this fraction of the mesh area are merged (default 0.02).
    pub min_part_area_rel: f64,
}

impl Default for DecomposeParams {
    fn default() -> Self {
        Self {
            curvature_neighbors: 20,
            smoothing_iterations: 2,
            gaussian_dead_band: 0.1,
            minima_threshold: 1.0,
            min_part_area_rel: 0.02,
        }
    }
}

impl DecomposeParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`RepresentError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), RepresentError> {
        let bad = |name: &'static str, reason: String| {
            Err(RepresentError::InvalidParameter { name, reason })
        };
        if self.curvature_neighbors < 6 {
            return bad(
                "curvature_neighbors",
                format!("a quadric needs >= 6, got {}", self.curvature_neighbors),
            );
        }
        if !(self.gaussian_dead_band.is_finite() && self.gaussian_dead_band >= 0.0) {
            return bad(
                "gaussian_dead_band",
                format!("must be >= 0, got {}", self.gaussian_dead_band),
            );
        }
        if !(self.minima_threshold.is_finite() && self.minima_threshold >= 0.0) {
            return bad(
                "minima_threshold",
                format!("must be >= 0, got {}", self.minima_threshold),
            );
        }
        if !(self.min_part_area_rel.is_finite() && (0.0..1.0).contains(&self.min_part_area_rel)) {
            return bad(
                "min_part_area_rel",
                format!("must be in [0, 1), got {}", self.min_part_area_rel),
            );
        }
        Ok(())
    }
}

/// Sign class of the Gaussian curvature of a part (from its area-weighted mean `K`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SurfaceKind {
    /// `K > 0` (convex or concave cap).
    Elliptic,
    /// `K < 0` (saddle).
    Hyperbolic,
    /// `K` within the dead band (cylinder, cone, plane).
    Parabolic,
}

/// Summary statistics of a per-vertex quantity over a part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Area-weighted mean.
    pub mean: f64,
    /// Median over the vertices.
    pub median: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

/// One part of the decomposition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Part {
    /// Part id (index in [`PartGraph::parts`]; also the face label).
    pub label: u32,
    /// Faces of the part (indices into the mesh).
    pub faces: Vec<u32>,
    /// Area (m^2).
    pub area: f64,
    /// Mean curvature over the part's vertices (1/m).
    pub mean_curvature: Stats,
    /// Gaussian curvature over the part's vertices (1/m^2).
    pub gaussian_curvature: Stats,
    /// Sign class of the mean Gaussian curvature.
    pub kind: SurfaceKind,
}

/// Two adjacent parts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PartAdjacency {
    /// Smaller part label.
    pub a: u32,
    /// Larger part label.
    pub b: u32,
    /// Total length of the shared edges (metres).
    pub boundary_length: f64,
}

/// The hierarchical representation: parts and their adjacency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartGraph {
    /// Parts by decreasing area.
    pub parts: Vec<Part>,
    /// Adjacent part pairs, sorted by `(a, b)`.
    pub adjacency: Vec<PartAdjacency>,
    /// Part label of every face (usable as [`TriangleMesh::face_labels`]).
    pub labels: Vec<u32>,
    /// Vertices marked by the minima rule.
    pub crease_vertices: Vec<u32>,
}

impl PartGraph {
    /// Labels of the parts adjacent to `label`, ascending.
    pub fn neighbors(&self, label: u32) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .adjacency
            .iter()
            .filter_map(|e| {
                if e.a == label {
                    Some(e.b)
                } else if e.b == label {
                    Some(e.a)
                } else {
                    None
                }
            })
            .collect();
        v.sort_unstable();
        v
    }
}

fn smooth(values: &mut [f64], ring: &[Vec<u32>], iterations: usize) {
    for _ in 0..iterations {
        let prev = values.to_vec();
        for (v, nb) in ring.iter().enumerate() {
            if !prev[v].is_finite() {
                continue;
            }
            let (mut s, mut n) = (prev[v], 1.0);
            for &u in nb {
                let x = prev[u as usize];
                if x.is_finite() {
                    s += x;
                    n += 1.0;
                }
            }
            values[v] = s / n;
        }
    }
}

/// Decomposes a closed triangle mesh into parts (module doc) and builds the part graph.
///
/// # Errors
/// [`RepresentError::InvalidParameter`] from [`DecomposeParams::validate`];
/// [`RepresentError::Geom`] for bad face indices; [`RepresentError::EmptyMesh`] when no
/// triangle has positive area; [`RepresentError::Feature`] from the curvature fit.
pub fn decompose_mesh(
    mesh: &TriangleMesh,
    params: &DecomposeParams,
) -> Result<PartGraph, RepresentError> {
    params.validate()?;
    mesh.validate()?;
    let nf = mesh.faces.len();
    let nv = mesh.vertices.len();
    let face_area: Vec<f64> = (0..nf)
        .map(|f| {
            let a = 0.5 * mesh.face_cross(f).norm();
            if a.is_finite() {
                a
            } else {
                0.0
            }
        })
        .collect();
    let total: f64 = face_area.iter().sum();
    if total.is_nan() || total <= 0.0 {
        return Err(RepresentError::EmptyMesh {
            what: "part decomposition",
        });
    }
    let l = (total / (4.0 * std::f64::consts::PI)).sqrt();

    // 1. Curvature.
    let mc = curvature_mesh(mesh);
    let normals = mesh.compute_vertex_normals();
    let cloud = PointCloud {
        points: mesh.vertices.clone(),
        ..Default::default()
    };
    let k = params.curvature_neighbors.min(nv.max(6));
    let field = if nv >= 6 {
        curvature_cloud(
            &cloud,
            Some(&normals),
            &CloudCurvatureParams {
                neighborhood: CloudNeighborhood::Knn(k),
            },
        )?
    } else {
        marr_features::curvature::CurvatureField::nan(nv)
    };
    let mut k2 = mc.field.k2.clone();
    let mut dir2 = vec![Vector3::new(f64::NAN, f64::NAN, f64::NAN); nv];
    for v in 0..nv {
        dir2[v] = if field.normals[v].dot(&normals[v]) >= 0.0 {
            field.dir2[v]
        } else {
            // Fit normal points inward: the signs flip and the roles of k1 and k2 swap.
            field.dir1[v]
        };
    }
    let mut gauss = mc.field.gaussian.clone();
    let mean_curv = mc.field.mean.clone();

    // One-ring adjacency.
    let mut ring: Vec<Vec<u32>> = vec![Vec::new(); nv];
    for f in &mesh.faces {
        for i in 0..3 {
            let (a, b) = (f[i], f[(i + 1) % 3]);
            if a != b {
                ring[a as usize].push(b);
                ring[b as usize].push(a);
            }
        }
    }
    for r in &mut ring {
        r.sort_unstable();
        r.dedup();
    }

    // 2. Smoothing.
    smooth(&mut gauss, &ring, params.smoothing_iterations);
    smooth(&mut k2, &ring, params.smoothing_iterations);

    // 4. Minima rule.
    let cos60 = 0.5;
    let mut crease = vec![false; nv];
    for v in 0..nv {
        let (kv, d) = (k2[v], dir2[v]);
        if kv.is_nan() || kv * l >= -params.minima_threshold || !d.iter().all(|x| x.is_finite()) {
            continue;
        }
        let (mut fwd, mut bwd, mut is_min) = (false, false, true);
        for &u in &ring[v] {
            let e = mesh.vertices[u as usize] - mesh.vertices[v];
            let en = e.norm();
            if en <= 0.0 {
                continue;
            }
            let c = e.dot(&d) / en;
            if c.abs() < cos60 {
                continue;
            }
            if c > 0.0 {
                fwd = true;
            } else {
                bwd = true;
            }
            let ku = k2[u as usize];
            if ku.is_finite() && ku < kv {
                is_min = false;
                break;
            }
        }
        crease[v] = is_min && fwd && bwd;
    }

    // 3. Face classes.
    let eps = params.gaussian_dead_band / (l * l);
    let class: Vec<i8> = mesh
        .faces
        .iter()
        .map(|f| {
            let ks: Vec<f64> = f
                .iter()
                .map(|&v| gauss[v as usize])
                .filter(|x| x.is_finite())
                .collect();
            if ks.is_empty() {
                return 0;
            }
            let m = ks.iter().sum::<f64>() / ks.len() as f64;
            if m > eps {
                1
            } else if m < -eps {
                -1
            } else {
                0
            }
        })
        .collect();
    let cut: Vec<bool> = mesh
        .faces
        .iter()
        .map(|f| f.iter().any(|&v| crease[v as usize]))
        .collect();

    // 5. Regions.
    let adj = mesh.face_adjacency();
    const NONE: u32 = u32::MAX;
    let mut region = vec![NONE; nf];
    let mut nreg = 0u32;
    for s in 0..nf {
        if region[s] != NONE || cut[s] || face_area[s] <= 0.0 {
            continue;
        }
        region[s] = nreg;
        let mut q = VecDeque::from([s]);
        while let Some(f) = q.pop_front() {
            for g in adj[f].iter().flatten() {
                let g = *g as usize;
                if region[g] == NONE && !cut[g] && face_area[g] > 0.0 && class[g] == class[f] {
                    region[g] = nreg;
                    q.push_back(g);
                }
            }
        }
        nreg += 1;
    }
    let edge_len = |f: usize, i: usize| {
        let fa = mesh.faces[f];
        (mesh.vertices[fa[(i + 1) % 3] as usize] - mesh.vertices[fa[i] as usize]).norm()
    };
    // Merge small regions into their longest-boundary neighbour (union-find on region ids).
    let mut parent: Vec<u32> = (0..nreg).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            let g = p[p[x as usize] as usize];
            p[x as usize] = g;
            x = g;
        }
        x
    }
    let min_area = params.min_part_area_rel * total;
    // Each root region's faces (in increasing order when used) and area, kept up to date as
    // regions merge, so each merge costs the small region's faces, not the whole mesh (a
    // mesh of 8,000 separate triangles took 14 s when every step rescanned every face).
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); nreg as usize];
    let mut area = vec![0.0f64; nreg as usize];
    for f in 0..nf {
        if region[f] != NONE {
            members[region[f] as usize].push(f);
            area[region[f] as usize] += face_area[f];
        }
    }
    let mut roots = nreg as usize;
    // Candidates smallest first (area, then id), as the rule says; entries whose region has
    // merged away or grown since are stale and skipped.
    #[derive(PartialEq)]
    struct Candidate(f64, u32);
    impl Eq for Candidate {}
    impl PartialOrd for Candidate {
        fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Candidate {
        // Reversed: BinaryHeap pops the largest, we want the smallest.
        fn cmp(&self, o: &Self) -> std::cmp::Ordering {
            o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
        }
    }
    let mut heap: std::collections::BinaryHeap<Candidate> = (0..nreg)
        .filter(|&r| area[r as usize] < min_area)
        .map(|r| Candidate(area[r as usize], r))
        .collect();
    // Small regions with no neighbour at all (a separate small component) stay as they are.
    let mut stuck = std::collections::BTreeSet::new();
    while let Some(Candidate(a, small)) = heap.pop() {
        let is_current = parent[small as usize] == small && area[small as usize] == a;
        if !is_current || stuck.contains(&small) || a >= min_area {
            continue;
        }
        if roots <= 1 {
            break;
        }
        members[small as usize].sort_unstable();
        let mut shared: BTreeMap<u32, f64> = BTreeMap::new();
        for &f in &members[small as usize] {
            for (i, g) in adj[f].iter().enumerate() {
                let Some(g) = g else { continue };
                let rg = region[*g as usize];
                if rg == NONE {
                    continue;
                }
                let rg = find(&mut parent, rg);
                if rg != small {
                    *shared.entry(rg).or_default() += edge_len(f, i);
                }
            }
        }
        // Across a cut band a region has no direct neighbour: grow through the band.
        let target = shared
            .iter()
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(&r, _)| r)
            .or_else(|| {
                nearest_region_through_band(
                    &adj,
                    &region,
                    &mut parent,
                    small,
                    &members[small as usize],
                    find,
                )
            });
        match target {
            Some(t) => {
                parent[small as usize] = t;
                roots -= 1;
                let moved = std::mem::take(&mut members[small as usize]);
                members[t as usize].extend(moved);
                area[t as usize] += area[small as usize];
                if area[t as usize] < min_area {
                    heap.push(Candidate(area[t as usize], t));
                }
            }
            None => {
                stuck.insert(small);
            }
        }
    }
    for r in region.iter_mut() {
        if *r != NONE {
            *r = find(&mut parent, *r);
        }
    }
    // Cut-band (and zero-area) faces join the nearest region.
    let mut q: VecDeque<usize> = (0..nf).filter(|&f| region[f] != NONE).collect();
    while let Some(f) = q.pop_front() {
        for g in adj[f].iter().flatten() {
            let g = *g as usize;
            if region[g] == NONE {
                region[g] = region[f];
                q.push_back(g);
            }
        }
    }
    // Faces in components with no region at all (all cut): one region each component.
    let mut extra = nreg;
    for s in 0..nf {
        if region[s] != NONE {
            continue;
        }
        region[s] = extra;
        let mut q = VecDeque::from([s]);
        while let Some(f) = q.pop_front() {
            for g in adj[f].iter().flatten() {
                let g = *g as usize;
                if region[g] == NONE {
                    region[g] = extra;
                    q.push_back(g);
                }
            }
        }
        extra += 1;
    }

    // 6. Parts by decreasing area.
    let mut area: BTreeMap<u32, f64> = BTreeMap::new();
    for f in 0..nf {
        *area.entry(region[f]).or_default() += face_area[f];
    }
    let mut order: Vec<(u32, f64)> = area.into_iter().collect();
    order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut relabel: BTreeMap<u32, u32> = BTreeMap::new();
    for (i, (r, _)) in order.iter().enumerate() {
        relabel.insert(*r, i as u32);
    }
    let labels: Vec<u32> = region.iter().map(|r| relabel[r]).collect();
    let np = order.len();
    let mut faces_of: Vec<Vec<u32>> = vec![Vec::new(); np];
    for (f, &lab) in labels.iter().enumerate() {
        faces_of[lab as usize].push(f as u32);
    }
    let mut parts = Vec::with_capacity(np);
    for (lab, faces) in faces_of.into_iter().enumerate() {
        // Vertex weights: a third of the area of each of the part's faces.
        let mut w: BTreeMap<u32, f64> = BTreeMap::new();
        let mut part_area = 0.0;
        for &f in &faces {
            part_area += face_area[f as usize];
            for &v in &mesh.faces[f as usize] {
                *w.entry(v).or_default() += face_area[f as usize] / 3.0;
            }
        }
        let stats = |vals: &[f64]| {
            let (mut s, mut ws, mut lo, mut hi) = (0.0, 0.0, f64::INFINITY, f64::NEG_INFINITY);
            let mut all = Vec::with_capacity(w.len());
            for (&v, &wv) in &w {
                let x = vals[v as usize];
                if x.is_finite() {
                    all.push(x);
                    s += x * wv;
                    ws += wv;
                    lo = lo.min(x);
                    hi = hi.max(x);
                }
            }
            if ws > 0.0 {
                all.sort_by(f64::total_cmp);
                Stats {
                    mean: s / ws,
                    median: all[all.len() / 2],
                    min: lo,
                    max: hi,
                }
            } else {
                Stats {
                    mean: f64::NAN,
                    median: f64::NAN,
                    min: f64::NAN,
                    max: f64::NAN,
                }
            }
        };
        let h = stats(&mean_curv);
        let kst = stats(&mc.field.gaussian);
        let kind = if kst.mean > eps {
            SurfaceKind::Elliptic
        } else if kst.mean < -eps {
            SurfaceKind::Hyperbolic
        } else {
            SurfaceKind::Parabolic
        };
        parts.push(Part {
            label: lab as u32,
            faces,
            area: part_area,
            mean_curvature: h,
            gaussian_curvature: kst,
            kind,
        });
    }
    let mut shared: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    for f in 0..nf {
        for (i, g) in adj[f].iter().enumerate() {
            let Some(g) = g else { continue };
            let g = *g as usize;
            if g > f && labels[g] != labels[f] {
                let (a, b) = (labels[f].min(labels[g]), labels[f].max(labels[g]));
                *shared.entry((a, b)).or_default() += edge_len(f, i);
            }
        }
    }
    let adjacency = shared
        .into_iter()
        .map(|((a, b), len)| PartAdjacency {
            a,
            b,
            boundary_length: len,
        })
        .collect();
    Ok(PartGraph {
        parts,
        adjacency,
        labels,
        crease_vertices: (0..nv as u32).filter(|&v| crease[v as usize]).collect(),
    })
}

/// The region reached first from `small` by a breadth-first search through unlabelled
/// (cut-band) faces.
fn nearest_region_through_band(
    adj: &[[Option<u32>; 3]],
    region: &[u32],
    parent: &mut [u32],
    small: u32,
    small_faces: &[usize],
    find: fn(&mut [u32], u32) -> u32,
) -> Option<u32> {
    const NONE: u32 = u32::MAX;
    // Only the faces reached are touched: the search costs the band around the region.
    let mut seen: std::collections::HashSet<usize> = small_faces.iter().copied().collect();
    let mut q: VecDeque<usize> = small_faces.iter().copied().collect();
    while let Some(f) = q.pop_front() {
        for g in adj[f].iter().flatten() {
            let g = *g as usize;
            if !seen.insert(g) {
                continue;
            }
            if region[g] != NONE {
                let r = find(parent, region[g]);
                if r != small {
                    return Some(r);
                }
            } else {
                q.push_back(g);
            }
        }
    }
    None
}
