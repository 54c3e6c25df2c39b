"""Recorded sessions as rosbag2 (MCAP storage), written and read with rosbags, carrying rclpy's CDR bytes."""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from dmg_executor.exceptions import BagError

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


@dataclass
class Record:
    """One message of a bag: its topic, ROS type name (pkg/msg/Name), receive time [ns] and CDR bytes."""

    topic: str
    msgtype: str
    t_ns: int
    data: bytes

    def message(self):
        """The rclpy message this record carries."""
        return deserialize_message(self.data, message_class(self.msgtype))


def message_class(msgtype: str):
    """The rclpy class of a ROS type name such as sensor_msgs/msg/Image."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as e:
        raise BagError(f"unknown message type {msgtype!r}") from e


def type_name(msg) -> str:
    """The ROS type name (pkg/msg/Name) of an rclpy message."""
    module = type(msg).__module__.split(".")
    return f"{module[0]}/{module[1]}/{type(msg).__name__}"


def write_bag(path: str | Path, messages: Iterable[tuple[str, int, object]]) -> Path:
    """Write (topic, t_ns, rclpy message) triples to a new rosbag2 folder at path (MCAP storage)."""
    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists already; rosbag2 never overwrites a bag")
    try:
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connections = {}
            for topic, t_ns, msg in messages:
                msgtype = type_name(msg)
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=_TYPESTORE)
                writer.write(connections[topic], int(t_ns), serialize_message(msg))
    except WriterError as e:
        raise BagError(f"cannot write {path}: {e}") from e
    return path


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[Record]:
    """The records of a rosbag2 folder in time order; BagError on a missing, truncated or corrupt bag."""
    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path} is not a rosbag2 folder (no metadata.yaml)")
    try:
        with Reader(path) as reader:
            wanted = [c for c in reader.connections if topics is None or c.topic in set(topics)]
            for conn, t_ns, data in reader.messages(connections=wanted):
                yield Record(conn.topic, conn.msgtype, t_ns, bytes(data))
    except (ReaderError, OSError, ValueError, KeyError) as e:
        raise BagError(f"cannot read {path}: {e}") from e


def bag_summary(path: str | Path) -> dict[str, tuple[str, int]]:
    """Topic -> (type, message count) of a bag, from its metadata."""
    try:
        with Reader(Path(path)) as reader:
            return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
    except (ReaderError, OSError) as e:
        raise BagError(f"cannot read {path}: {e}") from e
