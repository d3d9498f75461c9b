//! Organised range images: an H x W grid of 3D points with validity and a sensor model.

use crate::{Aabb, GeomError, PointCloud, Rgba, ScalarField};
use nalgebra::{Isometry3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Scalar-field names that hold a range image's normals, per axis: PCD's `normal_x` and
/// PLY's `nx` ([`RangeImage::normal_field_indices`]).
pub const NORMAL_FIELD_NAMES: [[&str; 3]; 2] =
    [["normal_x", "normal_y", "normal_z"], ["nx", "ny", "nz"]];

/// Pinhole camera intrinsics in pixels (OpenCV convention: pixel centres at integer
/// coordinates, `u = fx * x / z + cx`, `v = fy * y / z + cy`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeIntrinsics {
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point column (pixels).
    pub cx: f64,
    /// Principal point row (pixels).
    pub cy: f64,
}

impl PinholeIntrinsics {
    /// PrimeSense / Kinect v1 default (Open3D's `PrimeSenseDefault`): 525, 525, 319.5, 239.5.
    pub const PRIMESENSE: PinholeIntrinsics = PinholeIntrinsics {
        fx: 525.0,
        fy: 525.0,
        cx: 319.5,
        cy: 239.5,
    };
}

/// How the pixels of a [`RangeImage`] relate to rays in the sensor frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum SensorModel {
    /// Perspective camera; each pixel stores a point on its ray.
    Pinhole(PinholeIntrinsics),
    /// Parallel projection along +z: pixel (row, col) looks along the ray through
    /// `(x0 + col * dx, y0 + row * dy, *)` (metres).
    Orthographic {
        /// x of column 0 (metres).
        x0: f64,
        /// y of row 0 (metres).
        y0: f64,
        /// Column spacing (metres, non-zero).
        dx: f64,
        /// Row spacing (metres, non-zero).
        dy: f64,
    },
    /// A scanner with its own calibration that marr does not model in closed form (the
    /// Cyberware scans of the Stanford repository, for example). Points are stored per pixel;
    /// pixel -> point works by look-up, point -> pixel is unavailable.
    Scanner {
        /// Free-form description (scanner name, `obj_info` lines).
        description: String,
    },
}

impl SensorModel {
    /// Whether this is a Cyberware range grid, as the Stanford range PLYs mark theirs
    /// (`obj_info is_cyberware_data 1`): a [`SensorModel::Scanner`] whose description has a
    /// line whose last two whitespace-separated tokens are `is_cyberware_data` and `1`. Such
    /// a scanner looks along `-z` from far away (measured on `bun000.ply`: the reconstructed
    /// bunny's outward normals at the scan's points average `+z`).
    ///
    /// Accepted lines: `is_cyberware_data 1` (the PLY reader keeps `obj_info` lines without
    /// the keyword), `obj_info is_cyberware_data 1`, any spaces or tabs between the tokens
    /// and a trailing `\r`. Rejected: `is_cyberware_data 0`, `is_cyberware_data 10`,
    /// `is_cyberware_data 1 x`, `my_is_cyberware_data 1`, the two tokens on different lines,
    /// and every other sensor model. This is the one test of a Cyberware scan in marr (the
    /// normal sign, `marr merge`'s viewpoint rule, triangulation and recognition use it).
    pub fn is_cyberware(&self) -> bool {
        matches!(self, SensorModel::Scanner { description } if description.lines().any(|l| {
            let mut t = l.split_whitespace().rev();
            t.next() == Some("1") && t.next() == Some("is_cyberware_data")
        }))
    }

    /// The direction from the sensor-frame point `p` toward the sensor (not normalised;
    /// zero only for a pinhole point at the origin): the one rule every normal orientation
    /// follows. `-p` for a pinhole and for a scanner at the origin (the default for scanner
    /// grids: PCD viewpoints, lidar), `-z` for parallel rays along `+z` (orthographic),
    /// `+z` for a Cyberware grid ([`SensorModel::is_cyberware`]).
    pub fn toward_sensor(&self, p: &Point3<f64>) -> Vector3<f64> {
        match self {
            SensorModel::Orthographic { .. } => -Vector3::z(),
            s if s.is_cyberware() => Vector3::z(),
            _ => -p.coords,
        }
    }

    /// The pixel coordinates `(u = column, v = row)` of a sensor-frame point, if the model is
    /// invertible and the point is in front of the sensor.
    pub fn project(&self, p_in_sensor: &Point3<f64>) -> Option<Point2<f64>> {
        match self {
            SensorModel::Pinhole(k) => (p_in_sensor.z > 0.0).then(|| {
                Point2::new(
                    k.fx * p_in_sensor.x / p_in_sensor.z + k.cx,
                    k.fy * p_in_sensor.y / p_in_sensor.z + k.cy,
                )
            }),
            SensorModel::Orthographic { x0, y0, dx, dy } => Some(Point2::new(
                (p_in_sensor.x - x0) / dx,
                (p_in_sensor.y - y0) / dy,
            )),
            SensorModel::Scanner { .. } => None,
        }
    }

    /// The sensor-frame point at pixel `(u, v)` with depth `z` (metres along the optical axis),
    /// if the model has closed-form rays.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> Option<Point3<f64>> {
        match self {
            SensorModel::Pinhole(k) => {
                Some(Point3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z))
            }
            SensorModel::Orthographic { x0, y0, dx, dy } => {
                Some(Point3::new(x0 + u * dx, y0 + v * dy, z))
            }
            SensorModel::Scanner { .. } => None,
        }
    }

    /// A short name: `pinhole`, `orthographic` or `scanner`.
    pub fn kind(&self) -> &'static str {
        match self {
            SensorModel::Pinhole(_) => "pinhole",
            SensorModel::Orthographic { .. } => "orthographic",
            SensorModel::Scanner { .. } => "scanner",
        }
    }
}

/// An organised grid of 3D points in the sensor frame (the 2.5-D sketch).
///
/// Pixel `(row, col)` is stored at index `row * width + col`. Invalid pixels (no return) have
/// `valid[i] == false` and a NaN point. Points are metres in the sensor frame;
/// `world_from_sensor` places the sensor in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// Row-major sensor-frame points (metres); NaN where invalid.
    pub points: Vec<Point3<f64>>,
    /// Row-major validity mask.
    pub valid: Vec<bool>,
    /// How pixels map to rays.
    pub sensor: SensorModel,
    /// Pose of the sensor in the world.
    pub world_from_sensor: Isometry3<f64>,
    /// Optional per-pixel colours.
    pub colors: Option<Vec<Rgba>>,
    /// Optional per-pixel labels (ground-truth surface or segment ids; 0 = none).
    pub labels: Option<Vec<u32>>,
    /// Further per-pixel scalars (intensity, confidence, ...).
    pub scalars: Vec<ScalarField>,
}

fn nan_point() -> Point3<f64> {
    Point3::new(f64::NAN, f64::NAN, f64::NAN)
}

fn finite(p: &Point3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Lines fitted over an organised grid ([`RangeImage::grid_lines`]).
struct GridLines {
    /// `(slope, offset)` of the value against the column.
    col: (f64, f64),
    /// `(slope, offset)` of the value against the row.
    row: (f64, f64),
    /// `(row, col, a, b)` of every pixel fitted.
    samples: Vec<(usize, usize, f64, f64)>,
}

impl GridLines {
    /// The largest distance (pixels) of a pixel from where the lines put it.
    fn worst_px(&self) -> f64 {
        let ((su, ou), (sv, ov)) = (self.col, self.row);
        self.samples.iter().fold(0.0f64, |m, &(r, c, a, b)| {
            m.max(((a - ou) / su - c as f64).abs())
                .max(((b - ov) / sv - r as f64).abs())
        })
    }
}

impl RangeImage {
    /// An image of `width x height` invalid pixels.
    pub fn new(width: usize, height: usize, sensor: SensorModel) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            points: vec![nan_point(); n],
            valid: vec![false; n],
            sensor,
            world_from_sensor: Isometry3::identity(),
            colors: None,
            labels: None,
            scalars: Vec::new(),
        }
    }

    /// An image from row-major points; a pixel is valid when its point is finite.
    ///
    /// # Errors
    /// [`GeomError::LengthMismatch`] unless `points.len() == width * height`.
    pub fn from_points(
        width: usize,
        height: usize,
        points: Vec<Point3<f64>>,
        sensor: SensorModel,
    ) -> Result<Self, GeomError> {
        if points.len() != width * height {
            return Err(GeomError::LengthMismatch {
                what: "range image points".into(),
                expected: width * height,
                got: points.len(),
            });
        }
        let valid: Vec<bool> = points.iter().map(finite).collect();
        let points = points
            .into_iter()
            .zip(&valid)
            .map(|(p, &v)| if v { p } else { nan_point() })
            .collect();
        Ok(Self {
            points,
            valid,
            ..Self::new(width, height, sensor)
        })
    }

    /// Back-projects a row-major depth map (metres along the optical axis; `<= 0` or
    /// non-finite = no return) through `sensor`.
    ///
    /// # Errors
    /// [`GeomError::LengthMismatch`] on a wrong length, [`GeomError::InvalidParameter`] for a
    /// sensor model without closed-form rays.
    ///
    /// # Example
    /// ```
    /// use marr_geom::{PinholeIntrinsics, RangeImage, SensorModel};
    /// let k = PinholeIntrinsics { fx: 2.0, fy: 2.0, cx: 0.5, cy: 0.5 };
    /// let img = RangeImage::from_depth(2, 2, &[1.0, 1.0, 0.0, 1.0], SensorModel::Pinhole(k)).unwrap();
    /// assert_eq!(img.valid_count(), 3);
    /// ```
    pub fn from_depth(
        width: usize,
        height: usize,
        depth: &[f64],
        sensor: SensorModel,
    ) -> Result<Self, GeomError> {
        if depth.len() != width * height {
            return Err(GeomError::LengthMismatch {
                what: "depth map".into(),
                expected: width * height,
                got: depth.len(),
            });
        }
        if sensor.unproject(0.0, 0.0, 1.0).is_none() {
            return Err(GeomError::InvalidParameter {
                name: "sensor",
                reason: "depth maps need a pinhole or orthographic model".into(),
            });
        }
        let mut img = Self::new(width, height, sensor);
        for (i, &z) in depth.iter().enumerate() {
            if z.is_finite() && z > 0.0 {
                let (r, c) = (i / width, i % width);
                if let Some(p) = img.sensor.unproject(c as f64, r as f64, z) {
                    img.points[i] = p;
                    img.valid[i] = true;
                }
            }
        }
        Ok(img)
    }

    /// The median distance between horizontally adjacent and between vertically adjacent
    /// valid pixels, the larger of the two (metres): the grid's pixel footprint. `None`
    /// without two adjacent valid pixels.
    pub fn neighbour_spacing(&self) -> Option<f64> {
        let (w, h) = (self.width, self.height);
        let med = |dr: usize, dc: usize| -> Option<f64> {
            let mut d: Vec<f64> = Vec::new();
            for r in 0..h.saturating_sub(dr) {
                for c in 0..w.saturating_sub(dc) {
                    let (i, j) = (r * w + c, (r + dr) * w + c + dc);
                    if self.valid[i] && self.valid[j] {
                        let v = (self.points[i] - self.points[j]).norm();
                        if v.is_finite() && v > 0.0 {
                            d.push(v);
                        }
                    }
                }
            }
            if d.is_empty() {
                return None;
            }
            let k = d.len() / 2;
            Some(*d.select_nth_unstable_by(k, f64::total_cmp).1)
        };
        match (med(0, 1), med(1, 0)) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// Resamples points seen by a sensor with parallel rays along `+z` (sensor at `z = -∞`)
    /// on a regular orthographic grid of `spacing_m` (metres): the nearest point (smallest
    /// `z`) wins each cell. For range grids whose rows and columns are not straight lines in
    /// `x` and `y` (a line-scanning triangulation scanner such as the Cyberware of the
    /// Stanford scans: `x` follows the column, `y` bends with the depth), so that the view
    /// gets an exact projection. The spacing grows (and the grid shrinks) so that neither
    /// side exceeds `max_side_px`.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] for a spacing that is not positive and finite or when
    /// fewer than 3 points are finite.
    pub fn resample_orthographic(
        points: &[Point3<f64>],
        spacing_m: f64,
        max_side_px: usize,
    ) -> Result<Self, GeomError> {
        if !(spacing_m.is_finite() && spacing_m > 0.0) {
            return Err(GeomError::InvalidParameter {
                name: "spacing_m",
                reason: format!("{spacing_m} is not a positive length"),
            });
        }
        let pts: Vec<&Point3<f64>> = points.iter().filter(|p| finite(p)).collect();
        if pts.len() < 3 {
            return Err(GeomError::InvalidParameter {
                name: "points",
                reason: format!("{} finite points; at least 3 are needed", pts.len()),
            });
        }
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &pts {
            (x0, x1, y0, y1) = (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y));
        }
        let side = max_side_px.max(8) as f64;
        let d = spacing_m.max((x1 - x0).max(y1 - y0) / (side - 1.0));
        let w = ((x1 - x0) / d).floor() as usize + 1;
        let h = ((y1 - y0) / d).floor() as usize + 1;
        let mut img = Self::new(
            w,
            h,
            SensorModel::Orthographic {
                x0,
                y0,
                dx: d,
                dy: d,
            },
        );
        for p in pts {
            let c = (((p.x - x0) / d).round() as usize).min(w - 1);
            let r = (((p.y - y0) / d).round() as usize).min(h - 1);
            let i = r * w + c;
            if !img.valid[i] || p.z < img.points[i].z {
                img.points[i] = *p;
                img.valid[i] = true;
            }
        }
        Ok(img)
    }

    /// Projects an unorganised sensor-frame cloud (sensor at the origin looking along `+z`,
    /// every point with `z > 0`) through a virtual pinhole whose focal length makes the
    /// cloud's angular extent span `size_px` pixels on its longer side; the nearest point
    /// wins each pixel. The focal length is chosen so that the median point lands about one
    /// pixel from its neighbours (at most `size_px`), so the grid has few holes. Used to
    /// give recognition a range image when a query comes as a bare cloud.
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] when fewer than 3 points have `z > 0` or the points
    /// span no angle.
    pub fn from_unorganised(points: &[Point3<f64>], size_px: usize) -> Result<Self, GeomError> {
        let front: Vec<&Point3<f64>> = points.iter().filter(|p| finite(p) && p.z > 0.0).collect();
        if front.len() < 3 {
            return Err(GeomError::InvalidParameter {
                name: "points",
                reason: format!(
                    "{} of {} points lie in front of the sensor (z > 0); an unorganised query must be in the sensor frame (sensor at the origin looking along +z)",
                    front.len(),
                    points.len()
                ),
            });
        }
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &front {
            let (u, v) = (p.x / p.z, p.y / p.z);
            u0 = u0.min(u);
            u1 = u1.max(u);
            v0 = v0.min(v);
            v1 = v1.max(v);
        }
        let span = (u1 - u0).max(v1 - v0);
        if !(span.is_finite() && span > 0.0) {
            return Err(GeomError::InvalidParameter {
                name: "points",
                reason: "the points span no angle from the origin".into(),
            });
        }
        // About one point per pixel: side = sqrt(points * aspect), at most size_px.
        let aspect = ((u1 - u0) / (v1 - v0).max(1e-12)).clamp(0.05, 20.0);
        let side_pts = ((front.len() as f64 * aspect.max(1.0 / aspect)).sqrt() * 0.7).max(8.0);
        let side = side_pts.min(size_px.max(8) as f64);
        let f = (side - 1.0) / span;
        let w = (((u1 - u0) * f).ceil() as usize + 1).max(1);
        let h = (((v1 - v0) * f).ceil() as usize + 1).max(1);
        let k = PinholeIntrinsics {
            fx: f,
            fy: f,
            cx: -u0 * f,
            cy: -v0 * f,
        };
        let mut img = Self::new(w, h, SensorModel::Pinhole(k));
        for p in front {
            let c = ((p.x / p.z) * f + k.cx).round();
            let r = ((p.y / p.z) * f + k.cy).round();
            if c < 0.0 || r < 0.0 || c >= w as f64 || r >= h as f64 {
                continue;
            }
            let i = r as usize * w + c as usize;
            if !img.valid[i] || p.z < img.points[i].z {
                img.points[i] = *p;
                img.valid[i] = true;
            }
        }
        Ok(img)
    }

    /// Number of pixels (`width * height`).
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Whether the grid has no pixel.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row-major index of `(row, col)`.
    #[inline]
    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.width + col
    }

    /// The point at `(row, col)` if that pixel is inside the grid and valid.
    #[inline]
    pub fn get(&self, row: usize, col: usize) -> Option<Point3<f64>> {
        if row < self.height && col < self.width {
            let i = self.index(row, col);
            self.valid[i].then(|| self.points[i])
        } else {
            None
        }
    }

    /// Sets pixel `(row, col)` to `p` (valid if finite).
    ///
    /// # Errors
    /// [`GeomError::InvalidParameter`] if the pixel is outside the grid.
    pub fn set(&mut self, row: usize, col: usize, p: Point3<f64>) -> Result<(), GeomError> {
        if row >= self.height || col >= self.width {
            return Err(GeomError::InvalidParameter {
                name: "pixel",
                reason: format!("({row}, {col}) outside {}x{}", self.height, self.width),
            });
        }
        let i = self.index(row, col);
        self.valid[i] = finite(&p);
        self.points[i] = if self.valid[i] { p } else { nan_point() };
        Ok(())
    }

    /// Number of valid pixels.
    pub fn valid_count(&self) -> usize {
        self.valid.iter().filter(|&&v| v).count()
    }

    /// Depth (sensor-frame z, metres) of each pixel, NaN where invalid.
    pub fn depth_map(&self) -> Vec<f64> {
        self.points
            .iter()
            .zip(&self.valid)
            .map(|(p, &v)| if v { p.z } else { f64::NAN })
            .collect()
    }

    /// The pixel `(u = col, v = row)` a sensor-frame point projects to, through the sensor
    /// model; `None` for a [`SensorModel::Scanner`] or a point behind a pinhole camera.
    pub fn pixel_of(&self, p_in_sensor: &Point3<f64>) -> Option<Point2<f64>> {
        self.sensor.project(p_in_sensor)
    }

    /// Bounding box of the valid points (sensor frame).
    pub fn bounding_box(&self) -> Option<Aabb> {
        Aabb::from_points(
            self.points
                .iter()
                .zip(&self.valid)
                .filter(|(_, &v)| v)
                .map(|(p, _)| p),
        )
    }

    /// Flattens the valid pixels into a cloud in the sensor frame, keeping colours, labels,
    /// scalars and each point's pixel index (`pixel_of_point`); normal fields
    /// ([`RangeImage::normal_field_indices`]) become the cloud's normals; `viewpoint` is set
    /// to `world_from_sensor`.
    pub fn to_cloud(&self) -> PointCloud {
        let idx: Vec<usize> = (0..self.len()).filter(|&i| self.valid[i]).collect();
        let normal_fields = self.normal_field_indices();
        PointCloud {
            points: idx.iter().map(|&i| self.points[i]).collect(),
            normals: self.normals().map(|n| idx.iter().map(|&i| n[i]).collect()),
            colors: self
                .colors
                .as_ref()
                .map(|c| idx.iter().map(|&i| c[i]).collect()),
            labels: self
                .labels
                .as_ref()
                .map(|l| idx.iter().map(|&i| l[i]).collect()),
            scalars: self
                .scalars
                .iter()
                .enumerate()
                .filter(|(k, _)| !normal_fields.is_some_and(|f| f.contains(k)))
                .map(|(_, s)| ScalarField {
                    name: s.name.clone(),
                    kind: s.kind,
                    values: idx.iter().map(|&i| s.values[i]).collect(),
                })
                .collect(),
            viewpoint: Some(self.world_from_sensor),
            pixel_of_point: Some(idx.iter().map(|&i| i as u32).collect()),
        }
    }

    /// Indices into [`RangeImage::scalars`] of the three fields that hold per-pixel normals:
    /// [`NORMAL_FIELD_NAMES`] (`normal_x/y/z` as PCD writes them, or PLY's `nx/ny/nz`). A
    /// range image has no normal array; readers and [`RangeImage::set_normals`] keep normals
    /// in these fields so the grid survives a round trip.
    pub fn normal_field_indices(&self) -> Option<[usize; 3]> {
        let find = |axis: usize| {
            self.scalars.iter().position(|s| {
                NORMAL_FIELD_NAMES.iter().any(|names| names[axis] == s.name)
                    && s.values.len() == self.len()
            })
        };
        Some([find(0)?, find(1)?, find(2)?])
    }

    /// Per-pixel normals (sensor frame, unit; NaN where a pixel has none), read from the
    /// normal fields ([`RangeImage::normal_field_indices`]); `None` when there are none.
    pub fn normals(&self) -> Option<Vec<Vector3<f64>>> {
        let [a, b, c] = self.normal_field_indices()?;
        let (x, y, z) = (
            &self.scalars[a].values,
            &self.scalars[b].values,
            &self.scalars[c].values,
        );
        Some(
            (0..self.len())
                .map(|i| Vector3::new(x[i], y[i], z[i]))
                .collect(),
        )
    }

    /// Stores per-pixel normals (one per pixel, sensor frame; NaN for none) as the `f32`
    /// fields `normal_x`, `normal_y`, `normal_z`, replacing normal fields already present.
    ///
    /// # Errors
    /// [`GeomError::LengthMismatch`] unless there is one normal per pixel.
    pub fn set_normals(&mut self, normals: &[Vector3<f64>]) -> Result<(), GeomError> {
        if normals.len() != self.len() {
            return Err(GeomError::LengthMismatch {
                what: "normals".into(),
                expected: self.len(),
                got: normals.len(),
            });
        }
        while let Some(f) = self.normal_field_indices() {
            let mut f = f;
            f.sort_unstable();
            for k in f.into_iter().rev() {
                self.scalars.remove(k);
            }
        }
        for (axis, name) in ["normal_x", "normal_y", "normal_z"].into_iter().enumerate() {
            self.scalars.push(ScalarField::new(
                name,
                normals.iter().map(|n| n[axis]).collect(),
            ));
        }
        Ok(())
    }

    /// Checks array lengths and that invalid pixels hold NaN and valid ones finite points.
    ///
    /// # Errors
    /// [`GeomError::LengthMismatch`] or [`GeomError::NonFinite`].
    pub fn validate(&self) -> Result<(), GeomError> {
        let n = self.len();
        let check = |what: &str, got: usize| {
            if got != n {
                Err(GeomError::LengthMismatch {
                    what: what.into(),
                    expected: n,
                    got,
                })
            } else {
                Ok(())
            }
        };
        check("points", self.points.len())?;
        check("valid", self.valid.len())?;
        if let Some(c) = &self.colors {
            check("colors", c.len())?;
        }
        if let Some(l) = &self.labels {
            check("labels", l.len())?;
        }
        for s in &self.scalars {
            check(&s.name, s.values.len())?;
        }
        for (i, (p, &v)) in self.points.iter().zip(&self.valid).enumerate() {
            if v && !finite(p) {
                return Err(GeomError::NonFinite { index: i });
            }
        }
        Ok(())
    }

    /// The orthographic grid an organised cloud was made with, recovered from its points:
    /// for parallel rays along `z`, `x = x0 + col dx` and `y = y0 + row dy` exactly (two
    /// straight-line least-squares fits over the valid pixels). `None` unless at least 100
    /// valid pixels span at least 2 rows and columns, both spacings are non-zero and every
    /// valid pixel lies within `max_residual_px` (pixels) of its fitted position. `marr
    /// scan --sensor ortho` writes such PCDs.
    pub fn fit_orthographic(&self, max_residual_px: f64) -> Option<SensorModel> {
        let g = self.grid_lines(|p| Some((p.x, p.y)))?;
        let ((dx, x0), (dy, y0)) = (g.col, g.row);
        (g.worst_px() <= max_residual_px).then_some(SensorModel::Orthographic { x0, y0, dx, dy })
    }

    /// The pinhole intrinsics an organised cloud was made with, recovered from its points:
    /// for a pinhole `x / z = (col - cx) / fx` and `y / z = (row - cy) / fy` exactly, so
    /// two straight-line least-squares fits over the valid pixels give `fx, cx` and
    /// `fy, cy`. `None` unless at least 100 valid pixels with `z > 0` span at least 2
    /// rows and columns, both focal lengths are positive and finite, and every valid
    /// pixel lies within `max_residual_px` (pixels) of its fitted position.
    ///
    /// Organised PCDs carry no intrinsics; PCL's Kinect frames fit 525 / 320 / 240 to
    /// 0.0002 px, its stereo table scene 964.4 / 319.8 / 223.4 to 0.02 px.
    pub fn fit_pinhole(&self, max_residual_px: f64) -> Option<PinholeIntrinsics> {
        let g = self.grid_lines(|p| (p.z > 0.0).then(|| (p.x / p.z, p.y / p.z)))?;
        let (fx, fy) = (1.0 / g.col.0, 1.0 / g.row.0);
        if !(fx > 0.0 && fy > 0.0) {
            return None;
        }
        let k = PinholeIntrinsics {
            fx,
            fy,
            cx: -g.col.1 * fx,
            cy: -g.row.1 * fy,
        };
        (g.worst_px() <= max_residual_px).then_some(k)
    }

    /// Straight lines `a = slope col + offset` and `b = slope row + offset` fitted by least
    /// squares over the valid pixels with finite points, `(a, b) = map(point)` (skipped
    /// where `map` gives `None`). `None` with fewer than 100 pixels, fewer than 2 rows or
    /// columns, or a zero or non-finite slope.
    fn grid_lines(&self, map: impl Fn(&Point3<f64>) -> Option<(f64, f64)>) -> Option<GridLines> {
        let (w, h) = (self.width, self.height);
        if self.points.len() != w * h || self.valid.len() != w * h {
            return None;
        }
        // Sums (t, y, t^2, t y, 1) of the two lines (t = col or row).
        let mut acc = [[0.0f64; 5]; 2];
        let mut samples = Vec::new();
        let (mut rmin, mut rmax, mut cmin, mut cmax) = (usize::MAX, 0, usize::MAX, 0);
        for (i, p) in self.points.iter().enumerate() {
            if !self.valid[i] || !p.coords.iter().all(|x| x.is_finite()) {
                continue;
            }
            let Some((a, b)) = map(p).filter(|(a, b)| a.is_finite() && b.is_finite()) else {
                continue;
            };
            let (r, c) = (i / w, i % w);
            for (k, (t, y)) in [(c as f64, a), (r as f64, b)].into_iter().enumerate() {
                acc[k][0] += t;
                acc[k][1] += y;
                acc[k][2] += t * t;
                acc[k][3] += t * y;
                acc[k][4] += 1.0;
            }
            (rmin, rmax, cmin, cmax) = (rmin.min(r), rmax.max(r), cmin.min(c), cmax.max(c));
            samples.push((r, c, a, b));
        }
        if samples.len() < 100 || rmax < rmin + 1 || cmax < cmin + 1 {
            return None;
        }
        let line = |s: &[f64; 5]| -> Option<(f64, f64)> {
            let det = s[4] * s[2] - s[0] * s[0];
            if det.is_nan() || det == 0.0 {
                return None;
            }
            let slope = (s[4] * s[3] - s[0] * s[1]) / det;
            (slope.is_finite() && slope != 0.0).then(|| (slope, (s[1] - slope * s[0]) / s[4]))
        };
        Some(GridLines {
            col: line(&acc[0])?,
            row: line(&acc[1])?,
            samples,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyberware_scans_are_told_by_their_last_two_tokens() {
        let scanner = |d: &str| SensorModel::Scanner {
            description: d.into(),
        };
        for yes in [
            "is_cyberware_data 1",
            "obj_info is_cyberware_data 1",
            "num_cols 512\nis_cyberware_data\t 1\r\nnum_rows 400",
        ] {
            assert!(scanner(yes).is_cyberware(), "{yes:?} is a Cyberware scan");
        }
        for no in [
            "is_cyberware_data 0",
            "is_cyberware_data 10",
            "is_cyberware_data 1 x",
            "my_is_cyberware_data 1",
            "is_cyberware_data\n1",
            "",
        ] {
            assert!(
                !scanner(no).is_cyberware(),
                "{no:?} is not a Cyberware scan"
            );
        }
        assert!(!SensorModel::Pinhole(PinholeIntrinsics::PRIMESENSE).is_cyberware());
    }

    /// A bent grid (y not linear in the row, as a line scanner's) with a nearer and a farther
    /// layer: the resampled image keeps the nearer points, and every valid pixel projects
    /// back within half a pixel of itself.
    #[test]
    fn orthographic_resampling_keeps_the_nearest_point_and_projects_exactly() {
        let mut pts = Vec::new();
        for r in 0..60 {
            for c in 0..80 {
                let (x, y) = (c as f64 * 0.0005, (r as f64 * 0.0007).powf(1.1));
                pts.push(Point3::new(x, y, 0.3 + 0.1 * x));
                pts.push(Point3::new(x, y, 0.5));
            }
        }
        pts.push(Point3::new(f64::NAN, 0.0, 0.0));
        let img = RangeImage::resample_orthographic(&pts, 0.0007, 4096).unwrap();
        assert!(img.valid_count() > 1000);
        for (i, p) in img.points.iter().enumerate() {
            if !img.valid[i] {
                continue;
            }
            assert!(p.z < 0.4, "the nearer layer wins");
            let uv = img.sensor.project(p).unwrap();
            let (c, r) = ((i % img.width) as f64, (i / img.width) as f64);
            assert!((uv.x - c).abs() <= 0.5 + 1e-9 && (uv.y - r).abs() <= 0.5 + 1e-9);
        }
        let grid = RangeImage::resample_orthographic(&pts, 0.0007, 4096).unwrap();
        let sp = grid.neighbour_spacing().unwrap();
        assert!((sp - 0.0007).abs() < 0.0002, "footprint {sp}");
        let small = RangeImage::resample_orthographic(&pts, 1e-6, 64).unwrap();
        assert!(small.width <= 64 && small.height <= 64, "side capped");
        assert!(RangeImage::resample_orthographic(&pts, 0.0, 64).is_err());
        assert!(RangeImage::resample_orthographic(&pts[..2], 0.001, 64).is_err());
    }

    #[test]
    fn pinhole_intrinsics_are_recovered_from_an_organised_cloud() {
        let k = PinholeIntrinsics {
            fx: 964.36,
            fy: 960.0,
            cx: 319.8,
            cy: 223.4,
        };
        let (w, h) = (64, 48);
        let depth: Vec<f64> = (0..w * h)
            .map(|i| {
                if i % 7 == 0 {
                    0.0
                } else {
                    1.0 + 0.002 * (i % 13) as f64
                }
            })
            .collect();
        let mut img = RangeImage::from_depth(w, h, &depth, SensorModel::Pinhole(k)).unwrap();
        img.sensor = SensorModel::Scanner {
            description: "organised PCD".into(),
        };
        let got = img.fit_pinhole(1e-6).expect("a pinhole");
        for (a, b) in [
            (got.fx, k.fx),
            (got.fy, k.fy),
            (got.cx, k.cx),
            (got.cy, k.cy),
        ] {
            assert!((a - b).abs() < 1e-6 * b.abs(), "fitted {got:?}, true {k:?}");
        }
        // An orthographic grid is not a pinhole: x/z is no straight line in the column.
        let ortho = SensorModel::Orthographic {
            x0: -0.1,
            y0: -0.1,
            dx: 0.003,
            dy: 0.003,
        };
        let o = RangeImage::from_depth(w, h, &depth, ortho).unwrap();
        assert!(
            o.fit_pinhole(0.05).is_none(),
            "orthographic rays fitted as a pinhole"
        );
        match o.fit_orthographic(1e-6) {
            Some(SensorModel::Orthographic { x0, y0, dx, dy }) => {
                for (a, b) in [(x0, -0.1), (y0, -0.1), (dx, 0.003), (dy, 0.003)] {
                    assert!((a - b).abs() < 1e-9, "fitted grid {x0} {y0} {dx} {dy}");
                }
            }
            other => panic!("orthographic grid not recovered: {other:?}"),
        }
        assert!(
            img.fit_orthographic(0.05).is_none(),
            "a pinhole fitted as orthographic"
        );
        // Too few pixels.
        let tiny = RangeImage::from_depth(8, 8, &[1.0; 64], SensorModel::Pinhole(k)).unwrap();
        assert!(tiny.fit_pinhole(0.05).is_none());
    }

    #[test]
    fn pinhole_round_trip() {
        let s = SensorModel::Pinhole(PinholeIntrinsics::PRIMESENSE);
        let p = s.unproject(100.0, 50.0, 2.0).unwrap();
        let uv = s.project(&p).unwrap();
        assert!((uv.x - 100.0).abs() < 1e-12 && (uv.y - 50.0).abs() < 1e-12);
    }

    #[test]
    fn to_cloud_keeps_pixel_index() {
        let s = SensorModel::Orthographic {
            x0: 0.0,
            y0: 0.0,
            dx: 0.1,
            dy: 0.1,
        };
        let img = RangeImage::from_depth(3, 2, &[1.0, f64::NAN, 1.0, 0.0, 2.0, 1.0], s).unwrap();
        let c = img.to_cloud();
        assert_eq!(c.pixel_of_point.unwrap(), vec![0, 2, 4, 5]);
        assert_eq!(c.points[2], Point3::new(0.1, 0.1, 2.0));
    }

    /// Normal fields (PLY's `nx/ny/nz` or `normal_x/y/z`) become the cloud's normals, not
    /// scalars; `set_normals` replaces whichever were there.
    #[test]
    fn normal_fields_become_cloud_normals_and_are_replaced() {
        let s = SensorModel::Orthographic {
            x0: 0.0,
            y0: 0.0,
            dx: 0.1,
            dy: 0.1,
        };
        let mut img = RangeImage::from_depth(2, 1, &[1.0, f64::NAN], s).unwrap();
        assert!(img.normals().is_none() && img.to_cloud().normals.is_none());
        for (name, v) in [("nx", 0.0), ("ny", 0.0), ("nz", -1.0), ("intensity", 7.0)] {
            img.scalars.push(ScalarField::new(name, vec![v, f64::NAN]));
        }
        let c = img.to_cloud();
        assert_eq!(c.normals.unwrap(), vec![Vector3::new(0.0, 0.0, -1.0)]);
        assert_eq!(c.scalars.len(), 1, "only intensity stays a scalar");
        img.set_normals(&[Vector3::x(), Vector3::repeat(f64::NAN)])
            .unwrap();
        let names: Vec<&str> = img.scalars.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["intensity", "normal_x", "normal_y", "normal_z"]);
        assert_eq!(img.to_cloud().normals.unwrap(), vec![Vector3::x()]);
        assert!(img.set_normals(&[Vector3::x()]).is_err());
    }
}
