"""What-if changes on the vote stream, the comparison figures, and bad what-if input."""

from __future__ import annotations

import polars as pl
import pytest
from conftest import Fixed

from bbs_replay import Agent, Ballot, ConfigError, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.replay import WhatIf, compare, outputs_frame, replay_log
from bbs_replay.runlog import RunLog, from_memory


def two_behavior_log(duration_s: float = 2.0) -> RunLog:
    """'low' votes 0.0 at priority 1, 'high' votes 4.0 at priority 3; live output 3.0."""
    agent = Agent(p_max=10.0).add(
        Fixed("low", hz(10), [Ballot("speed", 0.0, 1.0, millis(200))]),
        Fixed("high", hz(5), [Ballot("speed", 4.0, 3.0, millis(400))]),
        Effector("speed", hz(10), lo=-10, hi=10, idle=Idle.fixed(0.0)),
    )
    sink = MemorySink()
    agent.run(seconds(duration_s), sinks=[sink])
    return from_memory(sink)


def values(log: RunLog, what_if: WhatIf, policy: str = "weighted") -> list[float]:
    return replay_log(log, policy, what_if)["speed"].value.tolist()


def test_the_live_run_is_the_weighted_mean() -> None:
    log = two_behavior_log()
    assert set(log.outputs["value"].to_list()) == {3.0}


def test_drop_a_behavior() -> None:
    assert set(values(two_behavior_log(), WhatIf(drop=("high",)))) == {0.0}


def test_set_and_scale_priority() -> None:
    log = two_behavior_log()
    assert set(values(log, WhatIf(set_priority={"low": 3.0}))) == {2.0}
    assert set(values(log, WhatIf(scale_priority={"high": 1 / 3}))) == {2.0}
    # saturates at p_max and so becomes an override
    rep = replay_log(log, "weighted", WhatIf(scale_priority={"low": 100.0}))["speed"]
    assert set(rep.value.tolist()) == {0.0} and set(rep.winner) == {"low"}


def test_lower_p_max_keeps_overrides_and_saturates_the_rest() -> None:
    log = two_behavior_log()
    rep = replay_log(log, "weighted", WhatIf(p_max=3.0))["speed"]
    assert set(rep.winner) == {"high"}  # priority 3 is now the maximum
    assert set(rep.value.tolist()) == {4.0}


def test_scale_lifetime_makes_votes_expire() -> None:
    log = two_behavior_log()
    # high votes every 200 ms with lifetime 400 -> 100: live only at ticks 0 and 200...
    vals = values(log, WhatIf(scale_lifetime={"high": 0.25}))
    assert vals[:4] == [3.0, 0.0, 3.0, 0.0]


def test_add_latency_delays_arrivals() -> None:
    log = two_behavior_log()
    rep = replay_log(log, "weighted", WhatIf(add_latency_ns={"*": millis(150)}))["speed"]
    assert rep.value.tolist()[:3] == [0.0, 0.0, 3.0]  # idle fixed 0 until 150 ms, tick at 200
    assert rep.mode.tolist()[:2] == [4, 4]


def test_supersede_off_lets_the_fast_behavior_count_twice() -> None:
    agent = Agent().add(
        Fixed("fast", hz(10), [Ballot("speed", 0.0, 1.0, millis(250))]),
        Fixed("slow", hz(1), [Ballot("speed", 6.0, 1.0, seconds(1))]),
        Effector("speed", hz(10)),
    )
    sink = MemorySink()
    agent.run(seconds(2), sinks=[sink])
    log = from_memory(sink)
    live = set(log.outputs["value"].to_list())
    assert live == {3.0}
    off = values(log, WhatIf(supersede=False))
    assert min(off) == pytest.approx(6.0 / 4)  # three live fast votes against one slow
    assert values(log, WhatIf(), "weighted_accumulate") == off


def test_compare_reports_the_differences() -> None:
    log = two_behavior_log()
    rep = replay_log(log, "weighted", WhatIf(drop=("high",)))["speed"]
    row = compare(log.outputs, rep)
    assert row["ticks"] == 20
    assert row["max_abs_diff"] == 3.0 and row["mean_abs_diff"] == 3.0 and row["rms_diff"] == 3.0
    assert row["frac_changed"] == 1.0 and row["first_divergence_ns"] == 0
    assert row["modes"]["FUSED"] == 20 and row["live_modes"]["FUSED"] == 20
    same = compare(log.outputs, replay_log(log, "weighted")["speed"])
    assert same["max_abs_diff"] == 0.0 and same["first_divergence_ns"] is None
    frame = outputs_frame(rep)
    assert frame.columns == log.outputs.columns
    assert frame["value"].to_list() == [0.0] * 20


@pytest.mark.parametrize(
    ("what_if", "words"),
    [
        (WhatIf(drop=("ghost",)), "what-if drop: the log has no behavior 'ghost'"),
        (WhatIf(set_priority={"low": 11.0}), "what-if set_priority low=11.0: must be in"),
        (WhatIf(scale_lifetime={"low": 0.0}), "what-if scale_lifetime low=0.0"),
        (WhatIf(add_latency_ns={"nobody": 5}), "what-if add_latency_ns: the log has no behavior"),
        (WhatIf(p_max=-1.0), "what-if p_max"),
    ],
)
def test_bad_what_if_is_refused_with_a_clear_line(what_if: WhatIf, words: str) -> None:
    with pytest.raises(ConfigError, match=words.replace("[", r"\[")):
        replay_log(two_behavior_log(), "weighted", what_if)


def test_unknown_effector_is_refused() -> None:
    with pytest.raises(ConfigError, match="no effector 'rudder'"):
        replay_log(two_behavior_log(), "weighted", effectors=["rudder"])


def test_a_policy_that_raises_is_reported_not_fatal(tmp_path, monkeypatch) -> None:
    (tmp_path / "flaky_pol.py").write_text(
        "def flaky(live, ctx):\n"
        "    if ctx.t_ns >= 1_000_000_000:\n"
        "        raise RuntimeError('late failure')\n"
        "    return 1.0\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    rep = replay_log(two_behavior_log(), "flaky_pol:flaky")["speed"]
    assert rep.errors == 10 and "late failure" in (rep.first_error or "")
    assert rep.value.tolist() == [1.0] * 10 + [0.0] * 10  # idle rule (fixed 0) on failures
    assert pl.Series(rep.mode.tolist()).to_list()[10:] == [4] * 10


def test_votes_of_a_behavior_the_config_does_not_declare_still_replay() -> None:
    import dataclasses

    log = two_behavior_log()
    agent = dict(log.config.agent)
    agent["components"] = [c for c in agent["components"] if c["name"] != "low"]
    stripped = dataclasses.replace(log, config=dataclasses.replace(log.config, agent=agent))
    for engine in ("batch", "generic"):
        rep = replay_log(stripped, "weighted", engine=engine)["speed"]
        assert set(rep.value.tolist()) == {3.0}, engine


def test_compare_is_bit_level() -> None:
    import numpy as np

    from bbs_replay.replay import Replayed

    log = two_behavior_log(0.3)
    live = log.outputs.with_columns(pl.lit(0.0).alias("value"))
    n = live.height
    rep = Replayed(
        "x",
        "speed",
        live["t_ns"].to_numpy(),
        np.full(n, -0.0),
        np.full(n, 1, np.int8),
        [None] * n,
        np.ones(n, np.int64),
        np.zeros(n, bool),
    )
    row = compare(live, rep)
    assert row["max_abs_diff"] == 0.0 and row["frac_changed"] == 1.0
    assert row["first_divergence_ns"] == 0
