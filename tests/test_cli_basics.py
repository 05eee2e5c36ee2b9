"""The ``bbs`` command: help, version, policies, and one-line errors."""

from __future__ import annotations

import json

from click.testing import CliRunner

from bbs_replay import __version__
from bbs_replay.cli import main


def test_help_and_version() -> None:
    runner = CliRunner()
    assert runner.invoke(main, ["--help"]).exit_code == 0
    res = runner.invoke(main, ["--version"])
    assert res.exit_code == 0 and __version__ in res.output


def test_policies_lists_the_built_in_policies_as_text_and_json() -> None:
    runner = CliRunner()
    text = runner.invoke(main, ["policies"])
    assert text.exit_code == 0 and "weighted" in text.output
    assert all(len(line) <= 100 for line in text.output.splitlines())
    res = runner.invoke(main, ["policies", "--format", "json"])
    names = [p["name"] for p in json.loads(res.output)["policies"]]
    assert "weighted" in names and names == sorted(names)
