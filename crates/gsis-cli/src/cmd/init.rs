//! `gsis init DATASET [--cameras N]`: the start of a dataset for one's own rig: a commented
//! rig.toml naming every key of the contract (docs/dataset.md section 4) with its unit and
//! default, and one empty folder per camera. Nothing that exists is overwritten.

use std::path::{Path, PathBuf};

use anyhow::Context;
use gsis::geometry::{AlignmentSpec, Ambient};
use gsis::pipeline::RunOptions;

use super::progress::Reporter;

/// Arguments of `gsis init`.
#[derive(clap::Args)]
pub struct Args {
    /// The dataset folder to start (created if absent; an existing rig.toml is never replaced).
    dataset: PathBuf,
    /// Number of cameras: one `[[camera]]` table and one folder each (default 6).
    #[arg(long, default_value_t = 6, hide_default_value = true, value_parser = clap::value_parser!(u32).range(1..=64))]
    cameras: u32,
    /// From the global `-q/--quiet`.
    #[arg(skip)]
    pub quiet: bool,
    /// From the global `-v/--verbose`.
    #[arg(skip)]
    pub verbose: bool,
}

/// rig.toml for `cameras` cameras spread evenly over half a turn: every key of the contract,
/// the optional ones commented out at their defaults.
pub fn template(cameras: u32) -> String {
    let amb = Ambient::default();
    // The defaults of `[alignment]` as rig.toml's reader fills them in.
    let al: AlignmentSpec = toml::from_str("").expect("every key of [alignment] has a default");
    let opts = RunOptions::default();
    let mut s = format!(
        r#"# rig.toml of a gsis dataset (docs/dataset.md section 4). Lengths in mm, angles in degrees,
# pixel pitch in µm, pressure in Pa, humidity as a fraction 0..1. Keys commented out are
# optional and show their default; `gsis run` names any key it does not know.
#
# Layout beside this file: one folder per [[camera]] `name`, holding `reference*.png|tif|jpg`
# (the background without plume; several are averaged) and the frames with plume under the same
# names in every camera (e.g. frame_0001.png); optionally calibration/<camera>.png (section 5).

[rig]
model = "parallel"              # ray model: every pixel's ray parallel to its camera's axis
wavelength_nm = 550.0           # nm, of the light the cameras see (default 550)

[ambient]
temperature_c = {t:.1}            # °C (default {t})
pressure_pa = {p:.1}          # Pa, absolute (default {p})
relative_humidity = {rh}         # fraction 0..1, not per cent (default {rh})

[plume]
gas = "co2"                     # "air" | "co2": sets the Gladstone–Dale constant (default co2)
# gladstone_dale_m3_per_kg = 2.29e-4   # m³/kg: overrides `gas`

[reconstruction]                # every key optional
# diameter_mm = 120.0           # mm, disc of the cross-section grid; default: the narrowest
#                               # field of view, min over cameras of 2·s·min(v_c + 0.5, H − 0.5 − v_c)
# voxel_mm = 0.5                # mm, voxel side h; default: the first camera's object pixel s
# z_range_mm = [-40.0, 40.0]    # mm, first and last Z; default: the Z every camera sees
# dz_mm = 0.5                   # mm, slice spacing; default: h

# [alignment]                   # with calibration/<camera>.png images of a marker pipe
# markers = {markers}                   # marker blobs along the axis (default {markers})
# marker_spacing_mm = {spacing:.1}      # mm, centre to centre; gives the scale (default {spacing})
# marker_color = "green"        # "green" | "dark" | "bright" (default green)

[processing]                    # every key optional; `gsis run` flags override them
# flow_method = "farneback"     # "farneback" | "dic" (default farneback)
# tomo_method = "tv"            # "tv" | "sart" | "paper" | "fbp" | "abel"
#                               # (default: abel for one or two cameras, tv for more)
# threshold = {threshold}               # plume mask level, fraction of each slice's peak (default {threshold})
# binning = {binning}                   # integer binning before the Poisson solve (default {binning}: none)
# refine = "{refine}"               # pixel-scale refinement: "full" | "band" | "none" (default {refine})
# intervals = {intervals}             # 95 % intervals by leaving each camera out (default {intervals})
# pictures = {pictures}               # PNG pictures, iso-surface and index.html (default {pictures})
# figure_format = "{fmt}"         # report plots: "svg" | "png" | "both" (default {fmt})
# Each stage's parameters go in a sub-table: [processing.farneback], .dic, .refinement, .field,
# .tv, .sart, .paper, .fbp, .abel (every key, unit and default: docs/dataset.md section 4.1).
# [processing.field]            # field corrections (docs/dataset.md section 8)
# max_motion_px = {max_motion:<14}# px; a camera moved this far is refused: camera_moved
# max_roll_deg = {max_roll:<15}# degrees; the same for a roll
# max_masked_in_plume = {max_masked:<8}# share of the plume's part of a view masked before it is excluded
"#,
        t = amb.temperature_c,
        p = amb.pressure_pa,
        rh = amb.relative_humidity,
        markers = al.markers,
        spacing = al.marker_spacing_mm,
        threshold = opts.threshold,
        binning = opts.binning,
        refine = opts.refine,
        intervals = opts.intervals,
        pictures = opts.pictures,
        fmt = opts.figure_format.name(),
        max_motion = opts.field.max_motion_px,
        max_roll = opts.field.max_roll_deg,
        max_masked = opts.field.max_masked_in_plume,
    );
    for k in 0..cameras {
        let angle = 180.0 * f64::from(k) / f64::from(cameras);
        s.push_str(&format!(
            r#"
[[camera]]
name = "cam{k}"                   # its folder beside rig.toml
angle_deg = {angle:.1}                # degrees, viewing direction about the plume axis (section 1)
focal_length_mm = 16.0          # mm, lens focal length f
pixel_pitch_um = 9.82           # µm, of the stored images: sensor width they cover / width in px
distance_to_axis_mm = 1000.0    # mm, Z_CM: lens to plume axis
axis_to_background_mm = 800.0   # mm, Z_MB: plume axis to background
# principal_point_px = [319.5, 239.5]  # px (u_c, v_c); default: the image centre
# object_pixel_mm = 0.61        # mm, overrides s computed from f, pitch, Z_CM, Z_MB
# z_axis_in_image = "right"     # where +Z runs in the stored images: "right" | "down" | "left"
#                               # | "up" (default right); images are turned so +Z runs right
# address = "cam{k}.local:7070"   # host:port of this camera's `gsis node`, for `gsis capture`
"#
        ));
    }
    s.push_str(
        r#"
# [[beam]]                      # optional, one per laser beam of a remote emission sensor
# name = "res-horizontal"
# origin_mm = [-500.0, 0.0, 0.0]  # mm, a point of the beam
# direction = [1.0, 0.0, 0.0]     # along the beam (normalised by gsis)
"#,
    );
    s
}

/// Writes the template and the camera folders, refusing to replace anything.
pub fn run(a: Args) -> anyhow::Result<()> {
    let reporter = Reporter::new(a.quiet);
    let rig = a.dataset.join("rig.toml");
    if std::fs::symlink_metadata(&rig).is_ok() {
        anyhow::bail!(
            "{} already exists: gsis init never replaces a file; edit it, or choose another folder",
            rig.display()
        );
    }
    std::fs::create_dir_all(&a.dataset).with_context(|| format!("creating {}", a.dataset.display()))?;
    write_new(&rig, template(a.cameras).as_bytes())?;
    let mut made = vec![rig.clone()];
    for k in 0..a.cameras {
        let dir = a.dataset.join(format!("cam{k}"));
        if !dir.is_dir() {
            std::fs::create_dir(&dir).with_context(|| format!("creating {}", dir.display()))?;
            made.push(dir);
        }
    }
    if a.verbose {
        for p in &made {
            reporter.info(&format!("wrote {}", p.display()));
        }
    }
    reporter.info(&format!(
        "{}: rig.toml and {} camera folder(s). Next: set each camera's geometry in rig.toml, put \
         reference.png and the frames in each camera's folder, then `gsis run {}`",
        a.dataset.display(),
        a.cameras,
        a.dataset.display()
    ));
    Ok(())
}

/// Creates `path` with `bytes`, whole or not at all: written beside it under a temporary name
/// and linked into place, which fails if `path` exists (even if it appeared meanwhile).
fn write_new(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    let linked = std::fs::hard_link(&tmp, path);
    std::fs::remove_file(&tmp).ok();
    linked.with_context(|| format!("creating {} (it must not exist)", path.display()))
}
