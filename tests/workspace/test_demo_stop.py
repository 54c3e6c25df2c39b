"""`scripts/demo.py` leaves no node behind: SIGTERM (as Ctrl-C) stops its four nodes and still writes
result.json; killed outright, its nodes get SIGINT from the kernel and exit too."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import alive

ROOT = Path(__file__).resolve().parents[2]
NODES = {"sim_node", "perception_node", "planner_node", "executor_node"}


def children(pid: int) -> dict[int, str]:
    """{pid: executable name} of pid's child processes."""
    found = {}
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            for child in (task / "children").read_text().split():
                with contextlib.suppress(OSError):
                    argv = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
                    found[int(child)] = " ".join(Path(a.decode()).name for a in argv[:2])
    return found


def wait_until(done, what: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, f"{what} not within {timeout} s"
        time.sleep(0.1)


@pytest.fixture
def demo(ros_domain, tmp_path):
    """The demo started, with its four nodes running; (process, node pids, its out dir, its output)."""
    out = tmp_path / "demo"
    log = open(tmp_path / "demo.out", "wb")  # noqa: SIM115
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "demo.py"), "--no-bag", "--out", str(out)],
        env=ros_domain, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    nodes: dict[int, str] = {}

    def started() -> bool:
        nodes.update(children(proc.pid))
        assert proc.poll() is None, (tmp_path / "demo.out").read_text()
        return all(any(n in cmd for cmd in nodes.values()) for n in NODES)

    wait_until(started, "the demo's four nodes", 60)
    time.sleep(3.0)  # the nodes past their imports, spinning
    yield proc, list(nodes), out, tmp_path / "demo.out"
    for pid in [proc.pid, *nodes]:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    proc.wait()
    log.close()


def test_sigterm_stops_the_nodes_and_writes_the_result(demo):
    proc, nodes, out, output = demo
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 130, output.read_text()
    wait_until(lambda: not any(alive(p) for p in nodes), "every node stopped", 5)
    result = json.loads((out / "result.json").read_text())
    assert result["success"] is False and result["interrupted"] is True
    assert "interrupted (SIGTERM)" in output.read_text()


def test_a_killed_demo_leaves_no_node_running(demo):
    proc, nodes, _, _ = demo
    proc.kill()
    proc.wait()
    wait_until(lambda: not any(alive(p) for p in nodes), "every node gone after the demo was killed", 30)


def test_an_out_folder_that_cannot_be_made_is_refused_before_any_node_starts(ros_domain, tmp_path):
    """--out under a file: exit 2 with the reason, and no node started (catches a traceback after the
    nodes were up)."""
    (tmp_path / "file").write_text("")
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "demo.py"), "--out", str(tmp_path / "file" / "demo")],
        env=ros_domain, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2 and "--out" in r.stderr and "Not a directory" in r.stderr, r.stderr
    assert "starting" not in r.stdout
