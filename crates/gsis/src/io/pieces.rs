//! A file described as the runs of bytes it is made of, so that a large output (a volume's
//! `.npy` and `.vti`, 45 and 90 MB over every column) is written in blocks straight from the
//! arrays, never first built whole in memory (see `io/direct.rs`).

/// One run of a file's bytes.
#[derive(Debug, Clone, Copy)]
pub enum Piece<'a> {
    /// These bytes as they are.
    Bytes(&'a [u8]),
    /// `f32` values as little-endian bytes, each plus `add` first when there is one (an
    /// offset of `None` keeps every bit, −0 included).
    F32 {
        /// The values, in file order.
        values: &'a [f32],
        /// Added to each value before it is written.
        add: Option<f32>,
    },
}

impl Piece<'_> {
    /// Bytes this piece adds to the file.
    pub fn len(&self) -> usize {
        match self {
            Piece::Bytes(b) => b.len(),
            Piece::F32 { values, .. } => 4 * values.len(),
        }
    }

    /// Whether the piece adds no bytes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Writes this piece's bytes `[start, start + out.len())` into `out`.
    fn fill(&self, start: usize, out: &mut [u8]) {
        match *self {
            Piece::Bytes(b) => out.copy_from_slice(&b[start..start + out.len()]),
            Piece::F32 { values, add } => match add {
                None => fill_f32(values, start, out, |x| x),
                Some(a) => fill_f32(values, start, out, |x| a + x),
            },
        }
    }
}

/// Little-endian bytes `[start, start + out.len())` of `f(values[i])`; a range that starts or
/// ends inside a value takes that value's bytes in part.
#[inline]
fn fill_f32(values: &[f32], start: usize, out: &mut [u8], f: impl Fn(f32) -> f32) {
    let (mut pos, mut o) = (start, 0);
    // A leading partial value.
    if pos % 4 != 0 {
        let bytes = f(values[pos / 4]).to_le_bytes();
        let n = (4 - pos % 4).min(out.len());
        out[..n].copy_from_slice(&bytes[pos % 4..pos % 4 + n]);
        (pos, o) = (pos + n, n);
    }
    let whole = (out.len() - o) / 4;
    let first = pos / 4;
    for (dst, &v) in out[o..o + 4 * whole].chunks_exact_mut(4).zip(&values[first..first + whole]) {
        dst.copy_from_slice(&f(v).to_le_bytes());
    }
    o += 4 * whole;
    // A trailing partial value.
    if o < out.len() {
        let bytes = f(values[first + whole]).to_le_bytes();
        let n = out.len() - o;
        out[o..].copy_from_slice(&bytes[..n]);
    }
}

/// Total bytes of `pieces`.
pub(crate) fn total_len(pieces: &[Piece]) -> usize {
    pieces.iter().map(Piece::len).sum()
}

/// Writes the file bytes `[offset, offset + out.len())` of `pieces` into `out` (which must
/// lie within the file).
pub(crate) fn fill_range(pieces: &[Piece], offset: usize, out: &mut [u8]) {
    let (mut piece_start, mut done) = (0usize, 0usize);
    for p in pieces {
        let piece_end = piece_start + p.len();
        let at = offset + done;
        if done < out.len() && at < piece_end {
            let n = (piece_end - at).min(out.len() - done);
            p.fill(at - piece_start, &mut out[done..done + n]);
            done += n;
        }
        piece_start = piece_end;
    }
    debug_assert_eq!(done, out.len(), "the range lies within the file");
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The whole file, value by value: the reference the block fills are held to.
    fn whole(pieces: &[Piece]) -> Vec<u8> {
        let mut out = Vec::new();
        for p in pieces {
            match *p {
                Piece::Bytes(b) => out.extend_from_slice(b),
                Piece::F32 { values, add } => {
                    for &v in values {
                        out.extend_from_slice(&add.map_or(v, |a| a + v).to_le_bytes());
                    }
                }
            }
        }
        out
    }

    proptest! {
        /// Any cut of the file into consecutive ranges fills the same bytes as the whole,
        /// whatever the pieces' lengths (headers of odd length put values across the cuts).
        #[test]
        fn ranges_fill_the_bytes_of_the_whole(
            head in proptest::collection::vec(any::<u8>(), 0..9),
            a in proptest::collection::vec(-1e3f32..1e3, 0..40),
            mid in proptest::collection::vec(any::<u8>(), 0..7),
            b in proptest::collection::vec(-1e3f32..1e3, 0..40),
            add in -2.0f32..2.0,
            cuts in proptest::collection::vec(1usize..23, 1..40),
        ) {
            let mut b = b;
            if let Some(x) = b.first_mut() { *x = -0.0; }
            let pieces = [
                Piece::Bytes(&head),
                Piece::F32 { values: &a, add: Some(add) },
                Piece::Bytes(&mid),
                Piece::F32 { values: &b, add: None },
            ];
            let expected = whole(&pieces);
            prop_assert_eq!(total_len(&pieces), expected.len());
            let mut got = vec![0xAAu8; expected.len()];
            let (mut at, mut k) = (0, 0);
            while at < got.len() {
                let n = cuts[k % cuts.len()].min(got.len() - at);
                fill_range(&pieces, at, &mut got[at..at + n]);
                at += n;
                k += 1;
            }
            prop_assert_eq!(got, expected);
        }
    }

    #[test]
    fn negative_zero_is_kept_without_an_offset() {
        let v = [-0.0f32];
        let mut out = [0u8; 4];
        fill_range(&[Piece::F32 { values: &v, add: None }], 0, &mut out);
        assert_eq!(out, (-0.0f32).to_le_bytes());
        fill_range(&[Piece::F32 { values: &v, add: Some(0.0) }], 0, &mut out);
        assert_eq!(out, 0.0f32.to_le_bytes());
    }
}
