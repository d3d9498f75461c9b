//! RGB-D frames: a depth image or an organised cloud with colour registered per pixel.
//!
//! - **Colour images** ([`read_color_image`]): 8-bit PNG, JPEG or TIFF (RGB, RGBA or grey),
//!   decoded by the `image` crate into sRGB `Rgba` pixels.
//! - **Association files** ([`parse_associations`]): Open3D / Redwood `rgbd.match`
//!   (`depth/00000.png color/00000.jpg` per line) and TUM `associations.txt`
//!   (`t rgb/….png t depth/….png`, either order). Paths are relative to the file's folder; a
//!   path is the depth one when it has a `depth` component, the colour one when it has
//!   `rgb`, `color`, `colour` or `image`. `#` starts a comment.
//! - **Frames** ([`read_rgbd_frame`]): the frame file is read as usual ([`crate::read_path`]:
//!   depth PNG/TIFF with intrinsics, organised PCD, PLY range grid) and must be organised;
//!   its colour is, in order: the `color` argument; the colour an association file beside the
//!   frame (in its folder or the folder above) lists for it; the colour the frame file holds
//!   (XYZRGB PCDs); none (depth only). An association file that exists but does not list the
//!   frame is an error ([`IoError::MissingAssociation`]), and so is colour of another size
//!   ([`IoError::SizeMismatch`]). An organised cloud without a sensor model gets the pinhole
//!   (or orthographic grid) recovered from its points (`RangeImage::fit_pinhole`).
//!
//! Written by hand: the association parsing and the size checks; decoding is `image`'s.

use crate::{Geometry, IoError, Location, ReadOptions};
use marr_geom::{RangeImage, Rgba};
use std::path::{Path, PathBuf};

/// An 8-bit colour image (sRGB, row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct ColorImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pixels, `width * height`, alpha 255 unless the file has alpha.
    pub pixels: Vec<Rgba>,
}

/// Reads a colour image (PNG, JPEG, TIFF; 8-bit RGB, RGBA or grey).
///
/// # Errors
/// [`IoError::Io`] when the file cannot be read, [`IoError::Parse`] when it cannot be
/// decoded, [`IoError::Unsupported`] for 16-bit or float colour.
pub fn read_color_image(path: &Path) -> Result<ColorImage, IoError> {
    let bytes = std::fs::read(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| IoError::parse("colour image", path, Location::File, e.to_string()))?;
    let img = reader
        .decode()
        .map_err(|e| IoError::parse("colour image", path, Location::File, e.to_string()))?;
    use image::DynamicImage as D;
    if !matches!(
        img,
        D::ImageRgb8(_) | D::ImageRgba8(_) | D::ImageLuma8(_) | D::ImageLumaA8(_)
    ) {
        return Err(IoError::Unsupported {
            format: "colour image",
            path: path.to_path_buf(),
            what: format!(
                "{:?} pixels (colour must be 8-bit RGB, RGBA or grey; a 16-bit grey image is depth)",
                img.color()
            ),
        });
    }
    let rgba = img.to_rgba8();
    let (w, h) = (rgba.width() as usize, rgba.height() as usize);
    let pixels = rgba.pixels().map(|p| p.0).collect();
    Ok(ColorImage {
        width: w,
        height: h,
        pixels,
    })
}

/// Sets `range.colors` from `color`, which must have the range image's size.
///
/// # Errors
/// [`IoError::SizeMismatch`] naming `color_path` and `depth_path`.
pub fn attach_color(
    range: &mut RangeImage,
    color: ColorImage,
    color_path: &Path,
    depth_path: &Path,
) -> Result<(), IoError> {
    if color.width != range.width || color.height != range.height {
        return Err(IoError::SizeMismatch {
            path: color_path.to_path_buf(),
            what: "colour image",
            got_width: color.width,
            got_height: color.height,
            expected_width: range.width,
            expected_height: range.height,
            other: depth_path.to_path_buf(),
        });
    }
    range.colors = Some(color.pixels);
    Ok(())
}

/// One depth / colour pair of an association file (paths as written, relative to its folder).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbdPair {
    /// The depth image.
    pub depth: PathBuf,
    /// The colour image.
    pub color: PathBuf,
    /// 1-based line in the association file.
    pub line: usize,
}

fn role(token: &str) -> Option<bool> {
    let lower = token.to_ascii_lowercase();
    let comps: Vec<&str> = lower.split(['/', '\\']).collect();
    if comps.len() < 2 && !lower.contains('.') {
        return None;
    }
    let dirs = &comps[..comps.len().saturating_sub(1)];
    let has = |w: &str| dirs.iter().any(|c| c.contains(w));
    if has("depth") {
        Some(true)
    } else if has("rgb") || has("color") || has("colour") || has("image") {
        Some(false)
    } else {
        None
    }
}

/// Parses an association file's text (module docs).
///
/// # Errors
/// [`IoError::Parse`] with the line of an entry that does not name one depth and one colour
/// image.
pub fn parse_associations(text: &str, path: &Path) -> Result<Vec<RgbdPair>, IoError> {
    let mut out = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut depth = None;
        let mut color = None;
        for tok in line.split_whitespace() {
            match role(tok) {
                Some(true) => depth = Some(PathBuf::from(tok)),
                Some(false) => color = Some(PathBuf::from(tok)),
                None => {}
            }
        }
        match (depth, color) {
            (Some(depth), Some(color)) => out.push(RgbdPair {
                depth,
                color,
                line: k + 1,
            }),
            _ => {
                return Err(IoError::parse(
                    "association file",
                    path,
                    Location::Line(k + 1),
                    format!("expected a depth path (in a `depth` folder) and a colour path (in `rgb`, `color` or `image`), got {line:?}"),
                ))
            }
        }
    }
    Ok(out)
}

/// Names of association files looked for beside a frame.
pub const ASSOCIATION_FILES: [&str; 3] = ["rgbd.match", "associations.txt", "association.txt"];

/// The colour image an association file beside `depth_path` (in its folder or the one
/// above) lists for it: `Ok(None)` when there is no association file, the file and the
/// colour path when it lists the frame.
///
/// # Errors
/// [`IoError::MissingAssociation`] when an association file exists but does not list the
/// frame; [`IoError::Io`] / [`IoError::Parse`] when it cannot be read.
pub fn find_associated_color(depth_path: &Path) -> Result<Option<(PathBuf, PathBuf)>, IoError> {
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    let Some(me) = canon(depth_path) else {
        return Ok(None);
    };
    let mut dirs = Vec::new();
    if let Some(d) = me.parent() {
        dirs.push(d.to_path_buf());
        if let Some(up) = d.parent() {
            dirs.push(up.to_path_buf());
        }
    }
    for dir in dirs {
        for name in ASSOCIATION_FILES {
            let file = dir.join(name);
            if !file.is_file() {
                continue;
            }
            let text = std::fs::read_to_string(&file).map_err(|source| IoError::Io {
                path: file.clone(),
                source,
            })?;
            let pairs = parse_associations(&text, &file)?;
            for p in pairs {
                if canon(&dir.join(&p.depth)).as_deref() == Some(me.as_path()) {
                    return Ok(Some((file, dir.join(p.color))));
                }
            }
            return Err(IoError::MissingAssociation {
                path: file,
                entry: depth_path.to_path_buf(),
            });
        }
    }
    Ok(None)
}

/// Where a frame's colour came from.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ColorSource {
    /// The colour image given by the caller.
    Given(PathBuf),
    /// The colour image an association file lists for the frame.
    Associated {
        /// The association file.
        file: PathBuf,
        /// The colour image.
        color: PathBuf,
    },
    /// The frame file's own colour (an XYZRGB PCD).
    InFrame,
    /// No colour: depth only.
    None,
}

/// An organised RGB-D frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    /// The range image (sensor frame, metres), with `colors` when there is colour.
    pub image: RangeImage,
    /// Where the colour came from.
    pub color_source: ColorSource,
}

/// Reads an organised frame and its colour (module docs).
///
/// # Errors
/// The reader's errors; [`IoError::Unsupported`] for a frame that is not organised (a cloud
/// or a mesh); [`IoError::MissingAssociation`]; [`IoError::SizeMismatch`].
pub fn read_rgbd_frame(
    frame: &Path,
    color: Option<&Path>,
    opts: &ReadOptions,
) -> Result<RgbdFrame, IoError> {
    let doc = crate::read_path(frame, opts)?;
    let mut image = match doc.geometry {
        Geometry::Range(r) => r,
        other => {
            return Err(IoError::Unsupported {
                format: "RGB-D frame",
                path: frame.to_path_buf(),
                what: format!(
                    "a {} (the hierarchy needs an organised frame: a depth image, an organised PCD or a range grid)",
                    other.kind().replace('_', " ")
                ),
            })
        }
    };
    // Organised clouds carry no intrinsics: recover the pinhole (or orthographic grid) their
    // points were made with, as `marr recognize` does (PCL's Kinect frames fit 525 / 320 /
    // 240 to 0.0002 px).
    if matches!(image.sensor, marr_geom::SensorModel::Scanner { .. })
        && !image.sensor.is_cyberware()
    {
        if let Some(k) = image.fit_pinhole(0.5) {
            image.sensor = marr_geom::SensorModel::Pinhole(k);
        } else if let Some(o) = image.fit_orthographic(0.5) {
            image.sensor = o;
        }
    }
    let source = match color {
        Some(c) => {
            attach_color(&mut image, read_color_image(c)?, c, frame)?;
            ColorSource::Given(c.to_path_buf())
        }
        None => match find_associated_color(frame)? {
            Some((file, c)) => {
                attach_color(&mut image, read_color_image(&c)?, &c, frame)?;
                ColorSource::Associated { file, color: c }
            }
            None if image.colors.is_some() => ColorSource::InFrame,
            None => ColorSource::None,
        },
    };
    Ok(RgbdFrame {
        image,
        color_source: source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn redwood_and_tum_association_lines() {
        let p = Path::new("rgbd.match");
        let v = parse_associations("depth/00000.png color/00000.jpg\n\n# c\n", p).unwrap();
        assert_eq!(
            v,
            vec![RgbdPair {
                depth: "depth/00000.png".into(),
                color: "color/00000.jpg".into(),
                line: 1
            }]
        );
        let v = parse_associations(
            "1305031102.175304 rgb/1305031102.175304.png 1305031102.160407 depth/1305031102.160407.png",
            Path::new("associations.txt"),
        )
        .unwrap();
        assert_eq!(v[0].depth, PathBuf::from("depth/1305031102.160407.png"));
        assert_eq!(v[0].color, PathBuf::from("rgb/1305031102.175304.png"));
        let e = parse_associations("ok\ndepth/1.png\n", p).unwrap_err();
        assert!(
            matches!(
                e,
                IoError::Parse {
                    location: Location::Line(1),
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn colour_of_another_size_is_refused_with_both_files() {
        let mut r = RangeImage::new(
            5,
            3,
            marr_geom::SensorModel::Pinhole(marr_geom::PinholeIntrinsics::PRIMESENSE),
        );
        let c = ColorImage {
            width: 4,
            height: 3,
            pixels: vec![[0, 0, 0, 255]; 12],
        };
        let e = attach_color(&mut r, c, Path::new("c.png"), Path::new("d.png")).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(
                e,
                IoError::SizeMismatch {
                    got_width: 4,
                    expected_width: 5,
                    ..
                }
            ),
            "{msg}"
        );
        assert!(
            msg.contains("c.png") && msg.contains("d.png") && msg.contains("4 x 3"),
            "{msg}"
        );
        assert!(r.colors.is_none(), "nothing attached");
    }

    #[test]
    fn an_association_file_without_the_frame_is_an_error() {
        let dir = std::env::temp_dir().join(format!("marr_rgbd_assoc_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("depth")).unwrap();
        std::fs::write(dir.join("depth/00007.png"), b"not read").unwrap();
        std::fs::write(dir.join("rgbd.match"), "depth/00000.png color/00000.jpg\n").unwrap();
        let e = find_associated_color(&dir.join("depth/00007.png")).unwrap_err();
        assert!(matches!(e, IoError::MissingAssociation { .. }), "{e}");
        assert!(e.to_string().contains("00007.png"), "{e}");
        std::fs::write(dir.join("rgbd.match"), "depth/00007.png color/00007.jpg\n").unwrap();
        let (file, color) = find_associated_color(&dir.join("depth/00007.png"))
            .unwrap()
            .unwrap();
        assert!(file.ends_with("rgbd.match") && color.ends_with("color/00007.jpg"));
        std::fs::remove_file(dir.join("rgbd.match")).unwrap();
        assert_eq!(
            find_associated_color(&dir.join("depth/00007.png")).unwrap(),
            None
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
