"""The HTML pages in a real headless browser (Chromium, over the DevTools protocol): they
render with no console error, fetch nothing but themselves, and their plots are in the DOM.

Skipped, saying why, only when no browser can be found; with ``BBS_REQUIRE_BROWSER=1`` (CI
sets it) a missing browser fails instead."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from analyzers_support import default_sim_log
from browser import NO_BROWSER, Browser, find_browser
from test_html_report import synthetic_sweep

from analyzers.html import report_html, sweep_html
from analyzers.report import analyze_report
from recorders.reader import load

LOGS = Path(__file__).resolve().parents[1] / "fixtures" / "logs"

#: what the tests read from the rendered page
PROBE = """(() => {
  const svgs = [...document.querySelectorAll("figure svg")];
  const data = document.querySelector('script[type="application/json"]');
  return {
    svgs: svgs.map(s => {
      const r = s.getBoundingClientRect();
      return {width: r.width, height: r.height, paths: s.querySelectorAll("path").length,
              texts: s.querySelectorAll("text").length};
    }),
    tables: document.querySelectorAll("table").length,
    title: document.title,
    h2: [...document.querySelectorAll("h2")].map(h => h.textContent),
    data: data ? JSON.parse(data.textContent) : null,
  };
})()"""


@pytest.fixture(scope="module")
def chromium() -> Iterator[Browser]:
    if find_browser() is None:
        if os.environ.get("BBS_REQUIRE_BROWSER"):
            pytest.fail(NO_BROWSER + " (BBS_REQUIRE_BROWSER is set)")
        pytest.skip(NO_BROWSER)
    with Browser() as b:
        yield b


def _open(chromium: Browser, page: str, path: Path) -> dict[str, Any]:
    path.write_text(page, encoding="utf-8")
    res = chromium.open(path, PROBE)
    assert res.problems == []
    assert res.requests == [path.resolve().as_uri()], "the page fetches nothing else"
    value: dict[str, Any] = res.value
    for svg in value["svgs"]:
        assert svg["width"] > 600 and svg["height"] > 150, svg  # laid out, not collapsed
        assert svg["paths"] > 20 and svg["texts"] > 10, svg  # lines, ticks, labels
    return value


def test_the_demo_report_renders(chromium: Browser, tmp_path: Path) -> None:
    log = default_sim_log()
    data = analyze_report(log, policies=["priority_wta"])
    seen = _open(chromium, report_html(data, log), tmp_path / "report.html")
    assert len(seen["svgs"]) == 3  # speed, turn_rate, the seed claim
    assert seen["data"] == json.loads(json.dumps(data.report).replace("NaN", "null"))
    assert seen["tables"] >= 6
    assert {"Mission", "Effector speed", "Effector turn_rate", "Notes"} <= set(seen["h2"])


def test_a_log_of_another_robot_renders(chromium: Browser, tmp_path: Path) -> None:
    """No canal world and no mission (as an imported log): the page says so and still plots."""
    log = load(LOGS / "synthetic.mcap")
    data = analyze_report(log)
    seen = _open(chromium, report_html(data, log), tmp_path / "synthetic.html")
    assert len(seen["svgs"]) == len(log.config.effectors) + 1
    assert seen["data"]["mission"] is None


def test_an_imported_ros2_log_renders(chromium: Browser, tmp_path: Path) -> None:
    """``bbs import`` of the twist_mux fixture bag, then ``bbs report --format html``."""
    from click.testing import CliRunner

    from bbs_replay.cli import main

    ros2 = LOGS.parent / "ros2"
    log_path, page = tmp_path / "imported.mcap", tmp_path / "imported.html"
    runner = CliRunner()
    res = runner.invoke(main, ["import", str(ros2 / "twist_mux_bag"), "--twist-mux",
                               str(ros2 / "twist_mux.yaml"), "-o", str(log_path)])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(main, ["report", str(log_path), "--policy", "weighted", "--no-shapley",
                               "--format", "html", "-o", str(page)])  # fmt: skip
    assert res.exit_code == 0, res.output
    seen = _open(chromium, page.read_text(), tmp_path / "shown.html")
    assert len(seen["svgs"]) == len(load(log_path).config.effectors) + 1
    assert seen["data"]["live_policy"] == "twist_mux"


def test_the_sweep_page_renders(chromium: Browser, tmp_path: Path) -> None:
    runs, summary = synthetic_sweep()
    seen = _open(chromium, sweep_html(runs, summary), tmp_path / "sweep.html")
    assert len(seen["svgs"]) == 1 and seen["tables"] == 1
    assert seen["data"]["summary"] == summary


def test_a_real_sweep_page_renders(
    chromium: Browser, sweep_page: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    path, js = sweep_page
    seen = _open(chromium, path.read_text(), tmp_path / "sweep.html")
    assert len(seen["svgs"]) == 1 and seen["data"]["summary"] == js["summary"]


def test_the_browser_sees_a_broken_page(chromium: Browser, tmp_path: Path) -> None:
    """The checks above can fail: a script error and a fetch are both caught."""
    bad = tmp_path / "bad.html"
    bad.write_text('<img src="http://192.0.2.1/x.png"><script>console.error("boom")</script>')
    res = chromium.open(bad, "1")
    assert any("boom" in p for p in res.problems)
    assert "http://192.0.2.1/x.png" in res.requests
