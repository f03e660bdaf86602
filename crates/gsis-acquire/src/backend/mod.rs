//! Where a node's frames come from: the Raspberry Pi camera apps ([`rpicam`]), the project's
//! forward model ([`sim`]), or recorded image files ([`dir`]).

pub mod dir;
pub mod rpicam;
pub mod sim;

use std::path::Path;

use crate::error::Result;

use crate::wire::Settings;

/// A camera: writes one image of frame `frame` to a file.
pub trait Backend: Send + Sync {
    /// Short name: `rpicam`, `sim` or `dir`.
    fn name(&self) -> &'static str;
    /// Extension of the file [`Backend::capture`] writes for this frame.
    fn extension(&self, frame: &str, settings: &Settings) -> Result<String>;
    /// Takes the picture now and writes it to `out` (blocking; runs off the async threads).
    fn capture(&self, frame: &str, settings: &Settings, out: &Path) -> Result<()>;
    /// A folder the backend reads its frames from (a recording), which the node's store
    /// must stay apart from; `None` if there is none.
    fn source_dir(&self) -> Option<&Path> {
        None
    }
}

/// The number at the end of a frame name (`frame_0007` → 7), if any.
pub fn frame_number(frame: &str) -> Option<usize> {
    let digits: String = frame.chars().rev().take_while(|c| c.is_ascii_digit()).collect();
    digits.chars().rev().collect::<String>().parse().ok()
}

/// True for the background frames of docs/dataset.md section 3 (`reference*`).
pub fn is_reference(frame: &str) -> bool {
    frame.starts_with("reference")
}
