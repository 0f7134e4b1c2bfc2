"""The ROS 2 typestore every log is written and read with: ROS 2 Humble types plus frtools_msgs.

The custom messages are `.msg` text in `schemas/frtools_msgs/msg/`, registered from there at run
time so that the file on disk is the one definition.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from frtools.errors import LogError

MSG_PACKAGE = "frtools_msgs"


def schemas_dir() -> Path:
    """The folder holding `frtools_msgs/msg/*.msg` (FRTOOLS_SCHEMAS overrides it)."""
    override = os.environ.get("FRTOOLS_SCHEMAS")
    if override:
        return Path(override)
    return Path(__file__).resolve().parents[2] / "schemas"


@functools.cache
def typestore() -> Typestore:
    """ROS 2 Humble types with the frtools_msgs types registered (cached; build once a process)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    msg_dir = schemas_dir() / MSG_PACKAGE / "msg"
    files = sorted(msg_dir.glob("*.msg"))
    if not files:
        raise LogError(f"{msg_dir}: no frtools_msgs .msg definitions found")
    types = {}
    for file in files:
        types.update(get_types_from_msg(file.read_text(), f"{MSG_PACKAGE}/msg/{file.stem}"))
    store.register(types)
    return store


def msg_class(typename: str) -> Any:
    """The message dataclass for a ROS 2 type name such as `sensor_msgs/msg/LaserScan`.

    Typed Any: rosbags builds the class at run time, so its fields and constants (`Marker.ADD`)
    are known only then."""
    return typestore().types[typename]
