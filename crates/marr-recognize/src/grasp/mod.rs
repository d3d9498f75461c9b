//! Grasp hypotheses for unknown objects from one RGB-D view (seed 004 §5.1, issue 16 item 1).
//!
//! **In:** the view ([`RangeImage`], sensor frame, metres) and its ECV [`Hierarchy`] built up
//! to surfaces. **Out:** a [`GraspSet`]: grasps sorted by `score`, each with its contacts,
//! outward contact normals, approach, width and gripper pose; a reason when there is none;
//! diagnostics (hypotheses per method, why the others were rejected).
//!
//! The three elementary grasping actions of §5.1 propose **hypotheses** (a grasp centre, an
//! approach direction and a closing direction, or three finger directions):
//! - [`edge`]: pairs of co-planar, co-colour contours (the contour EGAs; needs colour);
//! - [`surface`]: the PCA method: approach along the surface normal, close across the short
//!   (and the long) principal axis of the surface's surfling positions;
//! - [`boundary`]: pairs and triplets of boundary surflings whose boundary normals (or, at an
//!   occluding contour, whose own normals) oppose each other.
//!
//! Every hypothesis is then **placed on the measured view** the same way: the fingers sweep
//! a slab (finger width across, `approach_window_m` along the approach) of the grasped
//! object's points and stop at the extreme point along each closing direction. So each
//! contact **is a valid view point** (no snapping distance at all: the contact is the
//! measured point itself), which is what "touches the true surface" can mean from one
//! view: the visible surface, at its rim or occluding contour where the surface turns away
//! from the closing finger. The contact normal is the local surface normal (PCA of the view
//! points within `normal_radius_m`, turned outward) when it faces the closing finger within
//! `max_surface_normal_rad`; otherwise the contact is a **rim** (a convex edge of the seen
//! surface, such as the top face of a box) and its outward normal is the surface's boundary
//! normal there, the closing direction projected into the local tangent plane — the
//! paper's `d_b` (§4.2.1), which at a box edge is the hidden side face's normal. A rim whose
//! outside is occluded by something nearer the sensor is rejected: the surface may go on
//! behind the occluder.
//!
//! **Quality** ([`quality`]): force closure for friction `mu` (two fingers: the contact line
//! inside both friction cones; three: positive span of 8-edge linearised cone wrenches),
//! stability from the contact normals, clearance of 10 mm finger boxes from every other view
//! point and from the support plane. `score = stability * clearance * rim`, with `rim =
//! rim_factor` per rim contact (a rim's outward normal is inferred, not measured).
//!
//! **The support plane** (the table) is the largest planar surface touching the image
//! border; its points (within `support_tolerance_m` of its plane) are not part of any object,
//! and fingers must not reach below it. Objects are the connected components of the
//! remaining points (4-neighbours closer than `component_jump_m`).
//!
//! **Deviations from the paper**, and why: the paper (and its refs. [41, 66]) leave the
//! grasp construction to the robot side; here every hypothesis is checked on the view's
//! points because the task asks for contacts on the true surface, and the paper's surfling
//! centres lie half a surfling inside a surface, not on its rim. Three-finger grasps use the
//! boundary method only (the paper's Fig. 12(b)).
//!
//! **Measured** (2026-12-24, `crates/marr-recognize/tests/grasps.rs`: one simulated
//! PrimeSense VGA view per seed, 45 degrees above a table, 0.45-0.57 m away, Kinect depth
//! noise `0.5 mm + 1.425e-3 z^2`, five seeds and yaws per object; truth = the posed part
//! mesh). Over each view's top five (views give 1-5 grasps after de-duplication):
//!
//! | object | views with grasps | top-5 grasps | worst contact to true surface | worst normals from antiparallel | force-closed at mu = 0.5, true normals (normal cone at edges) | same, nearest face's normal only |
//! |---|---|---|---|---|---|---|
//! | box (`block`, 100 x 60 x 40 mm) | 5/5 | 20 | 1.03 mm | 11.0 deg | 20/20 | 14/20 |
//! | cylinder (r 30 mm, h 80 mm) | 5/5 | 12 | 0.90 mm | 15.6 deg | 12/12 | 9/12 |
//! | `block-holes` (machined) | 5/5 | 19 | 1.15 mm | 13.1 deg | 19/19 | 11/19 |
//! | `l-bracket` (machined) | 4/5 | 8 | 0.59 mm | 17.8 deg | 8/8 | 4/8 |
//! | box, `--gripper three-finger` | 5/5 | 21 (2 three-finger) | 1.03 mm | 11.0 deg | 21/21 | 16/21 |
//!
//! "True normals" at a contact within 1.5 mm of an edge are the normal cone there (the
//! adjacent faces' normals; the one best aligned with the contact force counts): a finger on
//! a box's rim pushes on the hidden side face. With only the nearest face's normal, a rim
//! contact on the top face a millimetre inside its edge counts as a failure, hence the last
//! column. The L-bracket turned by 165 degrees has no grasp (its reason: every hypothesis
//! fails the rim or force-closure test). Open3D's Redwood frame 0: 17 grasps (surface and
//! edge), every contact a measured point; 0.1-0.35 s per view after the hierarchy.

pub mod boundary;
pub mod edge;
pub mod quality;
pub mod surface;

use crate::RecognizeError;
use marr_ecv::Hierarchy;
use marr_geom::neighbors::KdIndex;
use marr_geom::{Matrix3, Point3, RangeImage, UnitVector3, Vector3};
use nalgebra::Matrix4;
use quality::{FingerBox, FingerClearance};
use serde::Serialize;
use std::time::Instant;

/// The gripper (`marr grasps --gripper`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GripperKind {
    /// A parallel-jaw (two-finger) gripper.
    #[default]
    Parallel,
    /// A three-finger hand (the paper's Fig. 12(b)); three-finger grasps come from the
    /// boundary method, two-finger ones are proposed too (a three-finger hand can pinch).
    ThreeFinger,
}

/// Which elementary grasping action proposed a grasp (§5.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspType {
    /// A pair of co-planar, co-colour contours.
    Edge,
    /// PCA of a surface.
    Surface,
    /// Boundary surflings, two fingers.
    Boundary,
    /// Boundary surflings, three fingers.
    BoundaryThreeFinger,
}

/// How a contact's outward normal was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactKind {
    /// The measured local surface normal faces the finger.
    Surface,
    /// A rim of the seen surface; the normal is its boundary normal (module docs).
    Rim,
}

/// Parameters of [`grasp_hypotheses`]. Seed 004 §5.1 gives no gripper numbers (they are in
/// its robot-side refs. [41, 66]); the defaults are a parallel gripper of 10 cm opening with
/// 10 x 10 x 40 mm fingers, the issue's `mu = 0.5` and 20 degree antiparallel tolerance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspParams {
    /// Gripper kind.
    pub gripper: GripperKind,
    /// Widest opening (metres; default 0.10).
    pub max_width_m: f64,
    /// Narrowest grasp (metres; default 0.01).
    pub min_width_m: f64,
    /// Friction coefficient of the contacts (default 0.5).
    pub friction_mu: f64,
    /// Largest angle between one contact's outward normal and the other's inward normal of
    /// a two-finger grasp (radians; default 20 deg).
    pub max_antiparallel_rad: f64,
    /// Finger width (metres, across the closing direction; default 0.010).
    pub finger_width_m: f64,
    /// Finger thickness (metres, along the closing direction; default 0.010).
    pub finger_thickness_m: f64,
    /// Finger length behind the contact along the approach (metres; default 0.040).
    pub finger_length_m: f64,
    /// Finger reach past the contact along the approach (metres; default 0.003).
    pub finger_tip_m: f64,
    /// Free gap between a finger box and its contact (metres; default 0.004, four times
    /// the Kinect depth noise at 0.6 m).
    pub finger_gap_m: f64,
    /// View points allowed inside a finger box (outliers; default 2).
    pub max_points_in_finger: usize,
    /// Half height of the slab swept along the approach when placing contacts (metres;
    /// default 0.02).
    pub approach_window_m: f64,
    /// Points within this of the farthest one along a finger's closing direction count as
    /// equally far (metres; default 0.002, twice the depth noise).
    pub contact_tie_m: f64,
    /// Preferred depth of a contact past the grasp centre along the approach (metres;
    /// default 0.004).
    pub contact_depth_m: f64,
    /// Radius of the local normal fit at a contact (metres; default 0.004).
    pub normal_radius_m: f64,
    /// Largest angle between a contact's measured normal and the finger's outward direction
    /// for a surface contact (radians; default 45 deg); beyond, the contact is a rim.
    pub max_surface_normal_rad: f64,
    /// Radius of the neighbourhood whose shape gives a rim's outward normal (metres; default
    /// 0.010).
    pub rim_radius_m: f64,
    /// Largest angle between a rim's outward normal and the finger's outward direction
    /// (radians; default 25 deg).
    pub max_rim_angle_rad: f64,
    /// Score factor per rim contact (default 0.9).
    pub rim_factor: f64,
    /// Surfaces with fewer texlets are not grasped (default 4).
    pub min_surface_texlets: usize,
    /// Objects (connected components) with fewer points are not grasped (default 200).
    pub min_object_points: usize,
    /// Distance to the support plane below which a point is support (metres; default 0.006).
    pub support_tolerance_m: f64,
    /// Largest RMS distance of the support surface's texlets to its plane (metres; default
    /// 0.01).
    pub support_max_rms_m: f64,
    /// Depth step between 4-neighbours that separates objects (metres; default 0.01).
    pub component_jump_m: f64,
    /// Co-planarity of contour pairs: largest angle between their directions and of one's
    /// direction out of the plane through the other and its centre (radians; default 15 deg).
    pub contour_max_angle_rad: f64,
    /// Co-colour of contour pairs: largest ΔE*94 between their middle colours (default 20).
    pub contour_max_delta_e: f64,
    /// Grasps returned at most (default 50).
    pub max_grasps: usize,
}

impl Default for GraspParams {
    fn default() -> Self {
        Self {
            gripper: GripperKind::Parallel,
            max_width_m: 0.10,
            min_width_m: 0.01,
            friction_mu: 0.5,
            max_antiparallel_rad: 20f64.to_radians(),
            finger_width_m: 0.010,
            finger_thickness_m: 0.010,
            finger_length_m: 0.040,
            finger_tip_m: 0.003,
            finger_gap_m: 0.004,
            max_points_in_finger: 2,
            approach_window_m: 0.02,
            contact_tie_m: 0.002,
            contact_depth_m: 0.004,
            normal_radius_m: 0.004,
            max_surface_normal_rad: 45f64.to_radians(),
            rim_radius_m: 0.010,
            max_rim_angle_rad: 25f64.to_radians(),
            rim_factor: 0.9,
            min_surface_texlets: 4,
            min_object_points: 200,
            support_tolerance_m: 0.006,
            support_max_rms_m: 0.01,
            component_jump_m: 0.01,
            contour_max_angle_rad: 15f64.to_radians(),
            contour_max_delta_e: 20.0,
            max_grasps: 50,
        }
    }
}

impl GraspParams {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`RecognizeError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), RecognizeError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(RecognizeError::InvalidParameter {
                    name,
                    reason: format!("must be finite and positive, got {v}"),
                })
            }
        };
        pos("max_width_m", self.max_width_m)?;
        pos("min_width_m", self.min_width_m)?;
        pos("friction_mu", self.friction_mu)?;
        pos("max_antiparallel_rad", self.max_antiparallel_rad)?;
        pos("finger_width_m", self.finger_width_m)?;
        pos("finger_thickness_m", self.finger_thickness_m)?;
        pos("finger_length_m", self.finger_length_m)?;
        pos("approach_window_m", self.approach_window_m)?;
        pos("normal_radius_m", self.normal_radius_m)?;
        pos("contact_tie_m", self.contact_tie_m)?;
        if !self.contact_depth_m.is_finite() {
            return Err(RecognizeError::InvalidParameter {
                name: "contact_depth_m",
                reason: format!("must be finite, got {}", self.contact_depth_m),
            });
        }
        pos("max_surface_normal_rad", self.max_surface_normal_rad)?;
        pos("rim_factor", self.rim_factor)?;
        pos("rim_radius_m", self.rim_radius_m)?;
        pos("max_rim_angle_rad", self.max_rim_angle_rad)?;
        pos("support_tolerance_m", self.support_tolerance_m)?;
        pos("support_max_rms_m", self.support_max_rms_m)?;
        pos("component_jump_m", self.component_jump_m)?;
        pos("contour_max_angle_rad", self.contour_max_angle_rad)?;
        pos("contour_max_delta_e", self.contour_max_delta_e)?;
        if !(self.finger_gap_m.is_finite() && self.finger_gap_m >= 0.0) {
            return Err(RecognizeError::InvalidParameter {
                name: "finger_gap_m",
                reason: format!("must be finite and >= 0, got {}", self.finger_gap_m),
            });
        }
        if !(self.finger_tip_m.is_finite() && self.finger_tip_m >= 0.0) {
            return Err(RecognizeError::InvalidParameter {
                name: "finger_tip_m",
                reason: format!("must be finite and >= 0, got {}", self.finger_tip_m),
            });
        }
        if self.min_width_m >= self.max_width_m {
            return Err(RecognizeError::InvalidParameter {
                name: "min_width_m",
                reason: format!(
                    "{} is not below max_width_m {}",
                    self.min_width_m, self.max_width_m
                ),
            });
        }
        if self.rim_factor > 1.0 {
            return Err(RecognizeError::InvalidParameter {
                name: "rim_factor",
                reason: format!("must be at most 1, got {}", self.rim_factor),
            });
        }
        if self.max_grasps == 0 {
            return Err(RecognizeError::InvalidParameter {
                name: "max_grasps",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// One grasp (sensor frame, metres).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Grasp {
    /// The method that proposed it.
    #[serde(rename = "type")]
    pub grasp_type: GraspType,
    /// Contact points: valid view points (two or three).
    pub contacts: Vec<Point3<f64>>,
    /// Outward surface normal at each contact.
    pub contact_normals: Vec<UnitVector3<f64>>,
    /// How each normal was obtained.
    pub contact_kinds: Vec<ContactKind>,
    /// Pixel `[column, row]` of each contact.
    pub contact_pixels: Vec<[usize; 2]>,
    /// Direction the hand moves in to grasp (unit, orthogonal to the closing line).
    pub approach: UnitVector3<f64>,
    /// Opening at the contacts (metres; for three fingers the largest contact distance).
    pub width: f64,
    /// `sensor_from_gripper`: origin at the contacts' centroid, z along the approach, y along
    /// the closing line (first contact to second), x = y x z.
    pub gripper_pose: Matrix4<f64>,
    /// `stability * clearance * rim factors`, in `[0, 1]`.
    pub score: f64,
    /// Stability from the contact normals (module [`quality`]), in `[0, 1]`.
    pub stability: f64,
    /// Clearance factor `0.5 + 0.5 min(1, free / 10 mm)`, in `[0.5, 1]`.
    pub clearance: f64,
    /// Smallest free distance from a finger box to a view point (metres, up to 0.01).
    pub free_m: f64,
    /// Surface, surfling or contour ids the hypothesis came from.
    pub source: Vec<usize>,
    /// Connected component (object) grasped.
    pub object: usize,
}

/// Counts of hypotheses per method and of rejections per reason.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GraspDiagnostics {
    /// Hypotheses from contour pairs.
    pub edge_hypotheses: usize,
    /// Hypotheses from surface PCA.
    pub surface_hypotheses: usize,
    /// Two-finger hypotheses from boundary surflings.
    pub boundary_hypotheses: usize,
    /// Three-finger hypotheses from boundary surflings.
    pub three_finger_hypotheses: usize,
    /// No object point in the finger slab on some side.
    pub rejected_no_contact: usize,
    /// Narrower than `min_width_m` or wider than `max_width_m`.
    pub rejected_width: usize,
    /// A contact whose measured normal does not face the finger and that is not on a rim
    /// facing it either (module docs).
    pub rejected_no_rim: usize,
    /// A rim contact whose outside is occluded.
    pub rejected_occluded_rim: usize,
    /// Contact normals not antiparallel within `max_antiparallel_rad`.
    pub rejected_antiparallel: usize,
    /// Not force-closed for `friction_mu`.
    pub rejected_force_closure: usize,
    /// A finger box holds view points or reaches below the support plane.
    pub rejected_collision: usize,
    /// Duplicates of a better grasp (contacts within a finger width).
    pub duplicates: usize,
    /// The support surface (index into the hierarchy's surfaces), if found.
    pub support_surface: Option<usize>,
    /// Support plane `(point, normal toward the sensor)`.
    pub support_plane: Option<(Point3<f64>, UnitVector3<f64>)>,
    /// View points on the support plane.
    pub support_points: usize,
    /// Objects (connected components of the other points, at least `min_object_points`).
    pub objects: usize,
    /// Surfaces large enough to grasp, off the support.
    pub graspable_surfaces: usize,
    /// Seconds.
    pub seconds: f64,
}

/// The grasps of one view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspSet {
    /// Grasps, best `score` first.
    pub grasps: Vec<Grasp>,
    /// Why `grasps` is empty (`None` when it is not).
    pub reason: Option<String>,
    /// Counts and the support plane.
    pub diagnostics: GraspDiagnostics,
}

/// A grasp proposal before placement on the view.
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    /// Proposing method.
    pub grasp_type: GraspType,
    /// Grasp centre (sensor frame).
    pub centre: Point3<f64>,
    /// Approach direction (unit).
    pub approach: Vector3<f64>,
    /// Outward finger directions: two opposite ones for two fingers, three for three.
    pub fingers: Vec<Vector3<f64>>,
    /// Where each finger's sweep starts (default: `centre` for every finger).
    pub origins: Option<Vec<Point3<f64>>>,
    /// Object (connected component).
    pub object: usize,
    /// Ids of what proposed it.
    pub source: Vec<usize>,
}

/// The view prepared for placing grasps: points, objects, support plane, neighbour index.
pub struct GraspView<'a> {
    /// The image.
    pub img: &'a RangeImage,
    /// Object (component) of each pixel, `usize::MAX` for none.
    pub object_of_pixel: Vec<usize>,
    /// Pixel indices of each object.
    pub objects: Vec<Vec<usize>>,
    /// Support plane.
    pub support: Option<(Point3<f64>, UnitVector3<f64>)>,
    /// Index over every valid view point (NaN for invalid pixels, so indices are pixels).
    pub index: KdIndex,
    /// Points with invalid pixels set to NaN.
    pub points: Vec<Point3<f64>>,
}

impl GraspView<'_> {
    /// Majority object of a set of pixels.
    pub fn object_of(&self, pixels: impl Iterator<Item = usize>) -> Option<usize> {
        let mut count = std::collections::BTreeMap::new();
        for p in pixels {
            if let Some(&o) = self.object_of_pixel.get(p) {
                if o != usize::MAX {
                    *count.entry(o).or_insert(0usize) += 1;
                }
            }
        }
        count
            .into_iter()
            .max_by_key(|&(o, c)| (c, std::cmp::Reverse(o)))
            .map(|(o, _)| o)
    }

    /// The pixel index of a sensor-frame point, if inside the image.
    pub fn pixel_at(&self, p: &Point3<f64>) -> Option<usize> {
        let q = self.img.pixel_of(p)?;
        let (c, r) = (q.x.round(), q.y.round());
        if c < 0.0 || r < 0.0 || c >= self.img.width as f64 || r >= self.img.height as f64 {
            return None;
        }
        Some(r as usize * self.img.width + c as usize)
    }

    /// Outward unit normal at a view point from the points within `radius` (PCA), oriented
    /// toward the sensor; `None` with fewer than 5 neighbours.
    pub fn local_normal(&self, pixel: usize, radius: f64) -> Option<Vector3<f64>> {
        let p = self.points[pixel];
        let nb = self.index.radius(&p, radius);
        if nb.len() < 5 {
            return None;
        }
        let n = nb.len() as f64;
        let c = nb
            .iter()
            .fold(Vector3::zeros(), |s, q| s + self.points[q.index].coords)
            / n;
        let mut cov = Matrix3::zeros();
        for q in &nb {
            let d = self.points[q.index].coords - c;
            cov += d * d.transpose();
        }
        let eig = cov.symmetric_eigen();
        let k = eig.eigenvalues.imin();
        let mut v: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
        if v.dot(&self.img.sensor.toward_sensor(&p)) < 0.0 {
            v = -v;
        }
        Some(v.normalize())
    }
}

impl GraspView<'_> {
    /// The outward normal of the rim of the seen surface at view point `pixel` (local normal
    /// `n`), for a finger pushing from `m`: the view points of the same object within
    /// `radius` and within 4 mm of the tangent plane, projected into it, spread along the rim
    /// (half a disc on a straight rim); the rim normal is their minor principal axis, turned
    /// away from their centroid. `None` when the point is not on a rim (the centroid is less
    /// than a quarter radius away) or the rim normal is more than `max_rim_angle_rad` from
    /// `m` (checked by the caller through the returned vector).
    pub fn rim_normal(
        &self,
        pixel: usize,
        n: &Vector3<f64>,
        m: &Vector3<f64>,
        radius: f64,
        object: usize,
    ) -> Option<Vector3<f64>> {
        let c = self.points[pixel];
        let e1 = any_orthogonal(n);
        let e2 = n.cross(&e1);
        let mut pts = Vec::new();
        for nb in self.index.radius(&c, radius) {
            if self.object_of_pixel[nb.index] != object {
                continue;
            }
            let r = self.points[nb.index] - c;
            if r.dot(n).abs() <= 0.004 {
                pts.push([r.dot(&e1), r.dot(&e2)]);
            }
        }
        if pts.len() < 8 {
            return None;
        }
        let k = pts.len() as f64;
        let g = pts
            .iter()
            .fold([0.0, 0.0], |s, q| [s[0] + q[0], s[1] + q[1]]);
        let g = [g[0] / k, g[1] / k];
        if (g[0] * g[0] + g[1] * g[1]).sqrt() < 0.25 * radius {
            return None;
        }
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for q in &pts {
            let (x, y) = (q[0] - g[0], q[1] - g[1]);
            sxx += x * x;
            sxy += x * y;
            syy += y * y;
        }
        // Minor eigenvector of [[sxx, sxy], [sxy, syy]].
        let tr = sxx + syy;
        let det = sxx * syy - sxy * sxy;
        let lmin = tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt();
        let v = if sxy.abs() > 1e-18 {
            [sxy, lmin - sxx]
        } else if sxx <= syy {
            [1.0, 0.0]
        } else {
            [0.0, 1.0]
        };
        let mut d = e1 * v[0] + e2 * v[1];
        if d.norm() < 1e-12 {
            return None;
        }
        d = d.normalize();
        // Away from the centroid (the centroid is at g, the contact at the origin).
        if d.dot(&(e1 * g[0] + e2 * g[1])) > 0.0 {
            d = -d;
        }
        let _ = m;
        Some(d)
    }
}

fn plane_fit(pts: &[Point3<f64>]) -> Option<(Point3<f64>, Vector3<f64>, f64)> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in pts {
        let d = p.coords - c;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let v: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    Some((Point3::from(c), v, (eig.eigenvalues[k].max(0.0) / n).sqrt()))
}

/// Texlet pixels (image index) of a surface.
pub(crate) fn surface_pixels<'a>(
    h: &'a Hierarchy,
    img: &'a RangeImage,
    surface: usize,
) -> impl Iterator<Item = usize> + 'a {
    let sl = h.surflings.as_ref();
    let surf = h.surfaces.as_ref().and_then(|s| s.surfaces.get(surface));
    surf.into_iter()
        .flat_map(move |s| s.surflings.iter())
        .filter_map(move |&i| sl.and_then(|l| l.surflings.get(i)))
        .flat_map(|s| s.texlets.iter())
        .filter_map(move |&t| {
            let tx = h.texlets.texlets.get(t)?;
            let px = h.texlets.texlets2d.get(tx.texlet2d)?.pixel;
            let (c, r) = (px[0].round(), px[1].round());
            (c >= 0.0 && r >= 0.0 && (c as usize) < img.width && (r as usize) < img.height)
                .then(|| r as usize * img.width + c as usize)
        })
}

/// Finds the support plane and the objects of a view (module docs).
fn prepare<'a>(
    img: &'a RangeImage,
    h: &Hierarchy,
    p: &GraspParams,
    d: &mut GraspDiagnostics,
) -> Option<GraspView<'a>> {
    let (w, hgt) = (img.width, img.height);
    let points: Vec<Point3<f64>> = img
        .points
        .iter()
        .zip(&img.valid)
        .map(|(q, &v)| {
            if v && q.coords.iter().all(|x| x.is_finite()) {
                *q
            } else {
                Point3::new(f64::NAN, f64::NAN, f64::NAN)
            }
        })
        .collect();
    let index = KdIndex::build(&points).ok()?;
    let valid = |i: usize| points[i].x.is_finite();
    // Support: the largest planar surface touching the image border.
    let margin = 1.5 * h.texlets.grid.spacing_px;
    let mut support = None;
    if let Some(sl) = &h.surfaces {
        let mut order: Vec<usize> = (0..sl.surfaces.len()).collect();
        order.sort_by_key(|&i| std::cmp::Reverse(sl.surfaces[i].texlet_count));
        for i in order {
            let px: Vec<usize> = surface_pixels(h, img, i).collect();
            let touches = px.iter().any(|&q| {
                let (c, r) = ((q % w) as f64, (q / w) as f64);
                c < margin
                    || r < margin
                    || c > w as f64 - 1.0 - margin
                    || r > hgt as f64 - 1.0 - margin
            });
            if !touches {
                continue;
            }
            let pts: Vec<Point3<f64>> = px
                .iter()
                .filter(|&&q| valid(q))
                .map(|&q| points[q])
                .collect();
            if let Some((c, mut n, rms)) = plane_fit(&pts) {
                if rms <= p.support_max_rms_m {
                    if n.dot(&img.sensor.toward_sensor(&c)) < 0.0 {
                        n = -n;
                    }
                    support = Some((i, c, UnitVector3::new_normalize(n)));
                }
            }
            break;
        }
    }
    let mut is_support = vec![false; w * hgt];
    if let Some((i, c, n)) = &support {
        d.support_surface = Some(*i);
        d.support_plane = Some((*c, *n));
        for (k, s) in is_support.iter_mut().enumerate() {
            if valid(k) && (points[k] - c).dot(&n.into_inner()).abs() <= p.support_tolerance_m {
                *s = true;
            }
        }
        d.support_points = is_support.iter().filter(|&&s| s).count();
    }
    // Objects: connected components of the other points.
    let mut object_of_pixel = vec![usize::MAX; w * hgt];
    let mut objects = Vec::new();
    let mut comp = vec![usize::MAX; w * hgt];
    let mut ncomp = 0;
    let mut stack = Vec::new();
    for start in 0..w * hgt {
        if !valid(start) || is_support[start] || comp[start] != usize::MAX {
            continue;
        }
        let mut members = vec![start];
        comp[start] = ncomp;
        stack.push(start);
        while let Some(q) = stack.pop() {
            let (c, r) = (q % w, q / w);
            let nbs = [
                (c > 0).then(|| q - 1),
                (c + 1 < w).then(|| q + 1),
                (r > 0).then(|| q - w),
                (r + 1 < hgt).then(|| q + w),
            ];
            for nb in nbs.into_iter().flatten() {
                if valid(nb)
                    && !is_support[nb]
                    && comp[nb] == usize::MAX
                    && (points[nb] - points[q]).norm() <= p.component_jump_m
                {
                    comp[nb] = ncomp;
                    members.push(nb);
                    stack.push(nb);
                }
            }
        }
        ncomp += 1;
        if members.len() >= p.min_object_points {
            for &m in &members {
                object_of_pixel[m] = objects.len();
            }
            objects.push(members);
        }
    }
    d.objects = objects.len();
    Some(GraspView {
        img,
        object_of_pixel,
        objects,
        support: support.map(|(_, c, n)| (c, n)),
        index,
        points,
    })
}

/// The surfaces worth grasping: off the support, with enough texlets, on an object.
/// Returns `(surface index, object)`.
pub(crate) fn graspable_surfaces(
    h: &Hierarchy,
    view: &GraspView<'_>,
    p: &GraspParams,
    support: Option<usize>,
) -> Vec<(usize, usize)> {
    let Some(sl) = &h.surfaces else {
        return Vec::new();
    };
    (0..sl.surfaces.len())
        .filter(|&i| Some(i) != support && sl.surfaces[i].texlet_count >= p.min_surface_texlets)
        .filter_map(|i| {
            let px: Vec<usize> = surface_pixels(h, view.img, i).collect();
            let o = view.object_of(px.iter().copied())?;
            // At least half of the surface's texlets on that object.
            let on = px.iter().filter(|&&q| view.object_of_pixel[q] == o).count();
            (2 * on >= px.len()).then_some((i, o))
        })
        .collect()
}

/// Proposes grasps on a view from its ECV hierarchy, places them on the view's points and
/// scores them (module docs).
///
/// A view with no surface large enough to grasp gives an empty list and a reason.
///
/// # Errors
/// [`RecognizeError::InvalidParameter`] for bad parameters or a hierarchy built without
/// surfaces; [`RecognizeError::Grasp`] when the hierarchy does not belong to the image.
///
/// # Example
/// ```
/// use marr_ecv::{build_hierarchy, EcvLevel, EcvParams};
/// use marr_geom::{PinholeIntrinsics, Point3, RangeImage, SensorModel};
/// use marr_recognize::grasp::{grasp_hypotheses, GraspParams};
/// // A plane filling the view: nothing to grasp.
/// let k = PinholeIntrinsics { fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5 };
/// let mut img = RangeImage::new(160, 120, SensorModel::Pinhole(k));
/// for r in 0..120 {
///     for c in 0..160 {
///         let p = Point3::new((c as f64 - 79.5) / 131.25, (r as f64 - 59.5) / 131.25, 1.0);
///         img.set(r, c, p).unwrap();
///     }
/// }
/// let h = build_hierarchy(&img, &EcvParams::default(), EcvLevel::Surfaces).unwrap();
/// let g = grasp_hypotheses(&img, &h, &GraspParams::default()).unwrap();
/// assert!(g.grasps.is_empty());
/// assert!(g.reason.unwrap().contains("no surface"));
/// ```
pub fn grasp_hypotheses(
    img: &RangeImage,
    h: &Hierarchy,
    params: &GraspParams,
) -> Result<GraspSet, RecognizeError> {
    params.validate()?;
    let t0 = Instant::now();
    let mut d = GraspDiagnostics::default();
    if h.surfaces.is_none() || h.surflings.is_none() {
        return Err(RecognizeError::InvalidParameter {
            name: "hierarchy",
            reason: "grasps need the hierarchy up to surfaces (EcvLevel::Surfaces)".into(),
        });
    }
    if h.texlets.texlets.iter().any(|t| {
        h.texlets.texlets2d.get(t.texlet2d).is_none_or(|t2| {
            t2.pixel[0] >= img.width as f64 + 1.0 || t2.pixel[1] >= img.height as f64 + 1.0
        })
    }) {
        return Err(RecognizeError::Grasp(format!(
            "the hierarchy has texlets outside the {} x {} image: it was built from another frame",
            img.width, img.height
        )));
    }
    let empty = |reason: String, mut d: GraspDiagnostics| {
        d.seconds = t0.elapsed().as_secs_f64();
        GraspSet {
            grasps: Vec::new(),
            reason: Some(reason),
            diagnostics: d,
        }
    };
    if img.valid_count() == 0 {
        return Ok(empty(
            "no surface large enough to grasp: the view has no valid depth".into(),
            d,
        ));
    }
    let Some(view) = prepare(img, h, params, &mut d) else {
        return Ok(empty(
            "no surface large enough to grasp: the view has no finite point".into(),
            d,
        ));
    };
    let surfaces = graspable_surfaces(h, &view, params, d.support_surface);
    d.graspable_surfaces = surfaces.len();
    if surfaces.is_empty() {
        let n = h.surfaces.as_ref().map_or(0, |s| s.surfaces.len());
        return Ok(empty(
            format!(
                "no surface large enough to grasp: {n} surfaces, {} the support plane, none other with {} texlets on an object of {} points or more ({} objects)",
                if d.support_surface.is_some() { "one of them" } else { "none" },
                params.min_surface_texlets,
                params.min_object_points,
                d.objects
            ),
            d,
        ));
    }
    let mut hyps = Vec::new();
    let e = edge::hypotheses(h, &view, params);
    d.edge_hypotheses = e.len();
    hyps.extend(e);
    let s = surface::hypotheses(h, &view, params, &surfaces);
    d.surface_hypotheses = s.len();
    hyps.extend(s);
    let b = boundary::hypotheses(h, &view, params, &surfaces);
    d.boundary_hypotheses = b.len();
    hyps.extend(b);
    if params.gripper == GripperKind::ThreeFinger {
        let t = boundary::three_finger_hypotheses(h, &view, params, &surfaces);
        d.three_finger_hypotheses = t.len();
        hyps.extend(t);
    }
    let mut grasps: Vec<Grasp> = hyps
        .iter()
        .filter_map(|hy| place(hy, &view, params, &mut d))
        .collect();
    grasps.sort_by(|a, b| b.score.total_cmp(&a.score));
    // Keep the best of near-identical grasps.
    let mut kept: Vec<Grasp> = Vec::new();
    for g in grasps {
        let dup = kept.iter().any(|k| {
            k.contacts.len() == g.contacts.len()
                && g.contacts.iter().all(|c| {
                    k.contacts
                        .iter()
                        .any(|q| (q - c).norm() < params.finger_width_m)
                })
        });
        if dup {
            d.duplicates += 1;
        } else if kept.len() < params.max_grasps {
            kept.push(g);
        }
    }
    d.seconds = t0.elapsed().as_secs_f64();
    let reason = kept.is_empty().then(|| {
        format!(
            "no hypothesis survived: {} placed without contacts, {} off any rim facing the finger, {} too narrow or wide for {:.3} m, {} occluded rims, {} normals not antiparallel, {} not force-closed at mu = {}, {} collide",
            d.rejected_no_contact,
            d.rejected_no_rim,
            d.rejected_width,
            params.max_width_m,
            d.rejected_occluded_rim,
            d.rejected_antiparallel,
            d.rejected_force_closure,
            params.friction_mu,
            d.rejected_collision
        )
    });
    Ok(GraspSet {
        grasps: kept,
        reason,
        diagnostics: d,
    })
}

/// A unit vector orthogonal to `n` (any).
pub(crate) fn any_orthogonal(n: &Vector3<f64>) -> Vector3<f64> {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    n.cross(&a).normalize()
}

/// Places one hypothesis on the view (module docs) and scores it.
fn place(
    hy: &Hypothesis,
    view: &GraspView<'_>,
    p: &GraspParams,
    d: &mut GraspDiagnostics,
) -> Option<Grasp> {
    let a = hy.approach.normalize();
    let members = view.objects.get(hy.object)?;
    let mut contacts = Vec::with_capacity(hy.fingers.len());
    for (k, f) in hy.fingers.iter().enumerate() {
        let origin = hy
            .origins
            .as_ref()
            .and_then(|o| o.get(k))
            .copied()
            .unwrap_or(hy.centre);
        // Finger direction in the plane orthogonal to the approach.
        let m = f - a * f.dot(&a);
        if m.norm() < 1e-6 {
            d.rejected_no_contact += 1;
            return None;
        }
        let m = m.normalize();
        let w = m.cross(&a);
        let mut slab = Vec::new();
        for &q in members {
            let r = view.points[q] - origin;
            let (s, t, u) = (r.dot(&m), r.dot(&w), r.dot(&a));
            if s > 0.0 && t.abs() <= p.finger_width_m / 2.0 && u.abs() <= p.approach_window_m {
                slab.push((s, u, q));
            }
        }
        let Some(smax) = slab.iter().map(|x| x.0).max_by(f64::total_cmp) else {
            d.rejected_no_contact += 1;
            return None;
        };
        // Of the points as far out as the extreme (within `contact_tie_m`: a face parallel to
        // the approach), the one nearest `contact_depth_m` past the grasp centre along the
        // approach: on a side face just below a rim rather than on the rim's edge. The cost
        // `|u - depth| + 2 (s_max - s)` keeps a rim contact at the rim's extreme point.
        let Some(&(_, _, q)) = slab
            .iter()
            .filter(|x| x.0 >= smax - p.contact_tie_m)
            .min_by(|x, y| {
                let cost =
                    |z: &(f64, f64, usize)| (z.1 - p.contact_depth_m).abs() + 2.0 * (smax - z.0);
                cost(x).total_cmp(&cost(y))
            })
        else {
            d.rejected_no_contact += 1;
            return None;
        };
        contacts.push((q, m));
    }
    // Normals.
    let mut normals = Vec::with_capacity(contacts.len());
    let mut kinds = Vec::with_capacity(contacts.len());
    for &(q, m) in &contacts {
        let n = view.local_normal(q, p.normal_radius_m).unwrap_or(m);
        if quality::angle(&n, &m) <= p.max_surface_normal_rad {
            normals.push(UnitVector3::new_normalize(n));
            kinds.push(ContactKind::Surface);
        } else {
            // The rim of the proposing surface (normal against the approach) when the local
            // normal is that surface's; else of whatever surface the point is on.
            let plane = if quality::angle(&n, &-a) <= p.max_surface_normal_rad {
                -a
            } else {
                n
            };
            let Some(t) = view.rim_normal(q, &plane, &m, p.rim_radius_m, hy.object) else {
                d.rejected_no_rim += 1;
                return None;
            };
            if quality::angle(&t, &m) > p.max_rim_angle_rad {
                d.rejected_no_rim += 1;
                return None;
            }
            // The rim's outside must not be occluded by something nearer the sensor.
            let c = view.points[q];
            let rng = c.coords.norm();
            for k in 1..=3 {
                let probe = c + t.normalize() * (0.003 * k as f64);
                if let Some(px) = view.pixel_at(&probe) {
                    let pp = view.points[px];
                    if pp.x.is_finite() && pp.coords.norm() < rng - p.component_jump_m {
                        d.rejected_occluded_rim += 1;
                        return None;
                    }
                }
            }
            normals.push(UnitVector3::new_normalize(t));
            kinds.push(ContactKind::Rim);
        }
    }
    let pts: Vec<Point3<f64>> = contacts.iter().map(|&(q, _)| view.points[q]).collect();
    let width = (0..pts.len())
        .flat_map(|i| (i + 1..pts.len()).map(move |j| (i, j)))
        .map(|(i, j)| (pts[i] - pts[j]).norm())
        .fold(0.0, f64::max);
    if width < p.min_width_m || width > p.max_width_m {
        d.rejected_width += 1;
        return None;
    }
    let mu = p.friction_mu;
    let stability = if pts.len() == 2 {
        if quality::angle(&normals[0], &-normals[1].into_inner()) > p.max_antiparallel_rad {
            d.rejected_antiparallel += 1;
            return None;
        }
        let ang = quality::two_finger_angles([&pts[0], &pts[1]], [&normals[0], &normals[1]]);
        let worst = ang[0].max(ang[1]);
        if worst > mu.atan() {
            d.rejected_force_closure += 1;
            return None;
        }
        1.0 - worst / mu.atan()
    } else {
        if !quality::positively_spans(&quality::contact_wrenches(&pts, &normals, mu)) {
            d.rejected_force_closure += 1;
            return None;
        }
        let c = pts.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / pts.len() as f64;
        let worst = pts
            .iter()
            .zip(&normals)
            .map(|(q, n)| quality::angle(&(c - q.coords), &-n.into_inner()))
            .fold(0.0, f64::max);
        (1.0 - worst / std::f64::consts::FRAC_PI_2).max(0.0)
    };
    // Approach orthogonal to the contact line (two fingers) or the contact plane (three).
    let a2 = if pts.len() == 2 {
        let l = (pts[1] - pts[0]).normalize();
        let v = a - l * a.dot(&l);
        if v.norm() < 1e-6 {
            any_orthogonal(&l)
        } else {
            v.normalize()
        }
    } else {
        let n = (pts[1] - pts[0]).cross(&(pts[2] - pts[0]));
        let n = if n.norm() < 1e-12 { a } else { n.normalize() };
        if n.dot(&a) < 0.0 {
            -n
        } else {
            n
        }
    };
    // Clearance.
    let mut free = 0.01f64;
    for (k, &(_, m)) in contacts.iter().enumerate() {
        let b = FingerBox::at_contact(
            &pts[k],
            &m,
            &a2,
            p.finger_gap_m,
            p.finger_thickness_m,
            p.finger_width_m,
            p.finger_length_m,
            p.finger_tip_m,
        );
        let c: FingerClearance =
            quality::finger_clearance(&b, &view.points, &view.index, view.support.as_ref(), 0.01);
        if quality::finger_collides(&c, p.max_points_in_finger) {
            d.rejected_collision += 1;
            return None;
        }
        free = free.min(c.free_m);
    }
    let clearance = 0.5 + 0.5 * (free / 0.01).min(1.0);
    let rim = kinds
        .iter()
        .filter(|k| **k == ContactKind::Rim)
        .fold(1.0, |s, _| s * p.rim_factor);
    let centroid = pts.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / pts.len() as f64;
    let y = {
        let l = pts[1] - pts[0];
        let v = l - a2 * l.dot(&a2);
        if v.norm() < 1e-9 {
            any_orthogonal(&a2)
        } else {
            v.normalize()
        }
    };
    let x = y.cross(&a2);
    let mut pose = Matrix4::identity();
    for r in 0..3 {
        pose[(r, 0)] = x[r];
        pose[(r, 1)] = y[r];
        pose[(r, 2)] = a2[r];
        pose[(r, 3)] = centroid[r];
    }
    let w = view.img.width;
    Some(Grasp {
        grasp_type: hy.grasp_type,
        contact_pixels: contacts.iter().map(|&(q, _)| [q % w, q / w]).collect(),
        contacts: pts,
        contact_normals: normals,
        contact_kinds: kinds,
        approach: UnitVector3::new_normalize(a2),
        width,
        gripper_pose: pose,
        score: stability * clearance * rim,
        stability,
        clearance,
        free_m: free,
        source: hy.source.clone(),
        object: hy.object,
    })
}
