//! The capture summary appended to `DATASET/capture.json`: per node its clock offset, round
//! trip, temperature and free disk; per frame the spread of the trigger instants across the
//! cameras (each node's reported firing instant taken to the coordinator's clock with its
//! measured offset) and every file's SHA-256.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::wire::Settings;

/// Median, 95th percentile and maximum of a list, ms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Stats {
    /// Number of values.
    pub count: usize,
    /// Median.
    pub median: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Of `values` (zeros when empty).
    pub fn of(values: &[f64]) -> Stats {
        if values.is_empty() {
            return Stats::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        let median =
            if v.len() % 2 == 1 { v[v.len() / 2] } else { 0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2]) };
        Stats { count: v.len(), median, p95: rank(0.95), max: v[v.len() - 1] }
    }
}

/// One node as measured at the start of the capture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeReport {
    /// Camera.
    pub camera: String,
    /// `host:port`.
    pub address: String,
    /// Backend of the node.
    pub backend: String,
    /// Trigger of the node.
    pub trigger: String,
    /// Node clock minus coordinator clock before the burst, ms.
    pub clock_offset_ms: f64,
    /// The same after the burst, ms.
    pub clock_offset_after_ms: f64,
    /// Round trip of the exchange the offset comes from, ms (offset error ≤ half of it).
    pub round_trip_ms: f64,
    /// SoC temperature, °C (null: no thermal zone).
    pub temperature_c: Option<f64>,
    /// Free disk of the node's store, bytes.
    pub free_disk_bytes: Option<u64>,
}

/// One file of a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileReport {
    /// File name in the camera folder.
    pub file: String,
    /// SHA-256, hex, as the node computed it when it stored the frame (the stored file was
    /// checked against it).
    pub sha256: String,
    /// Size, bytes.
    pub bytes: u64,
}

/// One frame of the burst.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameReport {
    /// Frame name.
    pub frame: String,
    /// In the dataset now.
    pub stored: bool,
    /// Scheduled instant, coordinator clock, s since the epoch.
    pub scheduled_unix_s: f64,
    /// Cameras that did not take this frame (their node was down at its instant): the frame
    /// is lost; empty when every camera took it.
    pub missed_by: Vec<String>,
    /// Latest minus earliest firing instant across the cameras, coordinator clock, ms.
    pub trigger_spread_ms: f64,
    /// Per camera: firing instant minus scheduled instant, as the node reports it, ms.
    pub late_ms: BTreeMap<String, f64>,
    /// Per camera: the file.
    pub files: BTreeMap<String, FileReport>,
}

/// A frame of the burst that some camera did not take.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LostFrame {
    /// Frame name.
    pub frame: String,
    /// The cameras that missed it.
    pub missed_by: Vec<String>,
}

/// Bytes moved.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TransferReport {
    /// Files received and verified.
    pub files: usize,
    /// Their bytes.
    pub bytes: u64,
    /// Files completed with `Range` after a broken transfer.
    pub resumed: usize,
    /// Failed attempts that were retried.
    pub retries: usize,
    /// Wall time of the downloads, s.
    pub seconds: f64,
}

/// One `gsis capture`, as appended to `capture.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaptureRecord {
    /// Version of gsis.
    pub gsis_version: String,
    /// Start, s since the epoch (coordinator clock).
    pub started_unix_s: f64,
    /// `frames` or `reference`.
    pub kind: String,
    /// Frames in the burst.
    pub frames_requested: usize,
    /// Frames of the burst now in the dataset.
    pub frames_stored: usize,
    /// Burst rate, Hz.
    pub rate_hz: f64,
    /// Lead of the schedule, ms.
    pub lead_ms: u64,
    /// Camera settings.
    pub settings: Settings,
    /// The nodes.
    pub nodes: Vec<NodeReport>,
    /// Spread of the trigger instants across cameras, over the frames, ms.
    pub trigger_spread_ms: Stats,
    /// Firing instant minus scheduled instant, coordinator clock, over all files, ms.
    pub trigger_late_ms: Stats,
    /// Per frame.
    pub frames: Vec<FrameReport>,
    /// Frames of the burst lost because a camera missed them, and which.
    pub frames_lost: Vec<LostFrame>,
    /// Frames of earlier captures collected now.
    pub recovered: Vec<String>,
    /// The downloads.
    pub transfer: TransferReport,
    /// Things to know.
    pub warnings: Vec<String>,
    /// Wall time, s.
    pub seconds: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_a_known_list() {
        let s = Stats::of(&[5.0, 1.0, 3.0, 2.0, 4.0]);
        assert_eq!((s.count, s.median, s.p95, s.max), (5, 3.0, 5.0, 5.0));
        let s = Stats::of(&(1..=100).map(f64::from).collect::<Vec<_>>());
        assert_eq!((s.median, s.p95, s.max), (50.5, 95.0, 100.0));
        assert_eq!(Stats::of(&[]), Stats::default());
    }
}
