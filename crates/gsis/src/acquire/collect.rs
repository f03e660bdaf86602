//! Triggering every camera node of the rig at once and storing the frames safely: a frame is
//! written into the dataset only when every camera delivered a complete, decodable image of
//! the camera's size; otherwise nothing is written and the failing cameras are named.

use std::io::{BufReader, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use super::protocol::{read_reply, valid_name, Request};
use crate::error::{Error, Result};
use crate::geometry::Rig;

/// Settings of a capture.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureOptions {
    /// Delay between sending the trigger and the common exposure time, ms (default 300: enough
    /// for a Wi-Fi round trip to every node).
    pub lead_ms: u64,
    /// Time allowed for a node to connect, ms (default 3000).
    pub connect_timeout_ms: u64,
    /// Time allowed for a node to deliver its frame, ms (default 20000).
    pub transfer_timeout_ms: u64,
    /// Replace frames of the same name already in the dataset (default false).
    pub overwrite: bool,
}

impl Default for CaptureOptions {
    fn default() -> Self {
        CaptureOptions {
            lead_ms: 300,
            connect_timeout_ms: 3000,
            transfer_timeout_ms: 20_000,
            overwrite: false,
        }
    }
}

/// What one camera delivered.
#[derive(Debug, Clone)]
pub struct Delivered {
    /// Camera name.
    pub camera: String,
    /// Bytes received.
    pub bytes: usize,
    /// Width × height of the decoded image.
    pub size: (u32, u32),
    /// Request to last byte, s.
    pub seconds: f64,
}

fn fetch(address: &str, req: &Request, opts: &CaptureOptions) -> std::result::Result<Vec<u8>, String> {
    let addr = address
        .to_socket_addrs()
        .map_err(|e| format!("cannot resolve `{address}`: {e}"))?
        .next()
        .ok_or_else(|| format!("`{address}` resolves to no address"))?;
    let mut stream = TcpStream::connect_timeout(&addr, Duration::from_millis(opts.connect_timeout_ms))
        .map_err(|e| format!("cannot connect to {address}: {e}"))?;
    let t = Some(Duration::from_millis(opts.transfer_timeout_ms));
    stream.set_read_timeout(t).and_then(|_| stream.set_write_timeout(t)).map_err(|e| e.to_string())?;
    stream.write_all(req.line().as_bytes()).map_err(|e| format!("sending to {address}: {e}"))?;
    read_reply(&mut BufReader::new(stream))
}

/// Triggers every camera of `rig` (each needs `address`) to capture frame `name` at one
/// instant, and stores the images as `<dataset>/<camera>/<name>.<ext>` once all of them
/// arrived whole. A camera folder holding a reference fixes the size its frames must have.
pub fn capture_frame(rig: &Rig, dataset: &Path, name: &str, opts: &CaptureOptions) -> Result<Vec<Delivered>> {
    if !valid_name(name) {
        return Err(Error::param(
            "frame",
            format!("`{name}` is not a valid frame name (letters, digits, _ and -)"),
        ));
    }
    let mut targets = Vec::new();
    for cam in &rig.cameras {
        let address = cam.address.as_deref().ok_or_else(|| {
            Error::config(
                dataset.join("rig.toml"),
                format!("camera `{}`.address", cam.name),
                "no capture node address",
            )
        })?;
        let dir = dataset.join(&cam.name);
        if !opts.overwrite {
            if let Some(existing) = crate::io::dataset::IMAGE_EXTENSIONS
                .iter()
                .map(|e| dir.join(format!("{name}.{e}")))
                .find(|p| p.exists())
            {
                return Err(Error::dataset(
                    existing,
                    "exists already; choose another frame name or overwrite",
                ));
            }
        }
        targets.push((cam.name.clone(), address.to_string(), dir));
    }
    let fire_at_unix_ms =
        SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
            + opts.lead_ms;
    let req = Request::Capture { name: name.to_string(), fire_at_unix_ms };
    let results: Vec<std::result::Result<(Vec<u8>, f64), String>> = std::thread::scope(|s| {
        let handles: Vec<_> = targets
            .iter()
            .map(|(_, address, _)| {
                let req = &req;
                s.spawn(move || {
                    let t0 = Instant::now();
                    fetch(address, req, opts).map(|b| (b, t0.elapsed().as_secs_f64()))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err("receiver thread failed".into())))
            .collect()
    });
    let mut failures = Vec::new();
    let mut decoded = Vec::new();
    for ((cam, address, dir), r) in targets.iter().zip(results) {
        match r.and_then(|(bytes, secs)| check_image(&bytes, dir).map(|(fmt, size)| (bytes, secs, fmt, size)))
        {
            Ok(ok) => decoded.push(ok),
            Err(e) => failures.push(format!("camera `{cam}` ({address}): {e}")),
        }
    }
    if !failures.is_empty() {
        return Err(Error::stage(
            format!("capture of `{name}`"),
            format!("nothing stored; {}", failures.join("; ")),
        ));
    }
    let mut delivered = Vec::new();
    for ((cam, _, dir), (bytes, seconds, ext, size)) in targets.iter().zip(decoded) {
        crate::io::atomic_write(&dir.join(format!("{name}.{ext}")), &bytes)?;
        delivered.push(Delivered { camera: cam.clone(), bytes: bytes.len(), size, seconds });
    }
    Ok(delivered)
}

/// Decodes `bytes` fully (a truncated image fails here, not in `gsis run`), and checks its
/// size against the camera's reference if there is one; returns the file extension and size.
fn check_image(bytes: &[u8], camera_dir: &Path) -> std::result::Result<(&'static str, (u32, u32)), String> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("unreadable image: {e}"))?;
    let ext = match reader.format() {
        Some(image::ImageFormat::Png) => "png",
        Some(image::ImageFormat::Tiff) => "tif",
        Some(image::ImageFormat::Jpeg) => "jpg",
        other => return Err(format!("unsupported image format {other:?} (PNG, TIFF or JPEG)")),
    };
    let img = reader.decode().map_err(|e| format!("cannot decode the image: {e}"))?;
    let size = (img.width(), img.height());
    let reference = crate::io::dataset::IMAGE_EXTENSIONS
        .iter()
        .map(|e| camera_dir.join(format!("reference.{e}")))
        .find(|p| p.is_file());
    if let Some(r) = reference {
        let (w, h) = image::image_dimensions(&r).map_err(|e| format!("{}: {e}", r.display()))?;
        if (w, h) != size {
            return Err(format!("image is {}×{} but {} is {w}×{h}", size.0, size.1, r.display()));
        }
    }
    Ok((ext, size))
}
