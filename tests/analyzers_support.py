"""Shared helpers of the analyzer tests (``tests/test_analyzers_*.py``)."""

from __future__ import annotations

from functools import lru_cache

from bbs_replay import MemorySink
from bbs_replay.runlog import RunLog, from_memory
from bbs_replay.sim import load_scenario, simulate


@lru_cache(maxsize=1)
def default_sim_log() -> RunLog:
    """The default scenario, seed 0, under the live ``weighted`` policy, in memory (built once
    per test session; treat it as read-only)."""
    sink = MemorySink()
    simulate(load_scenario("default"), seed=0, sinks=[sink])
    return from_memory(sink)
