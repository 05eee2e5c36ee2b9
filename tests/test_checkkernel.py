"""check_log's compiled vote checks (bbs_replay/checkkernel.py) count and name what the
numpy form does, on columns with every kind of break."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bbs_replay.logcheck import _vote_checks
from bbs_replay.timeutil import MAX_NS

floats = st.sampled_from([0.0, -0.0, 1.5, -3.0, 100.0, 100.5, float("nan"), float("inf"),
                          -float("inf"), 5e-324, 1e308])  # fmt: skip
ints = st.sampled_from([0, 1, -1, 5, 7, MAX_NS, MAX_NS + 1, 2**63 - 1, -(2**63)])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(floats, floats, ints, ints, ints, ints), max_size=40),
       st.sampled_from([100.0, 1.0, 0.0]))  # fmt: skip
def test_compiled_vote_checks_are_numpys(rows: list[tuple], p_max: float) -> None:  # type: ignore[type-arg]
    cols = list(zip(*rows, strict=True)) if rows else [[]] * 6
    arrays = [np.array(c, dtype=t) for c, t in zip(cols, [np.float64] * 2 + [np.int64] * 4,
                                                      strict=True)]  # fmt: skip
    assert _vote_checks(*arrays, p_max, compiled=True) == _vote_checks(
        *arrays, p_max, compiled=False
    )


def test_big_frames_take_the_kernel_and_agree() -> None:
    rng = np.random.default_rng(0)
    n = 1 << 17
    value = rng.normal(size=n)
    value[[5, 70_000]] = np.nan
    prio = rng.choice([0.0, 1.0, 50.0, 100.0, 120.0], size=n)
    life = rng.integers(-2, 10**9, size=n)
    seq = np.arange(n, dtype=np.int64)
    seq[[100, 90_000]] = 3
    arr = rng.integers(0, 10**9, size=n)
    cast = arr - rng.integers(-1, 5, size=n)
    cols = (value, prio, life, seq, arr, cast)
    fast = _vote_checks(*cols, 100.0)
    assert fast == _vote_checks(*cols, 100.0, compiled=False)
    assert fast[0]["vote_value"] == 2 and fast[1]["vote_value"] == 5
    assert fast[0]["vote_seq"] == 2 and fast[1]["vote_seq"] == 100
