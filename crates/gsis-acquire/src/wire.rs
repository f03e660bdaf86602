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
