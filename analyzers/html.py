"""The report as one self-contained HTML page: inline CSS, plots as inline SVG (matplotlib),
no script and nothing fetched at view time, so it opens from disk, offline, anywhere.

    from analyzers.report import analyze_report
    from analyzers.html import report_html, sweep_html
    page = report_html(analyze_report(log, policies=["priority_wta"]), log)

The numbers are the report's (:func:`analyzers.report.build_report`, the JSON of
``bbs report``): the tables format its rows with the text renderer's columns, every numeric
cell carries its JSON value (``data-key``, ``data-v``), and the whole report is embedded as
JSON (``<script type="application/json" id="report-data">``, inert). The plots are cut from
the per-tick analyses the report averages (:mod:`analyzers.series`).

:func:`sweep_html` renders a sweep summary from plain rows (keys: :data:`RUN_KEYS`,
:data:`SUMMARY_KEYS`).
"""

from __future__ import annotations

import html
import io
import json
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from bbs_replay import __version__
from bbs_replay.runlog import RunLog, nulls_for_non_finite
from bbs_replay.worlds.canal import EFFECTOR_UNITS

from . import series
from .render import EFFECTOR_COLS, INFLUENCE_COLS, LEGEND, MODE_COLS, fmt_value, num, pct
from .report import ReportData

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: the keys :func:`sweep_html` reads from each run row (one per run; missing keys are None)
RUN_KEYS = ("policy", "setting", "seed", "success", "time_to_finish_s", "min_clearance_m",
            "collisions", "docked", "buoys_passed", "error")  # fmt: skip
#: the keys it reads from each summary row (one per policy and setting, as
#: ``bbs sweep --format json`` gives them; ``success_lo``/``success_hi`` the 95% Wilson
#: interval of ``success_rate``)
SUMMARY_KEYS = ("policy", "setting", "runs", "errors", "successes", "success_rate",
                "success_lo", "success_hi", "collision_runs", "docked", "finish_median_s",
                "finish_q1_s", "finish_q3_s", "min_clearance_m")  # fmt: skip

#: at most this many points per plotted line (min/max envelope beyond)
MAX_POINTS = 2400
#: time bins of the stacked influence plots
INFLUENCE_BINS = 150

_PALETTE = ("#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#b07aa1", "#76b7b2", "#edc948",
            "#9c755f", "#ff9da7", "#bab0ac")  # fmt: skip  (Tableau 10: behaviors)
_POLICY_COLORS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2")
_LIVE_COLOR = "#222222"
_IDLE_COLOR = "#dcdcdc"
_SEED_MARKERS = {"consume_once": "v", "weighted_accumulate": "s", "weighted": "o"}

_RC: dict[str, Any] = {
    "svg.fonttype": "none",  # text stays text: smaller, selectable, the page's font
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans"],
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#e6e6e6",
    "grid.linewidth": 0.6,
    "legend.fontsize": 8.5,
    "legend.frameon": False,
    "xtick.labelsize": 8.5,
    "ytick.labelsize": 8.5,
    "path.simplify": True,
}

_CSS = """
:root{--fg:#1d232a;--muted:#5b6470;--line:#e3e6ea;--head:#f1f3f5}
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;
color:var(--fg);margin:0;background:#eef0f3}
main{max-width:1120px;margin:0 auto;padding:22px 30px 40px;background:#fff;min-height:100vh}
h1{font-size:21px;margin:0 0 6px}
h2{font-size:17px;margin:30px 0 8px;border-bottom:1px solid var(--line);padding-bottom:4px}
h3{font-size:14.5px;margin:18px 0 6px}
.meta{display:grid;grid-template-columns:max-content 1fr;gap:1px 16px;color:var(--muted);
font-size:13px;margin:6px 0 0}
.meta dt{font-weight:600;color:var(--fg)}.meta dd{margin:0}
.chips{display:flex;flex-wrap:wrap;gap:8px;margin:8px 0}
.chip{border:1px solid var(--line);border-radius:6px;padding:4px 10px;background:#fafbfc}
.chip b{display:block;font-size:11px;font-weight:600;color:var(--muted);text-transform:uppercase;
letter-spacing:.03em}
.chip.good{border-color:#9fd3a8;background:#f1faf2}.chip.bad{border-color:#f1a9a0;background:#fdf1ef}
table{border-collapse:collapse;font-variant-numeric:tabular-nums;margin:6px 0 14px;font-size:12.5px}
th,td{padding:3px 9px;border-bottom:1px solid #eceef1;text-align:left;white-space:nowrap}
th{background:var(--head);font-weight:600}
td.num,th.num{text-align:right}
tr.sep td{border-top:1px solid #c9ced4}
.wrap{overflow-x:auto}
figure{margin:6px 0 10px}figure svg{width:100%;height:auto;display:block}
figcaption{color:var(--muted);font-size:12.5px;margin-top:2px}
.sw{display:inline-block;width:10px;height:10px;border-radius:2px;margin-right:6px}
.warn{background:#fff4e5;border-left:4px solid #f0a020;padding:6px 10px;margin:10px 0}
ul.notes li{margin:2px 0}
.legend{color:var(--muted);font-size:12.5px}
footer{color:var(--muted);font-size:12px;margin-top:28px;border-top:1px solid var(--line);
padding-top:8px}
"""

Cell = tuple[str, str | None, Any]  # (text, JSON key or None, JSON value)


# -- page pieces ------------------------------------------------------------------------


def _e(s: Any) -> str:
    return html.escape(str(s), quote=True)


def _json_script(element_id: str, obj: Any) -> str:
    text = json.dumps(nulls_for_non_finite(obj), separators=(",", ":")).replace("</", "<\\/")
    return f'<script type="application/json" id="{element_id}">{text}</script>'


def _td(cell: Cell, numeric: bool) -> str:
    text, key, value = cell
    attrs = ' class="num"' if numeric else ""
    if key is not None:
        attrs += f' data-key="{_e(key)}" data-v="{_e(json.dumps(nulls_for_non_finite(value)))}"'
    return f"<td{attrs}>{text}</td>"


def _table(header: Sequence[str], rows: Sequence[Sequence[Cell]], numeric: Sequence[bool],
           *, row_attrs: Sequence[str] | None = None, table_class: str = "") -> str:  # fmt: skip
    head = "".join(f'<th{" class=num" if n else ""}>{_e(h)}</th>'
                   for h, n in zip(header, numeric, strict=True))  # fmt: skip
    body = []
    for i, r in enumerate(rows):
        attrs = row_attrs[i] if row_attrs else ""
        cells = "".join(_td(c, n) for c, n in zip(r, numeric, strict=True))
        body.append(f"<tr{attrs}>{cells}</tr>")
    cls = f' class="{table_class}"' if table_class else ""
    return (f'<div class="wrap"><table{cls}><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(body)}</tbody></table></div>')  # fmt: skip


def _swatch(color: str) -> str:
    return f'<span class="sw" style="background:{color}"></span>'


def _page(title: str, body: Sequence[str]) -> str:
    """The whole document, in ASCII (anything else as character references), so it reads
    the same whatever encoding it is saved or served in."""
    return _ascii(
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width,initial-scale=1">'
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body><main>"
        + "\n".join(body)
        + f"<footer>written by bbs-replay {_e(__version__)}; self-contained: opens offline."
        "</footer></main></body></html>\n"
    )


def _ascii(text: str) -> str:
    return text.encode("ascii", "xmlcharrefreplace").decode("ascii")


# -- plots ------------------------------------------------------------------------------


@contextmanager
def _style(salt: str) -> Iterator[None]:
    import matplotlib as mpl

    with mpl.rc_context():
        params = cast(Any, mpl.rcParams)  # typed by literal key names
        for key, value in _RC.items():
            params[key] = value
        params["svg.hashsalt"] = salt  # stable ids, unique to each figure of a page
        yield


def _figure(width_in: float, height_in: float, *, left: float = 0.75, right: float = 2.0,
            top: float = 0.3, bottom: float = 0.5, hspace: float = 0.45,
            wspace: float = 0.25) -> Figure:  # fmt: skip
    """A figure with fixed margins in inches (``right`` leaves room for legends): a layout
    engine would cost more than drawing the figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in))
    fig.subplots_adjust(left=left / width_in, right=1 - right / width_in,
                        top=1 - top / height_in, bottom=bottom / height_in,
                        hspace=hspace, wspace=wspace)  # fmt: skip
    return fig


def _svg(fig: Figure, label: str, prefix: str) -> str:
    """The figure as inline SVG that scales with the page; its ids start with ``prefix``."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    # matplotlib numbers its ids per figure (figure_1, axes_1, ...): make them the page's own
    for attr in (' id="', "url(#", 'href="#'):
        text = text.replace(attr, f"{attr}{prefix}-")
    return re.sub(r'<svg([^>]*?) width="[^"]*" height="[^"]*"',
                  rf'<svg\1 role="img" aria-label="{_e(label)}"', text, count=1)  # fmt: skip


def _ascent_descent(points: float) -> tuple[float, float]:
    """The ascent and descent of a line of text in the rc's font at ``points``, as
    matplotlib's text lays out one line (the font's typographic ascender and descender)."""
    from matplotlib.font_manager import FontProperties, findfont, get_font

    font = get_font(findfont(FontProperties(size=points)))
    os2, head = font.get_sfnt_table("OS/2"), font.get_sfnt_table("head")
    if os2 is None or head is None:
        return 0.8 * points, 0.2 * points
    em = head["unitsPerEm"]
    return os2["sTypoAscender"] * points / em, -os2["sTypoDescender"] * points / em


def _plain_axes(ax: Axes, *, grid: bool = True, xlabels: bool = True,
                ylabels: bool = True) -> None:  # fmt: skip
    """Draw ``ax``'s ticks, tick labels, axis labels and grid lines as a few plain artists
    in place of its axes' own, which build five artists per tick and measure every label at
    each draw: per axis one line of tick markers, one collection of grid lines and a text
    per label, from the axis's own locator and formatter, in the rc styles and at the
    places the axis would draw them (the y label clear of the widest tick label); an axis
    with minor ticks or mathtext labels is left to draw itself. Call it last, when the
    limits are final: nothing it adds moves them."""
    import matplotlib as mpl
    from matplotlib.collections import LineCollection
    from matplotlib.font_manager import FontProperties
    from matplotlib.lines import Line2D
    from matplotlib.markers import TICKDOWN, TICKLEFT
    from matplotlib.text import Text
    from matplotlib.textpath import text_to_path
    from matplotlib.ticker import NullLocator
    from matplotlib.transforms import ScaledTranslation

    fig = ax.get_figure(root=False)
    assert fig is not None
    rc = cast(Any, mpl.rcParams)  # typed by literal key names
    inch = fig.dpi_scale_trans
    pad = rc["axes.labelpad"]
    label_kw = {"fontsize": rc["axes.labelsize"], "color": rc["axes.labelcolor"]}
    for name, axis, show in (("x", ax.xaxis, xlabels), ("y", ax.yaxis, ylabels)):
        size, width = rc[f"{name}tick.major.size"], rc[f"{name}tick.major.width"]
        color, fontsize = rc[f"{name}tick.color"], rc[f"{name}tick.labelsize"]
        labelcolor = rc[f"{name}tick.labelcolor"]
        labelcolor = color if labelcolor == "inherit" else labelcolor
        lo, hi = sorted(axis.get_view_interval())
        scale = axis.get_transform()
        tlo, thi = scale.transform([lo, hi])
        tol = 1e-10 * abs(thi - tlo)
        locs = [float(v) for v in axis.get_major_locator()()
                if tlo - tol <= scale.transform([v])[0] <= thi + tol]  # fmt: skip
        formatter = axis.get_major_formatter()
        labels = formatter.format_ticks(locs)
        if any("$" in t for t in labels) or not isinstance(axis.get_minor_locator(),
                                                           NullLocator):  # fmt: skip
            continue  # mathtext or minor ticks (a log axis's own): the axis draws itself
        labels = labels if show else []
        axis.set_visible(False)
        prop = FontProperties(size=fontsize)
        tick_pad = size + rc[f"{name}tick.major.pad"]
        if name == "x":
            at = ax.get_xaxis_transform()
            xy = (locs, [0.0] * len(locs))
            segments = [[(v, 0.0), (v, 1.0)] for v in locs]
            text_at, va, ha = ax.get_xaxis_text1_transform(tick_pad)
        else:
            at = ax.get_yaxis_transform()
            xy = ([0.0] * len(locs), locs)
            segments = [[(0.0, v), (1.0, v)] for v in locs]
            text_at, va, ha = ax.get_yaxis_text1_transform(tick_pad)
        marker = cast(Any, TICKDOWN if name == "x" else TICKLEFT)
        fig.add_artist(Line2D(*xy, transform=at, ls="none", marker=marker, ms=size, mew=width,
                              color=color))  # fmt: skip
        if grid:  # in the axes, under its lines (axes.axisbelow "line")
            ax.add_artist(LineCollection(segments, transform=at, zorder=1.5,
                                         colors=rc["grid.color"],
                                         linewidths=rc["grid.linewidth"],
                                         linestyles=rc["grid.linestyle"]))  # fmt: skip
        for v, t in zip(locs, labels, strict=False):
            x, y = (v, 0.0) if name == "x" else (0.0, v)
            fig.add_artist(Text(x, y, t, transform=text_at, va=va, ha=ha, fontsize=fontsize,
                                color=labelcolor))  # fmt: skip
        label = axis.get_label_text()
        if name == "x":
            clear = tick_pad + sum(_ascent_descent(fontsize)) if labels else 0.0
            if label:
                fig.add_artist(Text(0.5, 0.0, label, va="top", ha="center",
                                    transform=ax.transAxes
                                    + ScaledTranslation(0, -(clear + pad) / 72, inch),
                                    **label_kw))  # fmt: skip
        elif label:
            wide = max((text_to_path.get_text_width_height_descent(t, prop, ismath=False)[0]
                        for t in labels), default=0.0)  # fmt: skip
            clear = tick_pad + wide if labels else 0.0
            fig.add_artist(Text(0.0, 0.5, label, va="bottom", ha="center", rotation=90,
                                rotation_mode="anchor", transform=ax.transAxes
                                + ScaledTranslation(-(clear + pad) / 72, 0, inch),
                                **label_kw))  # fmt: skip
        offset = formatter.get_offset() if show else ""
        if offset:  # a ScalarFormatter's common offset or exponent, where the axis puts it
            x, y, dy, va, ha = ((1.0, 0.0, -clear - 3, "top", "right") if name == "x"
                                else (0.0, 1.0, 3, "baseline", "left"))  # fmt: skip
            fig.add_artist(Text(x, y, offset, va=va, ha=ha, fontsize=fontsize,
                                color=labelcolor, transform=ax.transAxes
                                + ScaledTranslation(0, dy / 72, inch)))  # fmt: skip


def _plain_legend(ax: Axes, x: float, *, handles: Sequence[Any] | None = None,
                  title: str | None = None,
                  title_fontsize: float | None = None) -> None:  # fmt: skip
    """A legend of ``ax``'s labelled artists (or ``handles``) to the right of it, its top
    left corner at ``(x, 1)`` in axes coordinates, as plain artists: the places and sizes of
    ``ax.legend(loc="upper left", bbox_to_anchor=(x, 1.0))`` with the rc's legend styles and
    no frame, without the boxes a legend packs and measures at each draw. Lines (their
    width, style and marker) and filled collections (their face) are drawn as the legend
    draws them; a title is centred over the entries."""
    import matplotlib as mpl
    from matplotlib.collections import Collection
    from matplotlib.font_manager import FontProperties
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle
    from matplotlib.text import Text
    from matplotlib.textpath import text_to_path
    from matplotlib.transforms import Affine2D, ScaledTranslation

    fig = ax.get_figure(root=False)
    assert fig is not None
    rc = cast(Any, mpl.rcParams)  # typed by literal key names
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    else:
        labels = [h.get_label() for h in handles]
    size = rc["legend.fontsize"]
    title_size = title_fontsize or rc["legend.title_fontsize"] or rc["font.size"]

    def width(text: str, points: float) -> float:
        w, _, _ = text_to_path.get_text_width_height_descent(text, FontProperties(size=points),
                                                             ismath=False)  # fmt: skip
        return w

    pad = (rc["legend.borderaxespad"] + rc["legend.borderpad"]) * size
    sep = rc["legend.labelspacing"] * size
    hlen, hhigh = rc["legend.handlelength"] * size, rc["legend.handleheight"] * size
    textpad = rc["legend.handletextpad"] * size
    color = rc["text.color"]
    # points from the anchor (y up), evaluated at draw time like the axes' own transforms
    at = (Affine2D().scale(1 / 72) + fig.dpi_scale_trans
          + ScaledTranslation(x, 1.0, cast(Any, ax.transAxes)))  # fmt: skip
    rows_w = hlen + textpad + max((width(t, size) for t in labels), default=0.0)
    top, left = pad, pad  # below and right of the anchor
    if title:
        a, d = _ascent_descent(title_size)
        title_w = width(title, title_size)
        inner = max(rows_w, title_w)
        fig.add_artist(Text(pad + (inner - title_w) / 2, -(top + a), title, transform=at,
                            fontsize=title_size, va="baseline", ha="left", color=color))
        top += a + d + sep
        left = pad + (inner - rows_w) / 2
    a, d = _ascent_descent(size)
    for i, (h, t) in enumerate(zip(handles, labels, strict=True)):
        y = -(top + i * (a + d + sep) + a)  # the row's baseline
        if isinstance(h, Line2D):
            mid = y + hhigh / 2
            if h.get_linestyle() not in ("None", "none", "", " "):
                line = Line2D([left, left + hlen], [mid, mid])
                line.update_from(h)
                line.set_marker("None")
                line.set_transform(at)
                line.set_clip_on(False)  # update_from copied the axes' clip
                fig.add_artist(line)
            if h.get_marker() not in ("None", "none", "", " ", None):
                mark = Line2D([left + hlen / 2], [mid])
                mark.update_from(h)
                mark.set_linestyle("None")
                mark.set_transform(at)
                mark.set_clip_on(False)
                fig.add_artist(mark)
        elif isinstance(h, Collection):
            face = h.get_facecolor()
            fig.add_artist(Rectangle((left, y), hlen, hhigh, lw=0, transform=at,
                                     facecolor=face[0] if len(face) else "none",
                                     alpha=h.get_alpha()))  # fmt: skip
        fig.add_artist(Text(left + hlen + textpad, y, t, transform=at, fontsize=size,
                            va="baseline", ha="left", color=color))  # fmt: skip


def _colors(names: Sequence[str]) -> dict[str, str]:
    return {b: _PALETTE[i % len(_PALETTE)] for i, b in enumerate(sorted(set(names)))}


def _percent_axis(ax: Axes) -> None:
    from matplotlib.ticker import PercentFormatter

    ax.yaxis.set_major_formatter(PercentFormatter(1.0))


def _effector_figure(data: ReportData, log: RunLog, eff: str, colors: Mapping[str, str],
                     unit: str, k: int) -> str:  # fmt: skip
    from matplotlib.ticker import FixedLocator

    rep, win = data.report, data.window
    start = int(log.start_ns)
    policies = [p for p in rep["policies"] if (eff, p) in data.results]
    heights = [2.5] + [1.05] * len(policies)
    with _style(f"bbs-{k}"):
        fig = _figure(10.5, sum(heights) + 0.3 * len(heights) + 0.5, top=0.3, bottom=0.5,
                      right=2.2, hspace=0.45)  # fmt: skip
        axes = fig.subplots(len(heights), 1, sharex=True,
                            gridspec_kw={"height_ratios": heights})  # fmt: skip
        axes = np.atleast_1d(axes)
        ax = axes[0]
        spans = series.logged_overrides(log, eff, win)
        for b in sorted({s.behavior for s in spans}):
            mine = [(s.start_s, s.end_s - s.start_s) for s in spans if s.behavior == b]
            ax.broken_barh(mine, (0, 1), transform=ax.get_xaxis_transform(),
                           color=colors.get(b, "#999"), alpha=0.3, lw=0,
                           label=f"override: {b}")  # fmt: skip
        live = series.decimate(series.logged_output(log, eff, win), MAX_POINTS)
        # the live line on top: a re-fused line shows where it differs
        ax.step(live.t_s, live.value, where="post", color=_LIVE_COLOR, lw=1.4, zorder=3,
                label=f"live: {rep['live_policy']}")  # fmt: skip
        for i, p in enumerate(x for x in policies if x != rep["live_policy"]):
            s = series.decimate(series.policy_output(data.results[(eff, p)].tw, win, start),
                                MAX_POINTS)  # fmt: skip
            ax.step(s.t_s, s.value, where="post", lw=1.0, alpha=0.9,
                    color=_POLICY_COLORS[i % len(_POLICY_COLORS)], label=f"re-fused: {p}")
        spec = log.config.effectors.get(eff)
        bounds = [] if spec is None else [b for b in (spec.lo, spec.hi) if math.isfinite(b)]
        for bound in bounds:
            ax.axhline(bound, color="#888", lw=0.8, ls=":")
        ax.set_ylabel(f"{eff} ({unit})")
        note = " (dotted: the effector's range)" if bounds else ""
        ax.set_title(f"{eff}: output over time{note}", loc="left",
                     y=1.0)  # a fixed title position: no layout pass to place it
        _plain_legend(ax, 1.01)
        for ax, p in zip(axes[1:], policies, strict=True):
            tw = data.results[(eff, p)].tw
            bins = series.influence_bins(tw, win, start, INFLUENCE_BINS)
            x = np.append(bins.edges_s[:-1], bins.edges_s[-1])
            ys = [np.append(r, r[-1]) for r in bins.share] + [np.append(bins.idle, bins.idle[-1])]
            ax.stackplot(x, ys, step="post", lw=0,
                         colors=[colors[n] for n in bins.behaviors] + [_IDLE_COLOR],
                         labels=[*bins.behaviors, "idle (nobody)"])  # fmt: skip
            ax.set_ylim(0, 1)
            ax.yaxis.set_major_locator(FixedLocator([0, 0.5, 1]))
            _percent_axis(ax)
            tag = "live" if p == rep["live_policy"] else "re-fused"
            ax.set_title(f"share of the output under {p} ({tag}; attribution: "
                         f"{tw.attribution or 'generic'})", loc="left", y=1.0)  # fmt: skip
            ax.set_ylabel("share")
            if ax is axes[1]:
                _plain_legend(ax, 1.01, title="behavior", title_fontsize=8.5)
        axes[-1].set_xlabel("time since log start (s)")
        axes[-1].set_xlim(win.start_ns / 1e9 - start / 1e9, (win.end_ns - start) / 1e9)
        for i, ax in enumerate(axes):
            _plain_axes(ax, grid=i == 0, xlabels=i == len(axes) - 1)
        return _svg(fig, f"{eff}: outputs and influence over time", f"bbs{k}")


def _log_ticks(ax: Axes, values: Sequence[float]) -> None:
    """Plain tick labels (0.5, 1, 2, 5, 10, ...) on a log axis, no minor ticks."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    lo, hi = min(values) / 1.6, max(values) * 1.6
    ticks = [m * 10.0**e for e in range(-3, 5) for m in (1, 2, 5) if lo <= m * 10.0**e <= hi]
    ax.set_xlim(lo, hi)
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))


def _seed_figure(sc: Mapping[str, Any], colors: Mapping[str, str], k: int) -> str:
    rows = sc["rows"]
    effs = list(dict.fromkeys(r["effector"] for r in rows))
    with _style(f"bbs-{k}"):
        fig = _figure(10.5, 3.4, top=0.3, bottom=0.55, wspace=0.12)
        axes = np.atleast_1d(fig.subplots(1, len(effs), sharey=True))
        for ax, eff in zip(axes, effs, strict=True):
            mine = [r for r in rows if r["effector"] == eff and r["vote_rate_hz"]]
            stems: list[tuple[float, float, float, str]] = []
            for b in dict.fromkeys(r["behavior"] for r in mine):
                ys = [r["weight_share"] for r in mine if r["behavior"] == b]
                x = next(r["vote_rate_hz"] for r in mine if r["behavior"] == b)
                stems.append((x, min(ys), max(ys), colors.get(b, "#999")))
                ax.annotate(b, (x, max(ys)), xytext=(4, 3), textcoords="offset points",
                            fontsize=8, color=colors.get(b, "#555"))  # fmt: skip
            if stems:  # one collection per kind of mark: cheaper to draw than one per point
                xs, lo, hi, cs = zip(*stems, strict=True)
                ax.vlines(xs, lo, hi, colors=cs, lw=1.0)
            for p, m in _SEED_MARKERS.items():
                pts = [r for r in mine if r["policy"] == p]
                ax.scatter([r["vote_rate_hz"] for r in pts], [r["weight_share"] for r in pts],
                           marker=m, s=30, zorder=3, edgecolors="white", lw=0.5,
                           color=[colors.get(r["behavior"], "#999") for r in pts])
            rate = next((r["effector_rate_hz"] for r in rows if r["effector"] == eff), None)
            if rate:
                ax.axvline(rate, color="#888", lw=0.8, ls="--")
                ax.annotate(f"effector {rate:g} Hz", (rate, 1.0),
                            xycoords=("data", "axes fraction"), xytext=(-3, -10),
                            textcoords="offset points", fontsize=8, color="#666",
                            ha="right")  # fmt: skip
            ax.set_xscale("log")
            _log_ticks(ax, [r["vote_rate_hz"] for r in mine] + ([rate] if rate else []))
            ax.set_xlabel("vote rate (votes/s, log scale)")
            ax.set_title(eff, loc="left", y=1.0)
            _percent_axis(ax)
        axes[0].set_ylabel("weight share")
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], ls="", marker=m, color="#444", label=p)
                   for p, m in _SEED_MARKERS.items()]  # fmt: skip
        _plain_legend(axes[-1], 1.03, handles=handles, title="live-set rule",
                      title_fontsize=8.5)
        for i, ax in enumerate(axes):
            _plain_axes(ax, ylabels=i == 0)
        return _svg(fig, "weight share against vote rate", f"bbs{k}")


# -- the report page ----------------------------------------------------------------------


def _unit_of(log: RunLog, eff: str) -> str:
    """The canal's effectors have known units; any other log's are the effector's own."""
    return EFFECTOR_UNITS.get(eff, "output") if log.world else "output"


def _header(rep: Mapping[str, Any], log: RunLog) -> list[str]:
    cfg = log.config
    w = rep["window"]
    scen = next((ln.lstrip("# ").strip() for ln in cfg.scenario.splitlines() if ln.strip()), "")
    also = rep["policies"][1:]
    refused = f"; re-fused: {', '.join(also)}" if also else ""
    sup = "on" if cfg.supersede else "off"
    items = [
        ("log", rep.get("log") or "(in memory)"),
        ("scenario", scen or "-"),
        ("live policy", f"{rep['live_policy']}{refused}"),
        ("window", f"{w['start_s']:.2f} s to {w['end_s']:.2f} s ({w['duration_s']:.2f} s)"),
        ("run", f"seed {cfg.seed}, p_max {cfg.p_max:g}, supersede {sup}, clock {cfg.clock}, "
                f"written by bbs-replay {cfg.package_version}"),
        ("counts", f"{log.votes.height:,} votes, {log.outputs.height:,} outputs, "
                   f"{log.events.height:,} events"),
    ]  # fmt: skip
    meta = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in items)
    out = [f"<h1>Behavior influence report{': ' + _e(rep['log']) if rep.get('log') else ''}</h1>",
           f'<dl class="meta">{meta}</dl>']  # fmt: skip
    if rep.get("recovered"):
        out.append('<p class="warn">The log was recovered from a file whose writer died: '
                   f"{_e(log.recovery_note)}</p>")  # fmt: skip
    return out


_UNITS = (("_mps", " m/s"), ("_s", " s"), ("_m", " m"))


def _mission(rep: Mapping[str, Any]) -> list[str]:
    m = rep.get("mission")
    out = ["<h2>Mission</h2>"]
    if not m:
        return [*out, "<p>The log holds no mission metrics.</p>"]
    chips = []
    m = dict(m)
    if "buoys_passed" in m and "buoys_total" in m:
        ok = m["buoys_passed"] == m["buoys_total"]
        chips.append(("buoys passed", f"{m.pop('buoys_passed')}/{m.pop('buoys_total')}", ok))
    for k, v in m.items():
        label, unit = k, ""
        for suf, u in _UNITS:
            if k.endswith(suf):
                label, unit = k[: -len(suf)], u
                break
        good = {"collisions": v == 0, "docked": v is True, "buoys_missed": v == 0}.get(k)
        text = ("yes" if v else "no") if isinstance(v, bool) else fmt_value(v) + unit
        chips.append((label.replace("_", " "), text, good))
    html_chips = "".join(
        f'<div class="chip{"" if g is None else (" good" if g else " bad")}"><b>{_e(k)}</b>'
        f"{_e(v)}</div>" for k, v, g in chips)  # fmt: skip
    return [*out, f'<div class="chips">{html_chips}</div>']


def _cols_cells(item: Mapping[str, Any], cols: Sequence[tuple[str, str, Callable[[Any], str]]],
                colors: Mapping[str, str]) -> list[Cell]:  # fmt: skip
    cells: list[Cell] = []
    for key, _, fmt in cols:
        v = item.get(key)
        if key == "behavior":
            cells.append((_swatch(colors.get(str(v), "#999")) + _e(v), None, v))
        elif key in ("policy", "effector"):
            cells.append((_e(v), None, v))
        else:
            cells.append((_e(fmt(v)), key, v))
    return cells


def _influence_table(rep: Mapping[str, Any], eff: str, colors: Mapping[str, str]) -> str:
    cols: list[tuple[str, str, Callable[[Any], str]]] = [("policy", "policy", str),
                                                         *INFLUENCE_COLS]
    rows, attrs = [], []
    prev = None
    for r in rep["rows"]:
        if r["effector"] != eff:
            continue
        rows.append(_cols_cells(r, cols, colors))
        sep = ' class="sep"' if prev is not None and r["policy"] != prev else ""
        attrs.append(f'{sep} data-table="rows" data-effector="{_e(eff)}" '
                     f'data-behavior="{_e(r["behavior"])}" data-policy="{_e(r["policy"])}"')
        prev = r["policy"]
    if not rows:
        return "<p>No votes on this effector.</p>"
    numeric = [k not in ("behavior", "policy", "effector") for k, _, _ in cols]
    return _table([h for _, h, _ in cols], rows, numeric, row_attrs=attrs)


def _effectors_table(rep: Mapping[str, Any]) -> str:
    cols: list[tuple[str, str, Callable[[Any], str]]] = [
        *EFFECTOR_COLS, *(c for c in MODE_COLS if c[0] not in ("effector", "policy"))]
    rows, attrs = [], []
    for e in rep["effectors"]:
        item = {**e, **{k.lower(): v for k, v in e["modes"].items()}}
        cells = _cols_cells(item, cols, {})
        cells = [(t, f"modes.{k.upper()}" if k in ("fused", "override", "fallback") else k, v)
                 if k is not None else (t, k, v) for t, k, v in cells]  # fmt: skip
        rows.append(cells)
        attrs.append(f' data-table="effectors" data-effector="{_e(e["effector"])}" '
                     f'data-policy="{_e(e["policy"])}"')  # fmt: skip
    numeric = [k not in ("policy", "effector") for k, _, _ in cols]
    return _table([h for _, h, _ in cols], rows, numeric, row_attrs=attrs)


def _legs_table(rep: Mapping[str, Any], colors: Mapping[str, str]) -> list[str]:
    legs = rep.get("legs") or []
    out = ["<h2>Legs: who was in control</h2>"]
    if not legs:
        return [*out, f"<p>{_e(rep.get('legs_source') or 'The log holds no leg information.')}</p>"]
    effs = list(dict.fromkeys(r["effector"] for r in legs))
    by_leg: dict[int, dict[str, Any]] = {}
    for r in legs:
        d = by_leg.setdefault(r["leg"], {"label": r["label"], "start": r["start_s"],
                                         "end": r["end_s"]})  # fmt: skip
        d[r["effector"]] = r
    rows = []
    for d in by_leg.values():
        cells: list[Cell] = [(_e(d["label"]), None, None), (f"{d['start']:.1f}", None, None),
                             (f"{d['end']:.1f}", None, None)]  # fmt: skip
        for e in effs:
            r = d.get(e)
            if r is None or r["leader"] is None:
                cells.append(("-", None, None))
            else:
                cells.append((_swatch(colors.get(r["leader"], "#999")) +
                              f"{_e(r['leader'])} {pct(r['leader_share'])}",
                              "leader_share", r["leader_share"]))  # fmt: skip
        rows.append(cells)
    table = _table(["leg", "from s", "to s", *(f"{e}: leader" for e in effs)], rows,
                   [False, True, True, *([False] * len(effs))])  # fmt: skip
    return [*out, table, f'<p class="legend">Legs: {_e(rep.get("legs_source"))}; the leader '
                         "is the behavior with the highest weight share in the leg, under the "
                         "live policy.</p>"]  # fmt: skip


_SEED_COLS: list[tuple[str, str, Callable[[Any], str]]] = [
    ("effector", "effector", str),
    ("behavior", "behavior", str),
    ("policy", "live-set rule", str),
    ("rate_hz", "rate Hz", lambda x: num(x, ".3g")),
    ("vote_rate_hz", "votes/s", lambda x: num(x, ".2f")),
    ("mean_lifetime_s", "life s", lambda x: num(x, ".2f")),
    ("presence", "present", pct),
    ("weight_share", "weight", pct),
    ("votes_per_tick", "votes/tick", lambda x: num(x, ".2f")),
    ("share_vs_weighted", "vs weighted", lambda x: "-" if x is None else f"{x:.2f}x"),
]
_SEED_SUMMARY_COLS: list[tuple[str, str, Callable[[Any], str]]] = [
    ("effector", "effector", str),
    ("policy", "live-set rule", str),
    ("idle_frac", "idle", pct),
    ("slow_presence", "slow present", pct),
    ("max_votes_per_tick", "max votes/tick", lambda x: num(x, ".2f")),
    ("rate_presence_corr", "rate~presence", lambda x: num(x, ".2f")),
]


def _seed_section(rep: Mapping[str, Any], colors: Mapping[str, str], k: int) -> list[str]:
    sc = rep.get("seed_claim")
    if not sc:
        return []
    out = ["<h2>The seed's claim: vote rate against influence</h2>",
           "<p>Each behavior's weight share under three live-set rules of Equation 1: "
           "<b>consume_once</b> (no lifetimes: each vote counts at one tick), "
           "<b>weighted_accumulate</b> (lifetimes, every live vote counts) and <b>weighted</b> "
           "(lifetimes and one slot per behavior). Without supersede a fast voter's share grows "
           "with its vote rate; with it, it should not.</p>"]  # fmt: skip
    if sc["rows"]:
        out.append(f"<figure>{_seed_figure(sc, colors, k)}<figcaption>Weight share against "
                   "vote rate, one column of markers per behavior (its three live-set rules); "
                   "dashed: the effector's rate.</figcaption></figure>")  # fmt: skip
    rows, attrs = [], []
    prev = None
    for r in sc["rows"]:
        key = (r["effector"], r["behavior"])
        cells = _cols_cells(r, _SEED_COLS, colors)
        if key == prev:  # one group of rows per behavior: name it once
            cells[0], cells[1] = ("", None, None), ("", None, None)
        rows.append(cells)
        sep = ' class="sep"' if prev is not None and key != prev else ""
        attrs.append(f'{sep} data-table="seed_claim.rows" data-effector="{_e(r["effector"])}" '
                     f'data-behavior="{_e(r["behavior"])}" data-policy="{_e(r["policy"])}"')
        prev = key
    numeric = [c[0] not in ("effector", "behavior", "policy") for c in _SEED_COLS]
    out.append(_table([h for _, h, _ in _SEED_COLS], rows, numeric, row_attrs=attrs))
    srows = [_cols_cells(r, _SEED_SUMMARY_COLS, colors) for r in sc["summary"]]
    sattrs = [f' data-table="seed_claim.summary" data-effector="{_e(r["effector"])}" '
              f'data-policy="{_e(r["policy"])}"' for r in sc["summary"]]  # fmt: skip
    out += ["<h3>Per effector</h3>",
            _table([h for _, h, _ in _SEED_SUMMARY_COLS], srows,
                   [c[0] not in ("effector", "policy") for c in _SEED_SUMMARY_COLS],
                   row_attrs=sattrs)]  # fmt: skip
    if sc["findings"]:
        out += ["<h3>Findings</h3>", '<ul class="notes">',
                *(f"<li>{_e(f)}</li>" for f in sc["findings"]), "</ul>"]  # fmt: skip
    return out


def report_html(data: ReportData, log: RunLog, *, title: str | None = None) -> str:
    """The whole report (:func:`analyzers.report.analyze_report`) of ``log`` as one page."""
    rep = data.report
    behaviors = [r["behavior"] for r in rep["rows"]]
    colors = _colors(behaviors)
    body = [*_header(rep, log), *_mission(rep)]
    effs = list(dict.fromkeys(e["effector"] for e in rep["effectors"]))
    k = 0
    for eff in effs:
        body.append(f'<h2 id="effector-{_e(eff)}">Effector {_e(eff)}</h2>')
        if any((eff, p) in data.results for p in rep["policies"]):
            body.append(
                f"<figure>{_effector_figure(data, log, eff, colors, _unit_of(log, eff), k)}"
                "<figcaption>Top: the logged live output and the output re-fused under each "
                "requested policy, at the logged ticks; shaded: ticks where a behavior held "
                "the max-priority override live. Below: each behavior's share of the output "
                f"as the policy attributes it, averaged over {INFLUENCE_BINS} time bins (grey: "
                "idle ticks, nobody's; white: no tick in the bin).</figcaption></figure>"
            )
            k += 1
        body += [f"<h3>Influence on {_e(eff)}</h3>", _influence_table(rep, eff, colors)]
    body += ["<h2>Effectors: disagreement, chatter and fusion modes</h2>",
             _effectors_table(rep)]  # fmt: skip
    body += _legs_table(rep, colors)
    body += _seed_section(rep, colors, k)
    body.append("<h2>Notes</h2>")
    notes = rep.get("notes") or []
    if notes:
        body += ['<ul class="notes">', *(f"<li>{_e(n)}</li>" for n in notes), "</ul>"]
    else:
        body.append("<p>None.</p>")
    body.append(f'<p class="legend">{_e(LEGEND)}</p>')
    body.append(_json_script("report-data", rep))
    name = title or f"bbs report: {rep.get('log') or 'run'}"
    return _page(name, body)


# -- the sweep page -----------------------------------------------------------------------


def _short_settings(summary: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """Each setting label with every key by its last part (``priority_high=40``), or its
    last two parts where another key ends the same."""
    labels = [str(r.get("setting") or "") for r in summary]
    keys = list(dict.fromkeys(kv.split("=", 1)[0] for lb in labels if lb
                              for kv in lb.split("; ")))  # fmt: skip

    def short(key: str) -> str:
        last = key.rsplit(".", 1)[-1]
        if sum(1 for k in keys if k.rsplit(".", 1)[-1] == last) == 1:
            return last
        return ".".join(key.split(".")[-2:])

    def one(label: str) -> str:
        parts = [kv.split("=", 1) for kv in label.split("; ")] if label else []
        return "; ".join(f"{short(k)}={v}" for k, v in parts)

    return {lb: one(lb) for lb in labels}


def _cell_label(r: Mapping[str, Any], short: Mapping[str, str]) -> str:
    setting = short.get(str(r.get("setting") or ""), "")
    return str(r["policy"]) + (f" [{setting}]" if setting else "")


def _sweep_figure(runs: Sequence[Mapping[str, Any]], summary: Sequence[Mapping[str, Any]]) -> str:
    short = _short_settings(summary)
    labels = [_cell_label(r, short) for r in summary]
    n = len(labels)
    y = np.arange(n)[::-1]
    ok = [r for r in runs if r.get("error") is None]
    with _style("bbs-sweep"):
        left = min(4.0, 0.35 + 0.064 * max(len(lb) for lb in labels))
        fig = _figure(10.5, 1.1 + 0.34 * n, left=left, right=0.25, top=0.3, bottom=0.55,
                      wspace=0.08)  # fmt: skip
        axes = fig.subplots(1, 3, sharey=True, gridspec_kw={"width_ratios": [1.0, 1.2, 1.2]})
        ax = axes[0]
        for yi, r in zip(y, summary, strict=True):
            if r.get("success_rate") is None:
                continue
            lo, hi = r["success_lo"], r["success_hi"]
            ax.plot([lo, hi], [yi, yi], color="#4e79a7", lw=2.2, solid_capstyle="butt")
            ax.plot([r["success_rate"]], [yi], "o", color="#1d3557", ms=5)
        ax.set_xlim(-0.02, 1.02)
        ax.set_yticks(y, labels)
        _fmt = ax.xaxis
        from matplotlib.ticker import PercentFormatter

        _fmt.set_major_formatter(PercentFormatter(1.0))
        ax.set_xlabel("success rate (95% Wilson interval)")
        ax.set_title("success", loc="left", y=1.0)
        for ax, key, xlabel in ((axes[1], "time_to_finish_s", "time to finish (s)"),
                                (axes[2], "min_clearance_m", "min clearance (m)")):  # fmt: skip
            values: list[list[float]] = []
            for r in summary:
                vs = [float(x[key]) for x in ok if x["policy"] == r["policy"]
                      and x.get("setting", "") == r.get("setting", "")
                      and x.get(key) is not None]  # fmt: skip
                values.append(vs)
            have = [i for i, v in enumerate(values) if v]
            if have:
                ax.boxplot([values[i] for i in have], positions=[y[i] for i in have],
                           orientation="horizontal", widths=0.55, showfliers=False,
                           manage_ticks=False,
                           patch_artist=True, medianprops={"color": "#1d3557"},
                           boxprops={"facecolor": "#dbe6f1", "edgecolor": "#4e79a7"},
                           whiskerprops={"color": "#4e79a7"}, capprops={"color": "#4e79a7"})
                rng = np.random.default_rng(0)  # fixed jitter: the same page every time
                for i in have:
                    pts = np.asarray(values[i])
                    ax.scatter(pts, y[i] + rng.uniform(-0.18, 0.18, len(pts)), s=7, color="#333",
                               alpha=0.55, lw=0, zorder=3)  # fmt: skip
            for i, v in enumerate(values):
                if not v:
                    ax.annotate("no run finished" if key == "time_to_finish_s" else "no data",
                                (0.02, y[i]), xycoords=("axes fraction", "data"), va="center",
                                fontsize=8, color="#888")  # fmt: skip
            ax.set_xlabel(xlabel)
            ax.set_title(xlabel.split(" (")[0], loc="left", y=1.0)
        axes[0].set_ylim(-0.7, n - 0.3)
        axes[0].set_yticks(y, labels)
        return _svg(fig, "sweep: success rates and distributions", "sweep")


def _sweep_table(summary: Sequence[Mapping[str, Any]]) -> str:
    def ci(r: Mapping[str, Any]) -> str:
        if r.get("success_lo") is None:
            return "-"
        return f"{100 * r['success_lo']:.0f}-{100 * r['success_hi']:.0f}%"

    short = _short_settings(summary)
    rows, attrs = [], []
    for r in summary:
        errors = f" ({r['errors']} err)" if r.get("errors") else ""
        q = ("-" if r.get("finish_q1_s") is None
             else f"{r['finish_q1_s']:.1f}-{r['finish_q3_s']:.1f}")  # fmt: skip
        rows.append([
            (_e(r["policy"]), None, None),
            (_e(short.get(str(r.get("setting") or "")) or "-"), None, None),
            (f"{r['runs']}{errors}", "runs", r["runs"]),
            (pct(r.get("success_rate")), "success_rate", r.get("success_rate")),
            (ci(r), "success_lo", r.get("success_lo")),
            (str(r.get("collision_runs", "-")), "collision_runs", r.get("collision_runs")),
            (str(r.get("docked", "-")), "docked", r.get("docked")),
            (num(r.get("finish_median_s"), ".1f"), "finish_median_s", r.get("finish_median_s")),
            (q, "finish_q1_s", r.get("finish_q1_s")),
            (num(r.get("min_clearance_m"), ".2f"), "min_clearance_m", r.get("min_clearance_m")),
        ])  # fmt: skip
        attrs.append(f' data-table="summary" data-policy="{_e(r["policy"])}" '
                     f'data-setting="{_e(r.get("setting") or "")}"')  # fmt: skip
    header = ["policy", "setting", "runs", "success", "95% CI", "collided", "docked",
              "finish med s", "q1-q3 s", "min clear m"]  # fmt: skip
    return _table(header, rows, [False, False, *([True] * 8)], row_attrs=attrs)


def sweep_html(
    runs: Sequence[Mapping[str, Any]],
    summary: Sequence[Mapping[str, Any]],
    *,
    title: str = "Sweep summary",
    about: Sequence[tuple[str, str]] = (),
    notes: Sequence[str] = (),
) -> str:
    """A sweep's summary page: per policy and setting (``summary``, keys
    :data:`SUMMARY_KEYS`, in table order) its success rate with the 95% Wilson interval,
    and the distributions of time to finish and minimum clearance over its runs (``runs``,
    keys :data:`RUN_KEYS`; ``setting`` is the ``"key=value; ..."`` label, ``""`` for
    none; rows with an ``error`` are left out of the distributions). ``about`` is shown as
    the header (e.g. ``[("scenario", "default"), ("seeds", "0-15")]``), ``notes`` at the
    end. Nothing is recomputed: the figures are those of the rows given."""
    meta = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in about)
    n_runs = len(runs)
    n_err = sum(1 for r in runs if r.get("error") is not None)
    body = [f"<h1>{_e(title)}</h1>",
            f'<dl class="meta">{meta}<dt>runs</dt><dd>{n_runs:,}'
            f'{f" ({n_err} with an error)" if n_err else ""}</dd></dl>']  # fmt: skip
    if summary:
        body.append(
            f"<figure>{_sweep_figure(runs, summary)}<figcaption>Per policy and setting: the "
            "success rate (dot) with its 95% Wilson score interval (bar); the time to finish "
            "of the runs that finished and the minimum clearance of every run (box: quartiles; "
            "whiskers: 1.5 IQR; dots: runs).</figcaption></figure>"
        )
    body += ["<h2>Summary</h2>", _sweep_table(summary)]
    body.append('<p class="legend">success: runs that passed every buoy, never collided and '
                "docked (error rows count in neither); collided: runs with at least one "
                "collision; finish: time to dock over the runs that docked; min clear: the "
                "smallest clearance of any run.</p>")  # fmt: skip
    if notes:
        body += ["<h2>Notes</h2>", '<ul class="notes">',
                 *(f"<li>{_e(n)}</li>" for n in notes), "</ul>"]  # fmt: skip
    body.append(_json_script("sweep-data", {"summary": list(summary), "runs": list(runs)}))
    return _page(title, body)
