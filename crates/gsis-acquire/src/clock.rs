//! Clock offset of a node measured from one request/response exchange, as NTP does
//! (RFC 5905 section 8): offset θ = ((t1 − t0) + (t2 − t3))/2, round trip δ = (t3 − t0) − (t2 − t1),
//! keeping the exchange of smallest δ, whose offset error is at most δ/2.

use std::time::{SystemTime, UNIX_EPOCH};

/// Wall-clock time, ns since the Unix epoch.
pub fn now_unix_ns() -> i64 {
    match SystemTime::now().duration_since(UNIX_EPOCH) {
        Ok(d) => d.as_nanos() as i64,
        Err(e) => -(e.duration().as_nanos() as i64),
    }
}

/// One exchange: t0 request sent and t3 reply received on the coordinator's clock, t1 request
/// received and t2 reply sent on the node's clock, all ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    /// Coordinator, request sent.
    pub t0_ns: i64,
    /// Node, request received.
    pub t1_ns: i64,
    /// Node, reply sent.
    pub t2_ns: i64,
    /// Coordinator, reply received.
    pub t3_ns: i64,
}

impl Exchange {
    /// Node clock minus coordinator clock, ns (exact when both legs take equally long).
    pub fn offset_ns(&self) -> i64 {
        ((self.t1_ns - self.t0_ns) + (self.t2_ns - self.t3_ns)) / 2
    }

    /// Time on the wire both ways, ns (the node's processing time removed).
    pub fn round_trip_ns(&self) -> i64 {
        (self.t3_ns - self.t0_ns) - (self.t2_ns - self.t1_ns)
    }
}

/// The exchange with the smallest round trip (its offset is the most certain).
pub fn best(exchanges: &[Exchange]) -> Option<Exchange> {
    exchanges.iter().copied().min_by_key(|e| e.round_trip_ns())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_and_round_trip_of_symmetric_and_asymmetric_paths() {
        // Node clock 1 s ahead, 2 ms each way, 0.5 ms processing.
        let e = Exchange { t0_ns: 0, t1_ns: 1_002_000_000, t2_ns: 1_002_500_000, t3_ns: 4_500_000 };
        assert_eq!(e.offset_ns(), 1_000_000_000);
        assert_eq!(e.round_trip_ns(), 4_000_000);
        // 3 ms out, 2 ms back: the offset is wrong by (3 − 2)/2 ms, within δ/2.
        let a = Exchange { t0_ns: 0, t1_ns: 1_003_000_000, t2_ns: 1_003_000_000, t3_ns: 5_000_000 };
        assert_eq!(a.offset_ns() - 1_000_000_000, 500_000);
        assert!((a.offset_ns() - 1_000_000_000).abs() <= a.round_trip_ns() / 2);
        assert_eq!(best(&[a, e]).unwrap(), e);
        assert!(best(&[]).is_none());
    }
}
