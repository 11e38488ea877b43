//! Loading tables of time series from disk: CSV, `.npy`, generic `.npz` and the replay
//! `.npz` written by htssac runs.
//!
//! Every loader produces a [`Table`]: named `f64` columns of equal length. The formats are
//! read by maintained crates (`.npy` by `npyz`, the `.npz` archive by `zip`, CSV by `csv`);
//! this module turns their output into tables and every malformed input into
//! [`KnnmiError::Input`], never a panic.
//!
//! Supported inputs, chosen by the file extension:
//! - `.csv`: a header row with the column names, then one row per sample; comma separated,
//!   numeric cells. `nan`, `inf` and `-inf` parse (the estimators reject them later); an
//!   empty or non-numeric cell is an error that names the line and the column.
//! - `.npy`: a 1-D array (one column named `0`) or a 2-D array (columns `0` … `d-1`), any of
//!   the dtypes `f8 f4 f2 i8 i4 i2 i1 u8 u4 u2 u1 b1` in either byte order, C or Fortran
//!   order. Object arrays (`|O`, pickled) are refused.
//! - `.npz`: a zip archive of `.npy` members, stored or deflated. When it holds the keys
//!   `obs`, `rew` and `channel_names` it is read as a replay buffer (see
//!   [`TableKind::ReplayNpz`]); otherwise every 1-D numeric member becomes a column named
//!   by its key and every 2-D member `key` becomes the columns `key[0]` … `key[d-1]`.

use std::fmt::Write as _;
use std::io::Read;
use std::path::Path;

use crate::KnnmiError;

/// How many valid names an "unknown column" message lists before it abbreviates.
const NAMES_IN_MESSAGES: usize = 8;

/// Which reader produced a [`Table`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableKind {
    /// A CSV file with a header row.
    Csv,
    /// A single `.npy` array.
    Npy,
    /// A generic `.npz` archive (one or more columns per member).
    Npz,
    /// A replay buffer `.npz` (keys `obs`, `rew`, `channel_names`, optionally `episode`):
    /// the columns are the observation channels by name, then `reward`, then `episode`.
    ReplayNpz,
}

impl TableKind {
    /// A short human-readable description, e.g. `"replay .npz"`.
    pub fn describe(self) -> &'static str {
        match self {
            TableKind::Csv => "CSV",
            TableKind::Npy => ".npy",
            TableKind::Npz => ".npz",
            TableKind::ReplayNpz => "replay .npz",
        }
    }
}

/// A table of named `f64` columns of equal length.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The column names, one per column.
    pub names: Vec<String>,
    /// The columns; all have the same length.
    pub columns: Vec<Vec<f64>>,
    /// Which reader produced the table.
    pub kind: TableKind,
}

impl Table {
    /// The number of rows (samples); 0 for a table without columns.
    pub fn nrows(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// The number of columns.
    pub fn ncols(&self) -> usize {
        self.columns.len()
    }

    /// The index of the column called `name`.
    ///
    /// A name that is not there gives [`KnnmiError::UnknownChannel`] (with the name; use
    /// [`Table::few_names`] to tell the user what is there);
    /// a name that occurs more than once gives [`KnnmiError::Input`].
    pub fn column_by_name(&self, name: &str) -> Result<usize, KnnmiError> {
        let mut hits = self
            .names
            .iter()
            .enumerate()
            .filter(|(_, n)| n.as_str() == name)
            .map(|(i, _)| i);
        match (hits.next(), hits.next()) {
            (Some(i), None) => Ok(i),
            (Some(i), Some(j)) => Err(KnnmiError::Input(format!(
                "column name '{name}' is ambiguous (columns {i} and {j}); select it by index"
            ))),
            (None, _) => Err(self.unknown(name)),
        }
    }

    /// Resolves a column specification to column indices, in the order given and without
    /// duplicates.
    ///
    /// The specification is a comma-separated list of items, each one of
    /// - a column name (names win over indices, so a column literally called `3` is found
    ///   by name),
    /// - a 0-based index (negative counts from the end, like Python),
    /// - a half-open index range `a:b`, `a:` or `:b` (like a Python slice),
    /// - `*`, all columns.
    pub fn resolve_columns(&self, spec: &str) -> Result<Vec<usize>, KnnmiError> {
        let mut out: Vec<usize> = Vec::new();
        let push = |i: usize, out: &mut Vec<usize>| {
            if !out.contains(&i) {
                out.push(i);
            }
        };
        if spec.trim().is_empty() {
            return Err(KnnmiError::Input(
                "empty column specification (give names, indices, ranges a:b or *)".into(),
            ));
        }
        for raw in spec.split(',') {
            let item = raw.trim();
            if item.is_empty() {
                return Err(KnnmiError::Input(format!(
                    "empty item in column specification '{spec}'"
                )));
            }
            if item == "*" {
                for i in 0..self.ncols() {
                    push(i, &mut out);
                }
                continue;
            }
            if self.names.iter().any(|n| n == item) {
                push(self.column_by_name(item)?, &mut out);
                continue;
            }
            if let Ok(idx) = item.parse::<i64>() {
                push(self.index(idx, item)?, &mut out);
                continue;
            }
            if let Some((a, b)) = item.split_once(':') {
                let bound = |s: &str| -> Option<Option<i64>> {
                    let s = s.trim();
                    if s.is_empty() {
                        Some(None)
                    } else {
                        s.parse::<i64>().ok().map(Some)
                    }
                };
                if let (Some(a), Some(b)) = (bound(a), bound(b)) {
                    let n = self.ncols() as i64;
                    let clamp = |v: i64| -> usize {
                        let v = if v < 0 { v + n } else { v };
                        v.clamp(0, n) as usize
                    };
                    let start = a.map_or(0, clamp);
                    let stop = b.map_or(self.ncols(), clamp);
                    if start >= stop {
                        return Err(KnnmiError::Input(format!(
                            "column range '{item}' is empty (the table has {} columns)",
                            self.ncols()
                        )));
                    }
                    for i in start..stop {
                        push(i, &mut out);
                    }
                    continue;
                }
            }
            return Err(self.unknown(item));
        }
        Ok(out)
    }

    /// The names of the given columns.
    pub fn names_of(&self, indices: &[usize]) -> Vec<String> {
        indices.iter().map(|&i| self.names[i].clone()).collect()
    }

    /// Copies of the given columns, in the given order.
    pub fn columns_of(&self, indices: &[usize]) -> Vec<Vec<f64>> {
        indices.iter().map(|&i| self.columns[i].clone()).collect()
    }

    /// The column `index` as integer ids (for episode columns): every value must be a
    /// finite whole number.
    pub fn integer_column(&self, index: usize) -> Result<Vec<i64>, KnnmiError> {
        let name = &self.names[index];
        self.columns[index]
            .iter()
            .enumerate()
            .map(|(row, &v)| {
                if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 {
                    Ok(v as i64)
                } else {
                    Err(KnnmiError::Input(format!(
                        "column '{name}' must hold integer ids, but row {row} is {v}"
                    )))
                }
            })
            .collect()
    }

    fn index(&self, idx: i64, item: &str) -> Result<usize, KnnmiError> {
        let n = self.ncols() as i64;
        let real = if idx < 0 { idx + n } else { idx };
        if (0..n).contains(&real) {
            Ok(real as usize)
        } else {
            Err(KnnmiError::Input(format!(
                "column index {item} is out of range (the table has {} columns, 0..{})",
                self.ncols(),
                self.ncols().saturating_sub(1)
            )))
        }
    }

    fn unknown(&self, name: &str) -> KnnmiError {
        KnnmiError::UnknownChannel(name.to_string())
    }

    /// A few valid names for error messages: `a, b, c, … (37 columns)`.
    pub fn few_names(&self) -> String {
        if self.names.is_empty() {
            return "none".into();
        }
        let mut s = self
            .names
            .iter()
            .take(NAMES_IN_MESSAGES)
            .map(String::as_str)
            .collect::<Vec<_>>()
            .join(", ");
        if self.names.len() > NAMES_IN_MESSAGES {
            let _ = write!(s, ", ... ({} columns in all)", self.names.len());
        }
        s
    }
}

/// Loads a table from `path`; the reader is chosen by the extension (`.csv`, `.npy`,
/// `.npz`, case-insensitive).
pub fn load_table(path: &Path) -> Result<Table, KnnmiError> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let shown = path.display();
    if !matches!(ext.as_str(), "csv" | "npy" | "npz") {
        let ext = if ext.is_empty() {
            "no extension".to_string()
        } else {
            format!("'.{ext}'")
        };
        return Err(KnnmiError::Input(format!(
            "{shown}: unsupported file type {ext} (expected .csv, .npy or .npz)"
        )));
    }
    let bytes =
        std::fs::read(path).map_err(|e| KnnmiError::Input(format!("{shown}: cannot read: {e}")))?;
    let with_path = |e: KnnmiError| match e {
        KnnmiError::Input(m) => KnnmiError::Input(format!("{shown}: {m}")),
        other => other,
    };
    match ext.as_str() {
        "csv" => parse_csv(&bytes).map_err(with_path),
        "npy" => parse_npy(&bytes)
            .and_then(|a| table_from_npy(&a))
            .map_err(with_path),
        _ => parse_npz(&bytes).map_err(with_path),
    }
}

// ---------------------------------------------------------------------------------------
// CSV

/// Parses CSV text: a header row with column names, then numeric rows.
pub fn parse_csv(bytes: &[u8]) -> Result<Table, KnnmiError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(false)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let headers = reader
        .headers()
        .map_err(|e| KnnmiError::Input(format!("bad CSV header: {}", csv_error(&e))))?
        .clone();
    if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
        return Err(KnnmiError::Input(
            "the CSV file has no header row (the first line must name the columns)".into(),
        ));
    }
    let names: Vec<String> = headers.iter().map(str::to_string).collect();
    if let Some(j) = names.iter().position(String::is_empty) {
        return Err(KnnmiError::Input(format!(
            "CSV header: column {} has an empty name",
            j + 1
        )));
    }
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(KnnmiError::Input(format!("bad CSV: {}", csv_error(&e)))),
        }
        let line = record.position().map_or(0, |p| p.line());
        // A line that is entirely empty is skipped by the csv crate already; a record of one
        // empty field in a one-column file is a blank line too.
        if record.len() == 1 && names.len() == 1 && record[0].is_empty() {
            continue;
        }
        for (j, cell) in record.iter().enumerate() {
            let value = parse_number(cell).ok_or_else(|| {
                let what = if cell.is_empty() {
                    "an empty cell".to_string()
                } else {
                    format!("'{}' is not a number", shorten(cell, 40))
                };
                KnnmiError::Input(format!(
                    "line {line}, column {} ('{}'): {what}",
                    j + 1,
                    names[j]
                ))
            })?;
            columns[j].push(value);
        }
    }
    Ok(Table {
        names,
        columns,
        kind: TableKind::Csv,
    })
}

fn csv_error(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::UnequalLengths {
            pos,
            expected_len,
            len,
        } => {
            let line = pos.as_ref().map_or(0, |p| p.line());
            format!("line {line} has {len} fields, but the header has {expected_len}")
        }
        csv::ErrorKind::Utf8 { pos, .. } => {
            let line = pos.as_ref().map_or(0, |p| p.line());
            format!("line {line} is not valid UTF-8")
        }
        _ => e.to_string(),
    }
}

fn parse_number(cell: &str) -> Option<f64> {
    if cell.is_empty() {
        return None;
    }
    if let Ok(v) = cell.parse::<f64>() {
        return Some(v);
    }
    match cell.to_ascii_lowercase().as_str() {
        "true" => Some(1.0),
        "false" => Some(0.0),
        _ => None,
    }
}

/// `s`, cut after `max` characters (for messages).
fn shorten(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        s.to_string()
    } else {
        let head: String = s.chars().take(max).collect();
        format!("{head}...")
    }
}

// ---------------------------------------------------------------------------------------
// .npy

/// The element data of a parsed `.npy` array.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    /// Any numeric or boolean dtype, converted to `f64`, in C (row-major) order.
    Numeric(Vec<f64>),
    /// A fixed-width string dtype (`U` or `S`, not zero-width), trailing NULs stripped, in
    /// C order.
    Text(Vec<String>),
}

/// A parsed `.npy` array.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// The shape; empty for a 0-d array.
    pub shape: Vec<usize>,
    /// The `descr` string of the header, e.g. `"<f8"`.
    pub descr: String,
    /// The elements in C order.
    pub data: NpyData,
}

/// The element types a table can be made of, named after their numpy codes.
#[derive(Debug, Clone, Copy)]
enum Element {
    F8,
    F4,
    F2,
    I8,
    I4,
    I2,
    I1,
    U8,
    U4,
    U2,
    U1,
    Bool,
    Unicode,
    Bytes,
}

/// Parses the bytes of a `.npy` file (format versions 1, 2 and 3) with `npyz`.
///
/// `npyz` reads the format; what is checked here first is what it would otherwise
/// mishandle on hostile input (see [`npy_header_text`] and [`check_header`]) and what
/// needs a message of its own.
pub fn parse_npy(bytes: &[u8]) -> Result<NpyArray, KnnmiError> {
    let (text, data_start) = npy_header_text(bytes)?;
    let descr = check_header(text)?;
    let element = element(&descr)?;
    let npy = npyz::NpyFile::new(bytes).map_err(|e| malformed(&e.to_string(), text))?;
    let too_large = || KnnmiError::Input("the .npy shape is too large".into());
    let shape = npy
        .shape()
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| too_large()))
        .collect::<Result<Vec<_>, _>>()?;
    let count = usize::try_from(npy.len()).map_err(|_| too_large())?;
    let needed = npy
        .dtype()
        .num_bytes()
        .and_then(|size| size.checked_mul(count))
        .ok_or_else(too_large)?;
    let found = bytes.len() - data_start;
    // Checked before reading so that a shape the file cannot hold allocates nothing.
    if found < needed {
        return Err(KnnmiError::Input(format!(
            "truncated .npy data: shape {shape:?} of '{descr}' needs {needed} bytes, found {found}"
        )));
    }
    let fortran = npy.order() == npyz::Order::Fortran && shape.len() > 1;
    let strides = npy.strides().to_vec();
    let num = NpyData::Numeric;
    let data = match element {
        Element::F8 => elements(npy, count, |x: f64| x).map(num),
        Element::F4 => elements(npy, count, |x: f32| x.into()).map(num),
        Element::F2 => elements(npy, count, |x: npyz::half::f16| x.to_f64()).map(num),
        Element::I8 => elements(npy, count, |x: i64| x as f64).map(num),
        Element::I4 => elements(npy, count, |x: i32| x.into()).map(num),
        Element::I2 => elements(npy, count, |x: i16| x.into()).map(num),
        Element::I1 => elements(npy, count, |x: i8| x.into()).map(num),
        Element::U8 => elements(npy, count, |x: u64| x as f64).map(num),
        Element::U4 => elements(npy, count, |x: u32| x.into()).map(num),
        Element::U2 => elements(npy, count, |x: u16| x.into()).map(num),
        Element::U1 => elements(npy, count, |x: u8| x.into()).map(num),
        Element::Bool => elements(npy, count, |x: bool| f64::from(u8::from(x))).map(num),
        Element::Unicode => elements(npy, count, |s: String| s).map(NpyData::Text),
        // Byte strings need not be UTF-8; a stray byte should not cost the whole column.
        Element::Bytes => elements(npy, count, |b: Vec<u8>| {
            String::from_utf8_lossy(&b).into_owned()
        })
        .map(NpyData::Text),
    }
    .map_err(|e| {
        KnnmiError::Input(format!(
            "the .npy data cannot be read as dtype '{descr}': {e}"
        ))
    })?;
    let data = match data {
        NpyData::Numeric(v) if fortran => NpyData::Numeric(c_order(&v, &shape, &strides)),
        NpyData::Text(v) if fortran => NpyData::Text(c_order(&v, &shape, &strides)),
        data => data,
    };
    Ok(NpyArray { shape, descr, data })
}

/// Reads the `count` elements of `npy` as `T`, converted by `convert`.
fn elements<T: npyz::Deserialize, V>(
    npy: npyz::NpyFile<&[u8]>,
    count: usize,
    convert: impl Fn(T) -> V,
) -> std::io::Result<Vec<V>> {
    let reader = npy
        .data::<T>()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
    let mut out = Vec::with_capacity(count);
    for x in reader {
        out.push(convert(x?));
    }
    Ok(out)
}

/// The header text of a `.npy` file and the offset of its data.
///
/// Located here because `npyz` allocates a buffer of the declared header length before it
/// reads it: a corrupt length (up to 4 GiB) must be refused before that.
fn npy_header_text(bytes: &[u8]) -> Result<(&str, usize), KnnmiError> {
    if bytes.len() < 10 || !bytes.starts_with(b"\x93NUMPY") {
        return Err(KnnmiError::Input(
            "not a .npy file (the magic string \\x93NUMPY is missing)".into(),
        ));
    }
    let truncated = || KnnmiError::Input("truncated .npy header".into());
    let (header_len, start): (usize, usize) = match (bytes[6], bytes[7]) {
        (1, 0) => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        (2 | 3, 0) => match bytes.get(8..12) {
            Some(&[a, b, c, d]) => (u32::from_le_bytes([a, b, c, d]) as usize, 12),
            _ => return Err(truncated()),
        },
        (major, minor) => {
            return Err(KnnmiError::Input(format!(
                "unsupported .npy format version {major}.{minor} (expected 1.0, 2.0 or 3.0)"
            )))
        }
    };
    let end = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(truncated)?;
    let text = std::str::from_utf8(&bytes[start..end])
        .map_err(|_| KnnmiError::Input("the .npy header is not valid text".into()))?;
    Ok((text, end))
}

fn malformed(why: &str, text: &str) -> KnnmiError {
    KnnmiError::Input(format!(
        "malformed .npy header ({why}): {}",
        shorten(text.trim(), 200)
    ))
}

/// Checks the header dictionary where `npyz` would panic or give a vague message, and
/// returns its `descr` string.
///
/// The dictionary is parsed with `py_literal`, the parser `npyz` itself uses, so both see
/// the same keys (the last of a repeated key counts, as in Python).
fn check_header(text: &str) -> Result<String, KnnmiError> {
    use py_literal::Value;
    let bad = |why: &str| malformed(why, text);
    // pest's message spans several lines and repeats the header, which `bad` quotes already.
    let value: Value = text
        .trim()
        .parse()
        .map_err(|_| bad("not a Python literal"))?;
    let Value::Dict(entries) = value else {
        return Err(bad("not a dictionary"));
    };
    let all = |key: &'static str| {
        entries
            .iter()
            .filter(move |(k, _)| matches!(k, Value::String(s) if s == key))
            .map(|(_, v)| v)
    };
    let descr = match all("descr").next_back() {
        Some(Value::String(s)) => s.clone(),
        Some(Value::List(_)) => {
            return Err(KnnmiError::Input(
                "structured .npy dtypes (record arrays) are not supported; save a plain \
                 numeric array"
                    .into(),
            ))
        }
        _ => return Err(bad("no 'descr' string")),
    };
    // npyz multiplies the dimensions (for the length and the strides) without overflow
    // checks; every product of them fits once the product of the non-zero ones does.
    for shape in all("shape") {
        let (Value::Tuple(dims) | Value::List(dims)) = shape else {
            return Err(bad("no 'shape' tuple"));
        };
        let mut product: u64 = 1;
        for dim in dims {
            let Value::Integer(dim) = dim else {
                return Err(bad("'shape' holds a non-integer"));
            };
            let dim: u64 = dim
                .to_string()
                .parse()
                .map_err(|_| bad("'shape' holds a negative or huge dimension"))?;
            if dim != 0 {
                product = product
                    .checked_mul(dim)
                    .ok_or_else(|| KnnmiError::Input("the .npy shape is too large".into()))?;
            }
        }
    }
    Ok(descr)
}

/// The element type of a `descr`, or the error that names why a table cannot use it.
fn element(descr: &str) -> Result<Element, KnnmiError> {
    use npyz::TypeChar as C;
    let object = || {
        KnnmiError::Input(format!(
            "object arrays (dtype '{descr}', pickled Python objects) are not supported; \
             save numbers, or strings with a fixed-width dtype such as '<U32'"
        ))
    };
    let unsupported = || {
        KnnmiError::Input(format!(
            "unsupported .npy dtype '{descr}' (expected a number, bool or fixed-width string dtype)"
        ))
    };
    let ts: npyz::TypeStr = match descr.parse() {
        Ok(ts) => ts,
        // Old numpy wrote object arrays as '|O4' or '|O8', which npyz does not parse.
        Err(_)
            if descr
                .trim_start_matches(['<', '>', '|', '='])
                .starts_with('O') =>
        {
            return Err(object())
        }
        Err(_) => return Err(unsupported()),
    };
    Ok(match (ts.type_char(), ts.size_field()) {
        (C::Object, _) => return Err(object()),
        // Zero-width elements take no bytes, so the file size would not bound their count.
        (C::UnicodeStr | C::ByteStr, 0) => {
            return Err(KnnmiError::Input(format!(
                "unsupported .npy dtype '{descr}' (zero-width strings)"
            )))
        }
        (C::Float, 8) => Element::F8,
        (C::Float, 4) => Element::F4,
        (C::Float, 2) => Element::F2,
        (C::Int, 8) => Element::I8,
        (C::Int, 4) => Element::I4,
        (C::Int, 2) => Element::I2,
        (C::Int, 1) => Element::I1,
        (C::Uint, 8) => Element::U8,
        (C::Uint, 4) => Element::U4,
        (C::Uint, 2) => Element::U2,
        (C::Uint, 1) => Element::U1,
        (C::Bool, 1) => Element::Bool,
        (C::UnicodeStr, _) => Element::Unicode,
        (C::ByteStr, _) => Element::Bytes,
        _ => return Err(unsupported()),
    })
}

/// The elements of a Fortran-order array (as stored, first axis fastest) in C order;
/// `strides` are npyz's element strides of the stored layout.
fn c_order<T: Clone>(v: &[T], shape: &[usize], strides: &[u64]) -> Vec<T> {
    // A non-empty array has no zero dimension, so the divisions below are safe.
    (0..v.len())
        .map(|mut rest| {
            let mut at = 0usize;
            for (&dim, &stride) in shape.iter().zip(strides).rev() {
                at += (rest % dim) * stride as usize;
                rest /= dim;
            }
            v[at].clone()
        })
        .collect()
}

fn table_from_npy(a: &NpyArray) -> Result<Table, KnnmiError> {
    let NpyData::Numeric(values) = &a.data else {
        return Err(KnnmiError::Input(format!(
            "the array holds strings (dtype '{}'), not numbers",
            a.descr
        )));
    };
    let columns = match a.shape.as_slice() {
        [_] => vec![values.clone()],
        [n, d] => split_c_order(values, *n, *d)?,
        s => {
            return Err(KnnmiError::Input(format!(
                "expected a 1-D or 2-D array, found shape {s:?}"
            )))
        }
    };
    Ok(Table {
        names: (0..columns.len()).map(|j| j.to_string()).collect(),
        columns,
        kind: TableKind::Npy,
    })
}

/// Splits C-order `n × d` values into `d` columns of length `n`.
///
/// An array without rows may declare any number of columns in a few header bytes, so
/// their number is bounded.
fn split_c_order(values: &[f64], n: usize, d: usize) -> Result<Vec<Vec<f64>>, KnnmiError> {
    const MAX_EMPTY_COLUMNS: usize = 1 << 20;
    if n == 0 && d > MAX_EMPTY_COLUMNS {
        return Err(KnnmiError::Input(format!(
            "an array of shape [0, {d}] has no rows but too many columns"
        )));
    }
    let mut columns: Vec<Vec<f64>> = (0..d).map(|_| Vec::with_capacity(n)).collect();
    for row in values.chunks_exact(d.max(1)).take(n) {
        for (col, &v) in columns.iter_mut().zip(row) {
            col.push(v);
        }
    }
    Ok(columns)
}

// ---------------------------------------------------------------------------------------
// .npz

/// Parses the bytes of a `.npz` archive (generic or replay).
pub fn parse_npz(bytes: &[u8]) -> Result<Table, KnnmiError> {
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| KnnmiError::Input(format!("not a readable .npz (zip) archive: {e}")))?;
    let mut arrays: Vec<(String, NpyArray)> = Vec::new();
    for i in 0..archive.len() {
        let mut file = archive
            .by_index(i)
            .map_err(|e| KnnmiError::Input(format!("bad .npz member #{i}: {e}")))?;
        if file.is_dir() {
            continue;
        }
        let name = file.name().to_string();
        let key = npyz::npz::array_name_from_file_name(&name)
            .unwrap_or(&name)
            .to_string();
        let mut buf = Vec::new();
        file.read_to_end(&mut buf)
            .map_err(|e| KnnmiError::Input(format!(".npz member '{name}': cannot read: {e}")))?;
        let arr = parse_npy(&buf).map_err(|e| match e {
            KnnmiError::Input(m) => KnnmiError::Input(format!(".npz member '{key}': {m}")),
            other => other,
        })?;
        arrays.push((key, arr));
    }
    if arrays.is_empty() {
        return Err(KnnmiError::Input("the .npz archive holds no arrays".into()));
    }
    let has = |k: &str| arrays.iter().any(|(n, _)| n == k);
    if has("obs") && has("rew") && has("channel_names") {
        replay_table(&arrays)
    } else {
        generic_npz_table(&arrays)
    }
}

fn replay_table(arrays: &[(String, NpyArray)]) -> Result<Table, KnnmiError> {
    let get = |k: &str| arrays.iter().find(|(n, _)| n == k).map(|(_, a)| a);
    let numeric = |k: &str| -> Result<(&NpyArray, &Vec<f64>), KnnmiError> {
        let a = get(k).ok_or_else(|| KnnmiError::Input(format!("replay .npz lacks '{k}'")))?;
        match &a.data {
            NpyData::Numeric(v) => Ok((a, v)),
            NpyData::Text(_) => Err(KnnmiError::Input(format!(
                "replay .npz: '{k}' must be numeric, found dtype '{}'",
                a.descr
            ))),
        }
    };
    let names_arr = get("channel_names")
        .ok_or_else(|| KnnmiError::Input("replay .npz lacks 'channel_names'".into()))?;
    let NpyData::Text(channel_names) = &names_arr.data else {
        return Err(KnnmiError::Input(format!(
            "replay .npz: 'channel_names' must be a string array ('<U…' or '|S…'), found dtype '{}'",
            names_arr.descr
        )));
    };
    if names_arr.shape.len() != 1 {
        return Err(KnnmiError::Input(format!(
            "replay .npz: 'channel_names' must be 1-D, found shape {:?}",
            names_arr.shape
        )));
    }
    let (obs_arr, obs) = numeric("obs")?;
    let (n, d) = match obs_arr.shape.as_slice() {
        [n, d] => (*n, *d),
        [n] => (*n, 1),
        s => {
            return Err(KnnmiError::Input(format!(
                "replay .npz: 'obs' must be N×d, found shape {s:?}"
            )))
        }
    };
    if d != channel_names.len() {
        return Err(KnnmiError::Input(format!(
            "replay .npz: 'obs' has {d} columns but 'channel_names' has {} names",
            channel_names.len()
        )));
    }
    let (rew_arr, rew) = numeric("rew")?;
    if rew_arr.shape.iter().product::<usize>() != n || rew_arr.shape.len() > 2 {
        return Err(KnnmiError::Input(format!(
            "replay .npz: 'rew' has shape {:?}, expected ({n},) to match 'obs'",
            rew_arr.shape
        )));
    }
    let episode: Vec<f64> = if get("episode").is_some() {
        let (ep_arr, ep) = numeric("episode")?;
        if ep_arr.shape.iter().product::<usize>() != n || ep_arr.shape.len() > 2 {
            return Err(KnnmiError::Input(format!(
                "replay .npz: 'episode' has shape {:?}, expected ({n},) to match 'obs'",
                ep_arr.shape
            )));
        }
        ep.clone()
    } else {
        episodes_from_ends(arrays, n)
    };
    let mut names: Vec<String> = channel_names.clone();
    let mut columns = split_c_order(obs, n, d)?;
    for (name, col) in [("reward", rew.clone()), ("episode", episode)] {
        if !names.iter().any(|x| x == name) {
            names.push(name.to_string());
            columns.push(col);
        }
    }
    Ok(Table {
        names,
        columns,
        kind: TableKind::ReplayNpz,
    })
}

/// Episode ids for a replay buffer without an `episode` key: a new episode starts after
/// every step that is `terminated` or `truncated`; without those keys, one episode.
fn episodes_from_ends(arrays: &[(String, NpyArray)], n: usize) -> Vec<f64> {
    let flag = |k: &str| -> Option<&Vec<f64>> {
        arrays.iter().find_map(|(name, a)| match &a.data {
            NpyData::Numeric(v) if name == k && v.len() == n => Some(v),
            _ => None,
        })
    };
    let term = flag("terminated");
    let trunc = flag("truncated");
    let mut id = 0.0;
    (0..n)
        .map(|i| {
            let this = id;
            let ends = term.is_some_and(|t| t[i] != 0.0) || trunc.is_some_and(|t| t[i] != 0.0);
            if ends {
                id += 1.0;
            }
            this
        })
        .collect()
}

fn generic_npz_table(arrays: &[(String, NpyArray)]) -> Result<Table, KnnmiError> {
    let mut names = Vec::new();
    let mut columns: Vec<Vec<f64>> = Vec::new();
    let mut skipped = Vec::new();
    let mut rows: Option<(usize, &str)> = None;
    for (key, a) in arrays {
        let NpyData::Numeric(values) = &a.data else {
            skipped.push(format!("{key} (strings)"));
            continue;
        };
        let (n, cols) = match a.shape.as_slice() {
            [n] => (*n, vec![(key.clone(), values.clone())]),
            [n, d] => (
                *n,
                split_c_order(values, *n, *d)?
                    .into_iter()
                    .enumerate()
                    .map(|(j, c)| (format!("{key}[{j}]"), c))
                    .collect(),
            ),
            s => {
                skipped.push(format!("{key} (shape {s:?})"));
                continue;
            }
        };
        match rows {
            None => rows = Some((n, key)),
            Some((m, first)) if m != n => {
                return Err(KnnmiError::Input(format!(
                    "arrays of different lengths: '{first}' has {m} rows, '{key}' has {n}"
                )))
            }
            _ => {}
        }
        for (name, col) in cols {
            names.push(name);
            columns.push(col);
        }
    }
    if columns.is_empty() {
        return Err(KnnmiError::Input(format!(
            "the .npz archive holds no 1-D or 2-D numeric array (skipped: {})",
            skipped.join(", ")
        )));
    }
    Ok(Table {
        names,
        columns,
        kind: TableKind::Npz,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(descr: &str, fortran: bool, shape: &[usize], data: &[u8]) -> Vec<u8> {
        let shape_s = match shape {
            [n] => format!("({n},)"),
            s => format!(
                "({})",
                s.iter()
                    .map(|x| x.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let header = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape_s}, }}",
            if fortran { "True" } else { "False" }
        );
        npy_raw(&header, data)
    }

    fn f8(v: &[f64]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn npy_c_and_fortran_order_agree() {
        // 3 × 2 array [[1, 2], [3, 4], [5, 6]].
        let c = parse_npy(&npy("<f8", false, &[3, 2], &f8(&[1., 2., 3., 4., 5., 6.]))).unwrap();
        let f = parse_npy(&npy("<f8", true, &[3, 2], &f8(&[1., 3., 5., 2., 4., 6.]))).unwrap();
        assert_eq!(c.data, f.data);
        let t = table_from_npy(&c).unwrap();
        assert_eq!(t.names, ["0", "1"]);
        assert_eq!(t.columns, vec![vec![1., 3., 5.], vec![2., 4., 6.]]);
    }

    #[test]
    fn npy_integer_bool_and_big_endian_dtypes() {
        let a = parse_npy(&npy("<i2", false, &[2], &[0xff, 0xff, 2, 0])).unwrap();
        assert_eq!(a.data, NpyData::Numeric(vec![-1.0, 2.0]));
        let a = parse_npy(&npy("|b1", false, &[3], &[1, 0, 1])).unwrap();
        assert_eq!(a.data, NpyData::Numeric(vec![1.0, 0.0, 1.0]));
        let a = parse_npy(&npy(">u4", false, &[1], &[0, 0, 1, 0])).unwrap();
        assert_eq!(a.data, NpyData::Numeric(vec![256.0]));
        let a = parse_npy(&npy("<f4", false, &[1], &1.5f32.to_le_bytes())).unwrap();
        assert_eq!(a.data, NpyData::Numeric(vec![1.5]));
        let a = parse_npy(&npy("<f2", false, &[1], &0x3e00u16.to_le_bytes())).unwrap();
        assert_eq!(a.data, NpyData::Numeric(vec![1.5]));
    }

    #[test]
    fn npy_unicode_strings_strip_nuls() {
        let mut data = Vec::new();
        for s in ["ab", "c"] {
            let mut chars: Vec<u32> = s.chars().map(|c| c as u32).collect();
            chars.resize(3, 0);
            data.extend(chars.iter().flat_map(|c| c.to_le_bytes()));
        }
        let a = parse_npy(&npy("<U3", false, &[2], &data)).unwrap();
        assert_eq!(a.data, NpyData::Text(vec!["ab".into(), "c".into()]));
    }

    #[test]
    fn npy_rejects_object_truncated_and_garbage() {
        let e = parse_npy(&npy("|O", false, &[2], &[0; 16])).unwrap_err();
        assert!(e.to_string().contains("object arrays"), "{e}");
        let e = parse_npy(&npy("<f8", false, &[4], &[0; 16])).unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
        assert!(parse_npy(b"hello world, not numpy").is_err());
        assert!(parse_npy(b"\x93NUMPY\x01\x00\xff\xff{").is_err());
        let mut bad = b"\x93NUMPY\x01\x00".to_vec();
        let h = b"{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,)}\n";
        bad.extend_from_slice(&(h.len() as u16).to_le_bytes());
        bad.extend_from_slice(h);
        assert!(parse_npy(&bad)
            .unwrap_err()
            .to_string()
            .contains("structured"));
    }

    /// A header with a format version other than 1.0 (whose length field is 2 bytes).
    fn with_version(v1: &[u8], major: u8) -> Vec<u8> {
        let len = u16::from_le_bytes([v1[8], v1[9]]) as u32;
        let mut out = b"\x93NUMPY".to_vec();
        out.extend_from_slice(&[major, 0]);
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&v1[10..]);
        out
    }

    /// A format 1.0 `.npy` with the given header text, padded the way numpy pads it.
    fn npy_raw(header: &str, data: &[u8]) -> Vec<u8> {
        let mut header = header.to_string();
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    }

    fn err(bytes: &[u8]) -> String {
        parse_npy(bytes).unwrap_err().to_string()
    }

    #[test]
    fn npy_written_by_npyz_reads_back_in_c_order() {
        use npyz::WriterBuilder;
        // [[1, 2], [3, 4], [5, 6]] as big-endian int32, stored in Fortran order.
        let mut buf = Vec::new();
        let mut w = npyz::WriteOptions::new()
            .dtype(npyz::DType::Plain(">i4".parse().unwrap()))
            .shape(&[3, 2])
            .order(npyz::Order::Fortran)
            .writer(&mut buf)
            .begin_nd()
            .unwrap();
        w.extend([1i32, 3, 5, 2, 4, 6]).unwrap();
        w.finish().unwrap();
        let a = parse_npy(&buf).unwrap();
        assert_eq!(a.shape, [3, 2]);
        assert_eq!(a.descr, ">i4");
        assert_eq!(a.data, NpyData::Numeric(vec![1., 2., 3., 4., 5., 6.]));

        // A 2 × 3 × 2 Fortran array: element (i, j, k) is stored at i + 2j + 6k.
        let mut buf = Vec::new();
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[2, 3, 2])
            .order(npyz::Order::Fortran)
            .writer(&mut buf)
            .begin_nd()
            .unwrap();
        w.extend((0..12).map(|x| x as f32)).unwrap();
        w.finish().unwrap();
        let a = parse_npy(&buf).unwrap();
        let mut c = Vec::new();
        for i in 0..2 {
            for j in 0..3 {
                for k in 0..2 {
                    c.push((i + 2 * j + 6 * k) as f64);
                }
            }
        }
        assert_eq!(a.data, NpyData::Numeric(c));

        // Unsigned 8-byte, byte strings (not UTF-8 kept lossily) and bool.
        let mut buf = Vec::new();
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[2])
            .writer(&mut buf)
            .begin_nd()
            .unwrap();
        w.extend([u64::MAX, 7]).unwrap();
        w.finish().unwrap();
        assert_eq!(
            parse_npy(&buf).unwrap().data,
            NpyData::Numeric(vec![u64::MAX as f64, 7.0])
        );
        let a = parse_npy(&npy("|S3", false, &[2], b"ab\0\xffz\0")).unwrap();
        assert_eq!(a.data, NpyData::Text(vec!["ab".into(), "\u{fffd}z".into()]));
    }

    #[test]
    fn npy_format_versions_2_and_3() {
        let v1 = npy("<f8", false, &[2], &f8(&[0.5, -2.0]));
        for major in [2, 3] {
            let a = parse_npy(&with_version(&v1, major)).unwrap();
            assert_eq!(a.data, NpyData::Numeric(vec![0.5, -2.0]));
        }
        let e = err(&with_version(&v1, 4));
        assert!(e.contains("unsupported .npy format version 4.0"), "{e}");
    }

    #[test]
    fn npy_hostile_headers_are_refused_with_a_reason() {
        // Shapes whose product overflows: npyz would multiply them unchecked.
        let big = 1usize << 40;
        for shape in [vec![big, big], vec![big, big, 0], vec![0, big, big]] {
            let e = err(&npy("<f8", false, &shape, &[]));
            assert!(e.contains("too large"), "{shape:?}: {e}");
        }
        // A repeated 'shape' key: the last one counts, every one is checked.
        let e = err(&npy_raw(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1099511627776, 1099511627776), 'shape': (1,)}",
            &f8(&[1.0]),
        ));
        assert!(e.contains("too large"), "{e}");
        // A shape the file cannot hold is refused before anything is read.
        let e = err(&npy("<f8", false, &[big], &[0; 8]));
        assert!(e.contains("truncated") && e.contains("found 8"), "{e}");
        // Header lengths past the end of the file, for both length fields.
        let mut v1 = npy("<f8", false, &[1], &f8(&[1.0]));
        v1[8] = 0xff;
        v1[9] = 0xff;
        assert!(err(&v1).contains("truncated .npy header"));
        let mut v2 = with_version(&npy("<f8", false, &[1], &[]), 2);
        v2[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(err(&v2).contains("truncated .npy header"));
        assert!(err(&v2[..11]).contains("truncated .npy header"));
        // Dtypes a table cannot hold, each named.
        for (descr, what) in [
            ("|O8", "object arrays"),
            ("<c16", "unsupported .npy dtype '<c16'"),
            ("<f16", "unsupported .npy dtype '<f16'"),
            ("<M8[ns]", "unsupported .npy dtype"),
            ("|V4", "unsupported .npy dtype"),
            ("<U0", "zero-width"),
            ("f8", "unsupported .npy dtype 'f8'"),
        ] {
            let e = err(&npy(descr, false, &[1], &[0; 16]));
            assert!(e.contains(what), "{descr}: {e}");
        }
        // Malformed dictionaries.
        for (header, what) in [
            ("{'descr': '<f8', 'shape': (1,)}", "fortran_order"),
            ("{'descr': '<f8', 'fortran_order': False}", "'shape'"),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': 3}",
                "no 'shape' tuple",
            ),
            (
                "{'fortran_order': False, 'shape': (1,)}",
                "no 'descr' string",
            ),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (-1,)}",
                "negative",
            ),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (1.5,)}",
                "non-integer",
            ),
            ("['descr', '<f8']", "not a dictionary"),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (1,)",
                "malformed",
            ),
        ] {
            let e = err(&npy_raw(header, &f8(&[1.0])));
            assert!(e.contains(what) && e.contains("malformed"), "{header}: {e}");
        }
        // Deep nesting is refused, not a stack overflow.
        let deep = format!(
            "{{'descr': {}'<f8'{}}}",
            "[".repeat(20_000),
            "]".repeat(20_000)
        );
        let mut bytes = b"\x93NUMPY\x02\x00".to_vec();
        bytes.extend_from_slice(&(deep.len() as u32).to_le_bytes());
        bytes.extend_from_slice(deep.as_bytes());
        assert!(parse_npy(&bytes).is_err());
        // A bool byte other than 0 or 1 is not a bool numpy writes.
        let e = err(&npy("|b1", false, &[2], &[1, 2]));
        assert!(e.contains("cannot be read as dtype '|b1'"), "{e}");
        // A surrogate code point in a unicode array.
        let e = err(&npy("<U1", false, &[1], &0xd800u32.to_le_bytes()));
        assert!(e.contains("cannot be read as dtype '<U1'"), "{e}");
    }

    #[test]
    fn csv_parses_and_reports_bad_cells() {
        let t = parse_csv(b"a, b\n1,2\n3, nan\n-inf,5e-1\n").unwrap();
        assert_eq!(t.names, ["a", "b"]);
        assert_eq!(t.columns[0][..2], [1.0, 3.0]);
        assert!(t.columns[1][1].is_nan());
        assert_eq!(t.columns[0][2], f64::NEG_INFINITY);
        let e = parse_csv(b"a,b\n1,2\n3,x\n").unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("column 2") && e.contains("'b'"),
            "{e}"
        );
        let e = parse_csv(b"a,b\n1,\n").unwrap_err().to_string();
        assert!(e.contains("empty cell"), "{e}");
        let e = parse_csv(b"a,b\n1,2,3\n").unwrap_err().to_string();
        assert!(e.contains("line 2 has 3 fields"), "{e}");
    }

    #[test]
    fn column_specs() {
        let t = Table {
            names: vec!["x".into(), "y".into(), "z".into(), "w".into()],
            columns: vec![vec![0.0]; 4],
            kind: TableKind::Csv,
        };
        assert_eq!(t.resolve_columns("y").unwrap(), [1]);
        assert_eq!(t.resolve_columns("z, 0").unwrap(), [2, 0]);
        assert_eq!(t.resolve_columns("1:3").unwrap(), [1, 2]);
        assert_eq!(t.resolve_columns(":2,x").unwrap(), [0, 1]);
        assert_eq!(t.resolve_columns("2:").unwrap(), [2, 3]);
        assert_eq!(t.resolve_columns("-1").unwrap(), [3]);
        assert_eq!(t.resolve_columns("*").unwrap(), [0, 1, 2, 3]);
        assert!(t.resolve_columns("4").is_err());
        assert!(t.resolve_columns("3:1").is_err());
        assert!(t.resolve_columns("x,,y").is_err());
        let e = t.resolve_columns("q").unwrap_err();
        assert!(matches!(e, KnnmiError::UnknownChannel(_)));
        assert_eq!(e, KnnmiError::UnknownChannel("q".into()));
        assert_eq!(t.few_names(), "x, y, z, w");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

        /// Arbitrary bytes never panic any reader: they give a table or an error.
        #[test]
        fn readers_never_panic(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..200)) {
            let _ = parse_csv(&bytes);
            let _ = parse_npz(&bytes);
            let _ = parse_npy(&bytes);
            let mut with_magic = b"\x93NUMPY\x01\x00".to_vec();
            with_magic.extend_from_slice(&bytes);
            let _ = parse_npy(&with_magic);
        }

        /// Random headers (shapes, dtypes, orders) with random payloads never panic.
        #[test]
        fn random_npy_headers_never_panic(
            descr in "[<>|=]?[fiubUSOc][0-9]{0,3}",
            fortran in proptest::bool::ANY,
            shape in proptest::collection::vec(0usize..6, 0..4),
            payload in proptest::collection::vec(proptest::num::u8::ANY, 0..300),
        ) {
            if let Ok(a) = parse_npy(&npy(&descr, fortran, &shape, &payload)) {
                let _ = table_from_npy(&a);
            }
        }

        /// Shapes with huge dimensions give an error, never a panic or a huge allocation.
        #[test]
        fn huge_npy_shapes_never_panic(
            shape in proptest::collection::vec(
                proptest::prop_oneof![0usize..4, (1usize << 20)..usize::MAX],
                0..4,
            ),
            fortran in proptest::bool::ANY,
            descr in proptest::sample::select(vec!["<f8", "|u1", "<U4", "|S2", "|b1"]),
        ) {
            if let Ok(a) = parse_npy(&npy(descr, fortran, &shape, &[0; 64])) {
                let _ = table_from_npy(&a);
            }
        }

        /// Random column specifications resolve or fail, never panic.
        #[test]
        fn random_specs_never_panic(spec in "[-0-9a-z:*, ]{0,12}") {
            let t = Table {
                names: vec!["a".into(), "b".into(), "c".into()],
                columns: vec![vec![0.0]; 3],
                kind: TableKind::Csv,
            };
            if let Ok(idx) = t.resolve_columns(&spec) {
                proptest::prop_assert!(!idx.is_empty() && idx.iter().all(|&i| i < 3));
            }
        }
    }

    #[test]
    fn integer_column_rejects_fractions() {
        let t = Table {
            names: vec!["e".into()],
            columns: vec![vec![0.0, 1.0, 1.5]],
            kind: TableKind::Csv,
        };
        assert!(t.integer_column(0).is_err());
    }
}
