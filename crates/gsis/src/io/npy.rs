//! `.npy` (NumPy format version 1.0) for little-endian `f32`, C order: the array files of the
//! contract.

use std::path::Path;

use ndarray::{ArrayD, IxDyn};

use crate::error::{Error, Result};
use crate::io::pieces::{fill_range, total_len, Piece};

/// The `.npy` version 1.0 header of a little-endian float32 C-order array of `shape`, padded
/// so that the data starts at a multiple of 64 bytes.
fn npy_header(shape: &[usize]) -> Vec<u8> {
    let dims = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {dims}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is padded to a multiple of 64.
    let pad = 64 - (10 + header.len() + 1) % 64;
    header.extend(std::iter::repeat_n(' ', pad % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

/// The pieces of a `.npy` file: `header`, then `data` little-endian.
fn npy_pieces<'a>(header: &'a [u8], data: &'a [f32]) -> [Piece<'a>; 2] {
    [Piece::Bytes(header), Piece::F32 { values: data, add: None }]
}

/// Serialises `data` with `shape` into `.npy` bytes.
pub fn npy_bytes(shape: &[usize], data: &[f32]) -> Vec<u8> {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    let header = npy_header(shape);
    let pieces = npy_pieces(&header, data);
    let mut out = vec![0u8; total_len(&pieces)];
    fill_range(&pieces, 0, &mut out);
    out
}

/// Writes a float32 array atomically (temporary name, then rename).
pub fn write_npy<D: ndarray::Dimension>(path: &Path, array: &ndarray::Array<f32, D>) -> Result<()> {
    let std = array.as_standard_layout();
    let data = std.as_slice().expect("standard layout");
    let header = npy_header(array.shape());
    crate::io::atomic_write_pieces(path, &npy_pieces(&header, data))
}

/// Reads a float32 (or float64, converted) C-order `.npy` file.
pub fn read_npy(path: &Path) -> Result<ArrayD<f32>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_npy(&bytes).map_err(|reason| Error::Npy { path: path.into(), reason })
}

/// Parses `.npy` bytes (what [`read_npy`] reads); the error says what is wrong.
pub fn parse_npy(bytes: &[u8]) -> std::result::Result<ArrayD<f32>, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not a .npy file (bad magic)".into());
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => {
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes.get(start..start + hlen).ok_or("truncated header")?;
    let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
    let field = |name: &str| -> std::result::Result<&str, String> {
        let i = header.find(&format!("'{name}'")).ok_or(format!("header lacks '{name}'"))?;
        Ok(header[i + name.len() + 2..].trim_start().trim_start_matches(':').trim_start())
    };
    let descr = field("descr")?;
    let width = if descr.starts_with("'<f4'") {
        4
    } else if descr.starts_with("'<f8'") {
        8
    } else {
        return Err(format!(
            "dtype {} is not little-endian float32/float64",
            descr.split(',').next().unwrap_or("")
        ));
    };
    if field("fortran_order")?.starts_with("True") {
        return Err("Fortran-ordered arrays are not supported; save with C order".into());
    }
    let shape_text = field("shape")?;
    if !shape_text.starts_with('(') {
        return Err("malformed shape: not a tuple".into());
    }
    let close = shape_text.find(')').ok_or("malformed shape")?;
    let shape: Vec<usize> = shape_text[1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("malformed shape entry `{s}`")))
        .collect::<std::result::Result<_, _>>()?;
    let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let need = count.and_then(|c| c.checked_mul(width));
    let body = &bytes[start + hlen..];
    let (count, need) = match (count, need) {
        (Some(c), Some(n)) if n <= body.len() => (c, n),
        _ => {
            return Err(format!(
                "truncated: shape {shape:?} needs {} bytes, file holds {}",
                need.map(|n| n.to_string()).unwrap_or_else(|| "more than 2^64".into()),
                body.len()
            ))
        }
    };
    debug_assert!(need <= body.len());
    let data: Vec<f32> = if width == 4 {
        body.chunks_exact(4).take(count).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    } else {
        body.chunks_exact(8)
            .take(count)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32)
            .collect()
    };
    ArrayD::from_shape_vec(IxDyn(&shape), data).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_header_alignment() {
        let a = ndarray::Array3::from_shape_fn((2, 3, 4), |(i, j, k)| (i * 100 + j * 10 + k) as f32 - 0.5);
        let bytes = npy_bytes(a.shape(), a.as_slice().unwrap());
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let b = parse_npy(&bytes).unwrap();
        assert_eq!(b.shape(), &[2, 3, 4]);
        assert_eq!(b.as_slice().unwrap(), a.as_slice().unwrap());
    }

    #[test]
    fn reads_numpy_written_file() {
        // Header exactly as numpy 1.x writes np.zeros((2,), np.float32).
        let mut bytes = b"\x93NUMPY\x01\x00v\x00".to_vec();
        let mut h = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }".to_string();
        while h.len() < 117 {
            h.push(' ');
        }
        h.push('\n');
        bytes.extend_from_slice(h.as_bytes());
        bytes.extend_from_slice(&1.5f32.to_le_bytes());
        bytes.extend_from_slice(&(-2.0f32).to_le_bytes());
        let a = parse_npy(&bytes).unwrap();
        assert_eq!(a.as_slice().unwrap(), &[1.5, -2.0]);
    }

    #[test]
    fn truncated_and_wrong_dtype_are_errors() {
        let bytes = npy_bytes(&[4], &[1.0, 2.0, 3.0, 4.0]);
        assert!(parse_npy(&bytes[..bytes.len() - 1]).unwrap_err().contains("truncated"));
        let bad = String::from_utf8_lossy(&bytes).replace("<f4", "<i4");
        assert!(parse_npy(bad.as_bytes()).is_err());
    }
}
