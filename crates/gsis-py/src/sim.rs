//! `gsis.simulate`: the dataset that `gsis simulate` writes (docs/dataset.md section 3), through
//! the library's writer ([`gsis::simulate::write_dataset`]) that the command line uses too; the
//! Python tests compare both outputs byte by byte.

use std::path::Path;

use anyhow::Context;
use gsis::io::StagedDir;
use gsis::simulate::{builtin_scene, simulate, Scene};

/// The options of `gsis simulate`.
pub struct Args {
    /// A built-in scene name or a scene TOML file.
    pub scene: String,
    /// Seed of the dot pattern and the noise.
    pub seed: Option<u64>,
    /// Number of flow frames.
    pub frames: Option<usize>,
    /// Noise rms as a fraction of full scale.
    pub noise: Option<f64>,
    /// Bits per stored pixel.
    pub bits: Option<u32>,
    /// Aligned images (no injected misalignment).
    pub no_misalignment: bool,
    /// Replace a non-empty `out`.
    pub force: bool,
}

fn load_scene(a: &Args, warnings: &mut Vec<String>) -> anyhow::Result<Scene> {
    let path = Path::new(&a.scene);
    let mut scene = if path.is_file() {
        let (scene, w) = Scene::load(path)?;
        warnings.extend(w);
        scene
    } else {
        builtin_scene(&a.scene)?
    };
    if let Some(s) = a.seed {
        scene.seed = s;
    }
    if let Some(f) = a.frames {
        anyhow::ensure!((1..=10_000).contains(&f), "frames {f} is out of 1..10000");
        scene.frames = f;
    }
    if let Some(b) = a.bits {
        anyhow::ensure!(b == 8 || b == 16, "bits {b}: only 8 or 16");
        // Keep the noise the same fraction of full scale.
        let frac = scene.pattern.noise_rms_counts / scene.pattern.full_scale();
        scene.pattern.bits = b;
        scene.pattern.noise_rms_counts = frac * scene.pattern.full_scale();
    }
    if let Some(n) = a.noise {
        anyhow::ensure!((0.0..0.5).contains(&n), "noise {n} must be a fraction of full scale in 0..0.5");
        scene.pattern.noise_rms_counts = n * scene.pattern.full_scale();
    }
    if a.no_misalignment {
        scene = scene.without_misalignment();
    }
    Ok(scene)
}

/// Simulates and writes the dataset at `out`; returns truth.json's text.
pub fn run(a: &Args, out: &Path, warnings: &mut Vec<String>) -> anyhow::Result<String> {
    let scene = load_scene(a, warnings)?;
    for anc in out.ancestors().skip(1) {
        if !anc.as_os_str().is_empty() && anc.exists() && !anc.is_dir() {
            anyhow::bail!("out {}: {} is not a folder", out.display(), anc.display());
        }
    }
    let staged = StagedDir::new(out, a.force)?;
    let sim = simulate(&scene)?;
    gsis::simulate::write_dataset(&scene, &sim, staged)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(serde_json::to_string_pretty(&sim.truth)?)
}
