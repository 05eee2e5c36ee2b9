"""The ``bbs`` command line.

Three layers (as in rosbags): this module wires click commands; each ``cmd_*`` module holds
one command, which calls library functions that do the work and raise :class:`BBSError`;
the group below turns those errors (and missing files) into one line on stderr and a
non-zero exit, never a traceback.
"""

from __future__ import annotations

import sys
from typing import Any

import click

from .._version import __version__
from ..errors import BBSError
from ..interrupts import watch_sigint
from ..replay.whatif import WhatIfError
from ..stop import Stopped
from .output import printable


class _UsageLine(click.ClickException):
    """A bad option or argument as one line (click's own usage error prints four), with
    click's usage exit status, 2."""

    exit_code = 2


class _Group(click.Group):
    def invoke(self, ctx: click.Context) -> Any:
        try:
            with watch_sigint():  # a real Ctrl-C stops; user code raising one is its fault
                result = super().invoke(ctx)
                sys.stdout.flush()
                return result
        except click.UsageError as err:
            where = f"bbs {err.ctx.info_name}" if err.ctx and err.ctx.info_name else "bbs"
            raise _UsageLine(f"{err.format_message()} (see {where} --help)") from err
        except WhatIfError as err:  # the library names the field; the user typed a flag
            from .params import what_if_message

            raise click.ClickException(printable(what_if_message(err))) from err
        except BBSError as err:
            raise click.ClickException(printable(str(err))) from err
        except (FileNotFoundError, IsADirectoryError, PermissionError) as err:
            if err.filename is None:
                raise click.ClickException(printable(str(err))) from err
            raise click.ClickException(
                printable(f"{err.filename}: {err.strerror or err}")
            ) from err
        except BrokenPipeError:  # `bbs ... | head` is fine
            sys.stderr.close()
            return None
        except Stopped as err:  # SIGINT, SIGTERM or SIGHUP where no log was being written
            click.echo(f"\n{err}", err=True)
            sys.exit(err.exit_status)
        except OSError as err:  # writing stdout (a full disk under `bbs ... > file`)
            where = err.filename if err.filename is not None else "standard output"
            raise click.ClickException(
                printable(f"{where}: cannot write: {err.strerror or err}")
            ) from err
        except KeyboardInterrupt:
            click.echo("\nbbs: interrupted", err=True)
            sys.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="bbs")
def main() -> None:
    """bbs-replay: record, replay and analyze behavior-based robots."""


def _register() -> None:
    # Each command lives in its own module; importing it adds it to ``main``.
    from . import (  # noqa: F401
        cmd_cat,
        cmd_demo,
        cmd_doctor,
        cmd_export,
        cmd_filter,
        cmd_import,
        cmd_info,
        cmd_merge,
        cmd_policies,
        cmd_record,
        cmd_recover,
        cmd_replay,
        cmd_report,
        cmd_resim,
        cmd_run,
        cmd_sweep,
        cmd_view,
    )


_register()
