"""planner_node: serves the stored Dexterous Manipulation Graphs over ROS 2."""

from __future__ import annotations

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node

from dmg_msgs.msg import PlanStats
from dmg_msgs.srv import ManageGraphs
from dmg_planner.exceptions import PlannerError
from dmg_planner.graph_store import GraphStore


def stats_msg(graph) -> PlanStats:
    """PlanStats of a stored graph (its nodes, edges and components)."""
    s = graph.stats() if hasattr(graph, "stats") else {}
    return PlanStats(
        nodes=int(s.get("nodes", 0)), edges=int(s.get("edges", 0)), components=int(s.get("components", 0))
    )


class PlannerNode(Node):
    """Keeps one DMG per object id and serves the graph management service."""

    def __init__(self):
        super().__init__("dmg_planner")
        self.declare_parameter("graph_dir", "~/.dmg/graphs")
        self.store = GraphStore(self.get_parameter("graph_dir").value)
        group = ReentrantCallbackGroup()
        self.create_service(ManageGraphs, "~/manage_graphs", self.on_manage_graphs, callback_group=group)
        self.get_logger().info(f"graphs in {self.store.directory}: {self.store.ids()}")

    def on_manage_graphs(self, request: ManageGraphs.Request, response: ManageGraphs.Response):
        """LIST, DROP, SAVE or LOAD stored graphs; a bad request gets success=False and a message."""
        try:
            op = request.operation
            if op == ManageGraphs.Request.LIST:
                response.object_ids = self.store.ids()
            elif op in (ManageGraphs.Request.DROP, ManageGraphs.Request.SAVE, ManageGraphs.Request.LOAD):
                object_id = request.object_id
                with self.store.lock(object_id):
                    if op == ManageGraphs.Request.DROP:
                        self.store.drop(object_id)
                        response.message = f"dropped {object_id}"
                    elif op == ManageGraphs.Request.SAVE:
                        path = self.store.save(object_id, request.path or self.store.path(object_id))
                        response.message = f"saved {object_id} to {path}"
                    else:
                        self.store.load(object_id, request.path or None)
                        response.message = f"loaded {object_id}"
                response.object_ids = [object_id]
            else:
                raise ValueError(f"unknown operation {op}; use LIST=0, DROP=1, SAVE=2 or LOAD=3")
            response.stats = [stats_msg(self.store.get(i)) for i in response.object_ids if i in self.store]
            response.success = True
        except (PlannerError, ValueError, OSError) as e:
            response.success = False
            response.message = str(e)
        return response


def main(args=None):
    rclpy.init(args=args)
    node = PlannerNode()
    executor = MultiThreadedExecutor()
    try:
        rclpy.spin(node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
