//! `gsis simulate SCENE --out DATASET`: writes a synthetic dataset (docs/dataset.md section 3:
//! rig.toml, images, calibration, `truth/`) of a built-in scene or a scene file.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use gsis::io::StagedDir;
use gsis::simulate::{builtin_scene, simulate_with, Field, RandomBounds, Scene, Simulation};

/// Arguments of `gsis simulate`.
#[derive(clap::Args)]
pub struct Args {
    /// A built-in scene (lab-pipe, lab-co2-50, lab-co2-70, lab-co2-100, hot-air, lab-blobs,
    /// road-car) or the path of a scene TOML file (see data/scenes/README.md).
    pub scene: String,
    /// The dataset folder to create (must not exist, or be empty, unless --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the dot pattern and the sensor noise (default: the scene's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of flow frames (same plume, fresh noise each; default: the scene's, 1 for built-ins).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Sensor noise, rms as a fraction of full scale (built-ins: 0.002).
    #[arg(long)]
    pub noise: Option<f64>,
    /// Bits per stored pixel, 8 or 16 (built-ins: 16).
    #[arg(long)]
    pub bits: Option<u32>,
    /// Store aligned images (no injected camera misalignment); calibration images still show
    /// the markers.
    #[arg(long)]
    pub no_misalignment: bool,
    /// Replace the --out folder if it is an earlier gsis output (its .gsis-output.json lists
    /// everything in it); a folder holding anything else is never replaced.
    #[arg(long)]
    pub force: bool,
    /// Field conditions of the frames (docs/dataset.md section 8): a TOML file with `[field.all]`
    /// and `[field.CAM]` tables (or `[all]`, `[CAM]`), over the scene's own `[field]`.
    #[arg(long, value_name = "FILE.toml")]
    pub field: Option<PathBuf>,
    /// Per-camera shift drawn at random (seeded), magnitude up to MAX px.
    #[arg(long, value_name = "MAX")]
    pub shift_px: Option<f64>,
    /// Per-camera roll drawn in -MAX..MAX degrees.
    #[arg(long, value_name = "MAX", allow_negative_numbers = true)]
    pub roll_deg: Option<f64>,
    /// Per-camera exposure factor drawn in A..B.
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub gain_range: Option<Vec<f64>>,
    /// Per-camera illumination ramp from 1-a to 1+a across the image, a up to F, direction random.
    #[arg(long, value_name = "F")]
    pub illumination_ramp: Option<f64>,
    /// Per-camera optics blur of the frames, sigma up to S px.
    #[arg(long, value_name = "S")]
    pub blur_px: Option<f64>,
    /// Extra noise on the frames only, rms as a fraction of full scale (every camera).
    #[arg(long, value_name = "F")]
    pub frame_noise: Option<f64>,
    /// A dark body over the lower left of every frame, area up to F of the view, shape random.
    #[arg(long, value_name = "F")]
    pub occluder_frac: Option<f64>,
    /// Knock this camera after its reference (25 px, 2 degrees); repeatable.
    #[arg(long, value_name = "CAM")]
    pub knock: Vec<String>,
    /// Exchange these two cameras' frame files (cabled to the wrong ports).
    #[arg(long, value_name = "CAM,CAM", value_delimiter = ',')]
    pub swap: Option<Vec<String>>,
    /// Seed of the random field conditions (default: the scene's seed).
    #[arg(long)]
    pub field_seed: Option<u64>,
}

/// The scene named by `arg` with the command-line overrides applied.
pub fn load_scene(a: &Args) -> anyhow::Result<Scene> {
    let path = Path::new(&a.scene);
    let mut scene = if path.is_file() {
        let (scene, warnings) = Scene::load(path)?;
        for w in warnings {
            eprintln!("gsis: warning: {w}");
        }
        scene
    } else {
        builtin_scene(&a.scene)?
    };
    if let Some(s) = a.seed {
        scene.seed = s;
    }
    if let Some(f) = a.frames {
        anyhow::ensure!((1..=10_000).contains(&f), "--frames {f} is out of 1..10000");
        scene.frames = f;
    }
    if let Some(b) = a.bits {
        anyhow::ensure!(b == 8 || b == 16, "--bits {b}: only 8 or 16");
        // Keep the noise the same fraction of full scale.
        let frac = scene.pattern.noise_rms_counts / scene.pattern.full_scale();
        scene.pattern.bits = b;
        scene.pattern.noise_rms_counts = frac * scene.pattern.full_scale();
    }
    if let Some(n) = a.noise {
        anyhow::ensure!((0.0..0.5).contains(&n), "--noise {n} must be a fraction of full scale in 0..0.5");
        scene.pattern.noise_rms_counts = n * scene.pattern.full_scale();
    }
    if a.no_misalignment {
        scene = scene.without_misalignment();
    }
    apply_field_options(&mut scene, a)?;
    Ok(scene)
}

/// Puts the field conditions of `--field` and the quick flags over the scene's `[field]`:
/// the file's keys replace the scene's, the flags' draws replace both.
fn apply_field_options(scene: &mut Scene, a: &Args) -> anyhow::Result<()> {
    if let Some(p) = &a.field {
        scene.field = scene.field.overridden_by(&Field::load(p)?);
    }
    let finite = |name: &str, x: Option<f64>, lo: f64, hi: f64| -> anyhow::Result<()> {
        if let Some(x) = x {
            anyhow::ensure!(x.is_finite() && x >= lo && x <= hi, "--{name} {x} is out of {lo}..{hi}");
        }
        Ok(())
    };
    finite("shift-px", a.shift_px, 0.0, 1000.0)?;
    finite("roll-deg", a.roll_deg, 0.0, 30.0)?;
    finite("illumination-ramp", a.illumination_ramp, 0.0, 0.9)?;
    finite("blur-px", a.blur_px, 0.0, 10.0)?;
    finite("frame-noise", a.frame_noise, 0.0, 0.49)?;
    finite("occluder-frac", a.occluder_frac, 0.0, 1.0)?;
    let gain_range = match a.gain_range.as_deref() {
        Some(&[lo, hi]) => {
            anyhow::ensure!(
                lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 10.0,
                "--gain-range {lo},{hi}: needs 0 < A <= B <= 10"
            );
            Some([lo, hi])
        }
        Some(other) => anyhow::bail!("--gain-range takes two numbers A,B, not {other:?}"),
        None => None,
    };
    let bounds = RandomBounds {
        shift_px: a.shift_px,
        roll_deg: a.roll_deg,
        gain_range,
        illumination_ramp: a.illumination_ramp,
        blur_px: a.blur_px,
        noise: a.frame_noise,
        occluder_frac: a.occluder_frac,
    };
    let names: Vec<String> = scene.rig.cameras.iter().map(|c| c.name.clone()).collect();
    if !bounds.is_empty() {
        let drawn = bounds.draw(&names, a.field_seed.unwrap_or(scene.seed));
        scene.field = scene.field.overridden_by(&drawn);
    }
    let mut flags = Field { present: true, ..Field::default() };
    for cam in &a.knock {
        anyhow::ensure!(
            names.contains(cam),
            "--knock {cam}: no camera named {cam} (cameras: {})",
            names.join(", ")
        );
        flags.cameras.entry(cam.clone()).or_default().knocked = Some(true);
    }
    if let Some(pair) = &a.swap {
        anyhow::ensure!(pair.len() == 2, "--swap takes two camera names CAM,CAM, not {pair:?}");
        for (x, y) in [(0, 1), (1, 0)] {
            let c = &pair[x];
            anyhow::ensure!(
                names.contains(c),
                "--swap {c}: no camera named {c} (cameras: {})",
                names.join(", ")
            );
            flags.cameras.entry(c.clone()).or_default().swap_with = Some(pair[y].clone());
        }
    }
    if !flags.cameras.is_empty() {
        scene.field = scene.field.overridden_by(&flags);
    }
    scene.field.validate(&names).map_err(|e| match (&a.field, e.into_param()) {
        (Some(p), Ok((name, reason))) => gsis::Error::config(p, name, reason),
        (_, Ok((name, reason))) => gsis::Error::param(name, reason),
        (_, Err(e)) => e,
    })?;
    Ok(())
}

/// Opens the staged folder for `out`, first refusing an `out` below something that is not a
/// folder (the operating system's message would not say which part is wrong).
pub fn stage_out(out: &Path, replace: bool) -> anyhow::Result<StagedDir> {
    for anc in out.ancestors().skip(1) {
        if !anc.as_os_str().is_empty() && anc.exists() && !anc.is_dir() {
            anyhow::bail!("--out {}: {} is not a folder", out.display(), anc.display());
        }
    }
    Ok(StagedDir::new(out, replace)?)
}

/// Writes `sim` of `scene` into the staged folder and commits it to its target name; on any
/// failure the staged folder is removed and nothing is left behind (the library's writer, which
/// the Python package's `gsis.simulate` shares).
pub fn write_dataset(
    scene: &Scene,
    sim: &Simulation,
    staged: StagedDir,
    out: &Path,
) -> anyhow::Result<PathBuf> {
    gsis::simulate::write_dataset(scene, sim, staged).with_context(|| format!("writing {}", out.display()))
}

/// Simulates the scene and writes the dataset; prints what it made.
pub fn run(a: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let scene = load_scene(&a)?;
    // Check the target before the work: an unusable --out fails at once.
    let staged = stage_out(&a.out, a.force)?;
    let reporter = super::progress::Reporter::new(super::progress::quiet());
    // The forward model runs as one call of many seconds (lab-pipe: about 20 s on two cores):
    // say what is being done before it starts, and how long it took after.
    reporter.info(&format!(
        "simulating `{}`: {} camera(s), {} frame(s) of {}×{} px ...",
        scene.name,
        scene.rig.cameras.len(),
        scene.frames,
        scene.width_px,
        scene.height_px
    ));
    let sim = simulate_with(&scene, &reporter)?;
    reporter.info(&format!("simulated in {:.1} s; writing the images", t0.elapsed().as_secs_f64()));
    let out = write_dataset(&scene, &sim, staged, &a.out)?;
    if !super::progress::quiet() {
        print_report(&scene, &sim, &out, t0.elapsed().as_secs_f64());
    }
    Ok(())
}

/// One line per camera and the expected plume figures.
pub fn print_report(scene: &Scene, sim: &Simulation, out: &Path, seconds: f64) {
    let t = &sim.truth;
    println!(
        "wrote {} ({}: {} cameras, {} frame(s), {}×{} px) in {:.1} s",
        out.display(),
        scene.name,
        sim.cameras.len(),
        sim.frame_names.len(),
        scene.width_px,
        scene.height_px,
        seconds
    );
    for c in t["cameras"].as_array().into_iter().flatten() {
        let shift = match c["alignment"]["shift_px"]
            .as_array()
            .map(|v| v.iter().filter_map(|x| x.as_f64()).collect::<Vec<_>>())
        {
            Some(v) if v.len() == 2 => format!("({:+.1}, {:+.1}) px", v[0], v[1]),
            _ => "none".into(),
        };
        println!(
            "  {}: {:>5.1}°, s {:.4} mm, K {:.3} mm, max |w| {:.3} px, max ρ* {:.3e} kg/m², misalignment {:+.2}° ×{:.4} shift {shift}",
            c["name"].as_str().unwrap_or(""),
            c["angle_deg"].as_f64().unwrap_or(0.0),
            c["s_mm"].as_f64().unwrap_or(0.0),
            c["K_mm"].as_f64().unwrap_or(0.0),
            c["max_abs_w_px"].as_f64().unwrap_or(0.0),
            c["max_line_integral_kg_m2"].as_f64().unwrap_or(0.0),
            c["alignment"]["rotation_deg"].as_f64().unwrap_or(0.0),
            c["alignment"]["scale"].as_f64().unwrap_or(1.0),
        );
    }
    let z = match t["reference_z_mm"].as_f64() {
        Some(z) => format!("{z:.1}"),
        None => "-".into(),
    };
    println!(
        "  truth: peak Δρ {:.4} kg/m³ (ρ {:.4} kg/m³), diameter {:.2} mm at Z = {z} mm",
        t["peak_delta_density_kg_m3"].as_f64().unwrap_or(f64::NAN),
        t["peak_density_kg_m3"].as_f64().unwrap_or(f64::NAN),
        t["diameter_mm"].as_f64().unwrap_or(f64::NAN),
    );
    for b in t["beams"].as_array().into_iter().flatten() {
        println!(
            "  beam {}: path {:.2} mm, column {:.4e} kg/m², equivalent path {:.2} mm",
            b["name"].as_str().unwrap_or(""),
            b["path_length_mm"].as_f64().unwrap_or(0.0),
            b["column_density_kg_m2"].as_f64().unwrap_or(0.0),
            b["equivalent_path_length_mm"].as_f64().unwrap_or(0.0)
        );
    }
}
