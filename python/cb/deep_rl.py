"""``python3 -m cb.deep_rl``: Stable-Baselines3's PPO and SAC, default settings, on
``CbStepping-v0`` with the full 26-D state, against the paper's learner on its KDR feature.

    pip install stable-baselines3 torch   # not installed by CI: PyTorch is a large download
    python3 -m cb.deep_rl --algos ppo,sac --seeds 3 --budget 10000 --out runs/deep-rl

Each run learns for ``--budget`` environment steps (default 10 000 sections, 10x the KDR
learner's 1 000: 200 exploration samples and 40 trials of 20 sections) on the group of seed
1 + seed.
Two invocations may share ``--out`` (``--algos ppo`` and ``--algos sac`` side by side on
two cores): each run writes its own ``episodes-<algo>-<seed>.csv``, and ``--report-only``
gathers them. Writes into ``--out``:

* ``episodes.csv``: every episode of every run: algorithm, seed, episode, sections seen at
  its end, return, whether it fell;
* ``summary.json``: per algorithm, the final return (mean of each seed's last 40 episodes,
  mean ± std over seeds), the falls in the last 40 episodes, the sections each seed needed
  until its running mean of 10 episodes first reached the KDR learner's final return, and the
  wall time;
* ``sample_efficiency.png``: the return (running mean of 10 episodes) against sections seen,
  the deep-RL runs beside the KDR and random learners' mean curves of
  ``docs/results/stepping/learning_curves.csv`` (their sections counted as 200 exploration
  samples plus 20 per trial).

It checks its inputs first and says what to install.
"""

import argparse
import csv
import json
import os
import sys
import time

import numpy as np

#: Sections per trial (an episode standing) and the KDR learner's exploration samples.
SECTIONS_PER_TRIAL = 20
EXPLORATION = 200
#: Episodes the final return averages over (the KDR learner's 40 learning trials).
FINAL_EPISODES = 40
#: Episodes of the running mean that must reach the KDR learner's final return.
WINDOW = 10


def need(module, what):
    try:
        return __import__(module)
    except ImportError:
        sys.exit("cb.deep_rl needs %s: pip install %s" % (module, what))


def kdr_curves(path):
    """Mean return per trial of each learner in the stepping experiment's curves."""
    by = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            by.setdefault(row["features"], {}).setdefault(int(row["trial"]), []).append(float(row["return"]))
    return {k: (np.array(sorted(v)), np.array([np.mean(v[t]) for t in sorted(v)])) for k, v in by.items()}


def running_mean(x, w):
    x = np.asarray(x, dtype=float)
    return np.array([x[max(0, i - w + 1): i + 1].mean() for i in range(len(x))])


class _Ends:
    """How each episode ended (a gym wrapper): 1 when the robot fell, else 0 (stood to the
    trial's end, or the gait stalled)."""

    @staticmethod
    def wrap(env):
        import gymnasium as gym

        class Ends(gym.Wrapper):
            def __init__(self, env):
                super().__init__(env)
                self.fell = []

            def step(self, action):
                obs, r, term, trunc, info = self.env.step(action)
                if term or trunc:
                    self.fell.append(int(term and info.get("fallen") == 1))
                return obs, r, term, trunc, info

        return Ends(env)


def train(algo, seed, budget, out):
    """One run: ``algo`` on the group of seed 1 + ``seed`` for ``budget`` sections; writes
    ``episodes-<algo>-<seed>.csv`` and returns its wall time."""
    sb3 = need("stable_baselines3", "stable-baselines3 torch")
    torch = need("torch", "torch")
    # One core per run: two runs share a 2-core machine side by side.
    torch.set_num_threads(1)
    from stable_baselines3.common.monitor import Monitor

    import cb.gym

    ends = _Ends.wrap(cb.gym.CbSectionEnv("stepping"))
    env = Monitor(ends)
    t0 = time.perf_counter()
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC}[algo]
    # SB3 seeds the environment's first reset with the model's seed: the group seed.
    model = cls("MlpPolicy", env, seed=1 + seed, verbose=0)
    model.learn(total_timesteps=budget, progress_bar=False)
    wall = time.perf_counter() - t0
    rets, lens = env.get_episode_rewards(), env.get_episode_lengths()
    # Sections seen, as the KDR learner's are counted: each episode's first section (from its
    # reset) and one per step.
    seen = np.cumsum([n + 1 for n in lens])
    with open(os.path.join(out, "episodes-%s-%d.csv" % (algo, seed)), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["algo", "seed", "episode", "sections_seen", "return", "fell", "wall_s"])
        for k, (r, n, fell) in enumerate(zip(rets, seen, ends.fell)):
            w.writerow([algo, seed, k + 1, int(n), r, fell, round(wall, 1)])
    print("%s seed %d: %d episodes, mean return of the last %d %.4f, %.0f s"
          % (algo, seed, len(rets), FINAL_EPISODES, float(np.mean(rets[-FINAL_EPISODES:])), wall), flush=True)
    return wall


def report(out, curves, budget):
    """``summary.json``, ``episodes.csv`` and ``sample_efficiency.png`` from every run's file
    in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kdr = kdr_curves(curves)
    # The experiment's own figure where its summary lies beside the curves.
    side = os.path.join(os.path.dirname(curves), "summary.json")
    if os.path.isfile(side):
        with open(side) as f:
            kdr_final = float(json.load(f)["final_return_kdr_mean"])
        kdr_final_of = "final_return_kdr_mean of %s" % side
    else:
        kdr_final = float(np.mean(kdr["kdr"][1][-10:]))
        kdr_final_of = "mean of the KDR learners' last 10 trials in %s" % curves
    runs = {}
    for name in sorted(os.listdir(out)):
        if name.startswith("episodes-") and name.endswith(".csv"):
            with open(os.path.join(out, name)) as f:
                for row in csv.DictReader(f):
                    runs.setdefault((row["algo"], int(row["seed"])), []).append(row)
    if not runs:
        sys.exit("no runs in %s" % out)
    summary = {"budget_sections": budget, "kdr_final_return": kdr_final,
               "kdr_final_return_of": kdr_final_of}
    with open(os.path.join(out, "episodes.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["algo", "seed", "episode", "sections_seen", "return", "fell"])
        for (algo, seed), rows in sorted(runs.items()):
            for r in rows:
                w.writerow([algo, seed, r["episode"], r["sections_seen"], r["return"], r["fell"]])
    for algo in sorted({a for a, _ in runs}):
        finals, falls, reach, walls, seen = [], [], [], [], []
        for (a, seed), rows in sorted(runs.items()):
            if a != algo:
                continue
            rets = [float(r["return"]) for r in rows]
            fell = [int(r["fell"]) for r in rows]
            n = [int(r["sections_seen"]) for r in rows]
            finals.append(float(np.mean(rets[-FINAL_EPISODES:])))
            falls.append(int(sum(fell[-FINAL_EPISODES:])))
            rm = running_mean(rets, WINDOW)
            hit = np.nonzero(rm >= kdr_final)[0]
            reach.append(int(n[hit[0]]) if len(hit) else None)
            walls.append(float(rows[-1]["wall_s"]))
            seen.append(n[-1])
        summary[algo] = {
            "seeds": len(finals),
            "sections_seen": seen,
            "final_return_mean": float(np.mean(finals)),
            "final_return_std": float(np.std(finals)),
            "final_returns": finals,
            "final_falls": falls,
            "sections_to_kdr_final": reach,
            "wall_s": walls,
        }
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, colour in (("kdr", "tab:blue"), ("random", "tab:red")):
        if name in kdr:
            t, r = kdr[name]
            ax.plot(EXPLORATION + SECTIONS_PER_TRIAL * t, r, color=colour, lw=2,
                    label="%s feature, actor-critic (mean of 10 runs)" % name.upper())
    for algo, colour in (("ppo", "tab:green"), ("sac", "tab:purple")):
        first = True
        for (a, seed), rows in sorted(runs.items()):
            if a != algo:
                continue
            n = [int(r["sections_seen"]) for r in rows]
            r = running_mean([float(r["return"]) for r in rows], WINDOW)
            ax.plot(n, r, color=colour, alpha=0.7,
                    label=("%s, full state (per seed, running mean of %d episodes)" % (algo.upper(), WINDOW)) if first else None)
            first = False
    ax.axhline(kdr_final, color="tab:blue", ls=":", lw=1, label="KDR learner's final return")
    ax.set_xscale("log")
    ax.set_xlabel("sections seen")
    ax.set_ylabel("return per trial")
    ax.set_title("Stepping: sample efficiency")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "sample_efficiency.png"), dpi=120)
    print(json.dumps(summary, indent=2))
    print("files: %s" % out)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    p = argparse.ArgumentParser(prog="python3 -m cb.deep_rl", description=__doc__.splitlines()[0])
    p.add_argument("--algos", default="ppo,sac")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--budget", type=int, default=10000, help="environment steps (sections) per run")
    p.add_argument("--curves", default=os.path.join(root, "docs", "results", "stepping", "learning_curves.csv"))
    p.add_argument("--out", default="runs/deep-rl")
    p.add_argument("--report-only", action="store_true",
                   help="only the summary and the plot of the runs already in --out")
    a = p.parse_args()
    algos = [x.strip().lower() for x in a.algos.split(",") if x.strip()]
    if not algos or any(x not in ("ppo", "sac") for x in algos):
        sys.exit("--algos %s: ppo, sac or both" % a.algos)
    if a.budget < 100 or a.seeds < 1:
        sys.exit("--budget of 100 sections or more, --seeds of 1 or more")
    if not os.path.isfile(a.curves):
        sys.exit("no KDR learning curves at %s (cb experiment stepping writes them)" % a.curves)
    need("matplotlib", "matplotlib")
    os.makedirs(a.out, exist_ok=True)
    if not a.report_only:
        need("stable_baselines3", "stable-baselines3 torch")
        need("torch", "torch")
        for algo in algos:
            for seed in range(a.seeds):
                train(algo, seed, a.budget, a.out)
    report(a.out, a.curves, a.budget)


if __name__ == "__main__":
    main()
