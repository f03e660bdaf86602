//! `gsis batch --slurm`: the campaign as a Slurm job array (task `i` of `n` processes shard
//! `i/n`) followed by a merge job that runs once every task has succeeded
//! (`--dependency=afterok`). Each task writes only its own datasets' files, so resubmitting
//! the array script for the failed task ids (`sbatch --array=3,7 OUT/slurm/array.sbatch`)
//! completes the campaign; the merge script can then be submitted again by hand.

use std::path::Path;
use std::process::Command;

use anyhow::Context;

use super::Args;

/// Quotes `s` for a POSIX shell.
fn sh(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn header(a: &Args, name: &str, log: &str) -> String {
    let mut s = String::from("#!/bin/bash\n");
    s += &format!("#SBATCH --job-name={name}\n");
    s += &format!("#SBATCH --cpus-per-task={}\n", a.cpus_per_task);
    s += &format!("#SBATCH --output={log}\n");
    if let Some(p) = &a.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &a.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    s
}

/// The array and merge scripts for `tasks` tasks.
pub fn scripts(a: &Args, out: &Path, exe: &Path, tasks: usize) -> anyhow::Result<(String, String)> {
    let campaign = a.campaign.canonicalize().with_context(|| format!("{}", a.campaign.display()))?;
    let logs = out.join("slurm");
    let opts: Vec<String> = a.batch_options().iter().map(|o| sh(o)).collect();
    let opts = if opts.is_empty() { String::new() } else { format!(" {}", opts.join(" ")) };
    let limit = a.max_parallel.map(|k| format!("%{k}")).unwrap_or_default();
    let mut array = header(a, "gsis-batch", &format!("{}/task-%A_%a.log", logs.display()));
    array += &format!("#SBATCH --array=0-{}{limit}\n", tasks - 1);
    array += "set -euo pipefail\n";
    array += "export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n";
    array += &format!(
        "exec {} batch {} --out {} --shard \"${{SLURM_ARRAY_TASK_ID}}/{tasks}\" --quiet{opts}\n",
        sh(&exe.to_string_lossy()),
        sh(&campaign.to_string_lossy()),
        sh(&out.to_string_lossy()),
    );
    let mut merge = header(a, "gsis-batch-merge", &format!("{}/merge-%j.log", logs.display()));
    merge += "set -euo pipefail\n";
    merge += &format!(
        "exec {} batch {} --out {} --merge-only{opts}\n",
        sh(&exe.to_string_lossy()),
        sh(&campaign.to_string_lossy()),
        sh(&out.to_string_lossy()),
    );
    Ok((array, merge))
}

fn sbatch(args: &[&str], script: &Path) -> anyhow::Result<String> {
    let o = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .arg(script)
        .output()
        .context("running sbatch (is Slurm installed and SLURM_CONF set? see deploy/slurm/README.md)")?;
    anyhow::ensure!(
        o.status.success(),
        "sbatch {}: {}",
        script.display(),
        String::from_utf8_lossy(&o.stderr).trim()
    );
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let text = String::from_utf8_lossy(&o.stdout);
    let id = text.trim().split(';').next().unwrap_or_default().to_string();
    anyhow::ensure!(!id.is_empty(), "sbatch {}: printed no job id", script.display());
    Ok(id)
}

/// Writes the scripts under OUT/slurm and submits them (or prints them, with --dry-run).
pub fn submit(a: &Args, out: &Path, datasets: usize) -> anyhow::Result<()> {
    let tasks = a.tasks.unwrap_or(datasets).clamp(1, datasets.clamp(1, 1000));
    anyhow::ensure!(a.cpus_per_task >= 1, "--cpus-per-task must be at least 1");
    let exe = std::env::current_exe().context("finding the gsis executable")?;
    let (array, merge) = scripts(a, out, &exe, tasks)?;
    let dir = out.join("slurm");
    let (array_path, merge_path) = (dir.join("array.sbatch"), dir.join("merge.sbatch"));
    if a.dry_run {
        println!(
            "# {array_path}: {datasets} dataset(s) in {tasks} task(s)",
            array_path = array_path.display()
        );
        print!("{array}");
        println!("# {}", merge_path.display());
        print!("{merge}");
        println!("# submit: sbatch --parsable {}", array_path.display());
        println!(
            "#         sbatch --parsable --dependency=afterok:<array job id> --kill-on-invalid-dep=yes {}",
            merge_path.display()
        );
        return Ok(());
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    gsis::io::atomic_write(&array_path, array.as_bytes())?;
    gsis::io::atomic_write(&merge_path, merge.as_bytes())?;
    let array_id = sbatch(&[], &array_path)?;
    // A merge whose array failed is cancelled, not left pending forever.
    let merge_id =
        sbatch(&[&format!("--dependency=afterok:{array_id}"), "--kill-on-invalid-dep=yes"], &merge_path)?;
    println!("array job {array_id} ({tasks} tasks over {datasets} datasets), merge job {merge_id}");
    println!("table when done: {}", out.join("campaign.parquet").display());
    if !a.quiet {
        eprintln!(
            "re-run failed tasks with: sbatch --array=<ids> {} ; then: sbatch {}",
            array_path.display(),
            merge_path.display()
        );
    }
    Ok(())
}
