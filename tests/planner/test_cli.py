"""dmg-plan on the command line: JSON output, exit codes, the graph picture, the offline method."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from dmg_planner.cloud import save_cloud

from .helpers import box_cloud

EXE = str(Path(sys.executable).parent / "dmg-plan")
GI = '{"g1": [-0.02, -0.015, -0.01], "g2": [-0.02, 0.015, -0.01], "q_wxyz": [1, 0, 0, 0]}'
GD = {"g1": [0.02, -0.015, 0.01], "g2": [0.02, 0.015, 0.01], "q_wxyz": [0.7071068, 0, -0.7071068, 0]}


def dmg_plan(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=120)


def test_cli_plans_and_draws(tmp_path):
    cloud = tmp_path / "box.npy"
    save_cloud(cloud, box_cloud(5000))
    desired = tmp_path / "desired.json"
    desired.write_text(json.dumps(GD))
    png = tmp_path / "graph.png"
    out = dmg_plan(
        "--cloud", str(cloud), "--initial", GI, "--desired", str(desired), "--json", "--graph-png", str(png)
    )
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["success"] and res["stats"]["nodes"] > 4 and not res["stats"]["reused"]
    assert res["stats"]["time_s"] > 0
    last = [m for m in res["motions"] if m["type"] == "translation"][-1]
    assert np.allclose(last["finger1"], GD["g1"]) and np.allclose(last["finger2"], GD["g2"])
    assert set(last) == {"type", "finger1", "finger2", "push_point", "push_direction", "certainty"}
    assert png.stat().st_size > 10000

    off = dmg_plan(
        "--cloud", str(cloud), "--initial", GI, "--desired", str(desired), "--json", "--method", "offline"
    )
    assert off.returncode == 0, off.stderr
    assert json.loads(off.stdout)["success"]


def test_cli_bad_input_and_no_plan(tmp_path):
    cloud = tmp_path / "box.npy"
    save_cloud(cloud, box_cloud(3000))
    bad_q = GI.replace('"q_wxyz": [1, 0, 0, 0]', '"q_wxyz": [1, 0.3, 0, 0]')
    out = dmg_plan("--cloud", str(cloud), "--initial", bad_q, "--desired", json.dumps(GD), "--json")
    assert out.returncode == 2 and not json.loads(out.stdout)["success"]
    assert "not unit" in json.loads(out.stdout)["message"]
    missing = dmg_plan("--cloud", str(tmp_path / "nope.npy"), "--initial", GI, "--desired", json.dumps(GD))
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    # max_it=0 grows nothing: no path, a clean non-zero exit
    none = dmg_plan(
        "--cloud", str(cloud), "--initial", GI, "--desired", json.dumps(GD), "--json", "--max_it", "0"
    )
    assert none.returncode == 1 and not json.loads(none.stdout)["success"]


def test_cli_reads_parameters_from_yaml(tmp_path):
    cloud = tmp_path / "box.npy"
    save_cloud(cloud, box_cloud(3000))
    params = tmp_path / "p.yaml"
    params.write_text("preset: partial\nmax_it: 0\n")
    out = dmg_plan(
        "--cloud", str(cloud), "--initial", GI, "--desired", json.dumps(GD), "--json", "--params", str(params)
    )
    assert out.returncode == 1 and "max_it=0" in json.loads(out.stdout)["message"]
    params.write_text("no_such_parameter: 1\n")
    bad = dmg_plan(
        "--cloud", str(cloud), "--initial", GI, "--desired", json.dumps(GD), "--params", str(params)
    )
    assert bad.returncode == 2 and "unknown planner parameter" in bad.stderr


def test_the_cli_imports_none_of_the_heavy_libraries_a_plan_does_not_use():
    # a cold dmg-plan's wall time is mostly imports (docs/BENCHMARKS.md, "Planner speed"): scipy.spatial
    # alone was 0.3 s of it; Open3D (normals) and matplotlib (--graph-png) load only when asked for
    heavy = ["scipy", "open3d", "torch", "matplotlib", "rclpy"]
    code = (
        "import sys, os; import dmg_planner.cli; "
        f"print([m for m in {heavy!r} if m in sys.modules], os.environ.get('OMP_NUM_THREADS'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == ["[]", "None"], (
        out.stdout
    )  # and the KD-tree's thread setting is not left behind
