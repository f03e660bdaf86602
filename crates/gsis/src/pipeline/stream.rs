//! Streaming mode of `gsis run` for sequences: frames are processed as they are read (and, in
//! follow mode, as they appear in the dataset while `gsis capture` writes it), each frame's
//! folder appears in OUT only when whole, a summary row per frame is appended to
//! `OUT/frames.jsonl` the moment it completes, and `summary.json` is rewritten (atomically)
//! after every frame, so a reader always finds whole files and an interrupted run loses at
//! most the frame in progress.
//!
//! Memory is bounded: the reader decodes at most one frame ahead of the frame being
//! processed, and only each frame's figures (no arrays) are kept for the summary.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ndarray::Array2;
use serde::{Deserialize, Serialize};

use super::schedule::add;
use super::{read_frame, Progress, RunOptions, Runner, Summary, Timings, WrittenFrame};
use crate::error::{Error, Result};
use crate::io::dataset::{open_dataset_with_rig, Dataset};
use crate::io::{owned, StagedDir};
use crate::plume::FrameFigures;

/// The per-frame summary file of a streaming run (one JSON object per line).
pub const FRAMES_FILE: &str = "frames.jsonl";

/// How a streaming run finds its frames.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamOptions {
    /// Keep watching the dataset for new frames after the ones present at the start.
    pub follow: bool,
    /// Seconds between two looks at the dataset in follow mode.
    pub poll_s: f64,
    /// Follow mode ends after this many seconds without a new frame.
    pub idle_exit_s: f64,
}

impl Default for StreamOptions {
    fn default() -> Self {
        StreamOptions { follow: false, poll_s: 0.2, idle_exit_s: 30.0 }
    }
}

/// One line of `frames.jsonl`: the frame's figures as in summary.json's `frames[]`, its stage
/// times (wall and CPU, as summary.json's `timing_s` and `cpu_s`), and when it completed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameRow {
    /// The frame's figures (`frames[]` of summary.json).
    #[serde(flatten)]
    pub figures: FrameFigures,
    /// Wall seconds per stage for this frame and `total`.
    pub timing_s: BTreeMap<String, f64>,
    /// CPU seconds of the process per stage for this frame.
    #[serde(default)]
    pub cpu_s: BTreeMap<String, f64>,
    /// Completion time, milliseconds since the Unix epoch.
    pub completed_unix_ms: u64,
}

/// What a streaming run did.
#[derive(Debug, Clone)]
pub struct StreamReport {
    /// The summary as last written.
    pub summary: Summary,
    /// Frames processed in this run.
    pub processed: usize,
    /// Frames found already done in OUT (an earlier, interrupted run) and skipped.
    pub resumed: usize,
    /// Frames that failed, with the reason; they are absent from OUT and from the rows.
    pub failed: Vec<(String, String)>,
    /// Wall seconds from the first frame read to the last frame written.
    pub frames_wall_s: f64,
}

/// Frames already completed in `out_dir` by an earlier streaming run.
fn done_rows(out_dir: &Path) -> Result<Vec<FrameRow>> {
    let path = out_dir.join(FRAMES_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(&path, e)),
    };
    let last = text.lines().count();
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<FrameRow>(line) {
            // A row counts only if its folder is there too (the row is written after the rename).
            Ok(r) if out_dir.join(&r.figures.frame).is_dir() => rows.push(r),
            Ok(_) => {}
            // A torn last line (killed while appending) is dropped; anything else is an error.
            Err(_) if i + 1 == last => {}
            Err(e) => return Err(Error::dataset(&path, format!("line {}: {e}", i + 1))),
        }
    }
    Ok(rows)
}

/// Prepares OUT for streaming: created if absent; an earlier streaming output (its marker or
/// its frames.jsonl) is resumed, and so is an OUT holding nothing but the staging leftovers of
/// dead gsis runs (a stream killed during its first frame); those leftovers are removed, and
/// nothing else ever is. Any other non-empty folder is refused, naming what is in it.
fn prepare_out(out_dir: &Path) -> Result<()> {
    if out_dir.exists() {
        if !out_dir.is_dir() {
            return Err(Error::dataset(out_dir, "exists and is not a folder"));
        }
        let mut foreign = Vec::new();
        let mut leftovers = Vec::new();
        for e in std::fs::read_dir(out_dir).map_err(|e| Error::io(out_dir, e))? {
            let e = e.map_err(|e| Error::io(out_dir, e))?;
            let name = e.file_name().to_string_lossy().into_owned();
            match owned::leftover_pid(&name) {
                Some(pid) if !owned::pid_alive(pid) => leftovers.push(e.path()),
                _ if name == owned::MARKER => {}
                _ => foreign.push(e.path()),
            }
        }
        let ours = owned::read_marker(out_dir).is_some() || out_dir.join(FRAMES_FILE).is_file();
        if !ours && !foreign.is_empty() {
            let shown: Vec<String> = foreign.iter().take(5).map(|p| p.display().to_string()).collect();
            return Err(Error::dataset(
                out_dir,
                format!(
                    "is not empty and holds no {FRAMES_FILE} of an earlier streaming run (it holds {}{}); choose another --out",
                    shown.join(", "),
                    if foreign.len() > 5 { format!(" and {} more", foreign.len() - 5) } else { String::new() }
                ),
            ));
        }
        for p in leftovers {
            let removed = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
            removed.map_err(|e| Error::io(&p, e))?;
        }
    }
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    if owned::read_marker(out_dir).is_none() {
        // The frames' folders carry markers of their own.
        owned::write_marker(
            out_dir,
            [FRAMES_FILE, "summary.json", "index.html", "path_length.svg", "path_length.png"]
                .map(String::from)
                .to_vec(),
        )?;
    }
    Ok(())
}

/// The frame files of every camera with their size and modification time: a frame is taken in
/// follow mode only once two looks see the same files, so a frame still being copied by
/// something that does not write atomically is not read half-written.
type Signature = Vec<(PathBuf, u64, Option<SystemTime>)>;

fn signature(ds: &Dataset, frame: &str) -> Signature {
    ds.cameras
        .iter()
        .filter_map(|c| c.frames.get(frame))
        .map(|p| {
            let m = std::fs::metadata(p).ok();
            (p.clone(), m.as_ref().map(|m| m.len()).unwrap_or(0), m.and_then(|m| m.modified().ok()))
        })
        .collect()
}

/// A frame's name, the seconds its decoding took, and its images (one per camera).
pub(super) type Delivery = (String, f64, Result<Vec<Array2<f32>>>);

/// The reader: sends every frame's decoded images in order, one ahead, leaving out `skip`; in
/// follow mode it looks at the dataset again until `idle_exit_s` pass without a new frame.
pub(super) fn reader(
    ds: &Dataset,
    sizes: &[(usize, usize)],
    skip: &BTreeSet<String>,
    opts: &StreamOptions,
    tx: SyncSender<Delivery>,
    progress: &dyn Progress,
) {
    let mut sent: BTreeSet<String> = skip.clone();
    let send = |frame: &str, ds: &Dataset| {
        let t = Instant::now();
        let images = read_frame(ds, frame, sizes);
        tx.send((frame.to_string(), t.elapsed().as_secs_f64(), images)).is_ok()
    };
    for frame in &ds.frames {
        if sent.insert(frame.clone()) && !send(frame, ds) {
            return;
        }
    }
    if !opts.follow {
        return;
    }
    let mut last_new = Instant::now();
    let mut seen: HashMap<String, Signature> = HashMap::new();
    let poll = Duration::from_secs_f64(opts.poll_s.max(0.01));
    while last_new.elapsed().as_secs_f64() < opts.idle_exit_s {
        std::thread::sleep(poll);
        let now = match open_dataset_with_rig(&ds.root, &ds.rig_path) {
            Ok(d) => d,
            Err(e) => {
                progress.warn(&format!("follow: {e}; looking again"));
                continue;
            }
        };
        for frame in &now.frames {
            if sent.contains(frame) {
                continue;
            }
            let sig = signature(&now, frame);
            if seen.get(frame) == Some(&sig) {
                sent.insert(frame.clone());
                last_new = Instant::now();
                if !send(frame, &now) {
                    return;
                }
            } else {
                seen.insert(frame.clone(), sig);
            }
        }
    }
}

fn unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

fn append_row(path: &Path, row: &FrameRow) -> Result<()> {
    let mut line = serde_json::to_string(row).map_err(|e| Error::stage("frames.jsonl", e.to_string()))?;
    line.push('\n');
    let mut f =
        std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| Error::io(path, e))?;
    f.write_all(line.as_bytes()).map_err(|e| Error::io(path, e))?;
    f.sync_data().map_err(|e| Error::io(path, e))
}

/// A frame being written: its name, when its processing began, and the writing thread, which
/// returns the written frame (or the error) and the frame's stage times.
type InFlight<'scope> =
    (String, Instant, std::thread::ScopedJoinHandle<'scope, (Result<WrittenFrame>, Timings)>);

/// Leaves `frame` out of the run after `e`: warned, kept in the summary's warnings and in the
/// report's failures.
fn fail(
    runner: &mut Runner,
    failed: &mut Vec<(String, String)>,
    frame: &str,
    e: Error,
    progress: &dyn Progress,
) {
    let w = format!("frame `{frame}` failed and is left out: {e}");
    progress.warn(&w);
    runner.push_warning(crate::field::Warning {
        frame: Some(frame.to_string()),
        camera: None,
        code: "frame_failed".into(),
        message: w,
    });
    failed.push((frame.to_string(), e.to_string()));
}

/// Streams the frames of `ds` into `out_dir` (see the module text). A frame
/// that fails (unreadable image, wrong size, a stage error) is reported in
/// [`StreamReport::failed`] and in the summary's warnings, and the stream goes on; errors of
/// the dataset itself (rig.toml, references, OUT) stop it.
pub fn run_stream(
    ds: &Dataset,
    out_dir: &Path,
    opts: &RunOptions,
    stream: &StreamOptions,
    progress: &dyn Progress,
) -> Result<StreamReport> {
    if !stream.follow {
        ds.check_frames()?;
    }
    prepare_out(out_dir)?;
    let rows_path = out_dir.join(FRAMES_FILE);
    let earlier = done_rows(out_dir)?;
    let skip: BTreeSet<String> = earlier.iter().map(|r| r.figures.frame.clone()).collect();
    let mut runner = Runner::new(ds, opts, progress)?;
    let resumed = earlier.len();
    runner.adopt_frames(earlier.into_iter().map(|r| r.figures).collect());
    if resumed > 0 {
        progress.warn(&format!("resuming: {resumed} frame(s) already in {}", out_dir.display()));
    }
    let sizes = runner.sizes().to_vec();
    let writer = runner.writer();
    let mut failed = Vec::new();
    let mut processed = 0;
    let t_frames = Instant::now();
    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = sync_channel::<Delivery>(1);
        let (sizes, skip, writer) = (&sizes, &skip, &writer);
        scope.spawn(move || reader(ds, sizes, skip, stream, tx, progress));
        // A frame's files are written on a thread of their own while the next frame is
        // processed; at most one is in flight, and frames are taken in (rows, summary) in order.
        let mut in_flight: Option<InFlight> = None;
        let settle = |job: InFlight,
                      runner: &mut Runner,
                      failed: &mut Vec<(String, String)>,
                      processed: &mut usize|
         -> Result<()> {
            let (frame, t0, handle) = job;
            let (done, t) = handle.join().unwrap_or_else(|_| {
                (Err(Error::stage(&frame, "the thread writing it panicked")), Timings::new())
            });
            match done {
                Ok(written) => {
                    let (figures, t) = runner.finish(written, t, progress);
                    let total_s = t0.elapsed().as_secs_f64() + t.get("read").map_or(0.0, |r| r.wall_s);
                    let mut timing_s: BTreeMap<String, f64> =
                        t.iter().map(|(stage, s)| (stage.clone(), s.wall_s)).collect();
                    timing_s.insert("total".to_string(), total_s);
                    let cpu_s = t.iter().filter_map(|(stage, s)| Some((stage.clone(), s.cpu_s?))).collect();
                    let row = FrameRow { figures, timing_s, cpu_s, completed_unix_ms: unix_ms() };
                    append_row(&rows_path, &row)?;
                    *processed += 1;
                }
                Err(e) => fail(runner, failed, &frame, e, progress),
            }
            runner.write_summary(out_dir)?;
            crate::volume::pvd::write_stream_collection(out_dir)?;
            Ok(())
        };
        for (frame, read_s, images) in rx {
            let t0 = Instant::now();
            let result = images.and_then(|images| runner.process(&frame, &images, progress));
            if let Some(job) = in_flight.take() {
                settle(job, &mut runner, &mut failed, &mut processed)?;
            }
            let (result, mut t) = match result {
                Ok(r) => r,
                Err(e) => {
                    fail(&mut runner, &mut failed, &frame, e, progress);
                    runner.write_summary(out_dir)?;
                    continue;
                }
            };
            add(&mut t, "read", read_s, None);
            // The frame's folder is staged and renamed, then its row is appended.
            let target = out_dir.join(&frame);
            let handle = scope.spawn(move || {
                let done = StagedDir::new(&target, true).and_then(|staged| {
                    let written = writer.write(staged.path(), result)?;
                    staged.commit()?;
                    Ok(written)
                });
                (done, t)
            });
            in_flight = Some((frame, t0, handle));
        }
        if let Some(job) = in_flight.take() {
            settle(job, &mut runner, &mut failed, &mut processed)?;
        }
        Ok(())
    })?;
    let frames_wall_s = t_frames.elapsed().as_secs_f64();
    let summary = runner.write_summary(out_dir)?;
    Ok(StreamReport { summary, processed, resumed, failed, frames_wall_s })
}
