"""``bbs demo``: the whole product on the built-in scenario, in under a minute."""

from __future__ import annotations

import textwrap
import time
from pathlib import Path
from typing import Any

import click

from ..policies import available, get_policy
from ..replay import OPEN_LOOP_NOTE, WhatIf
from ..timeutil import to_seconds
from . import main
from .missions import MISSION_HEADER, mission_row
from .output import text_table, write_rrd_file

OVERLAY = ("plain_mean", "priority_wta", "consume_once")


@main.command("demo")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("bbs-demo"),
    show_default=True,
    help="Where to write the files.",
)
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=None,
              help="Seed (default: the scenario's).")  # fmt: skip
def demo_cmd(out_dir: Path, seed: int | None) -> None:
    """Record the built-in boat scenario, replay it under every built-in policy, re-simulate
    it under each, report who steered, and write the .mcap and a Rerun .rrd."""
    from recorders.recorder import McapRecorder

    from ..sim import build, load_scenario
    from ..stop import stop_on_signals
    from .cmd_record import run_recorded
    from .cmd_run import exit_interrupted, stop_status

    t_start = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    mcap_path, rrd_path = out_dir / "run.mcap", out_dir / "run.rrd"
    scenario = load_scenario("default")
    builtin = [p.name for p in available() if p.fuse.__module__.startswith("bbs_replay.")]
    policies = [scenario.policy] + [p for p in builtin if p != scenario.policy]

    if _first_compile():
        click.echo("(the first run in this environment builds the compiled kernels: about "
                   "30 s more; they are cached for every later command)", err=True)  # fmt: skip
    click.secho("1. record", bold=True)
    setup = build(scenario, seed=seed)
    with stop_on_signals() as flag:
        with McapRecorder(mcap_path, geometry=setup.world.geometry()) as rec:
            try:
                summary = run_recorded(setup, rec, stop=flag)
            except KeyboardInterrupt as err:  # a second signal: the file is finished anyway
                exit_interrupted(rec, mcap_path, stop_status(flag, err))
        if flag.is_set():
            exit_interrupted(rec, mcap_path, stop_status(flag))
        # the log is whole: from here on a signal stops the demo at once (exit 128 + signum)
        flag.raise_on_signal()
        _rest(scenario, seed, summary, mcap_path, rrd_path, policies, t_start)


def _first_compile(cache: Path | None = None) -> bool:
    """Whether numba's cache beside the package (or ``cache``) holds no replay kernel yet,
    so that this run compiles them; unknown, and so False, when ``NUMBA_CACHE_DIR`` puts
    the cache elsewhere."""
    import os

    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    if cache is None:
        cache = Path(__file__).resolve().parents[1] / "policies" / "__pycache__"
    return not any(cache.glob("kernels.*.nbi"))


def _rest(
    scenario: Any,
    seed: int | None,
    summary: Any,
    mcap_path: Path,
    rrd_path: Path,
    policies: list[str],
    t_start: float,
) -> None:
    from analyzers.render import render
    from analyzers.report import build_report
    from analyzers.rerun_view import write_rrd
    from recorders.reader import load

    from ..sim import simulate
    from .cmd_replay import replay_table, run_replay

    m = summary.mission
    used_seed = scenario.seed if seed is None else seed
    click.echo(
        f"   scenario 'default', policy {scenario.policy}, seed {used_seed}: "
        f"{to_seconds(summary.end_ns):.1f} s simulated, {summary.votes} votes, "
        f"{summary.outputs} outputs"
    )
    click.echo(
        f"   mission: {m.get('buoys_passed')}/{m.get('buoys_total')} buoys, "
        f"{m.get('collisions')} collisions, docked: {'yes' if m.get('docked') else 'no'}"
    )
    click.echo(f"   -> {mcap_path}")

    log = load(mcap_path)
    click.secho(
        f"\n2. replay the logged votes under {len(policies)} policies (open-loop)", bold=True
    )
    rows, _ = run_replay(log, [get_policy(p) for p in policies], WhatIf(), None, "auto")
    click.echo(replay_table(rows, int(log.start_ns)))
    exact = all(r["frac_changed"] == 0.0 for r in rows if r["policy"] == log.config.policy)
    click.echo(f"   the live policy replayed bit for bit: {'yes' if exact else 'NO'}")

    click.secho("\n3. re-simulate under each policy (closed-loop: the boat follows it)", bold=True)
    table = []
    for p in policies:
        res = simulate(scenario, seed=seed, policy=p)
        table.append(mission_row(p, res.mission))
    click.echo(text_table(table, MISSION_HEADER))

    click.secho("\n4. who steered: the influence report (bbs report)", bold=True)
    click.echo(render(build_report(log)).rstrip())

    click.secho("\n5. pictures", bold=True)
    paths = write_rrd_file(rrd_path, lambda: write_rrd(log, rrd_path, policies=OVERLAY))
    click.echo(f"   {len(paths)} entities: the canal map, votes and outputs per effector, with")
    click.echo(f"   the outputs re-fused under {', '.join(OVERLAY)} overlaid")
    click.echo(f"   -> {rrd_path}")

    click.echo("\n" + textwrap.fill(f"note: {OPEN_LOOP_NOTE}.", 100))
    click.secho(f"\ndone in {time.perf_counter() - t_start:.1f} s. Next:", bold=True)
    for cmd, what in [
        (f"rerun {rrd_path}", "look at the run in the Rerun viewer"),
        (f"bbs info {mcap_path}", "what the log holds"),
        (f"bbs report {mcap_path} --policy consume_once", "influence, live vs another policy"),
        (f"bbs replay {mcap_path} --policy weighted --drop wander --scale-lifetime 0.5",
         "what-if changes"),
        ("bbs record -o my.mcap --scenario harder --seed 3", "record another run"),
    ]:  # fmt: skip
        click.echo(f"  {what}:\n      {cmd}")
