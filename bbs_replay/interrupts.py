"""Telling a stop the user asked for from user code that raises.

User code (a sensor, a behavior, an effector callback, a policy) may raise anything,
``SystemExit`` and other ``BaseException`` subclasses included; the runtime isolates all of it
as that component's fault (docs/runtime.md). The one thing it lets through is a real Ctrl-C:
while :func:`watch_sigint` is active, a SIGINT handler notes that the signal came, so a
``KeyboardInterrupt`` raised by the signal stops the run and one raised by user code's own
``raise`` is a fault. Outside :func:`watch_sigint` the two cannot be told apart and every
``KeyboardInterrupt`` stops. :class:`bbs_replay.stop.Stopped` (the second signal under
``stop_on_signals``) always stops.

:func:`register_stop` adds another exception class that always stops.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType
from typing import Any

from .stop import Stopped

_STOPS: list[type[BaseException]] = [Stopped]  # raised by bbs_replay.stop's handlers
_state: dict[str, Any] = {"depth": 0, "seen": False}


def register_stop(cls: type[BaseException]) -> None:
    """Make ``cls`` a stop (never isolated as a fault), e.g. the exception a signal handler
    raises to end a run."""
    if cls not in _STOPS:
        _STOPS.append(cls)


@contextlib.contextmanager
def watch_sigint() -> Iterator[None]:
    """Within this block a real Ctrl-C is told apart from a ``KeyboardInterrupt`` that user
    code raises: the SIGINT handler in place (Python's default, or one such as
    :func:`bbs_replay.stop.stop_on_signals`') is wrapped so that it first notes the signal.
    Only in the main thread (the only one signals reach); nests."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old: Any = None
    installed = False
    if _state["depth"] == 0:
        _state["seen"] = False
        with contextlib.suppress(ValueError, TypeError):
            old = signal.getsignal(signal.SIGINT)
            if callable(old):
                previous = old

                def handler(signum: int, frame: FrameType | None) -> Any:
                    _state["seen"] = True
                    return previous(signum, frame)

                signal.signal(signal.SIGINT, handler)
                installed = True
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        if installed:
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(signal.SIGINT, old)


def is_stop(err: BaseException) -> bool:
    """Whether ``err``, raised while user code ran, is a stop to pass on (a real Ctrl-C, or a
    registered stop such as :class:`bbs_replay.stop.Stopped`) rather than that code's fault.
    In a thread other than the main one a ``KeyboardInterrupt`` is never a signal's."""
    if isinstance(err, tuple(_STOPS)):
        return True
    if isinstance(err, KeyboardInterrupt):
        if threading.current_thread() is not threading.main_thread():
            return False
        return _state["depth"] == 0 or bool(_state["seen"])
    return False


def describe(err: BaseException) -> str:
    """``Type: message`` of an exception, for a fault event (a message that fails to print
    is replaced, never raised)."""
    try:
        text = str(err)
    except Exception:  # a user's __str__ may raise
        text = "<unprintable>"
    return f"{type(err).__name__}: {text}" if text else type(err).__name__
