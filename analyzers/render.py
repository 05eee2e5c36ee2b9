"""Text and Markdown renderings of :func:`analyzers.report.build_report` (at most 100 columns
wide in text)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

WIDTH = 100


def pct(x: Any) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def num(x: Any, fmt: str = ".3g") -> str:
    if x is None:
        return "-"
    s = format(x, fmt)
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s  # no "-0.0000"


INFLUENCE_COLS: list[tuple[str, str, Callable[[Any], str]]] = [
    ("behavior", "behavior", str),
    ("presence", "present", pct),
    ("weight_share", "weight", pct),
    ("override_share", "override", pct),
    ("suppressed_share", "suppr.", pct),
    ("loo_mean_abs", "LOO|d|", lambda x: num(x, ".4f")),
    ("shapley_mean", "phi", lambda x: num(x, ".4f")),
    ("shapley_mean_abs", "|phi|", lambda x: num(x, ".4f")),
    ("vote_rate_hz", "votes/s", lambda x: num(x, ".2f")),
    ("mean_lifetime_s", "life s", lambda x: num(x, ".2f")),
    ("mean_priority", "prio", lambda x: num(x, ".3g")),
]
EFFECTOR_COLS: list[tuple[str, str, Callable[[Any], str]]] = [
    ("effector", "effector", str),
    ("policy", "policy", str),
    ("conflict_frac", "conflict", pct),
    ("disagreement_std", "disagr.std", lambda x: num(x, ".4f")),
    ("disagreement_range", "range", lambda x: num(x, ".4f")),
    ("total_variation", "tot.var.", lambda x: num(x, ".4g")),
    ("mode_switches", "mode sw", str),
    ("winner_switches", "lead sw", str),
]
#: what the influence columns mean, in one paragraph (printed under the tables)
LEGEND = (
    "presence: ticks with a live vote; weight: mean share of the output the policy "
    "attributes to it; override: ticks holding the p_max override; suppr.: its zero-priority "
    "vote given no share; LOO|d|: mean |output - output without it|; phi: Shapley value, "
    "credit for bringing the output to what it was (docs/analyzers.md)."
)
MODE_COLS: list[tuple[str, str, Callable[[Any], str]]] = [
    ("effector", "effector", str),
    ("policy", "policy", str),
    ("fused", "fused", pct),
    ("override", "override", pct),
    ("fallback", "fallback", pct),
    ("idle_frac", "idle", pct),
    ("clamped_frac", "clamped", pct),
]


def _table(
    rows: Sequence[Sequence[str]], header: Sequence[str], markdown: bool, numeric: Sequence[bool]
) -> str:
    if markdown:
        lines = ["| " + " | ".join(header) + " |",
                 "|" + "|".join("---:" if n else "---" for n in numeric) + "|"]  # fmt: skip
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(
            c.rjust(widths[i]) if numeric[i] else c.ljust(widths[i]) for i, c in enumerate(cells)
        ).rstrip()

    out = [line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in rows]
    return "\n".join(out)


def _cols_table(
    items: Sequence[Mapping[str, Any]],
    cols: Sequence[tuple[str, str, Callable[[Any], str]]],
    markdown: bool,
) -> str:
    rows = [[fmt(it.get(key)) for key, _, fmt in cols] for it in items]
    numeric = [key not in ("behavior", "policy", "effector") for key, _, _ in cols]
    return _table(rows, [h for _, h, _ in cols], markdown, numeric)


def render(rep: Mapping[str, Any], *, markdown: bool = False) -> str:
    """The report as text (``markdown=False``) or Markdown."""
    h1 = "# " if markdown else ""
    h2 = "## " if markdown else ""
    w = rep["window"]
    out = [
        f"{h1}Behavior influence report" + (f": {rep['log']}" if rep.get("log") else ""),
        "",
        f"window {w['start_s']:.2f} s to {w['end_s']:.2f} s ({w['duration_s']:.2f} s); live "
        f"policy {rep['live_policy']}"
        + (f"; also {', '.join(rep['policies'][1:])}" if len(rep["policies"]) > 1 else ""),
    ]
    if rep.get("recovered"):
        out.append("warning: the log was recovered from a file whose writer died")
    effectors = list(dict.fromkeys(r["effector"] for r in rep["effectors"]))
    for eff in effectors:
        for pol in rep["policies"]:
            rows = [r for r in rep["rows"] if r["effector"] == eff and r["policy"] == pol]
            tag = "live" if pol == rep["live_policy"] else "re-fused"
            ticks = rows[0]["ticks"] if rows else 0
            out += ["", f"{h2}{eff} under {pol} ({tag}), {ticks} ticks", ""]
            out.append(_cols_table(rows, INFLUENCE_COLS, markdown) if rows else "no votes")
            extra = [f"{r['behavior']}: {r['refused_votes']} refused, {r['faults']} faults"
                     for r in rows if r["refused_votes"] or r["faults"]]  # fmt: skip
            if extra:
                out += ["", "refused votes and faults: " + "; ".join(extra)]
    out += ["", f"{h2}Effectors: disagreement and chatter", ""]
    out += [_cols_table(rep["effectors"], EFFECTOR_COLS, markdown), ""]
    out += [f"{h2}Effectors: time in each mode", ""]
    modes = [{**e, **{k.lower(): v for k, v in e["modes"].items()}} for e in rep["effectors"]]
    out += [_cols_table(modes, MODE_COLS, markdown), ""]
    out += _mission(rep, h2, markdown)
    out += _legs(rep, h2, markdown)
    out += _seed(rep, h2, markdown)
    if rep.get("notes"):
        out += ["", *("note: " + n for n in rep["notes"])]
    out.append("")
    out.append(LEGEND)
    return _wrap("\n".join(out)) + "\n"


def _mission(rep: Mapping[str, Any], h2: str, markdown: bool) -> list[str]:
    m = rep.get("mission")
    out = [f"{h2}Mission", ""]
    if not m:
        return [*out, "the log holds no mission metrics", ""]
    items = [f"{k} {fmt_value(v)}" for k, v in m.items()]
    return [*out, "; ".join(items), ""]


def fmt_value(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v).lower() if isinstance(v, bool) else "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _legs(rep: Mapping[str, Any], h2: str, markdown: bool) -> list[str]:
    out = [f"{h2}Legs: who was in control", ""]
    legs = rep.get("legs") or []
    if not legs:
        return [*out, rep.get("legs_source") or "the log holds no leg information", ""]
    effectors = list(dict.fromkeys(r["effector"] for r in legs))
    by_leg: dict[int, dict[str, Any]] = {}
    for r in legs:
        d = by_leg.setdefault(r["leg"], {"label": r["label"], "start": r["start_s"],
                                         "end": r["end_s"]})  # fmt: skip
        d[r["effector"]] = f"{r['leader'] or '-'} {pct(r['leader_share'])}"
    rows = [[d["label"], f"{d['start']:.1f}", f"{d['end']:.1f}",
             *(d.get(e, "-") for e in effectors)] for d in by_leg.values()]  # fmt: skip
    header = ["leg", "from s", "to s", *effectors]
    table = _table(rows, header, markdown, [False, True, True] + [False] * len(effectors))
    return [*out, table, "", f"legs: {rep.get('legs_source')}", ""]


def _seed(rep: Mapping[str, Any], h2: str, markdown: bool) -> list[str]:
    sc = rep.get("seed_claim")
    if not sc:
        return []
    out = [f"{h2}The seed's claim: vote rate against influence", "",
           "per behavior: presence / weight share / votes counted per tick present, under "
           "consume_once (no lifetimes), weighted_accumulate (lifetimes, no supersede) and "
           "weighted (lifetimes + supersede)", ""]  # fmt: skip
    pols = ("consume_once", "weighted_accumulate", "weighted")
    short = {"consume_once": "consume_once", "weighted_accumulate": "accumulate",
             "weighted": "weighted"}  # fmt: skip
    for eff in dict.fromkeys(r["effector"] for r in sc["rows"]):
        rows = [r for r in sc["rows"] if r["effector"] == eff]
        rate = rows[0]["effector_rate_hz"] if rows else None
        out.append(f"{eff} (effector {num(rate, '.3g')} Hz):" if not markdown else
                   f"**{eff}** (effector {num(rate, '.3g')} Hz)")  # fmt: skip
        out.append("")
        table = []
        for b in dict.fromkeys(r["behavior"] for r in rows):
            per = {r["policy"]: r for r in rows if r["behavior"] == b}
            base = per["weighted"]
            cells = [b, num(base["rate_hz"], ".3g"), num(base["vote_rate_hz"], ".2f")]
            for p in pols:
                r = per[p]
                cells.append(f"{pct(r['presence'])} {pct(r['weight_share'])} "
                             f"{num(r['votes_per_tick'], '.2f')}")  # fmt: skip
            table.append(cells)
        header = ["behavior", "rate Hz", "votes/s", *(short[p] for p in pols)]
        out += [_table(table, header, markdown, [False, True, True, True, True, True]), ""]
    out += [f"- {f}" if markdown else f"* {f}" for f in sc["findings"]]
    return [*out, ""]


def _wrap(text: str) -> str:
    """Wrap prose lines longer than :data:`WIDTH` (tables are built to fit)."""
    import textwrap

    lines = []
    for line in text.split("\n"):
        if len(line) <= WIDTH or line.startswith("|") or "  " in line.strip():
            lines.append(line)
        else:
            indent = "  " if line.startswith(("* ", "- ")) else ""
            lines += textwrap.wrap(line, WIDTH, subsequent_indent=indent)
    return "\n".join(lines)
