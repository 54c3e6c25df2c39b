"""GraphStore keeps graphs per object id and never leaves half a file behind."""

import pickle

import pytest

from dmg_planner.exceptions import GraphStoreError, UnknownObjectError
from dmg_planner.graph_store import GraphStore, check_object_id


class Unpicklable:
    def __reduce__(self):
        raise pickle.PicklingError("cannot pickle this graph")


def test_put_persists_and_a_new_store_finds_it(tmp_path):
    store = GraphStore(tmp_path)
    store.put("box", {"nodes": [1, 2, 3]})
    assert GraphStore(tmp_path).get("box") == {"nodes": [1, 2, 3]}
    assert store.ids() == ["box"]


def test_failed_write_leaves_the_old_graph_intact(tmp_path):
    store = GraphStore(tmp_path)
    store.put("box", {"version": 1})
    with pytest.raises(pickle.PicklingError):
        store.put("box", Unpicklable())
    assert store.get("box") == {"version": 1}
    assert GraphStore(tmp_path).get("box") == {"version": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["box.dmg.pkl"]  # no temporary file left


def test_truncated_file_is_reported_and_not_loaded(tmp_path):
    GraphStore(tmp_path).put("box", {"version": 1})
    data = (tmp_path / "box.dmg.pkl").read_bytes()
    (tmp_path / "box.dmg.pkl").write_bytes(data[: len(data) // 2])
    store = GraphStore(tmp_path)
    assert store.ids() == []
    with pytest.raises(GraphStoreError, match="unreadable"):
        store.load("box")
    assert (tmp_path / "box.dmg.pkl").read_bytes() == data[: len(data) // 2]  # left as it was


def test_unknown_ids_and_unsafe_ids(tmp_path):
    store = GraphStore(tmp_path)
    with pytest.raises(UnknownObjectError):
        store.get("nothing")
    with pytest.raises(UnknownObjectError):
        store.drop("nothing")
    for bad in ["", "../etc", "a/b", ".hidden"]:
        with pytest.raises(ValueError):
            check_object_id(bad)


def test_save_and_load_elsewhere(tmp_path):
    store = GraphStore(tmp_path / "store")
    store.put("can", [1, 2])
    store.save("can", tmp_path / "copy.pkl")
    store.drop("can")
    assert store.ids() == []
    assert store.load("can2", tmp_path / "copy.pkl") == [1, 2]
    assert store.ids() == ["can2"]
