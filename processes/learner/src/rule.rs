//! [`RuleNode`]: a fixed rule in the learner's place, `u = u0 + gain · ψ_roll` (degrees).
//!
//! It stands where the learner stands in the group (the same ports and handshakes): it
//! answers each section with the rule's amplitude, clipped to the task's action range, ends a
//! trial at a fall or after the learner's `sections_per_trial` sections, asks the sim for a
//! reset seeded as the learner's ([`reset_seed`]) and is done after `trials` trials. `0,0` is
//! the nominal policy. It is the twin of the Python package's `cb.rule` (`python/cb/rule.py`),
//! which implements the same rule over the same shared memory: the two give the same
//! `sections.csv` byte for byte (`tests/python.rs`).
//!
//! Files (with a run folder): `sections.csv` ([`SECTIONS_HEADER`]'s columns, phase `rule`,
//! value 0, no feature), `learning_curve.csv` (`trial,return`, the return to 8 decimals) and
//! `rule.json` (the trials and resets done), written at each trial's end. A node started where
//! `rule.json` exists (a restarted member) goes on from it: it asks again for the reset that
//! started the interrupted trial, as the learner does.

use crate::learner::section_reward;
use crate::node::{append_sections, learner_ports, policy_command, reset_seed};
use crate::{FeatureKind, LearnTask, LearnerConfig};
use cb_runtime::node::{Activity, Bus, Node, NodeError, Ports, StepContext};
use cb_shm_types::{
    section_end, sensor_flags, sim_command, LearnerStats, SectionSample, SimControl,
};
use std::path::PathBuf;

/// The rule and its run.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    /// Task (which amplitude, which reward).
    pub task: LearnTask,
    /// Amplitude at ψ_roll = 0, degrees.
    pub u0_deg: f64,
    /// Degrees of amplitude per degree of ψ_roll.
    pub gain: f64,
    /// Trials before it is done (0: never).
    pub trials: u64,
    /// The group seed (resets derive their seeds from it).
    pub group_seed: u64,
    /// Reset perturbation, rad.
    pub perturbation: f64,
    /// Run folder, if any.
    pub out: Option<PathBuf>,
    /// Go on from `rule.json` in the run folder where it exists (a restarted member).
    pub resume: bool,
}

/// The rule as a node (see the module docs).
#[derive(Debug, Clone)]
pub struct RuleNode {
    rule: Rule,
    /// The learner's settings of the task: the action range, ψ_d, the trial length.
    cfg: LearnerConfig,
    trial: u64,
    resets: u64,
    section_in_trial: usize,
    trial_return: f64,
    returns: Vec<f64>,
    stale_reset: Option<u32>,
    resume_pending: bool,
    rows: String,
    fresh_file: bool,
}

impl RuleNode {
    /// A node for `rule`; resumed from `rule.json` of its run folder with `rule.resume`.
    pub fn new(rule: Rule) -> Self {
        let cfg = LearnerConfig::new(rule.task, FeatureKind::Kdr, rule.group_seed);
        let saved = rule
            .out
            .as_ref()
            .filter(|_| rule.resume)
            .and_then(|o| std::fs::read_to_string(o.join("rule.json")).ok())
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
        let field = |k: &str| saved.as_ref().and_then(|v| v[k].as_u64());
        let returns = saved
            .as_ref()
            .and_then(|v| v["returns"].as_array().cloned())
            .unwrap_or_default()
            .iter()
            .filter_map(|r| r.as_f64())
            .collect();
        Self {
            trial: field("trial").unwrap_or(0),
            resets: field("resets").unwrap_or(0),
            resume_pending: saved.is_some(),
            fresh_file: saved.is_none(),
            returns,
            rule,
            cfg,
            section_in_trial: 0,
            trial_return: 0.0,
            stale_reset: None,
            rows: String::new(),
        }
    }

    /// Trials done.
    pub fn trials_done(&self) -> u64 {
        self.trial
    }

    /// The rule's amplitude at `s`, degrees, in the task's range.
    pub fn amplitude(&self, s: &SectionSample) -> f64 {
        let [lo, hi] = self.cfg.ac.u_range;
        (self.rule.u0_deg + self.rule.gain * s.psi_roll.to_degrees()).clamp(lo, hi)
    }

    fn ask_reset(&mut self, bus: &mut dyn Bus, s: &SectionSample) -> Result<(), NodeError> {
        let mut c = SimControl::default();
        c.command = sim_command::RESET;
        c.seed = reset_seed(self.rule.group_seed, self.resets.max(1));
        c.perturbation = self.rule.perturbation;
        bus.publish(c, s.header.tick)?;
        self.stale_reset = Some(s.reset_count);
        Ok(())
    }

    fn write_files(&mut self) -> Result<(), NodeError> {
        let Some(dir) = &self.rule.out else {
            self.rows.clear();
            return Ok(());
        };
        let io = |what: &str, e: std::io::Error| NodeError::Node(format!("writing {what}: {e}"));
        append_sections(dir, &mut self.fresh_file, &mut self.rows, None)?;
        let mut csv = String::from("trial,return\n");
        for (k, r) in self.returns.iter().enumerate() {
            csv.push_str(&format!("{},{r:.8}\n", k + 1));
        }
        std::fs::write(dir.join("learning_curve.csv"), csv)
            .map_err(|e| io("learning_curve.csv", e))?;
        let state = serde_json::json!({
            "trial": self.trial,
            "resets": self.resets,
            "returns": self.returns,
        });
        let tmp = dir.join("rule.json.tmp");
        std::fs::write(&tmp, state.to_string()).map_err(|e| io("rule.json", e))?;
        std::fs::rename(&tmp, dir.join("rule.json")).map_err(|e| io("rule.json", e))
    }

    fn row(&mut self, s: &SectionSample, u_deg: f64, reward: f64) {
        use std::fmt::Write;
        let _ = writeln!(
            self.rows,
            "{},rule,{},{},{:.6},{:.6},{:.6},{:.6},{:.8},{:.8},NaN,NaN,NaN,{}",
            self.trial,
            s.section_index,
            s.header.tick,
            s.time_s,
            s.psi_roll.to_degrees(),
            s.psi_pitch_rate,
            u_deg,
            reward,
            0.0,
            s.fallen
        );
    }
}

impl Node for RuleNode {
    fn ports(&self) -> Ports {
        learner_ports()
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        let Some(mut s) = bus.receive::<SectionSample>()? else {
            return Ok(Activity::Idle);
        };
        // A section of the trial it ended is skipped until the reset shows, unless the robot
        // refused the reset (a bridge without `--allow-reset`): then the next trial starts
        // from where the robot stands, as the learner's does.
        if self.stale_reset.is_some_and(|r| s.reset_count <= r)
            && s.flags & sensor_flags::RESET_REFUSED == 0
        {
            return Ok(Activity::Active);
        }
        self.stale_reset = None;
        if self.resume_pending {
            if self.rule.trials > 0 && self.trial >= self.rule.trials {
                return Ok(Activity::Done);
            }
            // Restarted: the trial it did not see end starts again from its reset.
            self.resume_pending = false;
            while let Some(newer) = bus.receive::<SectionSample>()? {
                s = newer;
            }
            self.ask_reset(bus, &s)?;
            let mut cmd = policy_command(self.rule.task, self.rule.u0_deg, s.section_index);
            cmd.request_reset = 1;
            bus.publish(cmd, s.header.tick)?;
            return Ok(Activity::Active);
        }
        let reward = section_reward(self.rule.task, self.cfg.psi_d_deg, &s);
        self.section_in_trial += 1;
        let fallen = s.fallen != section_end::NONE;
        if self.section_in_trial > 1 || fallen {
            self.trial_return += reward;
        }
        let end = fallen || self.section_in_trial >= self.cfg.sections_per_trial;
        let u = if end {
            self.rule.u0_deg
        } else {
            self.amplitude(&s)
        };
        self.row(&s, u, reward);
        if end {
            self.resets += 1;
            self.ask_reset(bus, &s)?;
        }
        let mut cmd = policy_command(self.rule.task, u, s.section_index);
        cmd.request_reset = u32::from(end);
        bus.publish(cmd, s.header.tick)?;
        if end {
            self.returns.push(self.trial_return);
            self.trial += 1;
            self.section_in_trial = 0;
            self.trial_return = 0.0;
        }
        // After the trial's end, as the learner's statistics: the trials done so far.
        let mut st = LearnerStats::default();
        st.trial = self.trial;
        st.section_in_trial = self.section_in_trial as u64;
        st.reward = reward;
        st.trial_return = self.trial_return;
        st.phase = 1;
        bus.publish(st, s.header.tick)?;
        if end {
            self.write_files()?;
            if self.rule.trials > 0 && self.trial >= self.rule.trials {
                return Ok(Activity::Done);
            }
        }
        Ok(Activity::Active)
    }

    fn progress(&self) -> u64 {
        self.trial
    }

    fn finish(&mut self) -> Result<Option<String>, NodeError> {
        self.write_files()?;
        Ok(Some(format!(
            "rule u = {} + {}·psi_roll (deg): {} trials",
            self.rule.u0_deg, self.rule.gain, self.trial
        )))
    }

    fn fork(&self) -> Option<Box<dyn Node>> {
        Some(Box::new(self.clone()))
    }

    cb_runtime::node_downcast!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_runtime::inprocess::ReplayBus;
    use cb_runtime::Mode;
    use cb_shm_types::PolicyCommand;

    fn section(i: u64, psi_roll_deg: f64, fallen: u32) -> SectionSample {
        let mut s = SectionSample::default();
        s.header.tick = 1000 + i;
        s.section_index = i;
        s.psi_roll = psi_roll_deg.to_radians();
        s.fallen = fallen;
        s
    }

    fn rule(trials: u64) -> RuleNode {
        RuleNode::new(Rule {
            task: LearnTask::Stepping,
            u0_deg: 0.5,
            gain: 2.0,
            trials,
            group_seed: 7,
            perturbation: 0.01,
            out: None,
            resume: false,
        })
    }

    fn answer(
        n: &mut RuleNode,
        bus: &mut ReplayBus,
        s: SectionSample,
    ) -> (PolicyCommand, Option<SimControl>) {
        let cx = StepContext {
            mode: Mode::Lockstep,
            idle_ns: 0,
            skipped: 0,
        };
        bus.feed(s);
        assert_eq!(n.step(&cx, bus).unwrap(), Activity::Active);
        let out = bus.take();
        let p = out
            .iter()
            .find_map(|(_, v)| v.downcast_ref::<PolicyCommand>().copied());
        let r = out
            .iter()
            .find_map(|(_, v)| v.downcast_ref::<SimControl>().copied());
        (p.expect("a policy command"), r)
    }

    #[test]
    fn it_answers_with_the_rule_clipped_and_resets_at_a_fall() {
        let mut n = rule(2);
        let mut bus = ReplayBus::for_node(&n, 1);
        bus.collect::<PolicyCommand>();
        bus.collect::<SimControl>();
        let (p, r) = answer(&mut n, &mut bus, section(0, 1.0, 0));
        assert!((p.a_step.to_degrees() - 2.5).abs() < 1e-12);
        assert_eq!(p.header.tick, 1000);
        assert!(r.is_none());
        // 2° of roll asks 4.5°, past the 3° top of the range.
        let (p, _) = answer(&mut n, &mut bus, section(1, 2.0, 0));
        assert!((p.a_step.to_degrees() - 3.0).abs() < 1e-12);
        // A fall ends the trial: a reset seeded from the group seed, the amplitude back at u0.
        let (p, r) = answer(&mut n, &mut bus, section(2, 5.0, section_end::FALLEN));
        let r = r.expect("a reset");
        assert_eq!(p.request_reset, 1);
        assert!((p.a_step.to_degrees() - 0.5).abs() < 1e-12);
        assert_eq!(r.seed, reset_seed(7, 1));
        assert_eq!(n.trials_done(), 1);
        // The return: section 2's roll reward (ψ_roll = ψ_d: 0) and the fall's −1.
        assert!((n.returns[0] + 1.0).abs() < 1e-12, "{:?}", n.returns);
        // Sections of the trial it ended are skipped until the reset shows.
        let cx = StepContext {
            mode: Mode::Lockstep,
            idle_ns: 0,
            skipped: 0,
        };
        bus.feed(section(3, 0.0, 0));
        n.step(&cx, &mut bus).unwrap();
        assert!(bus.take().is_empty());
    }
}
