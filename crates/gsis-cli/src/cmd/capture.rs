//! `gsis capture DATASET --frame NAME`: triggers every camera node of the rig at once and
//! stores the frame in each camera's folder, or nothing if one camera fails.

use std::path::PathBuf;

use gsis::acquire::{capture_frame, CaptureOptions};
use gsis::io::rig::load_rig;

/// Arguments of `gsis capture`.
#[derive(clap::Args)]
pub struct Args {
    /// The dataset folder; its rig.toml gives each camera's node (`address = "host:port"`).
    dataset: PathBuf,
    /// Name of the frame to capture (file stem, e.g. frame_0001, or reference).
    #[arg(long)]
    frame: String,
    /// Delay between the trigger and the common exposure instant, ms.
    #[arg(long, default_value_t = 300)]
    lead_ms: u64,
    /// Time allowed for each node to deliver, s.
    #[arg(long, default_value_t = 20.0)]
    timeout_s: f64,
    /// Replace a frame of the same name already stored.
    #[arg(long)]
    overwrite: bool,
}

/// Captures one frame from every node.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(a.timeout_s > 0.0 && a.timeout_s < 3600.0, "--timeout-s {} is out of range", a.timeout_s);
    let loaded = load_rig(&a.dataset.join("rig.toml"))?;
    for w in &loaded.warnings {
        eprintln!("gsis: warning: {w}");
    }
    let opts = CaptureOptions {
        lead_ms: a.lead_ms,
        transfer_timeout_ms: (a.timeout_s * 1000.0) as u64,
        overwrite: a.overwrite,
        ..Default::default()
    };
    for cam in &loaded.rig.cameras {
        std::fs::create_dir_all(a.dataset.join(&cam.name))?;
    }
    let got = capture_frame(&loaded.rig, &a.dataset, &a.frame, &opts)?;
    for d in &got {
        println!("{}: {}×{} px, {} bytes in {:.2} s", d.camera, d.size.0, d.size.1, d.bytes, d.seconds);
    }
    Ok(())
}
