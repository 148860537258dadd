//! Reading NumPy `.npy` arrays and `.npz` archives (plain or deflate-compressed zip).
//!
//! Enough of the format for body models: little- or big-endian `f4`, `f8`, `i4`, `i8`, `u4`,
//! `u8`, `u1`, `b1`, C or Fortran order. Every value is returned as `f64`, in C order.

use std::io::Read as _;
use std::path::Path;

/// A numeric array from a `.npy` file, values converted to `f64`, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values in C order.
    pub data: Vec<f64>,
}

/// What can go wrong reading an npz.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    /// The file could not be opened or read.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// An array is missing.
    #[error("{path}: missing key '{key}'")]
    MissingKey {
        /// The file.
        path: String,
        /// The key.
        key: String,
    },
    /// An array could not be parsed.
    #[error("{path}: key '{key}': {reason}")]
    BadArray {
        /// The file.
        path: String,
        /// The key.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// An open `.npz` archive.
pub struct Npz {
    path: String,
    zip: zip::ZipArchive<std::io::BufReader<std::fs::File>>,
}

impl Npz {
    /// Opens an archive.
    pub fn open(path: &Path) -> Result<Self, NpzError> {
        let p = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|e| NpzError::Io {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        let zip =
            zip::ZipArchive::new(std::io::BufReader::new(file)).map_err(|e| NpzError::Io {
                path: p.clone(),
                reason: format!("not an npz (zip) archive: {e}"),
            })?;
        Ok(Self { path: p, zip })
    }

    /// The keys (array names) in the archive, sorted.
    pub fn keys(&self) -> Vec<String> {
        let mut k: Vec<String> = self
            .zip
            .file_names()
            .filter_map(|n| n.ok().map(|n| n.trim_end_matches(".npy").to_owned()))
            .collect();
        k.sort();
        k
    }

    /// True when the archive has the key.
    pub fn has(&self, key: &str) -> bool {
        self.zip.index_for_name(&format!("{key}.npy")).is_some()
    }

    /// Reads one array.
    pub fn array(&mut self, key: &str) -> Result<NpyArray, NpzError> {
        let mut entry =
            self.zip
                .by_name(&format!("{key}.npy"))
                .map_err(|_| NpzError::MissingKey {
                    path: self.path.clone(),
                    key: key.to_owned(),
                })?;
        let mut bytes = Vec::with_capacity(entry.size().min(1 << 30) as usize);
        entry
            .read_to_end(&mut bytes)
            .map_err(|e| NpzError::BadArray {
                path: self.path.clone(),
                key: key.to_owned(),
                reason: e.to_string(),
            })?;
        parse_npy(&bytes).map_err(|reason| NpzError::BadArray {
            path: self.path.clone(),
            key: key.to_owned(),
            reason,
        })
    }
}

/// Parses the bytes of one `.npy` file.
pub fn parse_npy(bytes: &[u8]) -> Result<NpyArray, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not an .npy array (bad magic)".into());
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated header".into());
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start + header_len)
        .ok_or("truncated header")?;
    let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
    let descr = dict_value(header, "descr").ok_or("header has no 'descr'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let fortran = dict_value(header, "fortran_order")
        .ok_or("header has no 'fortran_order'")?
        .starts_with("True");
    let shape_text = dict_value(header, "shape").ok_or("header has no 'shape'")?;
    let shape: Vec<usize> = shape_text
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("bad shape '{shape_text}'"))
        })
        .collect::<Result<_, _>>()?;
    let count = shape
        .iter()
        .try_fold(1usize, |n, d| n.checked_mul(*d))
        .ok_or_else(|| format!("shape '{shape_text}' overflows"))?;
    let body = &bytes[start + header_len..];
    let (big, kind) = match descr.as_bytes().first() {
        Some(b'<') | Some(b'|') | Some(b'=') => (false, &descr[1..]),
        Some(b'>') => (true, &descr[1..]),
        _ => (false, descr),
    };
    let size = match kind {
        "f4" | "i4" | "u4" => 4,
        "f8" | "i8" | "u8" => 8,
        "u1" | "b1" | "i1" => 1,
        "f2" | "i2" | "u2" => 2,
        other => return Err(format!("unsupported dtype '{other}' (numeric arrays only)")),
    };
    if count.checked_mul(size).is_none_or(|n| body.len() < n) {
        return Err(format!(
            "data is truncated: {} bytes for {count} values of {size} bytes",
            body.len()
        ));
    }
    let mut data = Vec::with_capacity(count);
    for chunk in body[..count * size].chunks_exact(size) {
        let mut b = [0u8; 8];
        b[..size].copy_from_slice(chunk);
        if big {
            b[..size].reverse();
        }
        let v = match kind {
            "f4" => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            "f8" => f64::from_le_bytes(b),
            "i4" => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            "u4" => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            "i8" => i64::from_le_bytes(b) as f64,
            "u8" => u64::from_le_bytes(b) as f64,
            "i2" => i16::from_le_bytes([b[0], b[1]]) as f64,
            "u2" => u16::from_le_bytes([b[0], b[1]]) as f64,
            "i1" => b[0] as i8 as f64,
            _ => b[0] as f64,
        };
        data.push(v);
    }
    if fortran && shape.len() > 1 {
        data = fortran_to_c(&data, &shape);
    }
    Ok(NpyArray { shape, data })
}

fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pos = header.find(&format!("'{key}'"))?;
    let rest = header[pos + key.len() + 2..]
        .trim_start()
        .strip_prefix(':')?
        .trim_start();
    if rest.starts_with('(') {
        let end = rest.find(')')?;
        Some(&rest[..=end])
    } else {
        let end = rest.find([',', '}']).unwrap_or(rest.len());
        Some(rest[..end].trim())
    }
}

fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = shape.len();
    let mut out = vec![0.0; data.len()];
    let mut idx = vec![0usize; n];
    for (c_pos, slot) in out.iter_mut().enumerate() {
        let mut rem = c_pos;
        for d in (0..n).rev() {
            idx[d] = rem % shape[d];
            rem /= shape[d];
        }
        let mut f_pos = 0;
        for d in (0..n).rev() {
            f_pos = f_pos * shape[d] + idx[d];
        }
        *slot = data[f_pos];
    }
    out
}

/// Writes a little-endian `f8` `.npy` array (for tests and tools).
pub fn npy_bytes_f64(shape: &[usize], data: &[f64]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape_text}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes an `.npz` archive of `f8` arrays (for tests and tools); the file appears only when
/// complete.
pub fn write_npz_f64(path: &Path, arrays: &[(&str, Vec<usize>, Vec<f64>)]) -> std::io::Result<()> {
    crate::util::write_atomically(path, |w| {
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        for (key, shape, data) in arrays {
            zip.start_file(format!("{key}.npy"), opts)
                .map_err(std::io::Error::other)?;
            std::io::Write::write_all(&mut zip, &npy_bytes_f64(shape, data))?;
        }
        let bytes = zip.finish().map_err(std::io::Error::other)?.into_inner();
        std::io::Write::write_all(w, &bytes)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_fortran_order() {
        let bytes = npy_bytes_f64(&[2, 3], &[1., 2., 3., 4., 5., 6.]);
        let a = parse_npy(&bytes).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, vec![1., 2., 3., 4., 5., 6.]);
        let f = fortran_to_c(&[1., 4., 2., 5., 3., 6.], &[2, 3]);
        assert_eq!(f, vec![1., 2., 3., 4., 5., 6.]);
    }

    #[test]
    fn truncated_data_is_an_error() {
        let mut bytes = npy_bytes_f64(&[4], &[1., 2., 3., 4.]);
        bytes.truncate(bytes.len() - 3);
        assert!(parse_npy(&bytes).unwrap_err().contains("truncated"));
    }
}
