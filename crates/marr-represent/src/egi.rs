//! Multi-resolution extended Gaussian image on a geodesic icosphere (seed 000, Bhanu & Ho,
//! "Extended Gaussian image representation", Fig. 14).
//!
//! The Gaussian sphere is tessellated hierarchically: level 0 is the icosahedron projected on
//! the unit sphere (20 spherical triangles); level `n + 1` splits every triangle of level `n`
//! into four at its edge midpoints projected back onto the sphere, so level `n` has
//! `20 * 4^n` cells (20, 80, 320, 1280, 5120, ...). Children are numbered so that cell `c`
//! of level `n` has children `4c .. 4c + 4` at level `n + 1` and parent `c / 4` at level
//! `n - 1`; the four children tile their parent exactly (the projected midpoint of a chord
//! lies on the great circle through its ends).
//!
//! A normal is located by descending the hierarchy as the seed describes: test the 20
//! icosahedron cells, then the 4 children at each level, `20 + 4n` containment tests in the
//! worst case ([`Icosphere::locate`] counts them), finding the cell at every level on the way.
//!
//! [`ExtendedGaussianImage`] accumulates each face's area at its unit normal in the finest
//! level and sums children into parents, so every parent weight is *exactly* (bitwise) the
//! sum of its four children in child order. Per-cell mass vectors (sum of area x normal)
//! give the centroid property (seed property 1: the centre of mass of a closed object's EGI
//! is the origin). [`estimate_rotation`] finds the rotation that best aligns two EGIs, coarse
//! to fine; [`egi_per_label`] builds one EGI per part (the seed's answer for non-convex
//! objects).
//!
//! Written by hand: no crate offers a hierarchical geodesic tessellation with parent/child
//! numbering or EGI matching; linear algebra is `nalgebra`, the per-face loop `rayon`.

use marr_geom::{GeomError, PointCloud, TriangleMesh, UnitQuaternion, UnitVector3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Finest level an [`Icosphere`] may be built to (`20 * 4^7` = 327,680 cells).
pub const MAX_LEVEL: usize = 7;

/// Containment slack for a direction on a cell boundary: the sine of the angular distance
/// outside an edge great circle still accepted as inside.
const INSIDE_EPS: f64 = 1e-12;

/// Errors of the EGI module.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EgiError {
    /// The requested level exceeds [`MAX_LEVEL`] or the levels held by the EGI.
    #[error("icosphere level {level} is not available (maximum {max})")]
    LevelTooHigh {
        /// Requested level.
        level: usize,
        /// Highest level available.
        max: usize,
    },
    /// The input geometry is invalid.
    #[error("invalid geometry: {0}")]
    Geom(#[from] GeomError),
    /// A cloud has no normals, but the EGI needs one per point.
    #[error("the point cloud has no normals")]
    MissingNormals,
    /// Two arrays that must match in length do not.
    #[error("length mismatch for {what}: expected {expected}, got {got}")]
    LengthMismatch {
        /// Which array disagrees.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A direction to locate is zero or not finite.
    #[error("direction ({x}, {y}, {z}) is zero or not finite")]
    BadDirection {
        /// x component.
        x: f64,
        /// y component.
        y: f64,
        /// z component.
        z: f64,
    },
    /// An EGI to align has no mass.
    #[error("the {which} EGI has zero total mass")]
    EmptyImage {
        /// `"first"` or `"second"`.
        which: &'static str,
    },
    /// A parameter is out of range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The EGI's arrays are inconsistent (e.g. after deserialising edited JSON).
    #[error("malformed EGI: {0}")]
    Malformed(String),
}

/// Geodesic tessellation of the unit sphere, levels `0..=max_level` (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Icosphere {
    /// Unit vertex directions shared by all levels (the 12 icosahedron vertices first).
    pub vertices: Vec<Vector3<f64>>,
    /// Per level, each cell's three corner indices into `vertices`, counter-clockwise seen
    /// from outside the sphere. Cell `c` of level `n` has children `4c..4c+4` at `n + 1`.
    pub cells: Vec<Vec<[u32; 3]>>,
    /// Per level and cell, the unit normals of the planes through the origin and each
    /// directed edge (`corner k x corner k+1`, normalised); a direction is inside a cell when
    /// its dot product with all three is non-negative.
    edge_planes: Vec<Vec<[Vector3<f64>; 3]>>,
}

/// Where a direction falls, at every level, with the number of containment tests it took.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellLookup {
    /// Cell index at levels `0..=level` (`path[n]` is the cell at level `n`).
    pub path: Vec<u32>,
    /// Containment tests performed; at most `20 + 4 * level` (seed 000: "4n + 20 in the worst
    /// case").
    pub tests: usize,
}

/// Number of cells at `level`: `20 * 4^level`.
pub fn cell_count(level: usize) -> usize {
    20usize << (2 * level)
}

impl Icosphere {
    /// Builds levels `0..=max_level`.
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`] above [`MAX_LEVEL`].
    ///
    /// # Example
    /// ```
    /// use marr_represent::egi::Icosphere;
    /// let ico = Icosphere::new(3).unwrap();
    /// let sizes: Vec<usize> = (0..=3).map(|l| ico.cells[l].len()).collect();
    /// assert_eq!(sizes, vec![20, 80, 320, 1280]);
    /// ```
    pub fn new(max_level: usize) -> Result<Self, EgiError> {
        if max_level > MAX_LEVEL {
            return Err(EgiError::LevelTooHigh {
                level: max_level,
                max: MAX_LEVEL,
            });
        }
        let (mut vertices, top) = marr_geom::geodesic::icosahedron();
        let mut cells = vec![top];
        for level in 0..max_level {
            let next = marr_geom::geodesic::subdivide_sphere(&mut vertices, &cells[level]);
            cells.push(next);
        }
        let edge_planes = cells
            .iter()
            .map(|lvl| {
                lvl.iter()
                    .map(|c| {
                        let p = c.map(|i| vertices[i as usize]);
                        [
                            p[0].cross(&p[1]).normalize(),
                            p[1].cross(&p[2]).normalize(),
                            p[2].cross(&p[0]).normalize(),
                        ]
                    })
                    .collect()
            })
            .collect();
        Ok(Self {
            vertices,
            cells,
            edge_planes,
        })
    }

    /// Highest level held.
    pub fn max_level(&self) -> usize {
        self.cells.len() - 1
    }

    /// The three unit corner directions of `cell` at `level`.
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`] or [`EgiError::InvalidParameter`] for a bad cell index.
    pub fn corners(&self, level: usize, cell: usize) -> Result<[UnitVector3<f64>; 3], EgiError> {
        let c = self.cell(level, cell)?;
        Ok(c.map(|i| UnitVector3::new_unchecked(self.vertices[i as usize])))
    }

    /// The unit direction of the (normalised) centroid of the cell's corners.
    ///
    /// # Errors
    /// As [`Icosphere::corners`].
    pub fn center(&self, level: usize, cell: usize) -> Result<UnitVector3<f64>, EgiError> {
        let c = self.cell(level, cell)?;
        Ok(UnitVector3::new_normalize(
            c.iter().map(|&i| self.vertices[i as usize]).sum(),
        ))
    }

    fn cell(&self, level: usize, cell: usize) -> Result<[u32; 3], EgiError> {
        let lvl = self.cells.get(level).ok_or(EgiError::LevelTooHigh {
            level,
            max: self.max_level(),
        })?;
        lvl.get(cell)
            .copied()
            .ok_or_else(|| EgiError::InvalidParameter {
                name: "cell",
                reason: format!("{cell} >= {} cells at level {level}", lvl.len()),
            })
    }

    /// Spherical area (steradians) of a cell.
    ///
    /// # Errors
    /// As [`Icosphere::corners`].
    pub fn cell_solid_angle(&self, level: usize, cell: usize) -> Result<f64, EgiError> {
        let [a, b, c] = self.corners(level, cell)?;
        Ok(spherical_triangle_area(&a, &b, &c))
    }

    /// The angular cell size at `level`: the largest arc (radians) between two corners of a
    /// cell over all cells of the level (63.4 deg at level 0, about half per level).
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`].
    pub fn angular_cell_size(&self, level: usize) -> Result<f64, EgiError> {
        let lvl = self.cells.get(level).ok_or(EgiError::LevelTooHigh {
            level,
            max: self.max_level(),
        })?;
        let mut worst: f64 = 0.0;
        for c in lvl {
            let p = c.map(|i| self.vertices[i as usize]);
            for k in 0..3 {
                worst = worst.max(angle_between(&p[k], &p[(k + 1) % 3]));
            }
        }
        Ok(worst)
    }

    /// Signed containment margin of `d` in a cell: the smallest dot product with its three
    /// edge planes (non-negative inside).
    #[inline]
    fn margin(&self, level: usize, cell: usize, d: &Vector3<f64>) -> f64 {
        let e = &self.edge_planes[level][cell];
        e[0].dot(d).min(e[1].dot(d)).min(e[2].dot(d))
    }

    /// Descends the hierarchy, writing the cell at each level into `path[0..=level]`, and
    /// returns the number of containment tests. `d` need not be unit length but must be
    /// finite and non-zero (checked by the callers). Each stage takes the first candidate
    /// containing `d`; if rounding leaves none (a direction on an edge), the candidate with
    /// the largest margin.
    fn descend(&self, d: &Vector3<f64>, path: &mut [u32]) -> usize {
        let mut tests = 0;
        let mut best = (f64::NEG_INFINITY, 0usize);
        for c in 0..20 {
            tests += 1;
            let m = self.margin(0, c, d);
            if m >= -INSIDE_EPS {
                best = (m, c);
                break;
            }
            if m > best.0 {
                best = (m, c);
            }
        }
        let mut cell = best.1;
        path[0] = cell as u32;
        for (level, slot) in path.iter_mut().enumerate().skip(1) {
            let mut best = (f64::NEG_INFINITY, 4 * cell);
            for child in 4 * cell..4 * cell + 4 {
                tests += 1;
                let m = self.margin(level, child, d);
                if m >= -INSIDE_EPS {
                    best = (m, child);
                    break;
                }
                if m > best.0 {
                    best = (m, child);
                }
            }
            cell = best.1;
            *slot = cell as u32;
        }
        tests
    }

    /// Locates direction `d` (any non-zero length) at every level `0..=level`, counting the
    /// containment tests (the diagnostic path of the seed's 4n + 20 bound).
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`], [`EgiError::BadDirection`].
    pub fn locate(&self, d: &Vector3<f64>, level: usize) -> Result<CellLookup, EgiError> {
        if level > self.max_level() {
            return Err(EgiError::LevelTooHigh {
                level,
                max: self.max_level(),
            });
        }
        check_direction(d)?;
        let mut path = vec![0u32; level + 1];
        let tests = self.descend(d, &mut path);
        Ok(CellLookup { path, tests })
    }

    /// The cell at `level` containing unit direction `normal`.
    ///
    /// # Errors
    /// As [`Icosphere::locate`].
    ///
    /// # Example
    /// ```
    /// use marr_represent::egi::Icosphere;
    /// use marr_geom::{UnitVector3, Vector3};
    /// let ico = Icosphere::new(2).unwrap();
    /// let n = UnitVector3::new_normalize(Vector3::new(0.3, -0.2, 0.9));
    /// let c = ico.cell_of(&n, 2).unwrap();
    /// assert_eq!(ico.cell_of(&n, 1).unwrap(), c / 4);
    /// ```
    pub fn cell_of(&self, normal: &UnitVector3<f64>, level: usize) -> Result<usize, EgiError> {
        let l = self.locate(normal.as_ref(), level)?;
        Ok(l.path[level] as usize)
    }

    /// A triangle mesh of the sphere of `radius` (metres) at `level`: one face per cell,
    /// outward-facing, with exact unit vertex normals. Level 8 would exceed [`MAX_LEVEL`]; use
    /// [`geodesic_sphere_mesh`] for finer meshes.
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`].
    pub fn to_mesh(&self, level: usize, radius: f64) -> Result<TriangleMesh, EgiError> {
        let lvl = self.cells.get(level).ok_or(EgiError::LevelTooHigh {
            level,
            max: self.max_level(),
        })?;
        // Only vertices up to this level are used; they come first in `vertices`.
        let nv = 10 * (1usize << (2 * level)) + 2;
        let vertices = self.vertices[..nv]
            .iter()
            .map(|v| (v * radius).into())
            .collect();
        Ok(TriangleMesh {
            vertices,
            faces: lvl.clone(),
            vertex_normals: Some(self.vertices[..nv].to_vec()),
            ..Default::default()
        })
    }
}

/// A geodesic sphere mesh of `radius` (metres) with `20 * 4^level` faces, for any level up
/// to 10 (20,971,520 faces); used for the 1M-triangle EGI benchmark (level 8: 1,310,720).
///
/// # Errors
/// [`EgiError::LevelTooHigh`] above level 10.
pub fn geodesic_sphere_mesh(level: usize, radius: f64) -> Result<TriangleMesh, EgiError> {
    if level > 10 {
        return Err(EgiError::LevelTooHigh { level, max: 10 });
    }
    Ok(TriangleMesh::icosphere(radius, level as u32))
}

fn check_direction(d: &Vector3<f64>) -> Result<(), EgiError> {
    if !(d.x.is_finite() && d.y.is_finite() && d.z.is_finite()) || d.norm_squared() == 0.0 {
        return Err(EgiError::BadDirection {
            x: d.x,
            y: d.y,
            z: d.z,
        });
    }
    Ok(())
}

/// Angle (radians) between two vectors, accurate for small and large angles.
pub fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// Signed area (steradians) of the spherical triangle with unit corners `a, b, c`: positive
/// when they run counter-clockwise seen from outside (Van Oosterom & Strackee 1983).
pub fn spherical_triangle_area(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> f64 {
    let num = a.cross(b).dot(c);
    let den = 1.0 + a.dot(b) + b.dot(c) + c.dot(a);
    2.0 * num.atan2(den)
}

/// Parameters of [`ExtendedGaussianImage`] construction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EgiParams {
    /// Finest level (cells `20 * 4^level`). Default 3 (1280 cells), the finest tessellation
    /// shown in seed 000 Fig. 14e.
    pub level: usize,
}

impl Default for EgiParams {
    fn default() -> Self {
        Self { level: 3 }
    }
}

impl EgiParams {
    /// Checks the level against [`MAX_LEVEL`].
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`].
    pub fn validate(&self) -> Result<(), EgiError> {
        if self.level > MAX_LEVEL {
            return Err(EgiError::LevelTooHigh {
                level: self.level,
                max: MAX_LEVEL,
            });
        }
        Ok(())
    }
}

/// A multi-resolution extended Gaussian image (seed 000 Fig. 14).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExtendedGaussianImage {
    /// Finest level held; `levels.len() == max_level + 1`.
    pub max_level: usize,
    /// Per level, the weight (surface area, square metres) of each cell; each parent's weight
    /// is exactly the sum of its four children `4c..4c+4` in order.
    pub levels: Vec<Vec<f64>>,
    /// Per level, each cell's mass vector: the sum of area (m^2) x unit normal of what fell
    /// into it (summed into parents like the weights).
    pub mass_vectors: Vec<Vec<Vector3<f64>>>,
    /// Number of input elements skipped for zero area or a non-finite normal.
    pub skipped: usize,
}

/// One cell of an EGI for drawing: corners on the unit sphere, weight and mass vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgiCell {
    /// The cell's three unit corners, counter-clockwise seen from outside.
    pub corners: [UnitVector3<f64>; 3],
    /// The cell's weight (m^2).
    pub weight: f64,
    /// The cell's mass vector (m^2).
    pub mass_vector: Vector3<f64>,
}

impl ExtendedGaussianImage {
    /// EGI of a triangle mesh: each face contributes its area at its unit normal.
    ///
    /// # Errors
    /// [`EgiError::Geom`] for bad face indices, [`EgiError::LevelTooHigh`].
    ///
    /// # Example
    /// ```
    /// use marr_represent::egi::{geodesic_sphere_mesh, EgiParams, ExtendedGaussianImage};
    /// let sphere = geodesic_sphere_mesh(3, 0.1).unwrap();
    /// let egi = ExtendedGaussianImage::from_mesh(&sphere, &EgiParams::default()).unwrap();
    /// assert!((egi.total_mass() - sphere.area()).abs() < 1e-12);
    /// assert!(egi.mass_centroid().norm() < 1e-9 * sphere.area());
    /// ```
    pub fn from_mesh(mesh: &TriangleMesh, params: &EgiParams) -> Result<Self, EgiError> {
        params.validate()?;
        let ico = Icosphere::new(params.level)?;
        Self::from_mesh_on(&ico, mesh, params.level)
    }

    /// As [`ExtendedGaussianImage::from_mesh`] on a prebuilt tessellation (reuse it when
    /// building many EGIs).
    ///
    /// # Errors
    /// As [`ExtendedGaussianImage::from_mesh`].
    pub fn from_mesh_on(
        ico: &Icosphere,
        mesh: &TriangleMesh,
        level: usize,
    ) -> Result<Self, EgiError> {
        mesh.validate()?;
        let faces: Vec<usize> = (0..mesh.faces.len()).collect();
        Self::from_mesh_faces(ico, mesh, &faces, level)
    }

    fn from_mesh_faces(
        ico: &Icosphere,
        mesh: &TriangleMesh,
        faces: &[usize],
        level: usize,
    ) -> Result<Self, EgiError> {
        if level > ico.max_level() {
            return Err(EgiError::LevelTooHigh {
                level,
                max: ico.max_level(),
            });
        }
        let hits: Vec<Option<(u32, f64, Vector3<f64>)>> = faces
            .par_iter()
            .map(|&f| {
                let cross = mesh.face_cross(f);
                let twice = cross.norm();
                if !(twice.is_finite() && twice > 0.0) {
                    return None;
                }
                let n = cross / twice;
                let mut path = [0u32; MAX_LEVEL + 1];
                ico.descend(&n, &mut path[..=level]);
                let area = 0.5 * twice;
                Some((path[level], area, n * area))
            })
            .collect();
        Ok(Self::accumulate(level, &hits))
    }

    /// EGI of oriented area elements: `normals[i]` (any non-zero length; normalised here)
    /// carrying `areas[i]` square metres. Non-finite or zero normals, and non-finite or
    /// non-positive areas, are skipped and counted.
    ///
    /// # Errors
    /// [`EgiError::LengthMismatch`], [`EgiError::LevelTooHigh`].
    pub fn from_oriented_areas(
        normals: &[Vector3<f64>],
        areas: &[f64],
        params: &EgiParams,
    ) -> Result<Self, EgiError> {
        params.validate()?;
        if normals.len() != areas.len() {
            return Err(EgiError::LengthMismatch {
                what: "areas",
                expected: normals.len(),
                got: areas.len(),
            });
        }
        let ico = Icosphere::new(params.level)?;
        let level = params.level;
        let hits: Vec<Option<(u32, f64, Vector3<f64>)>> = normals
            .par_iter()
            .zip(areas.par_iter())
            .map(|(n, &a)| {
                let l = n.norm();
                if !(l.is_finite() && l > 0.0 && a.is_finite() && a > 0.0) {
                    return None;
                }
                let n = n / l;
                let mut path = [0u32; MAX_LEVEL + 1];
                ico.descend(&n, &mut path[..=level]);
                Some((path[level], a, n * a))
            })
            .collect();
        Ok(Self::accumulate(level, &hits))
    }

    /// EGI of a cloud with normals and a per-point area (square metres), e.g. the squared
    /// sample spacing of [`crate::sampling::sample_surface`].
    ///
    /// # Errors
    /// [`EgiError::MissingNormals`], [`EgiError::LengthMismatch`], [`EgiError::LevelTooHigh`].
    pub fn from_cloud(
        cloud: &PointCloud,
        areas: &[f64],
        params: &EgiParams,
    ) -> Result<Self, EgiError> {
        let normals = cloud.normals.as_ref().ok_or(EgiError::MissingNormals)?;
        if normals.len() != cloud.points.len() {
            return Err(EgiError::LengthMismatch {
                what: "normals",
                expected: cloud.points.len(),
                got: normals.len(),
            });
        }
        Self::from_oriented_areas(normals, areas, params)
    }

    fn accumulate(level: usize, hits: &[Option<(u32, f64, Vector3<f64>)>]) -> Self {
        let mut w = vec![0.0; cell_count(level)];
        let mut m = vec![Vector3::zeros(); cell_count(level)];
        let mut skipped = 0;
        for h in hits {
            match h {
                Some((c, a, mv)) => {
                    w[*c as usize] += a;
                    m[*c as usize] += mv;
                }
                None => skipped += 1,
            }
        }
        let mut levels = vec![w];
        let mut mass = vec![m];
        for _ in 0..level {
            let (fw, fm) = (&levels[0], &mass[0]);
            let pw: Vec<f64> = fw
                .chunks_exact(4)
                .map(|c| c[0] + c[1] + c[2] + c[3])
                .collect();
            let pm: Vec<Vector3<f64>> = fm
                .chunks_exact(4)
                .map(|c| c[0] + c[1] + c[2] + c[3])
                .collect();
            levels.insert(0, pw);
            mass.insert(0, pm);
        }
        Self {
            max_level: level,
            levels,
            mass_vectors: mass,
            skipped,
        }
    }

    /// Checks array shapes (useful after deserialising).
    ///
    /// # Errors
    /// [`EgiError::Malformed`].
    pub fn validate(&self) -> Result<(), EgiError> {
        if self.max_level > MAX_LEVEL
            || self.levels.len() != self.max_level + 1
            || self.mass_vectors.len() != self.max_level + 1
        {
            return Err(EgiError::Malformed(format!(
                "max_level {} with {} weight levels and {} mass levels",
                self.max_level,
                self.levels.len(),
                self.mass_vectors.len()
            )));
        }
        for l in 0..=self.max_level {
            if self.levels[l].len() != cell_count(l) || self.mass_vectors[l].len() != cell_count(l)
            {
                return Err(EgiError::Malformed(format!(
                    "level {l} has {} weights and {} mass vectors, expected {}",
                    self.levels[l].len(),
                    self.mass_vectors[l].len(),
                    cell_count(l)
                )));
            }
        }
        Ok(())
    }

    /// Weights at `level` (m^2 per cell).
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`].
    pub fn weights(&self, level: usize) -> Result<&[f64], EgiError> {
        self.levels
            .get(level)
            .map(Vec::as_slice)
            .ok_or(EgiError::LevelTooHigh {
                level,
                max: self.max_level,
            })
    }

    /// Total mass (m^2): the sum of the level-0 weights; equals the surface area (seed
    /// property 2).
    pub fn total_mass(&self) -> f64 {
        self.levels.first().map_or(0.0, |w| w.iter().sum())
    }

    /// Sum of all mass vectors (m^2): zero for a closed surface (seed property 1).
    pub fn mass_centroid(&self) -> Vector3<f64> {
        self.mass_vectors
            .first()
            .map_or(Vector3::zeros(), |m| m.iter().sum())
    }

    /// L1 distance between the weights of two EGIs at `level` (m^2).
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`] when either lacks the level.
    pub fn l1_distance(&self, other: &Self, level: usize) -> Result<f64, EgiError> {
        let (a, b) = (self.weights(level)?, other.weights(level)?);
        Ok(a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum())
    }

    /// The EGI of the object rotated by `b_from_a`, re-binned from this one: each finest
    /// cell's weight moves to the cell containing its rotated mean normal (its mass
    /// direction, or its centre when the mass vector vanishes). Exact up to the finest
    /// level's quantisation.
    ///
    /// # Errors
    /// [`EgiError::Malformed`] for inconsistent arrays.
    pub fn rotated(&self, b_from_a: &UnitQuaternion<f64>) -> Result<Self, EgiError> {
        self.validate()?;
        let ico = Icosphere::new(self.max_level)?;
        let l = self.max_level;
        let hits: Vec<Option<(u32, f64, Vector3<f64>)>> = (0..cell_count(l))
            .map(|c| {
                let w = self.levels[l][c];
                if w == 0.0 {
                    return None;
                }
                let mv = self.mass_vectors[l][c];
                let d = if mv.norm() > 1e-12 * w.abs() {
                    mv.normalize()
                } else {
                    ico.center(l, c).map(|u| u.into_inner()).ok()?
                };
                let d = b_from_a * d;
                let mut path = [0u32; MAX_LEVEL + 1];
                ico.descend(&d, &mut path[..=l]);
                Some((path[l], w, b_from_a * mv))
            })
            .collect();
        let mut out = Self::accumulate(l, &hits);
        out.skipped = self.skipped;
        Ok(out)
    }

    /// Cells at `level` with their corners, weight and mass vector, for drawing the EGI on a
    /// sphere (the facade renders them; this crate has no image dependency).
    ///
    /// # Errors
    /// [`EgiError::LevelTooHigh`], [`EgiError::Malformed`].
    pub fn cells_for_rendering(&self, level: usize) -> Result<Vec<EgiCell>, EgiError> {
        self.validate()?;
        let w = self.weights(level)?;
        let ico = Icosphere::new(level)?;
        (0..cell_count(level))
            .map(|c| {
                Ok(EgiCell {
                    corners: ico.corners(level, c)?,
                    weight: w[c],
                    mass_vector: self.mass_vectors[level][c],
                })
            })
            .collect()
    }
}

/// Free-function form of [`ExtendedGaussianImage::cells_for_rendering`].
///
/// # Errors
/// As [`ExtendedGaussianImage::cells_for_rendering`].
pub fn egi_cells_for_rendering(
    egi: &ExtendedGaussianImage,
    level: usize,
) -> Result<Vec<EgiCell>, EgiError> {
    egi.cells_for_rendering(level)
}

/// The EGI of one part of a mesh (faces sharing a label).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartEgi {
    /// The part's face label.
    pub label: u32,
    /// Number of faces with this label.
    pub face_count: usize,
    /// The part's EGI.
    pub egi: ExtendedGaussianImage,
}

/// One EGI per part, parts given by `mesh.face_labels` (seed 000: "For a concave object, we
/// decompose the object's surface and build an EGI for each patch"), sorted by label. A mesh
/// without labels is one part with label 0.
///
/// # Errors
/// As [`ExtendedGaussianImage::from_mesh`].
pub fn egi_per_label(mesh: &TriangleMesh, params: &EgiParams) -> Result<Vec<PartEgi>, EgiError> {
    params.validate()?;
    mesh.validate()?;
    let ico = Icosphere::new(params.level)?;
    let mut parts: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for f in 0..mesh.faces.len() {
        let label = mesh.face_labels.as_ref().map_or(0, |l| l[f]);
        parts.entry(label).or_default().push(f);
    }
    parts
        .into_iter()
        .map(|(label, faces)| {
            Ok(PartEgi {
                label,
                face_count: faces.len(),
                egi: ExtendedGaussianImage::from_mesh_faces(&ico, mesh, &faces, params.level)?,
            })
        })
        .collect()
}

/// Bounds of [`egi_per_label_bounded`]: how many part EGIs at most, and how small a part
/// may be to get one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PartEgiLimits {
    /// Most part EGIs built (default 64): the largest parts by area get them. A mesh of
    /// thousands of separate triangles would otherwise store thousands of EGIs (one per
    /// connected part: 125 MB for a 200 KB STL of 4,000 triangles).
    pub max_parts: usize,
    /// Parts with less than this fraction of the mesh area get no EGI (default 0.001): a
    /// sliver's EGI is a few cells of noise.
    pub min_area_rel: f64,
}

impl Default for PartEgiLimits {
    fn default() -> Self {
        Self {
            max_parts: 64,
            min_area_rel: 1e-3,
        }
    }
}

/// What [`egi_per_label_bounded`] built and what it left out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoundedPartEgis {
    /// The part EGIs built, sorted by label.
    pub parts: Vec<PartEgi>,
    /// Labels (parts) in the mesh.
    pub total_parts: usize,
    /// Parts left out for being too small ([`PartEgiLimits::min_area_rel`]).
    pub skipped_small: usize,
    /// Parts left out beyond [`PartEgiLimits::max_parts`].
    pub skipped_over_cap: usize,
    /// Fraction of the mesh area in the parts left out.
    pub skipped_area_rel: f64,
}

/// [`egi_per_label`] with bounded output: only parts of at least `limits.min_area_rel` of the
/// mesh area, and at most `limits.max_parts` of them (the largest), get an EGI; the rest are
/// counted in the result. Memory and time are then bounded by the cap, not by the number of
/// connected parts.
///
/// # Errors
/// As [`ExtendedGaussianImage::from_mesh`]; [`EgiError::Malformed`] is never raised for the
/// limits (a `max_parts` of 0 builds nothing).
pub fn egi_per_label_bounded(
    mesh: &TriangleMesh,
    params: &EgiParams,
    limits: &PartEgiLimits,
) -> Result<BoundedPartEgis, EgiError> {
    params.validate()?;
    mesh.validate()?;
    let mut parts: BTreeMap<u32, (Vec<usize>, f64)> = BTreeMap::new();
    let mut total_area = 0.0;
    for f in 0..mesh.faces.len() {
        let label = mesh.face_labels.as_ref().map_or(0, |l| l[f]);
        let a = 0.5 * mesh.face_cross(f).norm();
        let a = if a.is_finite() { a } else { 0.0 };
        total_area += a;
        let e = parts.entry(label).or_default();
        e.0.push(f);
        e.1 += a;
    }
    let total_parts = parts.len();
    let min_area = limits.min_area_rel.max(0.0) * total_area;
    let mut by_area: Vec<(u32, f64)> = parts.iter().map(|(l, (_, a))| (*l, *a)).collect();
    by_area.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut keep = std::collections::BTreeSet::new();
    let (mut skipped_small, mut skipped_over_cap, mut skipped_area) = (0, 0, 0.0);
    for (label, area) in by_area {
        if area < min_area || area <= 0.0 {
            skipped_small += 1;
            skipped_area += area;
        } else if keep.len() >= limits.max_parts {
            skipped_over_cap += 1;
            skipped_area += area;
        } else {
            keep.insert(label);
        }
    }
    let ico = Icosphere::new(params.level)?;
    let built = parts
        .into_iter()
        .filter(|(label, _)| keep.contains(label))
        .map(|(label, (faces, _))| {
            Ok(PartEgi {
                label,
                face_count: faces.len(),
                egi: ExtendedGaussianImage::from_mesh_faces(&ico, mesh, &faces, params.level)?,
            })
        })
        .collect::<Result<Vec<_>, EgiError>>()?;
    Ok(BoundedPartEgis {
        parts: built,
        total_parts,
        skipped_small,
        skipped_over_cap,
        skipped_area_rel: if total_area > 0.0 {
            skipped_area / total_area
        } else {
            0.0
        },
    })
}

pub mod align;
pub use align::{estimate_rotation, EgiAlignParams, EgiAlignment};
