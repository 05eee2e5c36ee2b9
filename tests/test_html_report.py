"""The HTML report without a browser: the same numbers as the JSON (embedded, and in every
numeric cell), self-contained, deterministic; the plot series cut from the report's own
analyses; the sweep page from plain rows."""

from __future__ import annotations

import html
import json
import math
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from analyzers import series
from analyzers.html import report_html, sweep_html
from analyzers.influence import Window
from analyzers.report import analyze_report, build_report
from bbs_replay.cli import main
from recorders.reader import load

LOGS = Path(__file__).resolve().parents[1] / "fixtures" / "logs"


class _Page(HTMLParser):
    """The page's numeric cells (with their row's attributes), embedded JSON and fetches."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[tuple[dict[str, str], str, Any]] = []
        self.fetches: list[str] = []
        self.json: dict[str, str] = {}
        self.svgs = 0
        self._row: dict[str, str] = {}
        self._script: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "tr":
            self._row = a
        if tag == "td" and "data-key" in a:
            self.cells.append((self._row, a["data-key"], json.loads(a["data-v"])))
        if tag == "svg":
            self.svgs += 1
        for key in ("src", "href"):
            if key in a and not a[key].startswith("#"):
                self.fetches.append(a[key])
        if tag == "script":
            assert a.get("type") == "application/json", "the page runs no script"
            self._script = a["id"]

    def handle_data(self, data: str) -> None:
        if self._script is not None:
            self.json[self._script] = self.json.get(self._script, "") + data

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._script = None


def parse(page: str) -> _Page:
    p = _Page()
    p.feed(page)
    return p


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return bool(a == b)


@pytest.fixture(scope="module")
def golden() -> tuple[Any, Any]:
    log = load(LOGS / "golden.mcap")
    return log, analyze_report(log, policies=["priority_wta"])


def test_analyze_report_is_build_report_with_its_analyses(golden: tuple[Any, Any]) -> None:
    log, data = golden
    assert data.report == build_report(log, policies=["priority_wta"])
    assert set(data.results) == {(e, p) for e in ("speed", "turn_rate")
                                 for p in ("weighted", "priority_wta")}  # fmt: skip


def test_every_numeric_cell_is_the_json_value(golden: tuple[Any, Any]) -> None:
    log, data = golden
    rep = json.loads(json.dumps(data.report))
    p = parse(report_html(data, log))
    assert json.loads(p.json["report-data"]) == rep
    rows = {(r["effector"], r["behavior"], r["policy"]): r for r in rep["rows"]}
    seed = {(r["effector"], r["behavior"], r["policy"]): r for r in rep["seed_claim"]["rows"]}
    effs = {(r["effector"], r["policy"]): r for r in rep["effectors"]}
    checked = {"rows": 0, "seed_claim.rows": 0, "effectors": 0}
    for row, key, value in p.cells:
        table = row.get("data-table")
        if table == "rows":
            want = rows[(row["data-effector"], row["data-behavior"], row["data-policy"])][key]
        elif table == "seed_claim.rows":
            want = seed[(row["data-effector"], row["data-behavior"], row["data-policy"])][key]
        elif table == "effectors":
            e = effs[(row["data-effector"], row["data-policy"])]
            want = e["modes"][key.split(".")[1]] if key.startswith("modes.") else e[key]
        else:
            continue
        assert _same(value, want), (table, row, key)
        checked[table] += 1
    assert checked["rows"] == len(rep["rows"]) * 10
    assert checked["seed_claim.rows"] == len(rep["seed_claim"]["rows"]) * 7
    assert checked["effectors"] == len(rep["effectors"]) * 11


def test_the_page_fetches_nothing_and_is_the_same_every_time(golden: tuple[Any, Any]) -> None:
    log, data = golden
    page = report_html(data, log)
    p = parse(page)
    assert p.fetches == []
    assert not re.search(r"url\((?!#)", page) and "@import" not in page  # only url(#id)
    assert p.svgs == 3  # two effectors' figures and the seed claim's
    assert report_html(data, log) == page
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids)), "element ids are unique across the inline SVGs"


def test_influence_bins_average_to_the_weight_share(golden: tuple[Any, Any]) -> None:
    log, data = golden
    rows = {(r["effector"], r["behavior"], r["policy"]): r for r in data.report["rows"]}
    for (eff, pol), ei in data.results.items():
        b = series.influence_bins(ei.tw, data.window, int(log.start_ns), 37)
        assert b.ticks.sum() == rows[(eff, b.behaviors[0], pol)]["ticks"]
        busy = b.ticks > 0
        assert np.allclose(b.share[:, busy].sum(axis=0) + b.idle[busy], 1.0)
        mean = (b.share * b.ticks).sum(axis=1) / b.ticks.sum()
        for j, name in enumerate(b.behaviors):
            assert mean[j] == pytest.approx(rows[(eff, name, pol)]["weight_share"], abs=1e-12)


def test_override_spans_follow_the_winners() -> None:
    t = np.array([0, 10, 20, 30, 40, 50]) * 10**8  # s: 0, 1, ..., 5
    winners = [None, "a", "a", None, "b", "b"]
    spans = series.override_spans(t, winners, Window(0, 6 * 10**9), 0)
    assert [(s.start_s, s.end_s, s.behavior) for s in spans] == [(1.0, 3.0, "a"), (4.0, 6.0, "b")]
    spans = series.override_spans(t, winners, Window(15 * 10**8, 45 * 10**8), 0)
    assert [(s.start_s, s.end_s, s.behavior) for s in spans] == [(2.0, 3.0, "a"), (4.0, 4.5, "b")]


def test_decimate_keeps_the_envelope() -> None:
    t = np.arange(100_000) / 1000.0
    v = np.sin(t)
    v[54_321] = 9.0  # a one-tick spike survives
    d = series.decimate(series.Series(t, v), 2000)
    assert len(d.t_s) <= 2000 and np.all(np.diff(d.t_s) > 0)
    assert d.value.max() == 9.0 and d.value.min() == v.min()
    assert d.t_s[0] == t[0] and d.t_s[-1] == t[-1]


def _svg_texts(svg: str) -> list[tuple[str, float, float]]:
    return sorted((html.unescape(t), round(float(x), 1), round(float(y), 1)) for x, y, t in
                  re.findall(r'<text [^>]*x="([-\d.]+)" y="([-\d.]+)"[^>]*>([^<]*)</text>', svg))


@pytest.mark.parametrize("scale", ["linear", "log", "log, mathtext"])
def test_plain_axes_and_legends_draw_what_matplotlib_would(scale: str) -> None:
    """The page's ticks, axis labels and legends are plain artists (the axes' own cost a
    third of the drawing): the same texts at the same places (a tenth of a pixel) as the
    axes and legend of matplotlib draw them, tick lines and grid lines included."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import PercentFormatter

    from analyzers import html as page

    def draw(plain: bool) -> str:
        with page._style("t"):
            fig = page._figure(8.0, 4.0)
            top, low = fig.subplots(2, 1, sharex=True)
            x = np.linspace(0.3, 80.0, 50)
            top.plot(x, np.sin(x) - 0.4, label="a line")  # negative ticks: a Unicode minus
            top.broken_barh([(10.0, 5.0)], (0, 1), transform=top.get_xaxis_transform(),
                            color="#4e79a7", alpha=0.3, lw=0, label="a span")  # fmt: skip
            top.set_ylabel("value (m/s)")
            if scale != "linear":
                top.set_xscale("log")
            if scale == "log":
                page._log_ticks(top, [0.3, 80.0])  # the page's: plain labels
            # else the log axis's own mathtext labels, which _plain_axes leaves to the axis
            low.stackplot(x, [np.full(50, 0.25), np.full(50, 0.75)], labels=["b", "c"], lw=0)
            low.set_ylim(0, 1)
            low.yaxis.set_major_formatter(PercentFormatter(1.0))
            low.set_xlabel("time (s)")
            low.set_ylabel("share")
            marks = [Line2D([], [], ls="", marker="v", color="#444", label="marks")]
            if plain:
                page._plain_legend(top, 1.01)
                page._plain_legend(low, 1.01, title="behavior", title_fontsize=8.5)
                page._plain_legend(low, 1.03, handles=marks, title="a wider title")
                page._plain_axes(top, xlabels=False)
                page._plain_axes(low, grid=False)
            else:
                top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
                leg = low.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), title="behavior",
                                 title_fontsize=8.5)
                low.add_artist(leg)
                low.legend(handles=marks, loc="upper left", bbox_to_anchor=(1.03, 1.0),
                           title="a wider title")  # fmt: skip
                low.grid(False)
            return page._svg(fig, "test", "t")

    plain, axes = draw(True), draw(False)
    texts = _svg_texts(axes)
    assert any("\u2212" in t for t, _, _ in texts)  # the axis's own formatter
    assert len(texts) > 15 and _svg_texts(plain) == texts
    assert plain.count("<use ") == axes.count("<use ")  # tick marks


def test_a_log_without_world_or_mission(tmp_path: Path) -> None:
    """The synthetic agent's log: no canal, no mission, no legs, effector units unknown."""
    log = load(LOGS / "synthetic.mcap")
    page = report_html(analyze_report(log), log)
    assert "The log holds no mission metrics." in page
    assert parse(page).svgs >= 2


def test_bbs_report_format_html(tmp_path: Path) -> None:
    out, js = tmp_path / "r.html", tmp_path / "r.json"
    log = str(LOGS / "golden.mcap")
    runner = CliRunner()
    res = runner.invoke(main, ["report", log, "--policy", "priority_wta", "--format", "html",
                               "-o", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(main, ["report", log, "--policy", "priority_wta", "--format", "json",
                               "-o", str(js)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert json.loads(parse(out.read_text()).json["report-data"]) == json.loads(js.read_text())
    res = runner.invoke(main, ["report", log, "--format", "html", "-o",
                               str(tmp_path / "nowhere" / "r.html")])  # fmt: skip
    assert res.exit_code != 0 and "no such directory" in res.output
    assert "Traceback" not in res.output


# -- the sweep page ------------------------------------------------------------------------


def _wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, c - h), min(1.0, c + h)


def synthetic_sweep(seeds: int = 12) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Run rows (keys of analyzers.html.RUN_KEYS) of a made-up sweep, and its summary rows
    (SUMMARY_KEYS), computed here by hand."""
    rng = np.random.default_rng(5)
    runs: list[dict[str, Any]] = []
    cells = [("weighted", "priority_high=40", 0.5), ("weighted", "priority_high=80", 0.95),
             ("priority_wta", "priority_high=40", 0.8), ("priority_wta", "priority_high=80", 0.7),
             ("plain_mean", "priority_high=80", 0.0)]  # fmt: skip
    for pol, setting, p_ok in cells:
        for seed in range(seeds):
            ok = bool(rng.random() < p_ok)
            docked = ok or bool(rng.random() < 0.3)
            runs.append({
                "policy": pol, "setting": setting, "seed": seed, "success": ok,
                "docked": docked, "collisions": 0 if ok else int(rng.integers(0, 3)),
                "time_to_finish_s": float(118 + rng.gamma(2.0, 3.0)) if docked else None,
                "min_clearance_m": float(max(0.0, rng.normal(0.6 if ok else 0.1, 0.2))),
                "buoys_passed": 7 if ok else int(rng.integers(3, 8)),
                "error": None if (pol, seed) != ("priority_wta", 3) else "worker died",
            })  # fmt: skip
    summary = []
    for pol, setting, _ in cells:
        mine = [r for r in runs if (r["policy"], r["setting"]) == (pol, setting)]
        ok = [r for r in mine if r["error"] is None]
        k = sum(r["success"] for r in ok)
        lo, hi = _wilson(k, len(ok))
        fin = sorted(r["time_to_finish_s"] for r in ok if r["time_to_finish_s"] is not None)
        summary.append({
            "policy": pol, "setting": setting, "runs": len(mine), "errors": len(mine) - len(ok),
            "successes": k, "success_rate": k / len(ok), "success_lo": lo, "success_hi": hi,
            "collision_runs": sum(1 for r in ok if r["collisions"]),
            "docked": sum(1 for r in ok if r["docked"]),
            "finish_median_s": float(np.median(fin)) if fin else None,
            "finish_q1_s": float(np.quantile(fin, 0.25)) if fin else None,
            "finish_q3_s": float(np.quantile(fin, 0.75)) if fin else None,
            "min_clearance_m": min(r["min_clearance_m"] for r in ok),
        })  # fmt: skip
    return runs, summary


def test_the_sweep_page_shows_the_rows_it_is_given() -> None:
    runs, summary = synthetic_sweep()
    page = sweep_html(runs, summary, about=[("scenario", "default"), ("seeds", "0-11")])
    p = parse(page)
    assert p.fetches == [] and p.svgs == 1
    assert json.loads(p.json["sweep-data"]) == {"summary": summary, "runs": runs}
    by = {(r["policy"], r["setting"]): r for r in summary}
    n = 0
    for row, key, value in p.cells:
        assert row["data-table"] == "summary"
        assert _same(value, by[(row["data-policy"], row["data-setting"])][key])
        n += 1
    assert n == len(summary) * 8
    assert "2 with an error" in page and "(1 err)" in page  # seed 3 of both priority_wta cells
    assert sweep_html(runs, summary) == sweep_html(runs, summary)


def test_bbs_sweep_format_html(sweep_page: tuple[Path, dict[str, Any]]) -> None:
    path, js = sweep_page
    page = path.read_text()
    p = parse(page)
    data = json.loads(p.json["sweep-data"])
    assert data["summary"] == js["summary"]
    assert [(r["policy"], r["seed"]) for r in data["runs"]] == [
        ("weighted", 0), ("weighted", 1), ("priority_wta", 0), ("priority_wta", 1)]
    assert p.svgs == 1 and p.fetches == [] and page.isascii()
