//! A large binary PLY point cloud read in chunks, so that a command that only summarises or
//! reduces the points (`marr info`, `marr downsample`) never holds the whole file.
//!
//! Only the plainest clouds qualify ([`VertexChunks::open`] says `None` for the rest, which
//! are read whole): a regular file, binary (either endianness), a single `vertex` element of
//! scalar properties (fixed-size records), and a size that matches the header exactly. Each
//! chunk is decoded by the whole-file reader itself, over a header that declares the chunk's
//! count followed by the chunk's records, so the attributes a chunk carries (normals made
//! unit, colours, labels, scalar fields, the `--unit` scaling) are exactly those
//! [`crate::read_path`] gives for the same points.

use super::header::parse_header;
use crate::{Document, Encoding, IoError, Location, ReadOptions};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

/// Bytes read to find the header (a longer header is read whole by the normal reader).
const HEADER_PREFIX_BYTES: u64 = 1 << 20;

/// A binary vertex-only PLY being read chunk by chunk (module docs).
#[derive(Debug)]
pub struct VertexChunks {
    path: PathBuf,
    reader: BufReader<File>,
    /// Header text before the vertex count, and after it.
    head: (Vec<u8>, Vec<u8>),
    /// Bytes of one vertex record.
    record: usize,
    /// Vertices declared, and read so far.
    total: u64,
    done: u64,
    /// Byte offset of the first vertex record.
    body_offset: u64,
    opts: ReadOptions,
    encoding: Encoding,
}

impl VertexChunks {
    /// Opens `path` for chunked reading, or `Ok(None)` when it is not a plain binary vertex
    /// cloud of exactly the size its header declares (module docs); read such files whole.
    ///
    /// # Errors
    /// [`IoError::Io`] when the file cannot be opened or read.
    pub fn open(path: &Path, opts: &ReadOptions) -> Result<Option<Self>, IoError> {
        let io = |source| IoError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let meta = file.metadata().map_err(io)?;
        if !meta.is_file() {
            return Ok(None);
        }
        let mut prefix = Vec::new();
        (&file)
            .take(HEADER_PREFIX_BYTES)
            .read_to_end(&mut prefix)
            .map_err(io)?;
        if !prefix.starts_with(b"ply") {
            return Ok(None);
        }
        // A header that does not parse, or is cut by the prefix, is the normal reader's to
        // report.
        let Ok(header) = parse_header(&prefix, path) else {
            return Ok(None);
        };
        let [el] = header.elements.as_slice() else {
            return Ok(None);
        };
        let (Some(record), true) = (el.fixed_record(), el.name == "vertex") else {
            return Ok(None);
        };
        if header.encoding == Encoding::Ascii || record == 0 {
            return Ok(None);
        }
        let body = header.body_offset as u64;
        if el
            .count
            .checked_mul(record as u64)
            .and_then(|b| b.checked_add(body))
            != Some(meta.len())
        {
            return Ok(None);
        }
        // The declaration line, to be rewritten with each chunk's count.
        let text = &prefix[..header.body_offset];
        let mut start = 0usize;
        let mut found = None;
        for line in text.split_inclusive(|&b| b == b'\n') {
            let words: Vec<&[u8]> = line
                .split(|b| b.is_ascii_whitespace())
                .filter(|w| !w.is_empty())
                .collect();
            if words.len() == 3 && words[0] == b"element" && words[1] == b"vertex" {
                found = Some((start, start + line.len()));
                break;
            }
            start += line.len();
        }
        let Some((a, b)) = found else {
            return Ok(None);
        };
        let line_end = if text[..b].ends_with(b"\r\n") {
            "\r\n"
        } else {
            "\n"
        };
        let mut before = text[..a].to_vec();
        before.extend_from_slice(b"element vertex ");
        let mut after = line_end.as_bytes().to_vec();
        after.extend_from_slice(&text[b..]);
        let mut reader = BufReader::with_capacity(1 << 20, file);
        std::io::Seek::seek(&mut reader, std::io::SeekFrom::Start(body)).map_err(io)?;
        Ok(Some(Self {
            path: path.to_path_buf(),
            reader,
            head: (before, after),
            record,
            total: el.count,
            done: 0,
            body_offset: body,
            opts: opts.clone(),
            encoding: header.encoding,
        }))
    }

    /// Vertices the file declares (and holds).
    pub fn len(&self) -> u64 {
        self.total
    }

    /// Whether the file holds no vertex.
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// The file's encoding.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// Vertices read so far.
    pub fn read_so_far(&self) -> u64 {
        self.done
    }

    /// The next at most `max_points` vertices as a document (a cloud, with the file's
    /// comments and `obj_info` in its metadata), `None` after the last.
    ///
    /// # Errors
    /// [`IoError::Io`] when reading fails (the file shrank, say), or the reader's error for
    /// the chunk, with byte offsets from the start of the file.
    pub fn next_chunk(&mut self, max_points: usize) -> Result<Option<Document>, IoError> {
        let left = self.total - self.done;
        if left == 0 {
            return Ok(None);
        }
        let n = left.min(max_points.max(1) as u64);
        let count = n.to_string();
        let (before, after) = &self.head;
        let header_len = before.len() + count.len() + after.len();
        let mut bytes = Vec::with_capacity(header_len + n as usize * self.record);
        bytes.extend_from_slice(before);
        bytes.extend_from_slice(count.as_bytes());
        bytes.extend_from_slice(after);
        bytes.resize(header_len + n as usize * self.record, 0);
        self.reader
            .read_exact(&mut bytes[header_len..])
            .map_err(|source| IoError::Io {
                path: self.path.clone(),
                source,
            })?;
        let first = self.body_offset + self.done * self.record as u64;
        let doc = crate::read_bytes(&bytes, &self.path, &self.opts).map_err(|e| match e {
            IoError::Parse {
                format,
                path,
                location: Location::Byte(b),
                message,
            } => IoError::Parse {
                format,
                path,
                location: Location::Byte(b.saturating_sub(header_len as u64) + first),
                message,
            },
            other => other,
        })?;
        self.done += n;
        Ok(Some(doc))
    }
}
