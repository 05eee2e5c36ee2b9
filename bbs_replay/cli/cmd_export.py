"""``bbs export``: re-fused outputs as a ROS 2 bag of Twist (``docs/ros2.md``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
import numpy as np

from ..errors import BBSError
from ..policies import get_policy
from ..replay import prepare, replay_prepared
from ..replay.compare import published
from . import main
from .params import (
    build_what_if,
    parse_assignments,
    parse_ticks,
    ticks_option,
    what_if_options,
)

TWIST_FIELDS = ("linear_x", "linear_y", "linear_z", "angular_x", "angular_y", "angular_z")


@main.command("export")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@click.option("--policy", required=True, metavar="P", help="The policy to re-fuse with.")
@click.option(
    "-o", "--output", required=True, type=click.Path(path_type=Path), help="The bag to write."
)
@click.option(
    "--topic",
    default=None,
    help="Topic of the Twist messages (default: the imported mux output, else /cmd_vel_out).",
)
@click.option(
    "--field",
    "fields",
    multiple=True,
    metavar="FIELD=EFFECTOR",
    help="Which effector fills a Twist field, e.g. linear_x=speed (repeatable; default: "
    "effectors named like the fields).",
)
@click.option(
    "--inputs/--no-inputs",
    default=True,
    show_default=True,
    help="Also write an imported log's inputs and locks back on their topics.",
)
@click.option(
    "--storage",
    type=click.Choice(["mcap", "sqlite3"]),
    default="mcap",
    show_default=True,
    help="The rosbag2 storage.",
)
@ticks_option
@what_if_options
def export_cmd(
    log_path: Path,
    policy: str,
    output: Path,
    topic: str | None,
    fields: tuple[str, ...],
    inputs: bool,
    storage: str,
    ticks: str,
    **what_if_opts: Any,
) -> None:
    """Re-fuse LOG.mcap under policy P and write the outputs as a ROS 2 bag of
    geometry_msgs/Twist (a rosbag2 directory), ready for `ros2 bag play`.

    An event-driven effector publishes only where the policy is not idle.
    """
    from recorders.reader import load
    from recorders.ros2 import export_bag

    pol = get_policy(policy)
    what_if = build_what_if(**what_if_opts)
    tick_choice = parse_ticks(ticks)
    mapping = parse_assignments(fields, what="--field")
    for f in mapping:
        if f not in TWIST_FIELDS:
            raise click.BadParameter(f"--field {f}: not a Twist field ({', '.join(TWIST_FIELDS)})")
    log = load(log_path)
    specs = log.config.effectors
    if not mapping:
        mapping = {f: f for f in TWIST_FIELDS if f in specs}
    for f, e in mapping.items():
        if e not in specs:
            raise BBSError(f"--field {f}={e}: the log has no effector {e!r} "
                           f"(it has: {', '.join(specs)})")  # fmt: skip
    if not mapping:
        raise BBSError(
            f"{log_path}: no effector is named like a Twist field; map some with "
            "--field linear_x=EFFECTOR"
        )
    ros2 = log.config.agent.get("ros2")
    if topic is None:
        topic = "/cmd_vel_out"
        if isinstance(ros2, dict) and isinstance(ros2.get("output"), dict):
            topic = str(ros2["output"].get("topic", topic))
    prep = prepare(log, what_if, sorted(set(mapping.values())), ticks=tick_choice)
    rows: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for e in prep.specs:
        rep = replay_prepared(prep, e, pol)
        keep = published(rep, prep.specs[e].event_driven)
        rows[e] = (rep.t_ns[keep], rep.value[keep])
    res = export_bag(output, rows, topic=topic, fields=mapping, log=log, with_inputs=inputs,
                     storage=storage)  # fmt: skip
    parts = ", ".join(f"{t} {n}" for t, n in res.topics.items())
    click.echo(f"wrote {res.path} ({storage}): {res.outputs} Twist messages under {pol.name} "
               f"on {res.topic}; topics: {parts}")  # fmt: skip
    for note in res.notes:
        click.echo(f"note: {note}")
