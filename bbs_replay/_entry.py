"""The ``bbs`` command's entry point: the command line, with a Ctrl-C at any moment (also
during the second or so of imports before a command starts) ending in one line and exit
status 130, never a traceback."""

from __future__ import annotations

import signal
import sys
from types import FrameType
from typing import Any

# Between this module's import and main()'s ``try`` the generated ``bbs`` script runs a line
# of its own, where a Ctrl-C would print a traceback: from here until main() starts, SIGINT
# is only noted, and main() ends at once with the usual line if one came. (Only when SIGINT
# has Python's default handler: an ignored SIGINT, as under nohup, stays ignored.)
_early: list[int] = []
_previous: Any = None


def _note(signum: int, frame: FrameType | None) -> None:
    _early.append(signum)


try:
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        _previous = signal.signal(signal.SIGINT, _note)
except (ValueError, OSError):  # not the main thread: nothing to catch early
    pass


def main() -> None:
    try:
        if _previous is not None:
            signal.signal(signal.SIGINT, _previous)
        if _early:
            raise KeyboardInterrupt
        from .cli import main as cli

        cli()
    except KeyboardInterrupt:
        sys.stderr.write("\nbbs: interrupted\n")
        sys.exit(130)


if __name__ == "__main__":
    main()
