//! `marr scan MODEL --sensor pinhole|ortho|triangulation --pose ... --out RANGE`: simulate a
//! range scan of one or several meshes and write it.
//!
//! [`scan_mesh`] / [`scan_parts`] ray-cast the meshes through `marr_sim`'s BVH with a
//! [`SimSensor`] and a [`NoiseModel`] and return the [`SimScan`] (range image + per-pixel
//! part, face, surface label and normal truth) with its 16-bit label image. [`write_scan`]
//! writes the range image as an organised binary little-endian PCD (`WIDTH x HEIGHT`, NaN
//! x/y/z where there is no return) and the labels as a 16-bit grey PNG, with a coloured
//! preview of them beside it (`<stem>_preview.png`, [`crate::render::preview_path`]: the
//! [`crate::render::label_color`] palette, 0 black), since most viewers show 16-bit labels
//! black. The sensor, noise and pose a request names are built by `marr_sim::scan_setup`
//! ([`sim_sensor`], [`noise_model`], [`orbit_pose`], [`default_view`], re-exported here).
//!
//! # The 16-bit label image
//! Row-major like the range image, 0 where there is no return. A single-part scan stores
//! `surface label + 1` (the mesh's `face_labels`, else its face index, plus one); a scan of
//! several parts stores the combined label `part_id * label_stride + surface label` of
//! `marr_sim::scene` (stride 1000 for labelled CAD parts: part 2, surface 5 = 2005). A value
//! that does not fit in 16 bits is a [`ScanError::LabelOverflow`].

use marr_geom::{Isometry3, TriangleMesh};
use marr_io::{Document, Encoding, Format, Geometry, IoError, WriteOptions};
use marr_sim::analytic::SimError;
pub use marr_sim::scan_setup::{
    default_view, noise_model, orbit_pose, sim_sensor, NoiseKind, SensorKind,
};
use marr_sim::scene::{Scene, SimScan};
use marr_sim::sensor::{NoiseModel, PixelStatus, SimSensor};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Errors of the scan pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScanError {
    /// The simulator rejected the input (empty mesh, bad sensor or noise parameters).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Writing the range image failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A label does not fit in the 16-bit PNG.
    #[error("label {label} at pixel {pixel} does not fit a 16-bit PNG (max 65535)")]
    LabelOverflow {
        /// The label.
        label: u64,
        /// Row-major pixel index.
        pixel: usize,
    },
    /// Writing the label PNG failed.
    #[error("cannot write label PNG {path}: {reason}")]
    Png {
        /// Target file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The target exists and overwriting was not asked for.
    #[error("{path} exists (pass overwrite / --force to replace it)")]
    WouldOverwrite {
        /// Target file.
        path: PathBuf,
    },
}

/// What to scan with (the CLI flags).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanRequest {
    /// The sensor.
    pub sensor: SimSensor,
    /// Pose of the sensor in the model's (world) frame; `None` = [`default_view`].
    pub world_from_sensor: Option<Isometry3<f64>>,
    /// The noise.
    pub noise: NoiseModel,
}

impl Default for ScanRequest {
    /// A 640 x 480 PrimeSense pinhole at the default view, no noise.
    fn default() -> Self {
        Self {
            sensor: SimSensor::PRIMESENSE_VGA,
            world_from_sensor: None,
            noise: NoiseModel::default(),
        }
    }
}

/// Counts and timing of a scan (the JSON of `marr scan --json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ScanSummary {
    /// `pinhole`, `orthographic` or `scanner` (triangulation).
    pub sensor: String,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pixels with a point.
    pub valid: usize,
    /// Pixels whose ray hit nothing.
    pub no_hit: usize,
    /// Mixed pixels (blends at depth edges).
    pub mixed: usize,
    /// Returns lost at grazing incidence.
    pub grazing_dropouts: usize,
    /// Triangulation: lit points the camera could not see.
    pub camera_shadows: usize,
    /// Parts in the scene.
    pub parts: usize,
    /// Stride of the combined label encoding.
    pub label_stride: u32,
    /// Seconds spent building the BVHs.
    pub build_seconds: f64,
    /// Seconds spent casting and adding noise.
    pub scan_seconds: f64,
}

/// A finished scan: the simulator's output, the 16-bit label image and a summary.
#[derive(Debug, Clone)]
pub struct ScanOutput {
    /// Range image and per-pixel truth.
    pub scan: SimScan,
    /// The 16-bit label image (module docs), row-major.
    pub label_image: Vec<u16>,
    /// Counts and timing.
    pub summary: ScanSummary,
}

/// One mesh of a multi-part scan.
#[derive(Debug, Clone, Copy)]
pub struct PartInput<'a> {
    /// The mesh, in its own frame.
    pub mesh: &'a TriangleMesh,
    /// Where it sits in the world.
    pub world_from_part: Isometry3<f64>,
    /// Its id (`>= 1`, unique).
    pub part_id: u32,
}

/// Scans one mesh (part id 1, at the world origin).
///
/// # Errors
/// As [`scan_parts`].
pub fn scan_mesh(mesh: &TriangleMesh, req: &ScanRequest) -> Result<ScanOutput, ScanError> {
    scan_parts(
        &[PartInput {
            mesh,
            world_from_part: Isometry3::identity(),
            part_id: 1,
        }],
        req,
    )
}

/// Scans several posed meshes (closest hit over all parts; they occlude each other).
///
/// # Errors
/// [`ScanError::Sim`] for an empty mesh, a bad part id, sensor or noise model;
/// [`ScanError::LabelOverflow`] when a label does not fit 16 bits.
pub fn scan_parts(parts: &[PartInput<'_>], req: &ScanRequest) -> Result<ScanOutput, ScanError> {
    let t0 = std::time::Instant::now();
    let mut scene = Scene::new();
    for p in parts {
        scene.add_part(p.mesh, p.world_from_part, p.part_id)?;
    }
    let build_seconds = t0.elapsed().as_secs_f64();
    let bounds = scene.bounding_box().ok_or(SimError::EmptyMesh {
        faces: 0,
        degenerate: 0,
    })?;
    let pose = req
        .world_from_sensor
        .unwrap_or_else(|| default_view(&bounds, &req.sensor));
    let t1 = std::time::Instant::now();
    let scan = scene.scan(&req.sensor, &pose, &req.noise)?;
    let scan_seconds = t1.elapsed().as_secs_f64();
    let label_image = label_image_u16(&scan, parts.len() == 1)?;
    let counts = scan.status_counts();
    let summary = ScanSummary {
        sensor: scan.image.sensor.kind().to_string(),
        width: scan.image.width,
        height: scan.image.height,
        valid: scan.image.valid_count(),
        no_hit: counts[PixelStatus::NoHit as usize],
        mixed: counts[PixelStatus::Mixed as usize],
        grazing_dropouts: counts[PixelStatus::GrazingDropout as usize],
        camera_shadows: counts[PixelStatus::CameraShadow as usize],
        parts: parts.len(),
        label_stride: scan.label_stride,
        build_seconds,
        scan_seconds,
    };
    Ok(ScanOutput {
        scan,
        label_image,
        summary,
    })
}

/// The 16-bit label image of a scan (module docs): `surface + 1` for a single part, the
/// combined label otherwise; 0 where there is no return.
///
/// # Errors
/// [`ScanError::LabelOverflow`] for the first label above 65535.
pub fn label_image_u16(scan: &SimScan, single_part: bool) -> Result<Vec<u16>, ScanError> {
    let combined = scan.image.labels.as_deref().unwrap_or(&[]);
    (0..scan.image.len())
        .map(|i| {
            if !scan.image.valid[i] {
                return Ok(0);
            }
            let label: u64 = if single_part {
                scan.surface[i] as u64 + 1
            } else {
                combined.get(i).copied().unwrap_or(0) as u64
            };
            u16::try_from(label).map_err(|_| ScanError::LabelOverflow { label, pixel: i })
        })
        .collect()
}

/// Writes the range image as an organised binary PCD at `pcd_path`, the label image as a
/// 16-bit grey PNG at `png_path` and its coloured preview at
/// [`crate::render::preview_path`]`(png_path)`; no file is replaced unless `overwrite`, and
/// all three are checked before any is written. Each file is written to a temporary sibling
/// and renamed, so a failed write leaves no partial file.
///
/// # Errors
/// [`ScanError::WouldOverwrite`], [`ScanError::Io`] or [`ScanError::Png`].
pub fn write_scan(
    out: &ScanOutput,
    pcd_path: &Path,
    png_path: &Path,
    overwrite: bool,
) -> Result<(), ScanError> {
    let preview = crate::render::preview_path(png_path);
    for p in [pcd_path, png_path, preview.as_path()] {
        marr_io::output::check_output_file(p, overwrite).map_err(|e| match e {
            marr_io::IoError::WouldOverwrite { path } => ScanError::WouldOverwrite { path },
            other => other.into(),
        })?;
    }
    let doc = Document::new(Geometry::Range(out.scan.image.clone()));
    let opts = WriteOptions {
        encoding: Encoding::BinaryLittleEndian,
        overwrite,
        format: Some(Format::Pcd),
        depth_units_per_m: None,
    };
    marr_io::write_path(&doc, pcd_path, &opts)?;
    let (w, h) = (out.scan.image.width, out.scan.image.height);
    write_label_png(&out.label_image, w, h, png_path, overwrite)?;
    let labels: Vec<u32> = out.label_image.iter().map(|&l| u32::from(l)).collect();
    crate::render::save_png(
        &crate::render::label_image(&labels, w, h),
        &preview,
        overwrite,
    )
    .map_err(|reason| ScanError::Png {
        path: preview.clone(),
        reason,
    })
}

/// Writes `range.pcd`, `labels.png` and `labels_preview.png` into `dir` (created if
/// missing; its parent must exist); returns the paths of the first two.
///
/// # Errors
/// As [`write_scan`]; [`ScanError::Png`] if the directory cannot be created.
pub fn write_scan_dir(
    out: &ScanOutput,
    dir: &Path,
    overwrite: bool,
) -> Result<(PathBuf, PathBuf), ScanError> {
    if !dir.is_dir() {
        std::fs::create_dir(dir).map_err(|e| ScanError::Png {
            path: dir.to_path_buf(),
            reason: format!("cannot create directory: {e}"),
        })?;
    }
    let pcd = dir.join("range.pcd");
    let png = dir.join("labels.png");
    write_scan(out, &pcd, &png, overwrite)?;
    Ok((pcd, png))
}

/// Writes a row-major 16-bit grey image as PNG (whole: `marr_io::output::write_file`).
fn write_label_png(
    labels: &[u16],
    w: usize,
    h: usize,
    path: &Path,
    overwrite: bool,
) -> Result<(), ScanError> {
    let err = |reason: String| ScanError::Png {
        path: path.to_path_buf(),
        reason,
    };
    if labels.len() != w * h || w == 0 || h == 0 {
        return Err(err(format!(
            "{} labels for a {w} x {h} image",
            labels.len()
        )));
    }
    let wide: Vec<u32> = labels.iter().map(|&l| u32::from(l)).collect();
    let buf = crate::render::encode_label_png(&wide, w, h).map_err(|e| err(e.to_string()))?;
    Ok(marr_io::output::write_file(path, &buf, overwrite)?)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use marr_geom::{Point3, Vector3};
    use marr_sim::analytic::look_at;
    use marr_sim::scene::primitives::{box_mesh, icosphere};

    fn temp_dir(tag: &str) -> PathBuf {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        std::env::temp_dir().join(format!("marr-scan-{tag}-{}-{nanos}", std::process::id()))
    }

    #[test]
    fn scan_round_trips_through_pcd_and_png() {
        let cube = box_mesh(Point3::new(-0.1, -0.1, -0.1), Point3::new(0.1, 0.1, 0.1));
        let req = ScanRequest {
            sensor: SimSensor::Pinhole {
                intrinsics: marr_geom::PinholeIntrinsics {
                    fx: 100.0,
                    fy: 100.0,
                    cx: 39.5,
                    cy: 29.5,
                },
                width: 80,
                height: 60,
            },
            world_from_sensor: Some(look_at(
                &Point3::new(0.4, 0.3, 0.6),
                &Point3::origin(),
                &Vector3::z(),
            )),
            noise: NoiseModel::default(),
        };
        let out = scan_mesh(&cube, &req).unwrap();
        let valid = out.summary.valid;
        assert!(
            valid > 500 && valid < 80 * 60,
            "cube covers part of the image: {valid}"
        );
        // Three sides of the cube are visible from a corner view.
        let mut sides: Vec<u16> = out.label_image.iter().copied().filter(|&l| l > 0).collect();
        sides.sort_unstable();
        sides.dedup();
        assert_eq!(sides.len(), 3, "three visible sides: {sides:?}");
        let dir = temp_dir("rt");
        let (pcd, png) = write_scan_dir(&out, &dir, false).unwrap();
        assert!(matches!(
            write_scan_dir(&out, &dir, false),
            Err(ScanError::WouldOverwrite { .. })
        ));
        let doc = marr_io::read_path(&pcd, &marr_io::ReadOptions::default()).unwrap();
        let Geometry::Range(img) = doc.geometry else {
            panic!("organised PCD reads back as a range image")
        };
        assert_eq!((img.width, img.height), (80, 60));
        assert_eq!(
            img.valid_count(),
            valid,
            "NaN = no return survives the round trip"
        );
        for i in 0..img.len() {
            if img.valid[i] {
                // PCD stores f32: 1e-6 relative.
                let d = (img.points[i] - out.scan.image.points[i]).norm();
                assert!(d < 1e-6, "pixel {i} moved {d} m");
            }
        }
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0u8; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (80, 60));
        assert_eq!(info.bit_depth, png::BitDepth::Sixteen);
        let back: Vec<u16> = buf[..info.buffer_size()]
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(back, out.label_image);
        // The coloured preview beside it: same size, each pixel its label's palette colour
        // (0 black), so the three visible sides show in three different bright colours.
        let preview = image::open(dir.join("labels_preview.png"))
            .unwrap()
            .into_rgb8();
        assert_eq!(preview.dimensions(), (80, 60));
        let mut side_colors = std::collections::BTreeMap::new();
        for (i, &l) in back.iter().enumerate() {
            let px = preview.get_pixel((i % 80) as u32, (i / 80) as u32).0;
            assert_eq!(px, crate::render::label_color(u32::from(l)).0, "pixel {i}");
            if l > 0 {
                assert_ne!(px, [0, 0, 0], "labelled pixel {i} is not black");
                side_colors.insert(l, px);
            }
        }
        let distinct: std::collections::BTreeSet<_> = side_colors.values().collect();
        assert_eq!(distinct.len(), 3, "one colour per side: {side_colors:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn multi_part_labels_use_the_combined_encoding_and_overflow_is_typed() {
        let cube = box_mesh(Point3::new(-0.1, -0.1, -0.1), Point3::new(0.1, 0.1, 0.1));
        let parts = [
            PartInput {
                mesh: &cube,
                world_from_part: Isometry3::translation(-0.15, 0.0, 0.0),
                part_id: 2,
            },
            PartInput {
                mesh: &cube,
                world_from_part: Isometry3::translation(0.15, 0.0, 0.0),
                part_id: 3,
            },
        ];
        let out = scan_parts(&parts, &ScanRequest::default()).unwrap();
        let mut seen: Vec<u16> = out.label_image.iter().copied().filter(|&l| l > 0).collect();
        seen.sort_unstable();
        seen.dedup();
        // The default view from above the pair sees the +z side (label 5) of both cubes
        // and, in perspective, the inner sides: +x (1) of part 2 and -x (0) of part 3.
        assert_eq!(seen, vec![2001, 2005, 3000, 3005]);
        // An unlabelled 20480-face sphere in a two-part scene: stride 100000 > 65535.
        let sphere = icosphere(0.1, 5);
        let parts = [
            PartInput {
                mesh: &sphere,
                world_from_part: Isometry3::identity(),
                part_id: 1,
            },
            PartInput {
                mesh: &cube,
                world_from_part: Isometry3::translation(0.5, 0.0, 0.0),
                part_id: 2,
            },
        ];
        assert!(matches!(
            scan_parts(&parts, &ScanRequest::default()),
            Err(ScanError::LabelOverflow { .. })
        ));
        let empty = TriangleMesh::default();
        assert!(matches!(
            scan_mesh(&empty, &ScanRequest::default()),
            Err(ScanError::Sim(SimError::EmptyMesh { .. }))
        ));
    }
}
