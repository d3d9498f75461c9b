//! From the entity table to faces, surfaces, loops and the length unit.

use super::parse::{Entity, ExchangeFile, Param, Record};
use super::{
    BSplineSurfaceData, Placement, StepCurve, StepEdge, StepError, StepFace, StepLoop, StepModel,
    StepSurface,
};
use nalgebra::{Point3, Unit, Vector3};
use std::path::Path;

/// Largest control-point grid accepted (per direction); real files stay far below.
const MAX_GRID: usize = 1 << 20;
/// Depth limit when following unit references (they could form a cycle).
const MAX_UNIT_DEPTH: usize = 8;

struct Ctx<'a> {
    file: &'a ExchangeFile,
    path: &'a Path,
    /// Metres per file length unit.
    length: f64,
    /// Radians per file plane-angle unit.
    angle: f64,
}

impl<'a> Ctx<'a> {
    fn get(&self, from: u64, target: u64) -> Result<&'a Entity, StepError> {
        self.file
            .entities
            .get(&target)
            .ok_or_else(|| StepError::DanglingReference {
                path: self.path.to_path_buf(),
                entity: from,
                line: self.line(from),
                target,
            })
    }

    fn line(&self, id: u64) -> usize {
        self.file.entities.get(&id).map_or(0, |e| e.line)
    }

    fn bad(&self, id: u64, message: impl Into<String>) -> StepError {
        let (line, name) = self
            .file
            .entities
            .get(&id)
            .map_or((0, String::new()), |e| (e.line, e.type_name()));
        StepError::BadEntity {
            path: self.path.to_path_buf(),
            entity: id,
            line,
            name,
            message: message.into(),
        }
    }

    /// The single record of a simple instance with the expected name (or the named part of
    /// a complex one).
    fn record(&self, from: u64, id: u64, names: &[&str]) -> Result<&'a Record, StepError> {
        let e = self.get(from, id)?;
        names
            .iter()
            .find_map(|n| e.record(n))
            .ok_or_else(|| self.bad(id, format!("expected {}", names.join(" or "))))
    }

    fn param<'r>(&self, id: u64, r: &'r Record, i: usize) -> Result<&'r Param, StepError> {
        r.params.get(i).ok_or_else(|| {
            self.bad(
                id,
                format!(
                    "{} has {} parameters, need at least {}",
                    r.name,
                    r.params.len(),
                    i + 1
                ),
            )
        })
    }

    fn real(&self, id: u64, r: &Record, i: usize) -> Result<f64, StepError> {
        let p = self.param(id, r, i)?;
        p.as_f64()
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.bad(id, format!("parameter {} is not a finite number", i + 1)))
    }

    fn reference(&self, id: u64, r: &Record, i: usize) -> Result<u64, StepError> {
        self.param(id, r, i)?
            .as_ref_id()
            .ok_or_else(|| self.bad(id, format!("parameter {} is not a reference", i + 1)))
    }

    fn logical(&self, id: u64, r: &Record, i: usize) -> Result<bool, StepError> {
        self.param(id, r, i)?
            .as_bool()
            .ok_or_else(|| self.bad(id, format!("parameter {} is not .T. or .F.", i + 1)))
    }

    fn list<'r>(&self, id: u64, r: &'r Record, i: usize) -> Result<&'r [Param], StepError> {
        self.param(id, r, i)?
            .as_list()
            .ok_or_else(|| self.bad(id, format!("parameter {} is not a list", i + 1)))
    }

    fn point(&self, from: u64, id: u64) -> Result<Point3<f64>, StepError> {
        let r = self.record(from, id, &["CARTESIAN_POINT"])?;
        let c = self.list(id, r, 1)?;
        let mut v = [0.0; 3];
        if c.is_empty() || c.len() > 3 {
            return Err(self.bad(id, format!("{} coordinates", c.len())));
        }
        for (k, p) in c.iter().enumerate() {
            v[k] = p
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| self.bad(id, "coordinate is not a finite number"))?
                * self.length;
        }
        Ok(Point3::new(v[0], v[1], v[2]))
    }

    fn direction(&self, from: u64, id: u64) -> Result<Unit<Vector3<f64>>, StepError> {
        let r = self.record(from, id, &["DIRECTION"])?;
        let c = self.list(id, r, 1)?;
        if c.is_empty() || c.len() > 3 {
            return Err(self.bad(id, format!("{} direction ratios", c.len())));
        }
        let mut v = Vector3::zeros();
        for (k, p) in c.iter().enumerate() {
            v[k] = p
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| self.bad(id, "direction ratio is not a finite number"))?;
        }
        Unit::try_new(v, 1e-300).ok_or_else(|| self.bad(id, "zero direction"))
    }

    fn placement(&self, from: u64, id: u64) -> Result<Placement, StepError> {
        let r = self.record(from, id, &["AXIS2_PLACEMENT_3D"])?;
        let location = self.point(id, self.reference(id, r, 1)?)?;
        let axis = match self.param(id, r, 2)? {
            Param::Ref(a) => self.direction(id, *a)?,
            _ => Vector3::z_axis(),
        };
        let x0 = match r.params.get(3) {
            Some(Param::Ref(x)) => self.direction(id, *x)?.into_inner(),
            _ => Vector3::x(),
        };
        // Orthogonalise ref_direction against the axis (ISO 10303-42 `build_axes`).
        let mut x = x0 - axis.into_inner() * x0.dot(&axis);
        if x.norm() < 1e-12 {
            let alt = if axis.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            x = alt - axis.into_inner() * alt.dot(&axis);
        }
        Ok(Placement {
            location,
            axis,
            ref_direction: Unit::new_normalize(x),
        })
    }

    fn length_param(&self, id: u64, r: &Record, i: usize) -> Result<f64, StepError> {
        Ok(self.real(id, r, i)? * self.length)
    }

    fn surface(&self, from: u64, id: u64) -> Result<StepSurface, StepError> {
        let e = self.get(from, id)?;
        if let Some(r) = e.record("B_SPLINE_SURFACE_WITH_KNOTS") {
            return Ok(StepSurface::BSpline(Box::new(self.bspline(id, e, r)?)));
        }
        let Some(r) = e.records.first().filter(|_| !e.complex) else {
            return Ok(StepSurface::Other {
                name: e.type_name(),
            });
        };
        let placement = || self.placement(id, self.reference(id, r, 1)?);
        Ok(match r.name.as_str() {
            "PLANE" => StepSurface::Plane {
                placement: placement()?,
            },
            "CYLINDRICAL_SURFACE" => StepSurface::Cylinder {
                placement: placement()?,
                radius: self.length_param(id, r, 2)?,
            },
            "CONICAL_SURFACE" => StepSurface::Cone {
                placement: placement()?,
                radius: self.length_param(id, r, 2)?,
                semi_angle: self.real(id, r, 3)? * self.angle,
            },
            "SPHERICAL_SURFACE" => StepSurface::Sphere {
                placement: placement()?,
                radius: self.length_param(id, r, 2)?,
            },
            "TOROIDAL_SURFACE" | "DEGENERATE_TOROIDAL_SURFACE" => StepSurface::Torus {
                placement: placement()?,
                major_radius: self.length_param(id, r, 2)?,
                minor_radius: self.length_param(id, r, 3)?,
            },
            other => StepSurface::Other {
                name: other.to_string(),
            },
        })
    }

    /// Simple `B_SPLINE_SURFACE_WITH_KNOTS(name, du, dv, cps, form, uc, vc, si, um, vm, uk,
    /// vk, spec)` or the complex form where `B_SPLINE_SURFACE(du, dv, cps, form, uc, vc,
    /// si)` and `B_SPLINE_SURFACE_WITH_KNOTS(um, vm, uk, vk, spec)` are separate parts.
    fn bspline(
        &self,
        id: u64,
        e: &Entity,
        knots: &Record,
    ) -> Result<BSplineSurfaceData, StepError> {
        let (base, base_off, knot_off): (&Record, usize, usize) = if e.complex {
            let b = e
                .record("B_SPLINE_SURFACE")
                .ok_or_else(|| self.bad(id, "complex instance lacks B_SPLINE_SURFACE"))?;
            (b, 0, 0)
        } else {
            (knots, 1, 8)
        };
        let degree = |i: usize| -> Result<usize, StepError> {
            let d = self
                .param(id, base, i)?
                .as_i64()
                .ok_or_else(|| self.bad(id, "degree is not an integer"))?;
            if (1..=64).contains(&d) {
                Ok(d as usize)
            } else {
                Err(self.bad(id, format!("degree {d} outside 1..=64")))
            }
        };
        let u_degree = degree(base_off)?;
        let v_degree = degree(base_off + 1)?;
        let rows = self.list(id, base, base_off + 2)?;
        let form = self
            .param(id, base, base_off + 3)?
            .as_enum()
            .unwrap_or("UNSPECIFIED")
            .to_string();
        let u_closed = self.logical(id, base, base_off + 4).unwrap_or(false);
        let v_closed = self.logical(id, base, base_off + 5).unwrap_or(false);
        let u_count = rows.len();
        let v_count = rows
            .first()
            .and_then(Param::as_list)
            .map_or(0, <[Param]>::len);
        if u_count <= u_degree || v_count <= v_degree || u_count > MAX_GRID || v_count > MAX_GRID {
            return Err(self.bad(
                id,
                format!(
                    "{u_count} x {v_count} control points for degrees ({u_degree}, {v_degree})"
                ),
            ));
        }
        let mut control_points = Vec::with_capacity(u_count * v_count);
        for row in rows {
            let row = row
                .as_list()
                .filter(|r| r.len() == v_count)
                .ok_or_else(|| {
                    self.bad(
                        id,
                        format!("control-point rows must all hold {v_count} references"),
                    )
                })?;
            for p in row {
                let pid = p
                    .as_ref_id()
                    .ok_or_else(|| self.bad(id, "control point is not a reference"))?;
                control_points.push(self.point(id, pid)?);
            }
        }
        let expand = |mult_i: usize, knot_i: usize, n: usize, deg: usize| {
            self.expand_knots(id, knots, knot_off + mult_i, knot_off + knot_i, n, deg)
        };
        let u_knots = expand(0, 2, u_count, u_degree)?;
        let v_knots = expand(1, 3, v_count, v_degree)?;
        let weights = match e.record("RATIONAL_B_SPLINE_SURFACE") {
            None => None,
            Some(w) => {
                let wrows = self.list(id, w, 0)?;
                if wrows.len() != u_count {
                    return Err(self.bad(id, "weight grid does not match control points"));
                }
                let mut out = Vec::with_capacity(u_count * v_count);
                for row in wrows {
                    let row = row
                        .as_list()
                        .filter(|r| r.len() == v_count)
                        .ok_or_else(|| self.bad(id, "weight grid does not match control points"))?;
                    for x in row {
                        let x = x
                            .as_f64()
                            .filter(|x| x.is_finite() && *x > 0.0)
                            .ok_or_else(|| self.bad(id, "weight is not a positive number"))?;
                        out.push(x);
                    }
                }
                Some(out)
            }
        };
        Ok(BSplineSurfaceData {
            u_degree,
            v_degree,
            u_count,
            v_count,
            control_points,
            weights,
            u_knots,
            v_knots,
            u_closed,
            v_closed,
            form,
        })
    }

    fn curve(&self, from: u64, id: u64) -> Result<StepCurve, StepError> {
        let e = self.get(from, id)?;
        if e.complex {
            if let Some(r) = e.record("B_SPLINE_CURVE_WITH_KNOTS") {
                return self.bspline_curve(id, e, r);
            }
        }
        let Some(r) = e.records.first().filter(|_| !e.complex) else {
            return Ok(StepCurve::Other {
                name: e.type_name(),
            });
        };
        Ok(match r.name.as_str() {
            "LINE" => StepCurve::Line,
            "B_SPLINE_CURVE_WITH_KNOTS" => self.bspline_curve(id, e, r)?,
            "CIRCLE" => StepCurve::Circle {
                placement: self.placement(id, self.reference(id, r, 1)?)?,
                radius: self.length_param(id, r, 2)?,
            },
            "ELLIPSE" => StepCurve::Ellipse {
                placement: self.placement(id, self.reference(id, r, 1)?)?,
                semi_axis_1: self.length_param(id, r, 2)?,
                semi_axis_2: self.length_param(id, r, 3)?,
            },
            other => StepCurve::Other {
                name: other.to_string(),
            },
        })
    }

    /// Simple `B_SPLINE_CURVE_WITH_KNOTS(name, degree, cps, form, closed, si, mults, knots,
    /// spec)` or the complex form with `B_SPLINE_CURVE(degree, cps, form, closed, si)`,
    /// `B_SPLINE_CURVE_WITH_KNOTS(mults, knots, spec)` and `RATIONAL_B_SPLINE_CURVE(w)`.
    fn bspline_curve(&self, id: u64, e: &Entity, knots: &Record) -> Result<StepCurve, StepError> {
        let (base, b0, k0) = if e.complex {
            let b = e
                .record("B_SPLINE_CURVE")
                .ok_or_else(|| self.bad(id, "complex instance lacks B_SPLINE_CURVE"))?;
            (b, 0, 0)
        } else {
            (knots, 1, 6)
        };
        let degree = self
            .param(id, base, b0)?
            .as_i64()
            .filter(|d| (1..=64).contains(d))
            .ok_or_else(|| self.bad(id, "curve degree is not an integer in 1..=64"))?
            as usize;
        let cps = self.list(id, base, b0 + 1)?;
        if cps.len() <= degree || cps.len() > MAX_GRID {
            return Err(self.bad(
                id,
                format!("{} control points for degree {degree}", cps.len()),
            ));
        }
        let mut control = Vec::with_capacity(cps.len());
        for p in cps {
            let pid = p
                .as_ref_id()
                .ok_or_else(|| self.bad(id, "control point is not a reference"))?;
            control.push(self.point(id, pid)?);
        }
        let knots = self.expand_knots(id, knots, k0, k0 + 1, control.len(), degree)?;
        let weights = match e.record("RATIONAL_B_SPLINE_CURVE") {
            None => vec![1.0; control.len()],
            Some(w) => {
                let ws = self.list(id, w, 0)?;
                if ws.len() != control.len() {
                    return Err(self.bad(id, "weights do not match control points"));
                }
                ws.iter()
                    .map(|x| {
                        x.as_f64()
                            .filter(|x| x.is_finite() && *x > 0.0)
                            .ok_or_else(|| self.bad(id, "weight is not a positive number"))
                    })
                    .collect::<Result<Vec<f64>, StepError>>()?
            }
        };
        let c = marr_geom::nurbs::NurbsCurve::try_new(degree, knots, control, weights)
            .map_err(|g| self.bad(id, g.to_string()))?;
        Ok(StepCurve::BSpline(Box::new(c)))
    }

    /// Expands `(multiplicities, knots)` after checking the total against `n + deg + 1`.
    fn expand_knots(
        &self,
        id: u64,
        r: &Record,
        mult_i: usize,
        knot_i: usize,
        n: usize,
        deg: usize,
    ) -> Result<Vec<f64>, StepError> {
        let mults = self.list(id, r, mult_i)?;
        let vals = self.list(id, r, knot_i)?;
        if mults.len() != vals.len() {
            return Err(self.bad(
                id,
                format!("{} multiplicities for {} knots", mults.len(), vals.len()),
            ));
        }
        let want = n + deg + 1;
        let mut total: u64 = 0;
        for m in mults {
            let m = m
                .as_i64()
                .filter(|m| *m >= 1)
                .ok_or_else(|| self.bad(id, "knot multiplicity is not a positive integer"))?;
            total = total.saturating_add(m as u64);
        }
        if total != want as u64 {
            return Err(self.bad(
                id,
                format!(
                    "multiplicities sum to {total}, need {want} for {n} control points of degree {deg}"
                ),
            ));
        }
        let mut out = Vec::with_capacity(want);
        let mut prev = f64::NEG_INFINITY;
        for (m, k) in mults.iter().zip(vals) {
            let k = k
                .as_f64()
                .filter(|k| k.is_finite())
                .ok_or_else(|| self.bad(id, "knot is not a finite number"))?;
            if k < prev {
                return Err(self.bad(id, "knots decrease"));
            }
            prev = k;
            out.extend(std::iter::repeat_n(k, m.as_i64().unwrap_or(1) as usize));
        }
        Ok(out)
    }

    fn vertex(&self, from: u64, id: u64) -> Result<Point3<f64>, StepError> {
        let r = self.record(from, id, &["VERTEX_POINT"])?;
        self.point(id, self.reference(id, r, 1)?)
    }

    fn bound(&self, from: u64, id: u64) -> Result<StepLoop, StepError> {
        let e = self.get(from, id)?;
        let (r, outer) = if let Some(r) = e.record("FACE_OUTER_BOUND") {
            (r, true)
        } else if let Some(r) = e.record("FACE_BOUND") {
            (r, false)
        } else {
            return Err(self.bad(id, "expected FACE_BOUND or FACE_OUTER_BOUND"));
        };
        let loop_id = self.reference(id, r, 1)?;
        let orientation = self.logical(id, r, 2)?;
        let le = self.get(id, loop_id)?;
        if let Some(v) = le.record("VERTEX_LOOP") {
            let vid = self.reference(loop_id, v, 1)?;
            return Ok(StepLoop {
                outer,
                orientation,
                edges: Vec::new(),
                vertex: Some(self.vertex(loop_id, vid)?),
            });
        }
        let lr = le
            .record("EDGE_LOOP")
            .ok_or_else(|| self.bad(loop_id, "expected EDGE_LOOP or VERTEX_LOOP"))?;
        let mut edges = Vec::new();
        for oe in self.list(loop_id, lr, 1)? {
            let oid = oe
                .as_ref_id()
                .ok_or_else(|| self.bad(loop_id, "loop element is not a reference"))?;
            let or = self.record(loop_id, oid, &["ORIENTED_EDGE"])?;
            let ecid = self.reference(oid, or, 3)?;
            let edge_orientation = self.logical(oid, or, 4)?;
            let ec = self.record(oid, ecid, &["EDGE_CURVE"])?;
            let start = self.vertex(ecid, self.reference(ecid, ec, 1)?)?;
            let end = self.vertex(ecid, self.reference(ecid, ec, 2)?)?;
            let curve = self.curve(ecid, self.reference(ecid, ec, 3)?)?;
            let same_sense = self.logical(ecid, ec, 4)?;
            edges.push(StepEdge {
                id: ecid,
                start,
                end,
                curve,
                same_sense,
                orientation: edge_orientation,
            });
        }
        Ok(StepLoop {
            outer,
            orientation,
            edges,
            vertex: None,
        })
    }
}

/// A unit's factor to SI (metres or radians) and its name.
fn unit_factor(
    file: &ExchangeFile,
    path: &Path,
    id: u64,
    depth: usize,
) -> Result<(f64, String), StepError> {
    let bad = |message: String| StepError::Unit {
        path: path.to_path_buf(),
        message: format!("#{id}: {message}"),
    };
    if depth > MAX_UNIT_DEPTH {
        return Err(bad("unit references nest too deep (a cycle?)".into()));
    }
    let e = file
        .entities
        .get(&id)
        .ok_or_else(|| bad("unit entity not defined".into()))?;
    if let Some(si) = e.record("SI_UNIT") {
        let prefix = si.params.first().and_then(Param::as_enum);
        let name = si.params.get(1).and_then(Param::as_enum).unwrap_or("");
        let f = match prefix {
            None => 1.0,
            Some(p) => si_prefix(p).ok_or_else(|| bad(format!("unknown SI prefix .{p}.")))?,
        };
        let full = match prefix {
            Some(p) => format!("{p} {name}"),
            None => name.to_string(),
        };
        return Ok((f, full));
    }
    if let Some(cb) = e.record("CONVERSION_BASED_UNIT") {
        let name = cb
            .params
            .first()
            .and_then(Param::as_str)
            .unwrap_or("")
            .to_string();
        let mid = cb
            .params
            .get(1)
            .and_then(Param::as_ref_id)
            .ok_or_else(|| bad("conversion factor is not a reference".into()))?;
        let m = file
            .entities
            .get(&mid)
            .and_then(|m| m.records.first())
            .ok_or_else(|| bad(format!("conversion factor #{mid} not defined")))?;
        let value = m
            .params
            .first()
            .and_then(Param::as_f64)
            .filter(|v| v.is_finite() && *v > 0.0)
            .ok_or_else(|| bad(format!("conversion factor #{mid} is not a positive number")))?;
        let base = m
            .params
            .get(1)
            .and_then(Param::as_ref_id)
            .ok_or_else(|| bad(format!("conversion factor #{mid} has no unit")))?;
        let (f, _) = unit_factor(file, path, base, depth + 1)?;
        return Ok((value * f, name));
    }
    Err(bad(format!(
        "{} is not an SI or conversion-based unit",
        e.type_name()
    )))
}

fn si_prefix(p: &str) -> Option<f64> {
    Some(match p {
        "EXA" => 1e18,
        "PETA" => 1e15,
        "TERA" => 1e12,
        "GIGA" => 1e9,
        "MEGA" => 1e6,
        "KILO" => 1e3,
        "HECTO" => 1e2,
        "DECA" => 1e1,
        "DECI" => 1e-1,
        "CENTI" => 1e-2,
        "MILLI" => 1e-3,
        "MICRO" => 1e-6,
        "NANO" => 1e-9,
        "PICO" => 1e-12,
        "FEMTO" => 1e-15,
        "ATTO" => 1e-18,
        _ => return None,
    })
}

/// The length and plane-angle units of every `GLOBAL_UNIT_ASSIGNED_CONTEXT`; they must agree.
fn units(file: &ExchangeFile, path: &Path) -> Result<(f64, Option<String>, f64), StepError> {
    let mut length: Option<(f64, String)> = None;
    let mut angle: Option<f64> = None;
    for e in file.entities.values() {
        let Some(ctx) = e.record("GLOBAL_UNIT_ASSIGNED_CONTEXT") else {
            continue;
        };
        let Some(list) = ctx.params.first().and_then(Param::as_list) else {
            continue;
        };
        for uid in list.iter().filter_map(Param::as_ref_id) {
            let Some(u) = file.entities.get(&uid) else {
                return Err(StepError::Unit {
                    path: path.to_path_buf(),
                    message: format!("context on line {} names undefined unit #{uid}", e.line),
                });
            };
            if u.record("LENGTH_UNIT").is_some() {
                let (f, name) = unit_factor(file, path, uid, 0)?;
                if let Some((prev, prev_name)) = &length {
                    if (prev - f).abs() > 1e-12 * prev.abs() {
                        return Err(StepError::Unit {
                            path: path.to_path_buf(),
                            message: format!(
                                "contexts disagree: {prev_name} ({prev} m) vs {name} ({f} m)"
                            ),
                        });
                    }
                } else {
                    length = Some((f, name));
                }
            } else if u.record("PLANE_ANGLE_UNIT").is_some() && angle.is_none() {
                angle = Some(unit_factor(file, path, uid, 0)?.0);
            }
        }
    }
    let (unit_m, name) = match length {
        Some((f, n)) => (f, Some(n)),
        None => (1.0, None),
    };
    Ok((unit_m, name, angle.unwrap_or(1.0)))
}

pub(super) fn model(file: &ExchangeFile, path: &Path) -> Result<StepModel, StepError> {
    let (unit_m, unit_name, angle) = units(file, path)?;
    let ctx = Ctx {
        file,
        path,
        length: unit_m,
        angle,
    };
    let mut faces = Vec::new();
    for (&id, e) in &file.entities {
        let Some(r) = e.record("ADVANCED_FACE") else {
            continue;
        };
        let mut bounds = Vec::new();
        for b in ctx.list(id, r, 1)? {
            let bid = b
                .as_ref_id()
                .ok_or_else(|| ctx.bad(id, "bound is not a reference"))?;
            bounds.push(ctx.bound(id, bid)?);
        }
        let surface_id = ctx.reference(id, r, 2)?;
        let surface = ctx.surface(id, surface_id)?;
        let same_sense = ctx.logical(id, r, 3)?;
        faces.push(StepFace {
            id,
            line: e.line,
            surface_id,
            surface,
            same_sense,
            bounds,
        });
    }
    Ok(StepModel {
        unit_m,
        unit_name,
        schemas: file.schemas(),
        faces,
    })
}
