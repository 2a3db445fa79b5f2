"""``python3 -m cb.bench_gym``: sections per second of ``CbStepping-v0`` against the group's
in-process runner (``cb launch FILE --in-process``, the runner of ``cb experiment``), the same
rule for the same trials and seed, in one run.

    python3 -m cb.bench_gym [--trials 10] [--cb target/debug/cb]

The environment's figure counts its construction and every reset; the runner's is its
``summary.json`` sections over its ``wall_s`` (the group's construction included). Both use
the rule u = 0.5 − 0.1·ψ_roll (degrees), which stands for all 20 sections of every trial.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import cb.gym  # noqa: F401
from cb.rule import rule_amplitude

U0, GAIN = 0.5, -0.1
LAUNCH = """group = "benchgym{pid}"
mode = "lockstep"
duration_s = 36000.0

[[member]]
name = "learner"
binary = "cb-learner"
args = ["--task", "stepping", "--rule", "{u0},{gain}", "--trials", "{trials}"]
clock_master = true

[[member]]
name = "sim"
binary = "cb-sim"
clock_master = true
after = ["learner"]

[[member]]
name = "servo"
binary = "cb-servo"
args = ["--params", "{params}"]
after = ["sim"]
"""


def env_rate(trials):
    t0 = time.perf_counter()
    env = cb.gym.CbSectionEnv("stepping")
    n = 0
    _, info = env.reset(seed=1)
    n += 1
    for k in range(trials):
        while True:
            u = rule_amplitude("stepping", U0, GAIN, info["psi_roll"])
            _, _, term, trunc, info = env.step([u])
            n += 1
            if term or trunc:
                break
        if k + 1 < trials:
            _, info = env.reset()
            n += 1
    return n, time.perf_counter() - t0


def runner_rate(cb_bin, trials, params):
    d = tempfile.mkdtemp(prefix="cb-bench-gym-")
    try:
        lf = os.path.join(d, "rule.toml")
        with open(lf, "w") as f:
            f.write(LAUNCH.format(pid=os.getpid(), u0=U0, gain=GAIN, trials=trials, params=params))
        out = os.path.join(d, "run")
        subprocess.run([cb_bin, "launch", lf, "--in-process", "--out", out, "--quiet"],
                       check=True, stdout=subprocess.DEVNULL)
        with open(os.path.join(out, "summary.json")) as f:
            s = json.load(f)
        with open(os.path.join(out, "sections.csv")) as f:
            rows = sum(1 for _ in f) - 1
        return rows, s["wall_s"]
    finally:
        shutil.rmtree(d, ignore_errors=True)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    p = argparse.ArgumentParser(prog="python3 -m cb.bench_gym", description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--cb", default=os.path.join(root, "target", "debug", "cb"))
    p.add_argument("--params", default=os.path.join(root, "assets", "params", "stepping.toml"))
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    if not os.path.isfile(a.cb):
        sys.exit("no cb binary at %s: build it (cargo build) or give --cb" % a.cb)
    rn, rs = runner_rate(a.cb, a.trials, a.params)
    en, es = env_rate(a.trials)
    r = {
        "trials": a.trials,
        "runner_sections": rn,
        "runner_wall_s": rs,
        "runner_sections_per_s": rn / rs,
        "env_sections": en,
        "env_wall_s": es,
        "env_sections_per_s": en / es,
        "runner_over_env": (rn / rs) / (en / es),
    }
    if a.json:
        print(json.dumps(r))
        return
    print("sections per second, stepping, %d trials of the rule u = %g %+g·psi_roll" % (a.trials, U0, GAIN))
    print("  in-process runner (cb launch --in-process): %6.1f  (%d sections in %.2f s)" % (rn / rs, rn, rs))
    print("  CbStepping-v0 (cb.gym, from Python):        %6.1f  (%d sections in %.2f s)" % (en / es, en, es))
    print("  runner / env: %.3fx (target: within 1.2x)" % r["runner_over_env"])


if __name__ == "__main__":
    main()
