//! `gsis batch CAMPAIGN --out OUT`: every dataset (vehicle pass) of a campaign through
//! `gsis run`, collated into one table (Parquet and CSV), resumable, shardable, and on a Slurm
//! cluster as a job array followed by a merge job.
//!
//! OUT holds:
//! - `runs/<id>/`: each dataset's own `gsis run` output (`summary.json`, volumes, …);
//! - `state/<id>.json`: what was run on which inputs (SHA-256 of the rig and every image,
//!   and of the options), and how it ended; a dataset whose record matches is not redone;
//! - `campaign.parquet`, `campaign.csv`: the table (one row per dataset, frame and beam);
//! - `batch.json`: the counts of the last merge; `slurm/`: the job scripts and logs.
//!
//! Each dataset runs in a child `gsis run` process, so a task's memory is one dataset's
//! working set, and a dataset that fails (even by running out of memory) is recorded and the
//! batch goes on.

pub mod discover;
pub mod slurm;
pub mod table;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::Context;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

use discover::{discover, CampaignDataset};

/// A shard `i/n` of the campaign: dataset `j` (in sorted order) belongs to shard `j mod n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("`{s}`: expected I/N, e.g. 0/4"))?;
        let index: usize = i.trim().parse().map_err(|_| format!("`{s}`: I must be a whole number"))?;
        let count: usize = n.trim().parse().map_err(|_| format!("`{s}`: N must be a whole number"))?;
        if count == 0 || index >= count {
            return Err(format!("`{s}`: need 0 <= I < N"));
        }
        Ok(Shard { index, count })
    }
}

/// Arguments of `gsis batch`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The campaign folder: every folder below it with a rig.toml of its own, or with a folder
    /// for each camera of the nearest rig.toml above it, is one dataset (one pass).
    pub campaign: PathBuf,
    /// Output folder: runs/, state/, campaign.parquet, campaign.csv, batch.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Process only shard I of N (datasets in sorted order, every N-th from I); the table is
    /// not written (run `--merge-only` when every shard is done). Under Slurm: I from
    /// SLURM_ARRAY_TASK_ID.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Write the table from what is done, process nothing (the merge job).
    #[arg(long, conflicts_with_all = ["shard", "slurm"])]
    pub merge_only: bool,
    /// Run datasets whose last run failed again, though their inputs are unchanged.
    #[arg(long)]
    pub retry_failed: bool,
    /// Submit to Slurm: a job array over the datasets, then a merge job after it.
    #[arg(long)]
    pub slurm: bool,
    /// With --slurm: print the sbatch scripts and commands, submit nothing.
    #[arg(long, requires = "slurm")]
    pub dry_run: bool,
    /// With --slurm: the partition (default: the cluster's default).
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// With --slurm: time limit of each task, Slurm's format (e.g. 01:00:00).
    #[arg(long, requires = "slurm")]
    pub time: Option<String>,
    /// With --slurm: CPUs of each task (gsis uses them all for one dataset).
    #[arg(long, requires = "slurm", default_value_t = 2)]
    pub cpus_per_task: u32,
    /// With --slurm: tasks of the array (default: one per dataset, at most 1000).
    #[arg(long, requires = "slurm")]
    pub tasks: Option<usize>,
    /// With --slurm: at most this many tasks at once (`--array=0-N%K`).
    #[arg(long, requires = "slurm")]
    pub max_parallel: Option<usize>,
    /// Pictures and index.html for every dataset (off by default: a campaign wants the table).
    #[arg(long)]
    pub pictures: bool,
    /// Displacement method, passed to every `gsis run` (default: each rig's [processing]).
    #[arg(long)]
    pub flow_method: Option<String>,
    /// Reconstruction method, passed to every `gsis run`.
    #[arg(long)]
    pub tomo_method: Option<String>,
    /// Plume mask level, passed to every `gsis run`.
    #[arg(long)]
    pub threshold: Option<f64>,
    /// From the global `-q/--quiet`.
    #[arg(skip)]
    pub quiet: bool,
}

impl Args {
    /// The options every dataset's `gsis run` gets (also hashed into its record).
    fn run_options(&self) -> Vec<String> {
        let mut o = Vec::new();
        if !self.pictures {
            o.push("--no-pictures".to_string());
        }
        for (flag, v) in [("--flow-method", &self.flow_method), ("--tomo-method", &self.tomo_method)] {
            if let Some(v) = v {
                o.extend([flag.to_string(), v.clone()]);
            }
        }
        if let Some(t) = self.threshold {
            o.extend(["--threshold".to_string(), t.to_string()]);
        }
        o
    }
}

impl Args {
    /// The flags that make another `gsis batch` (a Slurm task, the merge job) run the
    /// datasets as this one would.
    fn batch_options(&self) -> Vec<String> {
        let mut o = Vec::new();
        if self.pictures {
            o.push("--pictures".to_string());
        }
        if self.retry_failed {
            o.push("--retry-failed".to_string());
        }
        for (flag, v) in [("--flow-method", &self.flow_method), ("--tomo-method", &self.tomo_method)] {
            if let Some(v) = v {
                o.extend([flag.to_string(), v.clone()]);
            }
        }
        if let Some(t) = self.threshold {
            o.extend(["--threshold".to_string(), t.to_string()]);
        }
        o
    }
}

/// What `state/<id>.json` records of one dataset's run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Record {
    /// Dataset id.
    pub dataset: String,
    /// The dataset folder.
    pub dir: PathBuf,
    /// Its rig.toml.
    pub rig: PathBuf,
    /// SHA-256 over the rig and every image of the dataset (names and bytes).
    pub inputs_sha256: String,
    /// SHA-256 over the gsis version and the run's options.
    pub options_sha256: String,
    /// `ok` or `failed`.
    pub status: String,
    /// The failure (the run's last error lines), for `failed`.
    pub error: Option<String>,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

fn sha_hex(h: Sha256) -> String {
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 over the rig file and every file that the run reads (camera folders and
/// `calibration/`), names and bytes, in sorted order.
pub fn inputs_sha256(ds: &CampaignDataset) -> anyhow::Result<String> {
    let mut files = vec![ds.rig.clone()];
    for entry in std::fs::read_dir(&ds.dir).with_context(|| format!("{}", ds.dir.display()))? {
        let p = entry?.path();
        let name = p.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        if !p.is_dir() || name.starts_with('.') || name == "gsis-out" || name == "truth" {
            continue;
        }
        for f in std::fs::read_dir(&p)? {
            let f = f?.path();
            if f.is_file() && !f.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')) {
                files.push(f);
            }
        }
    }
    files.sort();
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    for f in files {
        let rel = f.strip_prefix(&ds.dir).unwrap_or(&f);
        h.update(rel.to_string_lossy().as_bytes());
        h.update([0]);
        let mut file = std::fs::File::open(&f).with_context(|| format!("{}: cannot read", f.display()))?;
        loop {
            let n = file.read(&mut buf).with_context(|| format!("{}: cannot read", f.display()))?;
            if n == 0 {
                break;
            }
            h.update(&buf[..n]);
        }
        h.update([0xff]);
    }
    Ok(sha_hex(h))
}

fn options_sha256(opts: &[String]) -> String {
    let mut h = Sha256::new();
    h.update(gsis::VERSION.as_bytes());
    for o in opts {
        h.update([0]);
        h.update(o.as_bytes());
    }
    sha_hex(h)
}

/// `state/<id>.json` of a dataset (`.` is the campaign itself).
fn state_path(out: &Path, id: &str) -> PathBuf {
    out.join("state").join(format!("{}.json", if id == "." { "_campaign" } else { id }))
}

fn run_dir(out: &Path, id: &str) -> PathBuf {
    out.join("runs").join(if id == "." { "_campaign" } else { id })
}

fn read_record(path: &Path) -> Option<Record> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

/// The marker that makes OUT a batch output folder: a batch writes into OUT only when OUT is
/// new, empty, or holds this marker.
const MARKER: &str = ".gsis-batch";

fn claim_out(out: &Path, campaign: &Path) -> anyhow::Result<()> {
    let campaign = campaign.canonicalize().with_context(|| format!("{}", campaign.display()))?;
    if out.exists() {
        anyhow::ensure!(out.is_dir(), "{}: --out exists and is not a folder", out.display());
        let outc = out.canonicalize()?;
        anyhow::ensure!(
            !campaign.starts_with(&outc),
            "{}: --out is the campaign folder or lies above it; choose a folder of its own",
            out.display()
        );
        let marker = out.join(MARKER);
        if !marker.is_file() {
            let first = std::fs::read_dir(out)?.filter_map(|e| e.ok()).map(|e| e.path()).next();
            if let Some(p) = first {
                anyhow::bail!(
                    "{}: --out holds files that gsis batch did not write ({}): refusing to write there",
                    out.display(),
                    p.display()
                );
            }
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let marker = out.join(MARKER);
    if !marker.is_file() {
        gsis::io::atomic_write(&marker, format!("gsis batch output of {}\n", campaign.display()).as_bytes())?;
    }
    Ok(())
}

/// Runs `gsis batch`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let out_abs = absolute(&a.out)?;
    let datasets = discover(&a.campaign, std::slice::from_ref(&out_abs))?;
    anyhow::ensure!(
        !datasets.is_empty(),
        "{}: no dataset found (a folder with rig.toml and its camera folders)",
        a.campaign.display()
    );
    claim_out(&out_abs, &a.campaign)?;
    if a.slurm {
        return slurm::submit(&a, &out_abs, datasets.len());
    }
    if !a.merge_only {
        let mine: Vec<&CampaignDataset> = datasets
            .iter()
            .enumerate()
            .filter(|(j, _)| a.shard.is_none_or(|s| j % s.count == s.index))
            .map(|(_, d)| d)
            .collect();
        process(&a, &out_abs, &mine)?;
    }
    if a.shard.is_none() {
        let counts = merge(&out_abs, &datasets)?;
        if !a.quiet {
            eprintln!(
                "gsis batch: {} dataset(s): {} ok, {} failed, {} not run yet; {} rows -> {}",
                datasets.len(),
                counts.ok,
                counts.failed,
                counts.missing,
                counts.rows,
                out_abs.join("campaign.parquet").display()
            );
        }
    }
    Ok(())
}

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    Ok(if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir()?.join(p) })
}

/// Runs every dataset of `mine` whose record does not match its inputs and options.
fn process(a: &Args, out: &Path, mine: &[&CampaignDataset]) -> anyhow::Result<()> {
    let opts = a.run_options();
    let opts_sha = options_sha256(&opts);
    let exe = std::env::current_exe().context("finding the gsis executable")?;
    let t0 = Instant::now();
    let (mut done, mut skipped, mut failed) = (0usize, 0usize, 0usize);
    let total = mine.len();
    for ds in mine {
        let state = state_path(out, &ds.id);
        let inputs = match inputs_sha256(ds) {
            Ok(h) => h,
            Err(e) => format!("unreadable: {e:#}"),
        };
        if let Some(rec) = read_record(&state) {
            let same = rec.inputs_sha256 == inputs && rec.options_sha256 == opts_sha && rec.rig == ds.rig;
            if same && (rec.status == "ok" || !a.retry_failed) {
                skipped += 1;
                continue;
            }
        }
        let rd = run_dir(out, &ds.id);
        if let Some(parent) = rd.parent() {
            std::fs::create_dir_all(parent)?;
        }
        let t = Instant::now();
        let child = Command::new(&exe)
            .arg("run")
            .arg(&ds.dir)
            .arg("--out")
            .arg(&rd)
            .arg("--rig")
            .arg(&ds.rig)
            .arg("--quiet")
            .args(&opts)
            .output()
            .with_context(|| format!("starting {}", exe.display()))?;
        let wall_s = t.elapsed().as_secs_f64();
        let (status, error) = if child.status.success() {
            ("ok", None)
        } else {
            let err = String::from_utf8_lossy(&child.stderr);
            let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
            let tail = lines[lines.len().saturating_sub(5)..].join("\n");
            let why = if tail.is_empty() { format!("gsis run ended with {}", child.status) } else { tail };
            ("failed", Some(why))
        };
        if status == "failed" {
            failed += 1;
            if !a.quiet {
                eprintln!("gsis batch: {} failed: {}", ds.id, error.as_deref().unwrap_or(""));
            }
        }
        let rec = Record {
            dataset: ds.id.clone(),
            dir: ds.dir.clone(),
            rig: ds.rig.clone(),
            inputs_sha256: inputs,
            options_sha256: opts_sha.clone(),
            status: status.into(),
            error,
            wall_s,
        };
        if let Some(parent) = state.parent() {
            std::fs::create_dir_all(parent)?;
        }
        gsis::io::atomic_write(&state, &serde_json::to_vec_pretty(&rec)?)?;
        done += 1;
        if !a.quiet {
            let el = t0.elapsed().as_secs_f64();
            let rate = done as f64 / el.max(1e-9);
            let left = total - done - skipped;
            eprintln!(
                "[{:>4}/{total}] {} {} in {wall_s:.1} s; {:.2} datasets/min, ETA {}",
                done + skipped,
                ds.id,
                status,
                rate * 60.0,
                eta(left as f64 / rate.max(1e-12))
            );
        }
    }
    if !a.quiet && skipped > 0 {
        eprintln!("gsis batch: {skipped} dataset(s) unchanged since their last run, not redone");
    }
    let _ = failed;
    Ok(())
}

fn eta(s: f64) -> String {
    if !s.is_finite() {
        return "-".into();
    }
    let s = s.round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// Counts of a merge.
#[derive(Debug, Default, Serialize)]
pub struct Counts {
    /// Datasets in the campaign.
    pub datasets: usize,
    /// Processed successfully.
    pub ok: usize,
    /// Recorded as failed.
    pub failed: usize,
    /// Not processed yet.
    pub missing: usize,
    /// Table rows.
    pub rows: usize,
}

/// RFC 3339 UTC of a time since the epoch (civil-from-days, no calendar crate).
pub fn rfc3339(t: std::time::SystemTime) -> String {
    let d = t.duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    let secs = d.as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60,
        d.subsec_millis()
    )
}

/// When each frame of a dataset was taken: `capture.json`'s scheduled instant where the
/// capture recorded it, else the modification time of the frame's file in the first camera.
fn frame_times(ds: &CampaignDataset) -> impl Fn(&str) -> Option<String> {
    let mut scheduled = std::collections::BTreeMap::new();
    if let Ok(bytes) = std::fs::read(ds.dir.join("capture.json")) {
        // capture.json is a list of capture records (or one record).
        if let Ok(v) = serde_json::from_slice::<Value>(&bytes) {
            let records = match v {
                Value::Array(a) => a,
                other => vec![other],
            };
            for r in records {
                for f in r.get("frames").and_then(Value::as_array).cloned().unwrap_or_default() {
                    if let (Some(name), Some(t)) = (
                        f.get("frame").and_then(Value::as_str),
                        f.get("scheduled_unix_s").and_then(Value::as_f64),
                    ) {
                        if t.is_finite() && t >= 0.0 {
                            let st = std::time::UNIX_EPOCH + std::time::Duration::from_secs_f64(t);
                            scheduled.insert(name.to_string(), rfc3339(st));
                        }
                    }
                }
            }
        }
    }
    let first_cam: Option<PathBuf> = std::fs::read_to_string(&ds.rig)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| t.get("camera")?.as_array()?.first()?.get("name")?.as_str().map(|n| ds.dir.join(n)));
    move |frame: &str| {
        if let Some(t) = scheduled.get(frame) {
            return Some(t.clone());
        }
        let dir = first_cam.as_ref()?;
        let entry = std::fs::read_dir(dir)
            .ok()?
            .filter_map(|e| e.ok())
            .find(|e| e.path().file_stem().is_some_and(|s| s.to_string_lossy() == frame))?;
        Some(rfc3339(entry.metadata().ok()?.modified().ok()?))
    }
}

/// Writes the table from every dataset's record and summary.
pub fn merge(out: &Path, datasets: &[CampaignDataset]) -> anyhow::Result<Counts> {
    let mut rows = Vec::new();
    let mut counts = Counts { datasets: datasets.len(), ..Default::default() };
    for ds in datasets {
        let Some(rec) = read_record(&state_path(out, &ds.id)) else {
            counts.missing += 1;
            continue;
        };
        if rec.status != "ok" {
            counts.failed += 1;
            rows.push(table::failed_row(&ds.id, rec.error.as_deref().unwrap_or("failed")));
            continue;
        }
        let sp = run_dir(out, &ds.id).join("summary.json");
        let summary: Value = match std::fs::read(&sp).map(|b| serde_json::from_slice(&b)) {
            Ok(Ok(v)) => v,
            _ => {
                counts.failed += 1;
                rows.push(table::failed_row(&ds.id, &format!("{}: missing or unreadable", sp.display())));
                continue;
            }
        };
        counts.ok += 1;
        let times = frame_times(ds);
        rows.extend(table::rows_of_summary(&ds.id, &summary, &times));
    }
    counts.rows = rows.len();
    table::write_parquet(&out.join("campaign.parquet"), &rows)?;
    gsis::io::atomic_write(&out.join("campaign.csv"), table::to_csv(&rows).as_bytes())?;
    gsis::io::atomic_write(&out.join("batch.json"), &serde_json::to_vec_pretty(&counts)?)?;
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_refuse() {
        assert_eq!("1/4".parse::<Shard>(), Ok(Shard { index: 1, count: 4 }));
        assert!("4/4".parse::<Shard>().is_err());
        assert!("0/0".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
    }

    #[test]
    fn rfc3339_of_known_instants() {
        let at = |s: u64| rfc3339(std::time::UNIX_EPOCH + std::time::Duration::from_secs(s));
        assert_eq!(at(0), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century year) and 2026-12-22T07:30:00Z.
        assert_eq!(at(951_782_400), "2000-02-29T00:00:00.000Z");
        assert_eq!(at(1_797_924_600), "2026-12-22T07:30:00.000Z");
    }
}
