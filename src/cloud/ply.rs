//! PLY point clouds in and out.
//!
//! Reads ASCII and binary (little- and big-endian) PLY files with a `vertex` element holding
//! `x`, `y`, `z` (any numeric type) and optional `red`, `green`, `blue` (8-bit or float in 0..1).
//! Other properties and elements (faces, normals) are read past. Points with non-finite
//! coordinates are dropped and counted, never passed on.
//!
//! Writes binary little-endian PLY with float positions and 8-bit colours, atomically.
//!
//! Every error names the file and what is wrong with it.

use std::io::{BufRead, Read, Write as _};
use std::path::{Path, PathBuf};

use super::PointCloud;

/// What can go wrong reading or writing a PLY file.
#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    /// The file could not be opened, read or written.
    #[error("PLY file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not a PLY file or its header is malformed.
    #[error("PLY file {path}: bad header: {reason}")]
    Header {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The body ends or breaks before the header's vertex count is read.
    #[error("PLY file {path}: {reason}")]
    Body {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// What the reader found beyond the points themselves.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PlyReport {
    /// Vertices the header announced.
    pub vertices_in_file: usize,
    /// Vertices dropped because a coordinate was NaN or infinite.
    pub non_finite_dropped: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    fn decode(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big_endian {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match self {
            Self::I8 => b[0] as i8 as f64,
            Self::U8 => b[0] as f64,
            Self::I16 => get!(i16, 2),
            Self::U16 => get!(u16, 2),
            Self::I32 => get!(i32, 4),
            Self::U32 => get!(u32, 4),
            Self::F32 => get!(f32, 4),
            Self::F64 => get!(f64, 8),
        }
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar { name: String, ty: Scalar },
    List { count: Scalar, item: Scalar },
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

struct Header {
    format: Format,
    elements: Vec<Element>,
}

/// Reads a point cloud from a PLY file.
pub fn read_ply(path: &Path) -> Result<(PointCloud, PlyReport), PlyError> {
    let file = std::fs::File::open(path).map_err(|source| PlyError::Io {
        path: path.to_owned(),
        source,
    })?;
    read_ply_from(std::io::BufReader::new(file), path)
}

/// Reads a point cloud from any reader; `path` is only used in error messages.
pub fn read_ply_from(
    mut reader: impl BufRead,
    path: &Path,
) -> Result<(PointCloud, PlyReport), PlyError> {
    let header = parse_header(&mut reader, path)?;
    let body_err = |reason: String| PlyError::Body {
        path: path.to_owned(),
        reason,
    };
    let mut cloud = PointCloud::default();
    let mut report = PlyReport::default();
    let mut ascii_lines = AsciiTokens::default();

    for element in &header.elements {
        let is_vertex = element.name == "vertex";
        let slot = |name: &str| {
            element.properties.iter().position(|p| match p {
                Property::Scalar { name: n, .. } => n == name,
                Property::List { .. } => false,
            })
        };
        let (ix, iy, iz) = (slot("x"), slot("y"), slot("z"));
        let (ir, ig, ib) = (slot("red"), slot("green"), slot("blue"));
        if is_vertex {
            if ix.is_none() || iy.is_none() || iz.is_none() {
                return Err(PlyError::Header {
                    path: path.to_owned(),
                    reason: "the vertex element has no x, y and z properties".into(),
                });
            }
            report.vertices_in_file = element.count;
            cloud.positions_m.reserve(element.count.min(50_000_000));
        }
        if element.properties.is_empty() && element.count > 0 {
            // Rows of nothing: the file would be "read" for as many rows as it declares.
            return Err(PlyError::Header {
                path: path.to_owned(),
                reason: format!(
                    "element '{}' declares {} rows and no properties",
                    element.name, element.count
                ),
            });
        }
        let has_color = is_vertex && ir.is_some() && ig.is_some() && ib.is_some();
        let mut values = vec![0.0_f64; element.properties.len()];
        for row in 0..element.count {
            let read = match header.format {
                Format::Ascii => ascii_lines.read_row(&mut reader, element, &mut values),
                Format::BinaryLe => read_binary_row(&mut reader, element, &mut values, false),
                Format::BinaryBe => read_binary_row(&mut reader, element, &mut values, true),
            };
            if let Err(reason) = read {
                return Err(body_err(format!(
                    "element '{}' ends early or is malformed at row {} of {}: {reason}",
                    element.name, row, element.count
                )));
            }
            if !is_vertex {
                continue;
            }
            let (Some(x), Some(y), Some(z)) = (ix, iy, iz) else {
                continue;
            };
            let p = [values[x] as f32, values[y] as f32, values[z] as f32];
            if !p.iter().all(|v| v.is_finite()) {
                report.non_finite_dropped += 1;
                continue;
            }
            cloud.positions_m.push(p);
            if let (true, Some(r), Some(g), Some(b)) = (has_color, ir, ig, ib) {
                let to_u8 = |i: usize| {
                    let float = matches!(&element.properties[i], Property::Scalar { ty, .. } if ty.is_float());
                    let v = if float { values[i] * 255.0 } else { values[i] };
                    v.round().clamp(0.0, 255.0) as u8
                };
                cloud.colors.push([to_u8(r), to_u8(g), to_u8(b)]);
            }
        }
    }
    if report.vertices_in_file == 0 && !header.elements.iter().any(|e| e.name == "vertex") {
        return Err(PlyError::Header {
            path: path.to_owned(),
            reason: "no vertex element".into(),
        });
    }
    Ok((cloud, report))
}

fn parse_header(reader: &mut impl BufRead, path: &Path) -> Result<Header, PlyError> {
    let bad = |reason: String| PlyError::Header {
        path: path.to_owned(),
        reason,
    };
    let mut line = Vec::new();
    let mut next_line = |reader: &mut dyn BufRead| -> Result<Option<String>, PlyError> {
        line.clear();
        let n = reader
            .take(4096)
            .read_until(b'\n', &mut line)
            .map_err(|source| PlyError::Io {
                path: path.to_owned(),
                source,
            })?;
        if n == 0 {
            return Ok(None);
        }
        let s = std::str::from_utf8(&line)
            .map_err(|_| bad("the header is not text".into()))?
            .trim_end_matches(['\n', '\r'])
            .to_owned();
        Ok(Some(s))
    };
    match next_line(reader)? {
        Some(magic) if magic.trim() == "ply" => {}
        _ => return Err(bad("not a PLY file (it does not start with 'ply')".into())),
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for _ in 0..10_000 {
        let Some(l) = next_line(reader)? else {
            return Err(bad("the header has no 'end_header' line".into()));
        };
        let words: Vec<&str> = l.split_whitespace().collect();
        match words.as_slice() {
            ["end_header"] => {
                let format = format.ok_or_else(|| bad("no 'format' line".into()))?;
                return Ok(Header { format, elements });
            }
            ["format", f, _version] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::BinaryLe,
                    "binary_big_endian" => Format::BinaryBe,
                    other => return Err(bad(format!("unknown format '{other}'"))),
                });
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count
                    .parse()
                    .map_err(|_| bad(format!("element '{name}' has a bad count '{count}'")))?;
                elements.push(Element {
                    name: (*name).to_owned(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", "list", count, item, _name] => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad("a property before any element".into()))?;
                let count = Scalar::parse(count)
                    .ok_or_else(|| bad(format!("unknown list count type '{count}'")))?;
                let item = Scalar::parse(item)
                    .ok_or_else(|| bad(format!("unknown list item type '{item}'")))?;
                el.properties.push(Property::List { count, item });
            }
            ["property", ty, name] => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad("a property before any element".into()))?;
                let ty = Scalar::parse(ty)
                    .ok_or_else(|| bad(format!("property '{name}' has unknown type '{ty}'")))?;
                el.properties.push(Property::Scalar {
                    name: (*name).to_owned(),
                    ty,
                });
            }
            _ => return Err(bad(format!("unexpected header line '{l}'"))),
        }
    }
    Err(bad("the header is too long".into()))
}

fn read_binary_row(
    reader: &mut impl Read,
    element: &Element,
    values: &mut [f64],
    big_endian: bool,
) -> Result<(), String> {
    let mut buf = [0u8; 8];
    for (i, prop) in element.properties.iter().enumerate() {
        match prop {
            Property::Scalar { ty, .. } => {
                let b = &mut buf[..ty.size()];
                reader.read_exact(b).map_err(|e| e.to_string())?;
                values[i] = ty.decode(b, big_endian);
            }
            Property::List { count, item } => {
                let b = &mut buf[..count.size()];
                reader.read_exact(b).map_err(|e| e.to_string())?;
                let n = count.decode(b, big_endian);
                if !(0.0..=1.0e6).contains(&n) {
                    return Err(format!("list length {n} is out of range"));
                }
                let skip = n as u64 * item.size() as u64;
                let copied = std::io::copy(&mut reader.by_ref().take(skip), &mut std::io::sink())
                    .map_err(|e| e.to_string())?;
                if copied != skip {
                    return Err("the file ends inside a list".into());
                }
                values[i] = 0.0;
            }
        }
    }
    Ok(())
}

/// Tokens of an ASCII body, one row at a time.
#[derive(Default)]
struct AsciiTokens {
    line: String,
}

impl AsciiTokens {
    fn read_row(
        &mut self,
        reader: &mut impl BufRead,
        element: &Element,
        values: &mut [f64],
    ) -> Result<(), String> {
        loop {
            self.line.clear();
            let n = reader
                .read_line(&mut self.line)
                .map_err(|e| e.to_string())?;
            if n == 0 {
                return Err("the file ends".into());
            }
            if !self.line.trim().is_empty() {
                break;
            }
        }
        let mut tokens = self.line.split_whitespace();
        for (i, prop) in element.properties.iter().enumerate() {
            let mut next = || -> Result<f64, String> {
                let t = tokens.next().ok_or("too few values on the line")?;
                t.parse::<f64>()
                    .map_err(|_| format!("'{t}' is not a number"))
            };
            match prop {
                Property::Scalar { .. } => values[i] = next()?,
                Property::List { .. } => {
                    let n = next()?;
                    if !(0.0..=1.0e6).contains(&n) {
                        return Err(format!("list length {n} is out of range"));
                    }
                    for _ in 0..n as usize {
                        next()?;
                    }
                    values[i] = 0.0;
                }
            }
        }
        Ok(())
    }
}

/// Writes a point cloud as binary little-endian PLY (float xyz, 8-bit rgb when present).
/// The file appears only when it is complete.
pub fn write_ply(path: &Path, cloud: &PointCloud) -> Result<(), PlyError> {
    let color = cloud.has_colors();
    crate::util::write_atomically(path, |w| {
        writeln!(w, "ply")?;
        writeln!(w, "format binary_little_endian 1.0")?;
        writeln!(w, "comment written by autocbct; room frame, metres")?;
        writeln!(w, "element vertex {}", cloud.len())?;
        writeln!(w, "property float x")?;
        writeln!(w, "property float y")?;
        writeln!(w, "property float z")?;
        if color {
            writeln!(w, "property uchar red")?;
            writeln!(w, "property uchar green")?;
            writeln!(w, "property uchar blue")?;
        }
        writeln!(w, "end_header")?;
        for (i, p) in cloud.positions_m.iter().enumerate() {
            for v in p {
                w.write_all(&v.to_le_bytes())?;
            }
            if color {
                w.write_all(&cloud.colors[i])?;
            }
        }
        Ok(())
    })
    .map_err(|source| PlyError::Io {
        path: path.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        PointCloud {
            positions_m: vec![[0.0, 1.0, 2.0], [-0.5, 0.25, 3.5], [1e-3, -2.0, 0.0]],
            colors: vec![[255, 0, 0], [0, 128, 0], [1, 2, 3]],
        }
    }

    #[test]
    fn binary_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.ply");
        write_ply(&path, &sample()).unwrap();
        let (back, report) = read_ply(&path).unwrap();
        assert_eq!(back, sample());
        assert_eq!(report.vertices_in_file, 3);
    }

    #[test]
    fn ascii_with_faces_and_float_colors_and_nan() {
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nproperty float red\nproperty float green\nproperty float blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 1 0 0\nnan 1 1 0 1 0\n1 2 3 0 0 1\n3 0 1 2\n";
        let (c, r) = read_ply_from(text.as_bytes(), Path::new("a.ply")).unwrap();
        assert_eq!(c.positions_m, vec![[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]);
        assert_eq!(c.colors, vec![[255, 0, 0], [0, 0, 255]]);
        assert_eq!(r.non_finite_dropped, 1);
    }

    #[test]
    fn truncated_binary_names_file_and_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.ply");
        write_ply(&path, &sample()).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let err = read_ply(&path).unwrap_err().to_string();
        assert!(err.contains("t.ply"), "{err}");
        assert!(err.contains("row 2 of 3"), "{err}");
    }

    #[test]
    fn an_element_of_rows_without_properties_is_refused_at_once() {
        let file = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement junk 18446744073709551615\nend_header\n\0\0\0\0\0\0\0\0\0\0\0\0";
        let err = read_ply_from(&file[..], Path::new("junk.ply"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("junk.ply")
                && err.contains("element 'junk'")
                && err.contains("no properties"),
            "{err}"
        );
    }

    #[test]
    fn not_a_ply_is_refused() {
        let err = read_ply_from(&b"solid cube\n"[..], Path::new("cube.stl"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("cube.stl") && err.contains("not a PLY"),
            "{err}"
        );
    }
}
