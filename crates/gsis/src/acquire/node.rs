//! A camera node: answers `gsis capture` requests with encoded frames. The frame source is a
//! capture command run on the node (e.g. `rpicam-still -n -o {out}` on a Raspberry Pi with the
//! HQ camera) or a folder of recorded frames replayed by name (tests, dry runs).

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use super::protocol::{write_err, write_ok, Request};

/// Where a node's frames come from.
#[derive(Debug, Clone)]
pub enum FrameSource {
    /// Replays `<dir>/<name>.png` (or `.tif`, `.jpg`): recorded data, tests.
    Folder(PathBuf),
    /// Runs this shell command with `{out}` replaced by a temporary file path, then sends that
    /// file; the command must write an image there.
    Command(String),
}

impl FrameSource {
    /// The encoded image for frame `name`, or what went wrong.
    pub fn capture(&self, name: &str) -> Result<Vec<u8>, String> {
        match self {
            FrameSource::Folder(dir) => {
                for ext in crate::io::dataset::IMAGE_EXTENSIONS {
                    let p = dir.join(format!("{name}.{ext}"));
                    if p.is_file() {
                        return std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()));
                    }
                }
                Err(format!("no frame `{name}` in {}", dir.display()))
            }
            FrameSource::Command(template) => {
                let out = std::env::temp_dir().join(format!("gsis-node-{}-{name}.img", std::process::id()));
                let cmd = template.replace("{out}", &out.display().to_string());
                let status = std::process::Command::new("sh")
                    .arg("-c")
                    .arg(&cmd)
                    .status()
                    .map_err(|e| format!("cannot run `{cmd}`: {e}"))?;
                if !status.success() {
                    return Err(format!("`{cmd}` failed with {status}"));
                }
                let bytes = std::fs::read(&out)
                    .map_err(|e| format!("`{cmd}` wrote no image at {}: {e}", out.display()));
                let _ = std::fs::remove_file(&out);
                bytes
            }
        }
    }
}

fn now_unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

fn handle(stream: TcpStream, source: &FrameSource) -> std::io::Result<()> {
    stream.set_read_timeout(Some(Duration::from_secs(30)))?;
    let mut reader = BufReader::new(stream.try_clone()?);
    let mut writer = stream;
    let mut line = String::new();
    while {
        line.clear();
        reader.read_line(&mut line)? > 0
    } {
        match Request::parse(&line) {
            Ok(Request::Ping) => write_ok(&mut writer, b"")?,
            Ok(Request::Capture { name, fire_at_unix_ms }) => {
                // Fire at the agreed time so the ring exposes together (clocks synchronised by
                // NTP/PTP on the nodes; a node whose clock is late fires at once).
                let wait = fire_at_unix_ms.saturating_sub(now_unix_ms()).min(10_000);
                std::thread::sleep(Duration::from_millis(wait));
                match source.capture(&name) {
                    Ok(bytes) => write_ok(&mut writer, &bytes)?,
                    Err(e) => write_err(&mut writer, &e)?,
                }
            }
            Err(e) => write_err(&mut writer, &e)?,
        }
        writer.flush()?;
    }
    Ok(())
}

/// Serves requests on `listener` until `stop` is set (checked between connections; the
/// listener should be non-blocking or the caller should connect once more to wake it).
pub fn serve(listener: TcpListener, source: FrameSource, stop: Arc<AtomicBool>) -> std::io::Result<()> {
    for conn in listener.incoming() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        match conn {
            Ok(stream) => {
                let source = source.clone();
                std::thread::spawn(move || {
                    let _ = handle(stream, &source);
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(())
}
