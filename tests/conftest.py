"""Shared test helpers: small agents built from the public API."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

from bbs_replay import Ballot, Behavior, Reading, Sensor


class Counter(Sensor):
    """Counts its own samples."""

    fields: Mapping[str, Any] = {"n": "int64"}

    def setup(self) -> None:
        self.n = 0

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        self.n += 1
        return {"n": self.n}


class Fixed(Behavior):
    """Votes the same ballot(s) every activation."""

    def __init__(self, name: str, period_ns: int, ballots: list[Ballot], **kw: Any) -> None:
        super().__init__(name, period_ns, **kw)
        self.ballots = ballots

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot]:
        return list(self.ballots)


class FromFunction(Behavior):
    """Calls ``fn(t_ns, readings)`` each activation."""

    def __init__(self, name: str, period_ns: int, fn: Callable[..., Any], **kw: Any) -> None:
        super().__init__(name, period_ns, **kw)
        self.fn = fn

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> Any:
        return self.fn(t_ns, readings)


@pytest.fixture
def fixed() -> type[Fixed]:
    return Fixed


@pytest.fixture(scope="session")
def sweep_page(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """``bbs sweep --format html`` of a small real sweep (its page's path), and its
    ``--format json`` (for the HTML tests)."""
    import json

    import sweep_support
    from click.testing import CliRunner

    from bbs_replay.cli import main

    tmp = tmp_path_factory.mktemp("sweep")
    scenario = tmp / "short.toml"
    scenario.write_text(sweep_support.short_scenario_text())
    args = ["sweep", "--scenario", str(scenario), "--seeds", "0-1", "--policy", "weighted",
            "--policy", "priority_wta", "--duration", "10", "--workers", "0",
            "-o", str(tmp / "out")]  # fmt: skip
    res = CliRunner().invoke(main, [*args, "--format", "html"])
    assert res.exit_code == 0, res.output
    again = CliRunner().invoke(main, [*args, "--format", "json"])  # no run again
    assert again.exit_code == 0, again.output
    return tmp / "out" / "summary.html", json.loads(again.stdout)
