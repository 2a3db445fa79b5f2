//! `cb-learner`: the learner process. Subscribes to section samples, answers each with a policy
//! command (and, at a trial's end, a reset request), publishes learner statistics, and
//! checkpoints every trial; restarted, it resumes from the checkpoint.

use anyhow::{Context, Result};
use cb_learner::{FeatureKind, LearnTask, Learner, LearnerConfig};
use cb_runtime::member::Heartbeater;
use cb_runtime::{signals, MemberEnv};
use cb_shm_types::{
    member_state, sim_command, LearnerStats, PolicyCommand, SectionSample, SimControl,
    MAX_FEATURE_DIM, STATE_DIM,
};
use clap::Parser;
use std::io::Write;
use std::path::PathBuf;

/// Columns of `sections.csv`: one row per section the learner answered. `trial` counts from 0
/// (the exploration phase holds trial 0's row numbers too), `psi_roll_deg` is ψ_roll at the
/// section, `u_deg` the amplitude chosen for the next step, `feature*` the learner's input
/// (NaN while exploring or beyond the feature dimension).
const SECTIONS_HEADER: &str = "trial,phase,section_index,tick,time_s,psi_roll_deg,psi_pitch_rate,u_deg,reward,value,feature0,feature1,feature2,fallen";

#[derive(Parser)]
#[command(about = "Actor-critic on KDR features, once per Poincaré section")]
struct Args {
    /// `stepping` or `walking`.
    #[arg(long, default_value = "stepping")]
    task: String,
    /// `kdr` or `random`.
    #[arg(long, default_value = "kdr")]
    features: String,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Checkpoint file (default: $CB_OUT/learner.ckpt.json, or none).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Stop after this many learning trials (0: run until stopped).
    #[arg(long, default_value_t = 0)]
    trials: u64,
    /// Reset perturbation, rad (standard deviation of the joint offsets).
    #[arg(long, default_value_t = 0.01)]
    perturbation: f64,
    /// Exploration samples before the feature is fitted (the paper's 200).
    #[arg(long, default_value_t = 200)]
    explore: usize,
    /// Learner settings to put over the task's defaults (TOML, any subset of
    /// `LearnerConfig`, as `cb experiment --learner`); ignored when resuming a checkpoint,
    /// which carries its own.
    #[arg(long)]
    settings: Option<PathBuf>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("learner").map_err(anyhow::Error::msg)?;
    let task = match args.task.as_str() {
        "stepping" => LearnTask::Stepping,
        "walking" => LearnTask::Walking,
        t => anyhow::bail!("--task {t}: `stepping` or `walking`"),
    };
    let features = match args.features.as_str() {
        "kdr" => FeatureKind::Kdr,
        "random" => FeatureKind::Random,
        f => anyhow::bail!("--features {f}: `kdr` or `random`"),
    };
    let ckpt = args
        .checkpoint
        .clone()
        .or_else(|| env.out.as_ref().map(|o| o.join("learner.ckpt.json")));
    let mut learner = match &ckpt {
        Some(p) if p.is_file() => {
            let l = Learner::load(p)?;
            eprintln!(
                "[{}] resumed from {} at trial {}",
                env.member,
                p.display(),
                l.trial
            );
            l
        }
        _ => {
            let mut cfg = LearnerConfig::new(task, features, args.seed);
            cfg.n_explore = args.explore;
            if let Some(f) = &args.settings {
                let txt = std::fs::read_to_string(f)
                    .with_context(|| format!("learner settings {}", f.display()))?;
                cfg = cfg
                    .with_overrides(&txt)
                    .with_context(|| format!("learner settings {}", f.display()))?;
            }
            cfg.validate()
                .with_context(|| format!("--explore {} / --settings", args.explore))?;
            Learner::new(cfg)
        }
    };
    // One row per section answered, for the run folder's plots (`cb launch` draws them).
    let mut section_log = match &env.out {
        Some(dir) => {
            let p = dir.join("sections.csv");
            let resumed = learner.trial > 0 && p.is_file();
            let f = std::fs::OpenOptions::new()
                .create(true)
                .append(resumed)
                .write(true)
                .truncate(!resumed)
                .open(&p)
                .with_context(|| format!("opening {}", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            if !resumed {
                writeln!(w, "{SECTIONS_HEADER}")?;
            }
            Some(w)
        }
        None => None,
    };
    let ctx = env.connect().context("joining the group")?;
    let mut sections = ctx.subscriber::<SectionSample>(256)?;
    let mut policy = ctx.publisher::<PolicyCommand>()?;
    let mut stats = ctx.publisher::<LearnerStats>()?;
    let mut control = ctx.publisher::<SimControl>()?;
    let mut hb = Heartbeater::new(&ctx)?;
    hb.beat(member_state::RUNNING, learner.trial, true)?;
    // After a reset request, sections of the old trial still in flight are skipped.
    let mut stale_reset: Option<u32> = None;
    while !signals::terminate_requested() {
        let Some(s) = sections.receive()? else {
            hb.beat(member_state::RUNNING, learner.trial, false)?;
            cb_runtime::clock::sleep_ns(100_000);
            continue;
        };
        if stale_reset == Some(s.reset_count) {
            continue;
        }
        if learner.explored.len() % 50 == 0 && learner.ac.is_none() && s.section_index == 0 {
            println!(
                "[{}] exploring: {}/{} samples",
                env.member,
                learner.explored.len(),
                learner.cfg.n_explore
            );
        }
        stale_reset = None;
        let d = learner.on_section(&s)?;
        if let Some(w) = section_log.as_mut() {
            let f = |k: usize| d.feature.get(k).copied().unwrap_or(f64::NAN);
            writeln!(
                w,
                "{},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.8},{:.8},{:.8},{:.8},{:.8},{}",
                learner.trial,
                if d.exploring { "explore" } else { "learn" },
                s.section_index,
                s.header.tick,
                s.time_s,
                s.psi_roll.to_degrees(),
                s.psi_pitch_rate,
                d.u_deg,
                d.reward,
                d.value,
                f(0),
                f(1),
                f(2),
                s.fallen
            )?;
        }
        if d.reset {
            let mut c = SimControl::default();
            c.command = sim_command::RESET;
            c.seed = (learner.trial as u32).wrapping_add(args.seed as u32 * 7919);
            c.perturbation = args.perturbation;
            control.publish(c, s.header.tick)?;
            stale_reset = Some(s.reset_count);
        }
        let mut cmd = PolicyCommand::default();
        cmd.section_index = s.section_index;
        match task {
            LearnTask::Stepping => cmd.a_step = d.u_deg.to_radians(),
            LearnTask::Walking => cmd.a_walk = d.u_deg.to_radians(),
        }
        cmd.request_reset = u32::from(d.reset);
        policy.publish(cmd, s.header.tick)?;
        let mut st = LearnerStats::default();
        st.trial = learner.trial;
        st.section_in_trial = learner.section_in_trial as u64;
        st.reward = d.reward;
        st.trial_return = learner.trial_return;
        st.td_error = d.td_error;
        st.value = d.value;
        for (k, f) in d.feature.iter().take(MAX_FEATURE_DIM).enumerate() {
            st.feature[k] = *f;
        }
        st.sigma = d.sigma.to_radians();
        st.feature_dim = learner.cfg.dim() as u32;
        st.phase = u32::from(!d.exploring);
        if let Some(p) = &learner.projection {
            let n = (p.dim * STATE_DIM).min(st.projection.len());
            st.projection[..n].copy_from_slice(&p.b[..n]);
        }
        stats.publish(st, s.header.tick)?;
        if let Some(ret) = d.trial_return {
            if let Some(out) = &env.out {
                let mut csv = String::from("trial,return\n");
                for (k, r) in learner.returns.iter().enumerate() {
                    csv.push_str(&format!("{},{r}\n", k + 1));
                }
                std::fs::write(out.join("learning_curve.csv"), csv)
                    .context("writing learning_curve.csv")?;
            }
            println!(
                "[{}] trial {:4}  return {:+.5}  sigma {:.2} deg",
                env.member, learner.trial, ret, d.sigma
            );
            if let Some(w) = section_log.as_mut() {
                w.flush().context("writing sections.csv")?;
            }
            if let Some(p) = &ckpt {
                learner.save(p)?;
            }
            if args.trials > 0 && learner.trial >= args.trials {
                break;
            }
        }
        hb.beat(member_state::RUNNING, learner.trial, false)?;
    }
    if let Some(mut w) = section_log {
        w.flush().context("writing sections.csv")?;
    }
    // After the run, off every loop's path: how predictable the next target was from the
    // exploration data, and from what (docs/LEARNING.md). The ports go first, so the servo
    // sees no policy publisher and does not wait for answers during the fits.
    drop((sections, policy, stats, control));
    if let (Some(out), Some(_)) = (&env.out, &learner.projection) {
        match learner.predictability() {
            Ok(p) => {
                println!(
                    "[{}] CV R² of the next target from u: {:.2}; u + feature: {:.2}; u + psi_roll: {:.2}; u + state: {:.2}",
                    env.member, p.u, p.u_feature, p.u_psi_roll, p.u_state
                );
                let txt = serde_json::to_string_pretty(&p).context("predictability")?;
                std::fs::write(out.join("predictability.json"), txt)
                    .context("writing predictability.json")?;
            }
            Err(e) => eprintln!("[{}] predictability not computed: {e}", env.member),
        }
    }
    Ok(())
}
