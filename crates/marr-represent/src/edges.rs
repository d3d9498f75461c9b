//! Polyhedral edges by thresholding the change of the surface normal between adjacent faces
//! (seed 000, "Polyhedral representation", Fig. 13: "edge detection ... by thresholding the
//! changes in the surface normal vector along adjacent faces").
//!
//! For every mesh edge shared by exactly two faces, the *bend angle* is the angle between
//! the two unit face normals (0 for coplanar faces, pi/2 for a box edge; it equals pi minus
//! the interior dihedral angle). An edge whose bend angle reaches
//! [`EdgeParams::min_bend_angle_rad`] is a feature edge; it is *convex* when the far vertex
//! of the second face lies behind the plane of the first (a ridge, as on the outside of a
//! box), *concave* otherwise (a valley, as at the floor of a pocket). Edges with one face are
//! boundary edges, with three or more non-manifold; both are reported apart. Feature edges
//! are linked into chains (polylines) through vertices where exactly two feature edges meet.
//!
//! Written by hand: edge classification on an indexed mesh is a few lines over
//! `TriangleMesh::edge_faces`; no crate does it on marr's types.

use marr_geom::{GeomError, TriangleMesh, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Errors of [`detect_edges`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EdgeError {
    /// The mesh is invalid (bad indices, attribute lengths).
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
}

/// Parameters of [`detect_edges`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EdgeParams {
    /// Smallest angle (radians) between adjacent face normals that makes a feature edge.
    /// The seed gives no value; the default 30 deg is the common CAD "sharp edge" angle
    /// (e.g. auto-smooth in modelling tools): above the 5.6 deg between the side facets of a
    /// 64-segment cylinder, below the 90 deg of a box edge.
    pub min_bend_angle_rad: f64,
}

impl Default for EdgeParams {
    fn default() -> Self {
        Self {
            min_bend_angle_rad: 30f64.to_radians(),
        }
    }
}

impl EdgeParams {
    /// Checks the threshold lies in `[0, pi]`.
    ///
    /// # Errors
    /// [`EdgeError::InvalidParameter`].
    pub fn validate(&self) -> Result<(), EdgeError> {
        if !(self.min_bend_angle_rad.is_finite()
            && (0.0..=std::f64::consts::PI).contains(&self.min_bend_angle_rad))
        {
            return Err(EdgeError::InvalidParameter {
                name: "min_bend_angle_rad",
                reason: format!("{} is not in [0, pi]", self.min_bend_angle_rad),
            });
        }
        Ok(())
    }
}

/// A mesh edge whose bend angle passes the threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureEdge {
    /// Smaller vertex index.
    pub a: u32,
    /// Larger vertex index.
    pub b: u32,
    /// The two faces sharing the edge, in face order.
    pub faces: [u32; 2],
    /// Angle between the two face normals (radians, `[0, pi]`).
    pub bend_angle_rad: f64,
    /// Interior dihedral angle between the faces (radians): `pi - bend` for a convex edge,
    /// `pi + bend` for a concave one.
    pub dihedral_angle_rad: f64,
    /// Whether the edge is a ridge (convex) rather than a valley (concave).
    pub convex: bool,
    /// Edge length (metres).
    pub length: f64,
}

/// A polyline of feature edges.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EdgeChain {
    /// Vertex indices along the chain; for a closed chain the first vertex is not repeated.
    pub vertices: Vec<u32>,
    /// Indices into [`EdgeSet::edges`] in chain order.
    pub edges: Vec<usize>,
    /// Whether the chain is a closed loop.
    pub closed: bool,
}

/// Result of [`detect_edges`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeSet {
    /// Feature edges sorted by `(a, b)`.
    pub edges: Vec<FeatureEdge>,
    /// Chains linking the feature edges through vertices of feature degree 2.
    pub chains: Vec<EdgeChain>,
    /// Edges used by one face, as sorted `(min, max)` vertex pairs.
    pub boundary_edges: Vec<[u32; 2]>,
    /// Edges used by three or more faces, as sorted `(min, max)` vertex pairs.
    pub non_manifold_edges: Vec<[u32; 2]>,
    /// Two-face edges skipped because a face is degenerate (no normal).
    pub degenerate_edges: usize,
}

impl EdgeSet {
    /// Number of convex feature edges.
    pub fn convex_count(&self) -> usize {
        self.edges.iter().filter(|e| e.convex).count()
    }

    /// Number of concave feature edges.
    pub fn concave_count(&self) -> usize {
        self.edges.len() - self.convex_count()
    }

    /// Total length of the feature edges (metres).
    pub fn total_length(&self) -> f64 {
        self.edges.iter().map(|e| e.length).sum()
    }
}

/// The vertex of face `f` that is neither `a` nor `b`.
fn far_vertex(face: &[u32; 3], a: u32, b: u32) -> Option<u32> {
    face.iter().copied().find(|&v| v != a && v != b)
}

/// Detects polyhedral feature edges (see the module doc).
///
/// # Errors
/// [`EdgeError::Geom`] for an invalid mesh, [`EdgeError::InvalidParameter`].
///
/// # Example
/// ```
/// use marr_geom::{Point3, TriangleMesh};
/// use marr_represent::edges::{detect_edges, EdgeParams};
/// // Two triangles folded by 90 degrees along the edge 0-1.
/// let m = TriangleMesh::try_new(
///     vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0),
///          Point3::new(0.5, 1.0, 0.0), Point3::new(0.5, 0.0, 1.0)],
///     vec![[0, 1, 2], [1, 0, 3]],
/// ).unwrap();
/// let e = detect_edges(&m, &EdgeParams::default()).unwrap();
/// assert_eq!(e.edges.len(), 1);
/// assert!((e.edges[0].bend_angle_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
/// assert_eq!(e.boundary_edges.len(), 4);
/// ```
pub fn detect_edges(mesh: &TriangleMesh, params: &EdgeParams) -> Result<EdgeSet, EdgeError> {
    params.validate()?;
    mesh.validate()?;
    let normals = mesh.face_normals();
    let map: BTreeMap<(u32, u32), Vec<u32>> = mesh.edge_faces().into_iter().collect();
    let mut out = EdgeSet {
        edges: Vec::new(),
        chains: Vec::new(),
        boundary_edges: Vec::new(),
        non_manifold_edges: Vec::new(),
        degenerate_edges: 0,
    };
    for (&(a, b), faces) in &map {
        if a == b {
            continue;
        }
        match faces.len() {
            1 => out.boundary_edges.push([a, b]),
            2 => {
                let (f, g) = (faces[0], faces[1]);
                let (n1, n2): (Vector3<f64>, Vector3<f64>) =
                    (normals[f as usize], normals[g as usize]);
                if n1.norm_squared() == 0.0 || n2.norm_squared() == 0.0 {
                    out.degenerate_edges += 1;
                    continue;
                }
                let bend = n1.cross(&n2).norm().atan2(n1.dot(&n2));
                if bend < params.min_bend_angle_rad {
                    continue;
                }
                let pa = mesh.vertices[a as usize];
                let far = far_vertex(&mesh.faces[g as usize], a, b)
                    .map(|v| mesh.vertices[v as usize] - pa)
                    .unwrap_or_else(Vector3::zeros);
                let convex = far.dot(&n1) <= 0.0;
                out.edges.push(FeatureEdge {
                    a,
                    b,
                    faces: [f, g],
                    bend_angle_rad: bend,
                    dihedral_angle_rad: if convex {
                        std::f64::consts::PI - bend
                    } else {
                        std::f64::consts::PI + bend
                    },
                    convex,
                    length: (mesh.vertices[b as usize] - pa).norm(),
                });
            }
            _ => out.non_manifold_edges.push([a, b]),
        }
    }
    out.chains = link_chains(&out.edges);
    Ok(out)
}

/// Links edges into chains: open chains start at vertices whose feature degree is not 2;
/// what remains afterwards are closed loops.
fn link_chains(edges: &[FeatureEdge]) -> Vec<EdgeChain> {
    let mut incident: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, e) in edges.iter().enumerate() {
        incident.entry(e.a).or_default().push(i);
        incident.entry(e.b).or_default().push(i);
    }
    let mut used = vec![false; edges.len()];
    let mut chains = Vec::new();
    let other = |e: &FeatureEdge, v: u32| if e.a == v { e.b } else { e.a };
    let walk = |start: u32, first: usize, used: &mut Vec<bool>| -> EdgeChain {
        let mut vertices = vec![start];
        let mut list = Vec::new();
        let (mut v, mut e) = (start, first);
        loop {
            used[e] = true;
            list.push(e);
            v = other(&edges[e], v);
            let inc = &incident[&v];
            if v == start {
                return EdgeChain {
                    vertices,
                    edges: list,
                    closed: true,
                };
            }
            vertices.push(v);
            if inc.len() != 2 {
                break;
            }
            match inc.iter().copied().find(|&x| !used[x]) {
                Some(x) => e = x,
                None => break,
            }
        }
        EdgeChain {
            vertices,
            edges: list,
            closed: false,
        }
    };
    for (&v, inc) in &incident {
        if inc.len() == 2 {
            continue;
        }
        for &e in inc {
            if !used[e] {
                chains.push(walk(v, e, &mut used));
            }
        }
    }
    for i in 0..edges.len() {
        if !used[i] {
            chains.push(walk(edges[i].a, i, &mut used));
        }
    }
    chains
}
