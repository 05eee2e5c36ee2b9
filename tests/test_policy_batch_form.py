"""A user's policy with a batch form (examples/batch_policy.py): the batch engine runs it and
gives the bits of its per-tick form, on both live rules, as the docs promise."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from conftest import FromFunction
from test_replay_exact import assert_same, run_log

from bbs_replay import Agent, Ballot, Effector, Idle, hz, millis
from bbs_replay.policies import get_policy
from bbs_replay.replay import prepare, replay_log

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "batch_policy.py"


def _a(t: int, r: object) -> list[Ballot]:
    return [Ballot("e", ((t // 10**7) % 7) - 3.0, 1.0, millis(90))]


def _b(t: int, r: object) -> list[Ballot]:
    return [Ballot("e", -((t // 10**7) % 5) + 0.0, 2.0, millis(150))]


def _log(supersede: bool):  # type: ignore[no-untyped-def]
    agent = Agent(p_max=10.0, supersede=supersede).add(
        FromFunction("a", hz(30), _a),
        FromFunction("b", hz(11), _b),
        Effector("e", hz(20), lo=-2.5, hi=2.5, idle=Idle.hold(0.0)),
    )
    return run_log(agent, 3, duration_s=3.0)


def test_a_users_batch_form_runs_on_the_batch_engine_with_the_per_tick_bits() -> None:
    pol = get_policy(f"{EXAMPLE}:LOUDEST")
    assert pol.batch is not None
    for supersede in (True, False):
        log = _log(supersede)
        for rule in ("lifetime", "consume_once"):
            p = dataclasses.replace(pol, live_rule=rule)
            prep = prepare(log)
            ref = replay_log(log, p, engine="live", prepared=prep)
            got = replay_log(log, p, engine="auto", prepared=prep)
            for eff in ref:
                assert got[eff].engine == "batch"
                assert_same(got[eff], ref[eff])
