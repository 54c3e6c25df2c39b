"""planner_node: serves PlanInHand on ~/plan and the stored graphs on ~/manage_graphs over ROS 2.

One online DMG per object id, kept in a GraphStore (persisted atomically in `graph_dir`) and reused by
later requests on the same id. The node keeps answering whatever it is sent:

- every request override is checked against its range (params.DMGParams), and a request grows the
  graph for at most `request_timeout_s` seconds, then answers success=False ("time budget ...
  exceeded");
- a request works on a copy of the stored graph, which replaces the stored one only when the request
  ran to its end and changed something (grew it or brought a cloud); every error, a spent budget or
  a shutdown leave the stored graph and its file as they were, and a plan that only reuses the
  graph does not rewrite its file;
- structural parameters (params.STRUCTURAL: be, theta_step_deg, contact_tol, palm_margin) are those
  of the request that created the graph; a request that asks to change them is refused;
- requests on different objects run side by side on `executor_threads` threads, at most
  executor_threads - 1 plans at once, so that one thread is always left for ManageGraphs (its own
  callback group) and for quick answers; a request on an object that is being planned, or when
  every planning thread is busy, is answered at once with success=False, "busy ... try again";
- both services queue up to `request_queue_depth` requests (the ROS default, 10, drops the rest);
- SIGINT stops the node: running requests stop growing at their next iteration and are dropped.

After each successful plan the graph, the path, the grasps and the pushes go out on `~/markers`
(visualization_msgs/MarkerArray, latched, frame `marker_frame`; dmg_planner.markers).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import threading
import time

import rclpy
from geometry_msgs.msg import Point, Quaternion, Vector3
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from dmg_msgs.msg import Grasp as GraspMsg
from dmg_msgs.msg import InHandMotion, PlanStats
from dmg_msgs.srv import ManageGraphs, PlanInHand
from dmg_planner.dmg import OnlineDMG
from dmg_planner.exceptions import GraphStoreError, ParameterError, PlannerError, UnknownObjectError
from dmg_planner.graph_store import GraphStore
from dmg_planner.grasp import Grasp
from dmg_planner.markers import plan_markers
from dmg_planner.params import FIELDS, STRUCTURAL, DMGParams, bounded, checked_value
from dmg_planner.planner import new_dmg, plan_reusing, working_copy
from dmg_planner.pointcloud2 import msg_to_cloud

CRITERIA = {
    PlanInHand.Request.CRITERION_SHORTEST: "shortest",
    PlanInHand.Request.CRITERION_CERTAINTY: "certainty",
}


class BusyError(PlannerError):
    """The object, or every planning thread, is busy with other requests: try again later."""


@dataclasses.dataclass
class NodeParams:
    """The node's own parameters (the DMG's are DMGParams); read-only but for request_timeout_s."""

    request_timeout_s: float = bounded(10.0, 0.001, 3600.0, "s")  # time budget of one PlanInHand request
    executor_threads: int = bounded(8, 2, 64)  # executor threads; executor_threads - 1 plans at once
    request_queue_depth: int = bounded(100, 10, 10000)  # requests a service queues (ROS default 10)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            setattr(self, f.name, checked_value(f, getattr(self, f.name)))


NODE_FIELDS = {f.name: f for f in dataclasses.fields(NodeParams)}


def stats_msg(graph) -> PlanStats:
    """PlanStats of a stored graph (its nodes, edges and components)."""
    s = graph.stats() if hasattr(graph, "stats") else {}
    return PlanStats(
        nodes=int(s.get("nodes", 0)), edges=int(s.get("edges", 0)), components=int(s.get("components", 0))
    )


def grasp_from_msg(m: GraspMsg) -> Grasp:
    """A core Grasp from a dmg_msgs/Grasp (quaternion x y z w -> w x y z)."""
    q = m.orientation
    return Grasp(
        [m.finger1.x, m.finger1.y, m.finger1.z], [m.finger2.x, m.finger2.y, m.finger2.z], [q.w, q.x, q.y, q.z]
    )


def grasp_to_msg(G: Grasp) -> GraspMsg:
    """A dmg_msgs/Grasp from a core Grasp."""
    w, x, y, z = (float(v) for v in G.q_wxyz)
    return GraspMsg(
        finger1=Point(x=float(G.g1[0]), y=float(G.g1[1]), z=float(G.g1[2])),
        finger2=Point(x=float(G.g2[0]), y=float(G.g2[1]), z=float(G.g2[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )


def _point(v) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def motion_to_msg(m) -> InHandMotion:
    """An InHandMotion from a core Motion."""
    if m.type == "rotation":
        return InHandMotion(type=InHandMotion.ROTATION, angle=float(m.angle), certainty=1.0)
    d = m.push_direction
    return InHandMotion(
        type=InHandMotion.TRANSLATION,
        finger1=_point(m.finger1),
        finger2=_point(m.finger2),
        push_point=_point(m.push_point),
        push_direction=Vector3(x=float(d[0]), y=float(d[1]), z=float(d[2])),
        certainty=float(m.certainty),
    )


class PlannerNode(Node):
    """Keeps one DMG per object id; serves PlanInHand and the graph management service."""

    def __init__(self, **node_kwargs):
        super().__init__("dmg_planner", **node_kwargs)
        any_type = ParameterDescriptor(dynamic_typing=True)  # 1 for 1.0: the ranges say what is allowed
        self.declare_parameter("graph_dir", "~/.dmg/graphs")
        for name, f in {**FIELDS, **NODE_FIELDS}.items():
            self.declare_parameter(name, f.default, any_type)
        self.settings = self.node_settings()  # ParameterError: main() says why
        self.dmg_params()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.stopping = threading.Event()  # set by main() on shutdown: running requests stop growing
        self._plan_slots = threading.BoundedSemaphore(self.settings.executor_threads - 1)
        self.store = GraphStore(self.get_parameter("graph_dir").value)  # GraphStoreError: main() says why
        for path, why in self.store.damaged:
            self.get_logger().warning(f"set aside a graph file that cannot be read: {path}: {why}")
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.settings.request_queue_depth,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        self.create_service(
            ManageGraphs, "~/manage_graphs", self.on_manage_graphs,
            qos_profile=qos, callback_group=MutuallyExclusiveCallbackGroup(),
        )  # fmt: skip
        self.create_service(
            PlanInHand, "~/plan", self.on_plan, qos_profile=qos, callback_group=ReentrantCallbackGroup()
        )
        self.declare_parameter("marker_frame", "object")  # frame_id of ~/markers: the plans' object frame
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", latched)
        self.get_logger().info(f"graphs in {self.store.directory}: {self.store.ids()}")

    def node_settings(self, changed: dict | None = None) -> NodeParams:
        """The node's own parameters (with `changed` values), checked."""
        return NodeParams(**{name: self.get_parameter(name).value for name in NODE_FIELDS} | (changed or {}))

    def dmg_params(self, changed: dict | None = None) -> DMGParams:
        """The node's DMG parameters (with `changed` values), checked."""
        return DMGParams(**{name: self.get_parameter(name).value for name in FIELDS} | (changed or {}))

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Refuse a parameter change that validate would refuse (and changes of the read-only ones)."""
        changed = {p.name: p.value for p in parameters}
        try:
            fixed = sorted(set(changed) & ({"graph_dir"} | set(NODE_FIELDS) - {"request_timeout_s"}))
            if fixed:
                raise ParameterError(f"parameter(s) {fixed} are read only once the node runs")
            self.node_settings({k: v for k, v in changed.items() if k in NODE_FIELDS})
            self.dmg_params({k: v for k, v in changed.items() if k in FIELDS})
        except ParameterError as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def request_params(self, names, values, stored: OnlineDMG | None) -> tuple[DMGParams, DMGParams]:
        """(this request's parameters, the graph's parameters after it): the node's with the overrides.

        The structural parameters of a stored graph stay its own; an override that changes one is
        refused. A new graph takes them from its first request.
        """
        if len(names) != len(values):
            raise ParameterError(f"{len(names)} parameter names but {len(values)} values")
        overrides = dict(zip(names, values, strict=True))
        if len(overrides) != len(names):
            raise ParameterError(f"a parameter is given twice in {list(names)}")
        base = self.dmg_params()
        params = base.replace(**overrides)
        if stored is None:
            return params, dataclasses.replace(base, **{k: getattr(params, k) for k in STRUCTURAL})
        fixed = {k: getattr(stored.params, k) for k in STRUCTURAL}
        changed = [k for k in STRUCTURAL if k in overrides and not math.isclose(getattr(params, k), fixed[k])]
        if changed:
            asked = ", ".join(f"{k}={getattr(params, k):g}" for k in changed)
            has = ", ".join(f"{k}={fixed[k]:g}" for k in changed)
            raise ParameterError(
                f"{asked} would change the structure of the stored graph (built with {has}): "
                f"{', '.join(STRUCTURAL)} are fixed by the request that created a graph; "
                "DROP it or use a new object id to plan with other values"
            )
        return dataclasses.replace(params, **fixed), dataclasses.replace(base, **fixed)

    @contextlib.contextmanager
    def _claim(self, object_id: str, planning: bool):
        """Hold object_id's lock (and a planning slot) for one request, or raise BusyError at once."""
        lock = self.store.lock(object_id)  # ValueError for an invalid id
        if planning and not self._plan_slots.acquire(blocking=False):
            raise BusyError(f"all {self.settings.executor_threads - 1} planning threads are busy; try again")
        try:
            if not lock.acquire(blocking=False):
                raise BusyError(f"object {object_id!r} is busy with another request; try again")
            try:
                yield
            finally:
                lock.release()
        finally:
            if planning:
                self._plan_slots.release()

    def on_plan(self, request: PlanInHand.Request, response: PlanInHand.Response):
        """Plan on the object's stored DMG (grown, and persisted, by this request)."""
        t0 = time.perf_counter()
        object_id = request.object_id
        try:
            with self._claim(object_id, planning=True):
                self._plan_locked(request, response, t0)
        except (PlannerError, ValueError) as e:
            response.success, response.message = False, str(e)
        except Exception as e:  # never die of a request; the stored graph was not touched
            self.get_logger().error(f"plan on {object_id!r} failed: {e!r}")
            response.success, response.message = False, f"internal error: {e!r}"
        return response

    def _plan_locked(self, request: PlanInHand.Request, response: PlanInHand.Response, t0: float) -> None:
        object_id = request.object_id
        criterion = CRITERIA.get(request.criterion)
        if criterion is None:
            raise ValueError(f"unknown criterion {request.criterion}; use 0 (shortest) or 1 (certainty)")
        stored = self.store.get(object_id) if object_id in self.store else None
        if stored is not None and not isinstance(stored, OnlineDMG):
            raise GraphStoreError(f"the graph stored for {object_id!r} is not an online DMG")
        params, kept = self.request_params(
            list(request.parameter_names), list(request.parameter_values), stored
        )
        Gi, Gd = grasp_from_msg(request.initial_grasp), grasp_from_msg(request.desired_grasp)
        cloud = msg_to_cloud(request.cloud) if request.cloud.width * request.cloud.height > 0 else None
        if stored is None and cloud is None:
            raise UnknownObjectError(f"no graph for object id {object_id!r} and no cloud in the request")
        if stored is None:
            dmg = new_dmg(cloud, params)
        else:  # neither leaves `stored` changed
            dmg = working_copy(stored) if cloud is None else stored.updated(cloud)
        dmg.params = params  # the request's overrides apply to this request only
        budget = self.node_settings().request_timeout_s
        # a stored graph that finds no path: a graph grown afresh from these grasps (plan_reusing)
        res, dmg = plan_reusing(
            dmg, Gi, Gd, criterion, t0=t0, budget_s=budget, cancelled=self.stopping.is_set
        )
        dmg.params = kept
        if res.stats["stopped"]:
            res.message += (
                f"; the stored graph of {object_id!r} is unchanged" if stored else "; nothing stored"
            )
        elif stored is None or cloud is not None or res.stats["iterations"] > 0 or res.stats["regrown"]:
            self.store.put(object_id, dmg)  # a plan that only reused the graph does not rewrite it
        fill_response(response, res)
        if res.success:
            self.publish_markers(dmg, res, Gi, Gd)

    def publish_markers(self, dmg: OnlineDMG, res, Gi: Grasp, Gd: Grasp) -> None:
        """The plan's graph, path, grasps and pushes on ~/markers (a failure there is logged, not answered)."""
        try:
            frame = self.get_parameter("marker_frame").value
            self.pub_markers.publish(plan_markers(dmg, res.motions, Gi, Gd, res.final_grasp, frame_id=frame))
        except Exception as e:
            self.get_logger().warning(f"markers of the plan not published: {e!r}")

    def on_manage_graphs(self, request: ManageGraphs.Request, response: ManageGraphs.Response):
        """LIST, DROP, SAVE or LOAD stored graphs; a bad request gets success=False and a message."""
        try:
            op = request.operation
            if op == ManageGraphs.Request.LIST:
                response.object_ids = self.store.ids()
            elif op in (ManageGraphs.Request.DROP, ManageGraphs.Request.SAVE, ManageGraphs.Request.LOAD):
                with self._claim(request.object_id, planning=False):
                    response.message = self._manage_one(op, request.object_id, request.path)
                response.object_ids = [request.object_id]
            else:
                raise ValueError(f"unknown operation {op}; use LIST=0, DROP=1, SAVE=2 or LOAD=3")
            response.stats = [stats_msg(self.store.get(i)) for i in response.object_ids if i in self.store]
            response.success = True
        except (PlannerError, ValueError, OSError) as e:
            response.success, response.message = False, str(e)
        except Exception as e:  # never die of a request (a damaged file, say): report it
            self.get_logger().error(f"manage_graphs {request.operation} {request.object_id!r} failed: {e!r}")
            response.success, response.message = False, f"internal error: {e!r}"
        return response

    def _manage_one(self, op: int, object_id: str, path: str) -> str:
        """DROP, SAVE or LOAD one object's graph (its lock held); the answer's message."""
        if op == ManageGraphs.Request.DROP:
            self.store.drop(object_id)
            return f"dropped {object_id}"
        if op == ManageGraphs.Request.SAVE and path:
            return f"saved {object_id} to {self.store.save(object_id, path)}"
        if op == ManageGraphs.Request.SAVE:
            self.store.put(object_id, self.store.get(object_id))
            return f"saved {object_id} to {self.store.path(object_id)}"
        self.store.load(object_id, path or None)
        return f"loaded {object_id}"


def fill_response(response: PlanInHand.Response, res) -> None:
    """Copy a core PlanResult into a PlanInHand response."""
    response.success, response.message = res.success, res.message
    response.motions = [motion_to_msg(m) for m in res.motions]
    if res.final_grasp is not None:
        response.final_grasp = grasp_to_msg(res.final_grasp)
    response.certainty = float(res.certainty)
    s = res.stats
    response.stats = PlanStats(
        nodes=int(s["nodes"]),
        edges=int(s["edges"]),
        components=int(s["components"]),
        expansions=int(s["expansions"]),
        planning_time=float(s["time_s"]),
        reused=bool(s["reused"]),
    )


def main(args=None):
    rclpy.init(args=args)
    try:
        node = PlannerNode()
    except (GraphStoreError, ParameterError) as e:
        print(f"planner_node: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    executor = MultiThreadedExecutor(num_threads=node.settings.executor_threads)
    try:
        rclpy.spin(node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.stopping.set()  # running requests stop at their next iteration, so the threads end
        executor.shutdown(timeout_sec=10.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
