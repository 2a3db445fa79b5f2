//! [`SectionEnv`]: the task as an environment with one step per Poincaré section, for a
//! learner outside the group (the Python package's Gymnasium environments, `cb.gym`).
//!
//! The environment runs the experiment's group (`cb experiment`'s launch file of the task:
//! sim, servo and a learner member) in the in-process runner, its learner replaced by an
//! [`AgentNode`] that holds each section until the caller answers it. So the numbers are the
//! group's: an episode is a trial, from its first section to a fall (terminated) or its 20th
//! section (truncated); the observation is the section's 26-D state x^f; the action is the
//! amplitude (A_step or A_walk, degrees), clipped to the task's range; the reward is the
//! learner's (eqs. 10, 11; −1 at a fall), so an episode's return is the learner's trial
//! return. [`SectionEnv::reset`] with a seed builds the group of that group seed (the first
//! episode starts from the sim's initial state, as a group run's first trial does); each later
//! reset asks the sim for reset n with the learner's seed for it
//! (`cb_learner::node::reset_seed`), answering the last section as the learner answers a
//! trial's end. A rule stepped through it gives the sections of the group run of that rule
//! (`cb-learner --rule`) with the same seed. One difference: a trial already over at its first
//! section (a fall from the reset) is no episode here, and the next reset follows at once.

use crate::experiment::task_launch;
use crate::members::{build_group, GroupRun};
use cb_learner::learner::section_reward;
use cb_learner::node::{learner_ports, policy_command, reset_seed, RESET_PERTURBATION};
use cb_learner::{FeatureKind, LearnTask, LearnerConfig};
use cb_runtime::inprocess::{InProcessGroup, RunEnd};
use cb_runtime::node::{Activity, Bus, Node, NodeError, Ports, StepContext};
use cb_shm_types::{section_end, sim_command, PolicyCommand, SectionSample, SimControl, STATE_DIM};

/// Errors of the environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The group could not be built or failed while it ran.
    #[error("the group: {0}")]
    Group(String),
    /// The group ended or stalled before the next section (robot time ran out).
    #[error("the group ended before the next section ({0})")]
    Ended(String),
    /// `step` before `reset`, or after the episode ended.
    #[error("{0}")]
    Order(&'static str),
    /// A non-finite action.
    #[error("the action {0} is not a finite number")]
    Action(f64),
}

/// The member in the learner's place: it keeps the newest section of the trial for the
/// caller and publishes the caller's answer.
#[derive(Debug, Clone, Default)]
pub struct AgentNode {
    /// The section waiting for an answer.
    pending: Option<SectionSample>,
    /// The answer to publish at the next step: a reset first (if any), then the command.
    answer: Option<(PolicyCommand, Option<SimControl>)>,
    /// After a reset: the reset count of the trial it ended (its late sections are skipped).
    stale_reset: Option<u32>,
}

impl Node for AgentNode {
    fn ports(&self) -> Ports {
        learner_ports()
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        if let Some((cmd, reset)) = self.answer.take() {
            if let Some(r) = reset {
                bus.publish(r, cmd.header.tick)?;
            }
            bus.publish(cmd, cmd.header.tick)?;
            return Ok(Activity::Active);
        }
        if self.pending.is_some() {
            return Ok(Activity::Idle);
        }
        while let Some(s) = bus.receive::<SectionSample>()? {
            if self.stale_reset.is_some_and(|r| s.reset_count <= r) {
                continue;
            }
            self.stale_reset = None;
            self.pending = Some(s);
            return Ok(Activity::Active);
        }
        Ok(Activity::Idle)
    }

    fn fork(&self) -> Option<Box<dyn Node>> {
        Some(Box::new(self.clone()))
    }

    cb_runtime::node_downcast!();
}

/// One step's outcome.
#[derive(Debug, Clone, Copy)]
pub struct StepResult {
    /// The section reached.
    pub section: SectionSample,
    /// Its reward (eqs. 10, 11; −1 at a fall).
    pub reward: f64,
    /// The robot fell or the gait stalled: the episode is over.
    pub terminated: bool,
    /// The trial reached its last section standing.
    pub truncated: bool,
}

/// The task as an environment (see the module docs).
pub struct SectionEnv {
    task: LearnTask,
    cfg: LearnerConfig,
    group: Option<InProcessGroup>,
    seed: u64,
    /// Resets asked for since the group was built.
    resets: u64,
    /// The section the caller is to answer.
    current: Option<SectionSample>,
    section_in_trial: usize,
    done: bool,
}

/// The group's run length, s of robot time: the launch file's (an hour for stepping) would end
/// a long training run; this is ~32 000 years (chosen here).
const ENDLESS_S: f64 = 1e12;

/// Resets in a row whose first section is already a fall before [`SectionEnv::reset`] gives
/// up (chosen here: a robot that falls from every reset is broken, not unlucky).
const MAX_DEAD_STARTS: usize = 10;

/// The member name of the learner in the task's launch file (the agent's place).
const LEARNER: &str = "learner";

impl SectionEnv {
    /// The environment of `task` (no group until the first [`reset`](Self::reset)).
    pub fn new(task: LearnTask) -> Self {
        Self {
            task,
            cfg: LearnerConfig::new(task, FeatureKind::Kdr, 0),
            group: None,
            seed: cb_runtime::seed::DEFAULT_GROUP_SEED,
            resets: 0,
            current: None,
            section_in_trial: 0,
            done: false,
        }
    }

    /// The task.
    pub fn task(&self) -> LearnTask {
        self.task
    }

    /// The action range, degrees.
    pub fn action_range(&self) -> [f64; 2] {
        self.cfg.ac.u_range
    }

    /// Sections per episode at most (the learner's trial length).
    pub fn sections_per_trial(&self) -> usize {
        self.cfg.sections_per_trial
    }

    /// The amplitude the group's learner answers a trial's end with, degrees (`ac.u_init`).
    pub fn reset_amplitude(&self) -> f64 {
        self.cfg.ac.u_init
    }

    /// The group seed of the episodes since the last seeded reset.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    fn build(&mut self, seed: u64) -> Result<(), EnvError> {
        let launch = task_launch(self.task, None).map_err(|e| EnvError::Group(e.to_string()))?;
        let run = GroupRun {
            seed: Some(seed),
            // Episodes go on for as long as the caller steps: no end of robot time.
            duration_s: Some(ENDLESS_S),
            ..GroupRun::default()
        };
        let (mut group, _left_out) =
            build_group(&launch, &run).map_err(|e| EnvError::Group(e.to_string()))?;
        group
            .replace(LEARNER, Box::new(AgentNode::default()))
            .map_err(|e| EnvError::Group(e.to_string()))?;
        self.group = Some(group);
        self.seed = seed;
        self.resets = 0;
        Ok(())
    }

    fn agent(group: &mut InProcessGroup) -> Result<&mut AgentNode, EnvError> {
        group
            .node_mut::<AgentNode>(LEARNER)
            .ok_or(EnvError::Group("the group has no agent".into()))
    }

    /// Runs the group until the agent holds the next section; returns it.
    fn next_section(&mut self) -> Result<SectionSample, EnvError> {
        let group = self
            .group
            .as_mut()
            .ok_or(EnvError::Order("reset() first"))?;
        let end = group
            .run_until(|g| {
                g.node::<AgentNode>(LEARNER)
                    .is_some_and(|a| a.pending.is_some())
            })
            .map_err(|e| EnvError::Group(e.to_string()))?;
        if end != RunEnd::Stopped {
            return Err(EnvError::Ended(format!("{end:?}")));
        }
        let s = Self::agent(group)?
            .pending
            .ok_or(EnvError::Group("no section".into()))?;
        Ok(s)
    }

    /// Answers the current section with amplitude `u_deg`, and a reset if `reset`.
    fn answer(&mut self, u_deg: f64, reset: bool) -> Result<(), EnvError> {
        let s = self.current.ok_or(EnvError::Order("reset() first"))?;
        let mut cmd = policy_command(self.task, u_deg, s.section_index);
        cmd.header.tick = s.header.tick;
        let control = reset.then(|| {
            self.resets += 1;
            let mut c = SimControl::default();
            c.command = sim_command::RESET;
            c.seed = reset_seed(self.seed, self.resets);
            c.perturbation = RESET_PERTURBATION;
            cmd.request_reset = 1;
            c
        });
        let group = self
            .group
            .as_mut()
            .ok_or(EnvError::Order("reset() first"))?;
        let agent = Self::agent(group)?;
        agent.pending = None;
        if reset {
            agent.stale_reset = Some(s.reset_count);
        }
        agent.answer = Some((cmd, control));
        self.current = None;
        Ok(())
    }

    /// Starts an episode: with `seed`, in a new group of that group seed (from the sim's
    /// initial state); without, by a reset of the sim (the next of the group's reset seeds), or
    /// a new group of the default seed when there is none yet. Returns the episode's first
    /// section.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<SectionSample, EnvError> {
        match (seed, self.group.is_some()) {
            (Some(s), _) => self.build(s)?,
            (None, false) => self.build(self.seed)?,
            (None, true) => {
                if self.current.is_none() {
                    // The last step failed midway: start over from the same seed.
                    self.build(self.seed)?;
                } else {
                    self.answer(self.reset_amplitude(), true)?;
                }
            }
        }
        let mut s = self.next_section()?;
        // A trial that is over at its first section (a fall or a stall already) is no
        // episode: the group's learner counts it as a trial of return −1, an environment
        // cannot end an episode in its reset. Skipped, by the next reset.
        let mut skipped = 0;
        while s.fallen != section_end::NONE {
            if skipped == MAX_DEAD_STARTS {
                return Err(EnvError::Ended(format!(
                    "{MAX_DEAD_STARTS} resets in a row ended at their first section"
                )));
            }
            self.current = Some(s);
            self.answer(self.reset_amplitude(), true)?;
            s = self.next_section()?;
            skipped += 1;
        }
        self.current = Some(s);
        self.section_in_trial = 1;
        self.done = false;
        Ok(s)
    }

    /// Answers the current section with `u_deg` (clipped to the action range) and runs to the
    /// next section.
    pub fn step(&mut self, u_deg: f64) -> Result<StepResult, EnvError> {
        if !u_deg.is_finite() {
            return Err(EnvError::Action(u_deg));
        }
        if self.done {
            return Err(EnvError::Order("the episode is over: reset() first"));
        }
        let [lo, hi] = self.action_range();
        self.answer(u_deg.clamp(lo, hi), false)?;
        let s = self.next_section()?;
        self.current = Some(s);
        self.section_in_trial += 1;
        let reward = section_reward(self.task, self.cfg.psi_d_deg, &s);
        let terminated = s.fallen != section_end::NONE;
        let truncated = !terminated && self.section_in_trial >= self.cfg.sections_per_trial;
        self.done = terminated || truncated;
        Ok(StepResult {
            section: s,
            reward,
            terminated,
            truncated,
        })
    }
}

/// The observation of a section: its 26-D state x^f.
pub fn observation(s: &SectionSample) -> [f64; STATE_DIM] {
    s.xf
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(env: &mut SectionEnv, seed: Option<u64>, u: f64) -> Vec<(u64, f64, f64)> {
        let s = env.reset(seed).unwrap();
        let mut rows = vec![(s.header.tick, s.psi_roll, 0.0)];
        loop {
            let r = env.step(u).unwrap();
            rows.push((r.section.header.tick, r.section.psi_roll, r.reward));
            if r.terminated || r.truncated {
                return rows;
            }
        }
    }

    #[test]
    fn an_episode_is_a_trial_and_a_seed_gives_the_same_episodes() {
        let mut a = SectionEnv::new(LearnTask::Stepping);
        let e1 = episode(&mut a, Some(3), -0.3);
        assert_eq!(e1.len(), 20, "a standing trial runs its 20 sections");
        let e2 = episode(&mut a, None, -0.3);
        assert_ne!(e1, e2, "the second episode starts from a perturbed reset");
        // The same seed, the same two episodes.
        let mut b = SectionEnv::new(LearnTask::Stepping);
        assert_eq!(episode(&mut b, Some(3), -0.3), e1);
        assert_eq!(episode(&mut b, None, -0.3), e2);
        // Stepping on past the end is refused; a NaN action too.
        assert!(matches!(b.step(0.0), Err(EnvError::Order(_))));
        b.reset(None).unwrap();
        assert!(matches!(b.step(f64::NAN), Err(EnvError::Action(_))));
    }
}
