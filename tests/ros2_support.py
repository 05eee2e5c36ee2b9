"""Helpers for the ROS 2 tests: tiny bags written with rosbags, the reference twist_mux model
(``fixtures/ros2/twist_mux_model.py``), and the publications of a replay."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROS2 = Path(__file__).parents[1] / "fixtures" / "ros2"
sys.path.insert(0, str(ROS2))

from twist_mux_model import Handle, TwistMux  # noqa: E402

S = 1_000_000_000
MS = 1_000_000

# twist_mux's own system-test configuration (test/system_config.yaml)
SYSTEM_CONFIG = """\
twist_mux:
  ros__parameters:
    topics:
      input1:
        topic   : vel_1
        timeout : 0.7
        priority: 5
      input2:
        topic   : vel_2
        timeout : 0.0
        priority: 1
      input3:
        topic   : vel_3
        timeout : 0.3
        priority: 10
    locks:
      emergency_255:
        topic   : lock_1
        timeout : 0.5
        priority: 255
      emergency_10:
        topic   : lock_2
        timeout : 0.0
        priority: 10
"""
SYSTEM_INPUTS = [("input1", "/vel_1", 700 * MS, 5), ("input2", "/vel_2", 0, 1),
                 ("input3", "/vel_3", 300 * MS, 10)]  # fmt: skip
SYSTEM_LOCKS = [("emergency_10", "/lock_2", 0, 10), ("emergency_255", "/lock_1", 500 * MS, 255)]


def twist(x: float = 0.0, r: float = 0.0) -> tuple[float, ...]:
    """As the system test's ``twist(x, r)``: linear.x and angular.z."""
    return (x, 0.0, 0.0, 0.0, 0.0, r)


def write_bag(path: Path, msgs: Sequence[tuple[int, str, Any]], *,
              types: dict[str, str] | None = None, storage: str = "mcap") -> Path:  # fmt: skip
    """A rosbag2 bag of ``(t_ns, topic, payload)``: a 6-tuple is a Twist, a bool a Bool, a
    float a Float64, a str a String (``types`` overrides per topic)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    vec, tw = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Twist"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}
        for t, topic, p in sorted(msgs, key=lambda m: (m[0], m[1])):
            if types and topic in types:
                msgtype = types[topic]
            elif isinstance(p, tuple):
                msgtype = "geometry_msgs/msg/Twist"
            elif isinstance(p, bool):
                msgtype = "std_msgs/msg/Bool"
            elif isinstance(p, float):
                msgtype = "std_msgs/msg/Float64"
            else:
                msgtype = "std_msgs/msg/String"
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            if msgtype == "geometry_msgs/msg/Twist":
                msg = tw(linear=vec(x=p[0], y=p[1], z=p[2]), angular=vec(x=p[3], y=p[4], z=p[5]))
            else:
                msg = ts.types[msgtype](data=p)
            w.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))
    return path


def model(inputs: Sequence[tuple[str, str, int, int]], locks: Sequence[tuple[str, str, int, int]],
          msgs: Sequence[tuple[int, str, Any]]) -> list[tuple[int, tuple[float, ...]]]:  # fmt: skip
    """What the reference twist_mux publishes for ``msgs``: ``(t_ns, twist)``."""
    mux = TwistMux([Handle(*i) for i in inputs], [Handle(*lk) for lk in locks])
    lock_topics = {lk[1] for lk in locks}
    for t, topic, p in sorted(msgs, key=lambda m: (m[0], m[1])):
        if topic in lock_topics:
            mux.on_lock(topic, t, bool(p))
        else:
            mux.on_twist(topic, t, p)
    return [(t, v) for t, _, v in mux.published]


def publications(replayed: dict[str, Any], effectors: Sequence[str] = ("linear_x", "angular_z")
                 ) -> list[tuple[int, tuple[float, ...]]]:  # fmt: skip
    """The non-idle rows of a replay at arrivals, as ``(t_ns, (linear_x, angular_z))``."""
    first = replayed[effectors[0]]
    keep = first.mode != 4
    t = first.t_ns[keep]
    cols = [np.asarray(replayed[e].value[keep]) for e in effectors]
    return [(int(ti), tuple(float(c[i]) for c in cols)) for i, ti in enumerate(t.tolist())]
