"""The Gymnasium environments' checks, run by tests/python.rs (CB_NATIVE_LIB names the native
module, python/ is on PYTHONPATH).

    python3 check_gym.py SECTIONS_CSV U0 GAIN TRIALS

1. ``gymnasium.utils.env_checker.check_env`` passes for CbStepping-v0 and CbWalking-v0;
2. one seed gives the same episodes twice, another seed other ones;
3. the rule u = U0 + GAIN·ψ_roll stepped through CbStepping-v0 from seed 1 gives, row for
   row, the SECTIONS_CSV that the group run of the same rule (``cb-learner --rule``, seed 1)
   wrote.
Prints one line per check; exits non-zero at the first failure.
"""

import sys
import types
import warnings

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import cb.gym  # noqa: F401  (registers the environments)
from cb.rule import SECTIONS_HEADER, rule_amplitude, section_reward, section_row


def episodes(env, seed, actions, n):
    out = []
    obs, _ = env.reset(seed=seed)
    for _ in range(n):
        ep = [obs]
        for a in actions:
            obs, r, term, trunc, _ = env.step([a])
            ep.append(obs)
            if term or trunc:
                break
        out.append(np.array(ep))
        obs, _ = env.reset()
    return out


def main():
    csv, u0, gain, trials = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    with warnings.catch_warnings():
        # check_env's advice (a normalised action space, finite observation bounds) is not a
        # failure: the action is the paper's amplitude in degrees, the state is unbounded.
        warnings.simplefilter("ignore")
        for name in ["CbStepping-v0", "CbWalking-v0"]:
            check_env(gym.make(name).unwrapped, skip_render_check=True)
            print("check_env %s: ok" % name)

    env = gym.make("CbStepping-v0")
    actions = [0.5, -0.5, 0.25, -1.0, 0.0] * 4
    a = episodes(env, 5, actions, 2)
    b = episodes(env, 5, actions, 2)
    c = episodes(env, 6, actions, 2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)), "seed 5 gave two different runs"
    assert not np.array_equal(a[1], c[1]), "seeds 5 and 6 gave the same second episode"
    print("determinism: seed 5 twice equal, seed 6 other (%d and %d sections)" % (len(a[0]), len(a[1])))

    env = gym.make("CbStepping-v0").unwrapped
    rows = [SECTIONS_HEADER + "\n"]
    obs, info = env.reset(seed=1)
    for trial in range(trials):
        s = types.SimpleNamespace(**info)
        k = 1
        while True:
            if k >= 20 or s.fallen:
                # The trial's last section: the group's rule answers it with U0 and a reset.
                rows.append(section_row(trial, s, u0, section_reward("stepping", s)))
                break
            u = rule_amplitude("stepping", u0, gain, s.psi_roll)
            rows.append(section_row(trial, s, u, section_reward("stepping", s)))
            obs, r, term, trunc, info = env.step([u])
            s = types.SimpleNamespace(**info)
            assert r == section_reward("stepping", s), (r, section_reward("stepping", s))
            assert (term or trunc) == (k + 1 >= 20 or s.fallen != 0), (k, term, trunc)
            k += 1
        obs, info = env.reset()
    want = open(csv).read()
    have = "".join(rows)
    if have != want:
        for i, (x, y) in enumerate(zip(have.splitlines(), want.splitlines())):
            if x != y:
                sys.exit("row %d differs:\n env   %s\n group %s" % (i, x, y))
        sys.exit("%d rows from the env, %d from the group" % (len(have.splitlines()), len(want.splitlines())))
    print("equality: %d sections, the same as the group's sections.csv byte for byte" % (len(rows) - 1))


if __name__ == "__main__":
    main()
