//! The coordinator (`gsis capture`): measures every node's clock offset, schedules one burst
//! on the coordinator's clock (each node gets the instant on its own clock), pulls every file
//! with SHA-256 verification and `Range` resume, and moves a frame into the dataset layout of
//! docs/dataset.md section 3 only when every camera's copy is verified; then acknowledges it so
//! the nodes free it, and appends what happened to `DATASET/capture.json`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use gsis::io::dataset::IMAGE_EXTENSIONS;
use gsis::pipeline::Progress;
use tokio::sync::mpsc;

use crate::auth::Key;
use crate::client::{Failure, NodeClient};
use crate::clock::{best, now_unix_ns, Exchange};
use crate::store::sha256_file;
use crate::summary::{CaptureRecord, FileReport, FrameReport, LostFrame, NodeReport, Stats, TransferReport};
use crate::wire::{CaptureRequest, FrameMeta, Settings, MAX_BURST_NS, MIN_PERIOD_NS};

/// Folder of the dataset where files are staged until their frame is whole.
pub const STAGING_DIR: &str = ".gsis-capture";
/// The capture summary, beside rig.toml.
pub const SUMMARY_FILE: &str = "capture.json";

/// Settings of one `gsis capture`.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureOptions {
    /// Frames in the burst (0: only collect what the nodes still hold from earlier captures).
    pub frames: usize,
    /// Frame rate of the burst, Hz.
    pub rate_hz: f64,
    /// Take background frames (`reference`, `reference_0001`, ...) instead of flow frames.
    pub reference: bool,
    /// From sending the schedule to the first exposure, ms (covers the requests' travel).
    pub lead_ms: u64,
    /// Camera settings.
    pub settings: Settings,
    /// How long a node may stay unreachable during the downloads before giving up, s.
    pub retry_s: f64,
    /// Time allowed to connect and for each read, s.
    pub timeout_s: f64,
    /// Clock exchanges per node (the one of smallest round trip is used).
    pub clock_samples: usize,
}

impl Default for CaptureOptions {
    fn default() -> Self {
        CaptureOptions {
            frames: 1,
            rate_hz: 1.0,
            reference: false,
            lead_ms: 500,
            settings: Settings::default(),
            retry_s: 60.0,
            timeout_s: 10.0,
            clock_samples: 8,
        }
    }
}

impl CaptureOptions {
    fn validate(&self) -> Result<()> {
        if self.frames > 100_000 {
            return Err(Error::param("frames", format!("{} is over 100000", self.frames)));
        }
        // The node's bounds (wire.rs): an interval of 1 ms to 1 h, a burst of at most 1 h.
        let (min_hz, max_hz) = (1e9 / MAX_BURST_NS as f64, 1e9 / MIN_PERIOD_NS as f64);
        if !(self.rate_hz >= min_hz && self.rate_hz <= max_hz) {
            return Err(Error::param(
                "rate",
                format!(
                    "{} Hz is out of [{min_hz:.6}, {max_hz}] (one frame an hour to 1000 a second)",
                    self.rate_hz
                ),
            ));
        }
        let span_s = self.frames.saturating_sub(1) as f64 / self.rate_hz;
        if span_s > MAX_BURST_NS as f64 * 1e-9 {
            return Err(Error::param(
                "frames",
                format!(
                    "{} frames at {} Hz last {span_s:.0} s, over the {} s a burst may last",
                    self.frames,
                    self.rate_hz,
                    MAX_BURST_NS / 1_000_000_000
                ),
            ));
        }
        if !(self.retry_s >= 0.0 && self.retry_s < 86_400.0) {
            return Err(Error::param("retry-s", format!("{} s is out of [0, 86400)", self.retry_s)));
        }
        if !(self.timeout_s > 0.0 && self.timeout_s < 3600.0) {
            return Err(Error::param("timeout-s", format!("{} s is out of (0, 3600)", self.timeout_s)));
        }
        if self.lead_ms > 600_000 {
            return Err(Error::param("lead-ms", format!("{} ms is over 10 minutes", self.lead_ms)));
        }
        self.settings.validate().map_err(|e| Error::param("settings", e))
    }
}

/// Reads the rig and checks that `out` can take its frames: if `out/rig.toml` exists it must
/// be the same file. Creates nothing.
fn check_dataset(rig_path: &Path, out: &Path) -> Result<(gsis::geometry::Rig, Vec<u8>)> {
    let loaded = gsis::io::rig::load_rig(rig_path)?;
    let text = std::fs::read(rig_path).map_err(|e| Error::io(rig_path, e))?;
    if out.exists() && !out.is_dir() {
        return Err(Error::dataset(out, "exists and is not a folder"));
    }
    let target = out.join("rig.toml");
    if let Ok(existing) = std::fs::read(&target) {
        if existing != text {
            return Err(Error::dataset(
                &target,
                format!("differs from {}: a dataset has one rig; use another --out", rig_path.display()),
            ));
        }
    }
    Ok((loaded.rig, text))
}

/// Creates the dataset folder with its rig.toml and the camera and staging folders.
fn prepare_dataset(rig: &gsis::geometry::Rig, rig_text: &[u8], out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let target = out.join("rig.toml");
    if !target.is_file() {
        gsis::io::atomic_write(&target, rig_text)?;
    }
    for cam in &rig.cameras {
        for d in [out.join(&cam.name), out.join(STAGING_DIR).join(&cam.name)] {
            std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        }
    }
    Ok(())
}

/// Image stems in `dir`.
fn stems(dir: &Path) -> BTreeMap<String, PathBuf> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        let ext = p.extension().and_then(|x| x.to_str()).map(|x| x.to_ascii_lowercase()).unwrap_or_default();
        if let Some(stem) = p.file_stem().and_then(|s| s.to_str()) {
            if IMAGE_EXTENSIONS.contains(&ext.as_str()) && !stem.starts_with('.') {
                out.insert(stem.to_string(), p.clone());
            }
        }
    }
    out
}

/// The next `n` frame names after those in `taken`: `frame_0001`..., or for references
/// `reference` (the first one) then `reference_0001`...
pub fn next_names(taken: &BTreeSet<String>, reference: bool, n: usize) -> Vec<String> {
    let prefix = if reference { "reference_" } else { "frame_" };
    if reference && n == 1 && !taken.iter().any(|t| t.starts_with("reference")) {
        return vec!["reference".into()];
    }
    let last = taken.iter().filter_map(|t| t.strip_prefix(prefix)?.parse::<usize>().ok()).max().unwrap_or(0);
    (last + 1..=last + n).map(|k| format!("{prefix}{k:04}")).collect()
}

fn failed(what: &str, e: Failure) -> Error {
    Error::failed(what, e.to_string())
}

/// Clock exchanges with one node; the best one.
async fn measure(
    c: &NodeClient,
    samples: usize,
) -> std::result::Result<(crate::wire::Status, Exchange), Failure> {
    let mut ex = Vec::new();
    let mut last = None;
    for _ in 0..samples.max(1) {
        let (s, e) = c.status().await?;
        ex.push(e);
        last = Some(s);
    }
    Ok((last.expect("one sample at least"), best(&ex).expect("one sample at least")))
}

enum Event {
    Done { cam: usize, meta: FrameMeta, staged: PathBuf, resumed_from: u64 },
    Retry { cam: usize, message: String },
    Failed { cam: usize, message: String },
}

/// Pulls `metas` from one node into `stage`, one file at a time, each verified.
async fn pull(
    cam: usize,
    client: NodeClient,
    metas: Vec<FrameMeta>,
    stage: PathBuf,
    retry: Duration,
    tx: mpsc::UnboundedSender<Event>,
) {
    for meta in metas {
        let done = stage.join(&meta.file);
        let part = stage.join(format!("{}.part", meta.file));
        let verify = |p: PathBuf, m: FrameMeta| async move {
            tokio::task::spawn_blocking(move || {
                sha256_file(&p).map(|(s, n)| s == m.sha256 && n == m.bytes).unwrap_or(false)
            })
            .await
            .unwrap_or(false)
        };
        if done.is_file() && verify(done.clone(), meta.clone()).await {
            let _ = tx.send(Event::Done { cam, meta, staged: done, resumed_from: 0 });
            continue;
        }
        let mut first_failure: Option<Instant> = None;
        let mut backoff = Duration::from_millis(50);
        let mut mismatches = 0;
        let mut resumed_from = 0;
        loop {
            match client.download(&meta, &part).await {
                Ok(start) => {
                    resumed_from = resumed_from.max(start);
                    if verify(part.clone(), meta.clone()).await {
                        if let Err(e) = std::fs::rename(&part, &done) {
                            let _ =
                                tx.send(Event::Failed { cam, message: format!("{}: {e}", done.display()) });
                            return;
                        }
                        let _ = tx.send(Event::Done { cam, meta, staged: done, resumed_from });
                        break;
                    }
                    let _ = std::fs::remove_file(&part);
                    mismatches += 1;
                    let message =
                        format!("{}: {} failed its SHA-256 check ({mismatches}×)", client.camera, meta.file);
                    if mismatches >= 3 {
                        let _ = tx.send(Event::Failed { cam, message });
                        return;
                    }
                    let _ = tx.send(Event::Retry { cam, message });
                }
                Err(Failure::Transient(m)) => {
                    let since = *first_failure.get_or_insert_with(Instant::now);
                    if since.elapsed() > retry {
                        let message = format!("{m}; gave up after {:.0} s", retry.as_secs_f64());
                        let _ = tx.send(Event::Failed { cam, message });
                        return;
                    }
                    let _ = tx.send(Event::Retry { cam, message: m });
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(Duration::from_secs(1));
                }
                Err(Failure::Fatal(m)) => {
                    let _ = tx.send(Event::Failed { cam, message: m });
                    return;
                }
            }
        }
    }
}

/// After a burst request to `c` broke: waits until the node answers again and has finished
/// the burst (a restarted node takes the rest of it from its disk), then returns the frames of
/// `names` it holds. Gives up at `deadline`.
async fn rejoin(
    c: &NodeClient,
    names: &[String],
    deadline: Instant,
) -> std::result::Result<Vec<FrameMeta>, String> {
    loop {
        let last = match c.status().await {
            Ok((s, _)) if !s.capturing => match c.frames().await {
                Ok(held) => return Ok(held.into_iter().filter(|m| names.contains(&m.frame)).collect()),
                Err(e) => e.to_string(),
            },
            Ok(_) => "still taking the burst".to_string(),
            Err(Failure::Fatal(e)) => return Err(e),
            Err(Failure::Transient(e)) => e,
        };
        if Instant::now() >= deadline {
            return Err(format!(
                "{}: not back with the burst's frames by the end of the burst plus the retry time ({last}); \
                 frames it took stay on it",
                c.camera
            ));
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// `message` led by the camera it is about, named once.
fn naming(camera: &str, message: String) -> String {
    if message.starts_with(&format!("{camera}:")) || message.starts_with(&format!("{camera} (")) {
        message
    } else {
        format!("{camera}: {message}")
    }
}

/// Sends acknowledgements to one node in batches, as frames become safe.
async fn acker(client: NodeClient, mut rx: mpsc::UnboundedReceiver<String>) -> Vec<String> {
    let mut warnings = Vec::new();
    while let Some(first) = rx.recv().await {
        let mut batch = vec![first];
        while let Ok(more) = rx.try_recv() {
            batch.push(more);
        }
        let mut sent = false;
        for attempt in 0..5 {
            match client.ack(&batch).await {
                Ok(_) => {
                    sent = true;
                    break;
                }
                Err(Failure::Fatal(m)) => {
                    warnings.push(m);
                    break;
                }
                Err(Failure::Transient(_)) => tokio::time::sleep(Duration::from_millis(100 << attempt)).await,
            }
        }
        if !sent {
            warnings.push(format!(
                "{}: {} frame(s) not acknowledged; the node keeps them (the next capture acknowledges them)",
                client.camera,
                batch.len()
            ));
        }
    }
    warnings
}

/// Runs one capture into the dataset `out` for the rig file `rig_path`; returns what was
/// appended to `out/capture.json`. A frame that could not be collected from every camera is
/// left on the nodes (and staged files in `out/.gsis-capture`): the error names it, and the
/// next `gsis capture` collects it.
pub async fn capture(
    rig_path: &Path,
    key: &Key,
    out: &Path,
    opts: &CaptureOptions,
    progress: &dyn Progress,
) -> Result<CaptureRecord> {
    opts.validate()?;
    let t_start = Instant::now();
    let started_unix_ns = now_unix_ns();
    // Nothing is created until the burst is taken: a rig that cannot be reached leaves no
    // dataset folder behind.
    let (rig, rig_text) = check_dataset(rig_path, out)?;
    let timeout = Duration::from_secs_f64(opts.timeout_s);
    let mut clients = Vec::new();
    for cam in &rig.cameras {
        let a = cam.address.as_deref().ok_or_else(|| {
            Error::config(
                rig_path,
                format!("camera `{}`.address", cam.name),
                "missing: the capture node of the camera (host:port)",
            )
        })?;
        clients.push(NodeClient::new(&cam.name, a, key.clone(), timeout));
    }
    let k = clients.len();

    // Clocks, and who the nodes say they are.
    progress.begin("clocks", k as u64);
    let samples = opts.clock_samples;
    let handles: Vec<_> =
        clients.iter().cloned().map(|c| tokio::spawn(async move { measure(&c, samples).await })).collect();
    let mut before = Vec::new();
    for (c, h) in clients.iter().zip(handles) {
        let (status, ex) =
            h.await.map_err(|e| Error::failed("clocks", e.to_string()))?.map_err(|e| failed("clocks", e))?;
        if status.camera != c.camera {
            return Err(Error::config(
                rig_path,
                format!("camera `{}`.address", c.camera),
                format!("{} serves camera `{}`", c.address, status.camera),
            ));
        }
        before.push((status, ex));
        progress.advance(1);
    }
    progress.end("clocks", t_start.elapsed().as_secs_f64());

    // What the nodes still hold from earlier captures.
    let mut held: Vec<Vec<FrameMeta>> = Vec::new();
    for c in &clients {
        held.push(c.frames().await.map_err(|e| failed("frames held", e))?);
    }
    let dataset: Vec<BTreeMap<String, PathBuf>> =
        rig.cameras.iter().map(|c| stems(&out.join(&c.name))).collect();
    let mut taken: BTreeSet<String> = dataset.iter().flat_map(|d| d.keys().cloned()).collect();
    taken.extend(held.iter().flatten().map(|m| m.frame.clone()));

    // The burst.
    let names = next_names(&taken, opts.reference, opts.frames);
    let period_ns = (1e9 / opts.rate_hz).round() as i64;
    let first_coord_ns = now_unix_ns() + opts.lead_ms as i64 * 1_000_000;
    let mut new_frames: Vec<Vec<FrameMeta>> = vec![Vec::new(); k];
    let mut warnings = Vec::new();
    if !names.is_empty() {
        progress.begin("trigger", k as u64);
        let t_trigger = Instant::now();
        let wait = timeout
            + Duration::from_millis(opts.lead_ms)
            + Duration::from_secs_f64(names.len() as f64 / opts.rate_hz * 2.0 + 30.0);
        let handles: Vec<_> = clients
            .iter()
            .zip(&before)
            .map(|(c, (_, ex))| {
                let req = CaptureRequest {
                    frames: names.clone(),
                    first_at_ns: first_coord_ns.saturating_add(ex.offset_ns()),
                    period_ns,
                    settings: opts.settings,
                };
                let c = c.clone();
                tokio::spawn(async move { c.capture(&req, wait).await })
            })
            .collect();
        let mut errors = Vec::new();
        let mut interrupted = Vec::new();
        for (j, h) in handles.into_iter().enumerate() {
            match h.await {
                Ok(Ok(r)) => new_frames[j] = r.frames,
                // The connection broke during the burst (the node stopped, the network
                // dropped): a restarted node takes the rest of the burst from its disk.
                Ok(Err(Failure::Transient(e))) => interrupted.push((j, e)),
                Ok(Err(e)) => errors.push(e.to_string()),
                Err(e) => errors.push(e.to_string()),
            }
            progress.advance(1);
        }
        if errors.is_empty() && !interrupted.is_empty() {
            let span_ns = (names.len() as i64 - 1).saturating_mul(period_ns);
            let end_ns = first_coord_ns.saturating_add(span_ns);
            let deadline = Instant::now()
                + Duration::from_nanos(end_ns.saturating_sub(now_unix_ns()).max(0) as u64)
                + Duration::from_secs_f64(opts.retry_s);
            for (j, why) in interrupted {
                match rejoin(&clients[j], &names, deadline).await {
                    Ok(frames) => {
                        warnings.push(format!(
                            "{}: the burst was interrupted ({why}); collected the {} frame(s) the node took",
                            clients[j].camera,
                            frames.len()
                        ));
                        new_frames[j] = frames;
                    }
                    Err(e) => errors.push(format!("{why}; {e}")),
                }
            }
        }
        progress.end("trigger", t_trigger.elapsed().as_secs_f64());
        if !errors.is_empty() {
            return Err(Error::failed(
                "capture",
                format!(
                    "the burst failed on {} node(s): {}; frames taken stay on the nodes",
                    errors.len(),
                    errors.join("; ")
                ),
            ));
        }
    }
    let mut after = Vec::new();
    for c in &clients {
        after.push(measure(c, 3).await.map_err(|e| failed("clocks", e))?.1);
    }

    prepare_dataset(&rig, &rig_text, out)?;

    // Collect: this burst, and every earlier frame each camera either holds or already stored.
    let mut jobs: Vec<Vec<FrameMeta>> = vec![Vec::new(); k];
    let mut want: BTreeMap<String, Vec<Option<PathBuf>>> = BTreeMap::new();
    let mut recovered = Vec::new();
    let earlier: BTreeSet<String> = held.iter().flatten().map(|m| m.frame.clone()).collect();
    for f in &earlier {
        let complete = (0..k).all(|j| held[j].iter().any(|m| &m.frame == f) || dataset[j].contains_key(f));
        if !complete {
            warnings.push(format!(
                "frame `{f}` held by some nodes only and missing from the others: left on the nodes"
            ));
            continue;
        }
        recovered.push(f.clone());
        let slots = want.entry(f.clone()).or_insert_with(|| vec![None; k]);
        for j in 0..k {
            match held[j].iter().find(|m| &m.frame == f) {
                Some(m) => match dataset[j].get(f) {
                    // Stored before the node heard the acknowledgement: acknowledge again.
                    Some(p) if sha256_file(p).map(|(s, _)| s == m.sha256).unwrap_or(false) => {
                        slots[j] = Some(p.clone())
                    }
                    Some(p) => {
                        return Err(Error::dataset(
                            p,
                            format!(
                                "differs from the copy node {} holds under the same name",
                                clients[j].camera
                            ),
                        ))
                    }
                    None => jobs[j].push(m.clone()),
                },
                None => slots[j] = dataset[j].get(f).cloned(),
            }
        }
    }
    // Frames of this burst some camera did not take (its node was down at the instant): no
    // second command can bring them back. The copies the others took stay on their nodes.
    let mut lost = Vec::new();
    for f in &names {
        let missed_by: Vec<String> = (0..k)
            .filter(|&j| !new_frames[j].iter().any(|m| &m.frame == f))
            .map(|j| clients[j].camera.clone())
            .collect();
        if !missed_by.is_empty() {
            lost.push(LostFrame { frame: f.clone(), missed_by });
        }
    }
    if !lost.is_empty() {
        let mut by_cam: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
        for l in &lost {
            for c in &l.missed_by {
                by_cam.entry(c).or_default().push(&l.frame);
            }
        }
        let list: Vec<String> = by_cam
            .iter()
            .map(|(c, f)| format!("{c} missed {} ({}..{})", f.len(), f[0], f[f.len() - 1]))
            .collect();
        warnings.push(format!(
            "{} frame(s) of the burst lost: {}; the other cameras' copies stay on their nodes",
            lost.len(),
            list.join(", ")
        ));
    }
    for (j, metas) in new_frames.iter().enumerate() {
        for m in metas {
            if lost.iter().any(|l| l.frame == m.frame) {
                continue;
            }
            want.entry(m.frame.clone()).or_insert_with(|| vec![None; k]);
            jobs[j].push(m.clone());
        }
    }
    let total_files: usize = jobs.iter().map(|j| j.len()).sum();
    progress.begin("download", total_files as u64);
    let t_dl = Instant::now();
    let (tx, mut rx) = mpsc::unbounded_channel();
    let mut ack_tx = Vec::new();
    let mut ack_tasks = Vec::new();
    for (j, c) in clients.iter().enumerate() {
        let stage = out.join(STAGING_DIR).join(&c.camera);
        tokio::spawn(pull(
            j,
            c.clone(),
            jobs[j].clone(),
            stage,
            Duration::from_secs_f64(opts.retry_s),
            tx.clone(),
        ));
        let (atx, arx) = mpsc::unbounded_channel();
        ack_tx.push(atx);
        ack_tasks.push(tokio::spawn(acker(c.clone(), arx)));
    }
    drop(tx);
    let mut metas: BTreeMap<String, Vec<Option<FrameMeta>>> = BTreeMap::new();
    for (j, list) in new_frames.iter().enumerate().chain(held.iter().enumerate()) {
        for m in list {
            metas.entry(m.frame.clone()).or_insert_with(|| vec![None; k])[j] = Some(m.clone());
        }
    }
    let mut transfer = TransferReport::default();
    let mut failures = Vec::new();
    let mut stored = Vec::new();
    // Frames already whole (every camera stored, only acknowledgements missing).
    let ready: Vec<String> =
        want.iter().filter(|(_, s)| s.iter().all(|x| x.is_some())).map(|(f, _)| f.clone()).collect();
    for f in ready {
        want.remove(&f);
        for a in &ack_tx {
            let _ = a.send(f.clone());
        }
    }
    while let Some(ev) = rx.recv().await {
        match ev {
            Event::Done { cam, meta, staged, resumed_from } => {
                transfer.files += 1;
                transfer.bytes += meta.bytes;
                if resumed_from > 0 {
                    transfer.resumed += 1;
                }
                progress.advance(1);
                let f = meta.frame.clone();
                let Some(slots) = want.get_mut(&f) else { continue };
                slots[cam] = Some(staged);
                if slots.iter().all(|s| s.is_some()) {
                    let slots = want.remove(&f).expect("present");
                    commit_frame(out, &rig, &f, &slots)?;
                    stored.push(f.clone());
                    for a in &ack_tx {
                        let _ = a.send(f.clone());
                    }
                }
            }
            Event::Retry { cam, message } => {
                transfer.retries += 1;
                if transfer.retries <= 3 {
                    progress.warn(&format!("retrying: {message}"));
                }
                let _ = cam;
            }
            Event::Failed { cam, message } => failures.push(naming(&clients[cam].camera, message)),
        }
    }
    transfer.seconds = t_dl.elapsed().as_secs_f64();
    progress.end("download", transfer.seconds);
    drop(ack_tx);
    for t in ack_tasks {
        warnings.extend(t.await.unwrap_or_default());
    }
    for w in &warnings {
        progress.warn(w);
    }

    let record = summarise(SummaryInputs {
        started_unix_ns,
        opts,
        clients: &clients,
        before: &before,
        after: &after,
        names: &names,
        first_coord_ns,
        period_ns,
        metas: &metas,
        stored: &stored,
        recovered,
        lost,
        transfer,
        warnings,
        seconds: t_start.elapsed().as_secs_f64(),
    });
    append_summary(out, &record)?;
    if !want.is_empty() || !failures.is_empty() {
        let missing: Vec<&str> = want.keys().map(|s| s.as_str()).collect();
        return Err(Error::failed(
            "capture",
            format!(
                "{} frame(s) not collected ({}): {}; they stay on the nodes, run gsis capture again (--frames 0 collects only)",
                missing.len(),
                missing.iter().take(5).copied().collect::<Vec<_>>().join(", "),
                failures.join("; ")
            ),
        ));
    }
    Ok(record)
}

/// Moves a frame's verified files from the staging folder into the camera folders.
fn commit_frame(
    out: &Path,
    rig: &gsis::geometry::Rig,
    frame: &str,
    staged: &[Option<PathBuf>],
) -> Result<()> {
    for (cam, s) in rig.cameras.iter().zip(staged) {
        let s = s.as_ref().expect("complete frame");
        let dir = out.join(&cam.name);
        if s.parent() == Some(dir.as_path()) {
            continue; // stored by an earlier capture
        }
        let target = dir.join(s.file_name().expect("a file"));
        if target.exists() {
            let same = sha256_file(&target)?.0 == sha256_file(s)?.0;
            if !same {
                return Err(Error::dataset(
                    &target,
                    format!("exists with other content than frame `{frame}` just captured"),
                ));
            }
            std::fs::remove_file(s).map_err(|e| Error::io(s, e))?;
            continue;
        }
        std::fs::rename(s, &target).map_err(|e| Error::io(&target, e))?;
    }
    Ok(())
}

struct SummaryInputs<'a> {
    started_unix_ns: i64,
    opts: &'a CaptureOptions,
    clients: &'a [NodeClient],
    before: &'a [(crate::wire::Status, Exchange)],
    after: &'a [Exchange],
    names: &'a [String],
    first_coord_ns: i64,
    period_ns: i64,
    metas: &'a BTreeMap<String, Vec<Option<FrameMeta>>>,
    stored: &'a [String],
    recovered: Vec<String>,
    lost: Vec<LostFrame>,
    transfer: TransferReport,
    warnings: Vec<String>,
    seconds: f64,
}

/// The node's offset at coordinator time `t_ns`, interpolated between the exchanges before
/// and after the burst (a crystal drifts by tens of ppm: 1 ms in a minute).
fn offset_at(b: &Exchange, a: &Exchange, t_ns: i64) -> f64 {
    let (tb, ta) = (b.t0_ns as f64, a.t0_ns as f64);
    let (ob, oa) = (b.offset_ns() as f64, a.offset_ns() as f64);
    if ta <= tb {
        return ob;
    }
    ob + (oa - ob) * ((t_ns as f64 - tb) / (ta - tb)).clamp(0.0, 1.0)
}

fn summarise(s: SummaryInputs<'_>) -> CaptureRecord {
    let nodes: Vec<NodeReport> = s
        .clients
        .iter()
        .zip(s.before)
        .zip(s.after)
        .map(|((c, (st, b)), a)| NodeReport {
            camera: c.camera.clone(),
            address: c.address.clone(),
            backend: st.backend.clone(),
            trigger: st.trigger.clone(),
            clock_offset_ms: b.offset_ns() as f64 * 1e-6,
            clock_offset_after_ms: a.offset_ns() as f64 * 1e-6,
            round_trip_ms: b.round_trip_ns() as f64 * 1e-6,
            temperature_c: st.temperature_c,
            free_disk_bytes: st.free_disk_bytes,
        })
        .collect();
    let mut frames = Vec::new();
    let (mut spreads, mut lates) = (Vec::new(), Vec::new());
    for (i, name) in s.names.iter().enumerate() {
        let Some(per_cam) = s.metas.get(name) else { continue };
        let scheduled = s.first_coord_ns + i as i64 * s.period_ns;
        let mut fired_coord = Vec::new();
        let mut late_ms = BTreeMap::new();
        let mut files = BTreeMap::new();
        for ((c, m), ((_, b), a)) in s.clients.iter().zip(per_cam).zip(s.before.iter().zip(s.after)) {
            let Some(m) = m else { continue };
            let fc = m.fired_ns as f64 - offset_at(b, a, scheduled);
            fired_coord.push(fc);
            late_ms.insert(c.camera.clone(), (m.fired_ns - m.scheduled_ns) as f64 * 1e-6);
            lates.push((fc - scheduled as f64) * 1e-6);
            files.insert(
                c.camera.clone(),
                FileReport { file: m.file.clone(), sha256: m.sha256.clone(), bytes: m.bytes },
            );
        }
        let lo = fired_coord.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = fired_coord.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let spread_ms = if fired_coord.is_empty() { 0.0 } else { (hi - lo) * 1e-6 };
        spreads.push(spread_ms);
        let missed_by =
            s.lost.iter().find(|l| &l.frame == name).map(|l| l.missed_by.clone()).unwrap_or_default();
        frames.push(FrameReport {
            frame: name.clone(),
            missed_by,
            stored: s.stored.contains(name),
            scheduled_unix_s: scheduled as f64 * 1e-9,
            trigger_spread_ms: spread_ms,
            late_ms,
            files,
        });
    }
    CaptureRecord {
        gsis_version: crate::VERSION.to_string(),
        started_unix_s: s.started_unix_ns as f64 * 1e-9,
        kind: if s.opts.reference { "reference" } else { "frames" }.to_string(),
        frames_requested: s.names.len(),
        frames_stored: s.stored.len(),
        rate_hz: s.opts.rate_hz,
        lead_ms: s.opts.lead_ms,
        settings: s.opts.settings,
        nodes,
        trigger_spread_ms: Stats::of(&spreads),
        trigger_late_ms: Stats::of(&lates),
        frames,
        frames_lost: s.lost,
        recovered: s.recovered,
        transfer: s.transfer,
        warnings: s.warnings,
        seconds: s.seconds,
    }
}

/// Appends `record` to `out/capture.json` (`{"captures": [...]}`), atomically.
fn append_summary(out: &Path, record: &CaptureRecord) -> Result<()> {
    let path = out.join(SUMMARY_FILE);
    let mut doc = match std::fs::read(&path) {
        Ok(b) => serde_json::from_slice::<serde_json::Value>(&b)
            .map_err(|e| Error::dataset(&path, format!("unreadable capture summary: {e}; move it aside")))?,
        Err(_) => serde_json::json!({ "captures": [] }),
    };
    let list = doc["captures"]
        .as_array_mut()
        .ok_or_else(|| Error::dataset(&path, "has no `captures` list; move it aside"))?;
    list.push(serde_json::to_value(record).expect("serialises"));
    Ok(gsis::io::atomic_write(&path, serde_json::to_string_pretty(&doc).expect("serialises").as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_continue_after_what_is_taken() {
        let t = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<BTreeSet<_>>();
        assert_eq!(next_names(&t(&[]), true, 1), vec!["reference"]);
        assert_eq!(next_names(&t(&["reference"]), true, 2), vec!["reference_0001", "reference_0002"]);
        assert_eq!(
            next_names(&t(&["reference", "frame_0007", "x"]), false, 2),
            vec!["frame_0008", "frame_0009"]
        );
        assert!(next_names(&t(&[]), false, 0).is_empty());
    }

    #[test]
    fn offset_interpolates_between_exchanges() {
        let b = Exchange { t0_ns: 0, t1_ns: 1000, t2_ns: 1000, t3_ns: 0 };
        let a = Exchange { t0_ns: 1_000_000, t1_ns: 1_003_000, t2_ns: 1_003_000, t3_ns: 1_000_000 };
        assert_eq!(offset_at(&b, &a, 500_000), 2000.0);
        assert_eq!(offset_at(&b, &a, -5), 1000.0);
    }
}
