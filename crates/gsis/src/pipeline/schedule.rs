//! When the work of [`super::Run::process_frame`] happens: the next frame's images decoded on
//! a thread of their own while the current one is processed, a frame's files written on a
//! thread of their own while the next frame is processed (the writes, mostly the kernel's
//! copying into the page cache, then fill the time a core would otherwise wait in the frame's
//! serial parts), the last frame's files written as its results become ready, and the stage
//! times of summary.json.
//!
//! Stage times: `timing_s` holds each stage's wall seconds (the cameras go through a stage
//! together, so a stage's wall time is the time from its first camera's start to its last
//! camera's end), `cpu_s` the CPU seconds of the whole process while the stage ran (every
//! core; the reading of the next frame and the writing of the previous one, which overlap the
//! stages, included). `read` and `write` run beside the processing on threads of their own:
//! their wall seconds overlap the other stages' and they have no `cpu_s` of their own.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::thread::{Scope, ScopedJoinHandle};
use std::time::Instant;

use ndarray::{Array2, Array3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    frame_field, outputs, setup, stream, summary, CameraFrame, EarlyOutputs, FrameResult, Hooks, Later,
    Progress, Run, RunOptions, StreamOptions, Summary,
};
use crate::error::{Error, Result};
use crate::io::dataset::Dataset;
use crate::volume::IndexEntry;
use crate::{field, plume};

/// Seconds one stage took.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// Wall seconds.
    pub wall_s: f64,
    /// CPU seconds of the process meanwhile (`None` for the work beside the processing).
    pub cpu_s: Option<f64>,
}

/// Seconds per stage.
pub(crate) type Timings = BTreeMap<String, StageTime>;

/// Adds `wall_s` (and `cpu_s`) to `stage` of `t`.
pub(crate) fn add(t: &mut Timings, stage: &str, wall_s: f64, cpu_s: Option<f64>) {
    let e = t.entry(stage.to_string()).or_default();
    e.wall_s += wall_s;
    e.cpu_s = match (e.cpu_s, cpu_s) {
        (Some(a), Some(b)) => Some(a + b),
        (a, b) => a.or(b),
    };
}

/// CPU seconds of the whole process so far, every thread's (NaN if the clock is unavailable).
fn process_cpu_s() -> f64 {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec into `t`, which outlives the call.
    if unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) } != 0 {
        return f64::NAN;
    }
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// Records the stage times of one frame (or of the set-up).
#[derive(Debug, Default)]
pub(crate) struct Clock(Mutex<Timings>);

impl Clock {
    /// Runs `f` as (a part of) `stage`, adding its wall and CPU seconds.
    pub(crate) fn stage<T>(&self, stage: &str, f: impl FnOnce() -> T) -> T {
        let (t0, c0) = (Instant::now(), process_cpu_s());
        let r = f();
        let (wall_s, cpu_s) = (t0.elapsed().as_secs_f64(), process_cpu_s() - c0);
        add(&mut self.0.lock().unwrap_or_else(|e| e.into_inner()), stage, wall_s, Some(cpu_s));
        r
    }

    /// The times recorded.
    pub(crate) fn take(self) -> Timings {
        self.0.into_inner().unwrap_or_else(|e| e.into_inner())
    }
}

/// The images of one frame, every camera's, canonical orientation, checked against the
/// references' sizes (read in parallel: decoding is most of it).
pub(crate) fn read_frame(ds: &Dataset, frame: &str, sizes: &[(usize, usize)]) -> Result<Vec<Array2<f32>>> {
    (0..ds.cameras.len()).into_par_iter().map(|k| ds.frame(k, frame, (sizes[k].1, sizes[k].0))).collect()
}

/// Writes the files of section 6 for one frame: [`Runner::writer`] makes one; it owns what it
/// needs, so a frame's files can be written on another thread while the next frame is
/// processed.
#[derive(Debug, Clone)]
pub(crate) struct FrameWriter {
    rig: crate::geometry::Rig,
    grid: crate::geometry::Grid,
    rho0_kg_m3: f64,
    opts: RunOptions,
}

/// A frame whose files are written: its index entries, figures and field figures and
/// warnings, and the wall seconds of its writes, for [`Runner::finish`].
#[derive(Debug)]
pub(crate) struct WrittenFrame {
    entries: Vec<IndexEntry>,
    figures: plume::FrameFigures,
    fields: Vec<field::CameraField>,
    warnings: Vec<field::Warning>,
    write_s: f64,
}

impl FrameWriter {
    /// Writes `result`'s files into `frame_dir` (named in index.html as `<frame>/…` under the
    /// output folder). The per-camera arrays are dropped once written.
    pub(crate) fn write(&self, frame_dir: &Path, result: FrameResult) -> Result<WrittenFrame> {
        let t0 = Instant::now();
        let entries =
            outputs::write_frame(frame_dir, &self.rig, &self.grid, self.rho0_kg_m3, &result, &self.opts)?;
        let (fields, warnings) = frame_field(&result.cameras);
        let write_s = t0.elapsed().as_secs_f64();
        Ok(WrittenFrame { entries, figures: result.figures, fields, warnings, write_s })
    }
}

/// A write on a thread of its own: the index entries and the wall seconds it took.
type WriteJob<'scope> = ScopedJoinHandle<'scope, (Result<Vec<IndexEntry>>, f64)>;

/// Writes a frame's files as its results become ready ([`EarlyOutputs`]): each camera's files
/// on a thread of their own while the tomography runs, the volume's raw files while the plume
/// figures are computed, so that a frame with no next frame to hide its writes behind (a run's
/// last, or only, frame) waits on the disk for as little as it can.
struct EarlyWriter<'scope, 'env> {
    scope: &'scope Scope<'scope, 'env>,
    writer: &'env FrameWriter,
    dir: &'env Path,
    frame: &'env str,
    cameras: Mutex<Option<WriteJob<'scope>>>,
    volume: Mutex<Option<WriteJob<'scope>>>,
}

impl EarlyOutputs for EarlyWriter<'_, '_> {
    fn cameras_ready(&self, cameras: &Arc<Vec<CameraFrame>>) {
        let (cameras, w, dir, frame) = (Arc::clone(cameras), self.writer, self.dir, self.frame);
        let job = self.scope.spawn(move || {
            timed_write(|| outputs::write_camera_files(dir, &w.rig, frame, &cameras, &w.opts, false))
        });
        *lock(&self.cameras) = Some(job);
    }

    fn volume_ready(&self, volume: &Arc<Array3<f32>>) {
        let (volume, w, dir, frame) = (Arc::clone(volume), self.writer, self.dir, self.frame);
        let job = self.scope.spawn(move || {
            timed_write(|| Ok(vec![outputs::write_volume_files(dir, frame, &w.grid, &volume, w.rho0_kg_m3)?]))
        });
        *lock(&self.volume) = Some(job);
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn timed_write(f: impl FnOnce() -> Result<Vec<IndexEntry>>) -> (Result<Vec<IndexEntry>>, f64) {
    let t0 = Instant::now();
    (f(), t0.elapsed().as_secs_f64())
}

/// The index entries and seconds of a write on a thread of its own (none if it never began).
fn joined(job: Option<WriteJob>) -> (Result<Vec<IndexEntry>>, f64) {
    match job {
        None => (Ok(Vec::new()), 0.0),
        Some(job) => {
            job.join().unwrap_or_else(|_| (Err(Error::stage("write", "a writing thread panicked")), 0.0))
        }
    }
}

/// A run prepared for one dataset ([`Run`]) and what it has gathered so far for the summary:
/// every frame is processed and written one at a time, so memory does not grow with the
/// number of frames.
pub(crate) struct Runner<'a> {
    run: Run<'a>,
    /// The run's stage times so far, summed over frames.
    timings: Timings,
    frames: Vec<plume::FrameFigures>,
    /// Per frame of `frames`, its cameras' field figures.
    frame_fields: Vec<Vec<field::CameraField>>,
    warnings: Vec<field::Warning>,
    index: Vec<IndexEntry>,
    t0: Instant,
    cpu0: f64,
}

impl<'a> Runner<'a> {
    /// Checks the options and sets up everything the frames share (references read and
    /// averaged, alignment fitted, grid and physics).
    pub(crate) fn new(ds: &'a Dataset, opts: &RunOptions, progress: &dyn Progress) -> Result<Self> {
        let (t0, cpu0) = (Instant::now(), process_cpu_s());
        opts.validate().map_err(|(k, why)| Error::param(k, why))?;
        for w in &ds.warnings {
            progress.warn(w);
        }
        let warnings = ds.warnings.iter().map(|w| field::Warning::run("dataset", w.clone())).collect();
        let clock = Clock::default();
        let st = clock.stage("setup", || setup::setup(ds, opts, progress))?;
        Ok(Runner {
            run: Run { ds, st, opts: opts.clone() },
            timings: clock.take(),
            frames: Vec::new(),
            frame_fields: Vec::new(),
            warnings,
            index: Vec::new(),
            t0,
            cpu0,
        })
    }

    /// Image size `(W, H)` of each camera, in rig order.
    /// The prepared run (for the entries that do not start from images, [`super::displacement`]).
    pub(crate) fn run(&self) -> &Run<'a> {
        &self.run
    }

    pub(crate) fn sizes(&self) -> &[(usize, usize)] {
        &self.run.st.sizes
    }

    /// Processes one frame from its images (one per camera, as [`read_frame`] returns them);
    /// returns the result and the frame's stage times.
    pub(crate) fn process(
        &self,
        frame: &str,
        images: &[Array2<f32>],
        progress: &dyn Progress,
    ) -> Result<(FrameResult, Timings)> {
        let clock = Clock::default();
        let result =
            self.run.process_frame(frame, images, &Hooks { clock: &clock, progress, early: &Later })?;
        Ok((result, clock.take()))
    }

    /// [`Self::process`] and then [`FrameWriter::write`] into `frame_dir`, with the writes
    /// moved forward ([`EarlyWriter`]): the same files and figures as the two calls.
    pub(crate) fn process_and_write(
        &self,
        frame: &str,
        images: &[Array2<f32>],
        frame_dir: &Path,
        progress: &dyn Progress,
    ) -> Result<(WrittenFrame, Timings)> {
        let writer = self.writer();
        let clock = Clock::default();
        let (result, camera_files, volume_files) = std::thread::scope(|scope| {
            let early = EarlyWriter {
                scope,
                writer: &writer,
                dir: frame_dir,
                frame,
                cameras: Mutex::new(None),
                volume: Mutex::new(None),
            };
            let result =
                self.run.process_frame(frame, images, &Hooks { clock: &clock, progress, early: &early });
            let camera_files = joined(lock(&early.cameras).take());
            let volume_files = joined(lock(&early.volume).take());
            (result, camera_files, volume_files)
        });
        let result = result?;
        let t0 = Instant::now();
        let pictures = outputs::write_volume_pictures(
            frame_dir,
            &writer.rig,
            &writer.grid,
            result.volume.view(),
            &result.figures,
            &writer.opts,
        )?;
        let mut entries = volume_files.0?;
        entries.extend(pictures);
        entries.extend(camera_files.0?);
        let write_s = t0.elapsed().as_secs_f64() + camera_files.1 + volume_files.1;
        let (fields, warnings) = frame_field(&result.cameras);
        let written = WrittenFrame { entries, figures: result.figures, fields, warnings, write_s };
        Ok((written, clock.take()))
    }

    /// What writes a frame's files, owning its share of the run's settings, so that it can
    /// run on a thread of its own while the next frame is processed (see [`FrameWriter`]).
    pub(crate) fn writer(&self) -> FrameWriter {
        FrameWriter {
            rig: self.run.ds.rig.rig.clone(),
            grid: self.run.st.grid,
            rho0_kg_m3: self.run.st.rho0_kg_m3,
            opts: self.run.opts.clone(),
        }
    }

    /// Takes a written frame into the run: its index entries, its figures for the summary
    /// (returned), a warning if no slice held a plume.
    pub(crate) fn finish(
        &mut self,
        written: WrittenFrame,
        mut timings: Timings,
        progress: &dyn Progress,
    ) -> (plume::FrameFigures, Timings) {
        let WrittenFrame { entries, mut figures, fields, warnings, write_s } = written;
        add(&mut timings, "write", write_s, None);
        for (stage, t) in &timings {
            add(&mut self.timings, stage, t.wall_s, t.cpu_s);
        }
        self.index.extend(entries);
        self.warnings.extend(warnings);
        if figures.slices.is_empty() {
            let w = format!("frame `{}`: no slice has a plume standing clear of the noise", figures.frame);
            progress.warn(&w);
            self.warnings.push(field::Warning {
                frame: Some(figures.frame.clone()),
                camera: None,
                code: "no_plume".into(),
                message: w,
            });
        }
        let doubtful: Vec<&str> = figures
            .beams
            .iter()
            .filter(|b| b.flags.iter().any(|f| f == plume::confidence::LOW_CONFIDENCE))
            .map(|b| b.name.as_str())
            .collect();
        if !doubtful.is_empty() {
            let w = format!(
                "frame `{}`: the 95 % interval of beam(s) {} is wider than 10 % of the value",
                figures.frame,
                doubtful.join(", ")
            );
            progress.warn(&w);
            self.warnings.push(field::Warning {
                frame: Some(figures.frame.clone()),
                camera: None,
                code: plume::confidence::LOW_CONFIDENCE.into(),
                message: w,
            });
        }
        figures.slice_figures = Vec::new();
        self.frames.push(figures.clone());
        self.frame_fields.push(fields);
        (figures, timings)
    }

    /// Records a warning for the summary (already shown by the caller).
    pub(crate) fn push_warning(&mut self, warning: field::Warning) {
        self.warnings.push(warning);
    }

    /// Figures of frames processed in an earlier, interrupted run (streaming resume), kept
    /// in the summary before this run's.
    pub(crate) fn adopt_frames(&mut self, frames: Vec<plume::FrameFigures>) {
        self.frame_fields.splice(0..0, frames.iter().map(|_| Vec::new()));
        self.frames.splice(0..0, frames);
    }

    /// The summary of every frame so far.
    pub(crate) fn summary(&self) -> Summary {
        let (ds, st) = (self.run.ds, &self.run.st);
        let rig = &ds.rig.rig;
        let mut timing_s: BTreeMap<String, f64> =
            self.timings.iter().map(|(stage, t)| (stage.clone(), t.wall_s)).collect();
        timing_s.insert("total".into(), self.t0.elapsed().as_secs_f64());
        let mut cpu_s: BTreeMap<String, f64> =
            self.timings.iter().filter_map(|(stage, t)| Some((stage.clone(), t.cpu_s?))).collect();
        cpu_s.insert("total".into(), process_cpu_s() - self.cpu0);
        let mut methods = BTreeMap::new();
        methods.insert("flow".to_string(), st.flow_method.name().to_string());
        methods.insert("tomo".to_string(), st.tomo_method.to_string());
        Summary {
            schema_version: summary::SCHEMA_VERSION,
            gsis_version: crate::VERSION.to_string(),
            dataset: summary::dataset_path(&ds.root),
            started_at: summary::rfc3339_utc(std::time::SystemTime::now() - self.t0.elapsed()),
            options: summary::options_used(&self.run.opts, &st.flow_method, st.tomo_method, &st.field_params),
            ambient: summary::AmbientSummary {
                density_kg_m3: st.rho0_kg_m3,
                refractive_index: st.n0,
                temperature_c: rig.ambient.temperature_c,
                pressure_pa: rig.ambient.pressure_pa,
                relative_humidity: rig.ambient.relative_humidity,
            },
            gladstone_dale_m3_per_kg: st.gladstone_dale,
            grid: summary::GridSummary {
                voxel_mm: st.grid.voxel_mm,
                n: st.grid.n,
                z0_mm: st.grid.z0_mm,
                dz_mm: st.grid.dz_mm,
                nz: st.grid.nz,
                diameter_mm: st.grid.diameter_mm,
            },
            alignment: st.alignments.iter().flatten().cloned().collect(),
            frames: self
                .frames
                .iter()
                .zip(&self.frame_fields)
                .map(|(f, c)| summary::FrameSummary { figures: f.clone(), cameras: c.clone() })
                .collect(),
            timing_s,
            cpu_s,
            methods,
            cameras: rig
                .cameras
                .iter()
                .zip(&st.sizes)
                .zip(&st.c_kg_m2)
                .map(|((c, &(w, h)), &ck)| summary::CameraSummary {
                    camera: c.name.clone(),
                    s_mm: c.object_pixel_mm(),
                    k_mm: c.lever_mm(),
                    c_kg_m2: ck,
                    width_px: w,
                    height_px: h,
                })
                .collect(),
            warnings: self.warnings.clone(),
        }
    }

    /// Writes `summary.json` (atomically) and, with pictures, `index.html` into `out_dir`.
    pub(crate) fn write_summary(&self, out_dir: &Path) -> Result<Summary> {
        let summary = self.summary();
        let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::stage("summary", e.to_string()))?;
        crate::io::atomic_write(&out_dir.join("summary.json"), &json)?;
        if self.run.opts.pictures {
            outputs::write_report(out_dir, &self.run.ds.root, &summary, &self.index, &self.run.opts)?;
        }
        Ok(summary)
    }
}

/// Runs every stage on every frame of `ds` and writes the outputs of section 6 into
/// `out_dir` (which the caller stages and renames when whole). Returns the summary, also
/// written as `summary.json`. The next frame's images are decoded on a second thread while
/// the current one is processed (one frame ahead, so memory stays bounded).
pub fn run(ds: &Dataset, out_dir: &Path, opts: &RunOptions, progress: &dyn Progress) -> Result<Summary> {
    if ds.frames.is_empty() {
        return Err(Error::dataset(&ds.root, "no frame is present in every camera"));
    }
    let mut runner = Runner::new(ds, opts, progress)?;
    let sizes = runner.sizes().to_vec();
    let writer = runner.writer();
    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<stream::Delivery>(1);
        let (sizes, writer) = (&sizes, &writer);
        scope.spawn(move || {
            let once = StreamOptions::default();
            stream::reader(ds, sizes, &Default::default(), &once, tx, progress)
        });
        // Frame k's files are written on their own thread while frame k + 1 is processed.
        type Job<'s> = ScopedJoinHandle<'s, (Result<WrittenFrame>, Timings)>;
        let settle = |job: Job, runner: &mut Runner| -> Result<()> {
            let (written, t) =
                job.join().map_err(|_| Error::stage("write", "the writing thread panicked"))?;
            runner.finish(written?, t, progress);
            Ok(())
        };
        let mut in_flight: Option<Job> = None;
        let last = ds.frames.last().cloned();
        for (frame, read_s, images) in rx {
            let dir = out_dir.join(&frame);
            if Some(&frame) == last.as_ref() {
                // Nothing follows to hide this frame's writes behind: they start as its
                // results do.
                let (written, mut t) = runner.process_and_write(&frame, &images?, &dir, progress)?;
                add(&mut t, "read", read_s, None);
                if let Some(job) = in_flight.take() {
                    settle(job, &mut runner)?;
                }
                runner.finish(written, t, progress);
                continue;
            }
            let (result, mut t) = runner.process(&frame, &images?, progress)?;
            add(&mut t, "read", read_s, None);
            if let Some(job) = in_flight.take() {
                settle(job, &mut runner)?;
            }
            in_flight = Some(scope.spawn(move || (writer.write(&dir, result), t)));
        }
        if let Some(job) = in_flight.take() {
            settle(job, &mut runner)?;
        }
        Ok(())
    })?;
    runner.write_summary(out_dir)
}
