"""Completion time per frame of a recorded bag, as perception_node completes it (issue 14: under 1 s).

    nice .venv/bin/python bench/bench_completion_time.py --bag out/bags/hammer_40 --frames 8 --repeats 3

Each frame's inputs (Pv after self-filter and segmentation, the finger pads, the depth view's free
space: bench_bag_plans.Perception) are made once; then every frame is completed `repeats` times in
turn and its least time is kept, so that another job's bursts on the machine count less. Printed:
the median and the largest of those per-frame times, and the thread count (torch's).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bag_plans import Perception, frames  # noqa: E402  (the same per-frame perception)

from dmg_perception.completion import ShapeCompleter, settings_with  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bag", default="out/bags/hammer_40")
    p.add_argument("--object-class", default="hammer")
    p.add_argument("--frames", type=int, default=8, help="the bag's first N depth frames")
    p.add_argument("--repeats", type=int, default=3, help="completions per frame (the least time is kept)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (perception_node's default)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a completion setting")
    a = p.parse_args()
    if a.frames < 1 or a.repeats < 1:
        p.error("--frames and --repeats must be at least 1")
    torch.set_num_threads(a.threads)
    try:
        completer = ShapeCompleter(settings=settings_with(a.set))
    except ValueError as e:
        p.error(str(e))
    completer.warm_up()
    see = Perception(completer, a.object_class)
    inputs = []
    for image, js, info in list(frames(Path(a.bag)))[: a.frames]:
        got, why = see.inputs(image, js, info)
        if got is None:
            print(f"a frame without Pv skipped: {why}")
            continue
        inputs.append(got)
    if not inputs:
        p.error(f"{a.bag} has no frame with a Pv in its first {a.frames}")
    best = np.full(len(inputs), np.inf)
    with tqdm(total=a.repeats * len(inputs), desc="completions", mininterval=2) as bar:
        for _ in range(a.repeats):
            for i, (Pv, pads, seen) in enumerate(inputs):
                t0 = time.perf_counter()
                completer.complete(Pv, a.object_class, pads=pads, free=seen)
                best[i] = min(best[i], time.perf_counter() - t0)
                bar.update()
    print(
        f"{a.bag}: {len(inputs)} frames, best of {a.repeats} each, {a.threads} torch threads: "
        f"completion {np.median(best):.3f} s median, {best.max():.3f} s at most"
    )


if __name__ == "__main__":
    main()
