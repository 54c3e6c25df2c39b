"""Shared fixtures: a private ROS 2 domain on loopback, node processes, and a client node in the test."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent

# Every test run gets its own DDS domain and keeps all traffic on 127.0.0.1, so parallel runs on one
# machine never see each other. Set before rclpy is imported anywhere, as rcl reads them at init.
os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)


def alive(pid: int) -> bool:
    """Whether process pid runs (a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/status")
    return not (status.exists() and "\nState:\tZ" in status.read_text())


@pytest.fixture(scope="session")
def ros_domain() -> dict[str, str]:
    """The environment node processes run in: the test run's private domain, loopback only."""
    return {
        **os.environ,
        "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"],
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONUNBUFFERED": "1",
    }


@pytest.fixture
def ros_client_node():
    """An rclpy node in the test process, for calling services and actions of node processes."""
    import rclpy
    import rclpy.executors
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node(f"test_client_{os.getpid()}", context=context)
    node.test_executor = rclpy.executors.SingleThreadedExecutor(context=context)
    node.test_executor.add_node(node)
    yield node
    node.test_executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=context)


def call_service(node, srv_type, name: str, request, timeout: float = 30.0):
    """Call service `name` from `node` and return the response; fail the test on a time-out."""
    client = node.create_client(srv_type, name)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            pytest.fail(f"service {name} did not appear within {timeout} s")
        future = client.call_async(request)
        node.test_executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            pytest.fail(f"service {name} did not answer within {timeout} s")
        return future.result()
    finally:
        node.destroy_client(client)


class NodeProcess:
    """A node started as its own process; stopped with SIGINT like `ros2 run` on Ctrl-C."""

    def __init__(self, argv: list[str], env: dict[str, str], log: Path):
        self.argv = argv
        self.log_path = log
        self._log = open(log, "wb")  # noqa: SIM115 (closed in stop())
        exe = argv[0] if os.sep in argv[0] else str(VENV_BIN / argv[0])
        self.proc = subprocess.Popen([exe, *argv[1:]], env=env, stdout=self._log, stderr=subprocess.STDOUT)

    def output(self) -> str:
        """Everything the node printed so far."""
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGKILL if it does not exit within `timeout`; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def launch_node(ros_domain, ros_client_node, tmp_path):
    """launch_node(argv, ready_service=(srv_type, name)) starts a node and waits until the service answers."""
    started: list[NodeProcess] = []

    def launch(
        argv: list[str], ready_service=None, timeout: float = 30.0, env: dict | None = None
    ) -> NodeProcess:
        log = tmp_path / f"{Path(argv[0]).name}-{len(started)}.log"
        node = NodeProcess(argv, {**ros_domain, **(env or {})}, log)
        started.append(node)
        if ready_service is not None:
            srv_type, name = ready_service
            client = ros_client_node.create_client(srv_type, name)
            deadline = time.monotonic() + timeout
            while not client.wait_for_service(timeout_sec=0.2):
                if node.proc.poll() is not None:
                    pytest.fail(f"{argv[0]} exited with {node.proc.returncode}:\n{node.output()}")
                if time.monotonic() > deadline:
                    pytest.fail(f"{argv[0]}: service {name} not ready after {timeout} s:\n{node.output()}")
            ros_client_node.destroy_client(client)
        return node

    yield launch
    for node in started:
        node.stop()


@pytest.fixture
def call(ros_client_node):
    """call(srv_type, name, request, timeout=30) -> response, from the test's client node."""

    def _call(srv_type, name: str, request, timeout: float = 30.0):
        return call_service(ros_client_node, srv_type, name, request, timeout)

    return _call
