//! `cb log`: attach a logger to a running group; `cb log info`; `cb log recover`.

use anyhow::{bail, Context, Result};
use cb_logger::{record, RecordOptions, RunInfo, SinkOptions};
use cb_runtime::ipc::{default_prefix, list_services};
use cb_runtime::{signals, supervisor};
use std::path::{Path, PathBuf};

/// The git revision `cb` was built from.
const GIT_REVISION: &str = env!("CB_GIT_REVISION");

/// Records `group` into `out` until Ctrl-C or `duration` s.
pub fn attach(group: &str, out: &Path, duration: Option<f64>, foxglove: bool) -> Result<()> {
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be a positive number of seconds");
        }
    }
    signals::install();
    let state = supervisor::read_state(group);
    let prefix = state
        .as_ref()
        .and_then(|s| s["prefix"].as_str().map(str::to_string))
        .unwrap_or_else(|| default_prefix(group));
    let services = list_services(&prefix, &format!("cb/{group}/"))
        .with_context(|| format!("listing the services of group `{group}`"))?;
    if services.is_empty() {
        bail!("group `{group}` is not running: no services under cb/{group}/ (iceoryx2 prefix `{prefix}`)");
    }
    let mut run = RunInfo {
        group: group.to_string(),
        urdf: Some(("cb_biped.urdf".into(), cb_logger::DEFAULT_URDF.into())),
        ..Default::default()
    };
    run.extra.insert("git_revision".into(), GIT_REVISION.into());
    run.extra.insert("attached_by".into(), "cb log".into());
    if let Some(s) = &state {
        run.extra.insert(
            "mode".into(),
            s["mode"].as_str().unwrap_or_default().to_string(),
        );
        if let Some(p) = s["launch_file"].as_str() {
            if let Ok(text) = std::fs::read_to_string(p) {
                run.launch = Some((p.to_string(), text));
            }
        }
    }
    let opts = RecordOptions {
        group: group.to_string(),
        prefix,
        member: format!("cblog{}", std::process::id()),
        out: out.to_path_buf(),
        subscribe_known: false,
        duration_s: duration,
        sink: SinkOptions {
            foxglove,
            ..Default::default()
        },
        run,
    };
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {elapsed} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    let mut prog = |n: u64, counts: &std::collections::BTreeMap<String, cb_logger::TopicCount>| {
        let lost: u64 = counts.values().map(|c| c.missed).sum();
        bar.set_message(format!(
            "{n} messages, {} topics, {lost} lost",
            counts.len()
        ));
        bar.tick();
    };
    let report = record(&opts, &|| signals::terminate_requested(), &mut prog)
        .with_context(|| format!("recording group `{group}` into {}", out.display()))?;
    bar.finish_and_clear();
    println!(
        "{}: {} messages in {:.1} s, {} lost",
        report.path, report.messages, report.seconds, report.missed
    );
    for (topic, c) in &report.topics {
        println!(
            "  {topic:<32} {:>9} messages {:>6} lost  ({})",
            c.messages, c.missed, c.type_name
        );
    }
    for f in &report.foreign {
        println!("  not logged (unknown payload type): {f}");
    }
    if let Some(e) = report.error {
        bail!("recording stopped early: {e} (chunks flushed before it are in the file)");
    }
    Ok(())
}

/// `cb log info FILE`.
pub fn info(file: &Path, as_json: bool) -> Result<()> {
    let i = cb_logger::info(file)?;
    if as_json {
        println!("{}", serde_json::to_string_pretty(&i)?);
        return Ok(());
    }
    println!(
        "{}: {} ({} messages, {:.3} s, {} lost)",
        i.path,
        if i.finished {
            "finished"
        } else {
            "UNFINISHED (run `cb log recover`)"
        },
        i.messages,
        i.end_ns.saturating_sub(i.start_ns) as f64 * 1e-9,
        i.missed
    );
    if let Some(s) = &i.stopped_at {
        println!("  reading stopped at: {s}");
    }
    println!(
        "  {:<32} {:<28} {:>9} {:>7} {:>10}",
        "topic", "schema", "messages", "lost", "rate Hz"
    );
    for (t, v) in &i.topics {
        let span = v.last_ns.saturating_sub(v.first_ns) as f64 * 1e-9;
        let rate = if span > 0.0 {
            (v.messages.saturating_sub(1)) as f64 / span
        } else {
            0.0
        };
        println!(
            "  {t:<32} {:<28} {:>9} {:>7} {:>10.1}",
            v.schema,
            v.messages,
            v.missed.map_or("-".into(), |m| m.to_string()),
            rate
        );
    }
    if !i.attachments.is_empty() {
        println!("  attachments: {}", i.attachments.join(", "));
    }
    if let Some(run) = i.metadata.get(cb_logger::sink::RUN_METADATA) {
        for (k, v) in run {
            println!("  {k}: {v}");
        }
    }
    Ok(())
}

/// `cb log recover IN OUT`.
pub fn recover(input: &Path, output: &Path) -> Result<()> {
    let r = cb_logger::recover(input, output)?;
    println!(
        "{}: kept {} messages, {} channels, {} attachments, {} metadata records",
        output.display(),
        r.messages,
        r.channels,
        r.attachments,
        r.metadata
    );
    if let Some(s) = r.stopped_at {
        println!("  the input ends in an unreadable record (an unclosed chunk): {s}");
    }
    Ok(())
}

/// Default output of `cb log`: `<group>-<unix seconds>.mcap`.
pub fn default_out(group: &str) -> PathBuf {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    PathBuf::from(format!("{group}-{t}.mcap"))
}
