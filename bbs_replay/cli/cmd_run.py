"""``bbs run MODULE:FACTORY -o run.mcap``: a user's own agent, in real time, recorded.

Also the helpers every command that writes a log shares: stopping on SIGINT, SIGTERM and
SIGHUP with a whole file and the signal's exit status, and the real-time recording itself
(``bbs record --realtime`` uses it too).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import click

from ..agent import Agent
from ..errors import ConfigError
from ..sinks import RunSummary
from ..stop import StopFlag, signal_name
from ..timeutil import NS_PER_S
from . import main
from .output import STDOUT, log_output_options, log_target
from .params import Duration


def exit_interrupted(rec: Any, output: Path, status: int) -> NoReturn:
    """Say what the finished log holds after a stop, and exit with the signal's status
    (``128 + signum``: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP)."""
    c = rec.counts
    end = rec.summary.end_ns if rec.summary is not None else rec.last_t_ns
    t = (end - (rec.start_ns or 0)) / NS_PER_S
    why = signal_name(status - 128) if status > 128 else "a stop request"
    click.echo("", err=True)
    # a second signal while a writer process finished the file: it finishes it on its own
    # (bbs record waits for it as it exits), with what was sent to it
    if getattr(rec, "finishing", False):
        how = "is being finished by the writer process"
    elif getattr(rec, "complete", True) is False and getattr(rec, "finished", False):
        # a second signal cut the file's finish short: its complete chunks are kept
        how = (f"was cut while being finished (bbs recover {output} -o FIXED.mcap makes a "
               "whole file of its complete chunks)")  # fmt: skip
    else:
        how = "is finished"
    click.echo(
        f"interrupted at t={t:.2f} s ({why}); the log holds {c['votes']} votes, "
        f"{c['outputs']} outputs, {c['readings']} readings and {c['events']} events "
        f"and {how}: {output}",
        err=True,
    )
    sys.exit(status)


def stop_status(flag: StopFlag, err: BaseException | None = None) -> int:
    status = getattr(err, "exit_status", 0) or flag.exit_status
    return status or 130


def realtime_line(summary: RunSummary) -> str:
    """Deadline misses and drops, for the closing line of a real-time run."""
    misses = sum(summary.deadline_misses.values())
    dropped = sum(summary.dropped.values())
    worst = max(summary.deadline_misses.items(), key=lambda kv: kv[1], default=None)
    tail = f" (most: {worst[0]} {worst[1]})" if worst else ""
    return f"; {misses} deadline misses{tail}, {dropped} records dropped"


def record_realtime(
    agent: Agent,
    world: Any,
    rec: Any,
    duration_ns: int | None,
    flag: StopFlag,
    *,
    seed: int = 0,
    scenario: str = "",
    physics_period_ns: int = 10_000_000,
    progress: Callable[[int], None] | None = None,
) -> RunSummary:
    """Run ``agent`` (and ``world``) in real time into the non-blocking recorder ``rec``."""
    from ..realtime import RealTimeRunner

    runner = RealTimeRunner(
        agent, sinks=[rec], world=world, physics_period_ns=physics_period_ns, seed=seed,
        scenario=scenario, stop=flag, progress=progress,
    )  # fmt: skip
    return runner.run(duration_ns)


def load_factory(spec: str) -> tuple[Agent, Any]:
    """Call a user's ``module:function``; it returns an ``Agent`` or ``(Agent, world)``."""
    from ..policies.registry import user_object

    mod_name, sep, attr = spec.rpartition(":")
    if not sep or not mod_name or not attr:
        raise ConfigError(f"{spec!r}: name a factory as MODULE:FUNCTION (e.g. mybot:make_agent)")
    fn = user_object(spec, ConfigError, spec)
    if not callable(fn):
        raise ConfigError(f"{spec}: {attr!r} in module {mod_name!r} is not a function")
    try:
        made = fn()
    except Exception as err:
        raise ConfigError(f"{spec}: the factory raised {type(err).__name__}: {err}") from err
    world = None
    if isinstance(made, tuple) and len(made) == 2:
        made, world = made
    if not isinstance(made, Agent):
        raise ConfigError(
            f"{spec}: the factory must return an Agent or (Agent, world), got {type(made).__name__}"
        )
    return made, world


@main.command("run")
@click.argument("factory", metavar="MODULE:FACTORY")
@log_output_options
@click.option(
    "--duration", type=Duration(minimum=1), default=None,
    help="How long to run, e.g. 30s or 2min (default: until Ctrl-C, SIGTERM or SIGHUP).",
)  # fmt: skip
@click.option("--seed", type=int, default=0, show_default=True, help="Seed recorded in the log.")
@click.option(
    "--compression", type=click.Choice(["zstd", "lz4", "none"]), default="zstd",
    show_default=True, help="Chunk compression.",
)  # fmt: skip
def run_cmd(
    factory: str, output: Path, force: bool, duration: int | None, seed: int, compression: str
) -> None:
    """Run your own agent in real time and record it: FACTORY is a function of yours
    returning an Agent, or (Agent, world); MODULE is found in the current directory first,
    or give a path to a .py file. Stops cleanly on Ctrl-C, SIGTERM or SIGHUP: the log is
    finished with its summary, and the exit status is the signal's (130, 143, 129)."""
    from recorders.threaded import ThreadedRecorder

    from ..stop import stop_on_signals

    if duration is not None and duration >= 10**9 * NS_PER_S:
        raise ConfigError(f"--duration must be under 1e9 s, got {duration / NS_PER_S:g} s")
    target = log_target(output, force)
    duration_ns = duration
    agent, world = load_factory(factory)
    geometry = world.geometry() if hasattr(world, "geometry") else None
    rec = ThreadedRecorder(target, compression=compression, geometry=geometry)
    until = f"for {duration / NS_PER_S:g} s" if duration is not None else "until stopped"
    click.echo(
        f"running {factory} in real time {until} (Ctrl-C or SIGTERM stops it) -> {output}",
        err=True,
    )
    with stop_on_signals() as flag:
        try:
            summary = record_realtime(agent, world, rec, duration_ns, flag, seed=seed)
        except KeyboardInterrupt as err:  # a second signal: the file is finished all the same
            exit_interrupted(rec, output, stop_status(flag, err))
    if flag.is_set():
        exit_interrupted(rec, output, stop_status(flag))
    click.echo(
        f"recorded {(summary.end_ns - (rec.start_ns or 0)) / NS_PER_S:.2f} s to {output}: "
        f"{summary.votes} votes, {summary.outputs} outputs, {summary.readings} readings, "
        f"{summary.events} events{realtime_line(summary)}",
        err=output == STDOUT,  # the log itself is on stdout
    )
