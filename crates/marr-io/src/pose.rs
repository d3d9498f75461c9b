//! Pose files: the JSON, Stanford `.conf` and Redwood / Open3D `.log` forms marr reads
//! and writes rigid poses in.
//!
//! **In:** text or files holding 4 x 4 row-major rigid motions (metres; a pose `a_from_b`
//! maps points of frame `b` into frame `a`). **Out:** [`Isometry3`] poses, one per file or
//! one per named view. One reader ([`parse_pose_json`]) decides what a pose is: a rotation
//! block orthonormal to [`marr_geom::transform::RIGID_ORTHONORMAL_TOL`], last row `0 0 0 1`.
//!
//! JSON poses are a bare 4 x 4 array or an object holding one under `target_from_source`
//! (`marr register --pose-out`), `world_from_sensor` (`marr scan --pose`) or
//! `world_from_view`. Poses of several views ([`parse_poses_json`]) are an array of
//! matrices in view order, an object mapping file names to matrices, or
//! `{"views": [{"file", "world_from_view"}]}`.

use crate::conf::{format_conf, read_conf, ConfView, StanfordConf};
use crate::IoError;
use nalgebra::{Isometry3, Matrix4};
use std::path::Path;

/// Row-major 4 x 4 of a pose.
pub fn pose_matrix(pose: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = pose.to_homogeneous();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

fn pose_err(path: &Path, reason: impl Into<String>) -> IoError {
    IoError::Pose {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Parses a pose from JSON text: a bare 4 x 4 array, or an object holding it under
/// `target_from_source` (`marr register --pose-out`), `world_from_sensor` (`marr scan
/// --pose`) or `world_from_view`; `path` names it in errors. This is marr's one pose
/// reader, with one rule for what a pose is.
///
/// # Errors
/// [`IoError::Pose`] for malformed JSON, a wrong shape, or a matrix that is
/// not a rigid motion (last row not `0 0 0 1`, reflection, singular rotation).
pub fn parse_pose_json(text: &str, path: &Path) -> Result<Isometry3<f64>, IoError> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| pose_err(path, format!("not JSON: {e}")))?;
    let m = ["target_from_source", "world_from_sensor", "world_from_view"]
        .iter()
        .find_map(|k| v.get(k))
        .unwrap_or(&v);
    let rows = m
        .as_array()
        .filter(|r| r.len() == 4)
        .ok_or_else(|| pose_err(path, "expected a 4 x 4 array of numbers"))?;
    let mut mat = Matrix4::zeros();
    for (i, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .filter(|r| r.len() == 4)
            .ok_or_else(|| pose_err(path, format!("row {i} is not 4 numbers")))?;
        for (j, x) in row.iter().enumerate() {
            mat[(i, j)] = x.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                pose_err(path, format!("entry ({i}, {j}) is not a finite number"))
            })?;
        }
    }
    // Text matrices carry 6-8 digits: accept rotation blocks orthonormal to 1e-5, then
    // re-orthonormalise; anything farther (a scale, a shear) is not a pose.
    let off = marr_geom::transform::rotation_block_error(&mat);
    let tol = marr_geom::transform::RIGID_ORTHONORMAL_TOL;
    if off.is_nan() || off > tol {
        return Err(pose_err(
            path,
            format!(
                "the rotation block is not orthonormal (|R^T R - I| = {off:.1e} > {tol:.0e}): \
                 a scale or a shear is not a rigid motion"
            ),
        ));
    }
    marr_geom::transform::isometry_from_matrix(&mat)
        .ok_or_else(|| pose_err(path, "the matrix is not a rigid motion"))
}

/// The JSON [`parse_pose_json`] reads back: `{"target_from_source": [[...], ...]}`.
pub fn pose_json(pose: &Isometry3<f64>) -> String {
    serde_json::json!({ "target_from_source": pose_matrix(pose) }).to_string()
}

/// A Stanford `.conf` holding one `bmesh <source_name>` line with `pose`.
pub fn pose_conf(pose: &Isometry3<f64>, source_name: &str) -> String {
    format_conf(&StanfordConf {
        camera: None,
        views: vec![ConfView {
            file: source_name.to_string(),
            world_from_scan: *pose,
        }],
    })
}

/// Reads a pose file: `.conf` (its first `bmesh` line) or JSON (anything else); for
/// `--init` with a multi-view `.conf` use [`read_init_pose`].
///
/// # Errors
/// [`IoError::Io`] or [`IoError::Parse`] when the file cannot be read or a `.conf` is malformed,
/// [`IoError::Pose`] for bad JSON or an empty `.conf`.
pub fn read_pose(path: &Path) -> Result<Isometry3<f64>, IoError> {
    let is_conf = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("conf"));
    if is_conf {
        let conf = read_conf(path)?;
        return conf
            .views
            .first()
            .map(|v| v.world_from_scan)
            .ok_or_else(|| pose_err(path, "no bmesh line"));
    }
    let text = std::fs::read_to_string(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_pose_json(&text, path)
}

/// Reads `--init FILE` for registering `source` onto `target` (paths as given): a JSON pose
/// is `target_from_source`; a Stanford `.conf` holding lines for both files' names gives
/// `world_from_target^-1 * world_from_source` (so `bun.conf` itself starts any pair); a
/// `.conf` with a single `bmesh` line (as `marr register --pose-out` writes) is
/// `target_from_source` directly.
///
/// # Errors
/// As [`read_pose`]; [`IoError::Pose`] when a `.conf` of several views lacks
/// the source's or the target's file name (the names it holds are listed).
pub fn read_init_pose(
    path: &Path,
    source: &Path,
    target: &Path,
) -> Result<Isometry3<f64>, IoError> {
    let is_conf = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("conf"));
    if !is_conf {
        return read_pose(path);
    }
    let conf = read_conf(path)?;
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let (s, t) = (name(source), name(target));
    match (conf.view(&s), conf.view(&t)) {
        (Some(vs), Some(vt)) => Ok(vt.world_from_scan.inverse() * vs.world_from_scan),
        _ if conf.views.len() == 1 => Ok(conf.views[0].world_from_scan),
        (found_s, found_t) => {
            let missing: Vec<&str> = [
                (found_s.is_none(), s.as_str()),
                (found_t.is_none(), t.as_str()),
            ]
            .iter()
            .filter(|(m, _)| *m)
            .map(|(_, n)| *n)
            .collect();
            let names: Vec<&str> = conf.views.iter().map(|v| v.file.as_str()).collect();
            Err(pose_err(
                path,
                format!(
                    "has {} views but none for {} (it holds: {})",
                    conf.views.len(),
                    missing.join(" and "),
                    names.join(", ")
                ),
            ))
        }
    }
}

/// The name a view is matched by in pose files: its file name.
pub fn view_name(path: &Path) -> String {
    path.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

fn matrix_value(v: &serde_json::Value, path: &Path) -> Result<Isometry3<f64>, IoError> {
    parse_pose_json(&v.to_string(), path)
}

/// Parses a poses JSON (the three forms of the module docs) for the views named `files`;
/// `path` names it in errors.
///
/// # Errors
/// [`IoError::Pose`] for malformed JSON or matrices, an array whose length differs from
/// the view count, or entries naming no view.
pub fn parse_poses_json(
    text: &str,
    path: &Path,
    files: &[String],
) -> Result<Vec<Option<Isometry3<f64>>>, IoError> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| pose_err(path, format!("not JSON: {e}")))?;
    let mut out = vec![None; files.len()];
    let mut place = |name: &str, m: &serde_json::Value| -> Result<(), IoError> {
        let k = files
            .iter()
            .position(|f| f == name)
            .ok_or_else(|| pose_err(path, format!("{name:?} is not one of the views")))?;
        out[k] = Some(matrix_value(m, path)?);
        Ok(())
    };
    match &v {
        serde_json::Value::Array(rows) => {
            if rows.len() != files.len() {
                return Err(pose_err(
                    path,
                    format!("{} matrices for {} views", rows.len(), files.len()),
                ));
            }
            for (k, m) in rows.iter().enumerate() {
                out[k] = Some(matrix_value(m, path)?);
            }
        }
        serde_json::Value::Object(map) => match map.get("views") {
            Some(serde_json::Value::Array(views)) => {
                for (i, e) in views.iter().enumerate() {
                    let name = e.get("file").and_then(|f| f.as_str()).ok_or_else(|| {
                        pose_err(path, format!("views[{i}] has no \"file\" string"))
                    })?;
                    let m = e.get("world_from_view").ok_or_else(|| {
                        pose_err(path, format!("views[{i}] has no \"world_from_view\""))
                    })?;
                    place(name, m)?;
                }
            }
            Some(_) => return Err(pose_err(path, "\"views\" is not an array")),
            None => {
                for (name, m) in map {
                    place(name, m)?;
                }
            }
        },
        _ => {
            return Err(pose_err(
                path,
                "expected an array of 4 x 4 matrices or an object",
            ))
        }
    }
    Ok(out)
}

/// Parses a Redwood / Open3D trajectory `.log` (Choi, Zhou & Koltun 2015): records of a
/// line `i j n` (frame ids) and four rows of a camera-to-world 4 x 4 matrix. Record `i`
/// is the pose of the `i`-th view in input order; records whose `i` is not below
/// `views` are ignored (Open3D's `odometry.log` for the four shared Redwood frames holds
/// a fifth pose). `path` names the file in errors.
///
/// # Errors
/// [`IoError::Pose`] with the line number for a malformed header or matrix row, a
/// matrix that is not a rigid motion, or a file with no record.
pub fn parse_poses_log(
    text: &str,
    path: &Path,
    views: usize,
) -> Result<Vec<Option<Isometry3<f64>>>, IoError> {
    let mut out = vec![None; views];
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let mut records = 0;
    while let Some((no, header)) = lines.next() {
        let ids: Vec<i64> = header
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|_| {
                pose_err(
                    path,
                    format!("line {no}: expected three frame ids, got {header:?}"),
                )
            })?;
        if ids.len() != 3 || ids[0] < 0 {
            return Err(pose_err(
                path,
                format!("line {no}: expected three frame ids, got {header:?}"),
            ));
        }
        let mut rows = Vec::with_capacity(4);
        for r in 0..4 {
            let (rno, row) = lines.next().ok_or_else(|| {
                pose_err(
                    path,
                    format!("record at line {no} ends after {r} matrix rows"),
                )
            })?;
            let v: Vec<f64> = row
                .split_whitespace()
                .map(str::parse)
                .collect::<Result<_, _>>()
                .map_err(|_| pose_err(path, format!("line {rno}: not four numbers: {row:?}")))?;
            if v.len() != 4 || v.iter().any(|x| !x.is_finite()) {
                return Err(pose_err(
                    path,
                    format!("line {rno}: not four finite numbers: {row:?}"),
                ));
            }
            rows.push(serde_json::json!(v));
        }
        let pose = matrix_value(&serde_json::Value::Array(rows), path)
            .map_err(|e| pose_err(path, format!("record at line {no}: {e}")))?;
        records += 1;
        if let Some(slot) = out.get_mut(ids[0] as usize) {
            *slot = Some(pose);
        }
    }
    if records == 0 {
        return Err(pose_err(path, "no pose records"));
    }
    Ok(out)
}

/// Reads `--poses FILE` for the views named `files` (`.conf` and `.log` by extension, else
/// JSON).
///
/// # Errors
/// [`IoError::Io`] or [`IoError::Parse`] for unreadable or malformed `.conf` files, [`IoError::Pose`] for
/// bad JSON or a file that names none of the views.
pub fn read_view_poses(
    path: &Path,
    files: &[String],
) -> Result<Vec<Option<Isometry3<f64>>>, IoError> {
    let is_conf = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("conf"));
    let is_log = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("log"));
    let poses = if is_conf {
        let conf = read_conf(path)?;
        files
            .iter()
            .map(|f| conf.view(f).map(|v| v.world_from_scan))
            .collect()
    } else if is_log {
        let text = std::fs::read_to_string(path).map_err(|source| IoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        parse_poses_log(&text, path, files.len())?
    } else {
        let text = std::fs::read_to_string(path).map_err(|source| IoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        parse_poses_json(&text, path, files)?
    };
    if poses.iter().all(Option::is_none) {
        return Err(pose_err(
            path,
            format!("names none of the views ({})", files.join(", ")),
        ));
    }
    Ok(poses)
}

/// A Stanford `.conf` with one `bmesh` line per view.
pub fn poses_conf(files: &[String], world_from_view: &[Isometry3<f64>]) -> String {
    format_conf(&StanfordConf {
        camera: None,
        views: files
            .iter()
            .zip(world_from_view)
            .map(|(f, p)| ConfView {
                file: f.clone(),
                world_from_scan: *p,
            })
            .collect(),
    })
}

/// The poses JSON [`parse_poses_json`] reads back (`{"views": [{"file", "world_from_view"}]}`).
pub fn poses_json(files: &[String], world_from_view: &[Isometry3<f64>]) -> String {
    let views: Vec<serde_json::Value> = files
        .iter()
        .zip(world_from_view)
        .map(|(f, p)| serde_json::json!({ "file": f, "world_from_view": pose_matrix(p) }))
        .collect();
    serde_json::to_string_pretty(&serde_json::json!({ "views": views })).unwrap_or_default()
}

/// `target_from_source` from a `.conf` naming both files.
///
/// # Errors
/// [`IoError::Io`] or [`IoError::Parse`] for an unreadable `.conf`, [`IoError::Pose`] when a file is not in
/// it.
pub fn truth_from_conf(
    conf: &Path,
    source: &Path,
    target: &Path,
) -> Result<Isometry3<f64>, IoError> {
    let c = read_conf(conf)?;
    let get = |p: &Path| {
        let name = view_name(p);
        c.view(&name)
            .map(|v| v.world_from_scan)
            .ok_or_else(|| pose_err(conf, format!("{name} is not listed")))
    };
    Ok(get(target)?.inverse() * get(source)?)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use marr_geom::transform::pose_difference;
    use nalgebra::Vector3;

    #[test]
    fn init_pose_from_a_multi_view_conf_uses_both_names() {
        let dir = std::env::temp_dir().join(format!("marr-init-conf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let conf = dir.join("views.conf");
        let a = Isometry3::new(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.3, 0.0));
        let b = Isometry3::new(Vector3::new(0.0, 0.02, 0.0), Vector3::new(0.0, -0.2, 0.1));
        let text = format_conf(&StanfordConf {
            camera: None,
            views: vec![
                ConfView {
                    file: "a.ply".into(),
                    world_from_scan: a,
                },
                ConfView {
                    file: "b.ply".into(),
                    world_from_scan: b,
                },
            ],
        });
        std::fs::write(&conf, text).unwrap();
        let got = read_init_pose(&conf, Path::new("x/a.ply"), Path::new("y/b.ply")).unwrap();
        let (ang, d) = marr_geom::transform::pose_difference(&got, &(b.inverse() * a));
        assert!(ang < 1e-6 && d < 1e-6, "b_from_a off by {ang} rad {d} m");
        let err = read_init_pose(&conf, Path::new("a.ply"), Path::new("c.ply")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("c.ply") && msg.contains("b.ply"), "{msg}");
        // A single-line conf is target_from_source itself.
        let one = dir.join("one.conf");
        std::fs::write(&one, pose_conf(&a, "whatever.ply")).unwrap();
        let got = read_init_pose(&one, Path::new("s.ply"), Path::new("t.ply")).unwrap();
        let (ang, d) = marr_geom::transform::pose_difference(&got, &a);
        assert!(ang < 1e-6 && d < 1e-6);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn pose_json_and_conf_round_trip() {
        let pose = Isometry3::new(Vector3::new(0.01, -0.02, 0.3), Vector3::new(0.1, 0.2, -0.3));
        let p = Path::new("x.json");
        let back = parse_pose_json(&pose_json(&pose), p).unwrap();
        let (a, d) = marr_geom::transform::pose_difference(&pose, &back);
        assert!(
            a < 1e-9 && d < 1e-12,
            "JSON round trip off by {a} rad {d} m"
        );
        let conf =
            crate::conf::parse_conf(&pose_conf(&pose, "src.ply"), Path::new("x.conf")).unwrap();
        let (a, d) = marr_geom::transform::pose_difference(&pose, &conf.views[0].world_from_scan);
        assert!(
            a < 1e-6 && d < 1e-6,
            ".conf round trip off by {a} rad {d} m"
        );
        assert!(parse_pose_json("[[1,0,0,0],[0,1,0,0],[0,0,1,0]]", p).is_err());
        assert!(
            parse_pose_json("[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", p).is_err(),
            "a scale is not a pose"
        );
        assert!(
            parse_pose_json("[[-1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", p).is_err(),
            "reflection"
        );
    }

    fn names() -> Vec<String> {
        vec!["a.ply".into(), "b.ply".into(), "c.ply".into()]
    }

    #[test]
    fn poses_round_trip_json_and_conf() {
        let files = names();
        let poses: Vec<Isometry3<f64>> = (0..3)
            .map(|i| {
                Isometry3::new(
                    nalgebra::Vector3::new(0.01 * i as f64, -0.02, 0.3),
                    nalgebra::Vector3::new(0.1, 0.2 * i as f64, -0.3),
                )
            })
            .collect();
        let p = Path::new("x.json");
        let back = parse_poses_json(&poses_json(&files, &poses), p, &files).unwrap();
        let conf =
            crate::conf::parse_conf(&poses_conf(&files, &poses), Path::new("x.conf")).unwrap();
        for k in 0..3 {
            let (a, d) = pose_difference(&poses[k], &back[k].expect("pose"));
            assert!(a < 1e-9 && d < 1e-12, "JSON view {k}: {a} rad {d} m");
            let (a, d) = pose_difference(&poses[k], &conf.views[k].world_from_scan);
            assert!(a < 1e-9 && d < 1e-12, ".conf view {k}: {a} rad {d} m");
        }
        // Bare array and name map forms; partial maps leave other views unposed.
        let id = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]";
        let arr = parse_poses_json(&format!("[{id},{id},{id}]"), p, &files).unwrap();
        assert!(arr.iter().all(Option::is_some));
        let map = parse_poses_json(&format!("{{\"b.ply\": {id}}}"), p, &files).unwrap();
        assert!(map[0].is_none() && map[1].is_some() && map[2].is_none());
        assert!(parse_poses_json(&format!("[{id},{id}]"), p, &files).is_err());
        assert!(parse_poses_json(&format!("{{\"z.ply\": {id}}}"), p, &files).is_err());
        assert!(parse_poses_json("[[1,0],[0,1]]", p, &files).is_err());
    }
}
