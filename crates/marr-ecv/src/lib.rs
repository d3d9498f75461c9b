//! # marr-ecv — the RGB-D early cognitive vision hierarchy (seed 004)
//!
//! **In:** an organised [`RangeImage`] (pinhole or orthographic, sensor frame, metres) with
//! optional per-pixel colour registered to depth (`RangeImage::colors`). **Out:** the surface
//! domain of Kraft et al.'s ECV hierarchy ([`Hierarchy`]): 2D texlets on a hexagonal grid, 3D
//! texlets with covariances and confidences, surflings, surfaces with principal curvatures,
//! boundary surflings with boundary normals, and the pairwise relations between entities of a
//! level. Every entity links to what it came from and what it belongs to
//! (`Texlet2d::texlet`, `Texlet::texlet2d`, `Texlet::surfling`, `Surfling::texlets`,
//! `Surfling::surface`, `Surface::surflings`). **Next:** pose estimation and grasping from
//! the entities (later), the facade's `ecv` pipeline (writes [`export`]'s files and
//! `marr-viz`'s pictures).
//!
//! | module | paper | holds |
//! |---|---|---|
//! | [`hexgrid`] | §4.1.1 | the hexagonal sampling grid |
//! | [`texlet`] | §4.1.1-4.1.2 | 2D texlets (texture test, mean colour, HSV histograms), 3D texlets (RANSAC + PCA, Monte Carlo covariance) |
//! | [`noise`] | §4.1.2 | the distance-dependent Kinect depth noise model |
//! | [`relations`] | §4.1.3, §4.2.2 | distance, angle, normal distance, coplanarity, co-colority, with uncertainties |
//! | [`surfling`] | §4.2.1 | links S1, transitive sets S2, k-means split S3, PCA rectangles S4 |
//! | [`surface`] | §4.3 | surfling links, quadratic fit and principal curvatures, boundary surflings |
//! | [`edge`] | §3 | 2D edge primitives (position, direction, phase, colours), 3D edge primitives (occluding / surface), contours |
//! | [`color`] | §4.1.3 | HSV, CIE L*a*b*, ΔE*94 |
//! | [`descriptor`] | §5.3.1 | local contextual descriptors (colour-difference and angle histograms) and their matching |
//! | [`grouping`] | §4.2.1 | union-find, k-means |
//! | [`export`] | | the hierarchy's files: `texlets.ply`, `surflings.ply`, `edges.ply`, `surfaces.json`, `contours.json` |
//! | [`histogram`] | §5.2 | view-invariant relation histograms (hue vs saturation, angle vs normal distance, ...) of one or several registered views, and their distance |
//!
//! Not here yet: the relations between edge primitives and contours. The pose estimation of
//! §5.3 (3-point RANSAC over these descriptors' matches) is `marr_recognize::ecv_pose`,
//! a task above this crate.
//!
//! Everything is written by hand from the paper: no crate implements ECV texlets or
//! surflings. Where the paper leaves a value or a detail open (thresholds, the texture test
//! of its reference [15], the Kinect noise model of its reference [60]) the module docs say
//! what marr chose and why. Randomised steps (RANSAC, Monte Carlo, k-means seeding) take a
//! seed and give the same result on any number of threads.

pub mod color;
pub mod descriptor;
pub mod edge;
pub mod error;
pub mod export;
pub mod grouping;
pub mod hexgrid;
pub mod histogram;
pub mod noise;
pub mod relations;
pub mod surface;
pub mod surfling;
pub mod texlet;

pub use descriptor::{describe, match_descriptors, Descriptor, DescriptorMatch, DescriptorParams};
pub use edge::{extract_edges, Contour, EdgeKind, EdgeLevel, EdgeParams, EdgePrimitive};
pub use error::EcvError;
pub use hexgrid::HexGrid;
pub use noise::KinectNoise;
pub use relations::{relate, PairRelations, Relation, SurfaceElement};
pub use surface::{build_surfaces, Surface, SurfaceCurvature, SurfaceLevel, SurfaceParams};
pub use surfling::{build_surflings, CoColority, Surfling, SurflingLevel, SurflingParams};
pub use texlet::{
    extract_texlets, Appearance, CellStatus, Texlet, Texlet2d, TexletLevel, TexletParams,
    TextureTest,
};

use marr_geom::{Point3, RangeImage, Vector3};
use nalgebra::Matrix6;
use serde::Serialize;
use std::time::Instant;

impl SurfaceElement for Texlet {
    fn position(&self) -> Point3<f64> {
        self.position
    }
    fn normal(&self) -> Vector3<f64> {
        self.normal.into_inner()
    }
    fn rgb(&self) -> Option<[f64; 3]> {
        self.appearance.map(|a| a.mean_rgb)
    }
    fn covariance(&self) -> Matrix6<f64> {
        self.covariance
    }
}

impl SurfaceElement for Surfling {
    fn position(&self) -> Point3<f64> {
        self.position
    }
    fn normal(&self) -> Vector3<f64> {
        self.normal.into_inner()
    }
    fn rgb(&self) -> Option<[f64; 3]> {
        self.color
    }
    fn covariance(&self) -> Matrix6<f64> {
        self.covariance
    }
}

/// How far up the hierarchy to go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EcvLevel {
    /// 2D and 3D texlets only.
    Texlets,
    /// Up to surflings.
    Surflings,
    /// Up to surfaces (the whole surface domain).
    Surfaces,
}

/// Parameters of [`build_hierarchy`]: one struct per level, each with the paper's values.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct EcvParams {
    /// Texlets (§4.1).
    pub texlets: TexletParams,
    /// Surflings (§4.2).
    pub surflings: SurflingParams,
    /// Surfaces (§4.3).
    pub surfaces: SurfaceParams,
    /// Edge primitives and contours (§3).
    pub edges: EdgeParams,
}

impl EcvParams {
    /// Checks every level's parameters.
    ///
    /// # Errors
    /// [`EcvError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), EcvError> {
        self.texlets.validate()?;
        self.surflings.validate()?;
        self.surfaces.validate()?;
        self.edges.validate()
    }
}

/// Wall-clock seconds per stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StageTimings {
    /// 2D + 3D texlets.
    pub texlets_s: f64,
    /// Surflings.
    pub surflings_s: f64,
    /// Surfaces.
    pub surfaces_s: f64,
    /// Edge primitives and contours.
    pub edges_s: f64,
    /// All stages.
    pub total_s: f64,
}

/// A level that came out empty, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct EmptyLevel {
    /// Level name (`texlets2d`, `texlets`, `surflings`, `surfaces`).
    pub level: &'static str,
    /// Why it is empty.
    pub reason: String,
}

/// The surface domain of the ECV hierarchy of one frame (sensor frame, metres).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hierarchy {
    /// 2D and 3D texlets.
    pub texlets: TexletLevel,
    /// Surflings (`None` when not requested).
    pub surflings: Option<SurflingLevel>,
    /// Surfaces (`None` when not requested).
    pub surfaces: Option<SurfaceLevel>,
    /// The edge domain: primitives and contours (empty without colour).
    pub edges: EdgeLevel,
    /// Whether the frame had colour.
    pub has_color: bool,
    /// Seconds per stage.
    pub timings: StageTimings,
    /// Levels that came out empty, with the reason.
    pub empty_levels: Vec<EmptyLevel>,
}

/// Builds the hierarchy of one frame up to `up_to`.
///
/// Bad data that leaves a level empty (all-zero depth, NaN everywhere, a tiny image) is not an
/// error: the level is empty and [`Hierarchy::empty_levels`] says why.
///
/// # Errors
/// [`EcvError::InvalidParameter`] for bad parameters; [`EcvError::UnusableImage`] for an image
/// without rays (a scanner model) or with arrays of the wrong size.
///
/// # Example
/// ```
/// use marr_ecv::{build_hierarchy, EcvLevel, EcvParams};
/// use marr_geom::{PinholeIntrinsics, Point3, RangeImage, SensorModel};
/// // A fronto-parallel plane 1 m in front of a 160 x 120 camera.
/// let k = PinholeIntrinsics { fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5 };
/// let mut img = RangeImage::new(160, 120, SensorModel::Pinhole(k));
/// for r in 0..120 {
///     for c in 0..160 {
///         let p = Point3::new((c as f64 - 79.5) / 131.25, (r as f64 - 59.5) / 131.25, 1.0);
///         img.set(r, c, p).unwrap();
///     }
/// }
/// let h = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
/// assert!(h.texlets.texlets.len() > 100);
/// assert!(h.texlets.texlets.iter().all(|t| t.normal.z < -0.999), "facing the sensor");
/// assert_eq!(h.surfaces.unwrap().surfaces.len(), 1, "one plane, one surface");
/// ```
pub fn build_hierarchy(
    img: &RangeImage,
    params: &EcvParams,
    up_to: EcvLevel,
) -> Result<Hierarchy, EcvError> {
    params.validate()?;
    let t0 = Instant::now();
    let mut texlets = extract_texlets(img, &params.texlets)?;
    let texlets_s = t0.elapsed().as_secs_f64();
    let mut empty_levels = Vec::new();
    if texlets.texlets2d.is_empty() {
        empty_levels.push(EmptyLevel {
            level: "texlets2d",
            reason: if texlets.grid.is_empty() {
                format!(
                    "the {} x {} image is smaller than one grid spacing ({} px)",
                    img.width, img.height, params.texlets.spacing_px
                )
            } else {
                format!(
                    "all {} grid cells are edge-like (texture test)",
                    texlets.grid.len()
                )
            },
        });
    }
    if texlets.texlets.is_empty() && !texlets.texlets2d.is_empty() {
        let r = texlets.rejections;
        empty_levels.push(EmptyLevel {
            level: "texlets",
            reason: if img.valid_count() == 0 {
                "the frame has no valid depth (all zero, NaN or beyond range)".to_string()
            } else {
                format!(
                    "no patch has {} valid depth points with a plane ({} without enough depth, {} without a plane)",
                    params.texlets.min_points, r.too_few_points, r.too_few_inliers
                )
            },
        });
    }
    let t1 = Instant::now();
    let mut surflings = if up_to >= EcvLevel::Surflings {
        Some(build_surflings(
            &mut texlets,
            &img.sensor,
            &params.surflings,
        )?)
    } else {
        None
    };
    let surflings_s = t1.elapsed().as_secs_f64();
    if let Some(s) = &surflings {
        if s.surflings.is_empty() && !texlets.texlets.is_empty() {
            empty_levels.push(EmptyLevel {
                level: "surflings",
                reason: format!(
                    "no set of {} or more linked texlets ({} links between {} texlets)",
                    params.surflings.min_texlets,
                    s.links.len(),
                    texlets.texlets.len()
                ),
            });
        }
    }
    let t2 = Instant::now();
    let surfaces = match (&mut surflings, up_to >= EcvLevel::Surfaces) {
        (Some(s), true) => Some(build_surfaces(&texlets, s, &img.sensor, &params.surfaces)?),
        _ => None,
    };
    let surfaces_s = t2.elapsed().as_secs_f64();
    let t3 = Instant::now();
    let edges = extract_edges(img, &texlets, &params.edges)?;
    let edges_s = t3.elapsed().as_secs_f64();
    if edges.primitives.is_empty() {
        empty_levels.push(EmptyLevel {
            level: "edges",
            reason: if img.colors.is_none() {
                "no colour: edge primitives come from the colour image".to_string()
            } else {
                "no grid cell is edge-like (texture test)".to_string()
            },
        });
    }
    Ok(Hierarchy {
        texlets,
        surflings,
        surfaces,
        edges,
        has_color: img.colors.is_some(),
        timings: StageTimings {
            texlets_s,
            surflings_s,
            surfaces_s,
            edges_s,
            total_s: t0.elapsed().as_secs_f64(),
        },
        empty_levels,
    })
}

impl Hierarchy {
    /// Counts per level: 2D texlets, 3D texlets, surflings, boundary surflings, surfaces.
    pub fn counts(&self) -> LevelCounts {
        let surflings = self.surflings.as_ref();
        LevelCounts {
            grid_cells: self.texlets.grid.len(),
            texlets2d: self.texlets.texlets2d.len(),
            texlets: self.texlets.texlets.len(),
            texlet_links: surflings.map(|s| s.links.len()),
            surflings: surflings.map(|s| s.surflings.len()),
            boundary_surflings: surflings
                .map(|s| s.surflings.iter().filter(|x| x.boundary).count()),
            surfaces: self.surfaces.as_ref().map(|s| s.surfaces.len()),
            edge_primitives: self.edges.primitives.len(),
            edge_primitives_3d: self
                .edges
                .primitives
                .iter()
                .filter(|e| e.position.is_some())
                .count(),
            occluding_edges: self
                .edges
                .primitives
                .iter()
                .filter(|e| e.kind == Some(EdgeKind::Occluding))
                .count(),
            contours: self.edges.contours.len(),
        }
    }
}

/// Entity counts per level (`None` for levels not built).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LevelCounts {
    /// Cells of the hexagonal grid.
    pub grid_cells: usize,
    /// 2D texlets.
    pub texlets2d: usize,
    /// 3D texlets.
    pub texlets: usize,
    /// S1 links between texlets.
    pub texlet_links: Option<usize>,
    /// Surflings.
    pub surflings: Option<usize>,
    /// Boundary surflings.
    pub boundary_surflings: Option<usize>,
    /// Surfaces.
    pub surfaces: Option<usize>,
    /// 2D edge primitives.
    pub edge_primitives: usize,
    /// Edge primitives with a 3D position.
    pub edge_primitives_3d: usize,
    /// Occluding 3D edge primitives.
    pub occluding_edges: usize,
    /// Contours.
    pub contours: usize,
}
