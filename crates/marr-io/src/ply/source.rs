//! Value sources for the PLY body: a binary cursor (either endianness) and an ASCII tokenizer.

use super::header::{Element, Property, FORMAT};
use crate::{IoError, Location};
use marr_geom::ScalarKind;
use std::path::Path;

/// Decodes one binary scalar of kind `k` from exactly `k.size()` bytes.
#[inline(always)]
pub(crate) fn decode(b: &[u8], k: ScalarKind, big: bool) -> f64 {
    macro_rules! get {
        ($t:ty, $n:expr) => {{
            let a: [u8; $n] = b.try_into().unwrap_or([0u8; $n]);
            if big {
                <$t>::from_be_bytes(a) as f64
            } else {
                <$t>::from_le_bytes(a) as f64
            }
        }};
    }
    match k {
        ScalarKind::I8 => get!(i8, 1),
        ScalarKind::U8 => get!(u8, 1),
        ScalarKind::I16 => get!(i16, 2),
        ScalarKind::U16 => get!(u16, 2),
        ScalarKind::I32 => get!(i32, 4),
        ScalarKind::U32 => get!(u32, 4),
        ScalarKind::F32 => get!(f32, 4),
        ScalarKind::F64 => get!(f64, 8),
    }
}

/// Where PLY body values come from.
pub(crate) trait Source {
    /// Reads one scalar of kind `k` as `f64` (exact for every PLY type).
    fn scalar(&mut self, k: ScalarKind, what: &dyn Fn() -> String) -> Result<f64, IoError>;
    /// Skips one scalar.
    fn skip(&mut self, k: ScalarKind, what: &dyn Fn() -> String) -> Result<(), IoError>;
    /// Current location, for errors.
    fn location(&self) -> Location;
    /// Errors unless `count` records of `el` can possibly fit in what is left of the file.
    fn check_fits(&self, el: &Element) -> Result<(), IoError>;
    /// The path, for errors.
    fn path(&self) -> &Path;
    /// `Some(big_endian)` for binary sources.
    fn big_endian(&self) -> Option<bool> {
        None
    }
    /// ASCII sources: skips the rest of the line a record ended on and returns how many
    /// values it held beyond the header's properties, with the line (`None` when none).
    /// Binary sources have no lines: `None`.
    fn end_record(&mut self) -> Option<(usize, usize)> {
        None
    }
    /// Binary sources: the next `len` bytes as one block. ASCII sources return an empty slice.
    fn block(&mut self, _len: usize, _what: &dyn Fn() -> String) -> Result<&[u8], IoError> {
        Ok(&[])
    }

    /// An error at the current location.
    fn error(&self, msg: String) -> IoError {
        IoError::parse(FORMAT, self.path(), self.location(), msg)
    }

    /// Reads a list count (a non-negative integer).
    fn list_len(&mut self, k: ScalarKind, what: &dyn Fn() -> String) -> Result<usize, IoError> {
        let v = self.scalar(k, what)?;
        if v < 0.0 || v.fract() != 0.0 {
            return Err(self.error(format!(
                "{}: list count {v} is not a non-negative integer",
                what()
            )));
        }
        Ok(v as usize)
    }

    /// Skips a whole property.
    fn skip_property(&mut self, p: &Property, what: &dyn Fn() -> String) -> Result<(), IoError> {
        match p {
            Property::Scalar { kind, .. } => self.skip(*kind, what),
            Property::List { count, item, .. } => {
                let n = self.list_len(*count, what)?;
                self.skip_n(*item, n, what)
            }
        }
    }

    /// Skips `n` scalars of kind `k`.
    fn skip_n(
        &mut self,
        k: ScalarKind,
        n: usize,
        what: &dyn Fn() -> String,
    ) -> Result<(), IoError> {
        for _ in 0..n {
            self.skip(k, what)?;
        }
        Ok(())
    }
}

/// A binary cursor.
pub(crate) struct Binary<'a> {
    pub data: &'a [u8],
    pub pos: usize,
    pub big: bool,
    pub path: &'a Path,
}

impl Binary<'_> {
    fn take(&mut self, n: usize, what: &dyn Fn() -> String) -> Result<&[u8], IoError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        match end.and_then(|e| self.data.get(self.pos..e)) {
            Some(b) => {
                self.pos += n;
                Ok(b)
            }
            None => Err(crate::format::truncated(
                FORMAT,
                self.path,
                self.pos,
                &what(),
            )),
        }
    }
}

impl Source for Binary<'_> {
    #[inline]
    fn scalar(&mut self, k: ScalarKind, what: &dyn Fn() -> String) -> Result<f64, IoError> {
        let big = self.big;
        let b = self.take(k.size(), what)?;
        Ok(decode(b, k, big))
    }

    #[inline]
    fn skip(&mut self, k: ScalarKind, what: &dyn Fn() -> String) -> Result<(), IoError> {
        self.take(k.size(), what).map(|_| ())
    }

    fn skip_n(
        &mut self,
        k: ScalarKind,
        n: usize,
        what: &dyn Fn() -> String,
    ) -> Result<(), IoError> {
        let bytes = n.saturating_mul(k.size());
        self.take(bytes, what).map(|_| ())
    }

    fn location(&self) -> Location {
        Location::Byte(self.pos as u64)
    }

    fn check_fits(&self, el: &Element) -> Result<(), IoError> {
        let left = (self.data.len() - self.pos.min(self.data.len())) as u64;
        let need = el.count.saturating_mul(el.min_binary_record());
        if need > left {
            return Err(self.error(format!(
                "header claims {} {} records needing at least {need} bytes, but only {left} bytes remain",
                el.count, el.name
            )));
        }
        Ok(())
    }

    fn path(&self) -> &Path {
        self.path
    }

    fn big_endian(&self) -> Option<bool> {
        Some(self.big)
    }

    fn block(&mut self, len: usize, what: &dyn Fn() -> String) -> Result<&[u8], IoError> {
        self.take(len, what)
    }
}

/// An ASCII tokenizer that tracks line numbers.
pub(crate) struct Ascii<'a> {
    pub data: &'a [u8],
    pub pos: usize,
    pub line: usize,
    /// Line of the last token read (where a file that ends early ends).
    pub last_line: usize,
    pub path: &'a Path,
    /// One record per line: values after a record's last on its line are surplus
    /// ([`Source::end_record`] skips them). Off: records are a token stream that may share
    /// or span lines.
    pub lines: bool,
}

impl Ascii<'_> {
    /// Whether only whitespace is left.
    pub fn rest_is_blank(&self) -> bool {
        self.data
            .get(self.pos..)
            .unwrap_or_default()
            .iter()
            .all(u8::is_ascii_whitespace)
    }
}

impl<'a> Ascii<'a> {
    /// The next whitespace-separated token.
    #[inline]
    fn token(&mut self, what: &dyn Fn() -> String) -> Result<&'a [u8], IoError> {
        let data = self.data;
        let mut i = self.pos;
        while let Some(&b) = data.get(i) {
            match b {
                b'\n' => self.line += 1,
                b' ' | b'\t' | b'\r' | b'\x0c' | b'\x0b' => {}
                _ => break,
            }
            i += 1;
        }
        let start = i;
        if start < data.len() {
            self.last_line = self.line;
        }
        while let Some(&b) = data.get(i) {
            if b.is_ascii_whitespace() {
                break;
            }
            i += 1;
        }
        self.pos = i;
        if start == i {
            return Err(IoError::parse(
                FORMAT,
                self.path,
                Location::Line(self.last_line),
                format!("file ends early: {}", what()),
            ));
        }
        Ok(data.get(start..i).unwrap_or_default())
    }
}

fn parse_token(t: &[u8], k: ScalarKind) -> Option<f64> {
    let s = std::str::from_utf8(t).ok()?;
    match k {
        ScalarKind::F32 => s.parse::<f32>().ok().map(f64::from),
        ScalarKind::F64 => s.parse::<f64>().ok(),
        _ => {
            let v = match s.parse::<i64>() {
                Ok(i) => i as f64,
                // some writers put "255.0" in integer columns
                Err(_) => s.parse::<f64>().ok().filter(|v| v.fract() == 0.0)?,
            };
            let (lo, hi) = match k {
                ScalarKind::I8 => (i8::MIN as f64, i8::MAX as f64),
                ScalarKind::U8 => (0.0, u8::MAX as f64),
                ScalarKind::I16 => (i16::MIN as f64, i16::MAX as f64),
                ScalarKind::U16 => (0.0, u16::MAX as f64),
                ScalarKind::I32 => (i32::MIN as f64, i32::MAX as f64),
                _ => (0.0, u32::MAX as f64),
            };
            (lo..=hi).contains(&v).then_some(v)
        }
    }
}

impl Source for Ascii<'_> {
    #[inline]
    fn scalar(&mut self, k: ScalarKind, what: &dyn Fn() -> String) -> Result<f64, IoError> {
        let t = self.token(what)?;
        parse_token(t, k).ok_or_else(|| {
            let shown: String = String::from_utf8_lossy(t).chars().take(40).collect();
            self.error(format!(
                "{}: expected {} value, found {shown:?}",
                what(),
                super::header::kind_name(k)
            ))
        })
    }

    #[inline]
    fn skip(&mut self, _k: ScalarKind, what: &dyn Fn() -> String) -> Result<(), IoError> {
        self.token(what).map(|_| ())
    }

    fn location(&self) -> Location {
        Location::Line(self.line)
    }

    fn check_fits(&self, el: &Element) -> Result<(), IoError> {
        // every value is at least one character plus a separator
        let left = (self.data.len() - self.pos.min(self.data.len())) as u64;
        let need = el.count.saturating_mul(el.props.len() as u64);
        if need > left.saturating_add(1) {
            return Err(self.error(format!(
                "header claims {} {} records of {} values, but only {left} bytes remain",
                el.count,
                el.name,
                el.props.len()
            )));
        }
        Ok(())
    }

    fn path(&self) -> &Path {
        self.path
    }

    fn end_record(&mut self) -> Option<(usize, usize)> {
        if !self.lines {
            return None;
        }
        let data = self.data;
        let mut i = self.pos;
        let mut surplus = 0usize;
        loop {
            while data
                .get(i)
                .is_some_and(|b| matches!(b, b' ' | b'\t' | b'\r' | b'\x0c' | b'\x0b'))
            {
                i += 1;
            }
            if matches!(data.get(i), None | Some(b'\n')) {
                break;
            }
            surplus += 1;
            while data.get(i).is_some_and(|b| !b.is_ascii_whitespace()) {
                i += 1;
            }
        }
        self.pos = i;
        (surplus > 0).then_some((surplus, self.line))
    }
}
