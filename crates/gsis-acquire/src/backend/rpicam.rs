//! The Raspberry Pi HQ camera (Sony IMX477) through `rpicam-still` of rpicam-apps, one process
//! per frame: exposure (`--shutter`, µs), analogue gain (`--gain`), binning (the sensor's 2×2
//! binned mode) and encoding from the request.
//!
//! The node records the instant it starts `rpicam-still`; the exposure follows after the
//! program's start-up (camera open and configure, typically a large fraction of a second and
//! not measured here), so this backend synchronises the *trigger*, not the exposure, and
//! caps the burst rate at about one frame per start-up. For exposures together to the
//! millisecond use the sensor's hardware trigger wired to a GPIO edge (`--trigger gpio:PIN`)
//! or a resident camera process released by a signal.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{Error, Result};

use super::Backend;
use crate::wire::{Format, Settings};

/// Sensor mode of the IMX477 at full resolution (`width:height:bit depth:packing`).
pub const MODE_FULL: &str = "4056:3040:12:P";
/// The IMX477's 2×2 binned mode.
pub const MODE_BINNED_2X2: &str = "2028:1520:12:P";

/// Runs `rpicam-still` (or `program`) once per frame.
#[derive(Debug, Clone)]
pub struct Rpicam {
    /// Program to run (default `rpicam-still`).
    pub program: PathBuf,
    /// Extra arguments passed before the generated ones (e.g. `--denoise cdn_off`).
    pub extra_args: Vec<String>,
}

impl Default for Rpicam {
    fn default() -> Self {
        Rpicam { program: PathBuf::from("rpicam-still"), extra_args: Vec::new() }
    }
}

impl Rpicam {
    /// The arguments (after the program) for one capture to `out`. No preview, capture at once
    /// (`--immediate`, no preview phase and hence no automatic-exposure settling: give the
    /// exposure and gain for repeatable frames), fixed white balance when the exposure is fixed.
    pub fn arguments(&self, settings: &Settings, out: &Path) -> Vec<OsString> {
        let mut a: Vec<OsString> = self.extra_args.iter().map(OsString::from).collect();
        let mut push = |s: &str| a.push(OsString::from(s));
        push("--nopreview");
        push("--immediate");
        push("--encoding");
        push(match settings.format {
            Format::Png => "png",
            Format::Jpg => "jpg",
        });
        let (mode, w, h) = if settings.binning == 2 {
            (MODE_BINNED_2X2, "2028", "1520")
        } else {
            (MODE_FULL, "4056", "3040")
        };
        for s in ["--mode", mode, "--width", w, "--height", h] {
            push(s);
        }
        if let Some(us) = settings.exposure_us {
            push("--shutter");
            push(&us.to_string());
            push("--awbgains");
            push("1.0,1.0");
        }
        if let Some(g) = settings.gain {
            push("--gain");
            push(&format!("{g}"));
        }
        push("--output");
        a.push(out.as_os_str().to_owned());
        a
    }
}

impl Backend for Rpicam {
    fn name(&self) -> &'static str {
        "rpicam"
    }

    fn extension(&self, _frame: &str, settings: &Settings) -> Result<String> {
        Ok(settings.format.extension().to_string())
    }

    fn capture(&self, frame: &str, settings: &Settings, out: &Path) -> Result<()> {
        let args = self.arguments(settings, out);
        let shown = format!(
            "{} {}",
            self.program.display(),
            args.iter().map(|a| a.to_string_lossy()).collect::<Vec<_>>().join(" ")
        );
        let res = Command::new(&self.program).args(&args).output().map_err(|e| {
            Error::failed(
                format!("capture of `{frame}`"),
                format!("cannot run `{shown}`: {e} (is rpicam-apps installed?)"),
            )
        })?;
        if !res.status.success() {
            let err = String::from_utf8_lossy(&res.stderr);
            let tail: Vec<&str> = err.lines().rev().take(3).collect();
            return Err(Error::failed(
                format!("capture of `{frame}`"),
                format!(
                    "`{shown}` failed ({}): {}",
                    res.status,
                    tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
                ),
            ));
        }
        match std::fs::metadata(out) {
            Ok(m) if m.len() > 0 => Ok(()),
            _ => Err(Error::failed(format!("capture of `{frame}`"), format!("`{shown}` wrote no image"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(r: &Rpicam, s: &Settings) -> String {
        r.arguments(s, Path::new("/tmp/f.png"))
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ")
    }

    #[test]
    fn command_line_carries_exposure_gain_binning_and_format() {
        let r = Rpicam { extra_args: vec!["--denoise".into(), "cdn_off".into()], ..Default::default() };
        let s = Settings { exposure_us: Some(2500), gain: Some(1.5), binning: 2, format: Format::Png };
        assert_eq!(
            line(&r, &s),
            "--denoise cdn_off --nopreview --immediate --encoding png --mode 2028:1520:12:P --width 2028 \
             --height 1520 --shutter 2500 --awbgains 1.0,1.0 --gain 1.5 --output /tmp/f.png"
        );
        let auto = Settings { format: Format::Jpg, ..Settings::default() };
        assert_eq!(
            line(&Rpicam::default(), &auto),
            "--nopreview --immediate --encoding jpg --mode 4056:3040:12:P --width 4056 --height 3040 --output /tmp/f.png"
        );
        assert_eq!(Rpicam::default().extension("f", &auto).unwrap(), "jpg");
    }

    #[test]
    fn missing_program_and_failing_program_are_named() {
        let d = tempfile::tempdir().unwrap();
        let r = Rpicam { program: d.path().join("no-such-rpicam-still"), ..Default::default() };
        let e =
            r.capture("frame_0001", &Settings::default(), &d.path().join("o.png")).unwrap_err().to_string();
        assert!(
            e.contains("frame_0001") && e.contains("no-such-rpicam-still") && e.contains("cannot run"),
            "{e}"
        );
        let r = Rpicam { program: "false".into(), ..Default::default() };
        let e =
            r.capture("frame_0002", &Settings::default(), &d.path().join("o.png")).unwrap_err().to_string();
        assert!(e.contains("failed"), "{e}");
    }
}
