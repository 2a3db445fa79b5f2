"""Gymnasium environments of the paper's tasks: ``CbStepping-v0`` and ``CbWalking-v0``.

One ``step`` is one Poincaré section of the group, run in the in-process runner (the native
module ``cb._native``, ``cb_group::env::SectionEnv``): deterministic for a seed and as fast as
``cb experiment``.

* observation: the section's 26-D state x^f (base roll, pitch, yaw and the 10 joint angles,
  rad, then their 13 rates, rad/s), float64;
* action: the amplitude, A_step (stepping, −3°..3°) or A_walk (walking, 0°..16°), in degrees,
  a ``Box`` of shape (1,);
* reward: eq. 10 (stepping) or eq. 11 (walking), −1 at a fall: an episode's return is the
  learner's trial return;
* an episode is a trial: terminated at a fall (or a stalled gait), truncated at its 20th
  section;
* ``reset(seed=S)`` builds the group of group seed S (its first episode starts from the sim's
  initial state); each later ``reset()`` is the sim's next reset, seeded as the group's
  learner seeds it. ``reset()`` without any seed uses the group's default seed, 1.

``info`` holds the section's tick, time, ψ_roll, ψ_pitch, their rates, the amplitude in force
(``u``, rad), ``fallen`` and ``reset_count``.

The native module comes with ``pip install ./python`` (maturin); from a checkout,
``cargo build -p cb-python`` builds ``target/debug/lib_native.so`` and ``CB_NATIVE_LIB`` names
it.
"""

import importlib.machinery
import importlib.util
import os

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import contract
from .payloads import ContractError

__all__ = ["CbSectionEnv", "native"]


def native():
    """The native module: ``cb._native`` if installed, else the library ``CB_NATIVE_LIB``
    names."""
    try:
        from . import _native  # type: ignore[attr-defined]

        mod = _native
    except ImportError:
        path = os.environ.get("CB_NATIVE_LIB")
        if not path:
            raise ImportError(
                "cb._native is not built: `pip install ./python`, or `cargo build -p cb-python` "
                "and CB_NATIVE_LIB=target/debug/lib_native.so"
            ) from None
        loader = importlib.machinery.ExtensionFileLoader("cb._native", path)
        spec = importlib.util.spec_from_file_location("cb._native", path, loader=loader)
        mod = importlib.util.module_from_spec(spec)
        loader.exec_module(mod)
    if mod.contract() != contract.FINGERPRINT:
        raise ContractError(
            "cb._native was built from a contract (%s) other than this package's (%s)"
            % (mod.contract(), contract.FINGERPRINT)
        )
    return mod


class CbSectionEnv(gym.Env):
    """One of the paper's tasks, one step per Poincaré section (see the module docs)."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "stepping"):
        super().__init__()
        self.task = task
        self._env = native().SectionEnv(task)
        lo, hi = self._env.action_range()
        self.action_space = spaces.Box(low=lo, high=hi, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(low=-np.inf, high=np.inf, shape=(26,), dtype=np.float64)
        self._seeded = False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            seed = 1
        if seed is not None:
            self._seeded = True
        obs, info = self._env.reset(seed)
        return np.asarray(obs, dtype=np.float64), info

    def step(self, action):
        u = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        obs, reward, terminated, truncated, info = self._env.step(u)
        return np.asarray(obs, dtype=np.float64), float(reward), terminated, truncated, info


gym.register(id="CbStepping-v0", entry_point="cb.gym:CbSectionEnv", kwargs={"task": "stepping"})
gym.register(id="CbWalking-v0", entry_point="cb.gym:CbSectionEnv", kwargs={"task": "walking"})
