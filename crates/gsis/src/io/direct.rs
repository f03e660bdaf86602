//! Large output files written past the page cache.
//!
//! A run writes about 30 MB per frame (six cameras' `displacement.npy` and `line_integral.npy`,
//! the volume twice). Through the page cache every new file needs fresh kernel pages, and a
//! 100-frame stream leaves 3 GB of cached output that the machine never reads back. On the
//! virtual machines this project is measured on, taking a fresh page costs far more than
//! copying it: a buffered write of a new 2.4 MB file ran at about 100 MB/s of system time,
//! about 0.13 CPU-s per frame (`bench/pipeline/REALTIME.md`). With `O_DIRECT` the
//! device reads the bytes straight from our buffer (1.2 GB/s, about 15 ms of system time
//! per 72 MB). Where the filesystem refuses `O_DIRECT` (tmpfs, some network filesystems) or
//! its alignment, the file is written the ordinary way.

use std::io::Write;
use std::path::Path;

/// Alignment of `O_DIRECT` buffers, lengths and offsets: 4 KiB satisfies every block device.
const BLOCK: usize = 4096;

/// Files smaller than this go through the page cache as usual (headers, summaries, pictures).
const DIRECT_MIN_BYTES: usize = 1 << 20;

/// Writes `len` bytes, produced by `fill` into a zeroed slice of that length, to a new file at
/// `path` (created or truncated).
pub(crate) fn write_filled(path: &Path, len: usize, fill: impl FnOnce(&mut [u8])) -> std::io::Result<()> {
    if len < DIRECT_MIN_BYTES {
        let mut bytes = vec![0u8; len];
        fill(&mut bytes);
        return std::fs::write(path, &bytes);
    }
    // One allocation, the aligned window inside it: no unsafe code, one copy of the data.
    let padded = len.div_ceil(BLOCK) * BLOCK;
    let mut storage = vec![0u8; padded + BLOCK];
    let start = storage.as_ptr().align_offset(BLOCK).min(BLOCK);
    let window = &mut storage[start..start + padded];
    fill(&mut window[..len]);
    if write_direct(path, window, len).is_ok() {
        return Ok(());
    }
    std::fs::write(path, &window[..len])
}

/// `O_DIRECT` write of the whole aligned `window`, then the file cut back to `len`.
#[cfg(target_os = "linux")]
fn write_direct(path: &Path, window: &[u8], len: usize) -> std::io::Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .custom_flags(libc::O_DIRECT)
        .open(path)?;
    file.write_all(window)?;
    file.set_len(len as u64)
}

#[cfg(not(target_os = "linux"))]
fn write_direct(_path: &Path, _window: &[u8], _len: usize) -> std::io::Result<()> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "no O_DIRECT"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sizes around the direct threshold and the block size round-trip exactly, on the
    /// filesystem of the temporary folder and on tmpfs where the machine has one (where
    /// `O_DIRECT` may be refused and the fallback must write the same bytes).
    #[test]
    fn every_length_round_trips() {
        let mut dirs = vec![tempfile::tempdir().unwrap()];
        if Path::new("/dev/shm").is_dir() {
            if let Ok(d) = tempfile::tempdir_in("/dev/shm") {
                dirs.push(d);
            }
        }
        for dir in &dirs {
            for len in [
                0,
                1,
                4095,
                DIRECT_MIN_BYTES - 1,
                DIRECT_MIN_BYTES,
                DIRECT_MIN_BYTES + 1,
                3 * BLOCK * 100 + 7,
            ] {
                let path = dir.path().join(format!("f{len}"));
                let expected: Vec<u8> = (0..len).map(|i| (i * 7 + i / 251) as u8).collect();
                write_filled(&path, len, |b| b.copy_from_slice(&expected)).unwrap();
                assert_eq!(std::fs::read(&path).unwrap(), expected, "length {len} in {:?}", dir.path());
                // Rewriting a shorter file truncates the longer one.
                write_filled(&path, len / 2, |b| b.copy_from_slice(&expected[..len / 2])).unwrap();
                assert_eq!(std::fs::read(&path).unwrap().len(), len / 2);
            }
        }
    }

    #[test]
    fn a_missing_folder_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("absent").join("f.npy");
        assert!(write_filled(&path, DIRECT_MIN_BYTES * 2, |_| {}).is_err());
        assert!(write_filled(&path, 10, |_| {}).is_err());
    }
}
