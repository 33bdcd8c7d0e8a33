"""Foxglove's own message types in a recording: ``foxglove.Log``, ``foxglove.FrameTransform``, ``foxglove.SceneUpdate``.

Foxglove recognises a channel by its schema *name*; its Log panel, 3D panel and state
transitions then work without a plugin. The JSON schemas below follow Foxglove's published
JSON schemas (the ``foxglove/schemas`` repository, ``schemas/jsonschema``): the same field
names and types, each message carrying every field listed in ``required``. The SceneUpdate
schema lists the entity fields this recording uses (cubes); Foxglove reads the rest as absent.

The exo's frames (right-handed, m, rad):

* ``pelvis``: x forward, y to the wearer's left, z up; the fixed frame of the 3D view;
* ``thigh_left`` / ``thigh_right``: at each hip joint (``HIP_HALF_WIDTH_M`` to the side of the
  pelvis frame's origin), rotated about y so the thigh, which hangs along -z, swings
  forward (+x) for a positive hip angle (flexion +): rotation about y by ``-q``.
"""

from __future__ import annotations

import math
from typing import Any

LOG = "foxglove.Log"
FRAME_TRANSFORM = "foxglove.FrameTransform"
SCENE_UPDATE = "foxglove.SceneUpdate"

#: foxglove.LogLevel values.
DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5
_LEVELS = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")

TF_HZ = 50  # thigh transforms a second per leg (the daemon sends 200 samples/s): a smooth 3D view, a quarter of the messages
HIP_HALF_WIDTH_M = 0.17  # m, pelvis centre to each hip joint
THIGH_LENGTH_M = 0.40  # m, hip to knee (drawn)

_TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
    "required": ["sec", "nsec"],
}
_DURATION: dict[str, Any] = {
    "type": "object",
    "title": "duration",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
    "required": ["sec", "nsec"],
}


def _obj(title: str, names: str, kind: str = "number") -> dict[str, Any]:
    keys = names.split()
    return {"title": title, "type": "object", "properties": {k: {"type": kind} for k in keys}, "required": keys}


_VECTOR3 = _obj("foxglove.Vector3", "x y z")
_QUATERNION = _obj("foxglove.Quaternion", "x y z w")
_COLOR = _obj("foxglove.Color", "r g b a")
_POSE = {"title": "foxglove.Pose", "type": "object", "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
         "required": ["position", "orientation"]}  # fmt: skip

SCHEMAS: dict[str, dict[str, Any]] = {
    LOG: {
        "title": LOG,
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": _TIME | {"description": "Timestamp of log message"},
            "level": {"title": "foxglove.LogLevel", "description": "Log level",
                      "oneOf": [{"title": t, "const": i} for i, t in enumerate(_LEVELS)]},
            "message": {"type": "string", "description": "Log message"},
            "name": {"type": "string", "description": "Process or node name"},
            "file": {"type": "string", "description": "Filename"},
            "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
        },
        "required": ["timestamp", "level", "message", "name", "file", "line"],
    },
    FRAME_TRANSFORM: {
        "title": FRAME_TRANSFORM,
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME | {"description": "Timestamp of transform"},
            "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
            "child_frame_id": {"type": "string", "description": "Name of the child frame"},
            "translation": _VECTOR3 | {"description": "m, translation component of the transform"},
            "rotation": _QUATERNION | {"description": "Rotation component of the transform"},
        },
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
    },
    SCENE_UPDATE: {
        "title": SCENE_UPDATE,
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": {"type": "array", "description": "Scene entities to delete", "items": {
                "title": "foxglove.SceneEntityDeletion", "type": "object",
                "properties": {"timestamp": _TIME, "type": {"title": "foxglove.SceneEntityDeletionType",
                                                            "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
                               "id": {"type": "string"}}}},
            "entities": {"type": "array", "description": "Scene entities to add or replace", "items": {
                "title": "foxglove.SceneEntity", "type": "object",
                "properties": {
                    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": _DURATION,
                    "frame_locked": {"type": "boolean"},
                    "metadata": {"type": "array", "items": _obj("foxglove.KeyValuePair", "key value", "string")},
                    "cubes": {"type": "array", "items": {"title": "foxglove.CubePrimitive", "type": "object",
                                                         "properties": {"pose": _POSE, "size": _VECTOR3, "color": _COLOR},
                                                         "required": ["pose", "size", "color"]}},
                },
                "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "cubes"]}},
        },
        "required": ["deletions", "entities"],
    },
}  # fmt: skip


def stamp(t_s: float) -> dict[str, int]:
    """``{"sec", "nsec"}`` of a time in s since the Unix epoch (a negative time: 0)."""
    ns = max(0, int(round(t_s * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def stamp_s(ts: dict[str, int]) -> float:
    """s since the Unix epoch of a ``{"sec", "nsec"}``."""
    return ts["sec"] + ts["nsec"] / 1e9


def log(t_s: float, level: int, message: str, name: str) -> dict[str, Any]:
    """A ``foxglove.Log`` message at ``t_s`` (s since the epoch) from ``name``."""
    return {"timestamp": stamp(t_s), "level": level, "message": message, "name": name, "file": "", "line": 0}


def thigh_rotation(q: float) -> dict[str, float]:
    """The quaternion of a thigh at hip angle ``q`` (rad, flexion +): rotation about the pelvis's y axis by ``-q``."""
    h = -q / 2.0
    return {"x": 0.0, "y": round(math.sin(h), 6), "z": 0.0, "w": round(math.cos(h), 6)}


def thigh_transform(t_s: float, side: str, q: float) -> dict[str, Any]:
    """The ``foxglove.FrameTransform`` pelvis -> ``thigh_<side>`` (``side``: left / right) at ``t_s``."""
    y = HIP_HALF_WIDTH_M if side == "left" else -HIP_HALF_WIDTH_M
    return {"timestamp": stamp(t_s), "parent_frame_id": "pelvis", "child_frame_id": f"thigh_{side}",
            "translation": {"x": 0.0, "y": y, "z": 0.0}, "rotation": thigh_rotation(q)}  # fmt: skip


def exo_scene(t_s: float) -> dict[str, Any]:
    """The ``foxglove.SceneUpdate`` that draws the exo: a pelvis belt and two thigh cuffs, each
    locked to its frame (it follows the transforms), shown until replaced (lifetime 0)."""

    def cube(x: float, y: float, z: float, sx: float, sy: float, sz: float, rgb: tuple[float, float, float]) -> dict[str, Any]:
        return {"pose": {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                "size": {"x": sx, "y": sy, "z": sz}, "color": {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": 0.9}}  # fmt: skip

    def entity(frame: str, cubes: list[dict[str, Any]]) -> dict[str, Any]:
        return {"timestamp": stamp(t_s), "frame_id": frame, "id": f"exo_{frame}", "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True, "metadata": [{"key": "part", "value": frame}], "cubes": cubes}  # fmt: skip

    w = HIP_HALF_WIDTH_M
    return {
        "deletions": [],
        "entities": [
            entity("pelvis", [cube(0.0, 0.0, 0.0, 0.16, 2 * w + 0.06, 0.10, (0.3, 0.3, 0.35))]),
            entity("thigh_left", [cube(0.0, 0.0, -THIGH_LENGTH_M / 2, 0.10, 0.10, THIGH_LENGTH_M, (0.15, 0.45, 0.85))]),
            entity("thigh_right", [cube(0.0, 0.0, -THIGH_LENGTH_M / 2, 0.10, 0.10, THIGH_LENGTH_M, (0.85, 0.35, 0.15))]),
        ],
    }
