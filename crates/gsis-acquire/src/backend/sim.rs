//! A simulated camera: the forward model of `gsis::simulate` (ray tracing through the scene's
//! phantom, docs/dataset.md section 2) renders this camera's reference and flow images once; frame
//! `n` is flow image `(n − 1) mod count` (same plume, its own sensor noise), written as the
//! 16-bit PNG that `gsis simulate` writes, so a captured frame is byte-identical to it.

use std::path::Path;

use crate::error::{Error, Result};
use gsis::simulate::{render::render_camera, Scene};
use ndarray::Array2;

use super::{frame_number, is_reference, Backend};
use crate::wire::{Format, Settings};

/// Pre-rendered images of one camera of a scene.
#[derive(Debug, Clone)]
pub struct Sim {
    reference: Array2<f32>,
    frames: Vec<Array2<f32>>,
}

impl Sim {
    /// Renders camera `camera` (its `[[camera]] name`) of `scene` (`scene.frames` flow images).
    pub fn new(scene: &Scene, camera: &str) -> Result<Sim> {
        let k = scene.rig.cameras.iter().position(|c| c.name == camera).ok_or_else(|| {
            let names: Vec<&str> = scene.rig.cameras.iter().map(|c| c.name.as_str()).collect();
            Error::param(
                "camera",
                format!("`{camera}` is not a camera of scene `{}` ({})", scene.name, names.join(", ")),
            )
        })?;
        let r = render_camera(scene, k);
        Ok(Sim { reference: r.reference, frames: r.frames })
    }
}

impl Backend for Sim {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn extension(&self, _frame: &str, settings: &Settings) -> Result<String> {
        match settings.format {
            Format::Png => Ok("png".into()),
            Format::Jpg => Err(Error::param("format", "the sim backend writes PNG only")),
        }
    }

    fn capture(&self, frame: &str, _settings: &Settings, out: &Path) -> Result<()> {
        let img = if is_reference(frame) || self.frames.is_empty() {
            &self.reference
        } else {
            let n = frame_number(frame).unwrap_or(1).max(1);
            &self.frames[(n - 1) % self.frames.len()]
        };
        Ok(gsis::io::image::write_png16(out, img)?)
    }
}
