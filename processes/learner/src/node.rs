//! [`LearnerNode`]: the learner as a node of the group.
//!
//! It answers each section sample with a policy command and its statistics; at a trial's end
//! (exploration trials included) it also asks the sim for a reset, seeded from the group seed
//! and the reset's number ([`reset_seed`]), writes its files and checkpoints atomically.
//! Sections of a trial it asked to end that are still in flight are skipped. After `trials`
//! learning trials it is done.
//!
//! **Resuming.** A node started where a checkpoint exists (a restarted member) continues from
//! it: its first act is to ask again for the reset that started the interrupted trial, with
//! that reset's seed, and the trial runs again from there. The checkpoint holds everything the
//! trial depends on (exploration data, features, actor-critic, the random draws so far, the
//! reset count), so in lockstep the resumed run learns exactly as an uninterrupted one; the
//! interrupted trial's rows never reach `sections.csv` (rows are written at trial ends), so
//! every trial is in the files once.
//!
//! Its run files (with a run folder): `sections.csv` (one row per section answered),
//! `learning_curve.csv` (one row per learning trial), `learner.ckpt.json` and, at the end,
//! `predictability.json`.

use crate::learner::{Decision, Predictability};
use crate::{FeatureKind, LearnTask, Learner};
use cb_locomotion::seed::{self, Stream};
use cb_runtime::node::{Activity, Bus, Node, NodeError, Ports, StepContext};
use cb_shm_types::{
    section_end, sensor_flags, sim_command, LearnerStats, PolicyCommand, SectionSample, SimControl,
    MAX_FEATURE_DIM, STATE_DIM,
};
use std::path::{Path, PathBuf};

pub use crate::args::{LearnerArgs, LearnerArgsError};

/// Columns of `sections.csv`: one row per section the learner answered. `trial` counts from 0
/// (the exploration phase holds trial 0's row numbers too), `psi_roll_deg` is ψ_roll at the
/// section, `u_deg` the amplitude chosen for the next step, `feature*` the learner's input
/// (NaN while exploring or beyond the feature dimension), `fallen` how the trial stands
/// (`cb_shm_types::section_end`). A learner with the torso gain as an action adds
/// [`TORSO_GAIN_COLUMN`].
pub const SECTIONS_HEADER: &str = "trial,phase,section_index,tick,time_s,psi_roll_deg,psi_pitch_rate,u_deg,reward,value,feature0,feature1,feature2,fallen";

/// The last column of `sections.csv` where the torso gain is an action
/// (`LearnerConfig::torso_gain`): the gain chosen for the next step, log₂ of the factor.
pub const TORSO_GAIN_COLUMN: &str = "torso_gain_log2";

/// Standard deviation of the joint offsets of each reset, rad (chosen here: small against
/// the gait's 5° amplitudes, large enough that no two trials start alike).
pub const RESET_PERTURBATION: f64 = 0.01;

/// Queue length of the section input, samples (chosen here).
pub const SECTION_DEPTH: usize = 256;

/// The seed of the sim's `n`-th reset (n from 1) in the group seeded `group`: what the learner
/// sends with each reset it asks for.
pub fn reset_seed(group: u64, n: u64) -> u32 {
    seed::derive_u32(group, Stream::SimReset, n)
}

/// The policy command that sets `task`'s amplitude to `u_deg` (degrees) from the section
/// `section` on.
pub fn policy_command(task: LearnTask, u_deg: f64, section: u64) -> PolicyCommand {
    let mut c = PolicyCommand::default();
    c.section_index = section;
    match task {
        LearnTask::Stepping => c.a_step = u_deg.to_radians(),
        LearnTask::Walking => c.a_walk = u_deg.to_radians(),
    }
    c
}

/// The ports of a node in the learner's place (the learner, the rule, an environment's
/// agent): section samples in; policy commands, learner statistics and resets out.
pub fn learner_ports() -> Ports {
    Ports::new()
        .input::<SectionSample>(SECTION_DEPTH)
        .output::<PolicyCommand>()
        .output::<LearnerStats>()
        .output::<SimControl>()
}

/// Appends `rows` to `dir/sections.csv` (the folder made if need be), starting the file anew
/// with its header ([`SECTIONS_HEADER`], and `extra` columns after it) while `fresh`; clears
/// `rows` and `fresh`.
pub(crate) fn append_sections(
    dir: &Path,
    fresh: &mut bool,
    rows: &mut String,
    extra: Option<&str>,
) -> Result<(), NodeError> {
    use std::io::Write;
    let io = |what: &str, e: std::io::Error| NodeError::Node(format!("writing {what}: {e}"));
    std::fs::create_dir_all(dir).map_err(|e| io("the run folder", e))?;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(!*fresh)
        .write(true)
        .truncate(*fresh)
        .open(dir.join("sections.csv"))
        .map_err(|e| io("sections.csv", e))?;
    if *fresh {
        match extra {
            Some(x) => writeln!(f, "{SECTIONS_HEADER},{x}"),
            None => writeln!(f, "{SECTIONS_HEADER}"),
        }
        .map_err(|e| io("sections.csv", e))?;
        *fresh = false;
    }
    f.write_all(rows.as_bytes())
        .map_err(|e| io("sections.csv", e))?;
    rows.clear();
    Ok(())
}

/// What a learner node is told beyond its [`LearnerConfig`].
#[derive(Debug, Clone)]
pub struct LearnerRun {
    /// The group seed (resets derive their seeds from it).
    pub group_seed: u64,
    /// Learning trials before it is done (0: never).
    pub trials: u64,
    /// Reset perturbation, rad.
    pub perturbation: f64,
    /// Run folder for its files (see the module docs), if any.
    pub out: Option<PathBuf>,
    /// Checkpoint file, if any.
    pub checkpoint: Option<PathBuf>,
    /// Resume from the checkpoint where one exists (else start fresh and overwrite it).
    pub resume: bool,
    /// Print a line per trial (and the exploration's progress) on stdout.
    pub verbose: bool,
}

/// The learner as a node (see the module docs).
#[derive(Debug, Clone)]
pub struct LearnerNode {
    learner: Learner,
    run: LearnerRun,
    /// After a reset request: the reset count of the trial it ended (its late sections are
    /// skipped).
    stale_reset: Option<u32>,
    /// `sections.csv` rows not yet written (written at each trial's end and at the finish).
    pending_rows: String,
    /// `sections.csv` must be started anew (with its header) at the next write.
    fresh_file: bool,
    /// Mean commanded amplitude of each finished learning trial, degrees.
    mean_u: Vec<f64>,
    /// σ at the end of each finished learning trial, degrees.
    sigma: Vec<f64>,
    /// Whether each finished learning trial ended in a fall.
    fell: Vec<bool>,
    u_sum: f64,
    u_n: usize,
    resumed_at: Option<u64>,
    /// Resumed from a checkpoint and the interrupted trial not yet restarted.
    resume_pending: bool,
    notice: Option<String>,
    predictability: Option<Predictability>,
    stalls: u64,
    /// Resets the robot refused ([`sensor_flags::RESET_REFUSED`] on a section after asking):
    /// the trial went on from where the robot stood.
    refused_resets: u64,
}

impl LearnerNode {
    /// A node around `learner`; with `run.resume`, resumed from the checkpoint of `run` where
    /// one exists. Built by [`crate::member::node`].
    pub(crate) fn new(learner: Learner, run: LearnerRun) -> Result<Self, LearnerArgsError> {
        let (learner, resumed_at) = match &run.checkpoint {
            Some(p) if run.resume && p.is_file() => {
                let l = Learner::load(p).map_err(LearnerArgsError::Checkpoint)?;
                let t = l.trial;
                (l, Some(t))
            }
            _ => (learner, None),
        };
        let resumed = resumed_at.is_some()
            && run
                .out
                .as_ref()
                .is_some_and(|o| o.join("sections.csv").is_file());
        let notice = resumed_at.map(|t| {
            format!(
                "resumed from {} after learning trial {t} ({}/{} exploration samples, {} resets); the interrupted trial starts again",
                run.checkpoint.as_deref().unwrap_or(Path::new("?")).display(),
                learner.explored.len(),
                learner.cfg.n_explore,
                learner.resets
            )
        });
        Ok(Self {
            learner,
            run,
            stale_reset: None,
            pending_rows: String::new(),
            fresh_file: !resumed,
            mean_u: Vec::new(),
            sigma: Vec::new(),
            fell: Vec::new(),
            u_sum: 0.0,
            u_n: 0,
            resume_pending: resumed_at.is_some(),
            resumed_at,
            notice,
            predictability: None,
            stalls: 0,
            refused_resets: 0,
        })
    }

    /// Whether it prints a line per trial on stdout.
    pub fn set_verbose(&mut self, verbose: bool) {
        self.run.verbose = verbose;
    }

    /// The learner.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The trial it resumed at from a checkpoint, if it did.
    pub fn resumed_at(&self) -> Option<u64> {
        self.resumed_at
    }

    /// Mean commanded amplitude of each finished learning trial, degrees.
    pub fn mean_u(&self) -> &[f64] {
        &self.mean_u
    }

    /// σ at the end of each finished learning trial, degrees.
    pub fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    /// Whether each learning trial of this run ended in a fall, in order (not restored by a
    /// resume, as [`mean_u`](Self::mean_u)).
    pub fn falls(&self) -> &[bool] {
        &self.fell
    }

    /// Makes this node's learner the constant baseline ([`Learner::hold_constant`]) at its
    /// learning start.
    pub fn hold_constant(&mut self, u_deg: f64) {
        self.learner.hold_constant(u_deg);
    }

    /// Trials ended because the gait stalled ([`section_end::STALLED`]).
    pub fn stalls(&self) -> u64 {
        self.stalls
    }

    /// Resets the robot refused ([`sensor_flags::RESET_REFUSED`]); each trial after one
    /// started from where the robot stood.
    pub fn refused_resets(&self) -> u64 {
        self.refused_resets
    }

    /// The predictability computed at the finish (with a fitted projection).
    pub fn predictability(&self) -> Option<Predictability> {
        self.predictability
    }

    /// Puts the learner on another kind of feature at its learning start
    /// ([`Learner::switch_features`]), its files (and its checkpoint, if it keeps one) in
    /// `out` from here on.
    pub fn switch_features(
        &mut self,
        features: FeatureKind,
        out: Option<PathBuf>,
    ) -> Result<(), NodeError> {
        self.learner
            .switch_features(features)
            .map_err(NodeError::other)?;
        if self.run.checkpoint.is_some() {
            self.run.checkpoint = out.as_ref().map(|o| o.join("learner.ckpt.json"));
        }
        self.run.out = out;
        Ok(())
    }

    /// Asks the sim for reset number `learner.resets` (its seed from the group seed and that
    /// number) and skips the sections of `s`'s trial from here on.
    fn ask_reset(&mut self, bus: &mut dyn Bus, s: &SectionSample) -> Result<(), NodeError> {
        let mut c = SimControl::default();
        c.command = sim_command::RESET;
        c.seed = reset_seed(self.run.group_seed, self.learner.resets.max(1));
        c.perturbation = self.run.perturbation;
        bus.publish(c, s.header.tick)?;
        self.stale_reset = Some(s.reset_count);
        Ok(())
    }

    fn row(&mut self, s: &SectionSample, d: &Decision) {
        use std::fmt::Write;
        let f = |k: usize| d.feature.get(k).copied().unwrap_or(f64::NAN);
        let _ = write!(
            self.pending_rows,
            "{},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.8},{:.8},{:.8},{:.8},{:.8},{}",
            self.learner.trial,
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
        );
        if self.learner.cfg.torso_gain.is_some() {
            let _ = write!(self.pending_rows, ",{:.6}", d.torso_gain_log2);
        }
        self.pending_rows.push('\n');
    }

    /// Writes the pending `sections.csv` rows and the learning curve.
    fn write_files(&mut self) -> Result<(), NodeError> {
        let Some(dir) = &self.run.out else {
            self.pending_rows.clear();
            return Ok(());
        };
        let io = |what: &str, e: std::io::Error| NodeError::Node(format!("writing {what}: {e}"));
        let extra = self
            .learner
            .cfg
            .torso_gain
            .is_some()
            .then_some(TORSO_GAIN_COLUMN);
        append_sections(dir, &mut self.fresh_file, &mut self.pending_rows, extra)?;
        let mut csv = String::from("trial,return\n");
        for (k, r) in self.learner.returns.iter().enumerate() {
            csv.push_str(&format!("{},{r}\n", k + 1));
        }
        std::fs::write(dir.join("learning_curve.csv"), csv).map_err(|e| io("learning_curve.csv", e))
    }

    fn stats(&self, d: &Decision) -> LearnerStats {
        let l = &self.learner;
        let mut st = LearnerStats::default();
        st.trial = l.trial;
        st.section_in_trial = l.section_in_trial as u64;
        st.reward = d.reward;
        st.trial_return = l.trial_return;
        st.td_error = d.td_error;
        st.value = d.value;
        for (k, f) in d.feature.iter().take(MAX_FEATURE_DIM).enumerate() {
            st.feature[k] = *f;
        }
        st.sigma = d.sigma.to_radians();
        st.feature_dim = l.cfg.dim() as u32;
        st.phase = u32::from(!d.exploring);
        if let Some(p) = &l.projection {
            let n = (p.dim * STATE_DIM).min(st.projection.len());
            st.projection[..n].copy_from_slice(&p.b[..n]);
        }
        st
    }
}

impl Node for LearnerNode {
    fn ports(&self) -> Ports {
        learner_ports()
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        let Some(s) = bus.receive::<SectionSample>()? else {
            return Ok(Activity::Idle);
        };
        // Reset counts only grow: a section of the trial it ended, or of an earlier one (a
        // restarted learner gets the topic's history first), is skipped.
        if self.stale_reset.is_some_and(|r| s.reset_count <= r) {
            if s.flags & sensor_flags::RESET_REFUSED == 0 {
                return Ok(Activity::Active);
            }
            // The robot does not take resets (a bridge without `--allow-reset`): waiting
            // would wait for ever, so the next trial starts from where the robot stands.
            self.refused_resets += 1;
            self.notice = Some(format!(
                "the robot refused reset {} (RESET_REFUSED): trial {} goes on from where the robot stands",
                self.learner.resets,
                self.learner.trial + 1
            ));
        }
        self.stale_reset = None;
        if self.resume_pending {
            if self.run.trials > 0 && self.learner.trial >= self.run.trials {
                return Ok(Activity::Done);
            }
            // The robot is somewhere in the trial the checkpoint did not see end: start it
            // again from its reset (the same seed as when it was first asked for).
            self.resume_pending = false;
            // The newest section there is: the topic's history hands a new subscriber the
            // last few, oldest first.
            let mut s = s;
            while let Some(newer) = bus.receive::<SectionSample>()? {
                s = newer;
            }
            let tick = s.header.tick;
            self.ask_reset(bus, &s)?;
            let mut cmd = policy_command(
                self.learner.cfg.task,
                self.learner.reset_u_deg,
                s.section_index,
            );
            cmd.request_reset = 1;
            bus.publish(cmd, tick)?;
            return Ok(Activity::Active);
        }
        self.stalls += u64::from(s.fallen == section_end::STALLED);
        let l = &self.learner;
        if self.run.verbose
            && l.explored.len().is_multiple_of(50)
            && l.ac.is_none()
            && s.section_index == 0
        {
            println!(
                "[learner] exploring: {}/{} samples",
                l.explored.len(),
                l.cfg.n_explore
            );
        }
        let d = self.learner.on_section(&s).map_err(NodeError::other)?;
        self.row(&s, &d);
        let tick = s.header.tick;
        if d.reset {
            // The reset count after this one: the sim counts its resets from 1.
            self.learner.resets += 1;
            self.learner.reset_u_deg = d.u_deg;
            // Before the policy command: the servo's answer (and so the sim's next step)
            // waits for the policy command, by which time the reset is there.
            self.ask_reset(bus, &s)?;
        }
        let mut cmd = policy_command(self.learner.cfg.task, d.u_deg, s.section_index);
        cmd.torso_gain_log2 = d.torso_gain_log2;
        cmd.request_reset = u32::from(d.reset);
        bus.publish(cmd, tick)?;
        bus.publish(self.stats(&d), tick)?;
        if !d.exploring && !d.reset {
            self.u_sum += d.u_deg;
            self.u_n += 1;
        }
        if let Some(ret) = d.trial_return {
            self.fell.push(s.fallen == section_end::FALLEN);
            self.mean_u.push(self.u_sum / self.u_n.max(1) as f64);
            self.sigma.push(d.sigma);
            (self.u_sum, self.u_n) = (0.0, 0);
            if self.run.verbose {
                let amplitude = match self.learner.cfg.task {
                    LearnTask::Stepping => "A_step",
                    LearnTask::Walking => "A_walk",
                };
                println!(
                    "[learner] trial {:4}  return {:+.5}  {}  sigma {:.2} deg  mean {amplitude} {:.2} deg",
                    self.learner.trial,
                    ret,
                    if s.fallen == section_end::FALLEN {
                        "fell   "
                    } else if s.fallen == section_end::STALLED {
                        "stalled"
                    } else {
                        "stood  "
                    },
                    d.sigma,
                    self.mean_u.last().copied().unwrap_or(f64::NAN)
                );
            }
        }
        if d.reset {
            // Every trial's end, exploration included: the files, then the checkpoint, so a
            // checkpoint never runs ahead of the rows on disk.
            self.write_files()?;
            if let Some(p) = &self.run.checkpoint {
                self.learner.save(p).map_err(NodeError::other)?;
            }
            if d.trial_return.is_some()
                && self.run.trials > 0
                && self.learner.trial >= self.run.trials
            {
                return Ok(Activity::Done);
            }
        }
        Ok(Activity::Active)
    }

    fn progress(&self) -> u64 {
        self.learner.trial
    }

    fn take_notice(&mut self) -> Option<String> {
        self.notice.take()
    }

    fn counters(&self, _bus: &dyn Bus) -> Vec<(&'static str, u64)> {
        vec![
            ("stalled_trials", self.stalls),
            ("refused_resets", self.refused_resets),
        ]
    }

    fn finish(&mut self) -> Result<Option<String>, NodeError> {
        self.write_files()?;
        // After the run, off every loop's path: how predictable the next target was from
        // the exploration data, and from what (docs/EXPERIMENTS.md).
        let Some(out) = self.run.out.clone() else {
            return Ok(None);
        };
        let Some(projection) = &self.learner.projection else {
            return Ok(None);
        };
        // Fig. 4's data, as `cb experiment` plots it: the exploration samples KDR was fitted
        // on, their 1-D feature against ψ_roll (deg). Walking's 3-D feature has no such plot.
        let rows: Vec<(f64, f64)> = self
            .learner
            .explored
            .iter()
            .filter_map(|t| match projection.feature(&t.xf)[..] {
                [f] => Some((f, t.psi_roll.to_degrees())),
                _ => None,
            })
            .collect();
        if !rows.is_empty() {
            let mut c = String::from("feature,psi_roll_deg\n");
            for (f, p) in &rows {
                c.push_str(&format!("{f},{p}\n"));
            }
            std::fs::write(out.join("feature_vs_roll.csv"), c)
                .map_err(|e| NodeError::Node(format!("writing feature_vs_roll.csv: {e}")))?;
        }
        match self.learner.predictability() {
            Ok(p) => {
                self.predictability = Some(p);
                let txt = serde_json::to_string_pretty(&p).map_err(NodeError::other)?;
                std::fs::write(out.join("predictability.json"), txt)
                    .map_err(|e| NodeError::Node(format!("writing predictability.json: {e}")))?;
                Ok(Some(format!(
                    "CV R² of the next target from u: {:.2}; u + feature: {:.2}; u + psi_roll: {:.2}; u + state: {:.2}",
                    p.u, p.u_feature, p.u_psi_roll, p.u_state
                )))
            }
            Err(e) => Ok(Some(format!("predictability not computed: {e}"))),
        }
    }

    fn fork(&self) -> Option<Box<dyn Node>> {
        Some(Box::new(self.clone()))
    }

    cb_runtime::node_downcast!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LearnerConfig;
    use cb_runtime::inprocess::ReplayBus;
    use cb_runtime::Mode;

    const CX: StepContext = StepContext {
        mode: Mode::Lockstep,
        idle_ns: 0,
        skipped: 0,
    };

    fn node(group_seed: u64) -> LearnerNode {
        let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 1);
        cfg.n_explore = 50;
        let run = LearnerRun {
            group_seed,
            trials: 0,
            perturbation: RESET_PERTURBATION,
            out: None,
            checkpoint: None,
            resume: false,
            verbose: false,
        };
        LearnerNode::new(Learner::new(cfg), run).unwrap()
    }

    fn fall(reset_count: u32, tick: u64) -> SectionSample {
        let mut s = SectionSample::default();
        s.header.tick = tick;
        s.fallen = section_end::FALLEN;
        s.reset_count = reset_count;
        s
    }

    /// Feeds `sections` and returns the reset requests.
    fn resets(n: &mut LearnerNode, sections: &[SectionSample]) -> Vec<SimControl> {
        let mut bus = ReplayBus::for_node(n, 1);
        bus.collect::<SimControl>();
        bus.collect::<PolicyCommand>();
        let mut out = Vec::new();
        for s in sections {
            bus.feed(*s);
            n.step(&CX, &mut bus).unwrap();
            out.extend(
                bus.take()
                    .into_iter()
                    .filter_map(|(_, v)| v.downcast_ref::<SimControl>().copied()),
            );
        }
        out
    }

    #[test]
    fn a_refused_reset_starts_the_next_trial_where_the_robot_stands_and_is_counted() {
        // Trial 0 ends in a fall; the robot refuses the reset, so its count stays 0 and its
        // states carry RESET_REFUSED: the learner does not wait for ever.
        let mut going_on = SectionSample::default();
        going_on.header.tick = 11;
        going_on.flags = sensor_flags::RESET_REFUSED;
        let mut falls_again = fall(0, 12);
        falls_again.flags = sensor_flags::RESET_REFUSED;
        let mut n = node(7);
        let got = resets(&mut n, &[fall(0, 10), going_on, falls_again]);
        assert_eq!(n.refused_resets(), 1);
        // Two trials ended (the second at the fall after the refused reset), so two resets
        // were asked for, with the seeds of resets 1 and 2.
        assert_eq!(got.len(), 2, "{got:?}");
        assert_eq!(got[1].seed, reset_seed(7, 2));
        assert!(n.take_notice().unwrap().contains("refused reset"));
        // Without the flag the late section of the old trial is skipped, as before.
        let mut m = node(7);
        assert_eq!(resets(&mut m, &[fall(0, 10), fall(0, 11)]).len(), 1);
        assert_eq!(m.refused_resets(), 0);
    }

    #[test]
    fn each_reset_is_seeded_from_the_group_seed_and_its_number_and_late_sections_are_skipped() {
        let secs = [fall(0, 10), fall(0, 11), fall(1, 20), fall(2, 30)];
        let got = resets(&mut node(7), &secs);
        // The second section of trial 0 came after its reset was asked for: skipped.
        assert_eq!(got.len(), 3, "{got:?}");
        for (c, n) in got.iter().zip(1u64..) {
            assert_eq!(c.command, sim_command::RESET);
            assert_eq!(c.seed, reset_seed(7, n), "reset {n}");
            assert_eq!(c.perturbation, RESET_PERTURBATION);
        }
        assert_ne!(got[0].seed, got[1].seed);
        let other = resets(&mut node(8), &secs);
        assert!(got.iter().zip(&other).all(|(a, b)| a.seed != b.seed));
    }

    #[test]
    fn a_stalled_gait_ends_the_trial_like_a_fall_and_is_counted() {
        let mut n = node(1);
        let mut s = fall(0, 5);
        s.fallen = section_end::STALLED;
        let got = resets(&mut n, &[s]);
        assert_eq!(got.len(), 1);
        assert_eq!(n.stalls(), 1);
    }

    /// A node (group seed 3) that checkpoints to `ckpt`, resuming from it with `resume`.
    fn checkpointed(ckpt: &Path, resume: bool) -> LearnerNode {
        let mut n = node(3);
        n.run.checkpoint = Some(ckpt.to_path_buf());
        n.run.resume = resume;
        if resume {
            n = LearnerNode::new(n.learner.clone(), n.run.clone()).unwrap();
        }
        n
    }

    /// Feeds all of `sections` at once (as a topic's history arrives), steps until the node is
    /// idle, and returns the reset requests.
    fn resets_of_batch(n: &mut LearnerNode, sections: &[SectionSample]) -> Vec<SimControl> {
        let mut bus = ReplayBus::for_node(n, 1);
        bus.collect::<SimControl>();
        for s in sections {
            bus.feed(*s);
        }
        while n.step(&CX, &mut bus).unwrap() != Activity::Idle {}
        bus.take()
            .into_iter()
            .filter_map(|(_, v)| v.downcast_ref::<SimControl>().copied())
            .collect()
    }

    #[test]
    fn a_resumed_learner_asks_again_for_the_interrupted_trials_reset_and_skips_its_history() {
        let dir = std::env::temp_dir().join(format!("cb-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ckpt = dir.join("learner.ckpt.json");
        let _ = std::fs::remove_file(&ckpt);
        // Two exploration trials end in falls: resets 1 and 2, a checkpoint after each.
        let mut a = checkpointed(&ckpt, false);
        let first = resets_of_batch(&mut a, &[fall(0, 10)]);
        let second = resets_of_batch(&mut a, &[fall(1, 20)]);
        assert_eq!((first.len(), second.len()), (1, 1));
        assert!(
            ckpt.is_file(),
            "no checkpoint at an exploration trial's end"
        );
        // A fresh start ignores the checkpoint.
        assert_eq!(checkpointed(&ckpt, false).resumed_at(), None);
        // Restarted: the history holds the last sections of trials 1 and 2; it asks once for
        // reset 2 again (the start of the trial it did not see end), with reset 2's seed.
        let mut b = checkpointed(&ckpt, true);
        assert_eq!(b.resumed_at(), Some(0));
        assert!(b.take_notice().unwrap().contains("2 resets"));
        let again = resets_of_batch(&mut b, &[fall(1, 20), fall(2, 25)]);
        assert_eq!(again.len(), 1, "{again:?}");
        assert_eq!(again[0].seed, second[0].seed);
        assert_eq!(again[0].seed, reset_seed(3, 2));
        // Late sections of the trial it restarted are skipped; the new trial's count.
        assert!(resets_of_batch(&mut b, &[fall(2, 26)]).is_empty());
        let next = resets_of_batch(&mut b, &[fall(3, 40)]);
        assert_eq!(next.len(), 1);
        assert_eq!(next[0].seed, reset_seed(3, 3));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
