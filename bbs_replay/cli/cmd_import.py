"""``bbs import``: a ROS 2 bag of twist_mux inputs as a bbs log (``docs/ros2.md``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import click

from . import main
from .output import format_option, json_text, log_output_options, log_target
from .params import DURATION


@main.command("import")
@click.argument("bag", metavar="BAG", type=click.Path(path_type=Path))
@click.option(
    "--twist-mux",
    "config",
    required=True,
    metavar="CONFIG.yaml",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The twist_mux configuration (topics and locks; with or without ros__parameters).",
)
@log_output_options
@click.option(
    "--output-topic",
    default="cmd_vel_out",
    show_default=True,
    help="The mux output topic (its messages become the effectors' logged outputs).",
)
@click.option(
    "--namespace",
    default="/",
    show_default=True,
    help="The mux's namespace, for relative topic names in the config.",
)
@click.option(
    "--match-window",
    type=DURATION,
    default="50ms",
    show_default=True,
    help="How far an output may be from the input message it forwards.",
)
@format_option(("text", "json"))
def import_cmd(
    bag: Path,
    config: Path,
    output: Path,
    force: bool,
    output_topic: str,
    namespace: str,
    match_window: int,
    fmt: str,
) -> None:
    """Import a ROS 2 bag (rosbag2 directory, .mcap, .db3; ROS 1 .bag) of twist_mux inputs.

    Each input topic becomes a behavior voting on the Twist components (event-driven
    effectors), locks and other numeric topics become sensors, and the mux output becomes
    the logged outputs, so that `bbs replay OUT --policy twist_mux` reproduces it.
    """
    from recorders.ros2 import import_bag

    target = log_target(output, force)
    rep = import_bag(bag, config, target, output_topic=output_topic, namespace=namespace,
                     match_window_ns=match_window)  # fmt: skip
    rep.out = str(output)
    to_stderr = not isinstance(target, Path)  # the log itself goes to standard output
    if fmt == "json":
        text = json_text(dataclasses.asdict(rep))
    else:
        text = render_text(dataclasses.asdict(rep))
    click.echo(text, err=to_stderr)


def render_text(r: dict[str, Any]) -> str:
    n_in = sum(r["inputs"].values())
    lines = [
        f"imported {r['bag']} -> {r['out']}: {len(r['inputs'])} inputs ({n_in} messages), "
        f"{len(r['locks'])} locks, {len(r['sensors'])} other sensors; effectors "
        + ", ".join(r["effectors"])
    ]
    if r["outputs"]:
        lines.append(
            f"output {r['output_topic']}: {r['outputs']} messages, {r['matched']} matched to the "
            f"input message they forward (largest shift {r['max_shift_ns'] / 1e6:.3f} ms)"
        )
    else:
        lines.append(
            f"no {r['output_topic']} in the bag: replay with --ticks arrivals or --ticks 50hz"
        )
    for name in r["missing_inputs"]:
        lines.append(f"note: input {name} has no messages in the bag")
    for topic, why in r["skipped"].items():
        lines.append(f"skipped {topic} ({why})")
    lines.append(f"next: bbs replay {r['out']} --policy twist_mux --policy weighted")
    return "\n".join(lines)
