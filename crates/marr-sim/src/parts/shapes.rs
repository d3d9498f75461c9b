//! Parameter structs and builders of the built-in parts.

use super::builder::Builder;
use super::surface::SurfaceKind;
use super::{Part, Resolution};
use crate::analytic::SimError;
use marr_geom::{Point3, UnitVector3, Vector3};
use serde::{Deserialize, Serialize};

fn invalid(name: &'static str, reason: impl Into<String>) -> SimError {
    SimError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

/// Finite and strictly positive, or an error naming the parameter.
fn positive(name: &'static str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(name, format!("must be finite and > 0, got {v}")))
    }
}

fn finish(b: Builder, name: &str, genus: u32) -> Part {
    let (mesh, surfaces) = b.finish();
    Part {
        name: name.to_string(),
        mesh,
        surfaces,
        metres_per_unit: 1.0,
        genus,
    }
}

fn ez() -> Vector3<f64> {
    Vector3::z()
}

/// A plate face of the L-bracket: name, a point, outward normal, profile edge, holes.
type PlateFace<'a> = (&'a str, Point3<f64>, Vector3<f64>, usize, &'a [&'a [u32]]);

/// A circular hole (or a circle) in a face: centre in the face's 2D coordinates and radius
/// (metres). Which coordinates depends on the part (see its parameter struct).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hole {
    /// Centre in the face's coordinates (metres).
    pub center: [f64; 2],
    /// Radius (metres).
    pub radius: f64,
}

/// Checks that circular holes lie strictly inside the rectangle `[u0, u1] x [v0, v1]` and do
/// not touch one another.
fn check_holes(
    name: &'static str,
    holes: &[Hole],
    u: [f64; 2],
    v: [f64; 2],
) -> Result<(), SimError> {
    for (i, h) in holes.iter().enumerate() {
        positive(name, h.radius)?;
        let [cu, cv] = h.center;
        if !(cu.is_finite() && cv.is_finite()) {
            return Err(invalid(name, format!("hole {i}: centre must be finite")));
        }
        if !(cu - h.radius > u[0]
            && cu + h.radius < u[1]
            && cv - h.radius > v[0]
            && cv + h.radius < v[1])
        {
            return Err(invalid(
                name,
                format!(
                    "hole {i} (centre {cu}, {cv}, radius {}) must lie strictly inside [{}, {}] x [{}, {}]",
                    h.radius, u[0], u[1], v[0], v[1]
                ),
            ));
        }
        for (j, g) in holes.iter().enumerate().take(i) {
            let d = ((cu - g.center[0]).powi(2) + (cv - g.center[1]).powi(2)).sqrt();
            if d <= h.radius + g.radius {
                return Err(invalid(name, format!("holes {j} and {i} overlap or touch")));
            }
        }
    }
    Ok(())
}

/// The 8 corners of the box `[-hx, hx] x [-hy, hy] x [0, c]`: bottom 0..4 counter-clockwise
/// from (-hx, -hy) seen from above, top 4..8 above them.
fn box_corners(b: &mut Builder, hx: f64, hy: f64, c: f64) -> [u32; 8] {
    let xy = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)];
    let mut out = [0; 8];
    for (k, &(x, y)) in xy.iter().enumerate() {
        out[k] = b.vertex(Point3::new(x, y, 0.0));
        out[k + 4] = b.vertex(Point3::new(x, y, c));
    }
    out
}

/// The four side faces of a box with corners from [`box_corners`].
fn box_sides(b: &mut Builder, v: &[u32; 8], hx: f64, hy: f64) -> Result<(), SimError> {
    let sides = [
        (
            "side -y",
            Point3::new(0.0, -hy, 0.0),
            -Vector3::y(),
            [0, 1, 5, 4],
        ),
        (
            "side +x",
            Point3::new(hx, 0.0, 0.0),
            Vector3::x(),
            [1, 2, 6, 5],
        ),
        (
            "side +y",
            Point3::new(0.0, hy, 0.0),
            Vector3::y(),
            [2, 3, 7, 6],
        ),
        (
            "side -x",
            Point3::new(-hx, 0.0, 0.0),
            -Vector3::x(),
            [3, 0, 4, 7],
        ),
    ];
    for (name, p, n, idx) in sides {
        let l = b.plane(name, p, n);
        b.planar_face(l, &idx.map(|i| v[i]), &[])?;
    }
    Ok(())
}

/// A rectangular block `length x width x height` (x, y, z), centred on the z axis, resting
/// on z = 0. Six planar surfaces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockParams {
    /// Extent along x (metres). Default 0.10.
    pub length: f64,
    /// Extent along y (metres). Default 0.06.
    pub width: f64,
    /// Extent along z (metres). Default 0.04.
    pub height: f64,
    /// Tessellation (unused by a box; kept for uniformity).
    pub resolution: Resolution,
}

impl Default for BlockParams {
    fn default() -> Self {
        Self {
            length: 0.10,
            width: 0.06,
            height: 0.04,
            resolution: Resolution::default(),
        }
    }
}

impl BlockParams {
    /// Checks every length is finite and positive.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad length.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("length", self.length)?;
        positive("width", self.width)?;
        positive("height", self.height)?;
        self.resolution.validate()
    }

    /// Builds the block.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        BlockHolesParams {
            length: self.length,
            width: self.width,
            height: self.height,
            holes: Vec::new(),
            resolution: self.resolution,
        }
        .build()
        .map(|mut p| {
            p.name = "block".into();
            p
        })
    }
}

/// A block (as [`BlockParams`]) with cylindrical through-holes drilled along z from the top
/// face to the bottom face; hole centres are `(x, y)` offsets from the block's centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockHolesParams {
    /// Extent along x (metres). Default 0.10.
    pub length: f64,
    /// Extent along y (metres). Default 0.06.
    pub width: f64,
    /// Extent along z (metres). Default 0.03.
    pub height: f64,
    /// The holes; default two of radius 8 mm at x = -25 mm and +25 mm.
    pub holes: Vec<Hole>,
    /// Tessellation of the hole walls.
    pub resolution: Resolution,
}

impl Default for BlockHolesParams {
    fn default() -> Self {
        Self {
            length: 0.10,
            width: 0.06,
            height: 0.03,
            holes: vec![
                Hole {
                    center: [-0.025, 0.0],
                    radius: 0.008,
                },
                Hole {
                    center: [0.025, 0.0],
                    radius: 0.008,
                },
            ],
            resolution: Resolution::default(),
        }
    }
}

impl BlockHolesParams {
    /// Checks the lengths and that every hole lies strictly inside the top face without
    /// touching another.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("length", self.length)?;
        positive("width", self.width)?;
        positive("height", self.height)?;
        let (hx, hy) = (self.length / 2.0, self.width / 2.0);
        check_holes("holes", &self.holes, [-hx, hx], [-hy, hy])?;
        self.resolution.validate()
    }

    /// Builds the block: labels 1 bottom, 2 top, 3-6 sides, then one cylinder per hole.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        let (hx, hy, c) = (self.length / 2.0, self.width / 2.0, self.height);
        let mut b = Builder::default();
        let v = box_corners(&mut b, hx, hy, c);
        let bottom = b.plane("bottom", Point3::origin(), -ez());
        let top = b.plane("top", Point3::new(0.0, 0.0, c), ez());
        let mut low = Vec::new();
        let mut high = Vec::new();
        for h in &self.holes {
            let n = self.resolution.segments(h.radius);
            let center = Point3::new(h.center[0], h.center[1], 0.0);
            let lo = b.circle_loop(center, Vector3::x(), Vector3::y(), h.radius, n);
            let hi = b.circle_loop(center + ez() * c, Vector3::x(), Vector3::y(), h.radius, n);
            low.push(lo);
            high.push(hi);
        }
        let lows: Vec<&[u32]> = low.iter().map(Vec::as_slice).collect();
        let highs: Vec<&[u32]> = high.iter().map(Vec::as_slice).collect();
        b.planar_face(bottom, &[v[0], v[1], v[2], v[3]], &lows)?;
        b.planar_face(top, &[v[4], v[5], v[6], v[7]], &highs)?;
        box_sides(&mut b, &v, hx, hy)?;
        for (i, h) in self.holes.iter().enumerate() {
            let l = b.surface(
                format!("hole {}", i + 1),
                SurfaceKind::Cylinder {
                    axis_point: Point3::new(h.center[0], h.center[1], 0.0),
                    axis: UnitVector3::new_unchecked(ez()),
                    radius: h.radius,
                },
                false,
            );
            b.strip(&low[i], &high[i], l);
        }
        Ok(finish(b, "block-holes", self.holes.len() as u32))
    }
}

/// The shape of a pocket milled into the top face of a block.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum PocketShape {
    /// A rectangular pocket with vertical planar walls.
    Rectangular {
        /// Extent along x (metres).
        length: f64,
        /// Extent along y (metres).
        width: f64,
    },
    /// A flat-bottomed circular pocket (blind hole) with a cylindrical wall.
    Circular {
        /// Radius (metres).
        radius: f64,
    },
}

/// A block (as [`BlockParams`]) with a pocket of flat floor milled into its top face.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockPocketParams {
    /// Extent along x (metres). Default 0.10.
    pub length: f64,
    /// Extent along y (metres). Default 0.08.
    pub width: f64,
    /// Extent along z (metres). Default 0.04.
    pub height: f64,
    /// Pocket outline; default 50 x 40 mm rectangle ([`BlockPocketParams::round`]: radius
    /// 20 mm).
    pub pocket: PocketShape,
    /// Pocket centre as an `(x, y)` offset from the block's centre (metres). Default 0.
    pub center: [f64; 2],
    /// Pocket depth below the top face (metres), less than the height. Default 0.02.
    pub depth: f64,
    /// Tessellation of a circular pocket's wall.
    pub resolution: Resolution,
}

impl Default for BlockPocketParams {
    fn default() -> Self {
        Self {
            length: 0.10,
            width: 0.08,
            height: 0.04,
            pocket: PocketShape::Rectangular {
                length: 0.05,
                width: 0.04,
            },
            center: [0.0, 0.0],
            depth: 0.02,
            resolution: Resolution::default(),
        }
    }
}

impl BlockPocketParams {
    /// The default block with a circular pocket of radius 20 mm, 20 mm deep.
    pub fn round() -> Self {
        Self {
            pocket: PocketShape::Circular { radius: 0.02 },
            ..Self::default()
        }
    }

    /// Checks the lengths, that the pocket lies strictly inside the top face and is
    /// shallower than the block.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("length", self.length)?;
        positive("width", self.width)?;
        positive("height", self.height)?;
        positive("depth", self.depth)?;
        if self.depth >= self.height {
            return Err(invalid(
                "depth",
                format!(
                    "pocket depth {} must be below the height {}",
                    self.depth, self.height
                ),
            ));
        }
        let (hx, hy) = (self.length / 2.0, self.width / 2.0);
        let [cx, cy] = self.center;
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(invalid("center", "must be finite"));
        }
        match self.pocket {
            PocketShape::Rectangular { length, width } => {
                positive("pocket length", length)?;
                positive("pocket width", width)?;
                if !(cx.abs() + length / 2.0 < hx && cy.abs() + width / 2.0 < hy) {
                    return Err(invalid("pocket", "must lie strictly inside the top face"));
                }
            }
            PocketShape::Circular { radius } => {
                check_holes(
                    "pocket",
                    &[Hole {
                        center: self.center,
                        radius,
                    }],
                    [-hx, hx],
                    [-hy, hy],
                )?;
            }
        }
        self.resolution.validate()
    }

    /// Builds the block: labels 1 bottom, 2 top, 3-6 sides, 7 pocket floor, then the pocket
    /// walls (four planes or one cylinder).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        let (hx, hy, c) = (self.length / 2.0, self.width / 2.0, self.height);
        let [cx, cy] = self.center;
        let zf = c - self.depth;
        let mut b = Builder::default();
        let v = box_corners(&mut b, hx, hy, c);
        let bottom = b.plane("bottom", Point3::origin(), -ez());
        let top = b.plane("top", Point3::new(0.0, 0.0, c), ez());
        b.planar_face(bottom, &[v[0], v[1], v[2], v[3]], &[])?;
        match self.pocket {
            PocketShape::Rectangular { length, width } => {
                let (px, py) = (length / 2.0, width / 2.0);
                let xy = [(-px, -py), (px, -py), (px, py), (-px, py)];
                let rim: Vec<u32> = xy
                    .iter()
                    .map(|&(x, y)| b.vertex(Point3::new(cx + x, cy + y, c)))
                    .collect();
                let floor: Vec<u32> = xy
                    .iter()
                    .map(|&(x, y)| b.vertex(Point3::new(cx + x, cy + y, zf)))
                    .collect();
                b.planar_face(top, &[v[4], v[5], v[6], v[7]], &[&rim])?;
                box_sides(&mut b, &v, hx, hy)?;
                let fl = b.plane("pocket floor", Point3::new(cx, cy, zf), ez());
                b.planar_face(fl, &floor, &[])?;
                // Walls face into the pocket: the wall at y = cy - py has outward normal +y.
                let walls = [
                    (
                        "pocket wall -y",
                        Point3::new(cx, cy - py, zf),
                        Vector3::y(),
                        0,
                    ),
                    (
                        "pocket wall +x",
                        Point3::new(cx + px, cy, zf),
                        -Vector3::x(),
                        1,
                    ),
                    (
                        "pocket wall +y",
                        Point3::new(cx, cy + py, zf),
                        -Vector3::y(),
                        2,
                    ),
                    (
                        "pocket wall -x",
                        Point3::new(cx - px, cy, zf),
                        Vector3::x(),
                        3,
                    ),
                ];
                for (name, p, n, k) in walls {
                    let k1 = (k + 1) % 4;
                    let l = b.plane(name, p, n);
                    b.planar_face(l, &[floor[k], floor[k1], rim[k1], rim[k]], &[])?;
                }
            }
            PocketShape::Circular { radius } => {
                let n = self.resolution.segments(radius);
                let rim = b.circle_loop(
                    Point3::new(cx, cy, c),
                    Vector3::x(),
                    Vector3::y(),
                    radius,
                    n,
                );
                let floor = b.circle_loop(
                    Point3::new(cx, cy, zf),
                    Vector3::x(),
                    Vector3::y(),
                    radius,
                    n,
                );
                b.planar_face(top, &[v[4], v[5], v[6], v[7]], &[&rim])?;
                box_sides(&mut b, &v, hx, hy)?;
                let fl = b.plane("pocket floor", Point3::new(cx, cy, zf), ez());
                b.planar_face(fl, &floor, &[])?;
                let wall = b.surface(
                    "pocket wall",
                    SurfaceKind::Cylinder {
                        axis_point: Point3::new(cx, cy, zf),
                        axis: UnitVector3::new_unchecked(ez()),
                        radius,
                    },
                    false,
                );
                b.strip(&floor, &rim, wall);
            }
        }
        let name = match self.pocket {
            PocketShape::Rectangular { .. } => "block-pocket",
            PocketShape::Circular { .. } => "block-round-pocket",
        };
        Ok(finish(b, name, 0))
    }
}

/// One step of a [`SteppedShaftParams`]: a coaxial cylinder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShaftStep {
    /// Radius (metres).
    pub radius: f64,
    /// Length along the axis (metres).
    pub length: f64,
}

/// A stepped shaft along z from z = 0: coaxial cylinders joined by planar annular
/// shoulders, planar end faces, and optional 45-degree chamfers (cones) at both ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SteppedShaftParams {
    /// The steps from z = 0 upward; adjacent radii must differ. Default radii 20, 15, 10 mm,
    /// lengths 40, 50, 30 mm.
    pub steps: Vec<ShaftStep>,
    /// Axial (= radial) size of the 45-degree chamfer on both end edges (metres); 0 for none.
    /// Default 1 mm.
    pub chamfer: f64,
    /// Tessellation: every circle of the shaft uses the segment count of the largest radius.
    pub resolution: Resolution,
}

impl Default for SteppedShaftParams {
    fn default() -> Self {
        let s = |radius, length| ShaftStep { radius, length };
        Self {
            steps: vec![s(0.02, 0.04), s(0.015, 0.05), s(0.01, 0.03)],
            chamfer: 0.001,
            resolution: Resolution::default(),
        }
    }
}

/// The cone through the circles of radius `r1` at height `z1` and `r2` at `z2` about the
/// z axis (`r1 != r2`, `z1 != z2`).
fn cone_through(r1: f64, z1: f64, r2: f64, z2: f64) -> SurfaceKind {
    let slope = (r2 - r1) / (z2 - z1);
    SurfaceKind::Cone {
        apex: Point3::new(0.0, 0.0, z1 - r1 / slope),
        axis: UnitVector3::new_unchecked(ez() * slope.signum()),
        half_angle: slope.abs().atan(),
    }
}

impl SteppedShaftParams {
    /// Checks radii and lengths, that adjacent radii differ (by more than 1e-6 of the
    /// largest) and that the chamfer fits the end steps.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.steps.is_empty() {
            return Err(invalid("steps", "need at least one step"));
        }
        let mut rmax: f64 = 0.0;
        for s in &self.steps {
            positive("step radius", s.radius)?;
            positive("step length", s.length)?;
            rmax = rmax.max(s.radius);
        }
        for (i, w) in self.steps.windows(2).enumerate() {
            if (w[0].radius - w[1].radius).abs() <= 1e-6 * rmax {
                return Err(invalid(
                    "steps",
                    format!("steps {i} and {} have equal radii: no shoulder", i + 1),
                ));
            }
        }
        let c = self.chamfer;
        if !(c.is_finite() && c >= 0.0) {
            return Err(invalid(
                "chamfer",
                format!("must be finite and >= 0, got {c}"),
            ));
        }
        if c > 0.0 {
            let first = self.steps[0];
            let last = self.steps[self.steps.len() - 1];
            let room_first = if self.steps.len() == 1 {
                first.length / 2.0
            } else {
                first.length
            };
            if !(c < first.radius && c < last.radius && c < room_first && c < last.length) {
                return Err(invalid(
                    "chamfer",
                    format!("chamfer {c} must be smaller than the end radii and end step lengths"),
                ));
            }
        }
        self.resolution.validate()
    }

    /// Builds the shaft: labels in order along z (bottom end, chamfer, cylinder, shoulder,
    /// cylinder, ..., chamfer, top end).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        let rmax = self.steps.iter().fold(0.0_f64, |m, s| m.max(s.radius));
        let n = self.resolution.segments(rmax);
        let c = self.chamfer;
        let mut b = Builder::default();
        let ring = |b: &mut Builder, r: f64, z: f64| {
            b.circle_loop(Point3::new(0.0, 0.0, z), Vector3::x(), Vector3::y(), r, n)
        };
        let count = self.steps.len();
        let r0 = self.steps[0].radius;
        // Bottom end.
        let bottom = b.plane("bottom end", Point3::origin(), -ez());
        let mut start = if c > 0.0 {
            let end_ring = ring(&mut b, r0 - c, 0.0);
            b.planar_face(bottom, &end_ring, &[])?;
            let up = ring(&mut b, r0, c);
            let l = b.surface("bottom chamfer", cone_through(r0 - c, 0.0, r0, c), true);
            b.strip(&end_ring, &up, l);
            up
        } else {
            let end_ring = ring(&mut b, r0, 0.0);
            b.planar_face(bottom, &end_ring, &[])?;
            end_ring
        };
        let mut z = 0.0;
        for (i, s) in self.steps.iter().enumerate() {
            let z_end = z + s.length;
            let last = i + 1 == count;
            let z_cyl_end = if last && c > 0.0 { z_end - c } else { z_end };
            let end = ring(&mut b, s.radius, z_cyl_end);
            let l = b.surface(
                format!("cylinder {}", i + 1),
                SurfaceKind::Cylinder {
                    axis_point: Point3::origin(),
                    axis: UnitVector3::new_unchecked(ez()),
                    radius: s.radius,
                },
                true,
            );
            b.strip(&start, &end, l);
            if last {
                let top = b.plane("top end", Point3::new(0.0, 0.0, z_end), ez());
                if c > 0.0 {
                    let end_ring = ring(&mut b, s.radius - c, z_end);
                    let l = b.surface(
                        "top chamfer",
                        cone_through(s.radius, z_cyl_end, s.radius - c, z_end),
                        true,
                    );
                    b.strip(&end, &end_ring, l);
                    b.planar_face(top, &end_ring, &[])?;
                } else {
                    b.planar_face(top, &end, &[])?;
                }
            } else {
                let next = self.steps[i + 1].radius;
                let next_ring = ring(&mut b, next, z_end);
                let up = if s.radius > next { ez() } else { -ez() };
                let l = b.plane(
                    format!("shoulder {}", i + 1),
                    Point3::new(0.0, 0.0, z_end),
                    up,
                );
                if s.radius > next {
                    b.planar_face(l, &end, &[&next_ring])?;
                } else {
                    b.planar_face(l, &next_ring, &[&end])?;
                }
                start = next_ring;
            }
            z = z_end;
        }
        Ok(finish(b, "stepped-shaft", 0))
    }
}

/// A solid circular cylinder about the z axis from z = 0 to `height`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CylinderParams {
    /// Radius (metres). Default 0.03.
    pub radius: f64,
    /// Height (metres). Default 0.08.
    pub height: f64,
    /// Tessellation.
    pub resolution: Resolution,
}

impl Default for CylinderParams {
    fn default() -> Self {
        Self {
            radius: 0.03,
            height: 0.08,
            resolution: Resolution::default(),
        }
    }
}

impl CylinderParams {
    /// Checks radius and height.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("radius", self.radius)?;
        positive("height", self.height)?;
        self.resolution.validate()
    }

    /// Builds the cylinder: labels 1 bottom, 2 side, 3 top.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        SteppedShaftParams {
            steps: vec![ShaftStep {
                radius: self.radius,
                length: self.height,
            }],
            chamfer: 0.0,
            resolution: self.resolution,
        }
        .build()
        .map(|mut p| {
            p.name = "cylinder".into();
            p
        })
    }
}

/// A solid circular cone (or frustum when `top_radius > 0`) about the z axis, base at z = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConeParams {
    /// Radius at z = 0 (metres). Default 0.04.
    pub base_radius: f64,
    /// Radius at z = `height` (metres): 0 for a full cone with its apex there (the default),
    /// otherwise smaller than `base_radius` ([`ConeParams::frustum`]: 0.02).
    pub top_radius: f64,
    /// Height (metres). Default 0.08 ([`ConeParams::frustum`]: 0.06).
    pub height: f64,
    /// Tessellation.
    pub resolution: Resolution,
}

impl Default for ConeParams {
    fn default() -> Self {
        Self {
            base_radius: 0.04,
            top_radius: 0.0,
            height: 0.08,
            resolution: Resolution::default(),
        }
    }
}

impl ConeParams {
    /// A frustum of radii 40 and 20 mm, 60 mm high.
    pub fn frustum() -> Self {
        Self {
            base_radius: 0.04,
            top_radius: 0.02,
            height: 0.06,
            resolution: Resolution::default(),
        }
    }

    /// Checks the radii (`0 <= top < base`) and height.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("base_radius", self.base_radius)?;
        positive("height", self.height)?;
        let t = self.top_radius;
        if !(t.is_finite() && t >= 0.0 && t < self.base_radius * (1.0 - 1e-6)) {
            return Err(invalid(
                "top_radius",
                format!(
                    "must be in [0, base_radius = {}), got {t}",
                    self.base_radius
                ),
            ));
        }
        self.resolution.validate()
    }

    /// Builds the cone: labels 1 base, 2 lateral cone, 3 top (frustum only).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        let (r, t, h) = (self.base_radius, self.top_radius, self.height);
        let n = self.resolution.segments(r);
        let mut b = Builder::default();
        let base_ring = b.circle_loop(Point3::origin(), Vector3::x(), Vector3::y(), r, n);
        let base = b.plane("base", Point3::origin(), -ez());
        b.planar_face(base, &base_ring, &[])?;
        let side = b.surface("cone", cone_through(r, 0.0, t, h), true);
        if t > 0.0 {
            let top_ring =
                b.circle_loop(Point3::new(0.0, 0.0, h), Vector3::x(), Vector3::y(), t, n);
            b.strip(&base_ring, &top_ring, side);
            let top = b.plane("top", Point3::new(0.0, 0.0, h), ez());
            b.planar_face(top, &top_ring, &[])?;
        } else {
            let apex = b.vertex(Point3::new(0.0, 0.0, h));
            b.fan(apex, &base_ring, side);
        }
        let name = if t > 0.0 { "frustum" } else { "cone" };
        Ok(finish(b, name, 0))
    }
}

/// A solid ball resting on z = 0 (centre at z = radius).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SphereParams {
    /// Radius (metres). Default 0.04.
    pub radius: f64,
    /// Tessellation: `n` segments around, `max(n / 2, 2)` bands from pole to pole.
    pub resolution: Resolution,
}

impl Default for SphereParams {
    fn default() -> Self {
        Self {
            radius: 0.04,
            resolution: Resolution::default(),
        }
    }
}

impl SphereParams {
    /// Checks the radius.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("radius", self.radius)?;
        self.resolution.validate()
    }

    /// Builds the ball (one label) as a latitude-longitude mesh with a vertex at each pole.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        let r = self.radius;
        let n = self.resolution.segments(r);
        let bands = (n / 2).max(2);
        let center = Point3::new(0.0, 0.0, r);
        let mut b = Builder::default();
        let l = b.surface("sphere", SurfaceKind::Sphere { center, radius: r }, true);
        let south = b.vertex(Point3::origin());
        let mut prev: Option<Vec<u32>> = None;
        for k in 1..bands {
            let theta = std::f64::consts::PI * k as f64 / bands as f64;
            let (s, c) = theta.sin_cos();
            let ring = b.circle_loop(
                center - ez() * (r * c),
                Vector3::x(),
                Vector3::y(),
                r * s,
                n,
            );
            match &prev {
                None => b.fan(south, &ring, l),
                Some(p) => b.strip(p, &ring, l),
            }
            prev = Some(ring);
        }
        let north = b.vertex(Point3::new(0.0, 0.0, 2.0 * r));
        if let Some(p) = &prev {
            b.fan(north, p, l);
        }
        Ok(finish(b, "sphere", 0))
    }
}

/// A solid ring torus about the z axis lying flat on z = 0 (centre at z = minor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TorusParams {
    /// Radius of the tube's centre circle (metres). Default 0.05.
    pub major: f64,
    /// Tube radius (metres), less than `major`. Default 0.015.
    pub minor: f64,
    /// Tessellation: the segment count of `major + minor` around the axis, of `minor`
    /// around the tube.
    pub resolution: Resolution,
}

impl Default for TorusParams {
    fn default() -> Self {
        Self {
            major: 0.05,
            minor: 0.015,
            resolution: Resolution::default(),
        }
    }
}

impl TorusParams {
    /// Checks `0 < minor < major`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("major", self.major)?;
        positive("minor", self.minor)?;
        if self.minor >= self.major {
            return Err(invalid(
                "minor",
                format!(
                    "must be below major = {} for a ring torus, got {}",
                    self.major, self.minor
                ),
            ));
        }
        self.resolution.validate()
    }

    /// Builds the torus (one label).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        let (big, small) = (self.major, self.minor);
        let nu = self.resolution.segments(big + small);
        let nv = self.resolution.segments(small);
        let center = Point3::new(0.0, 0.0, small);
        let mut b = Builder::default();
        let l = b.surface(
            "torus",
            SurfaceKind::Torus {
                center,
                axis: UnitVector3::new_unchecked(ez()),
                major: big,
                minor: small,
            },
            true,
        );
        let rings: Vec<Vec<u32>> = (0..nv)
            .map(|j| {
                let v = std::f64::consts::TAU * j as f64 / nv as f64;
                let (s, c) = v.sin_cos();
                b.circle_loop(
                    center + ez() * (small * s),
                    Vector3::x(),
                    Vector3::y(),
                    big + small * c,
                    nu,
                )
            })
            .collect();
        for j in 0..nv {
            b.strip(&rings[j], &rings[(j + 1) % nv], l);
        }
        Ok(finish(b, "torus", 1))
    }
}

/// An L-bracket: a base plate `[0, length] x [-width/2, width/2] x [0, thickness]` and an
/// upright plate `[0, thickness] x [-width/2, width/2] x [0, height]` joined at 90 degrees,
/// with holes drilled through each plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LBracketParams {
    /// Extent of the base plate along x (metres). Default 0.10.
    pub length: f64,
    /// Extent of the upright plate along z (metres). Default 0.08.
    pub height: f64,
    /// Extent along y (metres). Default 0.06.
    pub width: f64,
    /// Plate thickness (metres). Default 0.008.
    pub thickness: f64,
    /// Holes along z through the base plate, centres `(x, y)`; `x - radius` must exceed the
    /// thickness. Default two of radius 4 mm at x = 65 mm, y = -15 and +15 mm.
    pub base_holes: Vec<Hole>,
    /// Holes along x through the upright plate, centres `(z, y)`; `z - radius` must exceed
    /// the thickness. Default two of radius 4 mm at z = 50 mm, y = -15 and +15 mm.
    pub upright_holes: Vec<Hole>,
    /// Tessellation of the hole walls.
    pub resolution: Resolution,
}

impl Default for LBracketParams {
    fn default() -> Self {
        let h = |u, v| Hole {
            center: [u, v],
            radius: 0.004,
        };
        Self {
            length: 0.10,
            height: 0.08,
            width: 0.06,
            thickness: 0.008,
            base_holes: vec![h(0.065, -0.015), h(0.065, 0.015)],
            upright_holes: vec![h(0.05, -0.015), h(0.05, 0.015)],
            resolution: Resolution::default(),
        }
    }
}

impl LBracketParams {
    /// Checks the lengths (`thickness` below `length` and `height`) and that every hole lies
    /// strictly inside the free part of its plate without touching another.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("length", self.length)?;
        positive("height", self.height)?;
        positive("width", self.width)?;
        positive("thickness", self.thickness)?;
        let t = self.thickness;
        if !(t < self.length && t < self.height) {
            return Err(invalid(
                "thickness",
                format!("must be below length and height, got {t}"),
            ));
        }
        let hy = self.width / 2.0;
        check_holes("base_holes", &self.base_holes, [t, self.length], [-hy, hy])?;
        check_holes(
            "upright_holes",
            &self.upright_holes,
            [t, self.height],
            [-hy, hy],
        )?;
        self.resolution.validate()
    }

    /// Builds the bracket: labels 1-2 the L-shaped ends, 3-8 the plate faces (bottom, end,
    /// base top, inner upright, upright top, back), then the base holes and upright holes.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad parameters.
    pub fn build(&self) -> Result<Part, SimError> {
        self.validate()?;
        let (a, h, t, hy) = (self.length, self.height, self.thickness, self.width / 2.0);
        let profile = [(0.0, 0.0), (a, 0.0), (a, t), (t, t), (t, h), (0.0, h)];
        let mut b = Builder::default();
        let front: Vec<u32> = profile
            .iter()
            .map(|&(x, z)| b.vertex(Point3::new(x, -hy, z)))
            .collect();
        let back: Vec<u32> = profile
            .iter()
            .map(|&(x, z)| b.vertex(Point3::new(x, hy, z)))
            .collect();
        let l = b.plane("end -y", Point3::new(0.0, -hy, 0.0), -Vector3::y());
        b.planar_face(l, &front, &[])?;
        let l = b.plane("end +y", Point3::new(0.0, hy, 0.0), Vector3::y());
        b.planar_face(l, &back, &[])?;
        // Base holes: rings on z = 0 and z = t; upright holes: rings on x = 0 and x = t.
        let mut base_rings = Vec::new();
        for hole in &self.base_holes {
            let n = self.resolution.segments(hole.radius);
            let c = Point3::new(hole.center[0], hole.center[1], 0.0);
            let lo = b.circle_loop(c, Vector3::x(), Vector3::y(), hole.radius, n);
            let hi = b.circle_loop(c + ez() * t, Vector3::x(), Vector3::y(), hole.radius, n);
            base_rings.push((lo, hi));
        }
        let mut upright_rings = Vec::new();
        for hole in &self.upright_holes {
            let n = self.resolution.segments(hole.radius);
            let c = Point3::new(0.0, hole.center[1], hole.center[0]);
            let lo = b.circle_loop(c, Vector3::y(), Vector3::z(), hole.radius, n);
            let hi = b.circle_loop(
                c + Vector3::x() * t,
                Vector3::y(),
                Vector3::z(),
                hole.radius,
                n,
            );
            upright_rings.push((lo, hi));
        }
        let base_lo: Vec<&[u32]> = base_rings.iter().map(|r| r.0.as_slice()).collect();
        let base_hi: Vec<&[u32]> = base_rings.iter().map(|r| r.1.as_slice()).collect();
        let up_lo: Vec<&[u32]> = upright_rings.iter().map(|r| r.0.as_slice()).collect();
        let up_hi: Vec<&[u32]> = upright_rings.iter().map(|r| r.1.as_slice()).collect();
        let faces: [PlateFace; 6] = [
            ("bottom", Point3::origin(), -ez(), 0, &base_lo),
            ("base end", Point3::new(a, 0.0, 0.0), Vector3::x(), 1, &[]),
            ("base top", Point3::new(0.0, 0.0, t), ez(), 2, &base_hi),
            (
                "upright inner",
                Point3::new(t, 0.0, 0.0),
                Vector3::x(),
                3,
                &up_hi,
            ),
            ("upright top", Point3::new(0.0, 0.0, h), ez(), 4, &[]),
            ("back", Point3::origin(), -Vector3::x(), 5, &up_lo),
        ];
        for (name, p, nrm, k, holes) in faces {
            let k1 = (k + 1) % 6;
            let l = b.plane(name, p, nrm);
            b.planar_face(l, &[front[k], front[k1], back[k1], back[k]], holes)?;
        }
        for (i, (hole, (lo, hi))) in self.base_holes.iter().zip(&base_rings).enumerate() {
            let l = b.surface(
                format!("base hole {}", i + 1),
                SurfaceKind::Cylinder {
                    axis_point: Point3::new(hole.center[0], hole.center[1], 0.0),
                    axis: UnitVector3::new_unchecked(ez()),
                    radius: hole.radius,
                },
                false,
            );
            b.strip(lo, hi, l);
        }
        for (i, (hole, (lo, hi))) in self.upright_holes.iter().zip(&upright_rings).enumerate() {
            let l = b.surface(
                format!("upright hole {}", i + 1),
                SurfaceKind::Cylinder {
                    axis_point: Point3::new(0.0, hole.center[1], hole.center[0]),
                    axis: UnitVector3::new_unchecked(Vector3::x()),
                    radius: hole.radius,
                },
                false,
            );
            b.strip(lo, hi, l);
        }
        let genus = (self.base_holes.len() + self.upright_holes.len()) as u32;
        Ok(finish(b, "l-bracket", genus))
    }
}
