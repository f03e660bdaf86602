//! Large output files written past the page cache, in blocks.
//!
//! A run writes about 30 MB per frame (six cameras' `displacement.npy` and `line_integral.npy`,
//! the volume twice), 160 MB with the volume over every column. Through the page cache every
//! new file needs fresh kernel pages, and a 100-frame stream leaves 3 GB of cached output that
//! the machine never reads back. Where taking a fresh kernel page costs far more than copying
//! it (virtual machines), a buffered write of a new 2.4 MB file runs at about 100 MB/s of
//! system time, about 0.13 CPU-s per frame (BENCHMARKS.md, end to end).
//! With `O_DIRECT` the device reads the bytes straight from our buffer (1.2-2.5 GB/s, about
//! 15 ms of system time per 72 MB). Where the filesystem refuses `O_DIRECT` (tmpfs, some
//! network filesystems) or its alignment, the file is written the ordinary way.
//!
//! A file larger than one block is not built whole first: its bytes are filled block by block
//! from the arrays ([`Piece`]s) into two reused aligned buffers, one filled while a thread of
//! the call writes the other. A 90 MB `.vti` then needs 8 MB of buffers instead of 90 MB of
//! fresh pages (a page fault each 4 KiB), and its filling overlaps the device's transfer.

use std::io::Write;
use std::path::Path;
use std::sync::mpsc;

use super::pieces::{fill_range, total_len, Piece};

/// Alignment of `O_DIRECT` buffers, lengths and offsets: 4 KiB satisfies every block device.
const BLOCK: usize = 4096;

/// Files smaller than this go through the page cache as usual (headers, summaries, pictures).
const DIRECT_MIN_BYTES: usize = 1 << 20;

/// Bytes per write of a large file (a multiple of [`BLOCK`]).
const CHUNK_BYTES: usize = 4 << 20;

/// Writes the bytes of `pieces` to a new file at `path` (created or truncated).
pub(crate) fn write_pieces(path: &Path, pieces: &[Piece]) -> std::io::Result<()> {
    let len = total_len(pieces);
    if len < DIRECT_MIN_BYTES {
        let mut bytes = vec![0u8; len];
        fill_range(pieces, 0, &mut bytes);
        return std::fs::write(path, &bytes);
    }
    if write_direct(path, pieces, len).is_ok() {
        return Ok(());
    }
    write_buffered(path, pieces, len)
}

/// A zeroed buffer of `len` bytes starting at a [`BLOCK`] boundary (one allocation, the
/// aligned window inside it: no unsafe code).
struct Aligned {
    storage: Vec<u8>,
    start: usize,
    len: usize,
}

impl Aligned {
    fn new(len: usize) -> Self {
        let storage = vec![0u8; len + BLOCK];
        let start = storage.as_ptr().align_offset(BLOCK).min(BLOCK);
        Aligned { storage, start, len }
    }

    fn bytes(&mut self) -> &mut [u8] {
        &mut self.storage[self.start..self.start + self.len]
    }
}

/// `O_DIRECT` write of the file in whole blocks (the last padded with zeros), then the file
/// cut back to `len`. One block: filled and written here; more: filled here into one buffer
/// while a scoped thread writes the other.
#[cfg(target_os = "linux")]
fn write_direct(path: &Path, pieces: &[Piece], len: usize) -> std::io::Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .custom_flags(libc::O_DIRECT)
        .open(path)?;
    let padded = len.div_ceil(BLOCK) * BLOCK;
    if padded <= CHUNK_BYTES {
        let mut buf = Aligned::new(padded);
        fill_range(pieces, 0, &mut buf.bytes()[..len]);
        file.write_all(buf.bytes())?;
        return file.set_len(len as u64);
    }
    let file = std::thread::scope(|scope| {
        // Filled buffers go to the writer in file order; written ones come back.
        let (to_disk, filled) = mpsc::sync_channel::<(Aligned, usize)>(1);
        let (give_back, written) = mpsc::channel::<Aligned>();
        let writer = scope.spawn(move || -> std::io::Result<std::fs::File> {
            for (mut buf, n) in filled {
                let r = file.write_all(&buf.bytes()[..n]);
                let _ = give_back.send(buf);
                r?;
            }
            Ok(file)
        });
        let mut spare = vec![Aligned::new(CHUNK_BYTES), Aligned::new(CHUNK_BYTES)];
        let mut offset = 0;
        while offset < len {
            // A failed writer drops its ends of the channels: stop filling, report its error.
            let Some(mut buf) = spare.pop().or_else(|| written.recv().ok()) else { break };
            let n = (len - offset).min(CHUNK_BYTES);
            let out = buf.bytes();
            fill_range(pieces, offset, &mut out[..n]);
            let n_padded = n.div_ceil(BLOCK) * BLOCK;
            out[n..n_padded].fill(0);
            if to_disk.send((buf, n_padded)).is_err() {
                break;
            }
            offset += n;
        }
        drop(to_disk);
        writer.join().unwrap_or_else(|_| Err(std::io::Error::other("the writing thread panicked")))
    })?;
    file.set_len(len as u64)
}

#[cfg(not(target_os = "linux"))]
fn write_direct(_path: &Path, _pieces: &[Piece], _len: usize) -> std::io::Result<()> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "no O_DIRECT"))
}

/// The ordinary write, block by block through one buffer (the file created or truncated).
fn write_buffered(path: &Path, pieces: &[Piece], len: usize) -> std::io::Result<()> {
    let mut file = std::fs::File::create(path)?;
    let mut buf = vec![0u8; len.min(CHUNK_BYTES)];
    let mut offset = 0;
    while offset < len {
        let n = (len - offset).min(CHUNK_BYTES);
        fill_range(pieces, offset, &mut buf[..n]);
        file.write_all(&buf[..n])?;
        offset += n;
    }
    file.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The temporary folder's filesystem and tmpfs where the machine has one (where `O_DIRECT`
    /// may be refused and the fallback must write the same bytes).
    fn folders() -> Vec<tempfile::TempDir> {
        let mut dirs = vec![tempfile::tempdir().unwrap()];
        if Path::new("/dev/shm").is_dir() {
            if let Ok(d) = tempfile::tempdir_in("/dev/shm") {
                dirs.push(d);
            }
        }
        dirs
    }

    /// Sizes around the direct threshold, the block and the chunk size round-trip exactly.
    #[test]
    fn every_length_round_trips() {
        for dir in &folders() {
            for len in [
                0,
                1,
                4095,
                DIRECT_MIN_BYTES - 1,
                DIRECT_MIN_BYTES,
                DIRECT_MIN_BYTES + 1,
                3 * BLOCK * 100 + 7,
                CHUNK_BYTES - 1,
                CHUNK_BYTES,
                CHUNK_BYTES + 1,
                2 * CHUNK_BYTES + BLOCK + 1,
                3 * CHUNK_BYTES + 7,
            ] {
                let path = dir.path().join(format!("f{len}"));
                let expected: Vec<u8> = (0..len).map(|i| (i * 7 + i / 251) as u8).collect();
                write_pieces(&path, &[Piece::Bytes(&expected)]).unwrap();
                assert!(std::fs::read(&path).unwrap() == expected, "length {len} in {:?}", dir.path());
                // Rewriting a shorter file truncates the longer one.
                write_pieces(&path, &[Piece::Bytes(&expected[..len / 2])]).unwrap();
                assert_eq!(std::fs::read(&path).unwrap().len(), len / 2);
            }
        }
    }

    /// Values that straddle the chunks' seams (an odd header before them) come out whole: the
    /// file is the header and then each value's little-endian bytes.
    #[test]
    fn values_across_chunk_seams_round_trip() {
        let head = b"odd header \n";
        let values: Vec<f32> = (0..(5 * CHUNK_BYTES / 8)).map(|i| i as f32 * 0.37 - 9.0).collect();
        for dir in &folders() {
            let path = dir.path().join("v.bin");
            write_pieces(&path, &[Piece::Bytes(head), Piece::F32 { values: &values, add: Some(1.5) }])
                .unwrap();
            let bytes = std::fs::read(&path).unwrap();
            assert_eq!(bytes.len(), head.len() + 4 * values.len());
            assert_eq!(&bytes[..head.len()], head);
            let ok = bytes[head.len()..]
                .chunks_exact(4)
                .zip(&values)
                .all(|(b, &v)| f32::from_le_bytes(b.try_into().unwrap()) == 1.5 + v);
            assert!(ok, "values differ in {:?}", dir.path());
        }
    }

    #[test]
    fn a_missing_folder_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("absent").join("f.npy");
        let big = vec![0u8; 3 * CHUNK_BYTES];
        assert!(write_pieces(&path, &[Piece::Bytes(&big)]).is_err());
        assert!(write_pieces(&path, &[Piece::Bytes(&big[..10])]).is_err());
    }
}
