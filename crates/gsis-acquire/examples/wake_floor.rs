//! The machine's own floor for the trigger spread: six bare threads, each waiting for the
//! same scheduled instants with [`Trigger::Schedule`] under the FIFO policy (as a node's
//! trigger thread does), and nothing else. Whatever spread these show comes from the machine
//! (the scheduler, the hypervisor), not from gsis.
//!
//! `cargo run --release -p gsis-acquire --example wake_floor -- [FRAMES] [PERIOD_MS]`

use std::time::Duration;

use gsis_acquire::clock::now_unix_ns;
use gsis_acquire::trigger::{RealtimeGuard, Trigger};

fn main() {
    let mut args = std::env::args().skip(1);
    let frames: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let period_ns: i64 = args.next().and_then(|a| a.parse::<i64>().ok()).unwrap_or(20) * 1_000_000;
    let first = now_unix_ns() + 200_000_000;
    let threads: Vec<_> = (0..6)
        .map(|_| {
            std::thread::spawn(move || {
                let realtime = RealtimeGuard::enter();
                let fifo = realtime.is_ok();
                let fired: Vec<i64> = (0..frames)
                    .map(|i| Trigger::Schedule.wait(first + i as i64 * period_ns, 0, Duration::ZERO).unwrap())
                    .collect();
                (fifo, fired)
            })
        })
        .collect();
    let runs: Vec<(bool, Vec<i64>)> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    let mut spread_ms: Vec<f64> = (0..frames)
        .map(|i| {
            let (lo, hi) =
                runs.iter().fold((i64::MAX, i64::MIN), |(lo, hi), (_, f)| (lo.min(f[i]), hi.max(f[i])));
            (hi - lo) as f64 * 1e-6
        })
        .collect();
    spread_ms.sort_by(f64::total_cmp);
    let at = |q: f64| spread_ms[((frames - 1) as f64 * q).round() as usize];
    println!(
        "bare trigger threads (6, FIFO {}), {frames} instants every {} ms: spread median {:.3} ms, p95 {:.3} ms, max {:.3} ms",
        runs.iter().all(|r| r.0),
        period_ns / 1_000_000,
        at(0.5),
        at(0.95),
        at(1.0)
    );
}
