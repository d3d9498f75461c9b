//! Unorganised point clouds.

use crate::{Aabb, GeomError, Rgba, ScalarField};
use nalgebra::{Isometry3, Point3, Vector3};

/// A set of 3D points with optional per-point attributes.
///
/// Every `Some` attribute array has exactly one entry per point ([`PointCloud::validate`]
/// checks this). Positions are in metres, in the frame named by the producer (a cloud made
/// from a [`crate::RangeImage`] is in the sensor frame and carries the pose in `viewpoint`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Positions (metres).
    pub points: Vec<Point3<f64>>,
    /// Unit normals, or NaN vectors where a normal is undefined.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// RGBA colours.
    pub colors: Option<Vec<Rgba>>,
    /// Integer labels (segment, part or face ids).
    pub labels: Option<Vec<u32>>,
    /// Further named scalars (intensity, curvature, confidence, ...).
    pub scalars: Vec<ScalarField>,
    /// Pose of the sensor that saw the points (`cloud_frame_from_sensor`), if known; PCD's
    /// `VIEWPOINT`.
    pub viewpoint: Option<Isometry3<f64>>,
    /// For a cloud flattened from a range image: the row-major pixel index of each point.
    pub pixel_of_point: Option<Vec<u32>>,
}

impl PointCloud {
    /// A cloud holding only positions.
    ///
    /// # Example
    /// ```
    /// use marr_geom::{PointCloud, Point3};
    /// let c = PointCloud::from_points(vec![Point3::origin(); 3]);
    /// assert_eq!(c.len(), 3);
    /// ```
    pub fn from_points(points: Vec<Point3<f64>>) -> Self {
        Self {
            points,
            ..Default::default()
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks that every attribute array has one entry per point.
    ///
    /// # Errors
    /// [`GeomError::LengthMismatch`] naming the first offending array.
    pub fn validate(&self) -> Result<(), GeomError> {
        let n = self.points.len();
        let check = |what: &str, got: Option<usize>| match got {
            Some(got) if got != n => Err(GeomError::LengthMismatch {
                what: what.to_string(),
                expected: n,
                got,
            }),
            _ => Ok(()),
        };
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("colors", self.colors.as_ref().map(Vec::len))?;
        check("labels", self.labels.as_ref().map(Vec::len))?;
        check("pixel_of_point", self.pixel_of_point.as_ref().map(Vec::len))?;
        for s in &self.scalars {
            check(&s.name, Some(s.values.len()))?;
        }
        Ok(())
    }

    /// Bounding box of the finite points, `None` if there is none.
    pub fn bounding_box(&self) -> Option<Aabb> {
        Aabb::from_points(&self.points)
    }

    /// The scalar field called `name`, if present.
    pub fn scalar(&self, name: &str) -> Option<&ScalarField> {
        self.scalars.iter().find(|s| s.name == name)
    }

    /// Adds or replaces the scalar field of the same name.
    ///
    /// # Errors
    /// [`GeomError::LengthMismatch`] if the field does not have one value per point.
    pub fn set_scalar(&mut self, field: ScalarField) -> Result<(), GeomError> {
        if field.values.len() != self.points.len() {
            return Err(GeomError::LengthMismatch {
                what: field.name,
                expected: self.points.len(),
                got: field.values.len(),
            });
        }
        if let Some(s) = self.scalars.iter_mut().find(|s| s.name == field.name) {
            *s = field;
        } else {
            self.scalars.push(field);
        }
        Ok(())
    }

    /// A new cloud with the points at `indices`, in that order, with every attribute.
    ///
    /// # Panics
    /// Never on a valid cloud; out-of-range indices are skipped.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        let idx: Vec<usize> = indices
            .iter()
            .copied()
            .filter(|&i| i < self.len())
            .collect();
        let pick = |v: &Vec<_>| idx.iter().map(|&i| v[i]).collect::<Vec<_>>();
        PointCloud {
            points: idx.iter().map(|&i| self.points[i]).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|v| idx.iter().map(|&i| v[i]).collect()),
            colors: self.colors.as_ref().map(pick),
            labels: self
                .labels
                .as_ref()
                .map(|v| idx.iter().map(|&i| v[i]).collect()),
            scalars: self
                .scalars
                .iter()
                .map(|s| ScalarField {
                    name: s.name.clone(),
                    kind: s.kind,
                    values: idx.iter().map(|&i| s.values[i]).collect(),
                })
                .collect(),
            viewpoint: self.viewpoint,
            pixel_of_point: self
                .pixel_of_point
                .as_ref()
                .map(|v| idx.iter().map(|&i| v[i]).collect()),
        }
    }

    /// Indices of the points whose three coordinates are finite.
    pub fn finite_indices(&self) -> Vec<usize> {
        self.points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
            .map(|(i, _)| i)
            .collect()
    }

    /// Applies `b_from_a` to positions, normals (rotation only) and the viewpoint.
    pub fn transform(&mut self, b_from_a: &Isometry3<f64>) {
        for p in &mut self.points {
            *p = b_from_a * *p;
        }
        if let Some(n) = &mut self.normals {
            for v in n {
                *v = b_from_a.rotation * *v;
            }
        }
        if let Some(vp) = &mut self.viewpoint {
            *vp = b_from_a * *vp;
        }
    }
}
