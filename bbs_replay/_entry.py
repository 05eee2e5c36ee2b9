"""The ``bbs`` command's entry point: the command line, with a Ctrl-C at any moment (also
during the second or so of imports before a command starts) ending in one line and exit
status 130, never a traceback."""

from __future__ import annotations

import sys


def main() -> None:
    try:
        from .cli import main as cli

        cli()
    except KeyboardInterrupt:
        sys.stderr.write("\nbbs: interrupted\n")
        sys.exit(130)


if __name__ == "__main__":
    main()
