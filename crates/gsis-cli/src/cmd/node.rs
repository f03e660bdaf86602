//! `gsis node`: a camera node answering `gsis capture`, with a capture command (on the
//! camera's computer) or a folder of recorded frames (replay, tests).

use std::net::TcpListener;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::Context;
use gsis::acquire::{serve, FrameSource};

/// Arguments of `gsis node`.
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on, e.g. 0.0.0.0:7070.
    #[arg(long, default_value = "0.0.0.0:7070")]
    listen: String,
    /// Shell command that captures one image to the path `{out}`, e.g.
    /// "rpicam-still -n --immediate -o {out} --encoding png".
    #[arg(long, conflicts_with = "folder", required_unless_present = "folder")]
    command: Option<String>,
    /// Serve recorded frames `<folder>/<name>.png` instead of capturing.
    #[arg(long)]
    folder: Option<PathBuf>,
}

/// Serves until killed.
pub fn run(a: Args) -> anyhow::Result<()> {
    let source = match (a.command, a.folder) {
        (Some(c), _) => {
            anyhow::ensure!(
                c.contains("{out}"),
                "--command must contain {{out}}, the path the image is written to"
            );
            FrameSource::Command(c)
        }
        (None, Some(f)) => {
            anyhow::ensure!(f.is_dir(), "--folder {} is not a folder", f.display());
            FrameSource::Folder(f)
        }
        (None, None) => anyhow::bail!("give --command or --folder"),
    };
    let listener = TcpListener::bind(&a.listen).with_context(|| format!("cannot listen on {}", a.listen))?;
    eprintln!("gsis node: listening on {}", listener.local_addr()?);
    serve(listener, source, Arc::new(AtomicBool::new(false)))?;
    Ok(())
}
