"""The group's seeds, as ``cb_runtime::seed`` derives them (SplitMix64's finaliser)."""

MASK = (1 << 64) - 1

#: The group seed when none is given (``cb_runtime::seed::DEFAULT_GROUP_SEED``).
DEFAULT_GROUP_SEED = 1

#: Stream numbers of ``cb_locomotion::seed::Stream``.
STREAM_LEARNER = 1
STREAM_SIM_RESET = 2
STREAM_EVALUATION = 3


def mix(z: int) -> int:
    """SplitMix64's finaliser, a bijection of u64."""
    z &= MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def derive(group: int, stream: int, index: int) -> int:
    """The ``index``-th seed of ``stream`` in the group seeded ``group``."""
    return mix((mix(group ^ mix(stream)) + index) & MASK)


def derive_u32(group: int, stream: int, index: int) -> int:
    """``derive`` folded to 32 bits (what a SimControl carries)."""
    s = derive(group, stream, index)
    return (s ^ (s >> 32)) & 0xFFFFFFFF


def reset_seed(group: int, n: int) -> int:
    """The seed of the sim's ``n``-th reset (from 1): ``cb_learner::node::reset_seed``."""
    return derive_u32(group, STREAM_SIM_RESET, n)
