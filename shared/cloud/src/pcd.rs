//! PCD v0.7 files, as PCL and Open3D read and write them.
//!
//! Reading ([`read`], [`read_from`], [`parse`]): `DATA ascii`, `binary` and
//! `binary_compressed` (LZF, field-major layout); fields in any order with any of the
//! TYPE/SIZE pairs PCL writes (`F` 4/8, `U` and `I` 1/2/4/8) and COUNT ≥ 1; organised
//! clouds (HEIGHT > 1). The fields `x y z` become the [`PointCloud`]; every other field is
//! kept as [`ExtraField`] values. A point with a non-finite x, y or z (PCL writes NaN for
//! the invalid points of organised clouds) is skipped and counted in
//! [`PcdFile::skipped_non_finite`]; its extra values are skipped with it.
//!
//! Writing ([`write`], [`write_to`]): fields `x y z`, `F 4`, HEIGHT 1, `ascii` (shortest
//! text that reads back to the same `f32`) or `binary` (little-endian records).
//!
//! Any malformed header, inconsistent size or short file is a [`PcdError`] naming what is
//! wrong; nothing here panics on file content.

use std::io::{BufWriter, Read, Write};
use std::path::Path;

use nalgebra::Point3;

use crate::{PointCloud, Profiles, lzf};

/// How the point data of a PCD file is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// `DATA ascii`: one line per point.
    Ascii,
    /// `DATA binary`: little-endian records.
    Binary,
}

/// Errors reading or writing PCD files.
#[derive(Debug, thiserror::Error)]
pub enum PcdError {
    /// The file could not be read or written.
    #[error("PCD I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// The header is malformed or inconsistent.
    #[error("PCD header, line {line}: {message}")]
    Header {
        /// 1-based header line (0 when the header ends early).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The data section is shorter than the header announces.
    #[error("PCD data truncated: {expected} bytes of point data announced, {got} present")]
    Truncated {
        /// Bytes (binary) or points (ascii) announced.
        expected: usize,
        /// Bytes or points present.
        got: usize,
    },
    /// A line of ascii data is malformed.
    #[error("PCD ascii data, point {point}: {message}")]
    Ascii {
        /// 0-based point index.
        point: usize,
        /// What is wrong.
        message: String,
    },
    /// The binary_compressed block does not decompress.
    #[error("PCD binary_compressed data: {0}")]
    Compressed(#[from] lzf::LzfError),
}

/// Scalar type of a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldType {
    /// `F`: IEEE float, SIZE 4 or 8.
    Float,
    /// `U`: unsigned integer, SIZE 1, 2, 4 or 8.
    Unsigned,
    /// `I`: signed integer, SIZE 1, 2, 4 or 8.
    Signed,
}

/// A field of the file other than x, y, z, with its values for the kept points.
///
/// The values are kept as the file stores them (`size` little-endian bytes each), so a file
/// of many narrow fields does not grow in memory; [`ExtraField::value`] widens one.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtraField {
    /// Field name as in FIELDS (`rgb`, `intensity`, `normal_x`, ...; `_` for padding).
    pub name: String,
    /// Scalar type.
    pub kind: FieldType,
    /// Bytes per element.
    pub size: usize,
    /// Elements per point.
    pub count: usize,
    /// `count` elements of `size` bytes per kept point, point-major, little-endian.
    pub data: Vec<u8>,
}

impl ExtraField {
    /// Element `c` of kept point `point`, widened losslessly to `f64` (an `F 4` rgb keeps
    /// its bit pattern as a float value); `None` past the end.
    pub fn value(&self, point: usize, c: usize) -> Option<f64> {
        if c >= self.count {
            return None;
        }
        let at = (point * self.count + c) * self.size;
        self.data
            .get(at..at + self.size)
            .map(|b| element(self.kind, b))
    }

    /// Every element of every kept point, point-major, widened to `f64`.
    pub fn values(&self) -> impl Iterator<Item = f64> + '_ {
        self.data
            .chunks_exact(self.size)
            .map(|b| element(self.kind, b))
    }
}

/// A PCD file read into memory.
#[derive(Clone, Debug, PartialEq)]
pub struct PcdFile {
    /// The finite points, in file order.
    pub cloud: PointCloud,
    /// WIDTH of the header.
    pub width: usize,
    /// HEIGHT of the header (1: unorganised).
    pub height: usize,
    /// Points skipped because x, y or z was not finite.
    pub skipped_non_finite: usize,
    /// Every field other than x, y, z.
    pub extra: Vec<ExtraField>,
    /// For an organised file (HEIGHT > 1): where each row starts among the kept points.
    /// A laser line scan stored as an image has one profile per row.
    pub rows: Option<Profiles>,
}

#[derive(Clone, Debug)]
struct Field {
    name: String,
    kind: FieldType,
    size: usize,
    count: usize,
    /// Byte offset inside a binary record.
    offset: usize,
    /// Position in FIELDS.
    index: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Data {
    Ascii,
    Binary,
    Compressed,
}

struct Header {
    fields: Vec<Field>,
    /// Where x, y and z are in `fields`.
    axes: [usize; 3],
    width: usize,
    height: usize,
    points: usize,
    data: Data,
    /// Byte offset of the data section in the file.
    data_start: usize,
}

impl Header {
    fn record_size(&self) -> usize {
        self.fields.iter().map(|f| f.size * f.count).sum()
    }
}

/// Reads the PCD file at `path`.
pub fn read(path: &Path) -> Result<PcdFile, PcdError> {
    let bytes = std::fs::read(path)?;
    parse(&bytes)
}

/// Reads a PCD file from any reader.
pub fn read_from<R: Read>(mut r: R) -> Result<PcdFile, PcdError> {
    let mut bytes = Vec::new();
    r.read_to_end(&mut bytes)?;
    parse(&bytes)
}

/// Parses a whole PCD file held in memory.
///
/// The points are decoded straight from the file's bytes: besides the file, memory holds the
/// points (12 bytes each) and the extra fields as stored, whatever the header declares.
pub fn parse(bytes: &[u8]) -> Result<PcdFile, PcdError> {
    let header = parse_header(bytes)?;
    let data = &bytes[header.data_start..];
    let rec = header.record_size();
    match header.data {
        Data::Ascii => decode_ascii(&header, data),
        Data::Binary => {
            let need = rec * header.points;
            if data.len() < need {
                return Err(PcdError::Truncated {
                    expected: need,
                    got: data.len(),
                });
            }
            let mut out = Assembler::new(&header, header.points);
            for r in data[..need].chunks_exact(rec) {
                out.push(|f| &r[f.offset..f.offset + f.size * f.count]);
            }
            out.finish()
        }
        Data::Compressed => {
            let raw = decompress_block(&header, data)?;
            // binary_compressed stores each field for all points, one field after the other.
            let mut starts = Vec::with_capacity(header.fields.len());
            let mut block = 0;
            for f in &header.fields {
                starts.push(block);
                block += f.size * f.count * header.points;
            }
            let mut out = Assembler::new(&header, header.points);
            for p in 0..header.points {
                out.push(|f| {
                    let stride = f.size * f.count;
                    let at = starts[f.index] + p * stride;
                    &raw[at..at + stride]
                });
            }
            out.finish()
        }
    }
}

fn header_err(line: usize, message: impl Into<String>) -> PcdError {
    PcdError::Header {
        line,
        message: message.into(),
    }
}

fn parse_header(bytes: &[u8]) -> Result<Header, PcdError> {
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut types: Option<Vec<FieldType>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let mut width = None;
    let mut height = None;
    let mut points = None;
    let mut pos = 0;
    let mut line_no = 0;
    loop {
        if pos >= bytes.len() {
            return Err(header_err(0, "the header ends before a DATA line"));
        }
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |e| pos + e);
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        line_no += 1;
        let text = std::str::from_utf8(raw).map_err(|_| header_err(line_no, "not UTF-8 text"))?;
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let mut words = text.split_whitespace();
        let key = words.next().unwrap_or_default().to_ascii_uppercase();
        let rest: Vec<&str> = words.collect();
        let parse_usizes = |what: &str| -> Result<Vec<usize>, PcdError> {
            rest.iter()
                .map(|w| {
                    w.parse::<usize>().map_err(|_| {
                        header_err(line_no, format!("{what} value {w:?} is not a count"))
                    })
                })
                .collect()
        };
        let one = |what: &str| -> Result<usize, PcdError> {
            match parse_usizes(what)?.as_slice() {
                [v] => Ok(*v),
                _ => Err(header_err(line_no, format!("{what} takes one value"))),
            }
        };
        match key.as_str() {
            "VERSION" => {}
            "FIELDS" | "COLUMNS" => names = Some(rest.iter().map(|s| s.to_string()).collect()),
            "SIZE" => sizes = Some(parse_usizes("SIZE")?),
            "COUNT" => counts = Some(parse_usizes("COUNT")?),
            "TYPE" => {
                let t = rest
                    .iter()
                    .map(|w| match *w {
                        "F" | "f" => Ok(FieldType::Float),
                        "U" | "u" => Ok(FieldType::Unsigned),
                        "I" | "i" => Ok(FieldType::Signed),
                        other => Err(header_err(
                            line_no,
                            format!("TYPE {other:?} is not F, U or I"),
                        )),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                types = Some(t);
            }
            "WIDTH" => width = Some(one("WIDTH")?),
            "HEIGHT" => height = Some(one("HEIGHT")?),
            "POINTS" => points = Some(one("POINTS")?),
            "VIEWPOINT" => {
                if rest.len() != 7 || rest.iter().any(|w| w.parse::<f64>().is_err()) {
                    return Err(header_err(line_no, "VIEWPOINT takes 7 numbers"));
                }
            }
            "DATA" => {
                let data = match rest.as_slice() {
                    [d] if d.eq_ignore_ascii_case("ascii") => Data::Ascii,
                    [d] if d.eq_ignore_ascii_case("binary") => Data::Binary,
                    [d] if d.eq_ignore_ascii_case("binary_compressed") => Data::Compressed,
                    _ => {
                        return Err(header_err(
                            line_no,
                            format!(
                                "DATA {:?} is not ascii, binary or binary_compressed",
                                rest.join(" ")
                            ),
                        ));
                    }
                };
                let names =
                    names.ok_or_else(|| header_err(line_no, "no FIELDS line before DATA"))?;
                let sizes = sizes.ok_or_else(|| header_err(line_no, "no SIZE line before DATA"))?;
                let types = types.ok_or_else(|| header_err(line_no, "no TYPE line before DATA"))?;
                let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
                if sizes.len() != names.len()
                    || types.len() != names.len()
                    || counts.len() != names.len()
                {
                    return Err(header_err(
                        line_no,
                        format!(
                            "FIELDS has {} entries but SIZE {}, TYPE {}, COUNT {}",
                            names.len(),
                            sizes.len(),
                            types.len(),
                            counts.len()
                        ),
                    ));
                }
                let width =
                    width.ok_or_else(|| header_err(line_no, "no WIDTH line before DATA"))?;
                let height = height.unwrap_or(1);
                let wh = width
                    .checked_mul(height)
                    .ok_or_else(|| header_err(line_no, "WIDTH x HEIGHT overflows"))?;
                let points = points.unwrap_or(wh);
                if points != wh {
                    return Err(header_err(
                        line_no,
                        format!("POINTS {points} is not WIDTH x HEIGHT = {wh}"),
                    ));
                }
                let mut fields = Vec::with_capacity(names.len());
                let mut offset = 0usize;
                for (((name, size), kind), count) in
                    names.into_iter().zip(sizes).zip(types).zip(counts)
                {
                    let ok = match kind {
                        FieldType::Float => size == 4 || size == 8,
                        _ => matches!(size, 1 | 2 | 4 | 8),
                    };
                    if !ok || count == 0 {
                        return Err(header_err(
                            line_no,
                            format!(
                                "field {name:?}: TYPE {kind:?} with SIZE {size} and COUNT {count} is not supported"
                            ),
                        ));
                    }
                    fields.push(Field {
                        name,
                        kind,
                        size,
                        count,
                        offset,
                        index: fields.len(),
                    });
                    offset = size
                        .checked_mul(count)
                        .and_then(|b| offset.checked_add(b))
                        .ok_or_else(|| header_err(line_no, "record size overflows"))?;
                }
                let mut axes = [0; 3];
                for (slot, axis) in axes.iter_mut().zip(["x", "y", "z"]) {
                    match fields.iter().find(|f| f.name == axis) {
                        None => return Err(header_err(line_no, format!("no field {axis:?}"))),
                        Some(f) if f.count != 1 => {
                            return Err(header_err(
                                line_no,
                                format!("field {axis:?} has COUNT {}", f.count),
                            ));
                        }
                        Some(f) => *slot = f.index,
                    }
                }
                if offset.checked_mul(points).is_none() {
                    return Err(header_err(line_no, "data size overflows"));
                }
                if points > MAX_POINTS {
                    return Err(header_err(
                        line_no,
                        format!("{points} points, more than the {MAX_POINTS} a file may hold here"),
                    ));
                }
                return Ok(Header {
                    fields,
                    axes,
                    width,
                    height,
                    points,
                    data,
                    data_start: pos,
                });
            }
            other => return Err(header_err(line_no, format!("unknown header key {other:?}"))),
        }
    }
}

fn element(kind: FieldType, bytes: &[u8]) -> f64 {
    // `bytes` has the field's SIZE, checked in the header.
    let mut b8 = [0u8; 8];
    b8[..bytes.len()].copy_from_slice(bytes);
    match (kind, bytes.len()) {
        (FieldType::Float, 4) => f64::from(f32::from_le_bytes([b8[0], b8[1], b8[2], b8[3]])),
        (FieldType::Float, _) => f64::from_le_bytes(b8),
        (FieldType::Unsigned, _) => u64::from_le_bytes(b8) as f64,
        (FieldType::Signed, n) => {
            // Sign-extend from n bytes.
            let shift = 64 - 8 * n as u32;
            ((i64::from_le_bytes(b8) << shift) >> shift) as f64
        }
    }
}

/// Most points a file may declare: 200 M (2.4 GB of xyz, minutes of a 1280-point profiler at
/// its full rate). A header past it is refused before anything is allocated.
pub const MAX_POINTS: usize = 200_000_000;

/// The most LZF can expand: a 3-byte back-reference copies at most 264 bytes.
const LZF_MAX_RATIO: usize = 88;

fn decompress_block(h: &Header, data: &[u8]) -> Result<Vec<u8>, PcdError> {
    let word = |at: usize| -> Result<usize, PcdError> {
        let b = data.get(at..at + 4).ok_or(PcdError::Truncated {
            expected: 8,
            got: data.len(),
        })?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let compressed = word(0)?;
    let uncompressed = word(4)?;
    let need = h.record_size() * h.points;
    if uncompressed != need {
        return Err(header_err(
            0,
            format!("binary_compressed block holds {uncompressed} bytes, the header needs {need}"),
        ));
    }
    let body = data.get(8..8 + compressed).ok_or(PcdError::Truncated {
        expected: 8 + compressed,
        got: data.len(),
    })?;
    // Refused before the output is allocated: a small block declaring gigabytes.
    if need > compressed.saturating_mul(LZF_MAX_RATIO).saturating_add(16) {
        return Err(header_err(
            0,
            format!(
                "binary_compressed block of {compressed} bytes cannot hold the {need} bytes declared (LZF expands at most {LZF_MAX_RATIO}x)"
            ),
        ));
    }
    if need == 0 {
        return Ok(Vec::new());
    }
    Ok(lzf::decompress(body, need)?)
}

fn decode_ascii(h: &Header, data: &[u8]) -> Result<PcdFile, PcdError> {
    let text = std::str::from_utf8(data).map_err(|e| PcdError::Ascii {
        point: 0,
        message: format!("data is not UTF-8 text (byte {})", e.valid_up_to()),
    })?;
    // Each value takes at least two bytes ("0 "): the data's length bounds what is reserved,
    // whatever the header declares.
    let per_point: usize = h.fields.iter().map(|f| f.count).sum();
    let mut out = Assembler::new(h, h.points.min(data.len() / (2 * per_point) + 1));
    // Each line is stored as the binary record it stands for, then taken as one.
    let mut record = vec![0u8; h.record_size()];
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    for point in 0..h.points {
        let line = lines.next().ok_or(PcdError::Truncated {
            expected: h.points,
            got: point,
        })?;
        let mut words = line.split_whitespace();
        let mut n = 0;
        for f in &h.fields {
            for c in 0..f.count {
                let w = words.next().ok_or_else(|| PcdError::Ascii {
                    point,
                    message: format!("{n} values, {per_point} expected"),
                })?;
                let at = f.offset + c * f.size;
                ascii_element(f, w, &mut record[at..at + f.size]).ok_or_else(|| {
                    PcdError::Ascii {
                        point,
                        message: format!(
                            "{w:?} is not a number of field {:?} ({:?} {})",
                            f.name, f.kind, f.size
                        ),
                    }
                })?;
                n += 1;
            }
        }
        if words.next().is_some() {
            return Err(PcdError::Ascii {
                point,
                message: format!("more than {per_point} values"),
            });
        }
        out.push(|f| &record[f.offset..f.offset + f.size * f.count]);
    }
    out.finish()
}

/// Writes the text `w` of one element of field `f` into `out` (`f.size` bytes) as the binary
/// form stores it; `None` if it is not such a number. Floats are rounded once, to their own
/// size; integers may be written as integral floats (`3.0`) but must fit the field.
fn ascii_element(f: &Field, w: &str, out: &mut [u8]) -> Option<()> {
    match (f.kind, f.size) {
        (FieldType::Float, 4) => out.copy_from_slice(&w.parse::<f32>().ok()?.to_le_bytes()),
        (FieldType::Float, _) => out.copy_from_slice(&w.parse::<f64>().ok()?.to_le_bytes()),
        (FieldType::Unsigned, n) => {
            let v = w.parse::<u64>().ok().or_else(|| {
                let v = w.parse::<f64>().ok()?;
                (v.fract() == 0.0 && (0.0..18_446_744_073_709_551_616.0).contains(&v))
                    .then_some(v as u64)
            })?;
            if n < 8 && v >> (8 * n) != 0 {
                return None;
            }
            out.copy_from_slice(&v.to_le_bytes()[..n]);
        }
        (FieldType::Signed, n) => {
            let v = w.parse::<i64>().ok().or_else(|| {
                let v = w.parse::<f64>().ok()?;
                (v.fract() == 0.0
                    && (-9_223_372_036_854_775_808.0..9_223_372_036_854_775_808.0).contains(&v))
                .then_some(v as i64)
            })?;
            let bits = 8 * n as u32;
            if n < 8 && (v < -(1i64 << (bits - 1)) || v >= 1i64 << (bits - 1)) {
                return None;
            }
            out.copy_from_slice(&v.to_le_bytes()[..n]);
        }
    }
    Some(())
}

/// Builds the [`PcdFile`] point by point from each field's stored bytes.
struct Assembler<'h> {
    h: &'h Header,
    /// x, y, z.
    axes: [&'h Field; 3],
    points: Vec<Point3<f32>>,
    /// The other fields, with what is kept of them.
    extra: Vec<(&'h Field, ExtraField)>,
    skipped: usize,
    row_starts: Vec<usize>,
    /// Points seen, kept or not.
    seen: usize,
}

impl<'h> Assembler<'h> {
    /// Room for `capacity` points (a bound the caller has checked against the data).
    fn new(h: &'h Header, capacity: usize) -> Self {
        let extra = h
            .fields
            .iter()
            .filter(|f| !matches!(f.name.as_str(), "x" | "y" | "z"))
            .map(|f| {
                let field = ExtraField {
                    name: f.name.clone(),
                    kind: f.kind,
                    size: f.size,
                    count: f.count,
                    data: Vec::with_capacity(capacity * f.size * f.count),
                };
                (f, field)
            })
            .collect();
        Assembler {
            h,
            axes: h.axes.map(|i| &h.fields[i]),
            points: Vec::with_capacity(capacity),
            extra,
            skipped: 0,
            row_starts: Vec::new(),
            seen: 0,
        }
    }

    /// One point; `bytes(f)` is field `f`'s `size * count` bytes for it.
    fn push<'b>(&mut self, bytes: impl Fn(&Field) -> &'b [u8]) {
        if self.h.height > 1 && self.seen.is_multiple_of(self.h.width.max(1)) {
            self.row_starts.push(self.points.len());
        }
        self.seen += 1;
        let [x, y, z] = self.axes.map(|f| element(f.kind, bytes(f)) as f32);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            self.skipped += 1;
            return;
        }
        self.points.push(Point3::new(x, y, z));
        for (f, kept) in &mut self.extra {
            kept.data.extend_from_slice(bytes(f));
        }
    }

    fn finish(self) -> Result<PcdFile, PcdError> {
        let len = self.points.len();
        let rows = if self.h.height > 1 {
            // Starts are non-decreasing and within the kept points by construction.
            Some(Profiles::new(self.row_starts, len).map_err(|e| header_err(0, e.to_string()))?)
        } else {
            None
        };
        Ok(PcdFile {
            cloud: PointCloud::new(self.points),
            width: self.h.width,
            height: self.h.height,
            skipped_non_finite: self.skipped,
            extra: self.extra.into_iter().map(|(_, f)| f).collect(),
            rows,
        })
    }
}

/// Writes `cloud` as a PCD v0.7 file with fields `x y z` (F32).
pub fn write(path: &Path, cloud: &PointCloud, encoding: Encoding) -> Result<(), PcdError> {
    let mut w = BufWriter::new(std::fs::File::create(path)?);
    write_to(&mut w, cloud, encoding)?;
    w.flush()?;
    Ok(())
}

/// Writes `cloud` as PCD v0.7 to any writer.
pub fn write_to<W: Write>(
    w: &mut W,
    cloud: &PointCloud,
    encoding: Encoding,
) -> Result<(), PcdError> {
    let n = cloud.len();
    let data = match encoding {
        Encoding::Ascii => "ascii",
        Encoding::Binary => "binary",
    };
    write!(
        w,
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )?;
    match encoding {
        Encoding::Ascii => {
            for p in &cloud.points {
                writeln!(w, "{} {} {}", p.x, p.y, p.z)?;
            }
        }
        Encoding::Binary => {
            let mut buf = Vec::with_capacity(12 * n.min(1 << 16));
            for chunk in cloud.points.chunks(1 << 16) {
                buf.clear();
                for p in chunk {
                    buf.extend_from_slice(&p.x.to_le_bytes());
                    buf.extend_from_slice(&p.y.to_le_bytes());
                    buf.extend_from_slice(&p.z.to_le_bytes());
                }
                w.write_all(&buf)?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        PointCloud::new(vec![
            Point3::new(0.1, -2.5, 3.0e-7),
            Point3::new(1.0e6, 0.0, -0.0),
            Point3::new(-12.345_678, 7.0, 0.04),
        ])
    }

    fn bytes_of(cloud: &PointCloud, e: Encoding) -> Vec<u8> {
        let mut v = Vec::new();
        write_to(&mut v, cloud, e).expect("write to memory");
        v
    }

    #[test]
    fn ascii_and_binary_round_trip_exactly() {
        for e in [Encoding::Ascii, Encoding::Binary] {
            let back = parse(&bytes_of(&sample(), e)).expect("read back");
            assert_eq!(back.cloud, sample(), "{e:?}");
            assert_eq!(
                (back.width, back.height, back.skipped_non_finite),
                (3, 1, 0)
            );
            assert!(back.extra.is_empty() && back.rows.is_none());
        }
    }

    #[test]
    fn empty_cloud_round_trips() {
        for e in [Encoding::Ascii, Encoding::Binary] {
            let back = parse(&bytes_of(&PointCloud::default(), e)).expect("read back");
            assert!(back.cloud.is_empty());
        }
    }

    #[test]
    fn extra_fields_in_any_order_and_types_are_kept() {
        // z first, an 8-byte float x, a COUNT 2 signed field, unsigned 1-byte and 2-byte.
        let mut f = b"VERSION .7\nFIELDS z x tag y label ring\nSIZE 4 8 2 4 1 2\nTYPE F F I F U U\nCOUNT 1 1 2 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n".to_vec();
        for (z, x, t, y, l, r) in [
            (3.0f32, 1.0f64, [-2i16, 7], 2.0f32, 200u8, 65535u16),
            (6.0, 4.0, [5, -300], 5.0, 1, 0),
        ] {
            f.extend_from_slice(&z.to_le_bytes());
            f.extend_from_slice(&x.to_le_bytes());
            f.extend_from_slice(&t[0].to_le_bytes());
            f.extend_from_slice(&t[1].to_le_bytes());
            f.extend_from_slice(&y.to_le_bytes());
            f.push(l);
            f.extend_from_slice(&r.to_le_bytes());
        }
        let file = parse(&f).expect("valid file");
        assert_eq!(
            file.cloud.points,
            vec![Point3::new(1.0, 2.0, 3.0), Point3::new(4.0, 5.0, 6.0)]
        );
        let names: Vec<&str> = file.extra.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["tag", "label", "ring"]);
        assert_eq!(
            file.extra[0].values().collect::<Vec<_>>(),
            [-2.0, 7.0, 5.0, -300.0]
        );
        assert_eq!(file.extra[1].values().collect::<Vec<_>>(), [200.0, 1.0]);
        assert_eq!(file.extra[2].values().collect::<Vec<_>>(), [65535.0, 0.0]);
        assert_eq!(file.extra[0].value(1, 1), Some(-300.0));
        assert_eq!(file.extra[0].value(2, 0), None);
    }

    #[test]
    fn organised_ascii_skips_nan_points_and_keeps_rows() {
        let f = b"# organised\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA ascii\n\
0 0 0 1\nnan nan nan 2\n2 0 0 3\nnan 0 0 4\nNaN NaN NaN 5\n2 1 0 6\n";
        let file = parse(f).expect("valid file");
        assert_eq!(file.skipped_non_finite, 3);
        assert_eq!(file.cloud.len(), 3);
        assert_eq!(file.extra[0].values().collect::<Vec<_>>(), [1.0, 3.0, 6.0]);
        let rows = file.rows.expect("organised");
        assert_eq!(rows.starts(), &[0, 2]);
        assert_eq!(rows.points(), 3);
    }

    #[test]
    fn malformed_headers_are_errors_naming_the_problem() {
        let cases: [(&[u8], &str); 8] = [
            (b"VERSION 0.7\nFIELDS x y z\n", "before a DATA"),
            (
                b"FIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nDATA ascii\n",
                "no field \"z\"",
            ),
            (
                b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n",
                "SIZE 2",
            ),
            (
                b"FIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nWIDTH 1\nDATA ascii\n",
                "SIZE 3",
            ),
            (
                b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nWIDTH 1\nDATA ascii\n",
                "TYPE \"Q\"",
            ),
            (
                b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nPOINTS 3\nDATA ascii\n",
                "POINTS 3",
            ),
            (
                b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH x\nDATA ascii\n",
                "WIDTH value",
            ),
            (
                b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA zip\n",
                "DATA \"zip\"",
            ),
        ];
        for (bytes, needle) in cases {
            let msg = parse(bytes).expect_err("malformed").to_string();
            assert!(msg.contains(needle), "{msg:?} should mention {needle:?}");
        }
    }

    #[test]
    fn short_data_is_an_error() {
        let mut b = bytes_of(&sample(), Encoding::Binary);
        b.truncate(b.len() - 1);
        assert!(matches!(parse(&b), Err(PcdError::Truncated { .. })));
        let a = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nDATA ascii\n1 2 3\n";
        assert!(matches!(
            parse(a),
            Err(PcdError::Truncated {
                expected: 2,
                got: 1
            })
        ));
        let a = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2\n";
        assert!(matches!(parse(a), Err(PcdError::Ascii { point: 0, .. })));
        let a = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2 q\n";
        assert!(matches!(parse(a), Err(PcdError::Ascii { point: 0, .. })));
    }

    #[test]
    fn every_truncation_of_a_valid_file_is_an_error_not_a_panic() {
        let many = PointCloud::new(
            (0..40)
                .map(|i| Point3::new(i as f32 * 0.5, 1.0, -2.0))
                .collect(),
        );
        for e in [Encoding::Ascii, Encoding::Binary] {
            let full = bytes_of(&many, e);
            for cut in 0..full.len() {
                let r = parse(&full[..cut]);
                // An ascii cut at a line end, or inside the last number, may still parse:
                // then it must not invent points.
                if let Ok(f) = r {
                    assert!(
                        e == Encoding::Ascii && f.cloud.len() == many.len(),
                        "cut {cut} of {e:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn binary_compressed_is_decoded_field_major() {
        // Two points, fields x y z, stored uncompressed as literal LZF runs.
        let mut raw = Vec::new();
        for v in [1.0f32, 4.0, 2.0, 5.0, 3.0, 6.0] {
            raw.extend_from_slice(&v.to_le_bytes());
        }
        let mut lzf = Vec::new();
        for chunk in raw.chunks(32) {
            lzf.push((chunk.len() - 1) as u8);
            lzf.extend_from_slice(chunk);
        }
        let mut f = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary_compressed\n".to_vec();
        f.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
        f.extend_from_slice(&(raw.len() as u32).to_le_bytes());
        f.extend_from_slice(&lzf);
        let file = parse(&f).expect("valid file");
        assert_eq!(
            file.cloud.points,
            vec![Point3::new(1.0, 2.0, 3.0), Point3::new(4.0, 5.0, 6.0)]
        );
        // Announcing the wrong uncompressed size, or cutting the block, is an error.
        let mut bad = f.clone();
        let at = bad.len() - lzf.len() - 4;
        bad[at] = 23;
        assert!(parse(&bad).is_err());
        for cut in 0..lzf.len() + 8 {
            assert!(
                parse(&f[..f.len() - lzf.len() - 8 + cut]).is_err(),
                "cut {cut}"
            );
        }
    }

    #[test]
    fn a_header_declaring_more_than_the_data_is_an_error_before_any_allocation() {
        let ascii = |width: &str, count: &str, ty: &str| {
            format!(
                "VERSION .7\nFIELDS x y z i\nSIZE 4 4 4 1\nTYPE F F F {ty}\nCOUNT 1 1 1 {count}\nWIDTH {width}\nHEIGHT 1\nPOINTS {width}\nDATA ascii\n1 2 3 4\n"
            )
        };
        // 4e9 points (96 GB of values), a COUNT of 4e9, 2^61 points of U1: clear errors.
        for text in [
            ascii("4000000000", "1", "U"),
            ascii("1", "4000000000", "U"),
            ascii("2305843009213693952", "1", "U"),
        ] {
            assert!(parse(text.as_bytes()).is_err(), "{text}");
        }
        // A binary_compressed block of 100 bytes declaring 400 MB.
        let mut file = b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 33333333\nHEIGHT 1\nPOINTS 33333333\nDATA binary_compressed\n".to_vec();
        file.extend_from_slice(&100u32.to_le_bytes());
        file.extend_from_slice(&(33_333_333u32 * 12).to_le_bytes());
        file.extend_from_slice(&[0u8; 100]);
        let e = parse(&file).expect_err("refused").to_string();
        assert!(e.contains("cannot hold"), "{e}");
    }
}
