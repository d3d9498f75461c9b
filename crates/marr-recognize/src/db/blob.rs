//! Compact, versioned binary encodings of a mesh and a range image (all little-endian).
//!
//! **Mesh, format 1** (`MARRMESH`), bit-exact:
//! ```text
//! 0   magic "MARRMESH"                 8 bytes
//! 8   format version (1)               u32
//! 12  flags: bit 0 face labels, bit 1 vertex normals   u32
//! 16  vertex count nv                  u64
//! 24  face count nf                    u64
//! 32  vertices                         nv * 3 f64
//!     faces                            nf * 3 u32
//!     face labels (flag bit 0)         nf u32
//!     vertex normals (flag bit 1)      nv * 3 f64
//! ```
//! Vertex colours and extra scalars are not stored. 10k triangles on 5k vertices take
//! 32 + 120 000 + 120 000 (+ 40 000 labels) bytes.
//!
//! **Range image, format 1** (`MARRVIEW`):
//! ```text
//! 0   magic "MARRVIEW"                 8 bytes
//! 8   format version (1)               u32
//! 12  value encoding: 1 depth f32, 2 xyz f32, 3 xyz f64   u32
//! 16  width, height                    u32, u32
//! 24  flags: bit 0 labels              u32
//! 28  valid count nvalid               u64
//! 36  validity bitmask, row-major, LSB first   ceil(w*h/8) bytes
//!     values of the valid pixels only  nvalid * (4 | 12 | 24) bytes
//!     labels (flag bit 0): run count r u32, then r * (run length u32, label u32)
//! ```
//! Depth is the sensor-frame `z`; on decoding, points are `sensor.unproject(col, row, z)`.
//! A 640 x 480 view with a third of its pixels valid takes about 38 KB of mask, 410 KB of
//! depth and a few KB of label runs (see the `db_roundtrip` test for measured figures).
//!
//! Decoders check every count against the bytes present before allocating and validate
//! face indices, so a damaged blob is a [`DbError::BadBlob`], never a panic.

use super::{DbError, ViewEncoding};
use marr_geom::{Isometry3, Point3, RangeImage, SensorModel, TriangleMesh, Vector3};

/// Current mesh blob format.
pub const MESH_FORMAT_VERSION: u32 = 1;
/// Current range-image blob format.
pub const VIEW_FORMAT_VERSION: u32 = 1;

const MESH_MAGIC: &[u8; 8] = b"MARRMESH";
const VIEW_MAGIC: &[u8; 8] = b"MARRVIEW";
const MESH_HEADER: usize = 32;
const VIEW_HEADER: usize = 36;

/// Encodes a mesh (see the module doc).
///
/// # Errors
/// [`DbError::InvalidInput`] when the mesh fails `TriangleMesh::validate`.
pub fn encode_mesh(mesh: &TriangleMesh) -> Result<Vec<u8>, DbError> {
    mesh.validate().map_err(|e| DbError::InvalidInput {
        detail: format!("mesh: {e}"),
    })?;
    let nv = mesh.vertices.len();
    let nf = mesh.faces.len();
    let mut flags = 0u32;
    if mesh.face_labels.is_some() {
        flags |= 1;
    }
    if mesh.vertex_normals.is_some() {
        flags |= 2;
    }
    let mut size = MESH_HEADER + nv * 24 + nf * 12;
    if mesh.face_labels.is_some() {
        size += nf * 4;
    }
    if mesh.vertex_normals.is_some() {
        size += nv * 24;
    }
    let mut out = Vec::with_capacity(size);
    out.extend_from_slice(MESH_MAGIC);
    out.extend_from_slice(&MESH_FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&(nv as u64).to_le_bytes());
    out.extend_from_slice(&(nf as u64).to_le_bytes());
    for p in &mesh.vertices {
        for c in [p.x, p.y, p.z] {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in &mesh.faces {
        for v in f {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    if let Some(labels) = &mesh.face_labels {
        for l in labels {
            out.extend_from_slice(&l.to_le_bytes());
        }
    }
    if let Some(normals) = &mesh.vertex_normals {
        for n in normals {
            for c in [n.x, n.y, n.z] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    debug_assert_eq!(out.len(), size);
    Ok(out)
}

/// A bounds-checked little-endian reader.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    fn err(&self, detail: impl Into<String>) -> DbError {
        DbError::BadBlob {
            what: self.what,
            offset: self.pos,
            detail: detail.into(),
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], DbError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.bytes.len());
        match end {
            Some(end) => {
                let s = &self.bytes[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(self.err(format!(
                "need {n} bytes, {} left",
                self.bytes.len() - self.pos
            ))),
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DbError> {
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    fn u32(&mut self) -> Result<u32, DbError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    fn u64(&mut self) -> Result<u64, DbError> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    fn left(&self) -> usize {
        self.bytes.len() - self.pos
    }

    /// Checks that `count` items of `item_bytes` each fit in what is left; returns the count.
    fn fits(&self, count: u64, item_bytes: usize, name: &str) -> Result<usize, DbError> {
        let n =
            usize::try_from(count).map_err(|_| self.err(format!("{name} {count} too large")))?;
        match n.checked_mul(item_bytes) {
            Some(b) if b <= self.left() => Ok(n),
            _ => Err(self.err(format!(
                "{name} {count} needs {} bytes of {item_bytes}, only {} left",
                count,
                self.left()
            ))),
        }
    }
}

fn f64s(chunk: &[u8]) -> impl Iterator<Item = f64> + '_ {
    chunk
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
}

fn f32s(chunk: &[u8]) -> impl Iterator<Item = f32> + '_ {
    chunk
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

fn u32s(chunk: &[u8]) -> impl Iterator<Item = u32> + '_ {
    chunk
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

fn points3(chunk: &[u8]) -> Vec<Point3<f64>> {
    let v: Vec<f64> = f64s(chunk).collect();
    v.chunks_exact(3)
        .map(|c| Point3::new(c[0], c[1], c[2]))
        .collect()
}

/// Decodes [`encode_mesh`]'s output.
///
/// # Errors
/// [`DbError::BadBlob`] for a wrong magic, an unknown version, counts that do not match the
/// bytes, trailing bytes or a face index past the vertices.
pub fn decode_mesh(bytes: &[u8]) -> Result<TriangleMesh, DbError> {
    let mut r = Reader {
        bytes,
        pos: 0,
        what: "mesh",
    };
    if r.take(8)? != MESH_MAGIC {
        return Err(DbError::BadBlob {
            what: "mesh",
            offset: 0,
            detail: "magic is not MARRMESH".into(),
        });
    }
    let version = r.u32()?;
    if version != MESH_FORMAT_VERSION {
        return Err(r.err(format!(
            "mesh format {version} unknown (this build reads {MESH_FORMAT_VERSION})"
        )));
    }
    let flags = r.u32()?;
    if flags & !3 != 0 {
        return Err(r.err(format!("unknown mesh flags {flags:#x}")));
    }
    let nv_raw = r.u64()?;
    let nf_raw = r.u64()?;
    let nv = r.fits(nv_raw, 24, "vertex count")?;
    let vertices = points3(r.take(nv * 24)?);
    let nf = r.fits(nf_raw, 12, "face count")?;
    let face_start = r.pos;
    let idx: Vec<u32> = u32s(r.take(nf * 12)?).collect();
    let mut faces = Vec::with_capacity(nf);
    for (fi, c) in idx.chunks_exact(3).enumerate() {
        if c.iter().any(|&v| v as usize >= nv) {
            return Err(DbError::BadBlob {
                what: "mesh",
                offset: face_start + fi * 12,
                detail: format!("face {fi} refers past the {nv} vertices: {c:?}"),
            });
        }
        faces.push([c[0], c[1], c[2]]);
    }
    let face_labels = if flags & 1 != 0 {
        r.fits(nf_raw, 4, "face label count")?;
        Some(u32s(r.take(nf * 4)?).collect())
    } else {
        None
    };
    let vertex_normals = if flags & 2 != 0 {
        r.fits(nv_raw, 24, "vertex normal count")?;
        Some(
            points3(r.take(nv * 24)?)
                .into_iter()
                .map(|p| p.coords)
                .collect::<Vec<Vector3<f64>>>(),
        )
    } else {
        None
    };
    if r.left() != 0 {
        return Err(r.err(format!("{} trailing bytes", r.left())));
    }
    Ok(TriangleMesh {
        vertices,
        faces,
        vertex_normals,
        face_labels,
        ..Default::default()
    })
}

/// The encoding [`ViewEncoding::Auto`] resolves to for this image.
pub fn resolve_view_encoding(image: &RangeImage, encoding: ViewEncoding) -> ViewEncoding {
    match encoding {
        ViewEncoding::Auto => {
            if points_on_rays(image) {
                ViewEncoding::DepthF32
            } else {
                ViewEncoding::XyzF32
            }
        }
        e => e,
    }
}

/// Whether every valid point re-projects from its depth to itself (relative error < 1e-6).
fn points_on_rays(image: &RangeImage) -> bool {
    if !matches!(
        image.sensor,
        SensorModel::Pinhole(_) | SensorModel::Orthographic { .. }
    ) {
        return false;
    }
    for row in 0..image.height {
        for col in 0..image.width {
            let i = row * image.width + col;
            if !image.valid[i] {
                continue;
            }
            let p = image.points[i];
            match image.sensor.unproject(col as f64, row as f64, p.z) {
                Some(q) if (q - p).norm() <= 1e-6 * p.coords.norm().max(1e-12) => {}
                _ => return false,
            }
        }
    }
    true
}

/// Encodes a range image's grid, validity, points and labels (see the module doc). The pose
/// and sensor model are stored beside the blob, not in it.
///
/// # Errors
/// [`DbError::InvalidInput`] for an image that fails `RangeImage::validate`, a dimension
/// above `u32::MAX`, a valid pixel with a non-finite point, or `DepthF32` for an image whose
/// points are not on their pixel rays.
pub fn encode_range_image(image: &RangeImage, encoding: ViewEncoding) -> Result<Vec<u8>, DbError> {
    image.validate().map_err(|e| DbError::InvalidInput {
        detail: format!("range image: {e}"),
    })?;
    let (w, h) = match (u32::try_from(image.width), u32::try_from(image.height)) {
        (Ok(w), Ok(h)) => (w, h),
        _ => {
            return Err(DbError::InvalidInput {
                detail: format!("range image {}x{} too large", image.width, image.height),
            })
        }
    };
    let n = image.width * image.height;
    let encoding = resolve_view_encoding(image, encoding);
    if encoding == ViewEncoding::DepthF32 && !points_on_rays(image) {
        return Err(DbError::InvalidInput {
            detail: "depth encoding needs every valid point on its pixel's ray (pinhole or orthographic); use xyz".into(),
        });
    }
    let (code, per) = match encoding {
        ViewEncoding::DepthF32 | ViewEncoding::Auto => (1u32, 4usize),
        ViewEncoding::XyzF32 => (2, 12),
        ViewEncoding::XyzF64 => (3, 24),
    };
    let valid_count = image.valid.iter().filter(|&&v| v).count();
    let runs = image.labels.as_ref().map(|l| label_runs(l));
    let mut out = Vec::with_capacity(
        VIEW_HEADER
            + n.div_ceil(8)
            + valid_count * per
            + runs.as_ref().map_or(0, |r| 4 + 8 * r.len()),
    );
    out.extend_from_slice(VIEW_MAGIC);
    out.extend_from_slice(&VIEW_FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&code.to_le_bytes());
    out.extend_from_slice(&w.to_le_bytes());
    out.extend_from_slice(&h.to_le_bytes());
    out.extend_from_slice(&u32::from(runs.is_some()).to_le_bytes());
    out.extend_from_slice(&(valid_count as u64).to_le_bytes());
    let mut mask = vec![0u8; n.div_ceil(8)];
    for (i, _) in image.valid.iter().enumerate().filter(|(_, &v)| v) {
        mask[i / 8] |= 1 << (i % 8);
    }
    out.extend_from_slice(&mask);
    for (i, p) in image.points.iter().enumerate() {
        if !image.valid[i] {
            continue;
        }
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(DbError::InvalidInput {
                detail: format!("valid pixel {i} has a non-finite point"),
            });
        }
        match encoding {
            ViewEncoding::DepthF32 | ViewEncoding::Auto => {
                out.extend_from_slice(&(p.z as f32).to_le_bytes())
            }
            ViewEncoding::XyzF32 => {
                for c in [p.x, p.y, p.z] {
                    out.extend_from_slice(&(c as f32).to_le_bytes());
                }
            }
            ViewEncoding::XyzF64 => {
                for c in [p.x, p.y, p.z] {
                    out.extend_from_slice(&c.to_le_bytes());
                }
            }
        }
    }
    if let Some(runs) = runs {
        out.extend_from_slice(&(runs.len() as u32).to_le_bytes());
        for (len, label) in runs {
            out.extend_from_slice(&len.to_le_bytes());
            out.extend_from_slice(&label.to_le_bytes());
        }
    }
    Ok(out)
}

/// Run-length code of a label array: (run length, label) pairs, runs at most `u32::MAX`.
fn label_runs(labels: &[u32]) -> Vec<(u32, u32)> {
    let mut runs: Vec<(u32, u32)> = Vec::new();
    for &l in labels {
        match runs.last_mut() {
            Some((len, label)) if *label == l && *len < u32::MAX => *len += 1,
            _ => runs.push((1, l)),
        }
    }
    runs
}

/// Decodes [`encode_range_image`]'s output into an image with the given sensor and pose.
///
/// # Errors
/// [`DbError::BadBlob`] for a wrong magic or version, counts that do not match the bytes,
/// a mask whose population differs from the valid count, label runs that do not cover the
/// grid, trailing bytes, or a depth encoding with a sensor without closed-form rays.
pub fn decode_range_image(
    bytes: &[u8],
    sensor: SensorModel,
    world_from_sensor: Isometry3<f64>,
) -> Result<RangeImage, DbError> {
    let mut r = Reader {
        bytes,
        pos: 0,
        what: "view",
    };
    if r.take(8)? != VIEW_MAGIC {
        return Err(DbError::BadBlob {
            what: "view",
            offset: 0,
            detail: "magic is not MARRVIEW".into(),
        });
    }
    let version = r.u32()?;
    if version != VIEW_FORMAT_VERSION {
        return Err(r.err(format!(
            "view format {version} unknown (this build reads {VIEW_FORMAT_VERSION})"
        )));
    }
    let code = r.u32()?;
    let per = match code {
        1 => 4,
        2 => 12,
        3 => 24,
        c => return Err(r.err(format!("unknown value encoding {c}"))),
    };
    let w = r.u32()? as usize;
    let h = r.u32()? as usize;
    let flags = r.u32()?;
    if flags & !1 != 0 {
        return Err(r.err(format!("unknown view flags {flags:#x}")));
    }
    let valid_raw = r.u64()?;
    let n = w
        .checked_mul(h)
        .ok_or_else(|| r.err(format!("{w}x{h} overflows")))?;
    let mask_len = n.div_ceil(8);
    let mask_at = r.pos;
    r.fits(mask_len as u64, 1, "validity mask bytes")?;
    let mask = r.take(mask_len)?;
    let pop: usize = mask.iter().map(|b| b.count_ones() as usize).sum();
    let nvalid = r.fits(valid_raw, per, "valid count")?;
    if pop != nvalid || (n % 8 != 0 && mask[mask_len - 1] >> (n % 8) != 0) {
        return Err(DbError::BadBlob {
            what: "view",
            offset: mask_at,
            detail: format!("validity mask holds {pop} pixels, header says {nvalid}"),
        });
    }
    if code == 1
        && !matches!(
            sensor,
            SensorModel::Pinhole(_) | SensorModel::Orthographic { .. }
        )
    {
        return Err(r.err(format!(
            "depth-encoded view with a {} sensor (no closed-form rays)",
            sensor.kind()
        )));
    }
    let values = r.take(nvalid * per)?;
    let mut image = RangeImage::new(w, h, sensor);
    image.world_from_sensor = world_from_sensor;
    let mut k = 0usize;
    for i in 0..n {
        if mask[i / 8] & (1 << (i % 8)) == 0 {
            continue;
        }
        let chunk = &values[k * per..(k + 1) * per];
        k += 1;
        let p = match code {
            1 => {
                let z = f32s(chunk).next().unwrap_or(f32::NAN) as f64;
                let (row, col) = (i / w, i % w);
                image
                    .sensor
                    .unproject(col as f64, row as f64, z)
                    .unwrap_or(Point3::new(f64::NAN, f64::NAN, f64::NAN))
            }
            2 => {
                let c: Vec<f64> = f32s(chunk).map(f64::from).collect();
                Point3::new(c[0], c[1], c[2])
            }
            _ => {
                let c: Vec<f64> = f64s(chunk).collect();
                Point3::new(c[0], c[1], c[2])
            }
        };
        image.points[i] = p;
        image.valid[i] = true;
    }
    if flags & 1 != 0 {
        let nruns_raw = r.u32()?;
        let nruns = r.fits(u64::from(nruns_raw), 8, "label run count")?;
        let mut labels = Vec::with_capacity(n);
        let runs_at = r.pos;
        for (len, label) in u32s(r.take(nruns * 8)?)
            .collect::<Vec<_>>()
            .chunks_exact(2)
            .map(|c| (c[0] as usize, c[1]))
        {
            if labels.len() + len > n {
                return Err(DbError::BadBlob {
                    what: "view",
                    offset: runs_at,
                    detail: format!("label runs exceed the {n} pixels"),
                });
            }
            labels.resize(labels.len() + len, label);
        }
        if labels.len() != n {
            return Err(DbError::BadBlob {
                what: "view",
                offset: runs_at,
                detail: format!("label runs cover {} of {n} pixels", labels.len()),
            });
        }
        image.labels = Some(labels);
    }
    if r.left() != 0 {
        return Err(r.err(format!("{} trailing bytes", r.left())));
    }
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_mesh_blobs_are_errors_not_panics() {
        let mesh = TriangleMesh {
            vertices: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
            ],
            faces: vec![[0, 1, 2]],
            face_labels: Some(vec![7]),
            ..Default::default()
        };
        let b = encode_mesh(&mesh).unwrap();
        assert_eq!(b.len(), 32 + 72 + 12 + 4);
        assert_eq!(decode_mesh(&b).unwrap(), mesh);
        for cut in 0..b.len() {
            assert!(decode_mesh(&b[..cut]).is_err(), "cut at {cut} decoded");
        }
        let mut bad = b.clone();
        bad[32 + 72] = 9; // face index 9 of 3 vertices
        assert!(matches!(
            decode_mesh(&bad),
            Err(DbError::BadBlob { offset: 104, .. })
        ));
        let mut huge = b.clone();
        huge[16..24].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(decode_mesh(&huge).is_err());
    }

    #[test]
    fn truncated_view_blobs_are_errors_not_panics() {
        let sensor = SensorModel::Orthographic {
            x0: 0.0,
            y0: 0.0,
            dx: 0.01,
            dy: 0.01,
        };
        let mut img = RangeImage::new(5, 3, sensor.clone());
        img.set(1, 2, Point3::new(0.02, 0.01, 1.5)).unwrap();
        img.labels = Some(vec![0, 0, 0, 0, 0, 0, 0, 4, 0, 0, 0, 0, 0, 0, 0]);
        let b = encode_range_image(&img, ViewEncoding::Auto).unwrap();
        // header + 2 mask bytes + one f32 depth + 1 run count + 3 runs
        assert_eq!(b.len(), 36 + 2 + 4 + 4 + 3 * 8);
        let back = decode_range_image(&b, sensor.clone(), Isometry3::identity()).unwrap();
        assert_eq!(back.valid, img.valid);
        assert_eq!(back.labels, img.labels);
        assert!((back.points[7] - img.points[7]).norm() < 1e-7);
        for cut in 0..b.len() {
            assert!(
                decode_range_image(&b[..cut], sensor.clone(), Isometry3::identity()).is_err(),
                "cut at {cut} decoded"
            );
        }
    }
}
