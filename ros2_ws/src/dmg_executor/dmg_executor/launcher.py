"""dmg-launch: start the dmg nodes as processes with one YAML of parameters, and stop them together.

    dmg-launch                                   # planner, perception, sim, executor; config/dmg.yaml
    dmg-launch --no-sim                          # a real YuMi: no sim_node
    dmg-launch --params-file my.yaml -p dmg_planner.graph_dir:=/tmp/graphs --log-dir /tmp/dmg-logs

What `ros2 launch dmg_executor dmg.launch.py` does on a Jazzy install (launch/dmg.launch.py), for
workspaces without ros2 launch (this one: it is not on PyPI). Each node is its console script, run as

    <executable> --ros-args --params-file <yaml> [-p <param>:=<value> ...]

so it reads its own section of the YAML (the section named as the node names itself: `dmg_planner`,
`perception`, `yumi_sim`, `dmg_executor`), and a `-p NODE.PARAM:=VALUE` given here goes to that
node after the file (it wins). The nodes run with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (all
traffic on 127.0.0.1) unless --discovery-range or the environment says otherwise, and ROS_DOMAIN_ID
as in the environment. Each node's output goes to `<log dir>/<executable>.log` (printed at start;
rcl's own log files go to the same folder).

Ctrl-C (SIGINT) or SIGTERM stops them all: SIGINT to each node, up to --stop-timeout seconds for
them to exit, then SIGABRT for the stragglers (named; Python's fault handler writes each thread's
stack to the node's log, whose end is printed) and SIGKILL; a second Ctrl-C kills at once. When one node
exits by itself, dmg-launch says which, with its exit code and the end of its log, and stops the
others. Exit status: 0 when every node stopped cleanly on request, 1 when a node died or had to be
killed or exited non-zero, 2 on bad arguments or a node that could not be started. Each node runs
in its own session (a terminal's Ctrl-C reaches dmg-launch only, which passes it on once) and, on
Linux, gets SIGINT should dmg-launch itself die.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")
PR_SET_PDEATHSIG = 1  # linux/prctl.h
POLL_S = 0.1  # how often the children are looked at [s]
ABORT_WAIT_S = 2.0  # a straggler's time to write its stacks after SIGABRT, before SIGKILL [s]


@dataclass(frozen=True)
class NodeSpec:
    """One node of the suite: its package, console script and node name (its YAML section)."""

    package: str
    executable: str
    name: str


# the same list as launch/dmg.launch.py
NODES = (
    NodeSpec("dmg_planner", "planner_node", "dmg_planner"),
    NodeSpec("dmg_perception", "perception_node", "perception"),
    NodeSpec("dmg_executor", "sim_node", "yumi_sim"),
    NodeSpec("dmg_executor", "executor_node", "dmg_executor"),
)


# The nodes that keep the sim's time (use_sim_time) when sim_node runs: the executor times the robot's
# motions. Perception goes by its messages' stamps and the planner's budget is compute time, so they
# stay off /clock (each node on it spends CPU on every tick).
SIM_TIME = ("executor_node",)


class LaunchError(Exception):
    """Bad arguments, a bad parameter file or a node that cannot be started (exit 2)."""


@dataclass
class Child:
    """A started node: its process and where its output goes."""

    spec: NodeSpec
    proc: subprocess.Popen
    log_path: Path
    log: object = field(repr=False)

    @property
    def label(self) -> str:
        return f"{self.spec.executable} (node /{self.spec.name}, pid {self.proc.pid})"


def default_params_file() -> Path:
    """config/dmg.yaml of dmg_executor: the source tree's (editable install) or the installed share/."""
    here = Path(__file__).resolve().parent.parent / "config" / "dmg.yaml"
    if here.is_file():
        return here
    with contextlib.suppress(ImportError, LookupError, OSError, ValueError):  # a colcon install
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("dmg_executor")) / "config" / "dmg.yaml"
    return Path(sys.prefix) / "share" / "dmg_executor" / "config" / "dmg.yaml"


def default_log_dir() -> Path:
    """<ROS_LOG_DIR, or ROS_HOME/log, or ~/.ros/log>/dmg-launch-<date>-<time>-<pid>, as ros2 launch does."""
    base = os.environ.get("ROS_LOG_DIR") or os.path.join(
        os.environ.get("ROS_HOME") or os.path.expanduser("~/.ros"), "log"
    )
    return Path(base).expanduser() / f"dmg-launch-{time.strftime('%Y-%m-%d-%H-%M-%S')}-{os.getpid()}"


def check_params_file(path: Path, specs: list[NodeSpec]) -> list[str]:
    """LaunchError unless `path` is a YAML of `node: ros__parameters: {...}` sections; warnings to print."""
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise LaunchError(f"cannot read the parameter file {path}: {e}") from None
    if not isinstance(data, dict):
        raise LaunchError(
            f"{path}: expected sections `node_name: ros__parameters: ...`, got {type(data).__name__}"
        )
    sections = {}
    for key, value in data.items():
        if not isinstance(value, dict) or not isinstance(value.get("ros__parameters"), dict):
            raise LaunchError(f"{path}: section {key!r} has no `ros__parameters:` mapping")
        sections[str(key).lstrip("/")] = value
    known = {s.name for s in NODES} | {"**"}
    warnings = [
        f"{path}: section {k!r} names no node of the suite ({', '.join(sorted(known))})"
        for k in sections
        if k not in known
    ]
    if "**" not in sections:
        warnings += [
            f"{path}: no section for node {s.name!r}: it runs with its defaults"
            for s in specs
            if s.name not in sections
        ]
    return warnings


def parse_overrides(items: list[str], specs: list[NodeSpec]) -> dict[str, list[str]]:
    """{node name: ["param:=value", ...]} from NODE.PARAM:=VALUE arguments."""
    names = {s.name for s in specs}
    out: dict[str, list[str]] = {s.name: [] for s in specs}
    for item in items:
        target, sep, value = item.partition(":=")
        node, dot, param = target.partition(".")
        if not sep or not dot or not param:
            raise LaunchError(f"-p {item!r}: use NODE.PARAM:=VALUE (e.g. dmg_planner.graph_dir:=/tmp/graphs)")
        if node not in names:
            raise LaunchError(f"-p {item!r}: no node {node!r} is started; nodes: {', '.join(sorted(names))}")
        out[node].append(f"{param}:={value}")
    return out


def executable_path(name: str) -> str:
    """The console script beside this Python (the venv's bin/), else on PATH."""
    here = Path(sys.executable).parent / name
    found = str(here) if here.is_file() else shutil.which(name)
    if found is None:
        raise LaunchError(f"cannot find the executable {name!r} (is the package installed? `make setup`)")
    return found


def node_argv(spec: NodeSpec, params_file: Path, overrides: list[str]) -> list[str]:
    """The command line of one node: its executable, the YAML, then the overrides (later wins)."""
    argv = [executable_path(spec.executable), "--ros-args", "--params-file", str(params_file)]
    for o in overrides:
        argv += ["-p", o]
    return argv


def child_env(discovery_range: str, log_dir: Path) -> dict[str, str]:
    """The nodes' environment: ours, with the discovery range, rcl's log folder, unbuffered Python and
    Python's fault handler."""
    return {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery_range,
        "ROS_LOG_DIR": str(log_dir),
        "PYTHONUNBUFFERED": "1",
        "PYTHONFAULTHANDLER": "1",  # a node sent SIGABRT writes every thread's Python stack to its log
    }


def die_with_parent():
    """preexec_fn: SIGINT to the node when dmg-launch dies (Linux), so no node outlives it."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None
    parent = os.getpid()

    def preexec() -> None:
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGINT), 0, 0, 0)
        if os.getppid() != parent:  # dmg-launch died before prctl took effect
            os._exit(1)

    return preexec


def start(spec: NodeSpec, argv: list[str], env: dict[str, str], log_dir: Path) -> Child:
    """Start one node in its own session, its stdout and stderr into <log_dir>/<executable>.log."""
    log_path = log_dir / f"{spec.executable}.log"
    log = open(log_path, "wb")  # noqa: SIM115 (closed by finish())
    try:
        proc = subprocess.Popen(
            argv, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True, preexec_fn=die_with_parent(),
        )  # fmt: skip
    except OSError as e:
        log.close()
        raise LaunchError(f"cannot start {spec.executable}: {e}") from None
    return Child(spec, proc, log_path, log)


def describe_exit(code: int) -> str:
    """'exit code 2' or 'killed by SIGKILL (exit code -9)'."""
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name} (exit code {code})"
    return f"exit code {code}"


def log_tail(path: Path, lines: int = 15) -> str:
    """The last lines of a log, indented."""
    try:
        text = path.read_text(errors="replace").rstrip().splitlines()[-lines:]
    except OSError:
        return ""
    return "\n".join("    | " + line for line in text)


def say(message: str) -> None:
    print(f"dmg-launch: {message}", flush=True)


class Launcher:
    """The started nodes, the signals that stop them, and the loop that watches them."""

    def __init__(self, stop_timeout: float):
        self.stop_timeout = stop_timeout
        self.children: list[Child] = []
        self.signals = 0  # SIGINT / SIGTERM received so far

    def on_signal(self, signum, _frame) -> None:
        self.signals += 1
        if self.signals > 1:  # a second Ctrl-C: no more waiting
            for c in self.children:
                self._kill_group(c)

    def watch(self) -> Child | None:
        """Until a stop signal (None) or a node's own exit (that node)."""
        while not self.signals:
            for c in self.children:
                if c.proc.poll() is not None:
                    return c
            time.sleep(POLL_S)
        return None

    @staticmethod
    def _kill_group(c: Child) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(c.proc.pid, signal.SIGKILL)  # the node and anything it started

    def stop_all(self) -> bool:
        """SIGINT to every running node, wait, SIGKILL stragglers; True when none had to be killed."""
        for c in self.children:
            if c.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    c.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + self.stop_timeout
        while any(c.proc.poll() is None for c in self.children) and time.monotonic() < deadline:
            time.sleep(POLL_S)
        clean = True
        for c in self.children:
            if c.proc.poll() is None:
                clean = False
                with contextlib.suppress(ProcessLookupError):
                    c.proc.send_signal(signal.SIGABRT)  # its fault handler writes where it hangs
                with contextlib.suppress(subprocess.TimeoutExpired):
                    c.proc.wait(ABORT_WAIT_S)
                say(f"{c.label} did not stop within {self.stop_timeout:g} s of SIGINT: killing it; "
                    f"its log {c.log_path} (with its threads' stacks) ends:\n{log_tail(c.log_path, 40)}")  # fmt: skip
            self._kill_group(c)  # stragglers, and whatever a node left in its session
            c.proc.wait()
            c.log.close()
        return clean

    def report(self) -> bool:
        """One line per node with how it ended; True when every one exited 0."""
        ok = True
        for c in self.children:
            say(f"{c.label}: {describe_exit(c.proc.returncode)}")
            ok = ok and c.proc.returncode == 0
        return ok


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="dmg-launch",
        description="Start planner_node, perception_node, sim_node and executor_node with one YAML of "
        "parameters (as `ros2 launch dmg_executor dmg.launch.py`); Ctrl-C stops them all.",
    )
    ap.add_argument("--params-file", type=Path, default=None, help="YAML of the nodes' parameters "
                    f"(default: dmg_executor's config/dmg.yaml, {default_params_file()})")  # fmt: skip
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NODE.PARAM:=VALUE",
                    help="a parameter for one node, after the YAML (e.g. -p dmg_planner.graph_dir:=/tmp/g)")  # fmt: skip
    ap.add_argument("--no-sim", action="store_true", help="do not start sim_node (a real YuMi)")
    ap.add_argument("--log-dir", type=Path, default=None,
                    help="folder of the nodes' logs (default: ~/.ros/log/dmg-launch-<date>-<time>-<pid>)")  # fmt: skip
    ap.add_argument("--discovery-range", choices=DISCOVERY_RANGES, default=None,
                    help="ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes (default: the environment's, else LOCALHOST)")  # fmt: skip
    ap.add_argument("--stop-timeout", type=float, default=20.0,
                    help="seconds the nodes get to exit after SIGINT before SIGKILL (default 20)")  # fmt: skip
    return ap.parse_args(argv)


def prepare(args: argparse.Namespace) -> tuple[list[NodeSpec], list[list[str]], dict[str, str], Path]:
    """(nodes, their command lines, their environment, the log folder); LaunchError when something is wrong."""
    specs = [s for s in NODES if not (args.no_sim and s.executable == "sim_node")]
    params_file = (args.params_file or default_params_file()).expanduser().resolve()
    for w in check_params_file(params_file, specs):
        say(f"warning: {w}")
    overrides = parse_overrides(args.param, specs)
    clock = [] if args.no_sim else ["use_sim_time:=true"]  # the sim's /clock (a user's -p still wins)
    argvs = [
        node_argv(s, params_file, (clock if s.executable in SIM_TIME else []) + overrides[s.name])
        for s in specs
    ]
    rng = args.discovery_range or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "LOCALHOST"
    if rng not in DISCOVERY_RANGES:
        raise LaunchError(f"ROS_AUTOMATIC_DISCOVERY_RANGE={rng!r}: use one of {', '.join(DISCOVERY_RANGES)}")
    log_dir = (args.log_dir or default_log_dir()).expanduser().resolve()
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise LaunchError(f"cannot create the log folder {log_dir}: {e}") from None
    domain = os.environ.get("ROS_DOMAIN_ID", "0 (unset)")
    say(f"parameters from {params_file}; ROS_DOMAIN_ID {domain}, discovery range {rng}; logs in {log_dir}")
    return specs, argvs, child_env(rng, log_dir), log_dir


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    launcher = Launcher(args.stop_timeout)
    signal.signal(signal.SIGINT, launcher.on_signal)
    signal.signal(signal.SIGTERM, launcher.on_signal)
    try:
        specs, argvs, env, log_dir = prepare(args)
        for spec, node_cmd in zip(specs, argvs, strict=True):
            c = start(spec, node_cmd, env, log_dir)
            launcher.children.append(c)
            say(f"started {c.label}, log: {c.log_path}")
    except LaunchError as e:
        say(f"error: {e}")
        launcher.stop_all()
        raise SystemExit(2) from None
    say("running; Ctrl-C stops every node")
    dead = launcher.watch()
    if dead is None:
        say("stopping every node (SIGINT; Ctrl-C again to kill them now)")
    else:
        tail = log_tail(dead.log_path)
        say(f"{dead.label} exited by itself with {describe_exit(dead.proc.returncode)}; its log "
            f"{dead.log_path} ends:\n{tail}\ndmg-launch: stopping the other nodes")  # fmt: skip
    clean = launcher.stop_all()
    all_zero = launcher.report()
    raise SystemExit(0 if dead is None and clean and all_zero else 1)


if __name__ == "__main__":
    main()
