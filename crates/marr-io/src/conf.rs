//! Stanford `.conf` view-pose files (the alignment of the Stanford 3D Scanning Repository
//! scans, e.g. `bun.conf`).
//!
//! Each line is `camera tx ty tz qx qy qz qw` (the viewing camera of the original tool) or
//! `bmesh <file> tx ty tz qx qy qz qw` (one scan; `mesh` is accepted as a synonym). The
//! quaternion has **w last**. With `R(q)` the usual rotation matrix of `q`, a scan point maps
//! to the common (world) frame as
//!
//! ```text
//! p_world = R(q)^T * p_scan + t,   i.e.   world_from_scan = Translation(t) * conjugate(q)
//! ```
//!
//! This convention was checked numerically in `stanford-bunny/PROVENANCE.md` (median
//! nearest-neighbour distances of 0.23-0.33 mm between aligned scans; the alternatives give
//! centimetres) and is re-checked by this crate's `conf_bunny` test. The `camera` line is read
//! with the same convention (it is not used for alignment). Written by hand: the format is
//! eight tokens a line.

use crate::{IoError, Location};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "conf";

/// One scan of a `.conf` file.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfView {
    /// The scan's file name as written (relative to the `.conf` file's folder).
    pub file: String,
    /// Pose of the scan in the common frame: `p_in_world = world_from_scan * p_in_scan`.
    pub world_from_scan: Isometry3<f64>,
}

/// A parsed Stanford `.conf` file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StanfordConf {
    /// The `camera` line's pose (same convention as the views), if present.
    pub camera: Option<Isometry3<f64>>,
    /// The `bmesh` lines in file order.
    pub views: Vec<ConfView>,
}

impl StanfordConf {
    /// The view whose file name is `file`, if any.
    pub fn view(&self, file: &str) -> Option<&ConfView> {
        self.views.iter().find(|v| v.file == file)
    }
}

/// Reads a `.conf` file.
///
/// # Errors
/// [`IoError::Io`] if the file cannot be read, [`IoError::IsDirectory`];
/// [`IoError::UnknownFormat`] or [`IoError::StreamTooLong`] for a pipe or device that holds
/// binary data or does not end within the default read limit (4 GiB); [`IoError::Parse`]
/// (with the line) otherwise.
pub fn read_conf(path: &Path) -> Result<StanfordConf, IoError> {
    let bytes = crate::format::read_text_input(path, crate::DEFAULT_MAX_MEMORY_BYTES)
        .map_err(|e| e.into_io_error(path))?;
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| IoError::parse(FORMAT, path, Location::File, "not a text file (UTF-8)"))?;
    parse_conf(text, path)
}

/// Parses the text of a `.conf` file; `path` names it in errors.
///
/// # Errors
/// [`IoError::Parse`] with the 1-based line for unknown keywords, missing or non-numeric
/// values, or a zero quaternion.
///
/// # Example
/// ```
/// let c = marr_io::conf::parse_conf("bmesh a.ply 1 2 3 0 0 0 1\n", "x.conf".as_ref()).unwrap();
/// assert_eq!(c.views[0].world_from_scan.translation.vector.x, 1.0);
/// ```
pub fn parse_conf(text: &str, path: &Path) -> Result<StanfordConf, IoError> {
    let mut conf = StanfordConf::default();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let err = |msg: String| IoError::parse(FORMAT, path, Location::Line(line_no), msg);
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut tok = line.split_whitespace();
        let keyword = tok.next().unwrap_or_default();
        let file = match keyword {
            "camera" => None,
            "bmesh" | "mesh" => Some(
                tok.next()
                    .ok_or_else(|| err(format!("{keyword} without a file name")))?
                    .to_string(),
            ),
            other => {
                return Err(err(format!(
                    "unknown keyword {other:?} (expected camera or bmesh)"
                )))
            }
        };
        let mut v = [0.0f64; 7];
        for (k, slot) in v.iter_mut().enumerate() {
            let t = tok.next().ok_or_else(|| {
                err(format!(
                    "expected 7 numbers (tx ty tz qx qy qz qw), found {k}"
                ))
            })?;
            *slot = t
                .parse()
                .map_err(|_| err(format!("value {} is not a number: {t:?}", k + 1)))?;
            if !slot.is_finite() {
                return Err(err(format!("value {} is not finite: {t:?}", k + 1)));
            }
        }
        if let Some(extra) = tok.next() {
            return Err(err(format!(
                "unexpected token {extra:?} after the quaternion"
            )));
        }
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        if q.norm() < 1e-12 {
            return Err(err("zero quaternion".into()));
        }
        // already-unit quaternions (files marr wrote) are kept as they are, so that
        // write -> parse is exact; others are normalised
        let q = if (q.norm_squared() - 1.0).abs() <= 4.0 * f64::EPSILON {
            UnitQuaternion::new_unchecked(q)
        } else {
            UnitQuaternion::from_quaternion(q)
        };
        let pose = Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), q.inverse());
        match file {
            None => conf.camera = Some(pose),
            Some(file) => conf.views.push(ConfView {
                file,
                world_from_scan: pose,
            }),
        }
    }
    Ok(conf)
}

fn pose_tokens(pose: &Isometry3<f64>) -> String {
    let t = pose.translation.vector;
    let q = pose.rotation.inverse();
    format!("{} {} {} {} {} {} {}", t.x, t.y, t.z, q.i, q.j, q.k, q.w)
}

/// The text of a `.conf` file (inverse of [`parse_conf`]; values in shortest round-trip form).
pub fn format_conf(conf: &StanfordConf) -> String {
    let mut s = String::new();
    if let Some(c) = &conf.camera {
        let _ = writeln!(s, "camera {}", pose_tokens(c));
    }
    for v in &conf.views {
        let _ = writeln!(s, "bmesh {} {}", v.file, pose_tokens(&v.world_from_scan));
    }
    s
}

/// Writes a `.conf` file to `out`; `path` names the target in errors.
///
/// # Errors
/// [`IoError::CannotWrite`] for a file name containing whitespace, [`IoError::Io`] when
/// `out` fails.
pub fn write_conf(conf: &StanfordConf, out: &mut dyn Write, path: &Path) -> Result<(), IoError> {
    if let Some(v) = conf
        .views
        .iter()
        .find(|v| v.file.is_empty() || v.file.chars().any(char::is_whitespace))
    {
        return Err(IoError::CannotWrite {
            format: "Stanford conf",
            path: path.to_path_buf(),
            what: format!("the file name {:?} (must be one non-empty token)", v.file),
        });
    }
    out.write_all(format_conf(conf).as_bytes())
        .map_err(crate::format::write_err(path))
}
