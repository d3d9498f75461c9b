//! Normal orientation: toward a known viewpoint, or consistent propagation over a minimum
//! spanning tree when no viewpoint is known.
//!
//! A PCA normal is only defined up to sign. With a viewpoint (the sensor of a range view) the
//! sign is chosen so that the normal faces it: `n · (viewpoint - p) >= 0`.
//!
//! Without one, [`orient_by_propagation`] follows H. Hoppe, T. DeRose, T. Duchamp,
//! J. McDonald, W. Stuetzle, *Surface reconstruction from unorganized points*, SIGGRAPH 1992,
//! §3.3: build the (symmetrised) k-nearest-neighbour graph, weight the edge `(i, j)` by
//! `1 - |n_i · n_j|` (low cost between nearly parallel normals), take its minimum spanning
//! tree and flip each normal to agree with its tree parent, walking down from a seed. Each
//! connected component gets its own seed.
//!
//! The weight does not depend on the normals' signs, so the tree is built first, by
//! Kruskal's algorithm (a parallel sort of the edges, then a union-find pass), and walked
//! afterwards. Prim's algorithm with a binary heap, which this replaced (issue 14 item 9),
//! gives the same tree up to ties and took 8.5 s of the 9.8 s of `marr normals` on 1M
//! points; see `marr bench orient` for the time now and Open3D's.
//!
//! **Seed rule (differs from Hoppe's "largest z gets n_z > 0"):** the seed of a component is
//! its point farthest from the component's centroid, and its normal is flipped to point away
//! from the centroid (`n · (p - c) > 0`). The farthest point lies on the convex hull, where
//! the outward normal of a closed surface is parallel to `p - c`, so closed models end up with
//! outward normals independently of the coordinate frame. For an open surface the global sign
//! is deterministic but arbitrary; give a viewpoint when there is one.
//!
//! Written by hand (Kruskal with a union-find over the k-NN lists, ~100 lines): no maintained
//! crate offers MST normal propagation over a kiddo graph without copying the graph into its
//! own types.

use crate::FeatureError;
use marr_geom::SensorModel;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// Parameters of [`orient_by_propagation`].
#[derive(Debug, Clone, PartialEq)]
pub struct PropagationParams {
    /// Neighbours per point in the Riemannian graph (Hoppe et al. use k ≈ 8-12; default 10).
    pub k: usize,
}

impl Default for PropagationParams {
    fn default() -> Self {
        Self { k: 10 }
    }
}

impl PropagationParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`FeatureError::InvalidParameter`] if `k == 0`.
    pub fn validate(&self) -> Result<(), FeatureError> {
        if self.k == 0 {
            return Err(FeatureError::InvalidParameter {
                name: "k",
                reason: "propagation needs at least one neighbour".into(),
            });
        }
        Ok(())
    }
}

/// What [`orient_by_propagation`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct PropagationReport {
    /// Number of connected components of the neighbour graph (each seeded separately).
    pub components: usize,
    /// The seed point of each component (index into the cloud).
    pub seeds: Vec<usize>,
    /// How many normals changed sign.
    pub flipped: usize,
    /// Points skipped because their position or normal is not finite.
    pub skipped: usize,
}

fn finite_point(p: &Point3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

fn finite_vector(v: &Vector3<f64>) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

/// Flips every normal that faces away from `viewpoint` (so `n · (viewpoint - p) >= 0`);
/// returns the number flipped. NaN normals are left as they are.
///
/// # Example
/// ```
/// use marr_features::orient::orient_toward_viewpoint;
/// use nalgebra::{Point3, Vector3};
/// let pts = [Point3::new(0.0, 0.0, 1.0)];
/// let mut n = [Vector3::new(0.0, 0.0, 1.0)];
/// assert_eq!(orient_toward_viewpoint(&pts, &mut n, &Point3::origin()), 1);
/// assert_eq!(n[0].z, -1.0);
/// ```
pub fn orient_toward_viewpoint(
    points: &[Point3<f64>],
    normals: &mut [Vector3<f64>],
    viewpoint: &Point3<f64>,
) -> usize {
    normals
        .par_iter_mut()
        .zip(points.par_iter())
        .map(|(n, p)| {
            if n.dot(&(viewpoint - p)) < 0.0 {
                *n = -*n;
                1
            } else {
                0
            }
        })
        .sum()
}

/// Flips `n` (sensor frame) when it faces away from the sensor seen from the sensor-frame
/// point `p`, i.e. when `n · sensor.toward_sensor(p) < 0`
/// ([`SensorModel::toward_sensor`]: toward the origin for a pinhole, `-z` for parallel rays
/// along `+z`, `+z` for a Cyberware grid); returns whether it flipped. A normal at right
/// angles to that direction, or NaN, is kept. The one sign rule of range-view normals:
/// [`crate::normals::estimate_normals_range_image`] applies it per pixel, and callers
/// with normals estimated on a flattened range image apply it through
/// [`orient_toward_sensor`].
///
/// # Example
/// ```
/// use marr_features::orient::face_sensor;
/// use marr_geom::{PinholeIntrinsics, SensorModel};
/// use nalgebra::{Point3, Vector3};
/// let pinhole = SensorModel::Pinhole(PinholeIntrinsics::PRIMESENSE);
/// let mut n = Vector3::new(0.0, 0.0, 1.0);
/// assert!(face_sensor(&mut n, &Point3::new(0.0, 0.0, 1.0), &pinhole));
/// assert_eq!(n.z, -1.0, "a pinhole sits at the origin, behind the point");
/// ```
pub fn face_sensor(n: &mut Vector3<f64>, p: &Point3<f64>, sensor: &SensorModel) -> bool {
    let flip = n.dot(&sensor.toward_sensor(p)) < 0.0;
    if flip {
        *n = -*n;
    }
    flip
}

/// [`face_sensor`] for every normal of the points of a range view (sensor frame, points
/// and normals index for index); returns the number flipped.
pub fn orient_toward_sensor(
    points: &[Point3<f64>],
    normals: &mut [Vector3<f64>],
    sensor: &SensorModel,
) -> usize {
    normals
        .iter_mut()
        .zip(points)
        .map(|(n, p)| usize::from(face_sensor(n, p, sensor)))
        .sum()
}

/// Orients `normals` consistently by minimum-spanning-tree propagation (Hoppe et al. 1992;
/// see the module docs for the seed rule). Points with a non-finite position or normal take
/// no part and keep their normal.
///
/// # Errors
/// [`FeatureError::InvalidParameter`] for bad parameters or `normals.len() != points.len()`.
///
/// # Example
/// ```
/// use marr_features::orient::{orient_by_propagation, PropagationParams};
/// use nalgebra::{Point3, Vector3};
/// // A small sphere with random signs ends up with outward normals.
/// let pts: Vec<Point3<f64>> = (0..400).map(|i| {
///     let z = 1.0 - 2.0 * (i as f64 + 0.5) / 400.0;
///     let a = i as f64 * 2.399963;
///     let r = (1.0 - z * z).sqrt();
///     Point3::new(r * a.cos(), r * a.sin(), z)
/// }).collect();
/// let mut n: Vec<Vector3<f64>> = pts.iter().enumerate()
///     .map(|(i, p)| if i % 3 == 0 { -p.coords } else { p.coords }).collect();
/// orient_by_propagation(&pts, &mut n, &PropagationParams::default()).unwrap();
/// assert!(n.iter().zip(&pts).all(|(n, p)| n.dot(&p.coords) > 0.0));
/// ```
pub fn orient_by_propagation(
    points: &[Point3<f64>],
    normals: &mut [Vector3<f64>],
    params: &PropagationParams,
) -> Result<PropagationReport, FeatureError> {
    params.validate()?;
    if normals.len() != points.len() {
        return Err(FeatureError::InvalidParameter {
            name: "normals",
            reason: format!("{} normals for {} points", normals.len(), points.len()),
        });
    }
    // Vertices: points with finite position and normal.
    let vertex_of: Vec<usize> = (0..points.len())
        .filter(|&i| finite_point(&points[i]) && finite_vector(&normals[i]))
        .collect();
    let skipped = points.len() - vertex_of.len();
    let mut report = PropagationReport {
        components: 0,
        seeds: Vec::new(),
        flipped: 0,
        skipped,
    };
    if vertex_of.is_empty() {
        return Ok(report);
    }
    let n = vertex_of.len();
    let pts: Vec<Point3<f64>> = vertex_of.iter().map(|&i| points[i]).collect();
    let nrm: Vec<Vector3<f64>> = vertex_of.iter().map(|&i| normals[i]).collect();
    let k = params.k.min(n.saturating_sub(1));
    // k-NN lists (self excluded), flat, u32::MAX for missing slots.
    let knn = crate::normals::knn_graph(&pts, k)?;
    // Edges (a < b) of the k-NN graph weighted by 1 - |n_a . n_b| (the weight does not
    // depend on the signs, so the tree can be built before anything is flipped). The f32 bit
    // patterns of non-negative weights sort like the values; (weight, a, b) is unique per
    // edge, so the sort, and with it the tree, is deterministic.
    let mut edges: Vec<(u32, u32, u32)> = knn
        .par_chunks(k.max(1))
        .enumerate()
        .flat_map_iter(|(i, row)| {
            let nrm = &nrm;
            row.iter().filter(|&&j| j != u32::MAX).map(move |&j| {
                let (a, b) = if (i as u32) < j {
                    (i as u32, j)
                } else {
                    (j, i as u32)
                };
                let w = (1.0 - nrm[a as usize].dot(&nrm[b as usize]).abs()).max(0.0) as f32;
                (w.to_bits(), a, b)
            })
        })
        .collect();
    drop(knn);
    edges.par_sort_unstable();
    edges.dedup();
    // Kruskal: the minimum spanning forest, one tree per connected component.
    let mut sets = DisjointSets::new(n);
    let mut tree_edges: Vec<(u32, u32)> = Vec::with_capacity(n.saturating_sub(1));
    for &(_, a, b) in &edges {
        if sets.union(a, b) {
            tree_edges.push((a, b));
            if tree_edges.len() + 1 == n {
                break;
            }
        }
    }
    drop(edges);
    // The forest in CSR form.
    let mut start = vec![0usize; n + 1];
    for &(a, b) in &tree_edges {
        start[a as usize + 1] += 1;
        start[b as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut adj = vec![0u32; start[n]];
    for &(a, b) in &tree_edges {
        adj[fill[a as usize]] = b;
        fill[a as usize] += 1;
        adj[fill[b as usize]] = a;
        fill[b as usize] += 1;
    }
    drop(tree_edges);

    // Components in order of their lowest vertex.
    let mut comp_of_root = vec![u32::MAX; n];
    let mut members: Vec<Vec<u32>> = Vec::new();
    for u in 0..n as u32 {
        let r = sets.find(u) as usize;
        if comp_of_root[r] == u32::MAX {
            comp_of_root[r] = members.len() as u32;
            members.push(Vec::new());
        }
        members[comp_of_root[r] as usize].push(u);
    }

    let mut oriented = nrm.clone();
    let mut visited = vec![false; n];
    let mut queue = std::collections::VecDeque::new();
    for list in &members {
        // Seed: farthest point from the component centroid, normal pointing away from it.
        let centroid = list
            .iter()
            .fold(Vector3::zeros(), |acc, &u| acc + pts[u as usize].coords)
            / list.len() as f64;
        let mut seed = list[0] as usize;
        let mut best = -1.0;
        for &u in list {
            let d = (pts[u as usize].coords - centroid).norm_squared();
            if d > best || (d == best && (u as usize) < seed) {
                best = d;
                seed = u as usize;
            }
        }
        if oriented[seed].dot(&(pts[seed].coords - centroid)) < 0.0 {
            oriented[seed] = -oriented[seed];
        }
        report.seeds.push(vertex_of[seed]);
        // Down the tree from the seed: each normal agrees with its parent's.
        visited[seed] = true;
        queue.push_back(seed as u32);
        while let Some(u) = queue.pop_front() {
            let u = u as usize;
            for &v in &adj[start[u]..start[u + 1]] {
                let v = v as usize;
                if !visited[v] {
                    visited[v] = true;
                    if oriented[u].dot(&oriented[v]) < 0.0 {
                        oriented[v] = -oriented[v];
                    }
                    queue.push_back(v as u32);
                }
            }
        }
    }
    report.components = members.len();
    for (vi, &i) in vertex_of.iter().enumerate() {
        if oriented[vi].dot(&normals[i]) < 0.0 {
            report.flipped += 1;
        }
        normals[i] = oriented[vi];
    }
    Ok(report)
}

/// Union-find with path halving and union by size (Kruskal's forest).
struct DisjointSets {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let gp = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = gp;
            x = gp;
        }
        x
    }

    /// Joins the sets of `a` and `b`; false when they were one set already.
    fn union(&mut self, a: u32, b: u32) -> bool {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        if self.size[ra as usize] < self.size[rb as usize] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb as usize] = ra;
        self.size[ra as usize] += self.size[rb as usize];
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each sensor model's direction: a pinhole's origin, an orthographic grid's `-z`, a
    /// Cyberware grid's `+z`; a normal at right angles is kept.
    #[test]
    fn normals_face_each_sensor_model() {
        let p = Point3::new(0.1, 0.0, 1.0);
        let cyberware = SensorModel::Scanner {
            description: "is_cyberware_data 1".into(),
        };
        let ortho = SensorModel::Orthographic {
            x0: 0.0,
            y0: 0.0,
            dx: 1e-3,
            dy: 1e-3,
        };
        let pinhole = SensorModel::Pinhole(marr_geom::PinholeIntrinsics::PRIMESENSE);
        for (sensor, want_z) in [(&pinhole, -1.0), (&ortho, -1.0), (&cyberware, 1.0)] {
            for start in [1.0, -1.0] {
                let mut n = Vector3::new(0.0, 0.0, start);
                assert_eq!(
                    face_sensor(&mut n, &p, sensor),
                    start != want_z,
                    "{sensor:?}"
                );
                assert_eq!(n.z, want_z, "{sensor:?} from {start}");
            }
        }
        let mut side = Vector3::new(0.0, 1.0, 0.0);
        assert!(!face_sensor(&mut side, &p, &ortho), "at right angles: kept");
        let mut ns = vec![Vector3::z(), -Vector3::z(), Vector3::z()];
        assert_eq!(orient_toward_sensor(&[p, p, p], &mut ns, &cyberware), 1);
        assert!(ns.iter().all(|n| n.z == 1.0));
    }
}
