//! The body of a node's replies: bytes in memory sent in pieces, optionally paced to a
//! bandwidth limit (a node on a shared Wi-Fi hotspot should not starve the others).

use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use bytes::Bytes;
use hyper::body::{Body, Frame, SizeHint};

/// Size of the pieces a reply is sent in, bytes.
pub const CHUNK_BYTES: usize = 64 * 1024;

/// A reply body.
#[derive(Debug)]
pub struct Reply {
    data: Bytes,
    pos: usize,
    rate_bytes_s: Option<u64>,
    pause: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl Reply {
    /// The whole of `data`, at most `rate_bytes_s` bytes per second if given.
    pub fn new(data: impl Into<Bytes>, rate_bytes_s: Option<u64>) -> Reply {
        Reply { data: data.into(), pos: 0, rate_bytes_s: rate_bytes_s.filter(|r| *r > 0), pause: None }
    }

    /// An empty body.
    pub fn empty() -> Reply {
        Reply::new(Bytes::new(), None)
    }
}

impl Body for Reply {
    type Data = Bytes;
    type Error = Infallible;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Infallible>>> {
        let this = &mut *self;
        if let Some(p) = this.pause.as_mut() {
            if p.as_mut().poll(cx).is_pending() {
                return Poll::Pending;
            }
            this.pause = None;
        }
        if this.pos >= this.data.len() {
            return Poll::Ready(None);
        }
        let end = (this.pos + CHUNK_BYTES).min(this.data.len());
        let piece = this.data.slice(this.pos..end);
        this.pos = end;
        if let Some(rate) = this.rate_bytes_s {
            let secs = piece.len() as f64 / rate as f64;
            this.pause = Some(Box::pin(tokio::time::sleep(Duration::from_secs_f64(secs))));
        }
        Poll::Ready(Some(Ok(Frame::data(piece))))
    }

    fn is_end_stream(&self) -> bool {
        self.pos >= self.data.len()
    }

    fn size_hint(&self) -> SizeHint {
        SizeHint::with_exact((self.data.len() - self.pos) as u64)
    }
}

/// Parses `Range: bytes=START-` or `bytes=START-END` (one range; END inclusive) against a
/// file of `len` bytes; `None` if unsatisfiable or not understood.
pub fn parse_range(value: &str, len: u64) -> Option<(u64, u64)> {
    let spec = value.trim().strip_prefix("bytes=")?;
    let (a, b) = spec.split_once('-')?;
    let start: u64 = a.trim().parse().ok()?;
    let end: u64 = if b.trim().is_empty() { len.saturating_sub(1) } else { b.trim().parse().ok()? };
    if start >= len || end < start {
        return None;
    }
    Some((start, end.min(len - 1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges() {
        assert_eq!(parse_range("bytes=0-", 10), Some((0, 9)));
        assert_eq!(parse_range("bytes=4-", 10), Some((4, 9)));
        assert_eq!(parse_range("bytes=2-5", 10), Some((2, 5)));
        assert_eq!(parse_range("bytes=2-50", 10), Some((2, 9)));
        assert!(parse_range("bytes=10-", 10).is_none());
        assert!(parse_range("bytes=5-2", 10).is_none());
        assert!(parse_range("items=0-", 10).is_none());
        assert!(parse_range("bytes=-5", 10).is_none());
    }
}
