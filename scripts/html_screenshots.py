"""Screenshots of the HTML pages for docs/images/ (headless Chromium, as the tests use it).

    python scripts/html_screenshots.py [--out docs/images] [--height 1700] [--sweep DIR]

- ``report-html.png``: ``bbs report`` of the default scenario (seed 0, the demo's log) with
  ``--policy priority_wta``, the top of the page;
- ``sweep-html.png``: ``DIR/summary.html`` of a sweep run with ``--format html`` (the docs'
  image: ``bbs sweep --seeds 0-7 --policy weighted --policy priority_wta --policy plain_mean
  --set behaviors.avoid_obstacle.priority_high=40,80 -o DIR --format html``), or without
  ``--sweep`` the page of the tests' synthetic rows.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from browser import Browser  # noqa: E402
from test_html_report import synthetic_sweep  # noqa: E402

from analyzers.html import report_html, sweep_html  # noqa: E402
from analyzers.report import analyze_report  # noqa: E402
from bbs_replay import MemorySink  # noqa: E402
from bbs_replay.runlog import from_memory  # noqa: E402
from bbs_replay.sim import load_scenario, simulate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    ap.add_argument("--height", type=int, default=1700, help="top pixels of the report page")
    ap.add_argument("--sweep", type=Path, default=None, help="a sweep folder with summary.html")
    args = ap.parse_args()
    sink = MemorySink()
    simulate(load_scenario("default"), seed=0, sinks=[sink])
    log = from_memory(sink)
    data = analyze_report(log, policies=["priority_wta"])
    data.report["log"] = "run.mcap"
    if args.sweep is not None:
        sweep = (args.sweep / "summary.html").read_text()
    else:
        runs, summary = synthetic_sweep()
        sweep = sweep_html(runs, summary, title="Sweep summary (synthetic rows)",
                           about=[("rows", "made up by tests/test_html_report.py")])
    pages = {
        "report-html.png": (report_html(data, log), args.height),
        "sweep-html.png": (sweep, None),
    }
    with tempfile.TemporaryDirectory() as tmp, Browser(width=1200) as b:
        for name, (page, height) in pages.items():
            path = Path(tmp) / (name[:-4] + ".html")
            path.write_text(page, encoding="utf-8")
            res = b.open(path, "1", screenshot=args.out / name, max_height=height)
            if res.problems:
                raise SystemExit(f"{name}: {res.problems}")
            print(f"wrote {args.out / name}")


if __name__ == "__main__":
    main()
