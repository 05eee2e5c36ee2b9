"""``ThreadedRecorder``: record a real-time run without making its components wait on a disk.

The runtime calls a sink on its own thread; an :class:`~recorders.recorder.McapRecorder`
called there encodes, compresses and writes in that thread, so a slow disk or a big chunk
would delay the robot's next tick. This sink only appends each record to a bounded queue
(about 0.1 µs) and a writer thread drains the queue into an ``McapRecorder``:

- **Bounded.** When the queue holds ``queue_size`` records, new ones are dropped, counted per
  kind, never silently: the writer logs a ``dropped`` event (component ``recorder``) at most
  once per flush interval, the counts go to the summary's ``dropped`` (``bbs info`` shows
  them), and :attr:`dropped` has them during the run. A log with drops is not a complete
  record of the run: its replay is exact only where nothing was dropped.
- **Flushed on a timer.** The writer closes the open chunk every ``flush_interval_s`` of wall
  time, also while the robot is silent, so a crash loses about that much at most.
- **Finished.** ``finish`` lets the writer drain everything queued, then finishes the file
  with its summary; it is called by the runtime exactly once, also after Ctrl-C or a stop
  signal, so the log is whole.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from bbs_replay.agent import Agent, World
from bbs_replay.errors import ConfigError
from bbs_replay.realtime import RealTimeRunner
from bbs_replay.records import EffectorOutput, Event, EventKind, Reading
from bbs_replay.sinks import BaseSink, RunInfo, RunSummary
from bbs_replay.stop import stop_on_signals
from bbs_replay.vote import Vote

from .recorder import McapRecorder

KINDS = ("readings", "votes", "outputs", "events", "world")
_READING, _VOTE, _OUTPUT, _EVENT, _WORLD = range(5)
_POLL_S = 0.01  # the writer's longest sleep while the queue is empty


class ThreadedRecorder(BaseSink):
    """A non-blocking sink around an :class:`McapRecorder` (made from ``target`` and
    ``recorder_options`` when ``target`` is a path or a stream)."""

    def __init__(
        self,
        target: str | Path | IO[bytes] | McapRecorder,
        *,
        queue_size: int = 65_536,
        flush_interval_s: float = 1.0,
        **recorder_options: Any,
    ) -> None:
        if isinstance(queue_size, bool) or not isinstance(queue_size, int) or queue_size < 1:
            raise ConfigError(f"queue_size must be an int >= 1, got {queue_size!r}")
        if not 0 < flush_interval_s < 1e6:
            raise ConfigError(f"flush_interval_s must be > 0 s, got {flush_interval_s!r}")
        if isinstance(target, McapRecorder):
            if recorder_options:
                raise ConfigError("recorder options go to the McapRecorder, not to a wrapper")
            self.recorder = target
        else:
            self.recorder = McapRecorder(
                target, flush_interval_s=flush_interval_s, **recorder_options
            )
        self.queue_size = queue_size
        self.flush_interval_s = flush_interval_s
        self._q: deque[tuple[int, Any]] = deque()
        self.dropped: dict[str, int] = dict.fromkeys(KINDS, 0)
        self._reported = 0
        self._last_drop_t = 0
        self._errors = 0
        self._first_error = ""
        self._drop_events = 0
        self._done = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer_error: BaseException | None = None
        self.flushes = 0
        self.max_depth = 0

    # -- the runtime's thread: never blocks
    def _put(self, code: int, item: Any, t_ns: int) -> None:
        q = self._q
        n = len(q)
        if n >= self.queue_size:
            self.dropped[KINDS[code]] += 1
            self._last_drop_t = t_ns
            return
        q.append((code, item))
        if n >= self.max_depth:
            self.max_depth = n + 1

    def reading(self, reading: Reading) -> None:
        self._put(_READING, reading, reading.t_ns)

    def vote(self, vote: Vote) -> None:
        self._put(_VOTE, vote, vote.arrival_ns)

    def output(self, output: EffectorOutput) -> None:
        self._put(_OUTPUT, output, output.t_ns)

    def event(self, event: Event) -> None:
        self._put(_EVENT, event, event.t_ns)

    def world(self, t_ns: int, snapshot: Mapping[str, Any]) -> None:
        self._put(_WORLD, (t_ns, snapshot), t_ns)

    def start(self, run: RunInfo) -> None:
        """Open the file and write the run's metadata (here, so a bad path fails at once),
        then start the writer."""
        if self._thread is not None:
            raise ConfigError("a ThreadedRecorder records one run; make a new one")
        self.recorder.start(run)
        self._last_drop_t = run.start_ns
        self._thread = threading.Thread(target=self._writer, name="bbs-recorder", daemon=True)
        self._thread.start()

    def finish(self, summary: RunSummary) -> None:
        """Drain the queue, log any drops not yet logged, and finish the file. The counts of
        drops (per kind, only those that happened) go to ``summary.dropped``."""
        if self._thread is None or self.recorder.finished:
            return
        self._done.set()
        self._thread.join()
        self._report_drops()
        summary.dropped = {k: v for k, v in self.dropped.items() if v}
        if self._errors:
            summary.dropped["rejected"] = self._errors
        summary.events += self._drop_events
        self.recorder.finish(summary)
        if self._writer_error is not None:
            raise self._writer_error

    # -- the writer thread
    def _writer(self) -> None:
        rec, q = self.recorder, self._q
        write = (rec.reading, rec.vote, rec.output, rec.event)
        next_flush = time.monotonic() + self.flush_interval_s
        try:
            while True:
                while q:
                    code, item = q.popleft()
                    try:
                        if code == _WORLD:
                            rec.world(*item)
                        else:
                            write[code](item)
                    except ConfigError as err:  # e.g. a reading that does not fit its fields
                        self._errors += 1
                        self._first_error = self._first_error or str(err)
                    if time.monotonic() >= next_flush:
                        break
                now = time.monotonic()
                if now >= next_flush:
                    self._report_drops()
                    rec.flush()
                    self.flushes += 1
                    next_flush = now + self.flush_interval_s
                if self._done.is_set() and not q:
                    return
                if not q:
                    self._done.wait(min(_POLL_S, max(0.0, next_flush - now)))
        except BaseException as err:  # finish() re-raises it on the runtime's thread
            self._writer_error = err

    def _report_drops(self) -> None:
        total = sum(self.dropped.values()) + self._errors
        if total == self._reported:
            return
        new = total - self._reported
        self._reported = total
        parts = [f"{k} {v}" for k, v in self.dropped.items() if v]
        if self._errors:
            parts.append(f"rejected {self._errors}, first: {self._first_error}")
        detail = (
            f"{new} record(s) dropped since the last report, {total} in all "
            f"({', '.join(parts)}); dropped when the write queue ({self.queue_size}) is full, "
            "rejected when the recorder refuses a record"
        )
        self.recorder.event(Event(self._last_drop_t, EventKind.DROPPED, "recorder", detail))
        self._drop_events += 1

    # -- what the recorder holds (for messages after a run)
    @property
    def counts(self) -> dict[str, int]:
        return self.recorder.counts

    @property
    def summary(self) -> RunSummary | None:
        return self.recorder.summary

    @property
    def last_t_ns(self) -> int:
        return self.recorder.last_t_ns

    @property
    def start_ns(self) -> int | None:
        return self.recorder.start_ns


def record_realtime(
    agent: Agent,
    path: str | Path,
    duration_ns: int | None = None,
    *,
    world: World | None = None,
    seed: int = 0,
    **recorder_options: Any,
) -> RunSummary:
    """Run ``agent`` in real time (``bbs_replay.realtime``) for ``duration_ns`` (``None``:
    until Ctrl-C, SIGTERM or SIGHUP) and record it to ``path`` without blocking. A signal
    ends the run cleanly, with a whole file (``summary.interrupted`` true); from the main
    thread only (elsewhere, stop it with a ``RealTimeRunner``)."""
    geometry = getattr(world, "geometry", None)
    if geometry is not None and "geometry" not in recorder_options:
        recorder_options["geometry"] = geometry()
    rec = ThreadedRecorder(path, **recorder_options)
    with stop_on_signals() as flag:
        return RealTimeRunner(agent, sinks=[rec], world=world, seed=seed, stop=flag).run(
            duration_ns
        )


__all__ = ["KINDS", "ThreadedRecorder", "record_realtime"]
