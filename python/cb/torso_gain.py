"""``python3 -m cb.torso_gain DIR``: what the arms of a disturbed walking experiment with the
torso gain as a second action (``cb experiment walking --disturbance pushes --learner
assets/learner/walking-torso-gain.toml --out DIR``) chose in their final trials.

For each arm (kdr, random, constant) and run, from ``DIR/runs/<arm>-<r>/sections.csv``: the mean
and spread of the torso gain (log2 of the factor on the servo's gains) and of A_walk over the
learning sections of the last ``--final`` trials (the rows that ask for a reset left out: the
servo applies none of their values), and the correlation of the gain with
dψ_pitch/dt at the section (the COM–pivot pendulum's pitch rate, walking's rewarded variable). Prints one row per arm (means ± std over runs) and writes
``DIR/torso_gain_final.csv`` with one row per run. Standard library only.
"""

import argparse
import csv
import math
import os
import re
import sys


# `cb_learner::node::SECTIONS_HEADER` and `TORSO_GAIN_COLUMN`.
COLUMNS = ("trial,phase,section_index,tick,time_s,psi_roll_deg,psi_pitch_rate,u_deg,reward,value,"
           "feature0,feature1,feature2,fallen,torso_gain_log2").split(",")


def mean_std(v):
    if not v:
        return float("nan"), float("nan")
    m = sum(v) / len(v)
    if len(v) < 2:
        return m, 0.0
    return m, math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))


def corr(a, b):
    ma, sa = mean_std(a)
    mb, sb = mean_std(b)
    if len(a) < 3 or sa == 0 or sb == 0:
        return float("nan")
    return sum((x - ma) * (y - mb) for x, y in zip(a, b)) / ((len(a) - 1) * sa * sb)


def run_rows(path, final):
    """The learning rows of the last `final` trials of one run's sections.csv."""
    with open(path, newline="") as f:
        first = f.readline()
        f.seek(0)
        # The arms forked from the KDR run's exploration append to a file without a header.
        names = None if first.startswith("trial,") else COLUMNS
        rows = [r for r in csv.DictReader(f, fieldnames=names) if r["phase"] == "learn"]
    if rows and "torso_gain_log2" not in rows[0]:
        sys.exit(f"{path}: no torso_gain_log2 column (a run without [torso_gain])")
    by_trial = {}
    for r in rows:
        by_trial.setdefault(int(r["trial"]), []).append(r)
    # A trial's rows open with the reset row of the trial before (the learner counts the new
    # trial as it answers the old one's last section): its values are not applied.
    trials = [rs[1:] for _, rs in sorted(by_trial.items()) if len(rs) > 1]
    return [r for rs in trials[-final:] for r in rs]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir")
    ap.add_argument("--final", type=int, default=12, help="final trials (the experiment's 12)")
    a = ap.parse_args()
    runs_dir = os.path.join(a.dir, "runs")
    per_run = []
    for name in sorted(os.listdir(runs_dir)):
        m = re.fullmatch(r"(kdr|random|constant)-(\d+)", name)
        if not m:
            continue
        rows = run_rows(os.path.join(runs_dir, name, "sections.csv"), a.final)
        g = [float(r["torso_gain_log2"]) for r in rows]
        u = [float(r["u_deg"]) for r in rows]
        rate = [float(r["psi_pitch_rate"]) for r in rows]
        gm, gs = mean_std(g)
        um, _ = mean_std(u)
        per_run.append((m.group(1), int(m.group(2)), gm, gs, um, corr(g, rate), len(rows)))
    if not per_run:
        sys.exit(f"{runs_dir}: no run folders")
    out = os.path.join(a.dir, "torso_gain_final.csv")
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["arm", "run", "torso_gain_log2_mean", "torso_gain_log2_std",
                    "a_walk_deg_mean", "corr_gain_pitch_rate", "sections"])
        w.writerows(sorted(per_run, key=lambda r: (r[0], r[1])))
    print(f"last {a.final} trials, mean ± std over runs:")
    print("arm       runs  gain log2        gain spread in a run  A_walk deg      corr(gain, dψ_pitch/dt)")
    for arm in ("kdr", "random", "constant"):
        rs = [r for r in per_run if r[0] == arm]
        if not rs:
            continue
        f = lambda i: "{:.3f} ± {:.3f}".format(*mean_std([r[i] for r in rs if not math.isnan(r[i])]))
        print(f"{arm:9} {len(rs):4}  {f(2):15}  {f(3):20}  {f(4):14}  {f(5)}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
