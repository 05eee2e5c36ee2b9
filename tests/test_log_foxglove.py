"""Logs that Foxglove shows whole: the Foxglove topics against the official definitions
(``foxglove-schemas-protobuf``), the static scene on its own topic, the boat's frame
transform, the layout file in docs/, and what ``bbs view`` adds for Rerun."""

from __future__ import annotations

import importlib
import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
from google.protobuf import descriptor_pb2
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from bbs_replay.sim import build, load_scenario
from recorders.recorder import McapRecorder

fsp = pytest.importorskip("foxglove_schemas_protobuf")
DOCS = Path(__file__).parents[1] / "docs"


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    setup = build(load_scenario("default"), seed=2)
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    geometry = setup.world.geometry()
    with McapRecorder(path, geometry=geometry) as rec:
        setup.agent.run(setup.duration_ns, seed=setup.seed, sinks=[rec], world=setup.world,
                        physics_period_ns=setup.physics_period_ns,
                        scenario=setup.scenario.text)  # fmt: skip
    return path, geometry


def messages(path: Path) -> dict[str, list[tuple[int, Any, Any, bytes]]]:
    """topic -> (log_time, schema, channel, data) in log order."""
    out: dict[str, list[tuple[int, Any, Any, bytes]]] = defaultdict(list)
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            out[channel.topic].append((msg.log_time, schema, channel, msg.data))
    return out


def official(file_name: str) -> descriptor_pb2.FileDescriptorProto:
    mod = importlib.import_module(f"foxglove_schemas_protobuf.{Path(file_name).stem}_pb2")
    fd = descriptor_pb2.FileDescriptorProto()
    mod.DESCRIPTOR.CopyToProto(fd)
    return fd


def shape(fd: descriptor_pb2.FileDescriptorProto) -> Any:
    def msg(m: descriptor_pb2.DescriptorProto) -> Any:
        return (
            m.name,
            sorted((f.name, f.number, f.type, f.label, f.type_name) for f in m.field),
            sorted((e.name, [(v.name, v.number) for v in e.value]) for e in m.enum_type),
            sorted(msg(n) for n in m.nested_type),
        )

    return (fd.package, sorted(fd.dependency), sorted(msg(m) for m in fd.message_type))


def test_the_foxglove_topics_match_the_official_definitions(sim: tuple[Path, Any]) -> None:
    path, _ = sim
    msgs = messages(path)
    fox = {t: m for t, m in msgs.items() if m[0][1].name.startswith("foxglove.")}
    assert set(fox) == {"/world/boat", "/world/scene", "/world/static", "/world/tf"}
    for topic, rows in fox.items():
        schema = rows[0][1]
        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        checked = 0
        for fd in fds.file:
            if fd.name.startswith("foxglove/"):
                assert shape(fd) == shape(official(fd.name)), (topic, fd.name)
                checked += 1
        assert checked >= 1
        # every message decodes with the official class to what our schema decodes
        short = schema.name.split(".")[1]
        cls = getattr(importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2"), short)
        ours = DecoderFactory().decoder_for("protobuf", schema)
        assert ours is not None
        for _, _, _, data in rows[:: max(1, len(rows) // 50)]:
            assert MessageToDict(cls.FromString(data)) == MessageToDict(ours(data)), topic


def test_the_static_topic_holds_the_whole_scene_once_at_start(sim: tuple[Path, Any]) -> None:
    path, geometry = sim
    msgs = messages(path)
    cls = fsp.SceneUpdate_pb2.SceneUpdate
    (static,) = msgs["/world/static"]
    assert static[0] == 0  # the run's start: a seek anywhere later finds it
    entities = {e.id: e for e in cls.FromString(static[3]).entities}
    fixed = [o for o in geometry["obstacles"] if not o.get("moving")]
    want = ({f"bank/{i}" for i in range(len(geometry["banks"]))}
            | {f"buoy/{i}" for i in range(len(geometry["buoys"]))}
            | {f"obstacle/{o['name']}" for o in fixed} | {"dock", "boat"})  # fmt: skip
    assert set(entities) == want
    for i, bank in enumerate(geometry["banks"]):
        pts = [(p.x, p.y) for p in entities[f"bank/{i}"].lines[0].points]
        assert pts == [(float(p[0]), float(p[1])) for p in bank]
    for i, b in enumerate(geometry["buoys"]):
        pos = entities[f"buoy/{i}"].spheres[0].pose.position
        assert (pos.x, pos.y) == (b["x"], b["y"])
    assert all(not e.HasField("lifetime") for e in entities.values())  # shown forever
    assert entities["boat"].frame_id == "boat" and entities["boat"].cubes
    # the moving obstacles, and only they, are on /world/scene
    moving = {f"obstacle/{o['name']}" for o in geometry["obstacles"] if o.get("moving")}
    ids = {e.id for _, _, _, d in msgs["/world/scene"] for e in cls.FromString(d).entities}
    assert ids == moving


def test_the_boat_frame_follows_the_boat(sim: tuple[Path, Any]) -> None:
    path, _ = sim
    msgs = messages(path)
    tf_rows, state_rows = msgs["/world/tf"], msgs["/world/state"]
    assert len(tf_rows) == len(state_rows) > 100
    dec = DecoderFactory().decoder_for("protobuf", state_rows[0][1])
    assert dec is not None
    cls = fsp.FrameTransform_pb2.FrameTransform
    for (t, _, _, d), (ts, _, _, ds) in list(zip(tf_rows, state_rows, strict=True))[::37]:
        tf, st = cls.FromString(d), dec(ds)
        assert t == ts and tf.timestamp.ToNanoseconds() == t
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "boat")
        assert (tf.translation.x, tf.translation.y) == (st.x, st.y)
        yaw = 2 * math.atan2(tf.rotation.z, tf.rotation.w)
        assert math.isclose(math.remainder(yaw - st.heading, 2 * math.pi), 0.0, abs_tol=1e-12)


def test_the_foxglove_layout_names_what_the_log_holds(sim: tuple[Path, Any]) -> None:
    path, _ = sim
    layout = json.loads((DOCS / "foxglove-layout.json").read_text())
    msgs = messages(path)
    fields: dict[str, set[str]] = {}
    for topic, rows in msgs.items():
        fds = descriptor_pb2.FileDescriptorSet.FromString(rows[0][1].data)
        name = rows[0][1].name.rsplit(".", 1)[-1]
        m = next(m for fd in fds.file for m in fd.message_type if m.name == name)
        fields[topic] = {f.name for f in m.field}
    named = []
    for panel, cfg in layout["configById"].items():
        for p in cfg.get("paths", []):
            topic, field = p["value"].split(".", 1)
            assert field in fields.get(topic, set()), (panel, p["value"])
            named.append(topic)
        if "topicPath" in cfg:
            assert cfg["topicPath"] in msgs
            named.append(cfg["topicPath"])
        for topic in cfg.get("topics", {}):
            assert topic in msgs, (panel, topic)
    assert layout["configById"]["3D!canal"]["followTf"] == "boat"
    assert {"/bbs/effectors/speed", "/bbs/effectors/turn_rate", "/bbs/events"} <= set(named)

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    steps = (DOCS / "foxglove.md").read_text()
    assert "foxglove-layout.json" in steps and "Import" in steps


def test_view_labels_the_winner_and_shades_override_spans(
    sim: tuple[Path, Any], tmp_path: Path
) -> None:
    from analyzers.rerun_view import blueprint, write_rrd
    from recorders.reader import load

    log = load(sim[0])
    winners = log.outputs.filter(log.outputs["mode"] == "OVERRIDE")
    assert winners.height > 0
    paths = write_rrd(log, tmp_path / "v.rrd")
    want = {f"effectors/{e}/winner/{b}" for e, b in winners.select("effector", "winner").rows()}
    assert want <= set(paths)
    bp = blueprint(log).root_container
    plots = [v for v in getattr(bp, "contents", [None, None])[1].contents if hasattr(v, "origin")]
    assert plots and all("$origin/winner/**" in v.contents for v in plots)
