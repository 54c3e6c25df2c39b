"""GraphStore: one graph per object id, kept in memory and persisted with atomic writes."""

from __future__ import annotations

import os
import pickle
import re
import tempfile
import threading
from pathlib import Path
from typing import Any

from dmg_planner.exceptions import GraphStoreError, UnknownObjectError

_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
SUFFIX = ".dmg.pkl"


def check_object_id(object_id: str) -> str:
    """Return object_id if it is a safe file name, else raise ValueError."""
    if not _ID_PATTERN.match(object_id or ""):
        raise ValueError(
            f"object id {object_id!r} is not valid: use 1-128 letters, digits, '_', '-' or '.', "
            "starting with a letter or digit"
        )
    return object_id


def atomic_pickle(obj: Any, path: Path) -> None:
    """Write obj to path so that a reader sees the old file or the whole new one, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_pickle(path: Path) -> Any:
    """Read a graph written by atomic_pickle; raise GraphStoreError if it is unreadable."""
    try:
        with open(path, "rb") as f:
            return pickle.load(f)
    except FileNotFoundError as e:
        raise GraphStoreError(f"no stored graph at {path}") from e
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError) as e:
        raise GraphStoreError(f"stored graph {path} is unreadable: {e}") from e


class GraphStore:
    """Graphs by object id, in memory, mirrored to `directory` (None: memory only).

    Each id has its own lock, so work on different objects never waits for each other.
    """

    def __init__(self, directory: str | os.PathLike | None = None):
        self.directory = Path(directory).expanduser() if directory else None
        self._graphs: dict[str, Any] = {}
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
            for f in sorted(self.directory.glob("*" + SUFFIX)):
                object_id = f.name[: -len(SUFFIX)]
                try:
                    self._graphs[object_id] = load_pickle(f)
                except GraphStoreError:
                    continue  # left as it is on disk; never overwritten by a failed load

    def lock(self, object_id: str) -> threading.Lock:
        """The lock that serialises work on one object id."""
        with self._guard:
            return self._locks.setdefault(object_id, threading.Lock())

    def ids(self) -> list[str]:
        """The stored object ids, sorted."""
        with self._guard:
            return sorted(self._graphs)

    def __contains__(self, object_id: str) -> bool:
        with self._guard:
            return object_id in self._graphs

    def get(self, object_id: str) -> Any:
        """The graph of object_id; UnknownObjectError if there is none."""
        with self._guard:
            if object_id not in self._graphs:
                raise UnknownObjectError(f"no graph stored for object id {object_id!r}")
            return self._graphs[object_id]

    def path(self, object_id: str) -> Path:
        """The file the graph of object_id is persisted in."""
        if self.directory is None:
            raise GraphStoreError("this store has no directory")
        return self.directory / (check_object_id(object_id) + SUFFIX)

    def put(self, object_id: str, graph: Any) -> None:
        """Store graph under object_id and persist it atomically (file first, then memory)."""
        check_object_id(object_id)
        if self.directory is not None:
            atomic_pickle(graph, self.path(object_id))
        with self._guard:
            self._graphs[object_id] = graph

    def drop(self, object_id: str) -> None:
        """Forget the graph of object_id, in memory and on disk."""
        self.get(object_id)
        if self.directory is not None:
            self.path(object_id).unlink(missing_ok=True)
        with self._guard:
            del self._graphs[object_id]

    def save(self, object_id: str, path: str | os.PathLike) -> Path:
        """Write the graph of object_id to an extra file."""
        target = Path(path).expanduser()
        atomic_pickle(self.get(object_id), target)
        return target

    def load(self, object_id: str, path: str | os.PathLike | None = None) -> Any:
        """Read a graph from path (default: the store's file) and store it under object_id."""
        source = Path(path).expanduser() if path else self.path(object_id)
        graph = load_pickle(source)
        self.put(object_id, graph)
        return graph
