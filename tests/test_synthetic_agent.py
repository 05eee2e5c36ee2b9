"""The test agent is seeded per instance: building another agent never changes its streams."""

from __future__ import annotations

import synthetic_agent

from bbs_replay import MemorySink, seconds


def streams(agent: object, seed: int) -> tuple[list[object], list[object]]:
    mem = MemorySink()
    agent.run(seconds(3), seed=seed, sinks=[mem])  # type: ignore[attr-defined]
    return mem.readings, mem.votes


def test_an_agent_built_before_another_keeps_its_own_seed() -> None:
    first = synthetic_agent.agent(1)
    synthetic_agent.agent(2)  # built after: must not reseed the first
    got = streams(first, 1)
    assert got == streams(synthetic_agent.agent(1), 1)
    assert got != streams(synthetic_agent.agent(2), 1)
