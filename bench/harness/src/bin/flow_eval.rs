//! Accuracy and time of the displacement methods on the standard 640×480 random-dot cases:
//! `cargo run --release -p gsis-bench --bin flow_eval -- [farneback|opencv|dic|JSON] [reps]`
//! (JSON: Farnebäck parameters over the defaults; env CASE=a;b selects cases, PREP=1 times
//! the flow image alone against a prepared reference).

use std::time::Instant;

use gsis::flow::{displacement, FarnebackParams, Method};
use gsis::simulate::background::DotPattern;
use gsis::simulate::flow_cases::{errors, render_pair, Field};

/// CPU time of this process so far, ms (all threads, from /proc: load-independent, unlike
/// wall time on a shared machine); 0 where /proc is missing.
fn cpu_ms() -> f64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    dir.filter_map(|e| std::fs::read_to_string(e.ok()?.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .sum::<f64>()
        * 1e-6
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map(String::as_str).unwrap_or("farneback");
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let method = match which {
        "opencv" => Method::Farneback(FarnebackParams::opencv()),
        "opencv-linear" => Method::Farneback(FarnebackParams {
            interp: gsis::flow::Interp::Linear,
            ..FarnebackParams::opencv()
        }),
        j if j.starts_with('{') => Method::Farneback(serde_json::from_str(j).expect("params json")),
        other => other.parse().expect("method"),
    };
    let (w, h) = (640, 480);
    let sig: f64 = std::env::var("DOT_SIGMA").ok().and_then(|s| s.parse().ok()).unwrap_or(0.9);
    let clean = DotPattern { dot_sigma_px: sig, ..Default::default() };
    let noisy = DotPattern { bits: 8, noise_rms_counts: 2.0, ..Default::default() };
    let quant = DotPattern { bits: 8, ..Default::default() };
    let cases: Vec<(String, Field, &DotPattern)> = vec![
        ("t(0.5,0)".into(), Field::Translation { du_px: 0.5, dv_px: 0.0 }, &clean),
        ("t(0.3,0.2)".into(), Field::Translation { du_px: 0.3, dv_px: 0.2 }, &clean),
        ("t(1.3,-0.7)".into(), Field::Translation { du_px: 1.3, dv_px: -0.7 }, &clean),
        ("t(2.6,1.7)".into(), Field::Translation { du_px: 2.6, dv_px: 1.7 }, &clean),
        ("t(-4.1,2.3)".into(), Field::Translation { du_px: -4.1, dv_px: 2.3 }, &clean),
        ("rot0.1".into(), Field::Rotation { deg: 0.1 }, &clean),
        ("rot0.5".into(), Field::Rotation { deg: 0.5 }, &clean),
        ("rot1".into(), Field::Rotation { deg: 1.0 }, &clean),
        ("jet2".into(), Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, &clean),
        ("jet2s16".into(), Field::Jet { peak_px: 2.0, sigma_px: 16.0 }, &clean),
        ("blob2".into(), Field::Blob { peak_px: 2.0, sigma_px: 30.0 }, &clean),
        ("jet2-n8".into(), Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, &noisy),
        ("t(1.3,-0.7)-n8".into(), Field::Translation { du_px: 1.3, dv_px: -0.7 }, &noisy),
        ("jet2-q8".into(), Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, &quant),
        ("t(1.3,-0.7)-q8".into(), Field::Translation { du_px: 1.3, dv_px: -0.7 }, &quant),
    ];
    println!(
        "{:<16} {:>11} {:>11} {:>10} {:>9} {:>8} {:>8}",
        "case", "mean_rel_%", "rel_mean_%", "rms_px", "max_px", "ms", "cpu_ms"
    );
    let only = std::env::var("CASE").ok();
    for (i, (name, field, pat)) in cases.iter().enumerate() {
        if only.as_ref().is_some_and(|o| !o.split(';').any(|x| x == name)) {
            continue;
        }
        let pair = render_pair(*field, w, h, pat, 100 + i as u64);
        let mut best = f64::INFINITY;
        let mut best_cpu = f64::INFINITY;
        let mut est = None;
        // PREP=1: the reference prepared once (outside the timing), as the pipeline does.
        let prepared = std::env::var("PREP")
            .is_ok()
            .then(|| gsis::flow::Reference::new(pair.reference.view(), &method).expect("reference"));
        for _ in 0..reps {
            let (t, c) = (Instant::now(), cpu_ms());
            est = Some(match &prepared {
                Some(r) => r.displacement(pair.flow.view()).expect("flow"),
                None => displacement(pair.reference.view(), pair.flow.view(), &method).expect("flow"),
            });
            best = best.min(t.elapsed().as_secs_f64() * 1e3);
            best_cpu = best_cpu.min(cpu_ms() - c);
        }
        let est = est.unwrap();
        if std::env::var("DBG").is_ok() {
            let s = est.slice(ndarray::s![32..448, 32..608, ..]);
            let t = pair.w.slice(ndarray::s![32..448, 32..608, ..]);
            let n = s.len() as f64 / 2.0;
            let m = |a: &ndarray::ArrayView3<f32>, c: usize| {
                a.slice(ndarray::s![.., .., c]).iter().map(|&x| x as f64).sum::<f64>() / n
            };
            eprintln!("mean est ({:.5},{:.5}) truth ({:.5},{:.5})", m(&s, 0), m(&s, 1), m(&t, 0), m(&t, 1));
        }
        let e = errors(est.view(), pair.w.view(), 32, 0.1);
        println!(
            "{:<16} {:>11.4} {:>11.4} {:>10.5} {:>9.4} {:>8.1} {:>8.1}",
            name,
            100.0 * e.mean_rel_mag,
            100.0 * e.rel_mean_mag,
            e.rms_epe_px,
            e.max_epe_px,
            best,
            best_cpu
        );
    }
}
