//! Accuracy of ρ* (line-integrated density) from real images against a dataset's truth:
//! `cargo run --release -p gsis-bench --bin rho_accuracy -- [DATASET] [VARIANT]` (default: the
//! independent lab-pipe example; VARIANT one of `fb` (forward+backward mean, the old
//! pipeline), `fwd`, `bwd`, `truth`, `refine` (fb then pixel-scale refinement), `refine-fwd`, `refine-prepared` (as `refine-fwd`
//! through a `RefineReference` prepared once; `REPEAT=n` times the refinement n times)).
//! Prints per camera the mean ρ* error over columns 300..340 of the peak row, the error at the
//! peak and the peak-normalised RMS over the image. Truth: `truth/frame_0001/camK/` (or cam0's).

use std::path::{Path, PathBuf};
use std::time::Instant;

use gsis::flow::refine::RefineReference;
use gsis::flow::{displacement, ray_from_measured, refine_ray, Method, RefineParams};
use gsis::io::dataset::open_dataset;
use gsis::io::npy::read_npy;
use gsis::poisson::{camera_c_kg_m2, line_integral, peak_normalised_rms};
use ndarray::{Array2, Array3, Ix2, Ix3};

fn truth(root: &Path, k: usize, name: &str) -> Option<ndarray::ArrayD<f32>> {
    let dir = root.join("truth/frame_0001");
    let p = dir.join(format!("cam{k}")).join(name);
    let p = if p.exists() { p } else { dir.join("cam0").join(name) };
    read_npy(&p).ok()
}

/// CPU time of this process so far (ms, all threads, from /proc; NaN where unavailable): on
/// the shared machine wall time measures the load, CPU time the work.
fn cpu_ms() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return f64::NAN };
    let mut ns = 0u64;
    for t in tasks.flatten() {
        if let Ok(s) = std::fs::read_to_string(t.path().join("schedstat")) {
            ns += s.split_whitespace().next().and_then(|x| x.parse::<u64>().ok()).unwrap_or(0);
        }
    }
    ns as f64 / 1e6
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let root = args.get(1).map(PathBuf::from).unwrap_or_else(gsis::example_dataset);
    let variant = args.get(2).cloned().unwrap_or_else(|| "refine".into());
    let mut rp = RefineParams::default();
    if let Ok(s) = std::env::var("SMOOTH") {
        rp.smoothness = s.parse()?;
    }
    if let Ok(s) = std::env::var("EDGE") {
        rp.edge_scale = s.parse()?;
    }
    if let Ok(s) = std::env::var("DEGREE") {
        rp.spline_degree = s.parse()?;
    }
    if let Ok(s) = std::env::var("BLUR") {
        rp.presmooth_px = s.parse()?;
    }
    if let Ok(s) = std::env::var("STEPS") {
        rp.steps = s.parse()?;
    }
    if let Ok(s) = std::env::var("CGIT") {
        rp.cg_iterations = s.parse()?;
    }
    if let Ok(s) = std::env::var("PRIOR") {
        rp.prior = match s.as_str() {
            "charbonnier" => gsis::flow::refine::PriorShape::Charbonnier,
            _ => gsis::flow::refine::PriorShape::Cauchy,
        };
    }
    if let Ok(s) = std::env::var("ZW") {
        rp.zero_weight = s.parse()?;
    }
    if let Ok(s) = std::env::var("ZS") {
        rp.zero_scale_px = s.parse()?;
    }
    let ds = open_dataset(&root)?;
    let rig = &ds.rig.rig;
    let frame = ds.frames.first().ok_or("no frame")?.clone();
    let method = Method::default();
    println!("dataset {}  variant {variant}", root.display());
    // REPEAT=n times the refinement n times (median reported) with the reference prepared once;
    // CPU time of the process (all threads) unless WALL is set. CAM=k scores one camera only.
    let repeat: usize = std::env::var("REPEAT").ok().and_then(|s| s.parse().ok()).unwrap_or(1).max(1);
    println!(
        "{:<5} {:>10} {:>10} {:>10} {:>8} {:>10} {:>10}",
        "cam", "mean_%", "peak_%", "pnrms_%", "s", "prep_ms", "refine_ms"
    );
    let mut refine_ms_all = Vec::new();
    let mut sum = [0.0f64; 3];
    let only: Option<usize> = std::env::var("CAM").ok().and_then(|s| s.parse().ok());
    for k in 0..rig.cameras.len() {
        if only.is_some_and(|c| c != k) {
            continue;
        }
        let reference = ds.reference(k)?;
        let img = ds.frame(k, &frame, reference.dim())?;
        let c = camera_c_kg_m2(rig, &rig.cameras[k]);
        let t0 = Instant::now();
        let (mut prep_ms, mut refine_ms) = (f64::NAN, f64::NAN);
        let fwd = || -> Result<Array3<f32>, gsis::Error> {
            Ok(ray_from_measured(&displacement(reference.view(), img.view(), &method)?))
        };
        let bwd = || -> Result<Array3<f32>, gsis::Error> {
            Ok(displacement(img.view(), reference.view(), &method)?.mapv(|x| -x))
        };
        let fb = || -> Result<Array3<f32>, gsis::Error> {
            let mut a = fwd()?;
            a.zip_mut_with(&bwd()?, |x, &y| *x = 0.5 * (*x + y));
            Ok(a)
        };
        let w_ray: Array3<f32> = match variant.as_str() {
            "fwd" => fwd()?,
            "bwd" => bwd()?,
            "fb" => fb()?,
            "truth" => truth(&root, k, "displacement_ray.npy")
                .ok_or("no truth w_ray")?
                .into_dimensionality::<Ix3>()?,
            "refine" => refine_ray(reference.view(), img.view(), fb()?.view(), &rp)?,
            "refine-truth" => {
                let t = truth(&root, k, "displacement_ray.npy")
                    .ok_or("no truth w_ray")?
                    .into_dimensionality::<Ix3>()?;
                refine_ray(reference.view(), img.view(), t.view(), &rp)?
            }
            "refine-fwd" => refine_ray(reference.view(), img.view(), fwd()?.view(), &rp)?,
            "refine-prepared" => {
                let init = fwd()?;
                let t = Instant::now();
                let prepared = RefineReference::new(reference.view(), &rp)?;
                prep_ms = 1e3 * t.elapsed().as_secs_f64();
                let mut times = Vec::new();
                let mut out = None;
                for _ in 0..repeat {
                    let (t, c) = (Instant::now(), cpu_ms());
                    // Run on a pool worker (the caller sleeps): CPU time is then the work itself,
                    // not a worker spinning while this thread runs serial code.
                    out = Some(rayon::scope(|_| prepared.refine_ray(img.view(), init.view()))?);
                    let wall = 1e3 * t.elapsed().as_secs_f64();
                    let cpu = cpu_ms() - c;
                    times.push(if std::env::var("WALL").is_ok() || cpu.is_nan() { wall } else { cpu });
                }
                times.sort_by(f64::total_cmp);
                refine_ms = times[times.len() / 2];
                refine_ms_all.push(refine_ms);
                out.expect("at least one run")
            }
            other => return Err(format!("unknown variant {other}").into()),
        };
        let secs = t0.elapsed().as_secs_f64();
        let rho: Array2<f32> = match std::env::var("RHO_DIR") {
            Ok(d) => {
                read_npy(&Path::new(&d).join(format!("{frame}/{}/line_integral.npy", rig.cameras[k].name)))?
                    .into_dimensionality::<Ix2>()?
            }
            Err(_) => {
                // BC=drows: ρ* = 0 on the first and last rows (measured flux on the columns); BC=flux:
                // measured flux everywhere; default: the stage's default (Auto).
                let mut pp = gsis::poisson::PoissonParams::default();
                match std::env::var("BC").as_deref() {
                    Ok("drows") => pp.boundary = gsis::poisson::BoundaryMode::DirichletRowsMeasuredColumns,
                    Ok("flux") => pp.boundary = gsis::poisson::BoundaryMode::MeasuredFlux,
                    _ => {}
                }
                line_integral(w_ray.view(), c, &pp)?
            }
        };
        let tr: Array2<f32> =
            truth(&root, k, "line_integral.npy").ok_or("no truth ρ*")?.into_dimensionality::<Ix2>()?;
        if let Ok(d) = std::env::var("MAPDIR") {
            // Error maps for inspection: ρ*, its truth and the w_ray estimate.
            let d = Path::new(&d);
            std::fs::create_dir_all(d)?;
            gsis::io::npy::write_npy(&d.join(format!("cam{k}_rho.npy")), &rho)?;
            gsis::io::npy::write_npy(&d.join(format!("cam{k}_truth.npy")), &tr)?;
            gsis::io::npy::write_npy(&d.join(format!("cam{k}_wray.npy")), &w_ray)?;
        }
        let (h, w) = tr.dim();
        // Peak row of the truth.
        let (mut pv, mut pu, mut pk) = (0, 0, 0.0f32);
        for v in 0..h {
            for u in 0..w {
                if tr[[v, u]].abs() > pk {
                    (pv, pu, pk) = (v, u, tr[[v, u]].abs());
                }
            }
        }
        let (u0, u1) = (w * 300 / 640, w * 340 / 640);
        let mean = |a: &Array2<f32>| (u0..u1).map(|u| a[[pv, u]] as f64).sum::<f64>() / (u1 - u0) as f64;
        let e_mean = 100.0 * (mean(&rho) / mean(&tr) - 1.0);
        let e_peak = 100.0 * (rho[[pv, pu]] as f64 / tr[[pv, pu]] as f64 - 1.0);
        let pn = 100.0 * peak_normalised_rms(rho.view(), tr.view());
        sum[0] += e_mean.abs();
        sum[1] += e_mean;
        sum[2] += pn;
        if std::env::var("PROFILE").is_ok() {
            // Error along the column u = pu, every 4 rows, in % of the peak.
            for v in (pv.saturating_sub(60)..(pv + 60).min(h)).step_by(3) {
                print!("{v}:{:+.2} ", 100.0 * (rho[[v, pu]] - tr[[v, pu]]) / pk);
            }
            println!("\n  row {pv} at u:");
            for u in (0..w).step_by(40) {
                print!("{u}:{:+.2} ", 100.0 * (rho[[pv, u]] - tr[[pv, u]]) / pk);
            }
            println!();
        }
        println!("cam{k:<2} {e_mean:>+10.2} {e_peak:>+10.2} {pn:>10.2} {secs:>8.2} {prep_ms:>10.1} {refine_ms:>10.1}");
    }
    let n = rig.cameras.len() as f64;
    println!(
        "mean |mean_%| {:.2}  mean bias {:+.2} %  mean pnrms {:.2} %",
        sum[0] / n,
        sum[1] / n,
        sum[2] / n
    );
    if !refine_ms_all.is_empty() {
        refine_ms_all.sort_by(f64::total_cmp);
        println!(
            "median refine over cameras {:.1} ms (REPEAT={repeat})",
            refine_ms_all[refine_ms_all.len() / 2]
        );
    }
    Ok(())
}
