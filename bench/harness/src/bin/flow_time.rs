//! Times the default displacement method on one 640×480 random-dot pair (the plume jet of
//! `bench/flow`), fresh (`flow::displacement`) and with the reference prepared once
//! (`flow::Reference`, the pipeline's per-frame cost): `flow_time [REPS] [OUT.npy]` prints
//! `fresh_ms` and `prepared_ms` medians (wall) and the CPU-time medians; threads from `RAYON_NUM_THREADS`. With `OUT.npy`,
//! writes the prepared result there (for bit-equality checks between builds).

use std::time::Instant;

use gsis::flow::{displacement, Method, Reference};
use gsis::simulate::background::DotPattern;
use gsis::simulate::flow_cases::{render_pair, Field};

/// CPU time of all the process's threads so far, ms (`/proc/self/task/*/schedstat`): on a
/// loaded machine the CPU time of a single-thread run is a far steadier figure than its wall.
fn cpu_ms() -> f64 {
    let mut ns = 0u64;
    if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
        for t in dir.flatten() {
            if let Ok(s) = std::fs::read_to_string(t.path().join("schedstat")) {
                ns += s.split_whitespace().next().and_then(|x| x.parse().ok()).unwrap_or(0);
            }
        }
    }
    ns as f64 * 1e-6
}

fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let reps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(21);
    let pair = render_pair(Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, 640, 480, &DotPattern::default(), 7);
    let m = Method::default();
    let prepared = Reference::new(pair.reference.view(), &m)?;
    // Warm-up: thread pool, page faults of the first allocations.
    let mut est = prepared.displacement(pair.flow.view())?;
    let (mut fresh, mut prep, mut fresh_cpu, mut prep_cpu) = (vec![], vec![], vec![], vec![]);
    for _ in 0..reps {
        let (t, c) = (Instant::now(), cpu_ms());
        let e = displacement(pair.reference.view(), pair.flow.view(), &m)?;
        fresh.push(t.elapsed().as_secs_f64() * 1e3);
        fresh_cpu.push(cpu_ms() - c);
        let (t, c) = (Instant::now(), cpu_ms());
        est = prepared.displacement(pair.flow.view())?;
        prep.push(t.elapsed().as_secs_f64() * 1e3);
        prep_cpu.push(cpu_ms() - c);
        assert_eq!(e, est, "prepared and fresh results differ");
    }
    println!(
        "fresh_ms {:.2} prepared_ms {:.2} fresh_cpu_ms {:.2} prepared_cpu_ms {:.2}",
        median(fresh),
        median(prep),
        median(fresh_cpu),
        median(prep_cpu)
    );
    if let Some(out) = args.get(2) {
        gsis::io::npy::write_npy(std::path::Path::new(out), &est)?;
    }
    Ok(())
}
