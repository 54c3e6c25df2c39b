"""The planner node serves ManageGraphs across processes and survives bad requests."""

from dmg_msgs.srv import ManageGraphs
from dmg_planner.graph_store import GraphStore

SERVICE = "/dmg_planner/manage_graphs"


def test_manage_graphs_across_processes(launch_node, call, tmp_path):
    GraphStore(tmp_path).put("gelatin_box", {"made": "by the test"})
    node = launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"],
        ready_service=(ManageGraphs, SERVICE),
    )
    listed = call(ManageGraphs, SERVICE, ManageGraphs.Request(operation=ManageGraphs.Request.LIST))
    assert listed.success and list(listed.object_ids) == ["gelatin_box"]

    bad = call(
        ManageGraphs, SERVICE, ManageGraphs.Request(operation=ManageGraphs.Request.DROP, object_id="nope")
    )
    assert not bad.success and "nope" in bad.message

    odd = call(ManageGraphs, SERVICE, ManageGraphs.Request(operation=42))
    assert not odd.success and "unknown operation" in odd.message

    saved = call(
        ManageGraphs,
        SERVICE,
        ManageGraphs.Request(
            operation=ManageGraphs.Request.SAVE, object_id="gelatin_box", path=str(tmp_path / "x.pkl")
        ),
    )
    assert saved.success, saved.message
    assert (tmp_path / "x.pkl").exists()

    dropped = call(
        ManageGraphs,
        SERVICE,
        ManageGraphs.Request(operation=ManageGraphs.Request.DROP, object_id="gelatin_box"),
    )
    assert dropped.success
    assert node.proc.poll() is None  # still alive after the bad requests
    assert GraphStore(tmp_path).ids() == []
    assert node.stop() == 0
