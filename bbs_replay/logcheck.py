"""The contract a log keeps (design §2-3, docs/log-format.md), checked on its columns.

:func:`check_log` returns one :class:`~bbs_replay.runlog.Problem` per kind of break, counted,
with its first example. The reader adds what only the file shows (a ``log_time`` that
disagrees with ``arrival_ns``, an enum the schema names differently, damaged chunks), and
``bbs doctor`` prints them all. Checks on columns are vectorized: they cost a few
milliseconds per million votes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import polars as pl

from .fusion import NAME_RE
from .runlog import Problem, RunLog
from .timeutil import MAX_NS

MODES = ("FUSED", "OVERRIDE", "FALLBACK", "IDLE")

#: every check, with what it means (``bbs doctor`` and docs/log-format.md)
CHECKS: dict[str, str] = {
    "vote_value": "a vote's value is not finite",
    "vote_priority": "a vote's priority is outside [0, p_max] (p_max from bbs.run)",
    "vote_lifetime": "a vote's lifetime_ns is <= 0 or beyond 2**62",
    "vote_seq": "seq is not strictly increasing in arrival order (a duplicate or a decrease)",
    "vote_times": "a vote arrives before it was cast (arrival_ns < cast_ns)",
    "output_mode": "an output's mode is not FUSED, OVERRIDE, FALLBACK or IDLE",
    "output_value": "an output's value is not finite, or outside the effector's [lo, hi]",
    "output_n_live": "an output's n_live is negative",
    "name": "a component name does not match [a-z][a-z0-9_]*",
    "p_max": "the agent JSON's p_max disagrees with bbs.run's (bbs.run's is used)",
    "effector_idle": "an effector in the agent JSON has no idle rule (hold(0) is used)",
    "effector_unknown": "an effector has votes or outputs but is not in the agent JSON "
    "(replay and report skip it)",
    "behavior_unknown": "a behavior has votes but is not in the agent JSON",
    "no_outputs": "an effector has votes but no outputs: a replay has nothing to compare",
    "arrival_log_time": "a message's own time (arrival_ns, t_ns) disagrees with its log_time",
    "mode_enum": "the schema's Mode enum names a number differently from the contract",
    "topic_name": "a message names another effector or behavior than its topic",
    "chunk_crc": "a chunk's CRC does not match: the chunk is skipped",
    "chunk_damaged": "a chunk cannot be read (bad compression, bad records): it is skipped",
    "chunk_duplicate": "a chunk repeats an earlier one: the copy is skipped",
    "message_index": "a message index disagrees with its chunk: the chunk is walked instead",
    "summary": "the summary section disagrees with the data (its CRC or chunk indexes)",
    "data_crc": "the data section's CRC does not match",
    "unreadable": "bytes that are no record were skipped",
    "recovered": "the file has no valid summary and footer: only complete chunks were read",
}


def _first(mask: np.ndarray) -> int:
    return int(np.argmax(mask)) if mask.size else 0


#: votes from which the vote checks run compiled (bbs_replay/checkkernel.py); fewer are
#: checked by numpy, without loading numba
KERNEL_ROWS = 1 << 16
_VOTE_CHECKS = ("vote_value", "vote_priority", "vote_lifetime", "vote_seq", "vote_times")


def _vote_checks(
    value: np.ndarray, prio: np.ndarray, life: np.ndarray, seq: np.ndarray, arr: np.ndarray,
    cast: np.ndarray, p_max: float, *, compiled: bool | None = None,
) -> tuple[dict[str, int], dict[str, int]]:  # fmt: skip
    """Per vote check, how many votes break it and the row to name (the first that breaks
    it; for ``vote_seq`` the vote whose seq is not above the previous one's; 0 when none).
    ``compiled``: the kernel (default: for :data:`KERNEL_ROWS` votes or more, when the
    columns are of the frames' types)."""
    cols = (value, prio, life, seq, arr, cast)
    if compiled is None:
        compiled = value.size >= KERNEL_ROWS and all(
            c.dtype == t for c, t in zip(cols, [np.float64] * 2 + [np.int64] * 4, strict=True)
        )
    if compiled:
        from . import checkkernel

        counts, firsts = checkkernel.vote_checks(*(checkkernel.frozen(c) for c in cols),
                                                 float(p_max), MAX_NS)  # fmt: skip
        return (dict(zip(_VOTE_CHECKS, counts.tolist(), strict=True)),
                dict(zip(_VOTE_CHECKS, firsts.tolist(), strict=True)))  # fmt: skip
    masks = [
        ~np.isfinite(value), ~((prio >= 0.0) & (prio <= p_max)), (life <= 0) | (life > MAX_NS),
        # (not np.diff: no int64 temporary of the column's size)
        np.concatenate([[False], seq[1:] <= seq[:-1]]) if seq.size else seq < 0, arr < cast,
    ]  # fmt: skip
    return ({k: int(m.sum()) for k, m in zip(_VOTE_CHECKS, masks, strict=True)},
            {k: _first(m) for k, m in zip(_VOTE_CHECKS, masks, strict=True)})  # fmt: skip


def check_log(
    log: RunLog, names: tuple[set[str], set[str], set[str]] | None = None
) -> list[Problem]:
    """The contract's breaks in ``log``'s columns and configuration. ``names`` (the reader
    knows them): the effectors and behaviors that voted, and the effectors with outputs."""
    out: list[Problem] = []

    def add(check: str, count: int, example: str) -> None:
        if count:
            out.append(Problem(check, int(count), example))

    cfg = log.config
    p_max = cfg.p_max
    v = log.votes
    if v.height:
        value = v["value"].to_numpy()
        prio = v["priority"].to_numpy()
        life = v["lifetime_ns"].to_numpy()
        seq = v["seq"].to_numpy()
        arr = v["arrival_ns"].to_numpy()
        cast = v["cast_ns"].to_numpy()

        def where(i: int) -> str:
            return (f"vote of {v['behavior'][i]!r} on {v['effector'][i]!r} at "
                    f"arrival_ns={int(arr[i])}")  # fmt: skip

        n, at = _vote_checks(value, prio, life, seq, arr, cast, p_max)
        i = at["vote_value"]
        add("vote_value", n["vote_value"], f"{where(i)}: value {value[i]}")
        i = at["vote_priority"]
        add("vote_priority", n["vote_priority"],
            f"{where(i)}: priority {prio[i]} (p_max {p_max:g})")  # fmt: skip
        i = at["vote_lifetime"]
        add("vote_lifetime", n["vote_lifetime"], f"{where(i)}: lifetime_ns {life[i]}")
        if n["vote_seq"]:
            i = at["vote_seq"]
            add("vote_seq", n["vote_seq"],
                f"{where(i)}: seq {int(seq[i])} after seq {int(seq[i - 1])}")  # fmt: skip
        i = at["vote_times"]
        add("vote_times", n["vote_times"], f"{where(i)}: cast_ns {int(cast[i])}")
    o = log.outputs
    effectors = cfg.effectors
    out_e: set[str] = set() if names is None else set(names[2])
    if o.height:
        # per effector first (one pass); rows only when something is wrong
        per = o.group_by("effector").agg(
            pl.col("value").min().alias("lo"), pl.col("value").max().alias("hi"),
            pl.col("value").is_nan().any().alias("nan"), pl.col("n_live").min().alias("n_live"),
            pl.col("mode").unique().alias("modes"),
        )  # fmt: skip
        out_e = set(per["effector"].to_list()) if names is None else out_e
        modes_seen = {m for ms in per["modes"].to_list() for m in ms}
        if not modes_seen <= set(MODES):
            bad_m = ~o["mode"].is_in(list(MODES)).to_numpy()
            i = _first(bad_m)
            add("output_mode", bad_m.sum(), f"output of {o['effector'][i]!r} at "
                f"t_ns={o['t_ns'][i]}: mode {o['mode'][i]}")  # fmt: skip
        offside = [
            e for e, lo, hi, nan in per.select("effector", "lo", "hi", "nan").iter_rows()
            if nan or not (effectors[e].lo if e in effectors else -math.inf) <= lo
            or not hi <= (effectors[e].hi if e in effectors else math.inf)
            or not (math.isfinite(lo) and math.isfinite(hi))
        ]  # fmt: skip
        if offside:
            # the rows of the effectors found off their range (the others have none): one
            # mask per such effector (a per-row lookup of each row's range by its name cost
            # two string hashes a row)
            value = o["value"].to_numpy()
            eff = o["effector"]
            bad = np.zeros(o.height, dtype=bool)
            ranges = {}
            for e in offside:
                lo, hi = (effectors[e].lo, effectors[e].hi) if e in effectors else (
                    -math.inf, math.inf)  # fmt: skip
                ranges[e] = (lo, hi)
                mine = (eff == e).to_numpy()
                bad |= mine & ~(np.isfinite(value) & (value >= lo) & (value <= hi))
            i = _first(bad)
            lo, hi = ranges.get(eff[i], (-math.inf, math.inf))
            add("output_value", bad.sum(),
                f"output of {eff[i]!r} at t_ns={o['t_ns'][i]}: value {value[i]} "
                f"(range [{lo:g}, {hi:g}])")  # fmt: skip
        if (per["n_live"] < 0).any():
            n_live = o["n_live"].to_numpy()
            bad = n_live < 0
            add("output_n_live", bad.sum(), f"n_live {n_live[_first(bad)]}")
    # names, p_max, idle, unknown components
    voted_e: set[str] = set()
    voted_b: set[str] = set()
    if names is not None:
        voted_e, voted_b, _ = names
    elif v.height:  # both in one pass (polars runs them in parallel)
        found = v.lazy().select(pl.col("effector").unique().implode(),
                                pl.col("behavior").unique().implode()).collect()  # fmt: skip
        voted_e, voted_b = set(found["effector"][0]), set(found["behavior"][0])
    every = {*voted_e, *voted_b, *out_e, *log.readings, *(c.name for c in cfg.specs)}
    bad_names = sorted(n for n in every if not (isinstance(n, str) and NAME_RE.match(n)))
    add("name", len(bad_names), repr(bad_names[0]) if bad_names else "")
    agent_p_max = cfg.agent.get("p_max")
    if agent_p_max is not None:
        try:
            differs = float(agent_p_max) != p_max
        except (TypeError, ValueError):
            differs = True
        add("p_max", int(differs), f"agent JSON p_max {agent_p_max!r}, bbs.run p_max {p_max:g}")
    comps = cfg.agent.get("components")
    no_idle = [str(c.get("name")) for c in comps or () if isinstance(c, Mapping)
               and c.get("kind") == "effector" and "idle" not in c]  # fmt: skip
    add("effector_idle", len(no_idle), f"effector {no_idle[0]!r}" if no_idle else "")
    unknown = sorted((voted_e | out_e) - set(effectors))
    add("effector_unknown", len(unknown), f"effector {unknown[0]!r}" if unknown else "")
    unknown = sorted(voted_b - set(cfg.behaviors))
    add("behavior_unknown", len(unknown), f"behavior {unknown[0]!r}" if unknown else "")
    silent = sorted(voted_e - out_e)
    add("no_outputs", len(silent),
        f"effector {silent[0]!r} has votes and no outputs" if silent else "")  # fmt: skip
    return out


def merge(*groups: list[Problem]) -> list[Problem]:
    """Problems of the same check added up (the first example kept), in CHECKS order."""
    by: dict[str, Problem] = {}
    for group in groups:
        for p in group:
            old = by.get(p.check)
            by[p.check] = p if old is None else Problem(p.check, old.count + p.count, old.example)
    order = {k: i for i, k in enumerate(CHECKS)}
    return sorted(by.values(), key=lambda p: order.get(p.check, len(order)))


def counts(problems: list[Problem]) -> dict[str, Any]:
    """``{check: count}``, for ``bbs info``'s JSON."""
    return {p.check: p.count for p in problems}
