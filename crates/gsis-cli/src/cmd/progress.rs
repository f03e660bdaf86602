//! Progress of long work on the terminal: bars when stderr is a terminal, plain log lines
//! otherwise (CI logs, pipes), nothing with `--quiet`.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use gsis::pipeline::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// The global `-q` (0), default (1) or `-v` (2).
static VERBOSITY: AtomicU8 = AtomicU8::new(1);

/// Sets the global verbosity from `-q` and `-v` (main, once).
pub fn set_verbosity(quiet: bool, verbose: bool) {
    VERBOSITY.store(
        if quiet {
            0
        } else if verbose {
            2
        } else {
            1
        },
        Ordering::Relaxed,
    );
}

/// Whether `-q` was given.
pub fn quiet() -> bool {
    VERBOSITY.load(Ordering::Relaxed) == 0
}

/// Whether `-v` was given.
pub fn verbose() -> bool {
    VERBOSITY.load(Ordering::Relaxed) == 2
}

/// Steps of at least this wall time report it after them, s.
pub const LONG_STEP_S: f64 = 1.0;

/// The command line's [`Progress`].
pub struct Reporter {
    quiet: bool,
    terminal: bool,
    bar: Mutex<Option<ProgressBar>>,
    start: Instant,
}

impl Reporter {
    /// A reporter for stderr.
    pub fn new(quiet: bool) -> Self {
        Reporter {
            quiet,
            terminal: std::io::stderr().is_terminal(),
            bar: Mutex::new(None),
            start: Instant::now(),
        }
    }

    /// Prints an information line (not in quiet mode).
    pub fn info(&self, message: &str) {
        if !self.quiet {
            self.println(message);
        }
    }

    /// Runs `work`, one call that reports no steps of its own, as the stage `stage`: a spinner
    /// with the elapsed time on a terminal; after it, its wall time when that reached
    /// [`LONG_STEP_S`] (every step's with `-v`, which also marks each start in a log); nothing
    /// with `-q`.
    pub fn step<T>(&self, stage: &str, work: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let spinner = (!self.quiet && self.terminal).then(|| {
            let s = ProgressBar::new_spinner();
            s.set_style(
                ProgressStyle::with_template("{spinner} {msg:60} {elapsed}")
                    .expect("valid template")
                    .tick_chars("|/-\\ "),
            );
            s.set_message(fit(stage, 60));
            s.enable_steady_tick(std::time::Duration::from_millis(120));
            s
        });
        if !self.quiet && !self.terminal && verbose() {
            eprintln!("[{:7.2} s] {stage}", self.start.elapsed().as_secs_f64());
        }
        let out = work();
        if let Some(s) = spinner {
            s.finish_and_clear();
        }
        let seconds = t.elapsed().as_secs_f64();
        if !self.quiet && (seconds >= LONG_STEP_S || verbose()) {
            eprintln!("{stage}: {seconds:.2} s");
        }
        out
    }

    fn println(&self, message: &str) {
        match self.bar.lock().ok().and_then(|b| b.clone()) {
            Some(bar) => bar.println(message),
            None => eprintln!("{message}"),
        }
    }
}

impl Progress for Reporter {
    fn begin(&self, stage: &str, total: u64) {
        if self.quiet {
            return;
        }
        if self.terminal {
            let bar = ProgressBar::new(total);
            bar.set_style(
                // At most 80 columns: 36 + 26 + a count of up to 9 and the elapsed time.
                ProgressStyle::with_template("{msg:36} [{bar:24}] {pos}/{len} {elapsed}")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            bar.set_message(fit(stage, 36));
            if let Ok(mut b) = self.bar.lock() {
                if let Some(old) = b.replace(bar) {
                    old.finish_and_clear();
                }
            }
        } else {
            eprintln!("[{:7.2} s] {stage} ({total} steps)", self.start.elapsed().as_secs_f64());
        }
    }

    fn advance(&self, n: u64) {
        if let Ok(b) = self.bar.lock() {
            if let Some(bar) = b.as_ref() {
                bar.inc(n);
            }
        }
    }

    fn end(&self, stage: &str, seconds: f64) {
        if let Ok(mut b) = self.bar.lock() {
            if let Some(bar) = b.take() {
                bar.finish_and_clear();
            }
        }
        if !self.quiet {
            eprintln!("{stage}: {seconds:.2} s");
        }
    }

    fn warn(&self, message: &str) {
        self.println(&format!("gsis: warning: {message}"));
    }
}

/// `s` cut to `width` characters, the cut marked with an ellipsis.
pub fn fit(s: &str, width: usize) -> String {
    if s.chars().count() <= width {
        return s.to_string();
    }
    let mut out: String = s.chars().take(width.saturating_sub(1)).collect();
    out.push('…');
    out
}
