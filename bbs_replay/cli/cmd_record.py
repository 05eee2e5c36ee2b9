"""``bbs record -o run.mcap``: run a simulation and record it, with a progress bar; with
``--realtime``, against the wall clock (the world stepped in real time)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from ..errors import WriteError
from ..sinks import RunSummary
from ..stop import StopFlag
from ..timeutil import NS_PER_S
from . import main
from .output import STDOUT, log_output_options, log_target, warn
from .params import Duration


@main.command("record")
@log_output_options
@click.option(
    "--scenario", default="default", show_default=True,
    help="A built-in scenario name or a scenario .toml file.",
)  # fmt: skip
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=None,
              help="Seed (default: the scenario's).")  # fmt: skip
@click.option(
    "--duration", type=Duration(minimum=1), default=None,
    help="Simulated time, e.g. 60s, 1.5min; a bare number is seconds (default: the "
    "scenario's; the run also ends soon after docking).",
)  # fmt: skip
@click.option("--policy", default=None, help="Fusion policy (default: the scenario's).")
@click.option(
    "--compression", type=click.Choice(["zstd", "lz4", "none"]), default="zstd",
    show_default=True, help="Chunk compression.",
)  # fmt: skip
@click.option(
    "--writer", type=click.Choice(["auto", "process", "inline"]), default="auto",
    show_default=True,
    help="Where a simulated run's log is encoded and written: a writer process (off the "
    "simulation's core), in the simulation's process, or auto: a process when a core is "
    "free (more than one usable, counting the CPU affinity and a cgroup's CPU quota, and "
    "the last minute's load average leaving at least one idle). The log's bytes are the "
    "same.",
)  # fmt: skip
@click.option(
    "--realtime", is_flag=True,
    help="Run against the wall clock (the world stepped in real time), recorded without "
    "blocking the components.",
)  # fmt: skip
def record_cmd(
    output: Path,
    force: bool,
    scenario: str,
    seed: int | None,
    duration: int | None,
    policy: str | None,
    compression: str,
    writer: str,
    realtime: bool,
) -> None:
    """Run a simulation and record every reading, vote, output and event to an MCAP log.
    Ctrl-C, SIGTERM and SIGHUP stop it with the log finished (exit status 130, 143, 129)."""
    from recorders import process
    from recorders.recorder import McapRecorder
    from recorders.threaded import ThreadedRecorder

    # Why a writer process by default: encoding and writing the log on the simulation's core
    # costs about 40% of a recorded run's wall time, in a writer process on a free core about
    # 20% (docs/benchmarks.md); started first, it imports while the simulation is built. With
    # no core free it only adds its start-up and its work to the simulation's: in-process then.
    use_writer = not realtime and (
        writer == "process" or (writer == "auto" and process.a_core_is_free())
    )
    target = log_target(output, force)
    if use_writer:
        process.prestart()

    from ..sim import build, load_scenario, warm_up
    from ..sim.scenario import check_run_length
    from ..stop import stop_on_signals
    from .cmd_run import (
        exit_interrupted,
        realtime_line,
        record_realtime,
        stop_status,
    )

    sc = load_scenario(scenario)
    if duration is not None:
        check_run_length(sc.config, duration / NS_PER_S, "--duration")
    setup = build(sc, seed=seed, policy=policy)
    duration_ns = setup.duration_ns if duration is None else duration
    rec: Any
    if realtime:
        warm_up(sc)  # the compiled simulation ready before the wall clock starts
        rec = ThreadedRecorder(target, compression=compression, geometry=setup.world.geometry())
    elif use_writer:
        rec = process.ProcessRecorder(
            target, compression=compression, geometry=setup.world.geometry()
        )
    else:
        rec = McapRecorder(target, compression=compression, geometry=setup.world.geometry())
    done = {"t": 0}
    bar: Any
    with (
        stop_on_signals() as flag,
        click.progressbar(
            length=duration_ns, label=f"recording {output.name}", file=sys.stderr,
            show_eta=True, item_show_func=lambda _x: None,
        ) as bar,
    ):  # fmt: skip

        def progress(t_ns: int) -> None:
            bar.update(t_ns - done["t"])
            done["t"] = t_ns

        try:
            if realtime:
                summary = record_realtime(
                    setup.agent, setup.world, rec, duration_ns, flag, seed=setup.seed,
                    scenario=setup.scenario.text, physics_period_ns=setup.physics_period_ns,
                    progress=progress,
                )  # fmt: skip
            else:
                summary = run_recorded(setup, rec, duration_ns, progress, stop=flag)
        except WriteError as err:
            if output != STDOUT and not _has_data(output):  # nothing to recover
                raise WriteError(output, OSError(f"{err.cause}; nothing was written")) from err
            raise WriteError(output, OSError(
                f"{err.cause}; the log holds the chunks completed before the error "
                f"(bbs recover {output} -o FIXED.mcap makes a whole file of them)"
            )) from err  # fmt: skip
        except KeyboardInterrupt as err:  # a second signal: the file is finished all the same
            exit_interrupted(rec, output, stop_status(flag, err))
        if flag.is_set():
            exit_interrupted(rec, output, stop_status(flag))
        bar.update(duration_ns - done["t"])
    if isinstance(rec, process.ProcessRecorder):
        rec.close()  # finished: the writer let go now, not by a finalizer at exit
    if getattr(rec, "fallback", None):  # one line (the writer's own output is not shown)
        warn(f"{output}: {rec.fallback}; recorded in this process")
    m = summary.mission
    mission = (
        f"; {m.get('buoys_passed')}/{m.get('buoys_total')} buoys, "
        f"{m.get('collisions')} collisions, {'docked' if m.get('docked') else 'not docked'}"
        if m
        else ""
    )
    length = summary.end_ns - (rec.start_ns or 0)
    click.echo(
        f"recorded {length / NS_PER_S:.2f} s to {output}: {summary.votes} votes, "
        f"{summary.outputs} outputs, {summary.readings} readings, {summary.events} events"
        f"{mission}{realtime_line(summary) if realtime else ''}",
        err=output == STDOUT,  # the log itself is on stdout
    )


def _has_data(path: Path) -> bool:
    try:
        return path.stat().st_size > 0
    except OSError:
        return False


def run_recorded(
    setup: Any,
    rec: Any,
    duration_ns: int | None = None,
    progress: Any = None,
    stop: StopFlag | None = None,
) -> RunSummary:
    """Run a simulation ``setup`` (``bbs_replay.sim.build``) with ``rec`` as its sink;
    ``stop`` ends it early (see ``bbs_replay.stop``)."""
    return setup.run(duration_ns, [rec], progress, stop)  # type: ignore[no-any-return]
