"""``python3 -m cb.rule``: a fixed rule in the learner's place, as a member of the group.

It answers each Poincaré section with u = U0 + GAIN · ψ_roll (degrees, clipped to the task's
action range), ends a trial at a fall or after 20 sections, asks the sim for a reset seeded
as the learner's, and is done after ``--trials`` trials: the twin of ``cb-learner --rule
U0,GAIN`` (``cb_learner::rule::RuleNode``), with which it writes the same ``sections.csv``
byte for byte in a lockstep group. It sends the group's heartbeat, so the watchdog, ``cb
status`` and restarts treat it as any member; restarted, it goes on from ``rule.json``.

    [[member]]
    name = "learner"
    command = ["python3", "-m", "cb.rule", "--task", "stepping", "--rule", "0,0.5", "--trials", "3"]
    clock_master = true
"""

import argparse
import json
import math
import os
import sys
import time

from . import member, seed
from .payloads import PAYLOADS

#: Columns of ``sections.csv`` (``cb_learner::node::SECTIONS_HEADER``).
SECTIONS_HEADER = (
    "trial,phase,section_index,tick,time_s,psi_roll_deg,psi_pitch_rate,u_deg,reward,value,"
    "feature0,feature1,feature2,fallen"
)
#: Sections per trial at most (``LearnerConfig::sections_per_trial``).
SECTIONS_PER_TRIAL = 20
#: The action range per task, degrees (``LearnerConfig::new``'s ``ac.u_range``).
U_RANGE = {"stepping": (-3.0, 3.0), "walking": (0.0, 16.0)}
#: ψ_d of eq. 10, degrees.
PSI_D_DEG = 2.0
#: The paper's reward at a fall.
FALL_REWARD = -1.0
#: Reset perturbation, rad (``cb_learner::node::RESET_PERTURBATION``).
RESET_PERTURBATION = 0.01
#: ``sim_command::RESET``.
RESET = 1
#: ``sensor_flags::RESET_REFUSED``: the robot did not take the last reset asked for.
RESET_REFUSED = 1 << 6
#: Lockstep: how long the member naps between polls of its input, s (chosen here: it acts
#: once per section, every few hundred ticks, while the servo holds the section for it).
NAP_S = 0.000_05


def section_reward(task: str, s) -> float:
    """Eqs. 10, 11 (−1 at a fall): ``cb_learner::learner::section_reward``."""
    if s.fallen != 0:
        return FALL_REWARD
    if task == "stepping":
        e = math.radians(PSI_D_DEG) - s.psi_roll
        return -0.1 * (e * e)
    return 0.1 * s.psi_pitch_rate


def fmt(x: float, digits: int) -> str:
    """``{:.N}`` of Rust: NaN as ``NaN``."""
    if math.isnan(x):
        return "NaN"
    return "%.*f" % (digits, x)


def rule_amplitude(task: str, u0_deg: float, gain: float, psi_roll: float) -> float:
    """u = U0 + GAIN · ψ_roll (degrees; ψ_roll in rad), clipped to the task's range."""
    lo, hi = U_RANGE[task]
    return min(max(u0_deg + gain * math.degrees(psi_roll), lo), hi)


def section_row(trial: int, s, u_deg: float, reward: float) -> str:
    """One ``sections.csv`` row of the rule (phase ``rule``, value 0, no feature) for section
    ``s`` (anything with the SectionSample's ``section_index``, ``tick``, ``time_s``,
    ``psi_roll``, ``psi_pitch_rate`` and ``fallen``), as ``cb_learner::rule::RuleNode`` writes it."""
    return "%d,rule,%d,%d,%s,%s,%s,%s,%s,%s,NaN,NaN,NaN,%d\n" % (
        trial,
        s.section_index,
        s.tick,
        fmt(s.time_s, 6),
        fmt(math.degrees(s.psi_roll), 6),
        fmt(s.psi_pitch_rate, 6),
        fmt(u_deg, 6),
        fmt(reward, 8),
        fmt(0.0, 8),
        s.fallen,
    )


class RuleNode:
    """The rule and its run, stepping on section samples (no IPC: :func:`main` wires it)."""

    def __init__(self, task, u0_deg, gain, trials, group_seed, out, resume):
        self.task, self.u0, self.gain = task, u0_deg, gain
        self.trials, self.group_seed, self.out = trials, group_seed, out
        self.trial = self.resets = 0
        self.returns = []
        saved = None
        if resume and out and os.path.isfile(os.path.join(out, "rule.json")):
            with open(os.path.join(out, "rule.json")) as f:
                saved = json.load(f)
            self.trial, self.resets = saved["trial"], saved["resets"]
            self.returns = list(saved["returns"])
        self.resume_pending = saved is not None
        self.fresh_file = saved is None
        self.section_in_trial = 0
        self.trial_return = 0.0
        self.stale_reset = None
        self.rows = []
        #: A trial ended: the files are written once its answer is out.
        self.files_due = False
        #: The reward of the section last answered (None: a resume's answer).
        self.reward = None

    def amplitude(self, s) -> float:
        return rule_amplitude(self.task, self.u0, self.gain, s.psi_roll)

    def done(self) -> bool:
        return self.trials > 0 and self.trial >= self.trials

    def on_section(self, s):
        """The answer to section ``s``: ``(u_deg, reset_seed or None)``, or None to skip it.
        ``self.reward`` is the section's reward afterwards (None for a resume's answer)."""
        # A section of the trial it ended is skipped until the reset shows, unless the robot
        # refused the reset: then the next trial starts from where the robot stands.
        if (
            self.stale_reset is not None
            and s.reset_count <= self.stale_reset
            and s.flags & RESET_REFUSED == 0
        ):
            return None
        self.stale_reset = None
        self.reward = None
        if self.resume_pending:
            self.resume_pending = False
            self.stale_reset = s.reset_count
            return self.u0, seed.reset_seed(self.group_seed, max(self.resets, 1))
        reward = section_reward(self.task, s)
        self.reward = reward
        self.section_in_trial += 1
        fallen = s.fallen != 0
        if self.section_in_trial > 1 or fallen:
            self.trial_return += reward
        end = fallen or self.section_in_trial >= SECTIONS_PER_TRIAL
        u = self.u0 if end else self.amplitude(s)
        self.rows.append(section_row(self.trial, s, u, reward))
        if not end:
            return u, None
        self.resets += 1
        self.stale_reset = s.reset_count
        self.returns.append(self.trial_return)
        self.trial += 1
        self.section_in_trial = 0
        self.trial_return = 0.0
        self.files_due = True
        return u, seed.reset_seed(self.group_seed, max(self.resets, 1))

    def write_files(self):
        if not self.out:
            self.rows.clear()
            return
        os.makedirs(self.out, exist_ok=True)
        with open(os.path.join(self.out, "sections.csv"), "w" if self.fresh_file else "a") as f:
            if self.fresh_file:
                f.write(SECTIONS_HEADER + "\n")
                self.fresh_file = False
            f.writelines(self.rows)
        self.rows.clear()
        with open(os.path.join(self.out, "learning_curve.csv"), "w") as f:
            f.write("trial,return\n")
            for k, r in enumerate(self.returns):
                f.write("%d,%s\n" % (k + 1, fmt(r, 8)))
        tmp = os.path.join(self.out, "rule.json.tmp")
        with open(tmp, "w") as f:
            json.dump({"trial": self.trial, "resets": self.resets, "returns": self.returns}, f)
        os.replace(tmp, os.path.join(self.out, "rule.json"))


def policy_command(task: str, u_deg: float, section: int):
    c = PAYLOADS["PolicyCommand"]()
    c.section_index = section
    if task == "stepping":
        c.a_step = math.radians(u_deg)
    else:
        c.a_walk = math.radians(u_deg)
    return c


def parse(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m cb.rule", description=__doc__.splitlines()[0])
    p.add_argument("--task", choices=["stepping", "walking"], default="stepping")
    p.add_argument("--rule", default="0,0", metavar="U0,GAIN",
                   help="u = U0 + GAIN * psi_roll, degrees (0,0: the nominal policy)")
    p.add_argument("--trials", type=int, default=0, help="trials before it is done (0: never)")
    p.add_argument("--perturbation", type=float, default=RESET_PERTURBATION,
                   help="reset perturbation, rad")
    argv = list(sys.argv[1:] if argv is None else argv)
    # A launch file's `--rule`, `-0.5,1` are two words: join them, so argparse does not read
    # the negative value as a flag.
    for i in range(len(argv) - 1):
        if argv[i] == "--rule":
            argv[i : i + 2] = ["--rule=" + argv[i + 1]]
            break
    a = p.parse_args(argv)
    # `cb launch --trials N` (CB_TRIALS) over the member's own --trials, as for the learner.
    if os.environ.get("CB_TRIALS"):
        try:
            a.trials = int(os.environ["CB_TRIALS"])
        except ValueError:
            p.error("CB_TRIALS: `%s` is not a whole number" % os.environ["CB_TRIALS"])
    try:
        u0, gain = (float(x) for x in a.rule.split(","))
    except ValueError:
        p.error("--rule %s: `U0,GAIN`, two numbers" % a.rule)
    if not (math.isfinite(u0) and math.isfinite(gain)):
        p.error("--rule %s: two finite numbers" % a.rule)
    return a, u0, gain


def main(env: member.MemberEnv, argv=None):
    a, u0, gain = parse(argv)
    group = member.Group(env)
    sections = group.subscriber("SectionSample", 256)
    policy = group.publisher("PolicyCommand")
    stats = group.publisher("LearnerStats")
    control = group.publisher("SimControl")
    hb = member.Heartbeat(group)
    loop = member.LoopStats(group)
    cycles = 0
    node = RuleNode(a.task, u0, gain, a.trials, env.seed, env.out, env.restart > 0)
    hb.beat(member.RUNNING, node.trial, force=True)
    while not member.stopping():
        hb.beat(member.RUNNING, node.trial)
        loop.publish(cycles, sections.missed, 0)
        s = sections.receive()
        if s is None:
            time.sleep(NAP_S)
            continue
        if node.resume_pending and node.done():
            # Restarted after its last trial: nothing left to do.
            break
        if node.resume_pending:
            # Restarted: the newest section there is (the topic's history comes first).
            newer = sections.receive()
            while newer is not None:
                s, newer = newer, sections.receive()
        cycles += 1
        answer = node.on_section(s)
        if answer is None:
            continue
        u, reset = answer
        if reset is not None:
            c = PAYLOADS["SimControl"]()
            c.command = RESET
            c.seed = reset
            c.perturbation = a.perturbation
            control.publish(c, s.tick)
        cmd = policy_command(a.task, u, s.section_index)
        cmd.request_reset = 1 if reset is not None else 0
        policy.publish(cmd, s.tick)
        if node.reward is not None:
            # After the trial's end, as the learner's statistics: the trials done so far.
            st = PAYLOADS["LearnerStats"]()
            st.trial, st.section_in_trial, st.phase = node.trial, node.section_in_trial, 1
            st.reward, st.trial_return = node.reward, node.trial_return
            stats.publish(st, s.tick)
        if node.files_due:
            node.files_due = False
            node.write_files()
        if reset is not None and node.done():
            break
    node.write_files()
    loop.publish(cycles, sections.missed, 0, force=True)
    hb.beat(member.STOPPING, node.trial, force=True)


if __name__ == "__main__":
    member.run(main, "learner")
