//! Progress reporting of long work, so the library prints nothing itself: the command line
//! shows bars on a terminal and plain log lines otherwise.

/// Receives the pipeline's progress; implementations must be cheap and thread-safe.
pub trait Progress: Sync {
    /// A stage of `total` steps begins (`stage` is a short name: "flow", "tomo", ...).
    fn begin(&self, stage: &str, total: u64);
    /// `n` more steps of the current stage are done.
    fn advance(&self, n: u64);
    /// The current stage is done; `seconds` is its wall time.
    fn end(&self, stage: &str, seconds: f64);
    /// Something the user should know that does not stop the run.
    fn warn(&self, message: &str);
}

/// Reports nothing (tests, library users who do not care).
#[derive(Debug, Default, Clone, Copy)]
pub struct Silent;

impl Progress for Silent {
    fn begin(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn end(&self, _: &str, _: f64) {}
    fn warn(&self, _: &str) {}
}
