//! `cb experiment TASK --slurm`: an experiment as a Slurm job array of shards, plus a
//! dependent merge job.
//!
//! Array task i runs the run indices `i·R .. min((i+1)·R, runs)` (R runs a shard) with exactly
//! the seeds those runs get in a whole run (`--runs-from/--runs-to`), into `OUT/shards/shard-i`;
//! the merge job (`--dependency=afterok` on the whole array) runs `cb experiment merge` over
//! every shard into `OUT`, which then holds what one `cb experiment` run writes
//! (docs/SCALING.md). Each task has its own `CB_GROUP` and `CB_STATE_DIR`, so shards on one
//! node never share a group name or a state folder. The scripts call the `cb` binary by the
//! absolute path it was started from, so it (and `OUT`) must be on a file system every node
//! sees.

use crate::experiment::{ExperimentArgs, SWEEP_MAX_DEG};
use anyhow::{anyhow, bail, Context, Result};
use std::path::{Path, PathBuf};

/// How the experiment goes onto Slurm.
#[derive(Debug, Clone, Default)]
pub struct SlurmArgs {
    /// `--partition` of both jobs (`None`: the cluster's default).
    pub partition: Option<String>,
    /// At most this many array tasks at once (`%K` of `--array`; `None`: no limit).
    pub array_parallelism: Option<usize>,
    /// Runs each array task (shard) holds.
    pub runs_per_shard: usize,
    /// Write the scripts, do not submit them.
    pub script_only: bool,
}

/// The scripts written for a Slurm experiment, and the job ids once submitted.
#[derive(Debug, Clone)]
pub struct SlurmJobs {
    /// The job-array script.
    pub shards_script: PathBuf,
    /// The merge script.
    pub merge_script: PathBuf,
    /// Array tasks (shards).
    pub tasks: usize,
    /// (array job id, merge job id), once submitted.
    pub ids: Option<(String, String)>,
}

/// A word for a POSIX shell, single-quoted where it needs to be.
fn sh(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// An absolute path (made from the current folder) as a shell word.
fn abs(p: &Path) -> Result<String> {
    let a = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    };
    a.to_str()
        .map(sh)
        .ok_or_else(|| anyhow!("{} is not UTF-8", a.display()))
}

/// The `cb experiment` arguments every shard shares (all but `--runs-from/--runs-to` and
/// `--out`), with every file made absolute.
fn shared_args(a: &ExperimentArgs) -> Result<Vec<String>> {
    let mut v = vec![
        "experiment".to_string(),
        sh(&a.task),
        "--features".into(),
        sh(&a.features),
        "--runs".into(),
        a.runs.to_string(),
        "--jobs".into(),
        a.jobs.to_string(),
        "--seed".into(),
        a.seed.to_string(),
    ];
    if let Some(t) = a.trials {
        v.extend(["--trials".into(), t.to_string()]);
    }
    for (flag, p) in [
        ("--params", &a.params),
        ("--learner", &a.learner),
        ("--launch", &a.launch),
    ] {
        if let Some(p) = p {
            v.extend([flag.to_string(), abs(p)?]);
        }
    }
    if let Some(p) = a.pushes {
        let base = match a.task.as_str() {
            "stepping" => cb_sim::Pushes::stepping(),
            _ => cb_sim::Pushes::walking(),
        };
        if p != base.with_impulse(p.impulse_ns[0], p.impulse_ns[1]) {
            bail!("--slurm: pushes other than `--push-impulse` sets are not on the command line");
        }
        v.extend([
            "--disturbance".into(),
            "pushes".into(),
            "--push-impulse".into(),
            format!("{},{}", p.impulse_ns[0], p.impulse_ns[1]),
        ]);
        // One word: a negative amplitude is not taken for a flag.
        v.push(format!("--constant-deg={}", a.constant_deg));
    }
    if a.sweep_max_deg != SWEEP_MAX_DEG {
        v.extend(["--sweep-max-deg".into(), a.sweep_max_deg.to_string()]);
    }
    Ok(v)
}

/// Writes `OUT/slurm/shards.sbatch` and `OUT/slurm/merge.sbatch` for the experiment `a`
/// (whose `cb` binary is `cb`), and submits them with `sbatch` unless `s.script_only`: the
/// array first, then the merge with `--dependency=afterok:<array>`.
pub fn submit(a: &ExperimentArgs, s: &SlurmArgs, cb: &Path) -> Result<SlurmJobs> {
    if !matches!(a.task.as_str(), "stepping" | "walking") {
        bail!(
            "--slurm runs one experiment, stepping or walking (not `{}`)",
            a.task
        );
    }
    if a.slice.is_some() {
        bail!("--slurm makes the shards itself: drop --runs-from/--runs-to");
    }
    if a.runs == 0 || s.runs_per_shard == 0 {
        bail!("--runs and --runs-per-shard must be at least 1");
    }
    if s.array_parallelism == Some(0) {
        bail!("--array-parallelism must be at least 1");
    }
    let tasks = a.runs.div_ceil(s.runs_per_shard);
    let out = abs(&a.out)?;
    // The output folder goes into `#SBATCH` lines, which take no quoting.
    if out.starts_with('\'') {
        bail!("--slurm: the output folder's path {out} must be a plain word (letters, digits, - _ . / and the like)");
    }
    let dir = a.out.join("slurm");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let slurm_dir = format!("{out}/slurm");
    let cb = abs(cb)?;
    let task = sh(&a.task);
    let partition = s
        .partition
        .as_ref()
        .map(|p| format!("#SBATCH --partition={}\n", sh(p)))
        .unwrap_or_default();
    let limit = s
        .array_parallelism
        .map(|k| format!("%{k}"))
        .unwrap_or_default();
    let shards_script = format!(
        r#"#!/bin/bash
# Written by `cb experiment {task} --slurm`: one shard of the experiment per array task.
#SBATCH --job-name=cb-{task}
#SBATCH --array=0-{last}{limit}
#SBATCH --cpus-per-task={jobs}
#SBATCH --output={slurm_dir}/shard-%a.log
{partition}set -euo pipefail
i=$SLURM_ARRAY_TASK_ID
from=$(( i * {per} ))
to=$(( from + {per} ))
if [ "$to" -gt {runs} ]; then to={runs}; fi
# Each shard its own group name and state folder: shards on one node never collide.
export CB_GROUP="cb-{task}-$SLURM_ARRAY_JOB_ID-$i"
export CB_STATE_DIR="{slurm_dir}/state-$i"
exec {cb} {args} --runs-from "$from" --runs-to "$to" --out "{out}/shards/shard-$i"
"#,
        last = tasks - 1,
        jobs = a.jobs.max(1),
        per = s.runs_per_shard,
        runs = a.runs,
        args = shared_args(a)?.join(" "),
    );
    let shard_dirs: Vec<String> = (0..tasks)
        .map(|i| format!("{out}/shards/shard-{i}"))
        .collect();
    let merge_script = format!(
        r#"#!/bin/bash
# Written by `cb experiment {task} --slurm`: the shards merged into what one run writes.
#SBATCH --job-name=cb-{task}-merge
#SBATCH --cpus-per-task=1
#SBATCH --output={slurm_dir}/merge.log
{partition}set -euo pipefail
exec {cb} experiment merge {shards} --out {out}
"#,
        shards = shard_dirs.join(" "),
    );
    let (sp, mp) = (dir.join("shards.sbatch"), dir.join("merge.sbatch"));
    std::fs::write(&sp, shards_script).with_context(|| format!("writing {}", sp.display()))?;
    std::fs::write(&mp, merge_script).with_context(|| format!("writing {}", mp.display()))?;
    let mut jobs = SlurmJobs {
        shards_script: sp,
        merge_script: mp,
        tasks,
        ids: None,
    };
    if s.script_only {
        return Ok(jobs);
    }
    let array = sbatch(&[], &jobs.shards_script)?;
    let merge = sbatch(
        &[format!("--dependency=afterok:{array}")],
        &jobs.merge_script,
    )?;
    jobs.ids = Some((array, merge));
    Ok(jobs)
}

/// `sbatch --parsable ARGS SCRIPT`: the job id it prints.
fn sbatch(args: &[String], script: &Path) -> Result<String> {
    let o = std::process::Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .arg(script)
        .output()
        .map_err(|e| anyhow!("running sbatch: {e} (is Slurm's client installed and on PATH?)"))?;
    if !o.status.success() {
        bail!(
            "sbatch {} failed: {}",
            script.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    // `--parsable` prints "id" or "id;cluster".
    let text = String::from_utf8_lossy(&o.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch printed no job id: {text:?}");
    }
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(out: &Path) -> ExperimentArgs {
        ExperimentArgs {
            task: "stepping".into(),
            features: "both".into(),
            runs: 5,
            slice: None,
            trials: Some(2),
            jobs: 1,
            seed: 3,
            params: None,
            learner: Some(PathBuf::from("my settings.toml")),
            launch: None,
            pushes: None,
            constant_deg: crate::experiment::DISTURBED_CONSTANT_DEG,
            sweep_max_deg: SWEEP_MAX_DEG,
            out: out.to_path_buf(),
        }
    }

    #[test]
    fn the_scripts_cut_the_runs_into_shards_and_merge_them_after_the_array() {
        let out = std::env::temp_dir().join(format!("cb-slurm-{}", std::process::id()));
        let s = SlurmArgs {
            partition: Some("short".into()),
            array_parallelism: Some(2),
            runs_per_shard: 2,
            script_only: true,
        };
        let jobs = submit(&args(&out), &s, Path::new("/opt/cb/bin/cb")).unwrap();
        assert_eq!(jobs.tasks, 3, "5 runs, 2 a shard");
        assert!(jobs.ids.is_none());
        let a = std::fs::read_to_string(&jobs.shards_script).unwrap();
        assert!(a.contains("#SBATCH --array=0-2%2\n"), "{a}");
        assert!(a.contains("#SBATCH --partition=short\n"));
        assert!(a.contains("from=$(( i * 2 ))"));
        assert!(a.contains("if [ \"$to\" -gt 5 ]; then to=5; fi"));
        assert!(a.contains("export CB_GROUP=\"cb-stepping-$SLURM_ARRAY_JOB_ID-$i\""));
        assert!(a.contains("exec /opt/cb/bin/cb experiment stepping --features both --runs 5 --jobs 1 --seed 3 --trials 2 --learner '"));
        assert!(
            a.contains("/my settings.toml' --runs-from \"$from\""),
            "{a}"
        );
        let m = std::fs::read_to_string(&jobs.merge_script).unwrap();
        assert!(m.contains("experiment merge "));
        assert!(m.contains("/shards/shard-0 "));
        assert!(m.contains("/shards/shard-2 --out "));
        // Pushed stepping: its pushes and its negative constant, one word each.
        let mut pushed = args(&out);
        pushed.pushes = Some(cb_sim::Pushes::stepping());
        pushed.constant_deg = -2.0;
        let jobs = submit(&pushed, &s, Path::new("/opt/cb/bin/cb")).unwrap();
        let a = std::fs::read_to_string(&jobs.shards_script).unwrap();
        assert!(
            a.contains(" --disturbance pushes --push-impulse 20,30 --constant-deg=-2 "),
            "{a}"
        );
        // A shard slice of its own, or no runs, is refused.
        let mut bad = args(&out);
        bad.slice = Some((0, 1));
        assert!(submit(&bad, &s, Path::new("cb")).is_err());
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn shell_words_are_quoted_where_they_need_it() {
        assert_eq!(sh("--runs"), "--runs");
        assert_eq!(sh("/a/b.toml"), "/a/b.toml");
        assert_eq!(sh("a b"), "'a b'");
        assert_eq!(sh("it's"), r"'it'\''s'");
        assert_eq!(sh(""), "''");
    }
}
