//! `gsis capture --rig rig.toml --out DATASET`: triggers every camera node of the rig at one
//! instant (bursts at a rate), pulls every file with verification and resume, and writes the
//! dataset layout of docs/dataset.md section 3, a frame only when every camera's copy is there.

use std::path::PathBuf;

use gsis_acquire::wire::{Format, Settings};
use gsis_acquire::{CaptureOptions, Key};

use super::progress::Reporter;

/// Arguments of `gsis capture`.
#[derive(clap::Args)]
pub struct Args {
    /// The rig file; every `[[camera]]` needs `address = "host:port"` of its node.
    #[arg(long)]
    rig: PathBuf,
    /// The dataset folder (created; rig.toml is copied in; repeated captures add frames).
    #[arg(long)]
    out: PathBuf,
    /// The rig's key file (default: rig.key beside the rig file).
    #[arg(long)]
    key: Option<PathBuf>,
    /// Capture background frames (reference*) instead of flow frames.
    #[arg(long)]
    reference: bool,
    /// Frames in the burst (0: only collect frames the nodes still hold).
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// Burst rate, Hz.
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// From the schedule's sending to the first exposure, ms.
    #[arg(long, default_value_t = 500)]
    lead_ms: u64,
    /// Exposure time, µs (default: automatic).
    #[arg(long)]
    exposure_us: Option<u32>,
    /// Analogue gain (default: automatic).
    #[arg(long)]
    gain: Option<f64>,
    /// Sensor binning, 1 or 2.
    #[arg(long, default_value_t = 1)]
    binning: u32,
    /// Image format: png or jpg.
    #[arg(long, default_value = "png")]
    format: String,
    /// How long a node may stay unreachable during the downloads, s.
    #[arg(long, default_value_t = 60.0)]
    retry_s: f64,
    /// Time allowed to connect and per read, s.
    #[arg(long, default_value_t = 10.0)]
    timeout_s: f64,
    /// From the global `-q/--quiet`.
    #[arg(skip)]
    pub quiet: bool,
}

/// Captures and prints the summary's main figures.
pub fn run(a: Args) -> anyhow::Result<()> {
    let format = match a.format.as_str() {
        "png" => Format::Png,
        "jpg" | "jpeg" => Format::Jpg,
        f => anyhow::bail!("--format {f}: png or jpg"),
    };
    let key_path = a.key.clone().unwrap_or_else(|| a.rig.with_file_name("rig.key"));
    let key = Key::load(&key_path)?;
    let opts = CaptureOptions {
        frames: a.frames,
        rate_hz: a.rate,
        reference: a.reference,
        lead_ms: a.lead_ms,
        settings: Settings { exposure_us: a.exposure_us, gain: a.gain, binning: a.binning, format },
        retry_s: a.retry_s,
        timeout_s: a.timeout_s,
        ..Default::default()
    };
    let progress = Reporter::new(a.quiet);
    let r = gsis_acquire::capture_blocking(&a.rig, &key, &a.out, &opts, &progress)?;
    println!(
        "stored {} of {} frame(s) from {} cameras in {} ({} files, {:.1} MB, {} resumed, {} retries) in {:.2} s",
        r.frames_stored,
        r.frames_requested,
        r.nodes.len(),
        a.out.display(),
        r.transfer.files,
        r.transfer.bytes as f64 * 1e-6,
        r.transfer.resumed,
        r.transfer.retries,
        r.seconds
    );
    if !r.frames_lost.is_empty() {
        let mut by_cam: std::collections::BTreeMap<&str, usize> = Default::default();
        for l in &r.frames_lost {
            for c in &l.missed_by {
                *by_cam.entry(c).or_default() += 1;
            }
        }
        let who: Vec<String> = by_cam.iter().map(|(c, n)| format!("{c} missed {n}")).collect();
        println!(
            "lost {} frame(s) that not every camera took ({}); listed in capture.json",
            r.frames_lost.len(),
            who.join(", ")
        );
    }
    if !r.recovered.is_empty() {
        println!("collected {} frame(s) left by an earlier capture", r.recovered.len());
    }
    println!(
        "trigger spread across cameras: median {:.3} ms, max {:.3} ms; clock offsets {}",
        r.trigger_spread_ms.median,
        r.trigger_spread_ms.max,
        r.nodes
            .iter()
            .map(|n| format!("{} {:+.2} ms", n.camera, n.clock_offset_ms))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
