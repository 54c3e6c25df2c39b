#!/usr/bin/env python3
"""Motion layer timings: DualArmIK (pink's differential IK, daqp) per target and per path waypoint, push paths, 1 kHz checks.

Run: nice .venv/bin/python bench/bench_ik.py [--targets 200] [--paths 40] [--pushes 20] [--seed 0]
        [--backend qp|pink]

--backend picks how DualArmIK solves pink's QP (ik.py): "qp" (default, built in ik.py, daqp on the
limit box) or "pink" (pink.solve_ik); the same steps, so the same answers and only the times differ.

From the FACING pose (arms.FACING: both grippers in front of the body, 0.2 m apart):
- random targets: tcp poses of configurations drawn around FACING (N(0, 0.3 rad) per joint, clipped
  to the limits), for the right arm, the left arm and both together; each solved cold from FACING;
  time per solve and success (within 1 mm and 1 degree);
- straight lines: 5 cm of one tcp (or both) in a random direction every 2 mm from a random start near
  FACING (N(0, 0.1 rad)), solved warm-started waypoint to waypoint (solve_path); time per waypoint,
  paths solved whole (a line that leaves the arm's reach on its branch stops with NoIKSolution);
- push: the left tcp (pusher) approaches 3 cm along a push direction to the contact, holds (contact),
  pushes 4 cm at 0.1 m/s (tcp_speed), retreats 3 cm back, the right tcp held still (targets for both
  arms at every waypoint, 2 mm apart); the time to build (IK) and time-parametrise all four phases;
- every trajectory made (lines and push phases) checked at 1 kHz (check_trajectory, robot and table
  collisions included for the push phases): violations.
Prints progress, then one JSON object last.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from tqdm import tqdm

from dmg_executor.arms import FACING, SIDES, DualArm
from dmg_executor.collision import SceneChecker
from dmg_executor.exceptions import ExecutorError
from dmg_executor.ik import DualArmIK
from dmg_executor.trajectory import check_trajectory, time_parametrize

STEP = 0.002  # [m] between waypoints
SIDE_SETS = (("right",), ("left",), ("right", "left"))


class TimedIK(DualArmIK):
    """DualArmIK that records how long each solve (one target, or one waypoint of a path) takes."""

    def solve(self, q0, targets, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return super().solve(q0, targets, *args, **kwargs)
        finally:
            self.times.append(time.perf_counter() - t0)


def translated(world_T_tcp: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The pose moved by offset [m] in world."""
    T = world_T_tcp.copy()
    T[:3, 3] += offset
    return T


def line(arms: DualArm, q: np.ndarray, moves: dict[str, np.ndarray], length: float) -> list[dict]:
    """Waypoints every STEP moving each side in `moves` along its unit direction, the others held."""
    start = {side: arms.tcp_pose(q, side) for side in SIDES}
    n = round(length / STEP)
    return [
        {side: translated(start[side], moves.get(side, np.zeros(3)) * STEP * (k + 1)) for side in SIDES}
        for k in range(n)
    ]


def random_near(arms: DualArm, q0: np.ndarray, sides, sigma: float, rng) -> np.ndarray:
    """q0 with the arm joints of `sides` moved by N(0, sigma) [rad], clipped to the limits."""
    q = q0.copy()
    for side in sides:
        q[arms.arm(side).q_idx] += rng.normal(0.0, sigma, 7)
    return np.clip(q, arms.lower, arms.upper)


def bench_targets(arms, ik, q0, n, rng) -> dict:
    """Cold solves of random reachable targets."""
    ik.times, solved = [], 0
    for k in tqdm(range(n), desc="random targets"):
        sides = SIDE_SETS[k % 3]
        q_target = random_near(arms, q0, sides, 0.3, rng)
        try:
            ik.solve(q0, {side: arms.tcp_pose(q_target, side) for side in sides})
            solved += 1
        except ExecutorError:
            pass
    return {"n": n, "success": solved / n, **percentiles(ik.times, "solve_ms")}


def bench_lines(arms, ik, q0, n, rng) -> tuple[dict, list]:
    """Warm-started 5 cm lines; per-waypoint times and the paths (for the 1 kHz check)."""
    ik.times, paths, failures = [], [], {}
    for k in tqdm(range(n), desc="straight lines"):
        sides = SIDE_SETS[k % 3]
        q_start = random_near(arms, q0, sides, 0.1, rng)
        moves = {side: unit(rng.normal(size=3)) for side in sides}
        try:
            path = ik.solve_path(q_start, line(arms, q_start, moves, 0.05))
        except ExecutorError as error:
            failures[type(error).__name__] = failures.get(type(error).__name__, 0) + 1
            continue
        paths.append(np.vstack([q_start, path]))
    figures = {"n": n, "solved_whole": len(paths) / n, "failures": failures, "waypoints": len(ik.times)}
    return {**figures, **percentiles(ik.times, "waypoint_ms")}, paths


def push_phases(arms, ik, q0, direction) -> list[tuple[str, object]]:
    """(name, trajectory) of approach, contact, push and retreat of the left tcp along `direction`."""
    approach = ik.solve_path(q0, line(arms, q0, {"left": direction}, 0.03))
    push = ik.solve_path(approach[-1], line(arms, approach[-1], {"left": direction}, 0.04))
    retreat = ik.solve_path(push[-1], line(arms, push[-1], {"left": -direction}, 0.03))
    return [
        ("approach", time_parametrize(np.vstack([q0, approach]), arms)),
        ("contact", time_parametrize(approach[-1:], arms)),
        ("push", time_parametrize(np.vstack([approach[-1], push]), arms, tcp_speed=0.1)),
        ("retreat", time_parametrize(np.vstack([push[-1], retreat]), arms)),
    ]


def bench_pushes(arms, ik, q0, n, rng) -> tuple[dict, list]:
    """Build and parametrise the four phases of n pushes in random directions towards the right tcp."""
    totals, trajectories, failed = [], [], 0
    for _ in tqdm(range(n), desc="push paths"):
        direction = unit(np.array([0.0, -1.0, 0.0]) + rng.normal(0.0, 0.3, 3))
        t0 = time.perf_counter()
        try:
            phases = push_phases(arms, ik, q0, direction)
        except ExecutorError:
            failed += 1
            continue
        totals.append(time.perf_counter() - t0)
        trajectories += [traj for _, traj in phases]
    durations = [traj.duration for traj in trajectories]
    return {
        "n": n,
        "failed": failed,
        "duration_s_max": float(max(durations)),
        **percentiles(totals, "all_phases_ms"),
    }, trajectories


def bench_checks(arms, line_paths, push_trajectories) -> dict:
    """1 kHz checks of the lines' trajectories (limits) and the push phases (limits and collisions)."""
    checker = SceneChecker(arms)
    violations, samples, t0 = [], 0, time.perf_counter()
    for path in tqdm(line_paths, desc="1 kHz check, lines"):
        traj = time_parametrize(path, arms)
        violations += check_trajectory(traj, arms)
        samples += int(np.ceil(traj.duration * 1000)) + 1
    for traj in tqdm(push_trajectories, desc="1 kHz check, push phases"):
        violations += check_trajectory(traj, arms, checker=checker)
        samples += int(np.ceil(traj.duration * 1000)) + 1
    elapsed = time.perf_counter() - t0
    return {
        "trajectories": len(line_paths) + len(push_trajectories),
        "samples": samples,
        "violations": len(violations),
        "examples": [str(v) for v in violations[:3]],
        "check_ms_per_1000_samples": 1e6 * elapsed / max(samples, 1),
    }


def unit(v: np.ndarray) -> np.ndarray:
    """v / |v|."""
    return v / np.linalg.norm(v)


def percentiles(seconds: list[float], name: str) -> dict:
    """p50 and p95 of a list of durations, in ms."""
    ms = 1e3 * np.array(seconds) if seconds else np.array([np.nan])
    return {f"{name}_p50": float(np.percentile(ms, 50)), f"{name}_p95": float(np.percentile(ms, 95))}


def main() -> None:
    """Run the four benches and print their figures, a JSON object last."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=200, help="random reachable targets")
    parser.add_argument("--paths", type=int, default=40, help="5 cm straight-line paths")
    parser.add_argument("--pushes", type=int, default=20, help="push paths (4 phases each)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--backend", default="qp", choices=("qp", "pink"), help="DualArmIK backend")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    arms = DualArm.from_config()
    ik = TimedIK(arms, seed=args.seed, backend=args.backend)
    q0 = arms.configuration(**FACING, finger=0.01)
    targets = bench_targets(arms, ik, q0, args.targets, rng)
    lines, line_paths = bench_lines(arms, ik, q0, args.paths, rng)
    pushes, push_trajectories = bench_pushes(arms, ik, q0, args.pushes, rng)
    checks = bench_checks(arms, line_paths, push_trajectories)
    for name, figures in (("targets", targets), ("lines", lines), ("pushes", pushes), ("checks", checks)):
        print(name, {k: round(v, 3) if isinstance(v, float) else v for k, v in figures.items()})
    print(
        json.dumps(
            {
                "targets": targets,
                "lines": lines,
                "pushes": pushes,
                "checks": checks,
                "seed": args.seed,
                "backend": args.backend,
            }
        )
    )


if __name__ == "__main__":
    main()
