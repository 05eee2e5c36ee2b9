"""The seed's claim on the default scenario, and the per-effector statistics and legs."""

from __future__ import annotations

import numpy as np
import pytest
from analyzers_support import default_sim_log
from conftest import Fixed

from analyzers.effector_stats import disagreement, effector_stats
from analyzers.influence import analyze_effector, log_window
from analyzers.mission import legs, pass_times
from analyzers.report import build_report
from analyzers.seed_claim import seed_claim, spearman
from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.replay import prepare
from bbs_replay.runlog import RunLog, from_memory


@pytest.fixture
def sim_log() -> RunLog:
    return default_sim_log()


def test_seed_claim_direction_on_the_default_scenario(sim_log: RunLog) -> None:
    sc = seed_claim(sim_log, prepare(sim_log), log_window(sim_log))
    rows = {(r["effector"], r["behavior"], r["policy"]): r for r in sc["rows"]}
    summary = {(s["effector"], s["policy"]): s for s in sc["summary"]}
    slow_seen = 0
    for (eff, b, pol), r in rows.items():
        if pol != "consume_once" or not r["vote_rate_hz"]:
            continue
        w = rows[(eff, b, "weighted")]
        if r["rate_hz"] < r["effector_rate_hz"]:
            # problem 2: a behavior slower than the effector takes part only sporadically
            # without lifetimes, and for its whole lifetime with them
            assert r["presence"] < w["presence"]
            ticks = r["effector_rate_hz"] * log_window(sim_log).duration_s
            assert r["presence"] <= r["rate_hz"] / r["effector_rate_hz"] + 2 / ticks
            slow_seen += 1
    assert slow_seen >= 5
    for eff in ("speed", "turn_rate"):
        co, acc, wt = (summary[(eff, p)] for p in ("consume_once", "weighted_accumulate",
                                                    "weighted"))  # fmt: skip
        assert co["slow_presence"] < wt["slow_presence"]
        assert co["idle_frac"] > wt["idle_frac"]
        # problem 1: without supersede a behavior counts several votes at once
        assert acc["max_votes_per_tick"] > 1.5
        assert wt["max_votes_per_tick"] == 1.0
        # under consume_once presence follows the vote rate
        assert co["rate_presence_corr"] is not None and co["rate_presence_corr"] > 0.8
    assert any("consume_once" in f for f in sc["findings"])


def test_spearman() -> None:
    assert spearman([1, 2, 3, 4], [10, 20, 30, 45]) == pytest.approx(1.0)
    assert spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert spearman([1, 2], [1, 2]) is None
    assert spearman([1, 2, 3], [5, 5, 5]) is None


def _two_behaviors(hold: bool = False) -> RunLog:
    agent = Agent(p_max=100.0)
    agent.add(
        Fixed("a", hz(10), [Ballot("out", 0.0, 1.0, millis(150))]),
        Fixed("b", hz(10), [Ballot("out", 4.0, 3.0, millis(150))]),
        Effector("out", hz(10), lo=-10, hi=10, idle=Idle.hold() if hold else Idle.fixed(0.0)),
    )
    sink = MemorySink()
    agent.run(seconds(10), seed=0, sinks=[sink])
    return from_memory(sink)


def test_effector_stats_by_hand() -> None:
    log = _two_behaviors()
    prep = prepare(log)
    table = prep.slot_table("out")
    conflict, std, rng = disagreement(table)
    assert conflict.all()
    # values 0 (p=1) and 4 (p=3): weighted mean 3, variance (1*9 + 3*1)/4 = 3
    np.testing.assert_allclose(std, np.sqrt(3.0), atol=1e-12)
    np.testing.assert_allclose(rng, 4.0, atol=1e-12)
    st = effector_stats(analyze_effector(prep, "out", "weighted"), table, log_window(log))
    assert st["ticks"] == 100
    assert st["total_variation"] == 0.0 and st["mode_switches"] == 0
    assert st["winner_switches"] == 0
    assert st["modes"]["FUSED"] == 1.0 and st["idle_frac"] == 0.0 and st["clamped_frac"] == 0.0
    assert st["disagreement_std"] == pytest.approx(np.sqrt(3.0), abs=1e-9)


def test_legs_from_buoys_passed_and_from_the_track_agree(sim_log: RunLog) -> None:
    passes, note = pass_times(sim_log)
    assert "buoys_passed" in note
    assert len(passes) == sim_log.mission["buoys_passed"]  # type: ignore[index]
    assert sim_log.boat is not None
    derived_log = RunLog(sim_log.config, sim_log.votes, sim_log.outputs, sim_log.events,
                         boat=sim_log.boat.drop("buoys_passed"))  # fmt: skip
    derived, note2 = pass_times(derived_log)
    assert "derived" in note2
    assert [j for _, j in derived] == [j for _, j in passes]
    assert all(abs(a - b) <= seconds(0.1) for (a, _), (b, _) in zip(derived, passes, strict=True))
    leg_list, _ = legs(sim_log, log_window(sim_log))
    assert len(leg_list) == len(passes) + 1
    assert leg_list[0].label == "start -> buoy 1" and leg_list[-1].label.endswith("-> end")


def test_no_leg_information_is_said_plainly() -> None:
    rep = build_report(_two_behaviors())
    assert rep["legs"] == []
    assert "no leg information" in rep["legs_source"]
    assert rep["mission"] is None
    rows = {r["behavior"]: r for r in rep["rows"]}
    assert rows["a"]["weight_share"] == pytest.approx(0.25, abs=1e-9)


def test_report_leaders_per_leg_on_the_simulation(sim_log: RunLog) -> None:
    rep = build_report(sim_log, with_seed_claim=False)
    turn = [r for r in rep["legs"] if r["effector"] == "turn_rate"]
    assert turn[0]["leader"] == "track_buoy"  # the first leg is spent steering to buoy 1
    assert turn[-1]["leader"] == "dock"
    for r in rep["legs"]:
        assert sum(r["shares"].values()) <= 1.0 + 1e-9
        assert r["leader_share"] == max(r["shares"].values())


def test_fast_voter_makes_the_seeds_first_claim_visible() -> None:
    """On the built-in fast_voter scenario (avoid_obstacle at 100 Hz into a 10 Hz speed
    effector), the fast behavior's share without supersede is well above its share with it."""
    from analyzers.influence import log_window
    from bbs_replay.sim import load_scenario, simulate

    sink = MemorySink()
    simulate(load_scenario("fast_voter"), seed=0, duration_ns=seconds(40), sinks=[sink])
    log = from_memory(sink)
    sc = seed_claim(log, prepare(log), log_window(log))
    row = {(r["effector"], r["behavior"], r["policy"]): r for r in sc["rows"]}
    fast_acc = row[("speed", "avoid_obstacle", "weighted_accumulate")]
    fast_w = row[("speed", "avoid_obstacle", "weighted")]
    assert fast_acc["rate_hz"] >= 10 * fast_acc["effector_rate_hz"]
    assert fast_acc["votes_per_tick"] > 20
    assert fast_acc["weight_share"] > 1.3 * fast_w["weight_share"] > 0
    assert any("avoid_obstacle has" in f and "x" in f for f in sc["findings"])
    assert not any("not exercised" in f for f in sc["findings"] if f.startswith("speed"))
    # the default scenario has no voter faster than its speed effector: the findings say so
    from analyzers_support import default_sim_log

    log = default_sim_log()
    sc = seed_claim(log, prepare(log), log_window(log))
    assert any(f.startswith("speed") and "not exercised" in f for f in sc["findings"])
