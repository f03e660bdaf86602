//! The node's HTTP API (JSON bodies), shared by [`crate::node`] and [`crate::client`]:
//!
//! | request | does |
//! | --- | --- |
//! | `GET /v1/status` | [`Status`]: camera, node clock (for the offset), temperature, free disk |
//! | `POST /v1/capture` ([`CaptureRequest`]) | fires at the scheduled instants, stores the frames; [`CaptureReply`] |
//! | `GET /v1/frames` | every frame held, [`FrameMeta`] each |
//! | `GET /v1/frames/<file>` | the file's bytes; `Range: bytes=N-` resumes |
//! | `POST /v1/ack` ([`Ack`]) | the coordinator holds these frames: the node deletes them |
//!
//! Every request is signed ([`crate::auth`]); anything else gets 401 and an empty body.

use serde::{Deserialize, Serialize};

/// Largest JSON request body a node reads, bytes.
pub const MAX_REQUEST_BYTES: usize = 1 << 20;

/// Most frames in one burst.
pub const MAX_BURST_FRAMES: usize = 100_000;
/// Shortest interval between frames, ns (1000 frames a second: beyond any camera of a rig).
pub const MIN_PERIOD_NS: i64 = 1_000_000;
/// Longest a burst may last from its first to its last instant, ns (one hour): also the
/// longest interval between frames, and with [`MAX_START_AHEAD_NS`] the bound on how long a
/// burst holds a node's camera.
pub const MAX_BURST_NS: i64 = 3_600_000_000_000;
/// Latest a burst may start after the request reaches the node, ns (15 minutes: the
/// coordinator's longest lead is 10).
pub const MAX_START_AHEAD_NS: i64 = 900_000_000_000;
/// Earliest a burst may start before the request reaches the node, ns (10 s: a request that
/// travelled longer than its lead fires its first frames at once, late).
pub const MAX_START_BEHIND_NS: i64 = 10_000_000_000;

/// Encoding the camera writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// PNG (lossless; 16-bit where the backend has it).
    #[default]
    Png,
    /// JPEG (lossy: BOS texture suffers; for previews).
    Jpg,
}

impl Format {
    /// File extension.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Jpg => "jpg",
        }
    }
}

/// Camera settings of a capture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// Exposure time, µs (`None`: the camera's automatic exposure).
    pub exposure_us: Option<u32>,
    /// Analogue gain (`None`: automatic).
    pub gain: Option<f64>,
    /// Sensor binning factor, 1 or 2.
    #[serde(default = "one")]
    pub binning: u32,
    /// File format.
    #[serde(default)]
    pub format: Format,
}

fn one() -> u32 {
    1
}

impl Default for Settings {
    fn default() -> Self {
        Settings { exposure_us: None, gain: None, binning: 1, format: Format::Png }
    }
}

impl Settings {
    /// Checks ranges; the error names the setting.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(e) = self.exposure_us {
            if e == 0 || e > 200_000_000 {
                return Err(format!("exposure_us {e} is out of 1..200000000"));
            }
        }
        if let Some(g) = self.gain {
            if !(1.0..=64.0).contains(&g) {
                return Err(format!("gain {g} is out of 1..64"));
            }
        }
        if !(self.binning == 1 || self.binning == 2) {
            return Err(format!("binning {} must be 1 or 2", self.binning));
        }
        Ok(())
    }
}

/// `POST /v1/capture`: fire frame `i` at `first_at_ns + i·period_ns` on the node's clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptureRequest {
    /// Frame names (file stems), in firing order.
    pub frames: Vec<String>,
    /// First instant, ns since the Unix epoch on the node's clock (the coordinator's
    /// schedule plus the node's measured offset).
    pub first_at_ns: i64,
    /// Interval between frames, ns.
    pub period_ns: i64,
    /// Camera settings.
    pub settings: Settings,
}

impl CaptureRequest {
    /// Checks the frame count and the schedule against the node's clock `now_ns`: the start
    /// within [`MAX_START_BEHIND_NS`] before and [`MAX_START_AHEAD_NS`] after now, the
    /// interval at least [`MIN_PERIOD_NS`] (0 allowed for one frame), the whole burst within
    /// [`MAX_BURST_NS`]. All arithmetic is checked: no instant can wrap.
    pub fn check_schedule(&self, now_ns: i64) -> Result<(), String> {
        let n = self.frames.len();
        if n == 0 || n > MAX_BURST_FRAMES {
            return Err(format!("frames: {n} requested; 1..{MAX_BURST_FRAMES} allowed"));
        }
        let behind = now_ns.saturating_sub(MAX_START_BEHIND_NS);
        let ahead = now_ns.saturating_add(MAX_START_AHEAD_NS);
        if self.first_at_ns < behind || self.first_at_ns > ahead {
            let rel_s = (self.first_at_ns as i128 - now_ns as i128) as f64 * 1e-9;
            return Err(format!(
                "first_at_ns: {} is {rel_s:+.3e} s from the node's clock; a burst starts within {} s before \
                 to {} s after the request arrives",
                self.first_at_ns,
                MAX_START_BEHIND_NS / 1_000_000_000,
                MAX_START_AHEAD_NS / 1_000_000_000
            ));
        }
        let one = n == 1 && self.period_ns == 0;
        if !one && !(MIN_PERIOD_NS..=MAX_BURST_NS).contains(&self.period_ns) {
            return Err(format!(
                "period_ns: {} is out of {MIN_PERIOD_NS}..{MAX_BURST_NS} (1000 frames a second to one an hour)",
                self.period_ns
            ));
        }
        let span = (n as i64 - 1).checked_mul(self.period_ns).filter(|s| *s <= MAX_BURST_NS);
        if span.is_none() {
            return Err(format!(
                "period_ns: {n} frames every {} ns last {:.3e} s, over the {} s a burst may last",
                self.period_ns,
                (n as f64 - 1.0) * self.period_ns as f64 * 1e-9,
                MAX_BURST_NS / 1_000_000_000
            ));
        }
        Ok(())
    }

    /// Instant of frame `i`, node clock, ns (within range for a request that passed
    /// [`CaptureRequest::check_schedule`]; saturating otherwise).
    pub fn instant_ns(&self, i: usize) -> i64 {
        (i as i64).saturating_mul(self.period_ns).saturating_add(self.first_at_ns)
    }
}

/// A frame a node holds: its file, checksum and when it fired.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    /// Frame name (file stem).
    pub frame: String,
    /// File name on the node and in the dataset, `<frame>.<ext>`.
    pub file: String,
    /// Size, bytes.
    pub bytes: u64,
    /// SHA-256 of the file, hex.
    pub sha256: String,
    /// Camera name the node serves.
    pub camera: String,
    /// Scheduled instant, node clock, ns since the epoch.
    pub scheduled_ns: i64,
    /// Instant the trigger fired, node clock, ns since the epoch.
    pub fired_ns: i64,
    /// What fired it: `schedule` or `gpio:<pin>`.
    pub trigger: String,
    /// Settings it was taken with.
    pub settings: Settings,
}

/// Reply to `POST /v1/capture`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptureReply {
    /// One per requested frame, in order.
    pub frames: Vec<FrameMeta>,
}

/// Reply to `GET /v1/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Camera name (the rig's `[[camera]] name`).
    pub camera: String,
    /// Backend: `rpicam`, `sim` or `dir`.
    pub backend: String,
    /// Trigger: `schedule` or `gpio:<pin>`.
    pub trigger: String,
    /// Node clock when the request arrived, ns since the epoch (NTP's t1).
    pub received_ns: i64,
    /// Node clock when the reply was made, ns since the epoch (NTP's t2).
    pub sent_ns: i64,
    /// SoC temperature, °C (`None` where the node has no thermal zone).
    pub temperature_c: Option<f64>,
    /// Free space of the node's frame store, bytes (`None` if unknown).
    pub free_disk_bytes: Option<u64>,
    /// Frames held, not yet acknowledged.
    pub stored_frames: usize,
    /// A burst is in progress (a restarted node may be taking the rest of one).
    #[serde(default)]
    pub capturing: bool,
    /// gsis version of the node.
    pub version: String,
}

/// `POST /v1/ack`: frames the coordinator has stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ack {
    /// Frame names.
    pub frames: Vec<String>,
}

/// Reply to `POST /v1/ack`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AckReply {
    /// Frames deleted.
    pub removed: Vec<String>,
    /// Frames the node did not hold.
    pub unknown: Vec<String>,
}

/// A frame name is a safe file stem: letters, digits, `_`, `-`, 1..64 characters, not
/// starting with `.` (no paths, nothing hidden).
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(n: usize, first_at_ns: i64, period_ns: i64) -> CaptureRequest {
        CaptureRequest {
            frames: (1..=n).map(|i| format!("frame_{i:04}")).collect(),
            first_at_ns,
            period_ns,
            settings: Settings::default(),
        }
    }

    #[test]
    fn schedules_outside_the_bounds_are_refused_without_wrapping() {
        let now = 1_800_000_000_000_000_000;
        assert!(req(1, now, 0).check_schedule(now).is_ok());
        assert!(req(30, now + 500_000_000, 200_000_000).check_schedule(now).is_ok());
        assert!(req(1, now - 9_000_000_000, 0).check_schedule(now).is_ok());
        let e = |r: CaptureRequest, now: i64| r.check_schedule(now).unwrap_err();
        assert!(e(req(2, i64::MIN, 1_000_000), now).starts_with("first_at_ns"));
        assert!(e(req(2, i64::MAX, 1_000_000), now).starts_with("first_at_ns"));
        assert!(e(req(1, now - 11_000_000_000, 0), now).starts_with("first_at_ns"));
        assert!(e(req(1, now + 901_000_000_000, 0), now).starts_with("first_at_ns"));
        // Near the ends of the clock's range the window saturates instead of wrapping.
        assert!(e(req(1, i64::MIN, 0), i64::MAX).starts_with("first_at_ns"));
        assert!(e(req(1, i64::MAX, 0), i64::MIN).starts_with("first_at_ns"));
        // 1e-8 Hz, 1 GHz, a negative or zero interval of several frames, 2^63 ns.
        for p in [100_000_000_000_000_000, 1, -1_000_000, 0, i64::MAX, i64::MIN] {
            assert!(e(req(2, now, p), now).starts_with("period_ns"), "{p}");
        }
        // Each interval allowed, the whole burst not: 100 000 frames at 1 Hz is 27.8 h.
        assert!(e(req(100_000, now, 1_000_000_000), now).contains("over the 3600 s"));
        assert!(
            e(req(0, now, 0), now).starts_with("frames")
                && e(req(100_001, now, MIN_PERIOD_NS), now).starts_with("frames")
        );
        assert_eq!(req(3, 10, 7).instant_ns(2), 24);
        assert_eq!(req(3, i64::MAX - 1, 7).instant_ns(2), i64::MAX);
    }
}
