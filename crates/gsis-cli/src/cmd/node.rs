//! `gsis node`: a camera node of the rig (runs on each Raspberry Pi): answers the signed
//! requests of `gsis capture`, fires the camera, keeps the frames until acknowledged.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use gsis_acquire::backend::{dir::Dir, rpicam::Rpicam, sim::Sim, Backend};
use gsis_acquire::trigger::Trigger;
use gsis_acquire::{Key, NodeConfig};

/// Camera backends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendKind {
    /// The Raspberry Pi camera through `rpicam-still`.
    Rpicam,
    /// Frames rendered by the forward model from a scene (demos, tests).
    Sim,
    /// Recorded image files replayed (demos, tests).
    Dir,
}

/// Arguments of `gsis node`.
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on.
    #[arg(long, default_value = "0.0.0.0:7070")]
    listen: String,
    /// The rig's key file (hex, at least 16 bytes; the same file on every node and the
    /// controller). Never logged.
    #[arg(long, required_unless_present = "generate_key")]
    key: Option<PathBuf>,
    /// Write a new random key to this file (owner-readable only) and exit.
    #[arg(long, value_name = "FILE")]
    generate_key: Option<PathBuf>,
    /// Where the frames come from.
    #[arg(long, value_enum, required_unless_present = "generate_key")]
    backend: Option<BackendKind>,
    /// The camera this node is (`[[camera]] name` in rig.toml).
    #[arg(long, required_unless_present = "generate_key")]
    camera: Option<String>,
    /// Folder holding frames until the coordinator has them. Created if absent; an existing
    /// folder must be empty or a store this node wrote (its manifest `.gsis-node-store`
    /// accounts for every file), and apart from --replay: anything else is refused, never
    /// deleted.
    #[arg(long, default_value = "gsis-node-frames")]
    store: PathBuf,
    /// sim: built-in scene name or scene file.
    #[arg(long, default_value = "lab-pipe")]
    scene: String,
    /// sim: distinct flow frames rendered (fresh sensor noise each), replayed cyclically.
    #[arg(long, default_value_t = 4)]
    sim_frames: usize,
    /// dir: folder of images to replay.
    #[arg(long)]
    replay: Option<PathBuf>,
    /// rpicam: the program to run.
    #[arg(long, default_value = "rpicam-still")]
    rpicam_program: PathBuf,
    /// rpicam: extra argument passed before the generated ones (repeat for several).
    #[arg(long, allow_hyphen_values = true)]
    rpicam_arg: Vec<String>,
    /// `schedule` (the coordinator's instant) or `gpio:PIN` (rising edge on the sysfs GPIO line).
    #[arg(long, default_value = "schedule")]
    trigger: String,
    /// Bandwidth limit of file transfers, MB/s.
    #[arg(long)]
    max_send_rate_mb_s: Option<f64>,
    /// Accepted clock difference of a request's timestamp, s (nonces are kept this long).
    #[arg(long, default_value_t = 120.0)]
    window_s: f64,
}

/// Runs the node until killed.
pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(p) = &a.generate_key {
        Key::generate()?.write_new(p)?;
        println!("wrote a new rig key to {} (copy it to every node and the controller)", p.display());
        return Ok(());
    }
    let (Some(key), Some(kind), Some(camera)) = (a.key, a.backend, a.camera) else {
        anyhow::bail!("--key, --backend and --camera are required");
    };
    let key = Key::load(&key)?;
    anyhow::ensure!(
        a.window_s > 0.0 && a.window_s <= 86_400.0,
        "--window-s {} is out of (0, 86400]",
        a.window_s
    );
    let backend: Arc<dyn Backend> = match kind {
        BackendKind::Rpicam => Arc::new(Rpicam { program: a.rpicam_program, extra_args: a.rpicam_arg }),
        BackendKind::Sim => {
            anyhow::ensure!(
                (1..=1000).contains(&a.sim_frames),
                "--sim-frames {} is out of 1..1000",
                a.sim_frames
            );
            let mut scene = match std::path::Path::new(&a.scene) {
                p if p.is_file() => gsis::simulate::Scene::load(p)?.0,
                _ => gsis::simulate::builtin_scene(&a.scene)?,
            };
            scene.frames = a.sim_frames;
            Arc::new(Sim::new(&scene, &camera)?)
        }
        BackendKind::Dir => {
            let d = a.replay.context("--backend dir needs --replay DIR")?;
            Arc::new(Dir::new(&d)?)
        }
    };
    let mut cfg = NodeConfig::new(&camera, a.store, key, backend);
    if super::progress::quiet() {
        // -q: the node's event log (requests served, refused, frames taken) is not printed;
        // an error that stops the node still is.
        cfg.log = Arc::new(|_: &str| {});
    }
    cfg.trigger = Trigger::parse(&a.trigger, std::path::Path::new("/sys/class/gpio"))?;
    cfg.window_ms = (a.window_s * 1000.0) as u64;
    if let Some(r) = a.max_send_rate_mb_s {
        anyhow::ensure!(r > 0.0 && r.is_finite(), "--max-send-rate-mb-s {r} must be positive");
        cfg.send_rate_bytes_s = Some((r * 1e6) as u64);
    }
    gsis_acquire::run_node(&a.listen, cfg)?;
    Ok(())
}
