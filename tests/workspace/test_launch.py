"""Starting the suite: launch/dmg.launch.py (for ros2 launch, not installable here) and dmg-launch.

The launch file cannot run without launch and launch_ros, so it is run here against stand-ins with
their documented signatures (launch_ros.actions.Node, launch.actions.DeclareLaunchArgument, ...),
which record what it asks for. dmg-launch is run for real: the four nodes on the test's private
domain, stopped with SIGINT.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import re
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest
import yaml
from conftest import alive

from dmg_executor.launcher import NODES

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "ros2_ws" / "src" / "dmg_executor"
LAUNCH_FILE = PKG / "launch" / "dmg.launch.py"
YAML_FILE = PKG / "config" / "dmg.yaml"
STARTED = re.compile(r"started (\S+) \(node /(\S+), pid (\d+)\), log: (.+)$", re.M)


# ---------- the launch file, against stand-ins of launch and launch_ros ----------


class Recorded:
    """A stand-in action: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchDescription(Recorded):
    def __init__(self, initial_entities=None, *, deprecated_reason=None):
        super().__init__(initial_entities=list(initial_entities or []))
        self.entities = list(initial_entities or [])


class DeclareLaunchArgument(Recorded):
    def __init__(self, name, *, default_value=None, description=None, choices=None, **kwargs):
        super().__init__(name, default_value=default_value, description=description, **kwargs)
        self.name, self.default_value = name, default_value


class LaunchConfiguration(Recorded):
    def __init__(self, variable_name, *, default=None):
        super().__init__(variable_name)
        self.variable_name = variable_name


class IfCondition(Recorded):
    def __init__(self, predicate_expression):
        super().__init__(predicate_expression)
        self.predicate = predicate_expression


EXECUTE_PROCESS_KWARGS = {"output", "emulate_tty", "condition", "respawn", "respawn_delay", "prefix",
                          "sigterm_timeout", "sigkill_timeout", "shell", "additional_env", "cwd", "env"}  # fmt: skip


class Node(Recorded):
    """launch_ros.actions.Node's keyword arguments (Humble to Jazzy); the rest go to ExecuteProcess."""

    def __init__(self, *, executable, package=None, name=None, namespace=None, exec_name=None, parameters=None,
                 remappings=None, ros_arguments=None, arguments=None, **kwargs):  # fmt: skip
        unknown = set(kwargs) - EXECUTE_PROCESS_KWARGS
        assert not unknown, f"Node() does not take {unknown}"
        assert parameters is None or isinstance(parameters, list), "Node(parameters=...) must be a list"
        super().__init__(executable=executable, package=package, name=name, parameters=parameters, **kwargs)


def stand_ins() -> dict[str, types.ModuleType]:
    mods = {}
    for name, attrs in {
        "launch": {"LaunchDescription": LaunchDescription},
        "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument},
        "launch.conditions": {"IfCondition": IfCondition},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros": {},
        "launch_ros.actions": {"Node": Node},
    }.items():
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        mods[name] = m
    return mods


def setup_kwargs(package_dir: Path, monkeypatch) -> dict:
    """What a package's setup.py passes to setuptools.setup()."""
    import setuptools

    got = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: got.update(kw))
    monkeypatch.chdir(package_dir)
    exec(compile((package_dir / "setup.py").read_text(), "setup.py", "exec"), {"__name__": "__main__"})
    return got


def test_launch_file_starts_every_node_with_the_yaml(monkeypatch):
    compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), "exec")  # it is Python
    for name, module in stand_ins().items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)  # the venv's ament index (make setup registers dmg_*)
    spec = importlib.util.spec_from_file_location("dmg_launch_file", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()

    assert isinstance(ld, LaunchDescription)
    args = {a.name: a for a in ld.entities if isinstance(a, DeclareLaunchArgument)}
    assert set(args) == {"params_file", "sim"}
    assert Path(args["params_file"].default_value).samefile(YAML_FILE)  # share/dmg_executor/config/dmg.yaml
    nodes = [a for a in ld.entities if isinstance(a, Node)]
    assert [(n.kwargs["package"], n.kwargs["executable"], n.kwargs["name"]) for n in nodes] == [
        (s.package, s.executable, s.name) for s in NODES
    ]  # the nodes dmg-launch starts
    for n in nodes:
        params, *more = n.kwargs["parameters"]
        assert isinstance(params, LaunchConfiguration) and params.variable_name == "params_file"
        cond = n.kwargs.get("condition")
        if n.kwargs["executable"] == "sim_node":
            assert isinstance(cond, IfCondition) and cond.predicate.variable_name == "sim"
        else:
            assert cond is None
        if n.kwargs["executable"] == "executor_node":  # it keeps the sim's /clock when the sim runs
            (clock,) = more
            assert clock["use_sim_time"].variable_name == "sim"
        else:
            assert more == []

    for s in NODES:  # each executable is a console script of its package
        pkg_dir = ROOT / "ros2_ws" / "src" / s.package
        scripts = setup_kwargs(pkg_dir, monkeypatch)["entry_points"]["console_scripts"]
        assert any(line.split("=")[0].strip() == s.executable for line in scripts), (s, scripts)


def test_setup_installs_the_launch_file_the_yamls_and_dmg_launch(monkeypatch):
    kw = setup_kwargs(PKG, monkeypatch)
    data = {dest: files for dest, files in kw["data_files"]}
    assert data["share/dmg_executor/launch"] == ["launch/dmg.launch.py"]
    assert data["share/dmg_executor/config"] == ["config/dmg.yaml", "config/baxter.yaml"]
    assert all((PKG / f).is_file() for files in data.values() for f in files)
    assert "dmg-launch = dmg_executor.launcher:main" in kw["entry_points"]["console_scripts"]
    assert (Path(sys.executable).parent / "dmg-launch").is_file(), "run `make setup`"


def test_yaml_has_one_section_per_node_in_the_standard_layout():
    data = yaml.safe_load(YAML_FILE.read_text())
    assert list(data) == [s.name for s in NODES]
    assert all(
        set(section) == {"ros__parameters"} and section["ros__parameters"] for section in data.values()
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["-p", "graph_dir:=/tmp/x"], "use NODE.PARAM:=VALUE"),
        (["-p", "nobody.x:=1"], "no node 'nobody' is started"),
        (["--no-sim", "-p", "yumi_sim.rate:=1.0"], "no node 'yumi_sim' is started"),
        (["--params-file", "/nonexistent/dmg.yaml"], "cannot read the parameter file"),
    ],
)
def test_dmg_launch_refuses_bad_arguments_before_starting_anything(argv, message, ros_domain, tmp_path):
    out = subprocess.run(
        [str(Path(sys.executable).parent / "dmg-launch"), "--log-dir", str(tmp_path), *argv],
        env=ros_domain, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 2 and message in out.stdout, out.stdout + out.stderr
    assert not STARTED.search(out.stdout)


# ---------- dmg-launch for real ----------


class Launch:
    """dmg-launch as a process (its own session), its output in a file."""

    def __init__(self, argv: list[str], env: dict, out: Path):
        self.out_path = out
        self._out = open(out, "wb")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen(
            [str(Path(sys.executable).parent / "dmg-launch"), *argv],
            env=env, stdout=self._out, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip

    def output(self) -> str:
        return self.out_path.read_text(errors="replace")

    def started(self) -> dict[str, tuple[str, int, Path]]:
        """{executable: (node name, pid, log)} from the 'started' lines so far."""
        return {m[1]: (m[2], int(m[3]), Path(m[4])) for m in STARTED.finditer(self.output())}

    def wait_started(self, n: int, timeout: float = 60.0) -> dict:
        deadline = time.monotonic() + timeout
        while len(self.started()) < n:
            assert self.proc.poll() is None, f"dmg-launch exited early:\n{self.output()}"
            assert time.monotonic() < deadline, f"dmg-launch did not start {n} nodes:\n{self.output()}"
            time.sleep(0.1)
        return self.started()

    def wait_exit(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"dmg-launch still running {timeout} s later:\n{self.output()}")

    def close(self) -> None:
        """Whatever the test left: the launcher and every node it started, killed."""
        pids = [self.proc.pid] + [pid for _, pid, _ in self.started().values()]
        for pid in pids:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pid, signal.SIGKILL)
        self.proc.wait()
        self._out.close()


@pytest.fixture
def dmg_launch(ros_domain, tmp_path):
    made: list[Launch] = []

    def run(*argv: str, env: dict | None = None) -> Launch:
        launch = Launch(list(argv), env or ros_domain, tmp_path / f"dmg-launch-{len(made)}.out")
        made.append(launch)
        return launch

    yield run
    for launch in made:
        launch.close()


def processes_in_sessions(sids: set[int]) -> list[int]:
    """Live processes in these sessions: each node runs in its own, with whatever it starts."""
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()  # after "pid (comm)"
            except OSError:
                continue
            if int(fields[3]) in sids and fields[0] != "Z":  # state, ppid, pgrp, session
                found.append(int(proc.name))
    return found


def spin_until(node, launch: Launch, done, what: str, timeout: float = 120.0) -> None:
    """Spin the test's node until done(); fail at once should dmg-launch exit (a node died)."""
    deadline = time.monotonic() + timeout
    while not done():
        assert launch.proc.poll() is None, f"dmg-launch exited while waiting for {what}:\n{launch.output()}"
        assert time.monotonic() < deadline, f"no {what} within {timeout} s:\n{launch.output()}"
        node.test_executor.spin_once(timeout_sec=0.1)


def call_while_running(node, launch: Launch, srv_type, name: str, request):
    """Call a service of a node dmg-launch started."""
    client = node.create_client(srv_type, name)
    spin_until(node, launch, client.service_is_ready, f"service {name}")
    future = client.call_async(request)
    spin_until(node, launch, future.done, f"an answer from {name}")
    node.destroy_client(client)
    return future.result()


def wait_for_joint_states(node, launch: Launch) -> None:
    from sensor_msgs.msg import JointState

    got = []
    sub = node.create_subscription(JointState, "/joint_states", got.append, 10)
    spin_until(node, launch, lambda: bool(got), "/joint_states from sim_node")
    node.destroy_subscription(sub)


def parameters_of(node, launch: Launch, node_name: str, names: list[str]) -> dict:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    req = GetParameters.Request(names=names)
    res = call_while_running(node, launch, GetParameters, f"/{node_name}/get_parameters", req)
    return {n: parameter_value_to_python(v) for n, v in zip(names, res.values, strict=True)}


def test_dmg_launch_starts_the_suite_with_the_yaml_and_stops_it_on_sigint(
    dmg_launch, ros_client_node, ros_domain, tmp_path
):
    from dmg_msgs.srv import ManageGraphs

    graphs, logs = tmp_path / "graphs", tmp_path / "logs"
    env = {k: v for k, v in ros_domain.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}  # its default
    launch = dmg_launch(
        "--log-dir",
        str(logs),
        "-p",
        f"dmg_planner.graph_dir:={graphs}",
        "-p",
        "yumi_sim.rgb_rate:=0.0",
        env=env,
    )
    started = launch.wait_started(len(NODES))
    assert {exe: name for exe, (name, _, _) in started.items()} == {s.executable: s.name for s in NODES}
    assert "discovery range LOCALHOST" in launch.output() and str(YAML_FILE) in launch.output()
    for exe, (_, pid, _) in started.items():
        environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        assert b"ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in environ, exe
        assert f"ROS_DOMAIN_ID={ros_domain['ROS_DOMAIN_ID']}".encode() in environ, exe

    listed = call_while_running(
        ros_client_node, launch, ManageGraphs, "/dmg_planner/manage_graphs", ManageGraphs.Request()
    )
    assert listed.success and list(listed.object_ids) == []
    wait_for_joint_states(ros_client_node, launch)
    assert graphs.is_dir()  # the override reached the planner

    # every node runs with its section of the YAML (and the overrides after it)
    for node_name, section in yaml.safe_load(YAML_FILE.read_text()).items():
        want = dict(section["ros__parameters"])
        if node_name == "dmg_planner":
            want["graph_dir"] = str(graphs)
        if node_name == "yumi_sim":
            want["rgb_rate"] = 0.0
        if node_name == "dmg_executor":
            want["use_sim_time"] = True  # the executor times the motions on the sim's /clock
        got = parameters_of(ros_client_node, launch, node_name, list(want))
        assert {k: v if isinstance(v, str | bool | int | float) else list(v) for k, v in got.items()} == want

    assert launch.proc.poll() is None
    launch.proc.send_signal(signal.SIGINT)  # Ctrl-C
    assert launch.wait_exit(120) == 0, launch.output()
    out = launch.output()
    for exe, (name, pid, log) in started.items():
        assert f"{exe} (node /{name}, pid {pid}): exit code 0" in out, out
        assert not alive(pid), f"{exe} (pid {pid}) outlived dmg-launch"
        assert log.parent == logs and log.is_file()
    assert (logs / "planner_node.log").read_text().count("graphs in") == 1
    assert processes_in_sessions({pid for _, pid, _ in started.values()}) == []  # nor anything they started


def test_dmg_launch_stops_every_node_when_one_dies(dmg_launch, tmp_path):
    launch = dmg_launch(
        "--log-dir", str(tmp_path / "logs"), "--stop-timeout", "60",
        "-p", f"dmg_planner.graph_dir:={tmp_path / 'graphs'}", "-p", "dmg_planner.le:=5.0",  # out of range: exit 2
    )  # fmt: skip
    assert launch.wait_exit(180) == 1, launch.output()
    out = launch.output()
    started = launch.started()
    assert set(started) == {s.executable for s in NODES}
    _, pid, log = started["planner_node"]
    assert f"planner_node (node /dmg_planner, pid {pid}) exited by itself with exit code 2" in out, out
    assert "le" in out.split("exited by itself", 1)[1]  # the end of its log says why
    assert "stopping the other nodes" in out
    for exe, (name, pid, _) in started.items():
        assert f"{exe} (node /{name}, pid {pid}): " in out.rsplit("stopping the other nodes", 1)[1]
        assert not alive(pid), f"{exe} (pid {pid}) outlived dmg-launch"
    assert processes_in_sessions({pid for _, pid, _ in started.values()}) == []


def test_a_node_that_ignores_sigint_is_killed_with_where_it_hung_in_the_output(tmp_path, capsys):
    from dmg_executor.launcher import Launcher, NodeSpec, child_env, start

    node = tmp_path / "stuck_node"
    node.write_text(
        f"#!{sys.executable}\n"
        "import signal, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "def wait_for_the_lost_lock():\n"
        "    while True:\n"
        "        time.sleep(0.05)\n"
        "print('stuck_node up', flush=True)\n"
        "wait_for_the_lost_lock()\n"
    )
    node.chmod(0o755)
    launcher = Launcher(stop_timeout=1.0)
    c = start(NodeSpec("pkg", "stuck_node", "stuck"), [str(node)], child_env("LOCALHOST", tmp_path), tmp_path)
    launcher.children.append(c)
    deadline = time.monotonic() + 30
    while "stuck_node up" not in c.log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert launcher.stop_all() is False
    out = capsys.readouterr().out
    assert "did not stop within 1 s of SIGINT: killing it" in out, out
    assert "wait_for_the_lost_lock" in out, out  # the fault handler's stack, from its log
    assert c.proc.returncode is not None and not alive(c.proc.pid)
