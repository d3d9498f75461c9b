//! The ISO 10303-21 exchange structure: entity instances `#n = NAME(...);` (simple) and
//! `#n = (A(...) B(...));` (complex), their parameters, comments and line numbers.
//!
//! A single pass over the bytes with a cursor; nesting is bounded ([`MAX_DEPTH`]) so a file
//! of a million `(` cannot overflow the stack, and nothing is allocated from a number the
//! file states.

use super::StepError;
use std::collections::BTreeMap;
use std::path::Path;

/// Deepest list nesting accepted (real files use 3 or 4: B-spline control-point grids).
pub const MAX_DEPTH: usize = 64;

/// One parameter value of an entity record.
#[derive(Debug, Clone, PartialEq)]
pub enum Param {
    /// An integer.
    Integer(i64),
    /// A real number.
    Real(f64),
    /// A string with `''` un-escaped (`\X\` and similar control directives left as written).
    String(String),
    /// An enumeration value without its dots (`.T.` -> `T`).
    Enum(String),
    /// A reference to entity `#n`.
    Ref(u64),
    /// A binary value (`"..."`), hex digits as written.
    Binary(String),
    /// `$`: the value is omitted.
    Null,
    /// `*`: the value is derived (re-declared in a subtype).
    Derived,
    /// A list `( ... )`.
    List(Vec<Param>),
    /// A typed parameter `LENGTH_MEASURE(0.0254)`.
    Typed(String, Vec<Param>),
}

impl Param {
    /// The value as a float (integers widen).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Param::Real(v) => Some(*v),
            Param::Integer(i) => Some(*i as f64),
            Param::Typed(_, inner) if inner.len() == 1 => inner.first()?.as_f64(),
            _ => None,
        }
    }

    /// The value as an integer.
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            Param::Integer(i) => Some(*i),
            _ => None,
        }
    }

    /// The referenced entity number.
    pub fn as_ref_id(&self) -> Option<u64> {
        match self {
            Param::Ref(r) => Some(*r),
            _ => None,
        }
    }

    /// The list elements.
    pub fn as_list(&self) -> Option<&[Param]> {
        match self {
            Param::List(l) => Some(l),
            _ => None,
        }
    }

    /// A logical / boolean enum: `.T.` -> true, `.F.` -> false (`.U.` -> None).
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            Param::Enum(e) if e == "T" || e == "TRUE" => Some(true),
            Param::Enum(e) if e == "F" || e == "FALSE" => Some(false),
            _ => None,
        }
    }

    /// The enum name.
    pub fn as_enum(&self) -> Option<&str> {
        match self {
            Param::Enum(e) => Some(e),
            _ => None,
        }
    }

    /// The string value.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Param::String(s) => Some(s),
            _ => None,
        }
    }
}

/// A record: an entity type name (upper case) and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Entity type name, e.g. `CARTESIAN_POINT`.
    pub name: String,
    /// The parameters in declaration order.
    pub params: Vec<Param>,
}

/// One entity instance of the DATA section.
#[derive(Debug, Clone, PartialEq)]
pub struct Entity {
    /// 1-based line of the `#n =`.
    pub line: usize,
    /// One record for a simple instance, the partial records (alphabetical, as Part 21
    /// requires) for a complex one.
    pub records: Vec<Record>,
    /// True for a complex instance `#n = ( A() B() );`.
    pub complex: bool,
}

impl Entity {
    /// The record named `name` (the only one of a simple instance, a part of a complex one).
    pub fn record(&self, name: &str) -> Option<&Record> {
        self.records.iter().find(|r| r.name == name)
    }

    /// The type name of a simple instance; for a complex one the names joined by `+`.
    pub fn type_name(&self) -> String {
        let names: Vec<&str> = self.records.iter().map(|r| r.name.as_str()).collect();
        names.join("+")
    }
}

/// A parsed exchange structure.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExchangeFile {
    /// Header section records (`FILE_DESCRIPTION`, `FILE_NAME`, `FILE_SCHEMA`).
    pub header: Vec<Record>,
    /// Every DATA-section instance by entity number.
    pub entities: BTreeMap<u64, Entity>,
}

impl ExchangeFile {
    /// The `FILE_SCHEMA` names.
    pub fn schemas(&self) -> Vec<String> {
        let mut out = Vec::new();
        for r in self.header.iter().filter(|r| r.name == "FILE_SCHEMA") {
            if let Some(list) = r.params.first().and_then(Param::as_list) {
                out.extend(list.iter().filter_map(|p| p.as_str().map(str::to_string)));
            }
        }
        out
    }
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
    path: &'a Path,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Keyword(String),
    Ref(u64),
    Int(i64),
    Real(f64),
    Str(String),
    Enum(String),
    Binary(String),
    Dollar,
    Star,
    Open,
    Close,
    Comma,
    Semi,
    Eq,
    Eof,
}

impl<'a> Cursor<'a> {
    fn err(&self, message: impl Into<String>) -> StepError {
        StepError::Syntax {
            path: self.path.to_path_buf(),
            line: self.line,
            message: message.into(),
        }
    }

    fn peek_byte(&self) -> Option<u8> {
        self.bytes.get(self.pos).copied()
    }

    fn bump(&mut self) -> Option<u8> {
        let b = self.bytes.get(self.pos).copied()?;
        self.pos += 1;
        if b == b'\n' {
            self.line += 1;
        }
        Some(b)
    }

    /// Skips whitespace and `/* ... */` comments.
    fn skip_ws(&mut self) -> Result<(), StepError> {
        loop {
            match self.peek_byte() {
                Some(b) if b.is_ascii_whitespace() => {
                    self.bump();
                }
                Some(b'/') if self.bytes.get(self.pos + 1) == Some(&b'*') => {
                    let start_line = self.line;
                    self.pos += 2;
                    loop {
                        match self.bump() {
                            None => {
                                return Err(StepError::Syntax {
                                    path: self.path.to_path_buf(),
                                    line: start_line,
                                    message: "comment `/*` never closed".into(),
                                })
                            }
                            Some(b'*') if self.peek_byte() == Some(b'/') => {
                                self.pos += 1;
                                break;
                            }
                            _ => {}
                        }
                    }
                }
                _ => return Ok(()),
            }
        }
    }

    fn take_while(&mut self, f: impl Fn(u8) -> bool) -> &'a [u8] {
        let start = self.pos;
        while let Some(b) = self.peek_byte() {
            if !f(b) {
                break;
            }
            self.bump();
        }
        &self.bytes[start..self.pos]
    }

    fn next(&mut self) -> Result<Tok, StepError> {
        self.skip_ws()?;
        let Some(b) = self.peek_byte() else {
            return Ok(Tok::Eof);
        };
        let simple = match b {
            b'(' => Some(Tok::Open),
            b')' => Some(Tok::Close),
            b',' => Some(Tok::Comma),
            b';' => Some(Tok::Semi),
            b'=' => Some(Tok::Eq),
            b'$' => Some(Tok::Dollar),
            b'*' => Some(Tok::Star),
            _ => None,
        };
        if let Some(t) = simple {
            self.bump();
            return Ok(t);
        }
        match b {
            b'#' => {
                self.bump();
                let digits = self.take_while(|c| c.is_ascii_digit());
                let text = std::str::from_utf8(digits).unwrap_or("");
                if text.is_empty() {
                    return Err(self.err("`#` not followed by an entity number"));
                }
                text.parse::<u64>()
                    .map(Tok::Ref)
                    .map_err(|_| self.err(format!("entity number #{text} out of range")))
            }
            b'\'' => {
                self.bump();
                let start_line = self.line;
                let mut out = Vec::new();
                loop {
                    match self.bump() {
                        None => {
                            return Err(StepError::Syntax {
                                path: self.path.to_path_buf(),
                                line: start_line,
                                message: "string never closed".into(),
                            })
                        }
                        Some(b'\'') if self.peek_byte() == Some(b'\'') => {
                            self.bump();
                            out.push(b'\'');
                        }
                        Some(b'\'') => break,
                        Some(c) => out.push(c),
                    }
                }
                Ok(Tok::Str(String::from_utf8_lossy(&out).into_owned()))
            }
            b'"' => {
                self.bump();
                let body = self.take_while(|c| c != b'"');
                let s = String::from_utf8_lossy(body).into_owned();
                if self.bump() != Some(b'"') {
                    return Err(self.err("binary value never closed"));
                }
                Ok(Tok::Binary(s))
            }
            b'.' if self
                .bytes
                .get(self.pos + 1)
                .is_some_and(|c| c.is_ascii_alphabetic() || *c == b'_') =>
            {
                self.bump();
                let body = self.take_while(|c| c.is_ascii_alphanumeric() || c == b'_');
                let s = String::from_utf8_lossy(body).to_ascii_uppercase();
                if self.bump() != Some(b'.') {
                    return Err(self.err(format!("enumeration `.{s}` not closed by `.`")));
                }
                Ok(Tok::Enum(s))
            }
            b'+' | b'-' | b'.' | b'0'..=b'9' => self.number(),
            c if c.is_ascii_alphabetic() || c == b'_' || c == b'!' => {
                let body = self.take_while(|c| {
                    c.is_ascii_alphanumeric() || c == b'_' || c == b'-' || c == b'!'
                });
                Ok(Tok::Keyword(
                    String::from_utf8_lossy(body).to_ascii_uppercase(),
                ))
            }
            c => Err(self.err(format!("unexpected character {:?}", c as char))),
        }
    }

    fn number(&mut self) -> Result<Tok, StepError> {
        let start = self.pos;
        if matches!(self.peek_byte(), Some(b'+' | b'-')) {
            self.bump();
        }
        self.take_while(|c| c.is_ascii_digit());
        let mut real = false;
        if self.peek_byte() == Some(b'.') {
            real = true;
            self.bump();
            self.take_while(|c| c.is_ascii_digit());
        }
        if matches!(self.peek_byte(), Some(b'E' | b'e')) {
            real = true;
            self.bump();
            if matches!(self.peek_byte(), Some(b'+' | b'-')) {
                self.bump();
            }
            self.take_while(|c| c.is_ascii_digit());
        }
        let text = std::str::from_utf8(&self.bytes[start..self.pos]).unwrap_or("");
        if real {
            // Rust's parser rejects `1.` and `1.E5`; Part 21 allows both.
            let fixed = text.replace(".E", ".0E").replace(".e", ".0e");
            let fixed = if fixed.ends_with('.') {
                format!("{fixed}0")
            } else {
                fixed
            };
            fixed
                .parse::<f64>()
                .map(Tok::Real)
                .map_err(|_| self.err(format!("bad real number {text:?}")))
        } else {
            match text.parse::<i64>() {
                Ok(i) => Ok(Tok::Int(i)),
                Err(_) => text
                    .parse::<f64>()
                    .map(Tok::Real)
                    .map_err(|_| self.err(format!("bad number {text:?}"))),
            }
        }
    }

    fn expect(&mut self, want: Tok, what: &str) -> Result<(), StepError> {
        let t = self.next()?;
        if t == want {
            Ok(())
        } else {
            Err(self.err(format!("expected {what}, found {}", describe(&t))))
        }
    }

    /// Parses the parameters after an opening `(` up to and including the matching `)`.
    fn params(&mut self, depth: usize) -> Result<Vec<Param>, StepError> {
        if depth > MAX_DEPTH {
            return Err(self.err(format!("lists nested deeper than {MAX_DEPTH}")));
        }
        let mut out = Vec::new();
        let mut t = self.next()?;
        if t == Tok::Close {
            return Ok(out);
        }
        loop {
            let p = match t {
                Tok::Int(i) => Param::Integer(i),
                Tok::Real(r) => Param::Real(r),
                Tok::Str(s) => Param::String(s),
                Tok::Enum(e) => Param::Enum(e),
                Tok::Ref(r) => Param::Ref(r),
                Tok::Binary(b) => Param::Binary(b),
                Tok::Dollar => Param::Null,
                Tok::Star => Param::Derived,
                Tok::Open => Param::List(self.params(depth + 1)?),
                Tok::Keyword(k) => {
                    self.expect(Tok::Open, &format!("`(` after typed parameter {k}"))?;
                    Param::Typed(k, self.params(depth + 1)?)
                }
                other => {
                    return Err(
                        self.err(format!("expected a parameter, found {}", describe(&other)))
                    )
                }
            };
            out.push(p);
            match self.next()? {
                Tok::Comma => t = self.next()?,
                Tok::Close => return Ok(out),
                other => {
                    return Err(self.err(format!(
                        "expected `,` or `)` after a parameter, found {}",
                        describe(&other)
                    )))
                }
            }
        }
    }
}

fn describe(t: &Tok) -> String {
    match t {
        Tok::Keyword(k) => format!("keyword {k}"),
        Tok::Ref(r) => format!("#{r}"),
        Tok::Int(i) => format!("integer {i}"),
        Tok::Real(r) => format!("real {r}"),
        Tok::Str(_) => "a string".into(),
        Tok::Enum(e) => format!(".{e}."),
        Tok::Binary(_) => "a binary".into(),
        Tok::Dollar => "`$`".into(),
        Tok::Star => "`*`".into(),
        Tok::Open => "`(`".into(),
        Tok::Close => "`)`".into(),
        Tok::Comma => "`,`".into(),
        Tok::Semi => "`;`".into(),
        Tok::Eq => "`=`".into(),
        Tok::Eof => "end of file".into(),
    }
}

/// Parses an exchange structure (`ISO-10303-21; HEADER; ... ENDSEC; DATA; ... ENDSEC;
/// END-ISO-10303-21;`).
///
/// # Errors
/// [`StepError::Syntax`] with the line for anything malformed (a missing `ISO-10303-21`,
/// an unclosed string or list, a truncated file, a duplicate entity number).
pub fn parse_exchange(bytes: &[u8], path: &Path) -> Result<ExchangeFile, StepError> {
    let mut c = Cursor {
        bytes,
        pos: 0,
        line: 1,
        path,
    };
    match c.next()? {
        Tok::Keyword(k) if k == "ISO-10303-21" => {}
        other => {
            return Err(c.err(format!(
                "not a STEP file: expected ISO-10303-21, found {}",
                describe(&other)
            )))
        }
    }
    c.expect(Tok::Semi, "`;` after ISO-10303-21")?;
    let mut file = ExchangeFile::default();
    let mut ended = false;
    loop {
        match c.next()? {
            Tok::Keyword(k) if k == "HEADER" => {
                c.expect(Tok::Semi, "`;` after HEADER")?;
                header_section(&mut c, &mut file)?;
            }
            Tok::Keyword(k) if k == "DATA" => {
                // Edition 3 allows `DATA('name', ('schema'));`.
                match c.next()? {
                    Tok::Semi => {}
                    Tok::Open => {
                        c.params(1)?;
                        c.expect(Tok::Semi, "`;` after DATA(...)")?;
                    }
                    other => {
                        return Err(c.err(format!(
                            "expected `;` after DATA, found {}",
                            describe(&other)
                        )))
                    }
                }
                data_section(&mut c, &mut file)?;
            }
            Tok::Keyword(k) if k == "ANCHOR" || k == "REFERENCE" || k == "SIGNATURE" => {
                skip_section(&mut c)?;
            }
            Tok::Keyword(k) if k == "END-ISO-10303-21" => {
                c.expect(Tok::Semi, "`;` after END-ISO-10303-21")?;
                ended = true;
                break;
            }
            Tok::Eof => break,
            other => return Err(c.err(format!("expected a section, found {}", describe(&other)))),
        }
    }
    if !ended {
        return Err(c.err("truncated: END-ISO-10303-21; missing"));
    }
    Ok(file)
}

fn header_section(c: &mut Cursor<'_>, file: &mut ExchangeFile) -> Result<(), StepError> {
    loop {
        match c.next()? {
            Tok::Keyword(k) if k == "ENDSEC" => return c.expect(Tok::Semi, "`;` after ENDSEC"),
            Tok::Keyword(name) => {
                c.expect(Tok::Open, &format!("`(` after {name}"))?;
                let params = c.params(1)?;
                c.expect(Tok::Semi, &format!("`;` after {name}(...)"))?;
                file.header.push(Record { name, params });
            }
            other => {
                return Err(c.err(format!(
                    "expected a header entity or ENDSEC, found {}",
                    describe(&other)
                )))
            }
        }
    }
}

fn skip_section(c: &mut Cursor<'_>) -> Result<(), StepError> {
    loop {
        match c.next()? {
            Tok::Keyword(k) if k == "ENDSEC" => return c.expect(Tok::Semi, "`;` after ENDSEC"),
            Tok::Eof => return Err(c.err("truncated: section without ENDSEC")),
            _ => {}
        }
    }
}

fn data_section(c: &mut Cursor<'_>, file: &mut ExchangeFile) -> Result<(), StepError> {
    loop {
        match c.next()? {
            Tok::Keyword(k) if k == "ENDSEC" => return c.expect(Tok::Semi, "`;` after ENDSEC"),
            Tok::Ref(id) => {
                let line = c.line;
                c.expect(Tok::Eq, &format!("`=` after #{id}"))?;
                let (records, complex) = match c.next()? {
                    Tok::Keyword(name) => {
                        c.expect(Tok::Open, &format!("`(` after #{id} = {name}"))?;
                        let params = c.params(1)?;
                        (vec![Record { name, params }], false)
                    }
                    Tok::Open => {
                        let mut records = Vec::new();
                        loop {
                            match c.next()? {
                                Tok::Close => break,
                                Tok::Keyword(name) => {
                                    c.expect(Tok::Open, &format!("`(` after {name} in #{id}"))?;
                                    let params = c.params(2)?;
                                    records.push(Record { name, params });
                                }
                                other => {
                                    return Err(c.err(format!(
                                        "#{id}: expected a partial entity in a complex instance, found {}",
                                        describe(&other)
                                    )))
                                }
                            }
                        }
                        if records.is_empty() {
                            return Err(c.err(format!("#{id}: empty complex instance")));
                        }
                        (records, true)
                    }
                    other => {
                        return Err(c.err(format!(
                            "#{id}: expected an entity name or `(`, found {}",
                            describe(&other)
                        )))
                    }
                };
                c.expect(Tok::Semi, &format!("`;` ending #{id}"))?;
                if let Some(prev) = file.entities.get(&id) {
                    return Err(c.err(format!("#{id} defined twice (first on line {})", prev.line)));
                }
                file.entities.insert(
                    id,
                    Entity {
                        line,
                        records,
                        complex,
                    },
                );
            }
            Tok::Eof => return Err(c.err("truncated: DATA section without ENDSEC")),
            other => {
                return Err(c.err(format!(
                    "expected `#n = ...` or ENDSEC, found {}",
                    describe(&other)
                )))
            }
        }
    }
}
