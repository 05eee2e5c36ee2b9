"""Seeded mutations and truncations of a log, and the check that none goes wrong silently:
no traceback, no hang, and no mutation that changes the data read goes unreported
(tests/test_trust_fuzz.py runs a few hundred; ``python scripts/fuzz_logs.py`` thousands).

A mutant is *reported* when reading it raises :class:`LogError` (one line) or the log says
so (``recovered``, ``damage`` or ``problems``). It *changes data* when what is read differs
from the original's votes, outputs, events, readings, configuration or summary.
"""

from __future__ import annotations

import random
import signal
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from bbs_replay.errors import LogError
from bbs_replay.runlog import RunLog
from recorders.info import summarize_run
from recorders.reader import load


def fingerprint(log: RunLog) -> tuple[Any, ...]:
    """What a log holds, comparable with ``==`` (frames through their equality)."""
    return (
        log.votes, log.outputs, log.events, sorted(log.readings.items()),
        log.config.to_metadata(), log.mission, log.geometry,
    )  # fmt: skip


def same(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    if not (a[0].equals(b[0]) and a[1].equals(b[1]) and a[2].equals(b[2])):
        return False
    ra, rb = a[3], b[3]
    if [k for k, _ in ra] != [k for k, _ in rb]:
        return False
    if not all(x.equals(y) for (_, x), (_, y) in zip(ra, rb, strict=True)):
        return False
    return bool(a[4:] == b[4:])


def mutations(data: bytes, rng: random.Random) -> Iterator[tuple[str, bytes]]:
    """An endless stream of ``(description, mutant)``."""
    n = len(data)
    while True:
        kind = rng.choice(("byte", "byte", "byte", "run", "truncate", "duplicate", "delete",
                           "zero"))  # fmt: skip
        d = bytearray(data)
        if kind == "byte":
            i = rng.randrange(n)
            v = rng.choice([rng.randrange(256), d[i] ^ (1 << rng.randrange(8))])
            if v == d[i]:
                v ^= 1
            d[i] = v
            yield f"byte {i} set to {v}", bytes(d)
        elif kind == "run":
            i, k = rng.randrange(n), rng.randint(2, 16)
            d[i : i + k] = bytes(rng.randrange(256) for _ in range(min(k, n - i)))
            yield f"bytes {i}..{i + k} randomized", bytes(d)
        elif kind == "truncate":
            i = rng.randrange(8, n)
            yield f"cut at byte {i}", data[:i]
        elif kind == "duplicate":
            a = rng.randrange(n)
            b = min(n, a + rng.randint(16, 20000))
            yield f"bytes {a}..{b} duplicated", data[:b] + data[a:b] + data[b:]
        elif kind == "delete":
            a = rng.randrange(8, n)
            b = min(n, a + rng.randint(1, 5000))
            yield f"bytes {a}..{b} deleted", data[:a] + data[b:]
        else:
            a = rng.randrange(n)
            b = min(n, a + rng.randint(1, 3000))
            d[a:b] = bytes(b - a)
            yield f"bytes {a}..{b} zeroed", bytes(d)


@dataclass
class Outcome:
    cases: int = 0
    refused: int = 0  # one-line LogError
    reported: int = 0  # read, and said damaged/recovered/breaking the contract
    unchanged: int = 0  # read, not reported, same data
    tracebacks: list[str] = field(default_factory=list)
    hangs: list[str] = field(default_factory=list)
    silent: list[str] = field(default_factory=list)

    def add(self, other: Outcome) -> None:
        self.cases += other.cases
        self.refused += other.refused
        self.reported += other.reported
        self.unchanged += other.unchanged
        self.tracebacks += other.tracebacks
        self.hangs += other.hangs
        self.silent += other.silent


class _Hang(BaseException):
    pass


def _alarm(signum: int, frame: FrameType | None) -> None:
    raise _Hang


def check_mutant(
    path: Path, what: str, baseline: tuple[Any, ...], out: Outcome, timeout_s: int = 10,
    extra: Callable[[Path], None] | None = None, info: bool = True,
) -> None:  # fmt: skip
    """Read ``path`` (a mutant) with ``load`` (and ``summarize_run``, the JSON of ``bbs
    info``, with ``info``) and file the outcome."""
    out.cases += 1
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(timeout_s)
    try:
        try:
            log = load(path)
        except LogError:
            out.refused += 1
            log = None
        summary: dict[str, Any] | None = None
        if info:
            try:
                summary = summarize_run(path)
            except LogError:
                summary = None
        if extra is not None:
            extra(path)
    except _Hang:
        out.hangs.append(what)
        return
    except Exception:
        out.tracebacks.append(f"{what}: {traceback.format_exc(limit=-3)}")
        return
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    if log is None:
        return
    said = log.recovered or bool(log.damage) or bool(log.problems)
    if summary is not None and said != (
        summary["recovered"] or bool(summary["damage"]) or bool(summary.get("problems"))
    ):
        out.silent.append(f"{what}: load and bbs info disagree on whether it is damaged")
    if said:
        out.reported += 1
        return
    got = fingerprint(log)
    if same(got, baseline):
        out.unchanged += 1
    else:  # which part changed: the messages, or only metadata (no CRC of its own)
        part = "metadata" if same((*got[:4], *baseline[4:]), baseline) else "messages"
        out.silent.append(f"[{part}] {what}")


def fuzz(
    source: Path, workdir: Path, cases: int, seed: int,
    extra: Callable[[Path], None] | None = None, info_every: int = 1,
) -> Outcome:  # fmt: skip
    """``cases`` seeded mutants of ``source``, each checked (``bbs info``'s summary too on
    every ``info_every``-th)."""
    data = source.read_bytes()
    baseline = fingerprint(load(source))
    rng = random.Random(f"{seed}/{source.name}")
    out = Outcome()
    path = workdir / f"mutant-{source.name}"
    for i, (what, mutant) in zip(range(cases), mutations(data, rng), strict=False):
        path.write_bytes(mutant)
        check_mutant(path, f"{source.name} #{i}: {what}", baseline, out, extra=extra,
                     info=i % info_every == 0)  # fmt: skip
    return out
