//! The PCD header: `VERSION`, `FIELDS`, `SIZE`, `TYPE`, `COUNT`, `WIDTH`, `HEIGHT`,
//! `VIEWPOINT`, `POINTS`, `DATA`, in that order, with `#` comment lines anywhere before
//! `DATA`.

use crate::{IoError, Location};
use std::collections::HashSet;
use std::path::Path;

pub(crate) const FORMAT: &str = "PCD";

/// How the body of a PCD file is stored (the `DATA` line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdData {
    /// Whitespace-separated text, one point per line.
    Ascii,
    /// Packed little-endian records, point-major.
    Binary,
    /// Two little-endian `u32` (compressed size, uncompressed size), then an LZF block whose
    /// content is field-major (all values of the first field, then the second, ...).
    BinaryCompressed,
}

/// The storage type of one value, from `TYPE` and `SIZE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdValueType {
    /// `I 1`.
    I8,
    /// `U 1`.
    U8,
    /// `I 2`.
    I16,
    /// `U 2`.
    U16,
    /// `I 4`.
    I32,
    /// `U 4`.
    U32,
    /// `I 8` (PCL >= 1.13).
    I64,
    /// `U 8` (PCL >= 1.13).
    U64,
    /// `F 4`.
    F32,
    /// `F 8`.
    F64,
}

impl PcdValueType {
    /// The type for a `TYPE` letter and a `SIZE`, if PCD defines it.
    pub fn from_type_size(ty: char, size: usize) -> Option<Self> {
        Some(match (ty, size) {
            ('I', 1) => Self::I8,
            ('U', 1) => Self::U8,
            ('I', 2) => Self::I16,
            ('U', 2) => Self::U16,
            ('I', 4) => Self::I32,
            ('U', 4) => Self::U32,
            ('I', 8) => Self::I64,
            ('U', 8) => Self::U64,
            ('F', 4) => Self::F32,
            ('F', 8) => Self::F64,
            _ => return None,
        })
    }

    /// Bytes per value.
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }

    /// The `TYPE` letter.
    pub fn letter(self) -> char {
        match self {
            Self::I8 | Self::I16 | Self::I32 | Self::I64 => 'I',
            Self::U8 | Self::U16 | Self::U32 | Self::U64 => 'U',
            Self::F32 | Self::F64 => 'F',
        }
    }
}

/// One `FIELDS` entry with its type and `COUNT`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PcdField {
    /// Field name (`x`, `normal_x`, `rgb`, `_` for padding, ...).
    pub name: String,
    /// Storage type.
    pub ty: PcdValueType,
    /// Values per point (`COUNT`; 33 for an FPFH histogram).
    pub count: usize,
}

/// A parsed PCD header.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdHeader {
    /// The `VERSION` value as written (`.5`, `0.7`), empty if absent.
    pub version: String,
    /// The fields in file order.
    pub fields: Vec<PcdField>,
    /// `WIDTH` (columns of an organised cloud, the point count otherwise).
    pub width: u64,
    /// `HEIGHT` (rows; 1 for an unorganised cloud).
    pub height: u64,
    /// `VIEWPOINT tx ty tz qw qx qy qz` if present.
    pub viewpoint: Option<[f64; 7]>,
    /// `POINTS` (always `width * height`).
    pub points: u64,
    /// The `DATA` encoding.
    pub data: PcdData,
    /// Byte offset of the first byte after the `DATA` line.
    pub data_offset: usize,
    /// 1-based line number of the `DATA` line.
    pub data_line: usize,
    /// Comment lines other than the `# .PCD v...` banner, without `#`.
    pub comments: Vec<String>,
}

impl PcdHeader {
    /// Bytes of one point record (sum of `SIZE * COUNT`).
    pub fn record_size(&self) -> usize {
        self.fields.iter().map(|f| f.ty.size() * f.count).sum()
    }

    /// Whether the cloud is an organised grid (`WIDTH > 1` and `HEIGHT > 1`). A file with
    /// `WIDTH 1` and `HEIGHT n` (such as PCL's `colored_cloud.pcd`) is a plain list.
    pub fn is_organised(&self) -> bool {
        self.width > 1 && self.height > 1
    }
}

fn perr(path: &Path, line: usize, msg: impl Into<String>) -> IoError {
    IoError::parse(FORMAT, path, Location::Line(line), msg)
}

fn parse_list<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    kw: &str,
    toks: &[&str],
) -> Result<Vec<T>, IoError> {
    toks.iter()
        .map(|t| {
            t.parse::<T>()
                .map_err(|_| perr(path, line, format!("{kw}: cannot parse {t:?}")))
        })
        .collect()
}

fn parse_one_u64(path: &Path, line: usize, kw: &str, toks: &[&str]) -> Result<u64, IoError> {
    match toks {
        [t] => t.parse::<u64>().map_err(|_| {
            perr(
                path,
                line,
                format!("{kw}: expected a non-negative integer, got {t:?}"),
            )
        }),
        _ => Err(perr(
            path,
            line,
            format!("{kw}: expected one integer, got {} tokens", toks.len()),
        )),
    }
}

/// Parses the header of a PCD file held in `bytes`.
///
/// `SIZE`, `TYPE` and `COUNT` default to 4, `F` and 1 when absent (old v0.5 files),
/// `HEIGHT` to 1, `WIDTH` to `POINTS`, `POINTS` to `WIDTH * HEIGHT`.
///
/// # Errors
/// [`IoError::Parse`] with the line number for a missing `FIELDS` or `DATA` line, lists of
/// different lengths, an unknown `TYPE`/`SIZE` pair, `POINTS != WIDTH * HEIGHT`, an
/// unknown keyword or encoding.
pub fn read_header(bytes: &[u8], path: &Path) -> Result<PcdHeader, IoError> {
    let mut version = String::new();
    let mut names: Option<(usize, Vec<String>)> = None;
    let mut sizes: Option<(usize, Vec<usize>)> = None;
    let mut types: Option<(usize, Vec<String>)> = None;
    let mut counts: Option<(usize, Vec<usize>)> = None;
    let mut width: Option<u64> = None;
    let mut height: Option<u64> = None;
    let mut points: Option<(usize, u64)> = None;
    let mut viewpoint = None;
    let mut comments = Vec::new();
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut data: Option<(PcdData, usize, usize)> = None;
    while pos < bytes.len() {
        line_no += 1;
        let rest = bytes.get(pos..).unwrap_or_default();
        let (raw, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(k) => (rest.get(..k).unwrap_or_default(), pos + k + 1),
            None => (rest, bytes.len()),
        };
        pos = next;
        let text = String::from_utf8_lossy(raw);
        let line = text.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(c) = line.strip_prefix('#') {
            let c = c.trim();
            if !c.starts_with(".PCD v") {
                comments.push(c.to_string());
            }
            continue;
        }
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        let (kw, args) = match toks.split_first() {
            Some((k, a)) => (*k, a),
            None => continue,
        };
        match kw {
            "VERSION" => version = args.join(" "),
            "FIELDS" | "COLUMNS" => {
                names = Some((line_no, args.iter().map(|s| s.to_string()).collect()))
            }
            "SIZE" => sizes = Some((line_no, parse_list(path, line_no, kw, args)?)),
            "TYPE" => types = Some((line_no, args.iter().map(|s| s.to_string()).collect())),
            "COUNT" => counts = Some((line_no, parse_list(path, line_no, kw, args)?)),
            "WIDTH" => width = Some(parse_one_u64(path, line_no, kw, args)?),
            "HEIGHT" => height = Some(parse_one_u64(path, line_no, kw, args)?),
            "POINTS" => points = Some((line_no, parse_one_u64(path, line_no, kw, args)?)),
            "VIEWPOINT" => {
                let v: Vec<f64> = parse_list(path, line_no, kw, args)?;
                let v: [f64; 7] = v.try_into().map_err(|v: Vec<f64>| {
                    perr(
                        path,
                        line_no,
                        format!(
                            "VIEWPOINT: expected 7 numbers (tx ty tz qw qx qy qz), got {}",
                            v.len()
                        ),
                    )
                })?;
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(perr(path, line_no, "VIEWPOINT: non-finite value"));
                }
                viewpoint = Some(v);
            }
            "DATA" => {
                let enc = match args.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => PcdData::Ascii,
                    Some("binary") => PcdData::Binary,
                    Some("binary_compressed") => PcdData::BinaryCompressed,
                    other => {
                        return Err(perr(path, line_no, format!("DATA: unknown encoding {other:?} (expected ascii, binary or binary_compressed)")))
                    }
                };
                data = Some((enc, pos, line_no));
                break;
            }
            _ => {
                let kw: String = kw.chars().take(40).collect();
                return Err(perr(
                    path,
                    line_no,
                    format!("unknown header keyword {kw:?}"),
                ));
            }
        }
    }
    let Some((data, data_offset, data_line)) = data else {
        return Err(perr(
            path,
            line_no + 1,
            "no DATA line: the header never ends",
        ));
    };
    let Some((fields_line, names)) = names else {
        return Err(perr(path, data_line, "no FIELDS line before DATA"));
    };
    let n = names.len();
    if n == 0 {
        return Err(perr(path, fields_line, "FIELDS lists no field"));
    }
    let check_len = |what: &str, line: usize, len: usize| {
        if len != n {
            Err(perr(
                path,
                line,
                format!("{what} lists {len} entries, FIELDS lists {n}"),
            ))
        } else {
            Ok(())
        }
    };
    let sizes = match sizes {
        Some((l, s)) => {
            check_len("SIZE", l, s.len())?;
            (l, s)
        }
        None => (data_line, vec![4; n]),
    };
    let types = match types {
        Some((l, t)) => {
            check_len("TYPE", l, t.len())?;
            (l, t)
        }
        None => (data_line, vec!["F".to_string(); n]),
    };
    let counts = match counts {
        Some((l, c)) => {
            check_len("COUNT", l, c.len())?;
            (l, c)
        }
        None => (data_line, vec![1; n]),
    };
    let mut fields = Vec::with_capacity(n);
    // Names seen so far: one hash look-up per field keeps 200,000-field headers linear.
    let mut seen: HashSet<&str> = HashSet::with_capacity(n);
    for (i, name) in names.iter().enumerate() {
        let (size, ty, count) = (sizes.1[i], &types.1[i], counts.1[i]);
        let letter = match ty.as_str() {
            "F" | "f" => 'F',
            "I" | "i" => 'I',
            "U" | "u" => 'U',
            _ => 'X',
        };
        let vt = PcdValueType::from_type_size(letter, size).ok_or_else(|| {
            perr(
                path,
                types.0,
                format!("field {name:?}: unknown TYPE {ty:?} with SIZE {size}"),
            )
        })?;
        if count == 0 || count > 1 << 20 {
            return Err(perr(
                path,
                counts.0,
                format!("field {name:?}: COUNT {count} out of range 1..=1048576"),
            ));
        }
        if name != "_" && !seen.insert(name) {
            return Err(perr(
                path,
                fields_line,
                format!("field {name:?} appears twice"),
            ));
        }
        fields.push(PcdField {
            name: String::new(), // moved in below, once `seen` no longer borrows `names`
            ty: vt,
            count,
        });
    }
    drop(seen);
    for (f, name) in fields.iter_mut().zip(names) {
        f.name = name;
    }
    let height = height.unwrap_or(1);
    let (points_line, points) = match (points, width) {
        (Some(p), _) => p,
        (None, Some(w)) => (
            data_line,
            w.checked_mul(height)
                .ok_or_else(|| perr(path, data_line, "WIDTH * HEIGHT overflows"))?,
        ),
        (None, None) => return Err(perr(path, data_line, "neither WIDTH nor POINTS given")),
    };
    let width = width.unwrap_or(if height == 0 {
        0
    } else {
        points / height.max(1)
    });
    if width.checked_mul(height) != Some(points) {
        return Err(perr(
            path,
            points_line,
            format!("POINTS {points} != WIDTH {width} x HEIGHT {height}"),
        ));
    }
    Ok(PcdHeader {
        version,
        fields,
        width,
        height,
        viewpoint,
        points,
        data,
        data_offset,
        data_line,
        comments,
    })
}
