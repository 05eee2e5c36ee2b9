"""Replay on the golden logs of fixtures/logs/ (regenerate: python fixtures/logs/regenerate.py).

- under the live policy, both engines reproduce every logged output bit for bit;
- every built-in policy gives the comparison rows recorded in golden_replay.json;
- the boat log re-simulates from its own metadata to the same outputs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import polars as pl
import pytest

from bbs_replay.replay import compare, prepare, replay_log
from bbs_replay.runlog import from_memory
from bbs_replay.sim import parse_scenario, simulate
from bbs_replay.sinks import MemorySink
from recorders.reader import load

LOGS = Path(__file__).resolve().parents[1] / "fixtures" / "logs"
GOLDEN = json.loads((LOGS / "golden_replay.json").read_text())


@pytest.mark.parametrize("name", ["golden.mcap", "synthetic.mcap"])
@pytest.mark.parametrize("engine", ["auto", "generic"])
def test_the_live_policy_reproduces_the_fixture_bit_for_bit(name: str, engine: Any) -> None:
    log = load(LOGS / name)
    assert set(log.outputs["mode"].unique()) >= (
        {"FUSED", "FALLBACK"}
        if name == "golden.mcap"
        else {"FUSED", "OVERRIDE", "FALLBACK", "IDLE"}
    )
    for eff, rep in replay_log(log, log.config.policy, engine=engine).items():
        live = log.outputs.filter(pl.col("effector") == eff)
        assert rep.value.tobytes() == live["value"].to_numpy().tobytes()
        assert rep.winner == live["winner"].to_list()
        assert rep.n_live.tolist() == live["n_live"].to_list()


@pytest.mark.parametrize("name", ["golden.mcap", "synthetic.mcap"])
def test_every_built_in_policy_gives_the_golden_comparison(name: str) -> None:
    log = load(LOGS / name)
    prep = prepare(log)
    want = {(r["effector"], r["policy"]): r for r in GOLDEN[name]}
    assert len({p for _, p in want}) == 10
    for policy in sorted({p for _, p in want}):
        for eff, rep in replay_log(log, policy, prepared=prep).items():
            got = compare(log.outputs.filter(pl.col("effector") == eff), rep)
            exp = want[(eff, policy)]
            for key in ("ticks", "first_divergence_ns", "modes", "live_modes", "errors"):
                assert got[key] == exp[key], (policy, eff, key)
            for key in ("max_abs_diff", "mean_abs_diff", "rms_diff", "frac_changed"):
                assert math.isclose(got[key], exp[key], rel_tol=1e-9, abs_tol=1e-12), (
                    policy,
                    eff,
                    key,
                )


def test_the_boat_log_re_simulates_from_its_own_metadata() -> None:
    log = load(LOGS / "golden.mcap")
    cfg = log.config
    scenario = parse_scenario(cfg.scenario, source="golden.mcap bbs.run.scenario")
    sink = MemorySink()
    simulate(scenario, seed=cfg.seed, policy=cfg.policy, duration_ns=cfg.duration_ns, sinks=[sink])
    again = from_memory(sink)
    assert again.outputs.equals(log.outputs)
    assert again.votes.equals(log.votes)
