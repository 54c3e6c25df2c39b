"""The main job of `make demo`: start dmg's nodes on a private loopback domain and talk to them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "demo"
BIN = Path(sys.executable).parent

os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402  (after the domain is chosen)
from rclpy.node import Node  # noqa: E402

from dmg_msgs.srv import ManageGraphs  # noqa: E402


def start(name: str, *args: str) -> subprocess.Popen:
    """Start a node from its console script, logging to out/demo/<name>.log."""
    log = open(OUT / f"{name}.log", "wb")  # noqa: SIM115 (the child process owns it)
    print(f"[demo] starting {name} (log: {log.name})")
    return subprocess.Popen([str(BIN / name), *args], stdout=log, stderr=subprocess.STDOUT)


def call(node: Node, srv_type, name: str, request, timeout: float = 30.0):
    """Call a service and return (response, round-trip seconds)."""
    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=timeout):
        raise SystemExit(f"[demo] service {name} did not come up within {timeout} s")
    t0 = time.perf_counter()
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise SystemExit(f"[demo] service {name} did not answer within {timeout} s")
    return future.result(), time.perf_counter() - t0


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    graph_dir = OUT / "graphs"
    procs = [start("planner_node", "--ros-args", "-p", f"graph_dir:={graph_dir}")]
    rclpy.init()
    node = Node("dmg_demo")
    try:
        response, dt = call(node, ManageGraphs, "/dmg_planner/manage_graphs", ManageGraphs.Request())
        print(
            f"[demo] planner_node answered ManageGraphs LIST in {dt * 1000:.1f} ms: stored graphs {list(response.object_ids)}"
        )
        return 0 if response.success else 1
    finally:
        node.destroy_node()
        rclpy.shutdown()
        for p in procs:
            p.send_signal(signal.SIGINT)
            p.wait(10)
        print("[demo] nodes stopped")


if __name__ == "__main__":
    sys.exit(main())
