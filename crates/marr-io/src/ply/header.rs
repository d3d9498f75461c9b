//! PLY header: `format`, `comment`, `obj_info`, `element` and `property` lines.

use crate::{Encoding, IoError, Location};
use marr_geom::ScalarKind;
use std::path::Path;

pub(crate) const FORMAT: &str = "PLY";

/// The scalar kind a PLY type name stands for (both the classic and the sized names).
pub(crate) fn parse_kind(s: &str) -> Option<ScalarKind> {
    Some(match s {
        "char" | "int8" => ScalarKind::I8,
        "uchar" | "uint8" => ScalarKind::U8,
        "short" | "int16" => ScalarKind::I16,
        "ushort" | "uint16" => ScalarKind::U16,
        "int" | "int32" => ScalarKind::I32,
        "uint" | "uint32" => ScalarKind::U32,
        "float" | "float32" => ScalarKind::F32,
        "double" | "float64" => ScalarKind::F64,
        _ => return None,
    })
}

/// The classic PLY name of a scalar kind (what marr writes).
pub(crate) fn kind_name(k: ScalarKind) -> &'static str {
    match k {
        ScalarKind::I8 => "char",
        ScalarKind::U8 => "uchar",
        ScalarKind::I16 => "short",
        ScalarKind::U16 => "ushort",
        ScalarKind::I32 => "int",
        ScalarKind::U32 => "uint",
        ScalarKind::F32 => "float",
        ScalarKind::F64 => "double",
    }
}

/// Whether a kind holds integers.
pub(crate) fn is_integer(k: ScalarKind) -> bool {
    !matches!(k, ScalarKind::F32 | ScalarKind::F64)
}

/// One property of an element.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Property {
    /// A single value.
    Scalar { name: String, kind: ScalarKind },
    /// A count followed by that many values.
    List {
        name: String,
        count: ScalarKind,
        item: ScalarKind,
    },
}

impl Property {
    pub(crate) fn name(&self) -> &str {
        match self {
            Property::Scalar { name, .. } | Property::List { name, .. } => name,
        }
    }
}

/// One `element` declaration with its properties.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Element {
    pub name: String,
    pub count: u64,
    pub props: Vec<Property>,
    /// 1-based header line of the declaration.
    pub line: usize,
}

impl Element {
    /// Bytes of the smallest binary record (lists counted as empty).
    pub(crate) fn min_binary_record(&self) -> u64 {
        self.props
            .iter()
            .map(|p| match p {
                Property::Scalar { kind, .. } => kind.size() as u64,
                Property::List { count, .. } => count.size() as u64,
            })
            .sum()
    }

    /// Record size when every property is a scalar.
    pub(crate) fn fixed_record(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|p| match p {
                Property::Scalar { kind, .. } => Some(kind.size()),
                Property::List { .. } => None,
            })
            .sum()
    }
}

/// A parsed header.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Header {
    pub encoding: Encoding,
    pub elements: Vec<Element>,
    pub comments: Vec<String>,
    pub obj_info: Vec<String>,
    /// Byte offset of the first body byte.
    pub body_offset: usize,
    /// 1-based line number of the first body line (ASCII).
    pub body_line: usize,
}

impl Header {
    /// The integer value of an `obj_info <key> <value>` line.
    pub(crate) fn obj_info_usize(&self, key: &str) -> Option<usize> {
        self.obj_info.iter().find_map(|l| {
            let mut t = l.split_whitespace();
            (t.next() == Some(key))
                .then(|| t.next()?.parse().ok())
                .flatten()
        })
    }
}

/// Parses the header at the start of `bytes`.
pub(crate) fn parse_header(bytes: &[u8], path: &Path) -> Result<Header, IoError> {
    let err = |line: usize, msg: String| IoError::parse(FORMAT, path, Location::Line(line), msg);
    if bytes.is_empty() {
        return Err(IoError::parse(FORMAT, path, Location::File, "empty file"));
    }
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut comments = Vec::new();
    let mut obj_info = Vec::new();
    loop {
        if pos >= bytes.len() {
            return Err(err(line_no.max(1), "header has no end_header line".into()));
        }
        let rest = bytes.get(pos..).unwrap_or_default();
        let (raw, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (rest.get(..i).unwrap_or_default(), pos + i + 1),
            None => (rest, bytes.len()),
        };
        line_no += 1;
        pos = next;
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let line = std::str::from_utf8(raw)
            .map_err(|_| err(line_no, "header line is not text (UTF-8)".into()))?;
        if line_no == 1 {
            if line.trim() != "ply" {
                return Err(err(
                    1,
                    format!("expected magic 'ply', found {:?}", truncate(line)),
                ));
            }
            continue;
        }
        let mut tok = line.split_whitespace();
        let Some(keyword) = tok.next() else { continue };
        match keyword {
            "format" => {
                let e = match tok.next() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::BinaryLittleEndian,
                    Some("binary_big_endian") => Encoding::BinaryBigEndian,
                    other => {
                        return Err(err(line_no, format!("unknown format {other:?}")));
                    }
                };
                encoding = Some(e);
            }
            "comment" => comments.push(after_keyword(line, "comment")),
            "obj_info" => obj_info.push(after_keyword(line, "obj_info")),
            "element" => {
                let name = tok
                    .next()
                    .ok_or_else(|| err(line_no, "element without a name".into()))?
                    .to_string();
                let count_s = tok
                    .next()
                    .ok_or_else(|| err(line_no, format!("element {name} without a count")))?;
                let count: u64 = count_s.parse().map_err(|_| {
                    err(
                        line_no,
                        format!("element {name}: count {count_s:?} is not a non-negative integer"),
                    )
                })?;
                elements.push(Element {
                    name,
                    count,
                    props: Vec::new(),
                    line: line_no,
                });
            }
            "property" => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| err(line_no, "property before any element".into()))?;
                let t = tok
                    .next()
                    .ok_or_else(|| err(line_no, "property without a type".into()))?;
                let prop = if t == "list" {
                    let ct = tok.next().unwrap_or("");
                    let it = tok.next().unwrap_or("");
                    let count = parse_kind(ct)
                        .filter(|k| is_integer(*k))
                        .ok_or_else(|| err(line_no, format!("unknown list count type {ct:?}")))?;
                    let item = parse_kind(it)
                        .ok_or_else(|| err(line_no, format!("unknown list item type {it:?}")))?;
                    let name = tok
                        .next()
                        .ok_or_else(|| err(line_no, "list property without a name".into()))?;
                    Property::List {
                        name: name.to_string(),
                        count,
                        item,
                    }
                } else {
                    let kind = parse_kind(t)
                        .ok_or_else(|| err(line_no, format!("unknown property type {t:?}")))?;
                    let name = tok
                        .next()
                        .ok_or_else(|| err(line_no, "property without a name".into()))?;
                    Property::Scalar {
                        name: name.to_string(),
                        kind,
                    }
                };
                el.props.push(prop);
            }
            "end_header" => break,
            other => {
                return Err(err(
                    line_no,
                    format!("unknown header keyword {:?}", truncate(other)),
                ));
            }
        }
    }
    let encoding = encoding.ok_or_else(|| err(2, "header has no format line".into()))?;
    Ok(Header {
        encoding,
        elements,
        comments,
        obj_info,
        body_offset: pos,
        body_line: line_no + 1,
    })
}

fn after_keyword(line: &str, kw: &str) -> String {
    let rest = line.trim_start().strip_prefix(kw).unwrap_or("");
    rest.strip_prefix(' ')
        .or_else(|| rest.strip_prefix('\t'))
        .unwrap_or(rest)
        .to_string()
}

fn truncate(s: &str) -> String {
    s.chars().take(40).collect()
}
