//! `gsis batch` end to end: a campaign of 40 simulated passes (three scenes, shared and own
//! rigs, one broken dataset) gives one table whose every row equals that dataset's own
//! `gsis run` summary; resuming redoes nothing; the Parquet file reads in pyarrow and polars;
//! the same table comes out of a local Slurm as an array of 4 tasks (with `GSIS_TEST_SLURM=1`
//! and `SLURM_CONF` set, as `.ci/run` does after `deploy/slurm/local-cluster.sh start`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

fn ok(o: Output, what: &str) -> Output {
    assert!(o.status.success(), "{what} failed: {}", String::from_utf8_lossy(&o.stderr));
    o
}

const PASS: &str = include_str!("data/campaign-pass.toml");

/// The three scenes of the campaign: the pass as written, a hot-air jet whose frames are taken
/// as outdoor cameras take them (moved, rolled, re-exposed), a thinner CO₂ jet off the axis
/// with other noise.
fn scenes() -> Vec<(&'static str, String)> {
    let hot = PASS.replace("co2_fraction = 0.7", "temperature_c = 95.0").replace("seed = 11", "seed = 12");
    let thin = PASS
        .replace("radius_mm = 9.0", "radius_mm = 6.0")
        .replace("centre_mm = [2.0, -1.0]", "centre_mm = [-6.0, 4.0]")
        .replace("seed = 11", "seed = 13");
    vec![("co2", PASS.to_string()), ("hot", hot), ("thin", thin)]
}

fn link_tree(from: &Path, to: &Path, with_rig: bool) {
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if p.is_dir() && name.starts_with("cam") {
            std::fs::create_dir_all(to.join(&name)).unwrap();
            for f in std::fs::read_dir(&p).unwrap() {
                let f = f.unwrap().path();
                std::fs::hard_link(&f, to.join(&name).join(f.file_name().unwrap())).unwrap();
            }
        }
    }
    if with_rig {
        std::fs::copy(from.join("rig.toml"), to.join("rig.toml")).unwrap();
    }
}

struct Campaign {
    _tmp: tempfile::TempDir,
    root: PathBuf,
    /// Every dataset id with its folder and rig.
    datasets: Vec<(String, PathBuf, PathBuf)>,
    broken: String,
}

/// Simulates the three scenes once and lays out 40 passes: site-a shares one rig over 15
/// passes of two days, site-b has 15 passes with rigs of their own, site-c 10 passes of the
/// third scene, one of them with a rig whose pixel pitch is negative.
fn campaign() -> &'static Campaign {
    static C: OnceLock<Campaign> = OnceLock::new();
    C.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let sims = tmp.path().join("sims");
        let mut made = BTreeMap::new();
        for (name, text) in scenes() {
            let scene = sims.join(format!("{name}.toml"));
            std::fs::create_dir_all(&sims).unwrap();
            std::fs::write(&scene, text).unwrap();
            let out = sims.join(name);
            let field: &[&str] = if name == "hot" {
                &["--shift-px", "0.8", "--roll-deg", "0.15", "--gain-range", "0.85,1.15"]
            } else {
                &[]
            };
            let o = gsis().arg("simulate").arg(&scene).arg("--out").arg(&out).args(field).output().unwrap();
            ok(o, "simulate");
            assert_eq!(out.join("truth/field.json").is_file(), name == "hot", "{name}: field.json");
            made.insert(name, out);
        }
        let root = tmp.path().join("campaign");
        let mut datasets = Vec::new();
        std::fs::create_dir_all(root.join("site-a")).unwrap();
        std::fs::copy(made["co2"].join("rig.toml"), root.join("site-a/rig.toml")).unwrap();
        for i in 0..15 {
            let id = format!("site-a/day{}/pass{i:02}", 1 + i / 8);
            link_tree(&made["co2"], &root.join(&id), false);
            datasets.push((id.clone(), root.join(&id), root.join("site-a/rig.toml")));
        }
        for i in 15..30 {
            let id = format!("site-b/pass{i:02}");
            link_tree(&made["hot"], &root.join(&id), true);
            datasets.push((id.clone(), root.join(&id), root.join(&id).join("rig.toml")));
        }
        for i in 30..40 {
            let id = format!("site-c/pass{i:02}");
            link_tree(&made["thin"], &root.join(&id), true);
            datasets.push((id.clone(), root.join(&id), root.join(&id).join("rig.toml")));
        }
        let broken = "site-c/pass37".to_string();
        let rig = root.join(&broken).join("rig.toml");
        let text = std::fs::read_to_string(&rig).unwrap().replacen(
            "pixel_pitch_um = 29.46",
            "pixel_pitch_um = -29.46",
            1,
        );
        std::fs::write(&rig, text).unwrap();
        Campaign { _tmp: tmp, root, datasets, broken }
    })
}

/// Parses the campaign CSV: header names to values, one map per row.
fn read_csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
    let mut rows = Vec::new();
    // Quoted fields (errors) may hold commas and newlines: a small RFC 4180 reader.
    let body: String = text.split_once('\n').map(|(_, b)| b).unwrap_or_default().to_string();
    let (mut field, mut row, mut quoted, mut chars) =
        (String::new(), Vec::new(), false, body.chars().peekable());
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => row.push(std::mem::take(&mut field)),
            ('\n', false) => {
                row.push(std::mem::take(&mut field));
                rows.push(header.iter().cloned().zip(std::mem::take(&mut row)).collect());
            }
            (c, _) => field.push(c),
        }
    }
    rows
}

fn batch(c: &Campaign, out: &Path, extra: &[&str]) -> Output {
    gsis().arg("batch").arg(&c.root).arg("--out").arg(out).args(extra).output().unwrap()
}

/// Every row of `rows` against its dataset's own `gsis run` summary, and every dataset of
/// the campaign in the table.
fn check_against_own_runs(c: &Campaign, rows: &[BTreeMap<String, String>], own: &Path) {
    let num = |r: &BTreeMap<String, String>, k: &str| -> Option<f64> { r[k].parse().ok() };
    for (id, dir, rig) in &c.datasets {
        let mine: Vec<_> = rows.iter().filter(|r| &r["dataset"] == id).collect();
        assert!(!mine.is_empty(), "{id} is not in the table");
        if *id == c.broken {
            assert_eq!(mine.len(), 1);
            assert_eq!(mine[0]["status"], "failed");
            assert!(mine[0]["error"].contains("pixel_pitch_um"), "{}", mine[0]["error"]);
            continue;
        }
        let out = own.join(id.replace('/', "_"));
        if !out.join("summary.json").is_file() {
            ok(
                gsis()
                    .arg("run")
                    .arg(dir)
                    .arg("--rig")
                    .arg(rig)
                    .arg("--out")
                    .arg(&out)
                    .args(["--no-pictures", "--quiet"])
                    .output()
                    .unwrap(),
                "gsis run",
            );
        }
        let s: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        let mut expected = 0;
        for f in s["frames"].as_array().unwrap() {
            for b in f["beams"].as_array().unwrap() {
                expected += 1;
                let r = mine
                    .iter()
                    .find(|r| {
                        r["frame"] == f["frame"].as_str().unwrap() && r["beam"] == b["name"].as_str().unwrap()
                    })
                    .unwrap_or_else(|| panic!("{id}: no row for {} {}", f["frame"], b["name"]));
                assert_eq!(r["status"], "ok");
                assert_eq!(num(r, "path_length_mm"), b["path_length_mm"].as_f64(), "{id}");
                assert_eq!(num(r, "column_density_kg_m2"), b["column_density_kg_m2"].as_f64(), "{id}");
                assert_eq!(
                    num(r, "mean_delta_density_kg_m3"),
                    b["mean_delta_density_kg_m3"].as_f64(),
                    "{id}"
                );
                assert_eq!(
                    num(r, "peak_delta_density_kg_m3"),
                    f["peak_delta_density_kg_m3"].as_f64(),
                    "{id}"
                );
                for (col, key) in [("path_length_ci95_lo_mm", 0), ("path_length_ci95_hi_mm", 1)] {
                    assert_eq!(
                        num(r, col),
                        b["path_length_ci95_mm"].get(key).and_then(|v| v.as_f64()),
                        "{id} {col}"
                    );
                }
                assert!(r["time"].starts_with("20") && r["time"].ends_with('Z'), "{id}: time {}", r["time"]);
                // Every pass reports its cameras' field figures; the moved, re-exposed passes
                // of site-b report what was applied to them (gain 0.85-1.15).
                let (lo, hi) = (num(r, "min_gain").unwrap(), num(r, "max_gain").unwrap());
                assert!(num(r, "max_motion_px").is_some(), "{id}: no camera motion in the row");
                if id.starts_with("site-b") {
                    assert!(0.83 < lo && hi < 1.17 && hi - lo > 0.01, "{id}: gains {lo}..{hi}");
                } else {
                    assert!((lo - 1.0).abs() < 0.01 && (hi - 1.0).abs() < 0.01, "{id}: gains {lo}..{hi}");
                }
            }
        }
        assert_eq!(mine.len(), expected, "{id}: one row per frame and beam");
    }
}

#[test]
fn campaign_table_equals_each_run_and_resumes_without_redoing() {
    let c = campaign();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = batch(c, &out, &[]);
    ok(o, "gsis batch");
    let rows = read_csv(&out.join("campaign.csv"));
    check_against_own_runs(c, &rows, &tmp.path().join("own"));
    assert!(out.join("campaign.parquet").is_file());
    let counts: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("batch.json")).unwrap()).unwrap();
    assert_eq!((counts["ok"].as_u64(), counts["failed"].as_u64()), (Some(39), Some(1)));
    // The per-dataset summaries are kept.
    assert!(out.join("runs/site-a/day1/pass00/summary.json").is_file());

    // Resuming: no dataset is run again (records and outputs untouched), the table is the same.
    let stamp = |p: PathBuf| std::fs::metadata(p).unwrap().modified().unwrap();
    let before: Vec<_> =
        c.datasets.iter().map(|(id, _, _)| stamp(out.join("state").join(format!("{id}.json")))).collect();
    let csv_before = std::fs::read(out.join("campaign.csv")).unwrap();
    let again = ok(batch(c, &out, &[]), "gsis batch (resumed)");
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(err.contains("40 dataset(s) unchanged"), "{err}");
    let after: Vec<_> =
        c.datasets.iter().map(|(id, _, _)| stamp(out.join("state").join(format!("{id}.json")))).collect();
    assert_eq!(before, after);
    assert_eq!(std::fs::read(out.join("campaign.csv")).unwrap(), csv_before);

    // A changed input is redone, and only it.
    let (id, dir, _) = &c.datasets[20];
    let frame = dir.join("cam0/frame_0001.png");
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::remove_file(&frame).unwrap(); // the file is a hard link shared with other passes
    std::fs::write(&frame, &bytes).unwrap();
    std::fs::write(dir.join("cam0/frame_0003.png"), &bytes).unwrap();
    let third = ok(batch(c, &out, &[]), "gsis batch (one changed)");
    let err = String::from_utf8_lossy(&third.stderr);
    assert!(err.contains("39 dataset(s) unchanged"), "{err}");
    assert!(err.contains(id.as_str()), "{err}");
    std::fs::remove_file(dir.join("cam0/frame_0003.png")).unwrap();
}

#[test]
fn shards_cover_the_campaign_and_write_only_their_own_datasets() {
    let c = campaign();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    ok(batch(c, &out, &["--shard", "1/4", "--quiet"]), "shard 1/4");
    let states: Vec<String> = c
        .datasets
        .iter()
        .filter(|(id, _, _)| out.join("state").join(format!("{id}.json")).is_file())
        .map(|(id, _, _)| id.clone())
        .collect();
    let expected: Vec<String> = c.datasets.iter().skip(1).step_by(4).map(|(id, _, _)| id.clone()).collect();
    assert_eq!(states, expected);
    assert!(!out.join("campaign.csv").exists(), "a shard writes no table");
    let merged = ok(batch(c, &out, &["--merge-only"]), "merge");
    let err = String::from_utf8_lossy(&merged.stderr);
    assert!(err.contains("30 not run yet"), "{err}");
}

#[test]
fn refuses_an_out_folder_it_did_not_write() {
    let c = campaign();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("theirs");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("thesis.tex"), "x").unwrap();
    let o = batch(c, &out, &["--merge-only"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("thesis.tex"));
    assert_eq!(std::fs::read_to_string(out.join("thesis.tex")).unwrap(), "x");
    let o = batch(c, &c.root.join("site-a"), &["--merge-only"]);
    assert!(!o.status.success(), "the campaign's own folders are never an output folder");
}

#[test]
fn slurm_dry_run_prints_the_array_and_the_merge() {
    let c = campaign();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = ok(
        batch(
            c,
            &out,
            &[
                "--slurm",
                "--dry-run",
                "--tasks",
                "4",
                "--max-parallel",
                "2",
                "--partition",
                "p1",
                "--time",
                "00:30:00",
            ],
        ),
        "dry run",
    );
    let s = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "#SBATCH --array=0-3%2",
        "#SBATCH --partition=p1",
        "#SBATCH --time=00:30:00",
        "--shard \"${SLURM_ARRAY_TASK_ID}/4\"",
        "--merge-only",
        "--dependency=afterok:",
    ] {
        assert!(s.contains(needle), "{needle} missing in\n{s}");
    }
    assert!(!out.join("slurm/array.sbatch").exists(), "a dry run submits and writes no script");
}

/// The table through a real (local) Slurm: an array of 4 tasks and the merge job after it.
#[test]
fn slurm_array_gives_the_same_table() {
    if std::env::var("GSIS_TEST_SLURM").as_deref() != Ok("1") {
        eprintln!("slurm_array_gives_the_same_table: GSIS_TEST_SLURM is not 1, not run (.ci/run runs it)");
        return;
    }
    let c = campaign();
    let tmp = tempfile::tempdir().unwrap();
    let (local, viaslurm) = (tmp.path().join("local"), tmp.path().join("slurm"));
    ok(batch(c, &local, &["--quiet"]), "local batch");
    let o = ok(batch(c, &viaslurm, &["--slurm", "--tasks", "4", "--cpus-per-task", "1"]), "slurm submit");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("array job") && text.contains("merge job"), "{text}");
    let merge_id =
        text.split("merge job ").nth(1).and_then(|t| t.split_whitespace().next()).unwrap().to_string();
    let t0 = std::time::Instant::now();
    // Until the merge job has left the queue (done, or cancelled when a task failed).
    loop {
        let q = Command::new("squeue").args(["-h", "-j", &merge_id]).output().unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        assert!(t0.elapsed().as_secs() < 900, "the Slurm jobs did not finish in 15 min");
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
    let logs_dir = viaslurm.join("slurm");
    let logs: String = std::fs::read_dir(&logs_dir)
        .unwrap()
        .map(|e| std::fs::read_to_string(e.unwrap().path()).unwrap_or_default())
        .collect();
    assert!(viaslurm.join("campaign.csv").is_file(), "no table after the merge job; logs:\n{logs}");
    let strip = |p: PathBuf| -> Vec<BTreeMap<String, String>> {
        read_csv(&p)
            .into_iter()
            .map(|mut r| {
                r.remove("time");
                r
            })
            .collect()
    };
    assert_eq!(strip(viaslurm.join("campaign.csv")), strip(local.join("campaign.csv")));
    // Four tasks, each with its own log.
    let logs = std::fs::read_dir(viaslurm.join("slurm"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("task-"))
        .count();
    assert_eq!(logs, 4);
}

/// pyarrow and polars (from PyPI, in a virtual environment this test makes) read the table.
#[test]
fn parquet_reads_in_pyarrow_and_polars() {
    let c = campaign();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    ok(batch(c, &out, &["--quiet"]), "gsis batch");
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("venv-parquet");
    let py = venv.join("bin/python");
    if !py.is_file() {
        ok(Command::new("python3").args(["-m", "venv"]).arg(&venv).output().unwrap(), "python3 -m venv");
    }
    ok(
        Command::new(&py).args(["-m", "pip", "install", "-q", "pyarrow", "polars"]).output().unwrap(),
        "pip install pyarrow polars",
    );
    let script = r#"
import sys, csv, math
import pyarrow.parquet as pq, polars as pl
t = pq.read_table(sys.argv[1]).to_pylist()
p = pl.read_parquet(sys.argv[1]).to_dicts()
rows = list(csv.DictReader(open(sys.argv[2], newline="")))
assert len(t) == len(p) == len(rows) == 39 * 2 * 2 + 1, (len(t), len(p), len(rows))
for a, b, r in zip(t, p, rows):
    assert a == b, (a, b)
    for k, v in a.items():
        if v is None:
            assert r[k] == "", (k, r[k])
        elif isinstance(v, float):
            assert float(r[k]) == v, (k, v, r[k])
        elif isinstance(v, bool):
            assert r[k] == str(v).lower(), (k, v, r[k])
        else:
            assert r[k] == v, (k, v, r[k])
failed = [a for a in t if a["status"] == "failed"]
assert len(failed) == 1 and "pixel_pitch_um" in failed[0]["error"]
print("ok", len(t))
"#;
    let o = ok(
        Command::new(&py)
            .arg("-c")
            .arg(script)
            .arg(out.join("campaign.parquet"))
            .arg(out.join("campaign.csv"))
            .output()
            .unwrap(),
        "reading the table",
    );
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("ok 157"));
}
