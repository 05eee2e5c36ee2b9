"""The metadata JSON of a log reads with any strict JSON parser (no Infinity or NaN)."""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl
from conftest import Fixed
from mcap.reader import make_reader

from bbs_replay import Agent, Ballot, Effector, hz, millis, seconds
from bbs_replay.replay import replay_log
from recorders.reader import load
from recorders.recorder import McapRecorder


def _refuse(name: str) -> None:
    raise ValueError(f"not JSON: {name}")


def test_infinite_effector_ranges_are_strings_in_the_metadata(tmp_path: Path) -> None:
    path = tmp_path / "inf.mcap"
    agent = Agent().add(
        Fixed("b", hz(10), [Ballot("speed", 1e300, 1.0, millis(200))]), Effector("speed", hz(10))
    )  # lo/hi default to -inf/inf
    with McapRecorder(path) as rec:
        agent.run(seconds(1), sinks=[rec])
    with path.open("rb") as f:
        md = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    agent_json = json.loads(md["bbs.run"]["agent"], parse_constant=_refuse)
    eff = next(c for c in agent_json["components"] if c["kind"] == "effector")
    assert (eff["lo"], eff["hi"]) == ("-inf", "inf")
    for value in md["bbs.summary"].values():
        if value[:1] in "{[":
            json.loads(value, parse_constant=_refuse)
    log = load(path)
    rep = replay_log(log, "weighted")["speed"]
    live = log.outputs.filter(pl.col("effector") == "speed")["value"].to_numpy()
    assert rep.value.tobytes() == live.tobytes() and live[0] == 1e300
