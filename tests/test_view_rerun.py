"""The Rerun recording: it verifies, holds the expected entities, and carries a blueprint."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import rerun.chunk as rrc
from click.testing import CliRunner

from bbs_replay import MemorySink
from bbs_replay.cli import main
from bbs_replay.runlog import from_memory
from bbs_replay.sim import build, load_scenario
from recorders.recorder import McapRecorder

# the rerun command installed by rerun-sdk beside this interpreter (the venv need not be active)
RERUN = (
    str(Path(sys.executable).parent / "rerun")
    if (Path(sys.executable).parent / "rerun").exists()
    else (shutil.which("rerun") or "rerun")
)


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    setup = build(load_scenario("default"), seed=1)
    path = tmp_path_factory.mktemp("view") / "run.mcap"
    mem = MemorySink()
    rec = McapRecorder(path, geometry=setup.world.geometry())
    setup.agent.run(
        setup.duration_ns,
        seed=setup.seed,
        sinks=[rec, mem],
        world=setup.world,
        physics_period_ns=setup.physics_period_ns,
        scenario=setup.scenario.text,
    )
    return path


def entity_paths(rrd: Path) -> tuple[set[str], str]:
    reader = rrc.RrdReader(rrd)
    rec = reader.store(store=reader.recordings()[0]).schema()
    paths = {
        line.split(":", 1)[1].strip()
        for line in str(rec).splitlines()
        if line.strip().startswith("Entity path:")
    }
    blueprints = reader.blueprints()
    assert len(blueprints) == 1, "the .rrd carries no blueprint"
    bp = str(reader.store(store=blueprints[0]).schema())
    return paths, bp


def test_bbs_view_writes_a_verified_rrd_with_the_layout(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    res = CliRunner().invoke(main, ["view", str(sim_log), "-o", str(out), "--policy", "plain_mean"])
    assert res.exit_code == 0, res.output
    assert "open it with: rerun" in res.output
    done = subprocess.run(
        [RERUN, "rrd", "verify", str(out)], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr + done.stdout
    paths, bp = entity_paths(out)
    for expected in (
        "/map/banks",
        "/map/buoys",
        "/map/rocks",
        "/map/dock",
        "/map/boat",
        "/map/track",
        "/map/movers",
        "/map/buoys_passed",
        "/effectors/speed/output",
        "/effectors/turn_rate/output",
        "/effectors/turn_rate/votes/track_buoy",
        "/effectors/turn_rate/priority/avoid_obstacle",
        "/effectors/speed/mode",
        "/effectors/speed/override",
        "/effectors/speed/replay/plain_mean",
        "/behaviors/events",
        "/sensors/position/x",
    ):
        assert expected in paths, expected
    assert "ContainerBlueprint" in bp and "ViewBlueprint" in bp
    assert bp.count("ViewBlueprint:class_identifier") >= 1


def test_view_from_memory_without_a_world(tmp_path: Path) -> None:
    from conftest import Fixed

    from analyzers.rerun_view import write_rrd
    from bbs_replay import Agent, Ballot, Effector, hz, millis, seconds

    agent = Agent().add(
        Fixed("b", hz(10), [Ballot("speed", 1.0, 1.0, millis(200))]), Effector("speed", hz(10))
    )
    sink = MemorySink()
    agent.run(seconds(2), sinks=[sink])
    paths = write_rrd(from_memory(sink), tmp_path / "x.rrd")
    assert "effectors/speed/output" in paths and not any(p.startswith("map/") for p in paths)


def test_view_refuses_a_bad_output_name_and_an_unknown_policy(sim_log: Path) -> None:
    res = CliRunner().invoke(main, ["view", str(sim_log), "-o", "x.png"])
    assert res.exit_code != 0 and "must end in .rrd" in res.output
    res = CliRunner().invoke(main, ["view", str(sim_log), "-o", "/nonexistent/dir/x.rrd"])
    assert res.exit_code != 0 and "no such directory" in res.output
    res = CliRunner().invoke(main, ["view", str(sim_log), "--policy", "nope"])
    assert res.exit_code != 0 and "unknown policy 'nope'" in res.output


def test_every_blueprint_query_names_entities_that_exist(sim_log: Path, tmp_path: Path) -> None:
    """Rerun 0.41 has no ``*`` inside a query path: each content expression, with its origin
    substituted, must name an entity that was written (or be a ``/**`` subtree)."""
    import rerun.blueprint as rrb

    from analyzers.rerun_view import blueprint, write_rrd
    from recorders.reader import load

    log = load(sim_log)
    written = {"/" + p for p in write_rrd(log, tmp_path / "q.rrd")}

    def views(node: object) -> list[object]:
        if isinstance(node, rrb.View):
            return [node]
        kids = getattr(node, "contents", None) or getattr(node, "root_container", None)
        if kids is None:
            return []
        kids = kids if isinstance(kids, list | tuple) else [kids]
        return [v for k in kids for v in views(k)]

    found = views(blueprint(log))
    assert len(found) >= 7
    for view in found:
        origin = str(view.origin)
        contents = view.contents or ["$origin/**"]
        for expr in [contents] if isinstance(contents, str) else contents:
            path = str(expr).replace("$origin", origin)
            assert "/*/" not in path, path
            if not path.endswith("/**"):  # a subtree may be empty (no --policy: no replay/)
                assert path in written, path
