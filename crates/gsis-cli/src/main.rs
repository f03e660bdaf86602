//! `gsis`: the command line over the `gsis` library (docs/dataset.md section 7).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

/// Tomographic background-oriented schlieren: camera images to the 3D density of a gas plume
/// and the absorption path length of remote-emission-sensing laser beams.
#[derive(Parser)]
#[command(name = "gsis", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Print nothing but errors and the results a command exists to print (any command).
    #[arg(short, long, global = true)]
    quiet: bool,
    /// Print more: the options used, every step's wall time, each file `init` writes (any
    /// command).
    #[arg(short, long, global = true, conflicts_with = "quiet")]
    verbose: bool,
}

#[derive(Subcommand)]
enum Command {
    /// The whole pipeline on a dataset: displacement, alignment, line integrals, tomography,
    /// volume, plume figures.
    Run(cmd::run::Args),
    /// Start a dataset for one's own rig: a commented rig.toml (every key, unit and default)
    /// and one folder per camera; nothing existing is replaced.
    Init(cmd::init::Args),
    /// Write a synthetic dataset (images, rig.toml, truth/) of a built-in or user scene.
    Simulate(cmd::simulate::Args),
    /// Simulate the built-in lab scene, run it and print the result against the truth.
    Demo(cmd::demo::Args),
    /// Displacement w of one image pair (content at q of REFERENCE is at q + w(q) in FLOW).
    Flow(cmd::flow::Args),
    /// One cross-section from a sinogram of line-integrated density.
    Tomo(cmd::tomo::Args),
    /// Densities, refractive index and Gladstone–Dale constants of ambient air and CO₂.
    Gas(cmd::gas::Args),
    /// Line-integrated density ρ* of one displacement field (w → w_ray → Poisson with the
    /// camera's constant): the step between `gsis flow` and `gsis tomo`.
    Integrate(cmd::integrate::Args),
    /// A PIVlab, OpenPIV or DaVis displacement field resampled onto the image grid as w.
    ImportDisplacement(cmd::import_displacement::Args),
    /// Trigger every camera node of a rig together and collect the frames into a dataset.
    Capture(cmd::capture::Args),
    /// A camera node of the rig (runs on each camera computer) serving `gsis capture`.
    Node(cmd::node::Args),
    /// Every dataset (vehicle pass) of a campaign folder through `gsis run`, into one table
    /// (Parquet and CSV); resumable, shardable, or submitted to Slurm as a job array.
    Batch(cmd::batch::Args),
}

fn main() -> ExitCode {
    keep_freed_memory();
    let cli = Cli::parse();
    if let Err(e) = gsis::simd::check_env() {
        eprintln!("gsis: error: {e}");
        return ExitCode::FAILURE;
    }
    if matches!(cli.command, Command::Run(_) | Command::Simulate(_) | Command::Demo(_)) {
        // SIGTERM/SIGINT remove the run's unfinished output folders before the exit.
        if let Err(e) = gsis::io::interrupt::install_signal_cleanup() {
            eprintln!("gsis: warning: no cleanup on SIGTERM/SIGINT: {e}");
        }
    }
    cmd::progress::set_verbosity(cli.quiet, cli.verbose);
    let (quiet, verbose) = (cli.quiet, cli.verbose);
    let result = match cli.command {
        Command::Run(mut a) => {
            a.quiet = quiet;
            cmd::run::run(a)
        }
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Init(mut a) => {
            (a.quiet, a.verbose) = (quiet, verbose);
            cmd::init::run(a)
        }
        Command::Demo(mut a) => {
            a.quiet = quiet;
            cmd::demo::run(a)
        }
        Command::Flow(a) => cmd::flow::run(a),
        Command::Tomo(a) => cmd::tomo::run(a),
        Command::Gas(a) => cmd::gas::run(a),
        Command::Integrate(a) => cmd::integrate::run(a),
        Command::ImportDisplacement(a) => cmd::import_displacement::run(a),
        Command::Capture(mut a) => {
            a.quiet = quiet;
            cmd::capture::run(a)
        }
        Command::Node(a) => cmd::node::run(a),
        Command::Batch(mut a) => {
            a.quiet = quiet;
            cmd::batch::run(a)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gsis: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Every frame allocates image-sized planes (1–10 MB). glibc serves each from a fresh `mmap`
/// and unmaps it on free, so the kernel faults in and zeroes the same memory again and again:
/// 15 % of a `gsis run` on `lab-pipe` went to page faults. Serving them from the heap and
/// never trimming it keeps freed planes for the next frame; peak memory is unchanged.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; called before any thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}
