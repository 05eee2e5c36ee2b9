"""The what-if options shared by ``bbs replay`` (open loop) and ``bbs resim`` (closed loop);
``cmd_replay.build_what_if`` turns their values into a :class:`~bbs_replay.replay.WhatIf`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import click

_OPTIONS = [
    click.option("--drop", multiple=True, metavar="B", help="What-if: drop behavior B's votes."),
    click.option("--set-priority", multiple=True, metavar="B=P",
                 help="What-if: every vote of B gets priority P."),
    click.option("--scale-priority", multiple=True, metavar="B=F",
                 help="What-if: multiply B's priorities by F (saturating at p_max)."),
    click.option("--scale-lifetime", multiple=True, metavar="[B=]F",
                 help="What-if: multiply lifetimes by F (of B, or of all)."),
    click.option("--add-latency", multiple=True, metavar="[B=]DUR",
                 help="What-if: delay arrivals by DUR, e.g. 50ms (of B, or of all)."),
    click.option("--p-max", type=float, default=None, help="What-if: another maximum priority."),
    click.option("--supersede/--no-supersede", default=None,
                 help="What-if: one vote slot per behavior on or off."),
]  # fmt: skip

WHAT_IF_PARAMS = ("drop", "set_priority", "scale_priority", "scale_lifetime", "add_latency",
                  "p_max", "supersede")  # fmt: skip


def what_if_options() -> Callable[[Any], Any]:
    """Decorate a command with the what-if options (values named as in ``WHAT_IF_PARAMS``)."""

    def deco(f: Any) -> Any:
        for opt in reversed(_OPTIONS):
            f = opt(f)
        return f

    return deco
