//! Speed of the default tomography method (issue 5, must-show 3): one N × N slice of each
//! plume phantom on the calling thread, and a 240² × 640-slice volume through
//! `tomo::reconstruct_batch` on `RAYON_NUM_THREADS` threads.
//!
//! `cargo run --release -p gsis-bench --bin tomo_speed -- slice [N] [REPEATS]` prints per phantom the
//! median wall and mean thread-CPU milliseconds of `reconstruct_with` (projector set up once, as a
//! volume does), the relative L2 error and the pipe's half-maximum diameter;
//! `cargo run --release -p gsis-bench --bin tomo_speed -- volume [NZ] [REPEATS]` the median wall seconds
//! of the whole batch (geometry and projector set-up included, phantom synthesis not) and its
//! volume error. Environment variables `TV_<FIELD>` (e.g. `TV_FINE_ITERATIONS=6`) override
//! fields of `TvParams` for experiments; `NOISE=0.01` adds white noise of that fraction of the
//! peak projection.

use std::time::Instant;

use gsis::simulate::slice_phantom::{add_white_noise, Blob, Phantom};
use gsis::tomo::{self, Geometry, Method, Params, Projector};
use ndarray::{Array2, Array3, Axis};

fn geometry(n: usize) -> Geometry {
    let d = 120.0;
    Geometry::new(vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0], n, d / n as f64, n, d / n as f64, d)
        .expect("valid geometry")
}

/// CPU nanoseconds this thread has run (first field of /proc/thread-self/schedstat); 0 where
/// the file is missing.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// CPU seconds of the whole process (user + system, /proc/self/stat, clock ticks of 10 ms).
fn process_cpu_s() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let tail = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = tail.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn env<T: std::str::FromStr>(name: &str) -> Option<T> {
    std::env::var(name).ok().and_then(|s| s.parse().ok())
}

fn params() -> Params {
    let mut p = Params::default();
    let t = &mut p.tv;
    macro_rules! over {
        ($($f:ident),*) => {$(
            if let Some(v) = env(concat!("TV_", stringify!($f)).to_uppercase().as_str()) {
                t.$f = v;
            }
        )*};
    }
    over!(
        iterations,
        tolerance,
        lambda_rel,
        lambda_auto,
        discrepancy_tau,
        hull_rel,
        hull_margin_px,
        tv_scale,
        coarse_iterations,
        fine_iterations,
        pyramid,
        warm_iterations,
        warm_start_batch,
        fill_gap_deg,
        filled_view_weight
    );
    p
}

fn rel_l2(a: &Array2<f32>, b: &Array2<f32>) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum();
    let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
    (num / den).sqrt()
}

fn half_max_diameter_mm(x: &Array2<f32>, h: f64) -> f64 {
    let peak = x.iter().cloned().fold(0.0f32, |a, b| if b.abs() > a.abs() { b } else { a });
    let count = x.iter().filter(|&&v| v * peak.signum() >= 0.5 * peak.abs()).count();
    2.0 * (count as f64 * h * h / std::f64::consts::PI).sqrt()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn slice(n: usize, repeats: usize) {
    let g = geometry(n);
    let proj = Projector::new(&g);
    let p = params();
    let noise: f64 = env("NOISE").unwrap_or(0.0);
    let mut errs = Vec::new();
    for (name, ph) in [("jet", Phantom::jet()), ("pipe", Phantom::pipe()), ("blobs", Phantom::two_blobs())] {
        let truth = ph.sample(&g, 4);
        let mut sino = ph.sinogram_kg_m2(&g);
        if noise > 0.0 {
            add_white_noise(&mut sino, noise, 5);
        }
        let mut wall = Vec::new();
        let mut rec = None;
        // The kernel updates a thread's run time at scheduler ticks: CPU time is read over
        // all runs together and divided.
        let c0 = thread_cpu_ns();
        for _ in 0..repeats {
            let t0 = Instant::now();
            let r = tomo::reconstruct_with(&proj, sino.view(), Method::Tv, &p).expect("reconstruct");
            wall.push(t0.elapsed().as_secs_f64() * 1e3);
            rec = Some(r);
        }
        let cpu_ms = (thread_cpu_ns() - c0) as f64 * 1e-6 / repeats as f64;
        let rec = rec.expect("one run");
        let e = rel_l2(&rec, &truth);
        errs.push(e);
        println!(
            "N={n} {name:5}: median {:.2} ms wall, mean {cpu_ms:.2} ms thread CPU ({repeats} runs); rel L2 {e:.4}, half-max diameter {:.3} mm",
            median(wall),
            half_max_diameter_mm(&rec, g.voxel_mm)
        );
    }
    println!("N={n} mean rel L2 {:.4}", errs.iter().sum::<f64>() / errs.len() as f64);
}

fn volume(nz: usize, repeats: usize) {
    // A jet whose position, width and strength drift along Z (σ 6 → 10 mm, 0.6 → 0.3 kg/m³).
    let g = geometry(240);
    let mut stack = Array3::<f32>::zeros((nz, g.views(), g.bins));
    let mut truth = Array3::<f32>::zeros((nz, g.n, g.n));
    for iz in 0..nz {
        let z = iz as f64 / nz as f64;
        let ph = Phantom {
            blobs: vec![Blob::Gaussian {
                x_mm: -8.0 + 6.0 * z,
                y_mm: 6.0 - 4.0 * z,
                sigma_mm: 6.0 + 4.0 * z,
                amp_kg_m3: 0.6 - 0.3 * z,
            }],
        };
        stack.index_axis_mut(Axis(0), iz).assign(&ph.sinogram_kg_m2(&g));
        truth.index_axis_mut(Axis(0), iz).assign(&ph.sample(&g, 2));
    }
    let p = params();
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    let mut vol = None;
    for _ in 0..repeats {
        let (t0, c0) = (Instant::now(), process_cpu_s());
        vol = Some(tomo::reconstruct_batch(stack.view(), &g, Method::Tv, &p).expect("batch"));
        wall.push(t0.elapsed().as_secs_f64());
        cpu.push(process_cpu_s() - c0);
    }
    let vol = vol.expect("one run");
    let num: f64 = vol.iter().zip(&truth).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum();
    let den: f64 = truth.iter().map(|b| (*b as f64).powi(2)).sum();
    let mut walls = wall.clone();
    walls.sort_by(|a, b| a.total_cmp(b));
    println!(
        "volume 240² x {nz} on {} threads: median {:.3} s wall (runs {:?}), median {:.2} CPU-s; volume rel L2 {:.4}",
        rayon::current_num_threads(),
        median(wall),
        walls.iter().map(|w| (w * 1e3).round() / 1e3).collect::<Vec<_>>(),
        median(cpu),
        (num / den).sqrt()
    );
}

/// What the discrepancy rule sees: per noise level and phantom, the chosen λ, the residual and
/// the noise, both relative to the data norm.
fn auto(n: usize) {
    let g = geometry(n);
    let p = params();
    let ext =
        tomo::wedge::fill_geometry(&g, p.tv.fill_gap_deg).expect("geometry").map(|ge| Projector::new(&ge));
    let ext = ext.expect("wedge views");
    for noise in [0.0, 0.01, 0.03, 0.05] {
        for (name, ph) in
            [("jet", Phantom::jet()), ("pipe", Phantom::pipe()), ("blobs", Phantom::two_blobs())]
        {
            let mut sino = ph.sinogram_kg_m2(&g);
            if noise > 0.0 {
                add_white_noise(&mut sino, noise, 5);
            }
            let filled = tomo::wedge::fill_sinogram(sino.view(), &g.angles_deg, p.tv.fill_gap_deg);
            let (rec, rep) =
                tomo::regularised::reconstruct_tv_filled(&ext, filled.view(), &p.tv, None, g.views())
                    .expect("tv");
            let bnorm = filled.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            let noise_rel = rep.noise_kg_m2 * (filled.len() as f64).sqrt() / bnorm;
            println!(
                "N={n} noise {noise:.2} {name:5}: λ_rel {:.4}, residual {:.4}, noise {:.4} (of ‖b‖), rel L2 {:.4}, d {:.2} mm",
                rep.lambda_rel,
                rep.residual_rel,
                noise_rel,
                rel_l2(&rec, &ph.sample(&g, 4)),
                half_max_diameter_mm(&rec, g.voxel_mm)
            );
        }
    }
}

/// The projector pair alone: forward and adjoint over a 25 mm-radius support (the size of the
/// jet's hull) with the nine views of the wedge-filled geometry; thread-CPU ns per voxel·view.
fn proj(n: usize, repeats: usize) {
    let g = geometry(n);
    let ge = tomo::wedge::fill_geometry(&g, 20.0).expect("fill").expect("views added");
    let p = Projector::new(&ge);
    let support = tomo::Support::from_fn(n, |iy, ix| {
        let (x, y) = (g.coord_mm(ix) + 8.0, g.coord_mm(iy) - 6.0);
        x * x + y * y <= 25.0 * 25.0
    });
    let x = Phantom::jet().sample(&g, 1);
    let xs = x.as_slice().expect("standard");
    let mut sino = vec![0.0f32; ge.views() * ge.bins];
    let mut back = vec![0.0f32; n * n];
    let mut scratch = vec![0.0f64; p.scratch_len()];
    let ops = (support.len() * ge.views() * repeats) as f64;
    let c0 = thread_cpu_ns();
    for _ in 0..repeats {
        p.forward(xs, &support, &mut sino, &mut scratch);
    }
    let c1 = thread_cpu_ns();
    for _ in 0..repeats {
        p.adjoint(&sino, &support, &mut back, &mut scratch);
    }
    let c2 = thread_cpu_ns();
    let check: f64 = back.iter().map(|&v| v as f64).sum();
    println!(
        "N={n} support {} voxels x {} views: forward {:.2} ns, adjoint {:.2} ns per voxel-view (thread CPU, {repeats} runs); checksum {check:.6e}",
        support.len(),
        ge.views(),
        (c1 - c0) as f64 / ops,
        (c2 - c1) as f64 / ops
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("slice");
    let arg = |i: usize, d: usize| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    match mode {
        "slice" => slice(arg(2, 320), arg(3, 7)),
        "volume" => volume(arg(2, 640), arg(3, 5)),
        "auto" => auto(arg(2, 160)),
        "proj" => proj(arg(2, 320), arg(3, 200)),
        other => eprintln!("unknown mode {other:?}: slice [N] [REPEATS] | volume [NZ] [REPEATS]"),
    }
}
