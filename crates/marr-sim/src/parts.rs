//! # Built-in parametric machine-shop parts
//!
//! **In:** a parameter struct (metric defaults, objects of 2-20 cm like the seed-003 and
//! Hoover ABW parts) and a tessellation [`Resolution`]. **Out:** a [`Part`]: a watertight,
//! outward-oriented [`TriangleMesh`] whose `face_labels` name one ground-truth
//! [`PartSurface`] each (1-based; 0 is never used), with the exact surface
//! ([`SurfaceKind`]: plane, cylinder, cone, sphere, torus) of every label.
//! **Next:** the range-sensor simulator, the representations and the model database.
//!
//! The parts: [`BlockParams`] (`block`), [`BlockHolesParams`] (`block-holes`, cylindrical
//! through-holes drilled through the top face), [`BlockPocketParams`] (`block-pocket`, a
//! rectangular pocket; `block-round-pocket`, a flat-bottomed blind hole),
//! [`SteppedShaftParams`] (`stepped-shaft`, coaxial cylinders with planar shoulders and
//! optional 45-degree end chamfers, which are cones), [`CylinderParams`] (`cylinder`),
//! [`ConeParams`] (`cone`, and `frustum` with a non-zero top radius), [`SphereParams`]
//! (`sphere`), [`TorusParams`] (`torus`) and [`LBracketParams`] (`l-bracket`, two plates
//! at 90 degrees with optional holes through each). [`library`] lists them with their default
//! parameters and [`by_name`] looks one up.
//!
//! **Frame.** Every part rests on the plane z = 0 and is centred on the z axis (the
//! L-bracket's back face is the plane x = 0). Lengths in metres.
//!
//! **Tessellation.** Circles become regular polygons inscribed in the true circle, with the
//! segment count from [`Resolution`] (a chordal tolerance or a fixed count per full circle,
//! at least [`MIN_SEGMENTS`]); vertices of curved surfaces are evaluated from the exact
//! surface, so each lies on it to rounding (about 1e-17 m), and each face of a curved
//! surface deviates from its outward normal by at most about one segment angle. Volumes and
//! areas therefore fall short of the analytic values by the polygon factor
//! `1 - sin(2 pi / n) / (2 pi / n)` (below 2.6 % at n = 16, 0.16 % at n = 64).
//!
//! **Watertightness.** Each boundary circle or polygon is one loop of shared vertices used
//! by both surfaces that meet there. Planar faces bounded by several loops (a top face with
//! drilled holes, a shoulder annulus, the L-shaped end of a bracket) are triangulated with
//! exactly the loops' vertices by the constrained Delaunay triangulation of the `spade`
//! crate (robust predicates; no Steiner points), keeping the triangles inside an odd number
//! of loops; the triangle count is checked against `V + 2H - 2`. Every triangle is oriented
//! against its surface's analytic outward normal.
//!
//! # Written by hand
//! The loop / strip / fan assembly of each part (a few lines per face); the triangulation of
//! planar faces is `spade`'s.
//!
//! # Example
//! ```
//! use marr_sim::parts::{by_name, Resolution};
//! let part = by_name("block-holes").unwrap().build().unwrap();
//! let report = part.mesh.watertight_report();
//! assert!(report.watertight && report.degenerate_faces == 0);
//! let fine = by_name("torus")
//!     .unwrap()
//!     .with_resolution(Resolution::SegmentsPerCircle(24))
//!     .build()
//!     .unwrap();
//! assert_eq!(fine.mesh.faces.len(), 2 * 24 * 24);
//! ```

mod builder;
mod shapes;
mod surface;

pub use shapes::{
    BlockHolesParams, BlockParams, BlockPocketParams, ConeParams, CylinderParams, Hole,
    LBracketParams, PocketShape, ShaftStep, SphereParams, SteppedShaftParams, TorusParams,
};
pub use surface::{PartSurface, SurfaceKind};

use crate::analytic::SimError;
use marr_geom::{Isometry3, TriangleMesh};
use serde::{Deserialize, Serialize};

/// The smallest number of segments a full circle is divided into.
pub const MIN_SEGMENTS: usize = 16;
/// The largest number of segments a full circle is divided into.
pub const MAX_SEGMENTS: usize = 1 << 14;

/// How finely curved surfaces are tessellated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Resolution {
    /// Largest distance (metres) between a chord and its arc; the segment count of a circle
    /// of radius `r` is `ceil(pi / acos(1 - tol / r))`, clamped to
    /// [`MIN_SEGMENTS`]..=[`MAX_SEGMENTS`].
    ChordalTolerance(f64),
    /// A fixed number of segments per full circle (at least 3).
    SegmentsPerCircle(u32),
}

impl Default for Resolution {
    /// A chordal tolerance of 0.05 mm: 23 segments on a 5 mm hole, 63 on a 4 cm sphere.
    fn default() -> Self {
        Resolution::ChordalTolerance(5e-5)
    }
}

impl Resolution {
    /// Checks the tolerance is finite and positive, or the count at least 3.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] otherwise.
    pub fn validate(&self) -> Result<(), SimError> {
        match *self {
            Resolution::ChordalTolerance(t) if !(t.is_finite() && t > 0.0) => {
                Err(SimError::InvalidParameter {
                    name: "resolution",
                    reason: format!("chordal tolerance must be finite and > 0, got {t}"),
                })
            }
            Resolution::SegmentsPerCircle(n) if !(3..=MAX_SEGMENTS as u32).contains(&n) => {
                Err(SimError::InvalidParameter {
                    name: "resolution",
                    reason: format!("segments per circle must be in 3..={MAX_SEGMENTS}, got {n}"),
                })
            }
            _ => Ok(()),
        }
    }

    /// Number of segments for a full circle of radius `radius` (metres).
    ///
    /// # Example
    /// ```
    /// use marr_sim::parts::Resolution;
    /// assert_eq!(Resolution::SegmentsPerCircle(40).segments(0.01), 40);
    /// assert_eq!(Resolution::ChordalTolerance(5e-5).segments(0.04), 63);
    /// ```
    pub fn segments(&self, radius: f64) -> usize {
        match *self {
            Resolution::SegmentsPerCircle(n) => (n as usize).clamp(3, MAX_SEGMENTS),
            Resolution::ChordalTolerance(t) => {
                let x = 1.0 - t / radius;
                let n = if x.is_finite() && x > -1.0 && x < 1.0 {
                    (std::f64::consts::PI / x.acos()).ceil()
                } else if x >= 1.0 {
                    MAX_SEGMENTS as f64
                } else {
                    MIN_SEGMENTS as f64
                };
                (n as usize).clamp(MIN_SEGMENTS, MAX_SEGMENTS)
            }
        }
    }
}

/// A tessellated part with ground-truth surfaces.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Registry name (`block-holes`, ...).
    pub name: String,
    /// Watertight, outward-oriented mesh with `face_labels` (1-based surface labels).
    pub mesh: TriangleMesh,
    /// The labelled surfaces; `surfaces[i].label == i + 1`.
    pub surfaces: Vec<PartSurface>,
    /// Length of one coordinate unit in metres (1 for the built-in parts).
    pub metres_per_unit: f64,
    /// Number of through-holes (the genus of the closed surface).
    pub genus: u32,
}

impl Part {
    /// The surface with face label `label`.
    pub fn surface(&self, label: u32) -> Option<&PartSurface> {
        let s = self.surfaces.get((label as usize).checked_sub(1)?)?;
        (s.label == label).then_some(s)
    }

    /// The part moved by `world_from_part` (mesh and surfaces).
    pub fn transformed(&self, world_from_part: &Isometry3<f64>) -> Part {
        let mut out = self.clone();
        out.mesh
            .vertices
            .iter_mut()
            .for_each(|p| *p = world_from_part * *p);
        if let Some(n) = &mut out.mesh.vertex_normals {
            n.iter_mut()
                .for_each(|v| *v = world_from_part.rotation * *v);
        }
        for s in &mut out.surfaces {
            s.kind = s.kind.transformed(world_from_part);
        }
        out
    }
}

/// The parameters of one built-in part.
///
/// Serialised (serde) as one object tagged by `kind` (`{"kind": "torus", "major": 0.05,
/// ...}`), so the model database can store the parameters a part was built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum PartSpec {
    /// `block`.
    Block(BlockParams),
    /// `block-holes`.
    BlockHoles(BlockHolesParams),
    /// `block-pocket` (rectangular) or `block-round-pocket` (circular).
    BlockPocket(BlockPocketParams),
    /// `stepped-shaft`.
    SteppedShaft(SteppedShaftParams),
    /// `cylinder`.
    Cylinder(CylinderParams),
    /// `cone` (top radius 0) or `frustum`.
    Cone(ConeParams),
    /// `sphere`.
    Sphere(SphereParams),
    /// `torus`.
    Torus(TorusParams),
    /// `l-bracket`.
    LBracket(LBracketParams),
}

impl PartSpec {
    /// The registry name of this kind of part.
    pub fn name(&self) -> &'static str {
        match self {
            PartSpec::Block(_) => "block",
            PartSpec::BlockHoles(_) => "block-holes",
            PartSpec::BlockPocket(p) => match p.pocket {
                PocketShape::Rectangular { .. } => "block-pocket",
                PocketShape::Circular { .. } => "block-round-pocket",
            },
            PartSpec::SteppedShaft(_) => "stepped-shaft",
            PartSpec::Cylinder(_) => "cylinder",
            PartSpec::Cone(p) if p.top_radius > 0.0 => "frustum",
            PartSpec::Cone(_) => "cone",
            PartSpec::Sphere(_) => "sphere",
            PartSpec::Torus(_) => "torus",
            PartSpec::LBracket(_) => "l-bracket",
        }
    }

    /// The same part at another tessellation resolution.
    pub fn with_resolution(mut self, resolution: Resolution) -> Self {
        match &mut self {
            PartSpec::Block(p) => p.resolution = resolution,
            PartSpec::BlockHoles(p) => p.resolution = resolution,
            PartSpec::BlockPocket(p) => p.resolution = resolution,
            PartSpec::SteppedShaft(p) => p.resolution = resolution,
            PartSpec::Cylinder(p) => p.resolution = resolution,
            PartSpec::Cone(p) => p.resolution = resolution,
            PartSpec::Sphere(p) => p.resolution = resolution,
            PartSpec::Torus(p) => p.resolution = resolution,
            PartSpec::LBracket(p) => p.resolution = resolution,
        }
        self
    }

    /// Checks the parameters.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        match self {
            PartSpec::Block(p) => p.validate(),
            PartSpec::BlockHoles(p) => p.validate(),
            PartSpec::BlockPocket(p) => p.validate(),
            PartSpec::SteppedShaft(p) => p.validate(),
            PartSpec::Cylinder(p) => p.validate(),
            PartSpec::Cone(p) => p.validate(),
            PartSpec::Sphere(p) => p.validate(),
            PartSpec::Torus(p) => p.validate(),
            PartSpec::LBracket(p) => p.validate(),
        }
    }

    /// Builds the part (validating first).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        match self {
            PartSpec::Block(p) => p.build(),
            PartSpec::BlockHoles(p) => p.build(),
            PartSpec::BlockPocket(p) => p.build(),
            PartSpec::SteppedShaft(p) => p.build(),
            PartSpec::Cylinder(p) => p.build(),
            PartSpec::Cone(p) => p.build(),
            PartSpec::Sphere(p) => p.build(),
            PartSpec::Torus(p) => p.build(),
            PartSpec::LBracket(p) => p.build(),
        }
    }
}

/// One entry of the built-in part library.
#[derive(Debug, Clone, PartialEq)]
pub struct LibraryEntry {
    /// Registry name, as used by `marr db add PART_NAME` and `marr scan PART_NAME`.
    pub name: &'static str,
    /// One-line description.
    pub description: &'static str,
    /// The default parameters.
    pub spec: PartSpec,
}

/// Every built-in part with its default parameters, in a fixed order.
///
/// # Example
/// ```
/// let names: Vec<_> = marr_sim::parts::library().iter().map(|e| e.name).collect();
/// assert!(names.contains(&"stepped-shaft"));
/// ```
pub fn library() -> Vec<LibraryEntry> {
    let e = |name, description, spec| LibraryEntry {
        name,
        description,
        spec,
    };
    vec![
        e(
            "block",
            "rectangular block",
            PartSpec::Block(BlockParams::default()),
        ),
        e(
            "block-holes",
            "block with cylindrical through-holes drilled through the top face",
            PartSpec::BlockHoles(BlockHolesParams::default()),
        ),
        e(
            "block-pocket",
            "block with a rectangular pocket milled into the top face",
            PartSpec::BlockPocket(BlockPocketParams::default()),
        ),
        e(
            "block-round-pocket",
            "block with a flat-bottomed circular pocket (blind hole)",
            PartSpec::BlockPocket(BlockPocketParams::round()),
        ),
        e(
            "stepped-shaft",
            "coaxial cylinders with planar shoulders and conical end chamfers",
            PartSpec::SteppedShaft(SteppedShaftParams::default()),
        ),
        e(
            "cylinder",
            "solid circular cylinder",
            PartSpec::Cylinder(CylinderParams::default()),
        ),
        e(
            "cone",
            "solid circular cone",
            PartSpec::Cone(ConeParams::default()),
        ),
        e(
            "frustum",
            "truncated circular cone",
            PartSpec::Cone(ConeParams::frustum()),
        ),
        e(
            "sphere",
            "solid ball",
            PartSpec::Sphere(SphereParams::default()),
        ),
        e(
            "torus",
            "solid ring torus lying flat",
            PartSpec::Torus(TorusParams::default()),
        ),
        e(
            "l-bracket",
            "two plates at 90 degrees with holes through each",
            PartSpec::LBracket(LBracketParams::default()),
        ),
    ]
}

/// The default parameters of the built-in part called `name` (see [`library`]).
pub fn by_name(name: &str) -> Option<PartSpec> {
    library()
        .into_iter()
        .find(|e| e.name == name)
        .map(|e| e.spec)
}

/// The names of the built-in parts, in [`library`] order.
pub fn names() -> Vec<&'static str> {
    library().iter().map(|e| e.name).collect()
}
