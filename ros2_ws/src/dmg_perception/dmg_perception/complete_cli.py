"""dmg-complete: complete a partial object cloud with the learned shape prior of its class."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dmg_perception.cloud_io import read_cloud, write_completed_ply
from dmg_perception.completion import CompletionSettings, ShapeCompleter
from dmg_perception.exceptions import PerceptionError


def draw_png(path: str, Pv: np.ndarray, Pr: np.ndarray) -> None:
    """Visible and reconstructed points in two colours, from three views."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    P = np.concatenate([Pv, Pr])
    c, r = (P.max(0) + P.min(0)) / 2, (P.max(0) - P.min(0)).max() / 2
    fig = plt.figure(figsize=(12, 4))
    for i, (elev, azim) in enumerate(((30, -60), (90, -90), (0, 0))):
        ax = fig.add_subplot(1, 3, i + 1, projection="3d")
        ax.scatter(*Pr.T, s=0.5, c="tab:orange", label=f"reconstructed Pr ({len(Pr)})")
        ax.scatter(*Pv.T, s=0.5, c="tab:blue", label=f"visible Pv ({len(Pv)})")
        ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(c[2] - r, c[2] + r))
        ax.view_init(elev, azim)
        ax.set_box_aspect((1, 1, 1))
    fig.axes[0].legend(loc="upper left", markerscale=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    d = CompletionSettings()
    p = argparse.ArgumentParser(prog="dmg-complete", description=__doc__)
    p.add_argument("--cloud", required=True, help="partial cloud Pv in the object frame: .ply, .pcd or .npy")
    p.add_argument(
        "--class", dest="object_class", required=True, help="shape family: hammer, spoon, box, can"
    )
    p.add_argument("--out", required=True, help="completed cloud Po (PLY: x y z nx ny nz certainty)")
    p.add_argument("--png", help="draw visible and reconstructed points into this image")
    p.add_argument("--beta", type=float, default=d.beta, help="weight of -log p(z) in equation (1)")
    p.add_argument("--iterations", type=int, default=d.iterations, help="Adam steps of equation (1)")
    p.add_argument(
        "--no-pose-search", action="store_true", help="skip equation (2): take Pv's orientation as is"
    )
    p.add_argument("--weights", help="shape prior weights (default: the shipped model)")
    a = p.parse_args(argv)
    try:
        Pv = read_cloud(a.cloud)
        settings = CompletionSettings(beta=a.beta, iterations=a.iterations, pose_search=not a.no_pose_search)
        result = ShapeCompleter(weights=a.weights, settings=settings).complete(Pv, a.object_class)
        write_completed_ply(a.out, result.Po, result.normals, result.f)
        if a.png:
            draw_png(a.png, result.Pv, result.Pr)
    except (PerceptionError, OSError) as e:
        print(f"dmg-complete: error: {e}", file=sys.stderr)
        return 2
    print(
        f"{a.out}: {len(result.Po)} points (visible {result.n_visible}, reconstructed {len(result.Pr)}) "
        f"in {result.seconds:.2f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
