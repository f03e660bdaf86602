//! Progress of long work on the terminal: bars when stderr is a terminal, plain log lines
//! otherwise (CI logs, pipes), nothing with `--quiet`.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Instant;

use gsis::pipeline::Progress;
use indicatif::{ProgressBar, ProgressStyle};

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
                ProgressStyle::with_template("{msg:40} [{bar:30}] {pos}/{len} {elapsed}")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            bar.set_message(stage.to_string());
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
