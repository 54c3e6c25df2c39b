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
    return _write(path, ((t, type_name(m), t_ns, serialize_message(m)) for t, t_ns, m in messages))


def write_records(path: str | Path, records: Iterable[Record]) -> Path:
    """Write recorded CDR records (a Recorder's) to a new rosbag2 folder at path (MCAP storage)."""
    return _write(path, ((r.topic, r.msgtype, r.t_ns, r.data) for r in sorted(records, key=lambda r: r.t_ns)))


def _write(path: str | Path, items: Iterable[tuple[str, str, int, bytes]]) -> Path:
    """(topic, ROS type name, t_ns, CDR bytes) in the order given, to a new rosbag2 folder."""
    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists already; rosbag2 never overwrites a bag")
    try:
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connections = {}
            for topic, msgtype, t_ns, data in items:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=_TYPESTORE)
                writer.write(connections[topic], int(t_ns), bytes(data))
    except (WriterError, KeyError) as e:  # (KeyError: a type the typestore does not know)
        raise BagError(f"cannot write {path}: {e}") from e
    return path


class Recorder:
    """Records topics of a running session as CDR bytes (rclpy raw subscriptions, as ros2 bag record
    does), each at most every `min_period` seconds of its own, for write_records."""

    def __init__(self, node, topics: dict[str, type], min_period: dict[str, float] | None = None) -> None:
        import time

        self.records: list[Record] = []
        self._last: dict[str, float] = {}
        self._clock = time.time_ns
        min_period = min_period or {}
        for topic, cls in topics.items():
            name = type_name(cls())

            period = float(min_period.get(topic, 0.0))

            def keep(data, topic=topic, name=name, period=period):
                t = self._clock()
                if period and t - self._last.get(topic, -(10**19)) < period * 1e9:
                    return
                self._last[topic] = t
                self.records.append(Record(topic, name, t, bytes(data)))

            node.create_subscription(cls, topic, keep, 10, raw=True)


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[Record]:
    """The records of a rosbag2 folder in time order; BagError on a missing, truncated or corrupt bag.

    The records before a damaged part are yielded first. A bag that yields fewer messages than its
    index counts (a chunk zeroed or overwritten reads as empty) is damaged too: BagError at its end.
    """
    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path} is not a rosbag2 folder (no metadata.yaml)")
    n, expected = 0, 0
    try:
        with Reader(path) as reader:
            wanted = [c for c in reader.connections if topics is None or c.topic in set(topics)]
            expected = sum(c.msgcount for c in wanted)
            for conn, t_ns, data in reader.messages(connections=wanted):
                n += 1
                yield Record(conn.topic, conn.msgtype, t_ns, bytes(data))
    except Exception as e:
        raise damaged(path, e) from e
    if n < expected:
        raise BagError(
            f"cannot read {path}: only {n} of the {expected} messages its index counts could be read "
            "(a damaged chunk reads as empty)"
        )


def damaged(path: Path, e: Exception) -> BagError:
    """The BagError of an exception from reading a bag.

    rosbags raises ReaderError on the damage it checks for; on other damage (a zeroed middle, a
    length read from the wrong bytes) its parser raises MemoryError (a read of 2**62 bytes),
    OverflowError, TypeError, struct.error, IndexError and more, so every Exception is taken as
    "cannot read" (none of them comes from anything else than the file).
    """
    if isinstance(e, (ReaderError, OSError, ValueError, KeyError)):
        return BagError(f"cannot read {path}: {e}")
    detail = str(e) or (
        "a length read from damaged bytes asks for more memory than there is"
        if isinstance(e, MemoryError)
        else "no details"
    )
    return BagError(f"cannot read {path}: the bag is damaged ({type(e).__name__}: {detail})")


def bag_summary(path: str | Path) -> dict[str, tuple[str, int]]:
    """Topic -> (type, message count) of a bag, from its metadata."""
    try:
        with Reader(Path(path)) as reader:
            return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
    except Exception as e:  # opening reads the index: the same damage as read_bag's
        raise damaged(Path(path), e) from e
