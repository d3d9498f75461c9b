//! Topology and the Region-Sheet-Curve-Vertex B-rep (seed 003, "Topology extraction",
//! "Boundary tracking", "Surface intersection", "Curve description and hole extraction").
//!
//! [`build_brep`] takes a range image and its [`Partition`] and
//!
//! 1. specialises every region's surface ([`crate::specialize`]), refitting planes and the
//!    specific quadrics on residuals along the sensor's rays (the range noise is along them;
//!    [`crate::specialize::specialise_surface_along_rays`]);
//! 2. fills gaps of the label map for the topology (the partition itself is unchanged):
//!    in `fill_passes` passes, a valid unlabelled pixel takes the label of the 8-neighbour
//!    region whose surface is nearest, when within `adjacency_factor * tau_m`, and an
//!    invalid pixel (a dropout) the most frequent label of its 8-neighbours when at least
//!    6 of them are labelled (never the case just outside a silhouette) (segmenters and
//!    sensors leave single pixels and thin unlabelled strips along creases, which would otherwise
//!    cut intersection chains and make spurious inner loops);
//!    then tracks every region boundary on the **dual lattice** (crack following): an *edgel* is
//!    the crack between an inside pixel and a 4-neighbour outside the region (another
//!    region, an unlabelled or invalid pixel, or the image border). Cracks are directed with
//!    the region on the same side and chained into closed loops; at a lattice corner where
//!    the region touches itself diagonally the tracker turns toward the region, so loops
//!    follow 4-connectivity. Loops with negative shoelace area (image `x` right, `y` down)
//!    are outer boundaries, the others inner ("hole") sheets;
//! 3. marks an edgel **3-D adjacent** when the inside point lies within
//!    `adjacency_factor * tau_m` of the outside region's surface and the outside point
//!    within the same distance of the inside region's surface (the seed: "within tau of both
//!    the internal and external surfaces"; the factor, default 2, allows for the half-pixel
//!    offset of the pixel centres from the crease at 1 pixel spacing). Everything else is an
//!    occluding contour (against the World);
//! 4. cuts each loop into *chains* of edgels with the same outside label (the seed's
//!    Region-Sheet-Curve decomposition); a chain is an intersection chain when at least
//!    `min_adjacent_fraction` of its edgels are 3-D adjacent;
//! 5. replaces intersection chains by the **intersection curve** of the two surfaces:
//!    plane-plane exactly (a [`CurveKind::Line`] between the chain's end vertices); every
//!    other pair (plane-cylinder, plane-sphere, plane-cone, quadric-quadric) as a sampled
//!    polyline: one sample every `intersection_step` edgels, Newton-projected from the
//!    midpoint of the edgel's two points onto both surfaces at once
//!    (`x <- x - J^T (J J^T)^-1 F`, `F` the two signed distances); a polyline that a circle
//!    fits within `tau` becomes a [`CurveKind::Circle`] (plane-sphere, plane-cylinder
//!    normal to the axis), one that a line fits a [`CurveKind::Line`]. The curve is
//!    trimmed to the chain: its ends are the chain's end vertices;
//! 6. places **vertices** at chain transitions (lattice corners): where three surfaces meet
//!    (three labels around the corner, pairwise 3-D adjacent) the 3-surface intersection is
//!    solved by Newton's method from the corner (exact for three planes); where an
//!    intersection curve meets an occluding contour, at the point of the intersection curve
//!    nearest the corner (the seed links the background curve to it); elsewhere at the ray
//!    through the corner on the region's surface. An intersection point counts only within
//!    five pixel footprints plus `2 tau` of the corner. A corner holds one vertex per depth
//!    layer: a vertex is reused by a region whose surface it lies on (within
//!    `2 adjacency_factor tau`) or that is 3-D adjacent to its surfaces, so across an
//!    occluding corner the near and far surfaces each get their own; a loop that reuses an
//!    intersection curve takes that curve's end vertices;
//! 7. approximates **occluding contours** by points on the region's surface where the ray
//!    through each crack's midpoint meets it, then a circle when one fits within
//!    `polyline_tolerance_m` (at least 16 points), else a split-and-merge polyline
//!    (Douglas-Peucker split, then a merge pass) with tolerance `polyline_tolerance_m`;
//! 8. models the **inner loops of planar regions as circles** by the seed's six steps
//!    ([`fit_hole`]): plane fit of the loop's pixels (centroid and smallest covariance
//!    eigenvector), abort when its RMS exceeds `tau`; the boundary points (crack midpoints
//!    on the plane) expressed in the plane; an algebraic circle fit (Kasa) refined by a
//!    geometric one (Gauss-Newton on `|x - c| - r`); the sample radii; and the radius test:
//!    RMS radial residual within `hole_max_radial_rms_m`, radius within
//!    `[hole_min_radius_m, hole_max_radius_m]`, and the Wald-Wolfowitz runs test on the
//!    signs of `R_i - R` in boundary order (z above `hole_min_runs_z`: too few runs mean a
//!    systematic, non-circular shape). Seen obliquely, the rim points where the hole's wall
//!    faces the sensor and the pixel beyond is not a curved surface are left out of the fit
//!    ([`fit_hole_along_rays`]): there the first pixels of a wall too sparse to be segmented
//!    are labelled as the plane and the rim lies inside the true circle.
//!
//! # JSON schema (`brep.json`)
//! `serde_json` of [`Brep`]; lengths metres, angles radians, sensor frame; ids are indices.
//! ```text
//! { "width": int, "height": int,
//!   "surfaces": [ { "id": int, "label": int (partition label), "area_px": int,
//!                   "surface": { "type": "plane", "normal": [x,y,z], "d": m }
//!                            | { "type": "cylinder", "axis_point": [..], "axis": [..], "radius": m }
//!                            | { "type": "cone", "apex": [..], "axis": [..], "half_angle": rad }
//!                            | { "type": "sphere", "center": [..], "radius": m }
//!                            | { "type": "ellipsoid", "center": [..], "axes": [[..],[..],[..]], "radii": [..] }
//!                            | { "type": "quadric", "coeffs": [A11,A22,A33,A12,A13,A23,b1,b2,b3,c] },
//!                   "class": "plane"|"cylinder"|"cone"|"sphere"|"ellipsoid"|"plane_pair"|"other",
//!                   "specialised": bool, "rms_m": m, "max_m": m } ],
//!   "curves": [ { "id": int, "kind": "line"|"circle"|"polyline",
//!                 "surfaces": [a] (occluding contour) | [a, b] (intersection),
//!                 "start_vertex": int, "end_vertex": int (equal for a closed curve),
//!                 "circle": null | { "center": [..], "normal": [..], "radius": m, "rms_m": m },
//!                 "points": [[x,y,z], ...] (ordered, first/last = the vertices),
//!                 "edgels": int } ],
//!   "vertices": [ { "id": int, "position": [..], "kind": "triple"|"junction",
//!                   "surfaces": [int], "curves": [int], "corner": [row, col] } ],
//!   "loops": [ { "surface": int, "outer": bool,
//!                "segments": [ { "curve": int, "forward": bool } ],
//!                "area_px": float (pixels enclosed), "parent": null | int (inner loops: the
//!                enclosing outer loop of the same surface) } ],
//!   "holes": [ { "surface": int, "curve": int, "center": [..], "normal": [..], "radius": m,
//!                "fit_rms_m": m, "plane_rms_m": m, "runs_z": float, "points": int } ],
//!   "adjacency": [ { "a": int, "b": int (surface ids, a < b), "edgels_2d": int,
//!                    "edgels_3d": int, "adjacent_3d": bool } ] }
//! ```
//!
//! # Written by hand
//! The crack tracker, the curve fits and the small Newton solvers; nothing in the Rust
//! ecosystem does boundary tracking on labelled range images.

use crate::partition::Partition;
use crate::specialize::{
    specialise_surface_along_rays, QuadricClass, RayGeometry, SpecialiseParams, Specialised,
};
use crate::SegmentError;
use marr_geom::{RangeImage, SensorModel};
use nalgebra::{Matrix3, Point3, Unit, UnitVector3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::time::Instant;

/// Parameters of [`build_brep`] (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BrepParams {
    /// The segmentation's inlier distance `tau` (metres).
    pub tau_m: f64,
    /// Edgels are 3-D adjacent within `adjacency_factor * tau_m` of both surfaces.
    pub adjacency_factor: f64,
    /// Fraction of 3-D adjacent edgels that makes a chain an intersection chain.
    pub min_adjacent_fraction: f64,
    /// One intersection sample every this many edgels.
    pub intersection_step: usize,
    /// Split-and-merge tolerance of occluding contours (metres; 0 = `2 tau`).
    pub polyline_tolerance_m: f64,
    /// Holes: largest RMS radial residual (metres; 0 = `tau`).
    pub hole_max_radial_rms_m: f64,
    /// Holes: smallest radius (metres).
    pub hole_min_radius_m: f64,
    /// Holes: largest radius (metres).
    pub hole_max_radius_m: f64,
    /// Holes: smallest runs-test z score.
    pub hole_min_runs_z: f64,
    /// Holes: fewest boundary points (a digital disc of radius `r` pixels has about `8 r`
    /// boundary cracks, so 24 asks for about 3 pixels; smaller inner loops are noise).
    pub hole_min_points: usize,
    /// A chain shorter than this between two chains with the same outside label is merged
    /// into them (a few unlabelled pixels along a crease do not cut the curve).
    pub min_chain_edgels: usize,
    /// Gap-filling passes before tracking (module docs, step 2; 0 = none).
    pub fill_passes: usize,
    /// Quadric specialisation.
    pub specialise: SpecialiseParams,
}

impl Default for BrepParams {
    /// `tau` of 1 mm (ABW images in seed 003), factor 2, half the edgels, a sample every 2.
    fn default() -> Self {
        Self {
            tau_m: 1e-3,
            adjacency_factor: 2.0,
            min_adjacent_fraction: 0.5,
            intersection_step: 2,
            polyline_tolerance_m: 0.0,
            hole_max_radial_rms_m: 0.0,
            hole_min_radius_m: 2e-3,
            hole_max_radius_m: 0.1,
            hole_min_runs_z: -4.0,
            hole_min_points: 24,
            min_chain_edgels: 4,
            fill_passes: 3,
            specialise: SpecialiseParams::default(),
        }
    }
}

impl BrepParams {
    /// Parameters for a segmentation with inlier distance `tau_m` (others default).
    pub fn with_tau(tau_m: f64) -> Self {
        Self {
            tau_m,
            ..Default::default()
        }
    }

    /// Checks the fields.
    ///
    /// # Errors
    /// [`SegmentError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let bad = |name, reason: String| Err(SegmentError::InvalidParameter { name, reason });
        if !(self.tau_m > 0.0 && self.tau_m.is_finite()) {
            return bad("tau_m", format!("must be positive, got {}", self.tau_m));
        }
        if !(self.adjacency_factor > 0.0 && self.adjacency_factor.is_finite()) {
            return bad(
                "adjacency_factor",
                format!("must be positive, got {}", self.adjacency_factor),
            );
        }
        if !(0.0..=1.0).contains(&self.min_adjacent_fraction) {
            return bad(
                "min_adjacent_fraction",
                format!("must be in [0, 1], got {}", self.min_adjacent_fraction),
            );
        }
        if self.intersection_step == 0 {
            return bad("intersection_step", "must be at least 1".into());
        }
        for (name, v) in [
            ("polyline_tolerance_m", self.polyline_tolerance_m),
            ("hole_max_radial_rms_m", self.hole_max_radial_rms_m),
            ("hole_min_radius_m", self.hole_min_radius_m),
            ("hole_max_radius_m", self.hole_max_radius_m),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, format!("must be finite and >= 0, got {v}"));
            }
        }
        self.specialise.validate()
    }

    fn poly_tol(&self) -> f64 {
        if self.polyline_tolerance_m > 0.0 {
            self.polyline_tolerance_m
        } else {
            2.0 * self.tau_m
        }
    }

    fn hole_rms(&self) -> f64 {
        if self.hole_max_radial_rms_m > 0.0 {
            self.hole_max_radial_rms_m
        } else {
            self.tau_m
        }
    }
}

/// One B-rep surface: a region's specialised surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrepSurface {
    /// Index in [`Brep::surfaces`].
    pub id: usize,
    /// The region's label in the partition.
    pub label: u32,
    /// The surface.
    pub surface: Specialised,
    /// The eigensystem class.
    pub class: QuadricClass,
    /// Whether the specific surface replaced the general quadric.
    pub specialised: bool,
    /// Pixels of the region.
    pub area_px: usize,
    /// RMS geometric residual (metres).
    pub rms_m: f64,
    /// Largest geometric residual (metres).
    pub max_m: f64,
}

/// The shape of a curve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurveKind {
    /// A straight segment from the start to the end vertex.
    Line,
    /// A circle or arc ([`BrepCurve::circle`]).
    Circle,
    /// A polyline through [`BrepCurve::points`].
    Polyline,
}

/// A fitted circle (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CircleFit {
    /// Centre.
    pub center: Point3<f64>,
    /// Normal of its plane.
    pub normal: UnitVector3<f64>,
    /// Radius.
    pub radius: f64,
    /// RMS of `|x - c| - r` over the fitted points.
    pub rms_m: f64,
}

/// One curve: an intersection of two surfaces or an occluding contour of one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrepCurve {
    /// Index in [`Brep::curves`].
    pub id: usize,
    /// Shape.
    pub kind: CurveKind,
    /// Surface ids: `[a]` for an occluding contour, `[a, b]` for an intersection.
    pub surfaces: Vec<usize>,
    /// First vertex.
    pub start_vertex: usize,
    /// Last vertex (equal to the first for a closed curve).
    pub end_vertex: usize,
    /// The circle of a [`CurveKind::Circle`].
    pub circle: Option<CircleFit>,
    /// Ordered points (metres); first and last are the vertices.
    pub points: Vec<Point3<f64>>,
    /// Edgels of the chain it replaces.
    pub edgels: usize,
}

/// What meets at a vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VertexKind {
    /// Three mutually 3-D adjacent surfaces (solved 3-surface intersection).
    Triple,
    /// Any other chain transition (or the start of a closed curve).
    Junction,
}

/// One vertex.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrepVertex {
    /// Index in [`Brep::vertices`].
    pub id: usize,
    /// Position (metres).
    pub position: Point3<f64>,
    /// Kind.
    pub kind: VertexKind,
    /// Surfaces meeting there.
    pub surfaces: Vec<usize>,
    /// Curves ending there.
    pub curves: Vec<usize>,
    /// The lattice corner `[row, col]` (pixel `(row, col)` has corners `row..=row+1`,
    /// `col..=col+1`).
    pub corner: [usize; 2],
}

/// One traversal of a curve in a loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LoopSegment {
    /// Curve id.
    pub curve: usize,
    /// Traversed from its start to its end vertex.
    pub forward: bool,
}

/// A boundary loop (sheet) of a surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrepLoop {
    /// Surface id.
    pub surface: usize,
    /// Outer boundary (else an inner, hole sheet).
    pub outer: bool,
    /// Curves in order; consecutive ones share a vertex.
    pub segments: Vec<LoopSegment>,
    /// Area the loop encloses on the pixel lattice (pixels, >= 0): a region component's
    /// outer loop encloses its pixels and its holes.
    #[serde(default)]
    pub area_px: f64,
    /// For an inner loop: the index in [`Brep::loops`] of the smallest outer loop of the
    /// same surface enclosing it (`None` for outer loops, and for an inner loop no outer
    /// loop encloses).
    #[serde(default)]
    pub parent: Option<usize>,
}

/// A hole modelled as a circle (module docs, step 8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hole {
    /// The planar surface around it.
    pub surface: usize,
    /// Its circle curve.
    pub curve: usize,
    /// Centre (metres).
    pub center: Point3<f64>,
    /// Plane normal.
    pub normal: UnitVector3<f64>,
    /// Radius (metres).
    pub radius: f64,
    /// RMS radial residual (metres).
    pub fit_rms_m: f64,
    /// RMS of the plane fit of the loop's pixels (metres).
    pub plane_rms_m: f64,
    /// Runs-test z score of the radial residual signs.
    pub runs_z: f64,
    /// Boundary points used.
    pub points: usize,
}

/// Adjacency of two surfaces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BrepAdjacency {
    /// Smaller surface id.
    pub a: usize,
    /// Larger surface id.
    pub b: usize,
    /// Pixel pairs between them (2-D adjacency).
    pub edgels_2d: usize,
    /// Of those, 3-D adjacent edgels.
    pub edgels_3d: usize,
    /// Whether they are 3-D adjacent (fraction of 3-D edgels at least
    /// `min_adjacent_fraction`).
    pub adjacent_3d: bool,
}

/// Stage timings of [`build_brep`] (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BrepTimings {
    /// Specialisation of every surface.
    pub specialise_s: f64,
    /// Boundary tracking and 3-D adjacency.
    pub tracking_s: f64,
    /// Curves, vertices and holes.
    pub curves_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// The B-rep of a segmented range image (module docs; JSON schema there).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Brep {
    /// Image columns.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// Surfaces.
    pub surfaces: Vec<BrepSurface>,
    /// Curves.
    pub curves: Vec<BrepCurve>,
    /// Vertices.
    pub vertices: Vec<BrepVertex>,
    /// Boundary loops.
    pub loops: Vec<BrepLoop>,
    /// Holes.
    pub holes: Vec<Hole>,
    /// Adjacency of surface pairs.
    pub adjacency: Vec<BrepAdjacency>,
    /// Timings.
    pub timings: BrepTimings,
}

/// A directed crack with the region on the tracker's side.
#[derive(Debug, Clone, Copy)]
struct Crack {
    from: usize,
    to: usize,
    inside: usize,
    outside: Option<usize>,
}

/// An edgel with its data.
#[derive(Debug, Clone, Copy)]
struct Edgel {
    crack: Crack,
    out_label: u32,
    adjacent: bool,
}

#[derive(Debug, Clone)]
struct Chain {
    out_label: u32,
    edgels: Vec<Edgel>,
    start_corner: usize,
    end_corner: usize,
    adjacent: bool,
}

/// Builds the B-rep of a segmented range image, specialising every region's surface first
/// (module docs).
///
/// # Errors
/// [`SegmentError::InvalidParameter`] for invalid parameters or a partition whose size does
/// not match the image; specialisation errors are not fatal (the region keeps its general
/// surface).
pub fn build_brep(
    image: &RangeImage,
    partition: &Partition,
    params: &BrepParams,
) -> Result<Brep, SegmentError> {
    params.validate()?;
    let (w, h) = (partition.width, partition.height);
    if image.width != w || image.height != h || partition.labels.len() != w * h {
        return Err(SegmentError::InvalidParameter {
            name: "partition",
            reason: format!(
                "partition {}x{} ({} labels) does not match image {}x{}",
                w,
                h,
                partition.labels.len(),
                image.width,
                image.height
            ),
        });
    }
    if image.points.len() != w * h || image.valid.len() != w * h {
        return Err(SegmentError::InvalidParameter {
            name: "image",
            reason: "point or mask buffer does not match the image size".into(),
        });
    }
    let t0 = Instant::now();
    let mut timings = BrepTimings::default();
    // 1. Specialisation, refitting along the sensor's rays.
    let rays = ray_geometry(&image.sensor);
    let surfaces: Vec<BrepSurface> = {
        use rayon::prelude::*;
        partition
            .regions
            .par_iter()
            .enumerate()
            .map(|(id, r)| {
                let pts: Vec<Point3<f64>> = r
                    .pixels
                    .iter()
                    .filter_map(|&i| {
                        let i = i as usize;
                        (image.valid.get(i) == Some(&true)).then(|| image.points[i])
                    })
                    .collect();
                let spec = specialise_surface_along_rays(
                    &r.surface,
                    &pts,
                    rays.as_ref(),
                    &params.specialise,
                );
                match spec {
                    Ok(s) => BrepSurface {
                        id,
                        label: r.label,
                        surface: s.surface,
                        class: s.class,
                        specialised: s.accepted && s.class != QuadricClass::Plane,
                        area_px: r.pixels.len(),
                        rms_m: s.rms_m,
                        max_m: s.max_m,
                    },
                    Err(_) => BrepSurface {
                        id,
                        label: r.label,
                        surface: match r.surface {
                            crate::SurfaceModel::Plane { normal, d } => Specialised::Plane {
                                normal: Unit::new_normalize(normal),
                                d,
                            },
                            crate::SurfaceModel::Quadric { coeffs } => {
                                Specialised::Quadric { coeffs }
                            }
                        },
                        class: QuadricClass::Other,
                        specialised: false,
                        area_px: r.pixels.len(),
                        rms_m: r.rms_residual_m,
                        max_m: r.max_residual_m,
                    },
                }
            })
            .collect()
    };
    timings.specialise_s = t0.elapsed().as_secs_f64();
    let sid_of_label: HashMap<u32, usize> = surfaces.iter().map(|s| (s.label, s.id)).collect();
    let t = Instant::now();
    let mut b = Builder {
        image,
        params,
        surfaces: &surfaces,
        sid_of_label: &sid_of_label,
        w,
        h,
        curves: Vec::new(),
        vertices: Vec::new(),
        vertex_of_corner: HashMap::new(),
        loops: Vec::new(),
        holes: Vec::new(),
        crack_curve: HashMap::new(),
        labels: Vec::new(),
        fallback: None,
        loop_corners: Vec::new(),
    };
    b.labels = fill_gaps(image, partition, &surfaces, &sid_of_label, params);
    // 2-3. Tracking and 3-D adjacency.
    let loops = b.track_loops();
    let mut adj: BTreeMap<(usize, usize), (usize, usize)> = BTreeMap::new();
    for (label, lp) in &loops {
        let Some(&a) = sid_of_label.get(label) else {
            continue;
        };
        for e in lp {
            if e.out_label == 0 || e.out_label <= *label {
                continue;
            }
            let Some(&bb) = sid_of_label.get(&e.out_label) else {
                continue;
            };
            let entry = adj.entry((a.min(bb), a.max(bb))).or_insert((0, 0));
            entry.0 += 1;
            if e.adjacent {
                entry.1 += 1;
            }
        }
    }
    let adjacency: Vec<BrepAdjacency> = adj
        .iter()
        .map(|(&(a, bb), &(n2, n3))| BrepAdjacency {
            a,
            b: bb,
            edgels_2d: n2,
            edgels_3d: n3,
            adjacent_3d: n2 > 0 && n3 as f64 >= params.min_adjacent_fraction * n2 as f64,
        })
        .collect();
    let adjacent_pairs: HashMap<(usize, usize), bool> = adjacency
        .iter()
        .map(|a| ((a.a, a.b), a.adjacent_3d))
        .collect();
    timings.tracking_s = t.elapsed().as_secs_f64();
    // 4-8. Chains, curves, vertices, holes.
    let t = Instant::now();
    for (label, lp) in loops {
        b.process_loop(label, lp, &adjacent_pairs);
    }
    b.assign_parents();
    let Builder {
        curves,
        vertices,
        loops,
        holes,
        ..
    } = b;
    timings.curves_s = t.elapsed().as_secs_f64();
    timings.total_s = t0.elapsed().as_secs_f64();
    Ok(Brep {
        width: w,
        height: h,
        surfaces,
        curves,
        vertices,
        loops,
        holes,
        adjacency,
        timings,
    })
}

/// The rays of `sensor` in its own frame (`None` for a scanner, whose rays are not known
/// here).
fn ray_geometry(sensor: &SensorModel) -> Option<RayGeometry> {
    match sensor {
        SensorModel::Orthographic { .. } => Some(RayGeometry::Parallel {
            direction: Vector3::z_axis(),
        }),
        SensorModel::Pinhole(_) => Some(RayGeometry::Central {
            origin: Point3::origin(),
        }),
        _ => None,
    }
}

struct Builder<'a> {
    image: &'a RangeImage,
    params: &'a BrepParams,
    surfaces: &'a [BrepSurface],
    sid_of_label: &'a HashMap<u32, usize>,
    w: usize,
    h: usize,
    curves: Vec<BrepCurve>,
    vertices: Vec<BrepVertex>,
    /// The vertices at a lattice corner: one per depth layer (at an occluding corner the
    /// near and the far surfaces each get their own vertex).
    vertex_of_corner: HashMap<usize, Vec<usize>>,
    loops: Vec<BrepLoop>,
    holes: Vec<Hole>,
    /// Unordered pixel pair of a crack -> (curve id, start corner, end corner) of the
    /// intersection chain that created it.
    crack_curve: HashMap<(usize, usize), (usize, usize, usize)>,
    /// The gap-filled labels used for the topology.
    labels: Vec<u32>,
    /// A valid point of the loop being processed (last-resort vertex estimate).
    fallback: Option<Point3<f64>>,
    /// The lattice corners `(col, row)` of every loop in `loops` (same order), for the
    /// containment of inner loops in outer ones.
    loop_corners: Vec<Vec<(f64, f64)>>,
}

impl Builder<'_> {
    fn label(&self, i: usize) -> u32 {
        self.labels.get(i).copied().unwrap_or(0)
    }

    fn point(&self, i: usize) -> Option<Point3<f64>> {
        (self.image.valid.get(i) == Some(&true)).then(|| self.image.points[i])
    }

    fn surf(&self, label: u32) -> Option<&BrepSurface> {
        self.sid_of_label.get(&label).map(|&s| &self.surfaces[s])
    }

    /// Corner `(r, c)` id.
    fn corner(&self, r: usize, c: usize) -> usize {
        r * (self.w + 1) + c
    }

    fn corner_rc(&self, id: usize) -> (usize, usize) {
        (id / (self.w + 1), id % (self.w + 1))
    }

    /// Every region's boundary loops as edgel sequences: `(label, edgels)`.
    fn track_loops(&self) -> Vec<(u32, Vec<Edgel>)> {
        let (w, h) = (self.w, self.h);
        let mut cracks: Vec<(u32, Crack)> = Vec::new();
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                let l = self.label(i);
                if l == 0 {
                    continue;
                }
                let nb = |dr: isize, dc: isize| -> Option<usize> {
                    let (rr, cc) = (r as isize + dr, c as isize + dc);
                    (rr >= 0 && cc >= 0 && (rr as usize) < h && (cc as usize) < w)
                        .then(|| rr as usize * w + cc as usize)
                };
                let sides = [
                    // top: TR -> TL
                    (nb(-1, 0), self.corner(r, c + 1), self.corner(r, c)),
                    // left: TL -> BL
                    (nb(0, -1), self.corner(r, c), self.corner(r + 1, c)),
                    // bottom: BL -> BR
                    (nb(1, 0), self.corner(r + 1, c), self.corner(r + 1, c + 1)),
                    // right: BR -> TR
                    (nb(0, 1), self.corner(r + 1, c + 1), self.corner(r, c + 1)),
                ];
                for (o, from, to) in sides {
                    if o.map(|j| self.label(j)) != Some(l) {
                        cracks.push((
                            l,
                            Crack {
                                from,
                                to,
                                inside: i,
                                outside: o,
                            },
                        ));
                    }
                }
            }
        }
        let mut out_of: HashMap<(u32, usize), Vec<usize>> = HashMap::with_capacity(cracks.len());
        for (k, (l, c)) in cracks.iter().enumerate() {
            out_of.entry((*l, c.from)).or_default().push(k);
        }
        let mut used = vec![false; cracks.len()];
        let mut loops = Vec::new();
        for start in 0..cracks.len() {
            if used[start] {
                continue;
            }
            let label = cracks[start].0;
            let mut lp = Vec::new();
            let mut cur = start;
            loop {
                used[cur] = true;
                lp.push(self.edgel(label, cracks[cur].1));
                let c = cracks[cur].1;
                let Some(cands) = out_of.get(&(label, c.to)) else {
                    break;
                };
                let free: Vec<usize> = cands.iter().copied().filter(|&k| !used[k]).collect();
                let next = match free.len() {
                    0 => None,
                    1 => Some(free[0]),
                    _ => {
                        // Turn toward the region: prefer the (dy, -dx) turn.
                        let (r0, c0) = self.corner_rc(c.from);
                        let (r1, c1) = self.corner_rc(c.to);
                        let (dx, dy) = (c1 as isize - c0 as isize, r1 as isize - r0 as isize);
                        let want = (dy, -dx);
                        free.iter()
                            .copied()
                            .find(|&k| {
                                let (ra, ca) = self.corner_rc(cracks[k].1.from);
                                let (rb, cb) = self.corner_rc(cracks[k].1.to);
                                (cb as isize - ca as isize, rb as isize - ra as isize) == want
                            })
                            .or(Some(free[0]))
                    }
                };
                match next {
                    Some(n) => cur = n,
                    None => break,
                }
            }
            loops.push((label, lp));
        }
        loops
    }

    fn edgel(&self, label: u32, crack: Crack) -> Edgel {
        let out_label = crack.outside.map(|j| self.label(j)).unwrap_or(0);
        let mut adjacent = false;
        if out_label != 0 && out_label != label {
            if let (Some(j), Some(pi), Some(sa), Some(sb)) = (
                crack.outside,
                self.point(crack.inside),
                self.surf(label),
                self.surf(out_label),
            ) {
                if let Some(pj) = self.point(j) {
                    let tol = self.params.adjacency_factor * self.params.tau_m;
                    adjacent = sb.surface.distance(&pi) <= tol && sa.surface.distance(&pj) <= tol;
                }
            }
        }
        Edgel {
            crack,
            out_label,
            adjacent,
        }
    }

    /// Signed shoelace area of a loop (lattice units).
    fn loop_area(&self, lp: &[Edgel]) -> f64 {
        let mut a = 0.0;
        for e in lp {
            let (r0, c0) = self.corner_rc(e.crack.from);
            let (r1, c1) = self.corner_rc(e.crack.to);
            a += c0 as f64 * r1 as f64 - c1 as f64 * r0 as f64;
        }
        0.5 * a
    }

    /// The ray through pixel coordinates `(u, v)`: origin and unit direction.
    fn ray(&self, u: f64, v: f64) -> Option<(Point3<f64>, Vector3<f64>)> {
        match &self.image.sensor {
            SensorModel::Pinhole(_) | SensorModel::Orthographic { .. } => {
                let a = self.image.sensor.unproject(u, v, 1.0)?;
                let b = self.image.sensor.unproject(u, v, 2.0)?;
                let d = b - a;
                let n = d.norm();
                (n > 0.0).then(|| (a, d / n))
            }
            _ => None,
        }
    }

    /// Where the ray through `(u, v)` meets `surface` nearest `guess` (Newton on the signed
    /// distance along the ray); `None` when it does not converge within 5 tau.
    fn ray_on_surface(
        &self,
        u: f64,
        v: f64,
        surface: &Specialised,
        guess: &Point3<f64>,
    ) -> Option<Point3<f64>> {
        let (o, d) = self.ray(u, v)?;
        let x = surface.ray_hit(&o, &d, guess)?;
        ((x - guess).norm() < 5.0 * self.params.tau_m + 0.01).then_some(x)
    }

    /// A point of the crack midpoint on the inside region's surface.
    fn edgel_point(&self, e: &Edgel, surface: &Specialised) -> Option<Point3<f64>> {
        let pi = self.point(e.crack.inside)?;
        let (r0, c0) = self.corner_rc(e.crack.from);
        let (r1, c1) = self.corner_rc(e.crack.to);
        let u = 0.5 * (c0 + c1) as f64 - 0.5;
        let v = 0.5 * (r0 + r1) as f64 - 0.5;
        if let Some(x) = self.ray_on_surface(u, v, surface, &pi) {
            return Some(x);
        }
        let mid = match e.crack.outside.and_then(|j| self.point(j)) {
            Some(pj) if (pj - pi).norm() < 10.0 * self.params.tau_m => {
                Point3::from(0.5 * (pi.coords + pj.coords))
            }
            _ => pi,
        };
        surface.project(&mid).or(Some(mid))
    }

    /// The 3-D estimate of a lattice corner on `surface`.
    fn corner_point(
        &self,
        corner: usize,
        label: u32,
        surface: &Specialised,
    ) -> Option<Point3<f64>> {
        let (r, c) = self.corner_rc(corner);
        let mut acc = Vector3::zeros();
        let mut n = 0;
        for (dr, dc) in [(0usize, 0usize), (0, 1), (1, 0), (1, 1)] {
            if r + dr < 1 || c + dc < 1 {
                continue;
            }
            let (rr, cc) = (r + dr - 1, c + dc - 1);
            if rr >= self.h || cc >= self.w {
                continue;
            }
            let i = rr * self.w + cc;
            if self.label(i) == label {
                if let Some(p) = self.point(i) {
                    acc += p.coords;
                    n += 1;
                }
            }
        }
        if n == 0 {
            // Dropouts around the corner: any valid pixel within 5 pixels.
            'ring: for rad in 1..=5usize {
                for rr in r.saturating_sub(rad + 1)..(r + rad).min(self.h) {
                    for cc in c.saturating_sub(rad + 1)..(c + rad).min(self.w) {
                        if let Some(p) = self.point(rr * self.w + cc) {
                            acc += p.coords;
                            n += 1;
                        }
                    }
                }
                if n > 0 {
                    break 'ring;
                }
            }
        }
        if n == 0 {
            return self.fallback.and_then(|p| surface.project(&p).or(Some(p)));
        }
        let guess = Point3::from(acc / n as f64);
        self.ray_on_surface(c as f64 - 0.5, r as f64 - 0.5, surface, &guess)
            .or_else(|| surface.project(&guess))
            .or(Some(guess))
    }

    /// Labels of the (up to 4) pixels around a corner.
    /// How far a vertex may lie from its corner's point (metres): five pixel footprints
    /// (the largest 4-neighbour spacing of the region's points at the corner) plus `2 tau`,
    /// at most the old fixed `10 tau + 5 mm` (used when no spacing is measurable). A
    /// 3-surface or 2-surface intersection farther away belongs to another corner: taking
    /// it would make the loop's edges cross.
    fn vertex_reach(&self, corner: usize, label: u32) -> f64 {
        let cap = 10.0 * self.params.tau_m + 0.005;
        let (r, c) = self.corner_rc(corner);
        let mut spacing: Option<f64> = None;
        for (dr, dc) in [(0usize, 0usize), (0, 1), (1, 0), (1, 1)] {
            if r + dr < 1 || c + dc < 1 {
                continue;
            }
            let (rr, cc) = (r + dr - 1, c + dc - 1);
            if rr >= self.h || cc >= self.w {
                continue;
            }
            let i = rr * self.w + cc;
            if self.label(i) != label {
                continue;
            }
            let Some(p) = self.point(i) else { continue };
            let nbs = [
                (rr > 0).then(|| i - self.w),
                (rr + 1 < self.h).then(|| i + self.w),
                (cc > 0).then(|| i - 1),
                (cc + 1 < self.w).then(|| i + 1),
            ];
            for j in nbs.into_iter().flatten() {
                if self.label(j) == label {
                    if let Some(q) = self.point(j) {
                        let d = (q - p).norm();
                        spacing = Some(spacing.map_or(d, |s: f64| s.max(d)));
                    }
                }
            }
        }
        spacing.map_or(cap, |s| (5.0 * s + 2.0 * self.params.tau_m).min(cap))
    }

    fn corner_labels(&self, corner: usize) -> Vec<u32> {
        let (r, c) = self.corner_rc(corner);
        let mut ls = Vec::new();
        for (dr, dc) in [(0usize, 0usize), (0, 1), (1, 0), (1, 1)] {
            if r + dr < 1 || c + dc < 1 {
                continue;
            }
            let (rr, cc) = (r + dr - 1, c + dc - 1);
            if rr < self.h && cc < self.w {
                let l = self.label(rr * self.w + cc);
                if l != 0 && !ls.contains(&l) {
                    ls.push(l);
                }
            }
        }
        ls.sort_unstable();
        ls
    }

    /// The vertex at `corner` (created on first use), seen from region `label`.
    fn vertex_at(
        &mut self,
        corner: usize,
        label: u32,
        chain_labels: &[u32],
        adjacent: &HashMap<(usize, usize), bool>,
    ) -> usize {
        // Reuse a vertex of this corner that lies on our surface: across a depth
        // discontinuity the same image corner holds one vertex per side.
        let reuse_tol = 2.0 * self.params.adjacency_factor * self.params.tau_m;
        let own_sid = self.sid_of_label.get(&label).copied();
        if let Some(vs) = self.vertex_of_corner.get(&corner) {
            // Same layer: on our surface, or made by a surface 3-D adjacent to ours (they
            // meet along a crease there).
            let fits = |v: usize| {
                let vx = &self.vertices[v];
                let p = vx.position;
                let Some(o) = own_sid else { return true };
                !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
                    || self.surfaces[o].surface.distance(&p) <= reuse_tol
                    || vx
                        .surfaces
                        .iter()
                        .any(|&t| t == o || *adjacent.get(&(t.min(o), t.max(o))).unwrap_or(&false))
            };
            if let Some(&v) = vs.iter().find(|&&v| fits(v)) {
                return v;
            }
        }
        let mut labels = self.corner_labels(corner);
        for &l in chain_labels {
            if l != 0 && !labels.contains(&l) {
                labels.push(l);
            }
        }
        labels.sort_unstable();
        let sids: Vec<usize> = labels
            .iter()
            .filter_map(|l| self.sid_of_label.get(l).copied())
            .collect();
        let adj = |a: usize, b: usize| *adjacent.get(&(a.min(b), a.max(b))).unwrap_or(&false);
        let own = self.sid_of_label.get(&label).copied();
        let surf_own = own.map(|s| self.surfaces[s].surface.clone());
        let est = surf_own
            .as_ref()
            .and_then(|s| self.corner_point(corner, label, s));
        let mut position = est;
        let mut kind = VertexKind::Junction;
        let mut vs = own.map(|s| vec![s]).unwrap_or_default();
        let reach = self.vertex_reach(corner, label);
        if let (Some(g), Some(o)) = (est, own) {
            // Triple: three mutually adjacent surfaces including ours.
            let others: Vec<usize> = sids.iter().copied().filter(|&s| s != o).collect();
            let mut done = false;
            'outer: for i in 0..others.len() {
                for j in i + 1..others.len() {
                    let (p, q) = (others[i], others[j]);
                    if adj(o, p) && adj(o, q) && adj(p, q) {
                        let ss = [
                            &self.surfaces[o].surface,
                            &self.surfaces[p].surface,
                            &self.surfaces[q].surface,
                        ];
                        if let Some(x) = intersect_surfaces(&ss, &g) {
                            if (x - g).norm() < reach {
                                let mut key = [o, p, q];
                                key.sort_unstable();
                                // The same three surfaces meet once near here: reuse it.
                                if let Some(v) = self.vertices.iter().find(|v| {
                                    v.kind == VertexKind::Triple
                                        && v.surfaces == key
                                        && (v.position - x).norm() < 0.005
                                }) {
                                    let id = v.id;
                                    self.vertex_of_corner.entry(corner).or_default().push(id);
                                    return id;
                                }
                                position = Some(x);
                                kind = VertexKind::Triple;
                                vs = key.to_vec();
                                done = true;
                                break 'outer;
                            }
                        }
                    }
                }
            }
            if !done {
                for &p in &others {
                    if adj(o, p) {
                        let ss = [&self.surfaces[o].surface, &self.surfaces[p].surface];
                        if let Some(x) = intersect_surfaces(&ss, &g) {
                            if (x - g).norm() < reach {
                                position = Some(x);
                                vs = vec![o, p];
                                break;
                            }
                        }
                    }
                }
            }
        }
        let (r, c) = self.corner_rc(corner);
        let id = self.vertices.len();
        self.vertices.push(BrepVertex {
            id,
            position: position.unwrap_or_else(|| Point3::new(f64::NAN, f64::NAN, f64::NAN)),
            kind,
            surfaces: vs,
            curves: Vec::new(),
            corner: [r, c],
        });
        self.vertex_of_corner.entry(corner).or_default().push(id);
        id
    }

    fn process_loop(
        &mut self,
        label: u32,
        lp: Vec<Edgel>,
        adjacent: &HashMap<(usize, usize), bool>,
    ) {
        let Some(&sid) = self.sid_of_label.get(&label) else {
            return;
        };
        if lp.is_empty() {
            return;
        }
        let outer = self.loop_area(&lp) < 0.0;
        self.fallback = lp.iter().find_map(|e| self.point(e.crack.inside));
        let surface = self.surfaces[sid].surface.clone();
        // Holes in planes.
        if !outer && matches!(surface, Specialised::Plane { .. }) {
            if let Some(seg) = self.try_hole(sid, &surface, &lp) {
                self.push_loop(sid, outer, vec![seg], &lp);
                return;
            }
        }
        // Chains: rotate to start at a label change.
        let n = lp.len();
        let start = (0..n)
            .find(|&k| lp[k].out_label != lp[(k + n - 1) % n].out_label)
            .unwrap_or(0);
        let rotated: Vec<Edgel> = (0..n).map(|k| lp[(start + k) % n]).collect();
        let mut chains: Vec<Chain> = Vec::new();
        for e in rotated {
            match chains.last_mut() {
                Some(ch) if ch.out_label == e.out_label => {
                    ch.end_corner = e.crack.to;
                    ch.edgels.push(e);
                }
                _ => chains.push(Chain {
                    out_label: e.out_label,
                    start_corner: e.crack.from,
                    end_corner: e.crack.to,
                    edgels: vec![e],
                    adjacent: false,
                }),
            }
        }
        merge_short_chains(&mut chains, self.params.min_chain_edgels);
        for ch in &mut chains {
            let k = ch.edgels.iter().filter(|e| e.adjacent).count();
            let other = self.sid_of_label.get(&ch.out_label).copied();
            let pair_ok = other
                .map(|o| *adjacent.get(&(sid.min(o), sid.max(o))).unwrap_or(&false))
                .unwrap_or(false);
            ch.adjacent =
                pair_ok && k as f64 >= self.params.min_adjacent_fraction * ch.edgels.len() as f64;
        }
        let mut segments = Vec::with_capacity(chains.len());
        let nc = chains.len();
        // Corners where this loop reuses a shared intersection curve take that curve's
        // vertex, so the neighbouring chains connect to it.
        let mut forced: HashMap<usize, usize> = HashMap::new();
        for ch in chains.iter().filter(|c| c.adjacent) {
            let e = ch.edgels[ch.edgels.len() / 2].crack;
            let j = e.outside.unwrap_or(usize::MAX);
            if let Some(&(cid, sc, ec)) = self.crack_curve.get(&(e.inside.min(j), e.inside.max(j)))
            {
                if sc == ch.end_corner && ec == ch.start_corner {
                    if let Some(c) = self.curves.get(cid) {
                        forced.insert(ch.start_corner, c.end_vertex);
                        forced.insert(ch.end_corner, c.start_vertex);
                    }
                }
            }
        }
        for (k, ch) in chains.iter().enumerate() {
            let prev = chains[(k + nc - 1) % nc].out_label;
            let next = chains[(k + 1) % nc].out_label;
            let v0 = match forced.get(&ch.start_corner) {
                Some(&v) => v,
                None => self.vertex_at(ch.start_corner, label, &[prev, ch.out_label], adjacent),
            };
            let v1 = match forced.get(&ch.end_corner) {
                Some(&v) => v,
                None => self.vertex_at(ch.end_corner, label, &[ch.out_label, next], adjacent),
            };
            let other = self.sid_of_label.get(&ch.out_label).copied();
            // Shared intersection curve created by the other region?
            if ch.adjacent {
                let key = {
                    let e = ch.edgels[ch.edgels.len() / 2].crack;
                    let j = e.outside.unwrap_or(usize::MAX);
                    (e.inside.min(j), e.inside.max(j))
                };
                if let Some(&(cid, sc, ec)) = self.crack_curve.get(&key) {
                    if sc == ch.end_corner && ec == ch.start_corner {
                        segments.push(LoopSegment {
                            curve: cid,
                            forward: false,
                        });
                        continue;
                    }
                }
            }
            let cid = self.curves.len();
            let curve = if let (true, Some(o)) = (ch.adjacent, other) {
                self.intersection_curve(cid, sid, o, ch, v0, v1)
            } else {
                None
            };
            let curve = match curve {
                Some(c) => {
                    for e in &ch.edgels {
                        let j = e.crack.outside.unwrap_or(usize::MAX);
                        self.crack_curve.insert(
                            (e.crack.inside.min(j), e.crack.inside.max(j)),
                            (cid, ch.start_corner, ch.end_corner),
                        );
                    }
                    c
                }
                None => self.occluding_curve(cid, sid, &surface, ch, v0, v1),
            };
            for v in [v0, v1] {
                if !self.vertices[v].curves.contains(&cid) {
                    self.vertices[v].curves.push(cid);
                }
            }
            self.curves.push(curve);
            segments.push(LoopSegment {
                curve: cid,
                forward: true,
            });
        }
        self.push_loop(sid, outer, segments, &lp);
    }

    /// Records a loop with its enclosed lattice area and corners.
    fn push_loop(&mut self, sid: usize, outer: bool, segments: Vec<LoopSegment>, lp: &[Edgel]) {
        let area_px = self.loop_area(lp).abs();
        let corners = lp
            .iter()
            .map(|e| {
                let (r, c) = self.corner_rc(e.crack.from);
                (c as f64, r as f64)
            })
            .collect();
        self.loops.push(BrepLoop {
            surface: sid,
            outer,
            segments,
            area_px,
            parent: None,
        });
        self.loop_corners.push(corners);
    }

    /// Sets [`BrepLoop::parent`] of every inner loop: the smallest outer loop of the same
    /// surface containing [`Self::loop_probe`] (even-odd test on the lattice polygon).
    fn assign_parents(&mut self) {
        let n = self.loops.len();
        for i in 0..n {
            if self.loops[i].outer {
                continue;
            }
            let Some(probe) = self.loop_probe(i) else {
                continue;
            };
            let mut best: Option<(usize, f64)> = None;
            for j in 0..n {
                let lj = &self.loops[j];
                if !lj.outer || lj.surface != self.loops[i].surface {
                    continue;
                }
                if best.is_some_and(|(_, a)| a <= lj.area_px) {
                    continue;
                }
                if point_in_polygon(probe, &self.loop_corners[j]) {
                    best = Some((j, lj.area_px));
                }
            }
            self.loops[i].parent = best.map(|(j, _)| j);
        }
    }

    /// A point a quarter pixel beside the midpoint of loop `i`'s first crack: off every
    /// lattice line, and on either side inside every outer loop that encloses loop `i` (a
    /// crack belongs to one loop only, so it is on no other loop).
    fn loop_probe(&self, i: usize) -> Option<(f64, f64)> {
        let c = self.loop_corners.get(i)?;
        let (a, b) = (*c.first()?, *c.get(1).or(c.first())?);
        let (mx, my) = (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1));
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        Some((mx - 0.25 * dy, my + 0.25 * dx))
    }

    fn intersection_curve(
        &self,
        id: usize,
        a: usize,
        b: usize,
        ch: &Chain,
        v0: usize,
        v1: usize,
    ) -> Option<BrepCurve> {
        let sa = &self.surfaces[a].surface;
        let sb = &self.surfaces[b].surface;
        let p0 = self.vertices[v0].position;
        let p1 = self.vertices[v1].position;
        if !(finite(&p0) && finite(&p1)) {
            return None;
        }
        let surfaces = vec![a.min(b), a.max(b)];
        if let (Specialised::Plane { .. }, Specialised::Plane { .. }) = (sa, sb) {
            return Some(BrepCurve {
                id,
                kind: if v0 == v1 {
                    CurveKind::Polyline
                } else {
                    CurveKind::Line
                },
                surfaces,
                start_vertex: v0,
                end_vertex: v1,
                circle: None,
                points: vec![p0, p1],
                edgels: ch.edgels.len(),
            });
        }
        let mut pts = vec![p0];
        let step = self.params.intersection_step;
        for (k, e) in ch.edgels.iter().enumerate() {
            if k % step != step / 2 {
                continue;
            }
            let Some(pi) = self.point(e.crack.inside) else {
                continue;
            };
            let guess = match e.crack.outside.and_then(|j| self.point(j)) {
                Some(pj) => Point3::from(0.5 * (pi.coords + pj.coords)),
                None => pi,
            };
            if let Some(x) = intersect_surfaces(&[sa, sb], &guess) {
                if (x - guess).norm() < 5.0 * self.params.tau_m + 2e-3 {
                    pts.push(x);
                }
            }
        }
        pts.push(p1);
        let (kind, circle) = classify_polyline(&pts, self.params.tau_m);
        Some(BrepCurve {
            id,
            kind,
            surfaces,
            start_vertex: v0,
            end_vertex: v1,
            circle,
            points: pts,
            edgels: ch.edgels.len(),
        })
    }

    fn occluding_curve(
        &self,
        id: usize,
        sid: usize,
        surface: &Specialised,
        ch: &Chain,
        v0: usize,
        v1: usize,
    ) -> BrepCurve {
        let mut raw: Vec<Point3<f64>> = ch
            .edgels
            .iter()
            .filter_map(|e| self.edgel_point(e, surface))
            .collect();
        let p0 = self.vertices[v0].position;
        let p1 = self.vertices[v1].position;
        if finite(&p0) {
            raw.insert(0, p0);
        }
        if finite(&p1) {
            raw.push(p1);
        }
        let tol = self.params.poly_tol();
        let mut circle = None;
        let mut kind = CurveKind::Polyline;
        let mut points = raw.clone();
        if raw.len() >= 16 {
            if let Some(c) = fit_circle_3d(&raw) {
                if c.rms_m <= 0.5 * tol && c.radius < 1.0 {
                    circle = Some(c);
                    kind = CurveKind::Circle;
                }
            }
        }
        if kind != CurveKind::Circle {
            points = split_and_merge(&raw, tol);
            if points.len() == 2 && v0 != v1 {
                kind = CurveKind::Line;
            }
        }
        BrepCurve {
            id,
            kind,
            surfaces: vec![sid],
            start_vertex: v0,
            end_vertex: v1,
            circle,
            points,
            edgels: ch.edgels.len(),
        }
    }

    /// The seed's six hole steps on an inner loop of a planar region.
    fn try_hole(&mut self, sid: usize, surface: &Specialised, lp: &[Edgel]) -> Option<LoopSegment> {
        let inner: Vec<Point3<f64>> = lp
            .iter()
            .filter_map(|e| self.point(e.crack.inside))
            .collect();
        let mut boundary: Vec<Point3<f64>> = Vec::with_capacity(lp.len());
        let mut rays: Vec<Vector3<f64>> = Vec::with_capacity(lp.len());
        let mut against: Vec<bool> = Vec::with_capacity(lp.len());
        for e in lp {
            if let Some(x) = self.edgel_point(e, surface) {
                let (r0, c0) = self.corner_rc(e.crack.from);
                let (r1, c1) = self.corner_rc(e.crack.to);
                let u = 0.5 * (c0 + c1) as f64 - 0.5;
                let v = 0.5 * (r0 + r1) as f64 - 0.5;
                boundary.push(x);
                rays.push(self.ray(u, v).map_or_else(Vector3::zeros, |(_, d)| d));
                // The wall as a curved surface of its own: the boundary is the decision
                // surface between the two (a plane fitted to a patch of the curved wall
                // is not a wall model: it wins the rim's first pixels back from the wall).
                against.push(
                    self.surf(e.out_label)
                        .is_some_and(|o| !matches!(o.surface, Specialised::Plane { .. })),
                );
            }
        }
        let fit = fit_hole_along_rays(&inner, &boundary, &rays, &against, self.params)?;
        // One closed circle curve with one vertex at the boundary point nearest its start.
        let vid = self.vertices.len();
        let n = fit.normal.into_inner();
        let start = boundary.first().copied().unwrap_or(fit.center);
        let radial = (start - fit.center) - n * (start - fit.center).dot(&n);
        let radial = if radial.norm() > 0.0 {
            radial.normalize()
        } else {
            perpendicular(&n)
        };
        let vpos = fit.center + radial * fit.radius;
        let (r, c) = self.corner_rc(lp[0].crack.from);
        let cid = self.curves.len();
        self.vertices.push(BrepVertex {
            id: vid,
            position: vpos,
            kind: VertexKind::Junction,
            surfaces: vec![sid],
            curves: vec![cid],
            corner: [r, c],
        });
        // Points: the circle sampled every 5 degrees, counter-clockwise about the normal.
        let e2 = n.cross(&radial);
        let points: Vec<Point3<f64>> = (0..=72)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 72.0;
                fit.center + (radial * t.cos() + e2 * t.sin()) * fit.radius
            })
            .collect();
        self.curves.push(BrepCurve {
            id: cid,
            kind: CurveKind::Circle,
            surfaces: vec![sid],
            start_vertex: vid,
            end_vertex: vid,
            circle: Some(CircleFit {
                center: fit.center,
                normal: fit.normal,
                radius: fit.radius,
                rms_m: fit.fit_rms_m,
            }),
            points,
            edgels: lp.len(),
        });
        self.holes.push(Hole {
            surface: sid,
            curve: cid,
            center: fit.center,
            normal: fit.normal,
            radius: fit.radius,
            fit_rms_m: fit.fit_rms_m,
            plane_rms_m: fit.plane_rms_m,
            runs_z: fit.runs_z,
            points: fit.points,
        });
        Some(LoopSegment {
            curve: cid,
            forward: true,
        })
    }
}

/// Even-odd point-in-polygon test (`(x, y)` vertices, closed implicitly).
fn point_in_polygon(p: (f64, f64), poly: &[(f64, f64)]) -> bool {
    let n = poly.len();
    let mut inside = false;
    for k in 0..n {
        let (a, b) = (poly[k], poly[(k + 1) % n]);
        if (a.1 > p.1) != (b.1 > p.1) {
            let x = a.0 + (p.1 - a.1) / (b.1 - a.1) * (b.0 - a.0);
            if p.0 < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Merges a chain shorter than `min` whose neighbours (cyclically) have the same outside
/// label into one chain with them.
fn merge_short_chains(chains: &mut Vec<Chain>, min: usize) {
    let mut k = 0;
    while chains.len() >= 3 && k < chains.len() {
        let n = chains.len();
        let (p, q) = ((k + n - 1) % n, (k + 1) % n);
        if chains[k].edgels.len() < min && chains[p].out_label == chains[q].out_label && p != q {
            // Append k and q to p (p precedes k precedes q in loop order).
            let mid = chains[k].clone();
            let nxt = chains[q].clone();
            let prev = &mut chains[p];
            prev.edgels.extend(mid.edgels);
            prev.edgels.extend(nxt.edgels);
            prev.end_corner = nxt.end_corner;
            // Remove k and q (higher index first).
            let (a, b) = if k > q { (k, q) } else { (q, k) };
            chains.remove(a);
            chains.remove(b);
            k = 0;
            continue;
        }
        k += 1;
    }
    // A loop that became one chain with its own start: fine (closed chain).
}

/// Gap filling (module docs, step 2).
/// The label on both sides of a dropout run through `(r, c)` along its row or its column:
/// the nearest labelled pixels within [`DROPOUT_BRIDGE_PX`] on either side, with only
/// dropouts between them, carry the same label. A steep face at grazing incidence loses
/// 30-40 % of its pixels in a random pattern (ABW-like dropouts), where the 6-of-8 rule
/// rarely holds and every dropout would become an inner loop of the B-rep (1,608 curves
/// for one cone seen along its axis); a run between two pixels of one surface is inside
/// it, and a silhouette never has the same label on its far side.
fn bridged_label(
    labels: &[u32],
    image: &RangeImage,
    w: usize,
    h: usize,
    r: usize,
    c: usize,
) -> Option<u32> {
    let side = |dr: isize, dc: isize| -> Option<u32> {
        let (mut rr, mut cc) = (r as isize, c as isize);
        for _ in 0..DROPOUT_BRIDGE_PX {
            rr += dr;
            cc += dc;
            if rr < 0 || cc < 0 || rr as usize >= h || cc as usize >= w {
                return None;
            }
            let j = rr as usize * w + cc as usize;
            if labels[j] != 0 {
                return Some(labels[j]);
            }
            if image.valid[j] {
                return None;
            }
        }
        None
    };
    for (dr, dc) in [(0, 1), (1, 0)] {
        if let (Some(a), Some(b)) = (side(dr, dc), side(-dr, -dc)) {
            if a == b {
                return Some(a);
            }
        }
    }
    None
}

/// Longest reach of [`bridged_label`] on each side (pixels; the segmenter bridges runs of
/// 3, `SegmentParams::max_gap_px`).
const DROPOUT_BRIDGE_PX: usize = 3;

fn fill_gaps(
    image: &RangeImage,
    part: &Partition,
    surfaces: &[BrepSurface],
    sid_of_label: &HashMap<u32, usize>,
    params: &BrepParams,
) -> Vec<u32> {
    let (w, h) = (part.width, part.height);
    let mut labels = part.labels.clone();
    let tol = params.adjacency_factor * params.tau_m;
    for _ in 0..params.fill_passes {
        let mut changes = Vec::new();
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                if labels[i] != 0 {
                    continue;
                }
                if !image.valid[i] {
                    // A dropout: the most frequent label when at least 6 of the 8
                    // neighbours are labelled (never true just outside a silhouette).
                    let mut count: Vec<(u32, usize)> = Vec::new();
                    let mut labelled = 0;
                    for dr in -1isize..=1 {
                        for dc in -1isize..=1 {
                            let (rr, cc) = (r as isize + dr, c as isize + dc);
                            if (dr, dc) == (0, 0)
                                || rr < 0
                                || cc < 0
                                || rr as usize >= h
                                || cc as usize >= w
                            {
                                continue;
                            }
                            let l = labels[rr as usize * w + cc as usize];
                            if l != 0 {
                                labelled += 1;
                                match count.iter_mut().find(|(x, _)| *x == l) {
                                    Some(e) => e.1 += 1,
                                    None => count.push((l, 1)),
                                }
                            }
                        }
                    }
                    if labelled >= 6 {
                        if let Some(&(l, _)) = count.iter().max_by_key(|(l, n)| (*n, u32::MAX - l))
                        {
                            changes.push((i, l));
                        }
                    } else if let Some(l) = bridged_label(&labels, image, w, h, r, c) {
                        changes.push((i, l));
                    }
                    continue;
                }
                let p = image.points[i];
                let mut best: Option<(f64, u32)> = None;
                for dr in -1isize..=1 {
                    for dc in -1isize..=1 {
                        let (rr, cc) = (r as isize + dr, c as isize + dc);
                        if rr < 0 || cc < 0 || rr as usize >= h || cc as usize >= w {
                            continue;
                        }
                        let l = labels[rr as usize * w + cc as usize];
                        if l == 0 {
                            continue;
                        }
                        let Some(&sid) = sid_of_label.get(&l) else {
                            continue;
                        };
                        let d = surfaces[sid].surface.distance(&p);
                        if d <= tol && best.is_none_or(|(bd, _)| d < bd) {
                            best = Some((d, l));
                        }
                    }
                }
                if let Some((_, l)) = best {
                    changes.push((i, l));
                }
            }
        }
        if changes.is_empty() {
            break;
        }
        for (i, l) in changes {
            labels[i] = l;
        }
    }
    labels
}

fn finite(p: &Point3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

fn perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    n.cross(&a).normalize()
}

/// The point nearest `guess` on the intersection of two or three surfaces (Newton / Gauss-
/// Newton on the signed distances: `x <- x - J^T (J J^T)^-1 F`); `None` when it does not
/// converge (parallel surfaces).
pub fn intersect_surfaces(surfaces: &[&Specialised], guess: &Point3<f64>) -> Option<Point3<f64>> {
    let m = surfaces.len();
    if !(1..=3).contains(&m) {
        return None;
    }
    let mut x = *guess;
    for _ in 0..30 {
        let mut f = [0.0; 3];
        let mut jr = [Vector3::zeros(); 3];
        for k in 0..m {
            f[k] = surfaces[k].signed_distance(&x);
            jr[k] = surfaces[k].normal_at(&x)?;
        }
        let fmax = f[..m].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if !fmax.is_finite() {
            return None;
        }
        if fmax < 1e-11 {
            return Some(x);
        }
        // J J^T (m x m).
        let mut g = Matrix3::identity();
        for i in 0..m {
            for j in 0..m {
                g[(i, j)] = jr[i].dot(&jr[j]);
            }
        }
        let sub = g.view((0, 0), (m, m)).into_owned();
        let y = match m {
            1 => nalgebra::DVector::from_vec(vec![f[0] / sub[(0, 0)]]),
            _ => {
                let det = sub.determinant();
                if det.abs() < 1e-8 {
                    return None;
                }
                sub.lu()
                    .solve(&nalgebra::DVector::from_row_slice(&f[..m]))?
            }
        };
        let mut dx = Vector3::zeros();
        for k in 0..m {
            dx += jr[k] * y[k];
        }
        x -= dx;
    }
    let ok = surfaces.iter().all(|s| s.distance(&x) < 1e-8);
    ok.then_some(x)
}

/// Line or circle when one fits the polyline within `tol`, else a polyline.
fn classify_polyline(pts: &[Point3<f64>], tol: f64) -> (CurveKind, Option<CircleFit>) {
    if pts.len() < 2 {
        return (CurveKind::Polyline, None);
    }
    let (a, b) = (pts[0], pts[pts.len() - 1]);
    let d = b - a;
    let len = d.norm();
    if len > 0.0 {
        let u = d / len;
        let dev = pts
            .iter()
            .map(|p| ((p - a) - u * (p - a).dot(&u)).norm())
            .fold(0.0f64, f64::max);
        if dev <= 0.5 * tol {
            return (CurveKind::Line, None);
        }
    }
    if pts.len() >= 6 {
        if let Some(c) = fit_circle_3d(pts) {
            if c.rms_m <= 0.5 * tol {
                return (CurveKind::Circle, Some(c));
            }
        }
    }
    (CurveKind::Polyline, None)
}

/// Douglas-Peucker split, then a merge pass that drops vertices whose removal keeps every
/// point within `tol`. First and last point kept.
fn split_and_merge(pts: &[Point3<f64>], tol: f64) -> Vec<Point3<f64>> {
    if pts.len() <= 2 {
        return pts.to_vec();
    }
    let seg_dist = |p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>| {
        let d = b - a;
        let l2 = d.norm_squared();
        if l2 == 0.0 {
            return (p - a).norm();
        }
        let t = ((p - a).dot(&d) / l2).clamp(0.0, 1.0);
        (p - (a + d * t)).norm()
    };
    let mut keep = vec![false; pts.len()];
    keep[0] = true;
    keep[pts.len() - 1] = true;
    // A closed chain: split at the point farthest from the start first.
    let last = pts.len() - 1;
    if (pts[0] - pts[last]).norm() < tol {
        let far = (1..last)
            .max_by(|&i, &j| {
                (pts[i] - pts[0])
                    .norm()
                    .total_cmp(&(pts[j] - pts[0]).norm())
            })
            .unwrap_or(1);
        keep[far] = true;
    }
    let mut stack = Vec::new();
    let idx: Vec<usize> = (0..pts.len()).filter(|&i| keep[i]).collect();
    for w in idx.windows(2) {
        stack.push((w[0], w[1]));
    }
    while let Some((i, j)) = stack.pop() {
        if j <= i + 1 {
            continue;
        }
        let (mut best, mut bd) = (i, 0.0);
        for k in i + 1..j {
            let d = seg_dist(&pts[k], &pts[i], &pts[j]);
            if d > bd {
                bd = d;
                best = k;
            }
        }
        if bd > tol {
            keep[best] = true;
            stack.push((i, best));
            stack.push((best, j));
        }
    }
    // Merge pass.
    let mut idx: Vec<usize> = (0..pts.len()).filter(|&i| keep[i]).collect();
    let mut k = 1;
    while k + 1 < idx.len() {
        let (i, j) = (idx[k - 1], idx[k + 1]);
        if (i + 1..j).all(|m| seg_dist(&pts[m], &pts[i], &pts[j]) <= tol) && idx.len() > 3 {
            idx.remove(k);
        } else {
            k += 1;
        }
    }
    idx.into_iter().map(|i| pts[i]).collect()
}

/// Plane fit: centroid, unit normal (smallest covariance eigenvector), RMS residual.
fn fit_plane_points(pts: &[Point3<f64>]) -> Option<(Point3<f64>, Vector3<f64>, f64)> {
    if pts.len() < 3 {
        return None;
    }
    let g: Vector3<f64> = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in pts {
        let d = p.coords - g;
        cov += d * d.transpose();
    }
    let e = cov.symmetric_eigen();
    let k = (0..3).min_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]))?;
    let n = e.eigenvectors.column(k).into_owned();
    if !(n.norm() > 0.5) {
        return None;
    }
    let rms = (pts
        .iter()
        .map(|p| (p.coords - g).dot(&n).powi(2))
        .sum::<f64>()
        / pts.len() as f64)
        .sqrt();
    Some((Point3::from(g), n, rms))
}

/// Circle in 2-D: Kasa algebraic fit, then Gauss-Newton on `|x - c| - r`.
fn fit_circle_2d(xy: &[Vector2<f64>]) -> Option<(Vector2<f64>, f64)> {
    if xy.len() < 3 {
        return None;
    }
    // Kasa: x^2 + y^2 + D x + E y + F = 0 by least squares (centred for conditioning).
    let m: Vector2<f64> = xy.iter().sum::<Vector2<f64>>() / xy.len() as f64;
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for p in xy {
        let q = p - m;
        let row = Vector3::new(q.x, q.y, 1.0);
        ata += row * row.transpose();
        atb += row * (-(q.x * q.x + q.y * q.y));
    }
    let sol = ata.cholesky()?.solve(&atb);
    let mut c = Vector2::new(-sol.x / 2.0, -sol.y / 2.0);
    let r2 = c.norm_squared() - sol.z;
    if !(r2 > 0.0) {
        return None;
    }
    let mut r = r2.sqrt();
    for _ in 0..20 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for p in xy {
            let d = (p - m) - c;
            let dn = d.norm();
            if dn == 0.0 {
                continue;
            }
            let res = dn - r;
            let j = Vector3::new(-d.x / dn, -d.y / dn, -1.0);
            jtj += j * j.transpose();
            jtr += j * res;
        }
        let step = jtj.cholesky()?.solve(&jtr);
        c -= Vector2::new(step.x, step.y);
        r -= step.z;
        if step.norm() < 1e-13 {
            break;
        }
    }
    (r > 0.0 && r.is_finite()).then_some((c + m, r))
}

/// Fits a circle to 3-D points: plane fit, projection, 2-D circle fit.
pub fn fit_circle_3d(pts: &[Point3<f64>]) -> Option<CircleFit> {
    let (g, n, _) = fit_plane_points(pts)?;
    let e1 = perpendicular(&n);
    let e2 = n.cross(&e1);
    let xy: Vec<Vector2<f64>> = pts
        .iter()
        .map(|p| Vector2::new((p - g).dot(&e1), (p - g).dot(&e2)))
        .collect();
    let (c, r) = fit_circle_2d(&xy)?;
    let rms =
        (xy.iter().map(|p| ((p - c).norm() - r).powi(2)).sum::<f64>() / xy.len() as f64).sqrt();
    Some(CircleFit {
        center: g + e1 * c.x + e2 * c.y,
        normal: Unit::new_normalize(n),
        radius: r,
        rms_m: rms,
    })
}

/// Result of [`fit_hole`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoleFit {
    /// Centre (metres).
    pub center: Point3<f64>,
    /// Plane normal.
    pub normal: UnitVector3<f64>,
    /// Radius (metres).
    pub radius: f64,
    /// RMS radial residual (metres).
    pub fit_rms_m: f64,
    /// RMS of the plane fit (metres).
    pub plane_rms_m: f64,
    /// Runs-test z score.
    pub runs_z: f64,
    /// Boundary points.
    pub points: usize,
}

/// The seed's six hole steps (module docs, step 8): `loop_pixels` are the 3-D points of the
/// loop's inside pixels (steps 1-2), `boundary` the ordered boundary points (crack
/// midpoints on the plane, steps 3-6). `None` when any test fails.
pub fn fit_hole(
    loop_pixels: &[Point3<f64>],
    boundary: &[Point3<f64>],
    params: &BrepParams,
) -> Option<HoleFit> {
    fit_hole_along_rays(loop_pixels, boundary, &[], &[], params)
}

/// Largest cosine between a rim point's outward radial direction and the in-plane part of
/// its viewing ray for the point to be used by [`fit_hole_along_rays`]: beyond it the hole's
/// wall is seen just past the rim (module docs, step 8).
pub const HOLE_WALL_FACING_MAX_COS: f64 = 0.25;

/// [`fit_hole`] knowing the unit viewing ray of each boundary point (`rays[i]` for
/// `boundary[i]`; empty or zero = unknown) and whether the pixel outside it belongs to a
/// curved surface of its own, i.e. the wall (`against_surface[i]`): when the rays cross the plane obliquely (more
/// than 5 degrees off its normal), the circle is refitted without the rim points where the
/// hole's wall faces the sensor (outward radial direction `e` with
/// `e . d_t > HOLE_WALL_FACING_MAX_COS`, `d_t` the ray's unit in-plane direction) and the
/// pixel outside is not such a surface. There the wall is seen continuing from the rim a
/// fraction of a millimetre below the plane; when it is too sparse (grazing) to be segmented
/// as its own curved surface (grazing, or a few dozen pixels fitted by a plane), its first
/// pixels are labelled as the plane, so the rim lies inside the true circle (the radius
/// comes out short and the centre moves toward the eye). Where the wall is a curved region
/// of its own the boundary is the segmentation's decision surface and kept;
/// on the rest of the rim the boundary is a jump and kept. The six steps' tests run on the
/// points used.
pub fn fit_hole_along_rays(
    loop_pixels: &[Point3<f64>],
    boundary: &[Point3<f64>],
    rays: &[Vector3<f64>],
    against_surface: &[bool],
    params: &BrepParams,
) -> Option<HoleFit> {
    if boundary.len() < params.hole_min_points.max(3) {
        return None;
    }
    // 1-2. Plane fit; abort when the residuals exceed tau.
    let (g, n, plane_rms) = fit_plane_points(loop_pixels)?;
    if plane_rms > params.tau_m {
        return None;
    }
    // 3. Into the plane.
    let e1 = perpendicular(&n);
    let e2 = n.cross(&e1);
    let xy: Vec<Vector2<f64>> = boundary
        .iter()
        .map(|p| Vector2::new((p - g).dot(&e1), (p - g).dot(&e2)))
        .collect();
    // 4. Circle fit, algebraic then geometric.
    let (mut c, mut r) = fit_circle_2d(&xy)?;
    // The arc where the wall faces away from the sensor (oblique views).
    let mut xy = xy;
    if rays.len() == boundary.len() && against_surface.len() == boundary.len() {
        let dt: Vec<Vector2<f64>> = rays
            .iter()
            .map(|d| Vector2::new(d.dot(&e1), d.dot(&e2)))
            .collect();
        let mean = dt.iter().sum::<Vector2<f64>>() / dt.len().max(1) as f64;
        if mean.norm() > 5f64.to_radians().sin() {
            let keep: Vec<Vector2<f64>> = xy
                .iter()
                .zip(&dt)
                .zip(against_surface)
                .filter(|((p, d), &against)| {
                    let (e, dn) = (*p - c, d.norm());
                    let en = e.norm();
                    against
                        || !(en > 0.0 && dn > 0.0)
                        || e.dot(d) / (en * dn) <= HOLE_WALL_FACING_MAX_COS
                })
                .map(|((p, _), _)| *p)
                .collect();
            if keep.len() >= (params.hole_min_points / 2).max(12) {
                if let Some((c2, r2)) = fit_circle_2d(&keep) {
                    (c, r) = (c2, r2);
                    xy = keep;
                }
            }
        }
    }
    // 5. Sample radii.
    let res: Vec<f64> = xy.iter().map(|p| (p - c).norm() - r).collect();
    let rms = (res.iter().map(|x| x * x).sum::<f64>() / res.len() as f64).sqrt();
    // 6. Radius test and runs test. A rim kept because the pixel beyond is a curved region
    // fails them when that region is a poor fit (a ~100 px wall segment fitted as a
    // general quadric or cone puts the decision surface off the circle): the circle is
    // then tried once more with that arc judged like any other rim (measured: 2 of 15
    // holes of the plate tilted 50 degrees came back this way, runs z -4.2, rms 0.57 mm).
    let z = runs_z(&res);
    let radius_ok = r >= params.hole_min_radius_m && r <= params.hole_max_radius_m;
    if !radius_ok || rms > params.hole_rms() || z < params.hole_min_runs_z {
        if against_surface.iter().any(|&a| a) {
            let none = vec![false; against_surface.len()];
            return fit_hole_along_rays(loop_pixels, boundary, rays, &none, params);
        }
        return None;
    }
    Some(HoleFit {
        center: g + e1 * c.x + e2 * c.y,
        normal: Unit::new_normalize(n),
        radius: r,
        fit_rms_m: rms,
        plane_rms_m: plane_rms,
        runs_z: z,
        points: xy.len(),
    })
}

/// Wald-Wolfowitz runs test z score on the signs of `res` (0 when one sign is absent).
fn runs_z(res: &[f64]) -> f64 {
    let signs: Vec<bool> = res
        .iter()
        .filter(|x| **x != 0.0)
        .map(|x| *x > 0.0)
        .collect();
    let np = signs.iter().filter(|s| **s).count() as f64;
    let nm = signs.len() as f64 - np;
    if np == 0.0 || nm == 0.0 {
        return if signs.len() > 10 { -10.0 } else { 0.0 };
    }
    let runs = 1 + signs.windows(2).filter(|w| w[0] != w[1]).count();
    let n = np + nm;
    let mu = 2.0 * np * nm / n + 1.0;
    let var = (mu - 1.0) * (mu - 2.0) / (n - 1.0);
    if !(var > 0.0) {
        return 0.0;
    }
    (runs as f64 - mu) / var.sqrt()
}
