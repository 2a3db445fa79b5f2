//! `cb experiment merge`: shards of one experiment joined into what one invocation of all their runs writes.

use super::*;

/// `cb experiment merge DIR... --out DIR`: the shards' runs (each folder written by `cb
/// experiment ... --runs-from A --runs-to B`) as one experiment: the same `summary.json`, CSVs
/// and figures a single run of all their indices writes, byte for byte but for `wall_s` (here
/// the shards' sum), and their `runs/` folders. Shards of different setups, or holding a run
/// twice, are refused.
pub fn merge(shards: &[PathBuf], out: &Path) -> Result<()> {
    if shards.is_empty() {
        bail!("cb experiment merge: name the shards' folders");
    }
    let mut all: Vec<Shard> = Vec::new();
    for d in shards {
        let p = d.join(SHARD_FILE);
        let txt = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        let s: Shard =
            serde_json::from_slice(&txt).with_context(|| format!("reading {}", p.display()))?;
        if let Some(first) = all.first() {
            if first.setup != s.setup {
                bail!(
                    "{} is a shard of another experiment than {} (task, features, trials, seed, parameters or launch file differ)",
                    d.display(),
                    shards[0].display()
                );
            }
        }
        all.push(s);
    }
    all.sort_by_key(|s| s.runs);
    let first = &all[0];
    let (task, trials, kinds) = (first.task, first.trials, first.kinds.clone());
    let mut results: Vec<RunResult> = all.iter().flat_map(|s| s.results.clone()).collect();
    // A whole run's order: each feature kind's runs, then the constant baseline's.
    let order = |r: &RunResult| {
        let arm = match r.constant_deg {
            Some(_) => kinds.len(),
            None => kinds
                .iter()
                .position(|k| *k == r.features)
                .unwrap_or(kinds.len()),
        };
        (arm, r.run)
    };
    results.sort_by_key(order);
    if let Some(w) = results.windows(2).find(|w| order(&w[0]) == order(&w[1])) {
        bail!("run {} of {:?} is in two shards", w[0].run, w[0].features);
    }
    // The sweep's walks, amplitude by amplitude, in run order.
    let mut sweep = first.sweep.clone();
    for s in &all[1..] {
        if s.sweep.len() != sweep.len() {
            bail!("the shards' constant sweeps cover different amplitudes");
        }
        for (a, b) in sweep.iter_mut().zip(&s.sweep) {
            a.speed_10_30.extend(&b.speed_10_30);
            a.speed_first_20.extend(&b.speed_first_20);
            a.falls += b.falls;
            a.fell.extend(&b.fell);
            a.returns.extend(&b.returns);
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for d in shards {
        copy_dir(&d.join("runs"), &out.join("runs"))?;
    }
    let wall_s = all.iter().map(|s| s.wall_s).sum();
    let runs = (
        all.iter().map(|s| s.runs.0).min().unwrap_or(0),
        all.iter().map(|s| s.runs.1).max().unwrap_or(0),
    );
    let merged = Shard {
        setup: first.setup.clone(),
        task,
        kinds,
        trials,
        runs,
        wall_s,
        results,
        sweep,
        pushes: first.pushes,
    };
    std::fs::write(out.join(SHARD_FILE), serde_json::to_vec(&merged)?)?;
    write_outputs(&merged, out)?;
    println!(
        "merged {} shards ({} runs) into {}",
        shards.len(),
        merged.results.len(),
        out.display()
    );
    Ok(())
}

/// Copies the files under `from` into `to`, folders included (nothing when `from` is absent).
pub(super) fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    if !from.is_dir() {
        return Ok(());
    }
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let dst = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &dst)?;
        } else {
            std::fs::copy(e.path(), &dst)
                .with_context(|| format!("copying {}", e.path().display()))?;
        }
    }
    Ok(())
}
