//! `cb experiment --slurm` against a real single-node Slurm cluster (Debian's slurmctld,
//! slurmd, slurm-client and munge; `tests/slurm/cluster.sh` starts it). Needs root; skipped
//! without it or without Slurm, unless `CB_REQUIRE_SLURM=1` (CI) makes that a failure.

use cb_integration_tests::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The cluster of one test, stopped when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    fn start(dir: &Path) -> Option<Self> {
        let required = std::env::var("CB_REQUIRE_SLURM").is_ok_and(|v| v == "1");
        // SAFETY: geteuid has no preconditions.
        let root = unsafe { libc::geteuid() } == 0;
        let installed = ["slurmctld", "slurmd", "sbatch", "munged"].iter().all(|b| {
            std::process::Command::new("sh")
                .args(["-c", &format!("command -v {b}")])
                .output()
                .is_ok_and(|o| o.status.success())
        });
        if !(root && installed) {
            let why = "a Slurm cluster needs root and Debian's slurmctld, slurmd, slurm-client and munge (.ci/run installs them)";
            assert!(!required, "CB_REQUIRE_SLURM=1: {why}");
            eprintln!("SKIPPED: {why}");
            return None;
        }
        let o = run(
            std::process::Command::new(repo_root().join("tests/slurm/cluster.sh"))
                .args(["start", dir.to_str().unwrap()]),
        );
        assert!(o.status.success(), "the cluster did not start");
        Some(Self {
            dir: dir.to_path_buf(),
            conf: dir.join("slurm.conf"),
        })
    }

    /// The state of job `id` (`scontrol show job`), e.g. "COMPLETED".
    fn state(&self, id: &str) -> String {
        let o = std::process::Command::new("scontrol")
            .args(["show", "job", id])
            .env("SLURM_CONF", &self.conf)
            .output()
            .expect("scontrol");
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        text.split_whitespace()
            .find_map(|w| w.strip_prefix("JobState="))
            .unwrap_or("UNKNOWN")
            .to_string()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = std::process::Command::new(repo_root().join("tests/slurm/cluster.sh"))
            .args(["stop", self.dir.to_str().unwrap()])
            .status();
    }
}

#[test]
fn a_sweep_submitted_to_slurm_merges_into_what_a_local_run_writes() {
    let dir = temp_dir("slurm");
    let Some(cluster) = Cluster::start(&dir.join("cluster")) else {
        return;
    };
    let settings = dir.join("learner.toml");
    std::fs::write(&settings, "n_explore = 20\n").unwrap();
    // 2 array tasks × 2 runs × 2 trials, both feature kinds.
    let exp = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "experiment",
            "stepping",
            "--runs",
            "4",
            "--trials",
            "2",
            "--jobs",
            "1",
            "--learner",
            settings.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let mut c = cb(&args);
        // Submitted from a folder outside the repository: what the shards run must not
        // depend on the folder `sbatch` was called from.
        c.env("SLURM_CONF", &cluster.conf).current_dir(&dir);
        let o = run(c);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let on_slurm = dir.join("slurm-out");
    let printed = exp(
        &on_slurm,
        &[
            "--slurm",
            "--runs-per-shard",
            "2",
            "--array-parallelism",
            "2",
            "--partition",
            "debug",
        ],
    );
    // The last line: "<array id> <merge id>".
    let ids: Vec<String> = printed
        .lines()
        .last()
        .unwrap()
        .split_whitespace()
        .map(str::to_string)
        .collect();
    assert_eq!(ids.len(), 2, "{printed}");
    assert!(printed.contains("2 array tasks"), "{printed}");
    let t0 = Instant::now();
    loop {
        let s = cluster.state(&ids[1]);
        if s == "COMPLETED" {
            break;
        }
        assert!(
            ![
                "FAILED",
                "CANCELLED",
                "TIMEOUT",
                "NODE_FAIL",
                "OUT_OF_MEMORY"
            ]
            .contains(&s.as_str()),
            "the merge job {}: {s}; logs in {}",
            ids[1],
            on_slurm.join("slurm").display()
        );
        assert!(
            t0.elapsed() < Duration::from_secs(900),
            "the jobs did not finish in 15 min (merge job {s})"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    eprintln!(
        "slurm: shards and merge done in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    for i in 0..2 {
        assert_eq!(cluster.state(&format!("{}_{i}", ids[0])), "COMPLETED");
        let shard = read_json(&on_slurm.join(format!("shards/shard-{i}/shard.json")));
        assert_eq!(shard["runs"], serde_json::json!([2 * i, 2 * i + 2]));
    }
    // The same experiment on this machine, in one go.
    let local = dir.join("local");
    exp(&local, &[]);
    // The merged output is the local run's, file for file, but the wall time (the Slurm
    // folder, its scripts, logs and shards, aside).
    let merged = dir.join("merged-view");
    std::fs::create_dir_all(&merged).unwrap();
    for f in experiment_files(&on_slurm) {
        if f.starts_with("slurm") || f.starts_with("shards") {
            continue;
        }
        let to = merged.join(&f);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(on_slurm.join(&f), to).unwrap();
    }
    assert_same_experiment(&local, &merged);
}

#[test]
fn slurm_script_only_writes_the_scripts_and_submits_nothing() {
    let dir = temp_dir("slurmscript");
    let out = dir.join("out");
    let o = run(cb(&[
        "experiment",
        "walking",
        "--runs",
        "3",
        "--slurm",
        "--slurm-script-only",
        "--out",
        out.to_str().unwrap(),
    ])
    // No sbatch reachable: nothing may try to run it.
    .env("PATH", "/nonexistent"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let a = std::fs::read_to_string(out.join("slurm/shards.sbatch")).unwrap();
    assert!(a.contains("#SBATCH --array=0-2\n"), "{a}");
    assert!(a.contains(" experiment walking --features both --runs 3 "));
    assert!(std::fs::read_to_string(out.join("slurm/merge.sbatch"))
        .unwrap()
        .contains(" experiment merge "));
    assert!(!String::from_utf8_lossy(&o.stdout).contains("submitted"));
}
