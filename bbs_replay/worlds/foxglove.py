"""The Foxglove well-known schemas the world topics use, declared once (design §3).

Foxglove's exact file names, message names and field numbers, plus the two
``google/protobuf`` files they import, as :class:`~bbs_replay.layout.ProtoFile` values in
dependency order. ``recorders.schemas`` builds their descriptors; world codecs take their
keys and fixed layouts to pack the messages by hand.
"""

from __future__ import annotations

from bbs_replay.layout import Enum, Message, ProtoFile, message

FOXGLOVE = "foxglove"
_D, _B, _S = "double", "bool", "string"


def _file(name: str, deps: tuple[str, ...], msg: Message) -> ProtoFile:
    return ProtoFile(f"{FOXGLOVE}/{name}.proto", FOXGLOVE, (msg,), deps)


_SECONDS_NANOS = [("seconds", 1, "int64"), ("nanos", 2, "int32")]
TIMESTAMP = message("Timestamp", "google.protobuf", _SECONDS_NANOS)
DURATION = message("Duration", "google.protobuf", _SECONDS_NANOS)

COLOR = message("Color", FOXGLOVE, [(n, i + 1, _D) for i, n in enumerate("rgba")])
VECTOR3 = message("Vector3", FOXGLOVE, [(n, i + 1, _D) for i, n in enumerate("xyz")])
POINT3 = message("Point3", FOXGLOVE, [(n, i + 1, _D) for i, n in enumerate("xyz")])
QUATERNION = message("Quaternion", FOXGLOVE, [(n, i + 1, _D) for i, n in enumerate("xyzw")])
POSE = message(
    "Pose", FOXGLOVE,
    [("position", 1, ".foxglove.Vector3"), ("orientation", 2, ".foxglove.Quaternion")],
)  # fmt: skip
KEY_VALUE_PAIR = message("KeyValuePair", FOXGLOVE, [("key", 1, _S), ("value", 2, _S)])
ARROW_PRIMITIVE = message("ArrowPrimitive", FOXGLOVE, [
    ("pose", 1, ".foxglove.Pose"),
    ("shaft_length", 2, _D),
    ("shaft_diameter", 3, _D),
    ("head_length", 4, _D),
    ("head_diameter", 5, _D),
    ("color", 6, ".foxglove.Color"),
])  # fmt: skip
CUBE_PRIMITIVE = message("CubePrimitive", FOXGLOVE, [
    ("pose", 1, ".foxglove.Pose"),
    ("size", 2, ".foxglove.Vector3"),
    ("color", 3, ".foxglove.Color"),
])  # fmt: skip
CYLINDER_PRIMITIVE = message("CylinderPrimitive", FOXGLOVE, [
    ("pose", 1, ".foxglove.Pose"),
    ("size", 2, ".foxglove.Vector3"),
    ("bottom_scale", 3, _D),
    ("top_scale", 4, _D),
    ("color", 5, ".foxglove.Color"),
])  # fmt: skip
LINE_PRIMITIVE = message("LinePrimitive", FOXGLOVE, [
    ("type", 1, "enum:.foxglove.LinePrimitive.Type"),
    ("pose", 2, ".foxglove.Pose"),
    ("thickness", 3, _D),
    ("scale_invariant", 4, _B),
    ("points", 5, ".foxglove.Point3", "repeated"),
    ("color", 6, ".foxglove.Color"),
    ("colors", 7, ".foxglove.Color", "repeated"),
    ("indices", 8, "fixed32", "repeated"),
], enums=[Enum("Type", (("LINE_STRIP", 0), ("LINE_LOOP", 1), ("LINE_LIST", 2)))])  # fmt: skip
MODEL_PRIMITIVE = message("ModelPrimitive", FOXGLOVE, [
    ("pose", 1, ".foxglove.Pose"),
    ("scale", 2, ".foxglove.Vector3"),
    ("color", 3, ".foxglove.Color"),
    ("override_color", 4, _B),
    ("url", 5, _S),
    ("media_type", 6, _S),
    ("data", 7, "bytes"),
])  # fmt: skip
SPHERE_PRIMITIVE = message("SpherePrimitive", FOXGLOVE, [
    ("pose", 1, ".foxglove.Pose"),
    ("size", 2, ".foxglove.Vector3"),
    ("color", 3, ".foxglove.Color"),
])  # fmt: skip
TEXT_PRIMITIVE = message("TextPrimitive", FOXGLOVE, [
    ("pose", 1, ".foxglove.Pose"),
    ("billboard", 2, _B),
    ("font_size", 3, _D),
    ("scale_invariant", 4, _B),
    ("color", 5, ".foxglove.Color"),
    ("text", 6, _S),
])  # fmt: skip
TRIANGLE_LIST_PRIMITIVE = message("TriangleListPrimitive", FOXGLOVE, [
    ("pose", 1, ".foxglove.Pose"),
    ("points", 2, ".foxglove.Point3", "repeated"),
    ("color", 3, ".foxglove.Color"),
    ("colors", 4, ".foxglove.Color", "repeated"),
    ("indices", 5, "fixed32", "repeated"),
])  # fmt: skip
SCENE_ENTITY = message("SceneEntity", FOXGLOVE, [
    ("timestamp", 1, ".google.protobuf.Timestamp"),
    ("frame_id", 2, _S),
    ("id", 3, _S),
    ("lifetime", 4, ".google.protobuf.Duration"),
    ("frame_locked", 5, _B),
    ("metadata", 6, ".foxglove.KeyValuePair", "repeated"),
    ("arrows", 7, ".foxglove.ArrowPrimitive", "repeated"),
    ("cubes", 8, ".foxglove.CubePrimitive", "repeated"),
    ("spheres", 9, ".foxglove.SpherePrimitive", "repeated"),
    ("cylinders", 10, ".foxglove.CylinderPrimitive", "repeated"),
    ("lines", 11, ".foxglove.LinePrimitive", "repeated"),
    ("triangles", 12, ".foxglove.TriangleListPrimitive", "repeated"),
    ("texts", 13, ".foxglove.TextPrimitive", "repeated"),
    ("models", 14, ".foxglove.ModelPrimitive", "repeated"),
])  # fmt: skip
SCENE_ENTITY_DELETION = message("SceneEntityDeletion", FOXGLOVE, [
    ("timestamp", 1, ".google.protobuf.Timestamp"),
    ("type", 2, "enum:.foxglove.SceneEntityDeletion.Type"),
    ("id", 3, _S),
], enums=[Enum("Type", (("MATCHING_ID", 0), ("ALL", 1)))])  # fmt: skip
SCENE_UPDATE = message("SceneUpdate", FOXGLOVE, [
    ("deletions", 1, ".foxglove.SceneEntityDeletion", "repeated"),
    ("entities", 2, ".foxglove.SceneEntity", "repeated"),
])  # fmt: skip
POSE_IN_FRAME = message("PoseInFrame", FOXGLOVE, [
    ("timestamp", 1, ".google.protobuf.Timestamp"),
    ("frame_id", 2, _S),
    ("pose", 3, ".foxglove.Pose"),
])  # fmt: skip
FRAME_TRANSFORM = message("FrameTransform", FOXGLOVE, [
    ("timestamp", 1, ".google.protobuf.Timestamp"),
    ("parent_frame_id", 2, _S),
    ("child_frame_id", 3, _S),
    ("translation", 4, ".foxglove.Vector3"),
    ("rotation", 5, ".foxglove.Quaternion"),
])  # fmt: skip

_TS, _DUR = "google/protobuf/timestamp.proto", "google/protobuf/duration.proto"
_COLOR, _POSE, _VEC, _PT = (f"foxglove/{n}.proto" for n in ("Color", "Pose", "Vector3", "Point3"))

_SCENE_ENTITY_DEPS = (
    *(f"foxglove/{n}.proto" for n in (
        "ArrowPrimitive", "CubePrimitive", "CylinderPrimitive", "KeyValuePair", "LinePrimitive",
        "ModelPrimitive", "SpherePrimitive", "TextPrimitive", "TriangleListPrimitive")),
    _DUR, _TS,
)  # fmt: skip
_SCENE_UPDATE_DEPS = ("foxglove/SceneEntity.proto", "foxglove/SceneEntityDeletion.proto")

#: every file, in dependency order
FILES: tuple[ProtoFile, ...] = (
    ProtoFile(_TS, "google.protobuf", (TIMESTAMP,)),
    ProtoFile(_DUR, "google.protobuf", (DURATION,)),
    _file("Color", (), COLOR),
    _file("Vector3", (), VECTOR3),
    _file("Point3", (), POINT3),
    _file("Quaternion", (), QUATERNION),
    _file("Pose", ("foxglove/Quaternion.proto", _VEC), POSE),
    _file("KeyValuePair", (), KEY_VALUE_PAIR),
    _file("ArrowPrimitive", (_COLOR, _POSE), ARROW_PRIMITIVE),
    _file("CubePrimitive", (_COLOR, _POSE, _VEC), CUBE_PRIMITIVE),
    _file("CylinderPrimitive", (_COLOR, _POSE, _VEC), CYLINDER_PRIMITIVE),
    _file("LinePrimitive", (_COLOR, _PT, _POSE), LINE_PRIMITIVE),
    _file("ModelPrimitive", (_COLOR, _POSE, _VEC), MODEL_PRIMITIVE),
    _file("SpherePrimitive", (_COLOR, _POSE, _VEC), SPHERE_PRIMITIVE),
    _file("TextPrimitive", (_COLOR, _POSE), TEXT_PRIMITIVE),
    _file("TriangleListPrimitive", (_COLOR, _PT, _POSE), TRIANGLE_LIST_PRIMITIVE),
    _file("SceneEntity", _SCENE_ENTITY_DEPS, SCENE_ENTITY),
    _file("SceneEntityDeletion", (_TS,), SCENE_ENTITY_DELETION),
    _file("SceneUpdate", _SCENE_UPDATE_DEPS, SCENE_UPDATE),
    _file("PoseInFrame", (_POSE, _TS), POSE_IN_FRAME),
    _file("FrameTransform", ("foxglove/Quaternion.proto", _VEC, _TS), FRAME_TRANSFORM),
)
