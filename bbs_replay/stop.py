"""Stopping a run cleanly on SIGINT, SIGTERM or SIGHUP.

systemd, docker and process supervisors stop a program with SIGTERM, a closed terminal sends
SIGHUP, Ctrl-C sends SIGINT. Within :func:`stop_on_signals` each of them only *sets* a
:class:`StopFlag`; the run (``Agent.run(stop=...)`` or the real-time executor) checks the flag
between two events and ends there as interrupted: components shut down, sinks finished, so
the log is whole, with ``interrupted`` true in its summary. Raising from the handler instead
(Python's default for SIGINT) could cut a sink in the middle of writing a record.

A second signal while the first is being handled raises :class:`Stopped` at once (for a run
stuck in a component that never returns); so does any signal once
:meth:`StopFlag.raise_on_signal` was called (when nothing is left to finish cleanly).
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from types import FrameType

#: the signals handled like Ctrl-C
SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Stopped(KeyboardInterrupt):
    """A run was stopped by a signal; :attr:`exit_status` is the shell's ``128 + signum``."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"stopped by {signal_name(signum)}")

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


class StopFlag:
    """Set once, by a signal handler or any thread; read by a run between events.

    ``signum`` is the signal that set it (``None`` while unset; 0 for :meth:`set` without a
    signal). Setting is a single attribute store, safe in a signal handler.
    """

    __slots__ = ("raise_now", "signum")

    def __init__(self) -> None:
        self.signum: int | None = None
        self.raise_now = False

    def set(self, signum: int = 0) -> None:
        if self.signum is None:
            self.signum = signum

    def is_set(self) -> bool:
        return self.signum is not None

    def raise_on_signal(self) -> None:
        """From now on a signal raises :class:`Stopped` at once (and raise now if one came)."""
        self.raise_now = True
        if self.signum:
            raise Stopped(self.signum)

    @property
    def exit_status(self) -> int:
        """``128 + signum`` once set by a signal (130 for SIGINT, 143 for SIGTERM), else 0."""
        return 128 + self.signum if self.signum else 0


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


@contextlib.contextmanager
def stop_on_signals(flag: StopFlag | None = None) -> Iterator[StopFlag]:
    """Within the block, SIGINT, SIGTERM and SIGHUP set the yielded flag (the first time) or
    raise :class:`Stopped` (a second signal). The previous handlers come back on exit. Only
    the main thread can install handlers; elsewhere the flag is yielded without them."""
    flag = flag if flag is not None else StopFlag()

    def handler(signum: int, frame: FrameType | None) -> None:
        if flag.signum is not None or flag.raise_now:
            flag.set(signum)
            raise Stopped(signum)
        flag.set(signum)

    previous: dict[signal.Signals, object] = {}
    try:
        for sig in SIGNALS:
            previous[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread: no handlers
        pass
    try:
        yield flag
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)  # type: ignore[arg-type]
