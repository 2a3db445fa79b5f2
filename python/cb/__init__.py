"""The CB group from Python.

* ``cb.contract``: the shared-memory contract, generated from the Rust field tables.
* ``cb.payloads``: ctypes classes of every payload, built from the contract and checked
  against it (and against ``CB_CONTRACT``) at import.
* ``cb.member``: a member of a running group over iceoryx2: its environment, typed
  publishers and subscribers on ``cb/<group>/<topic>``, the heartbeat, signals.
* ``cb.seed``: the group's seed derivation (``cb_runtime::seed``).
* ``cb.rule``: a fixed-rule learner member (``python3 -m cb.rule``), the twin of
  ``cb-learner --rule``.
* ``cb.gym``: Gymnasium environments over the in-process runner (needs the native module,
  built by ``pip install ./python``).
* ``cb.bench_gym``: the environment's sections per second against the in-process runner.
* ``cb.deep_rl``: Stable-Baselines3's PPO and SAC on ``CbStepping-v0`` against the KDR
  learner (needs ``stable-baselines3`` and ``torch``).

docs/PYTHON.md has the whole story.
"""

__all__ = ["contract", "payloads", "member", "seed", "rule"]
