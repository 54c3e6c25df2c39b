"""draw_graph(): the DMG on the object as a PNG (nodes by component, directed edges, the path)."""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from dmg_planner.dmg import OnlineDMG
from dmg_planner.search import Path


def draw_graph(dmg: OnlineDMG, out: str | FilePath, path: Path | None = None, title: str = "") -> None:
    """Write a 3-D view of the cloud, the nodes coloured by component, the edges as arrows, the path in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    P = dmg.cloud.points[:: max(1, len(dmg.cloud) // 3000)]
    ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=0.5, c="0.8", alpha=0.4)
    if dmg.nodes:
        X = np.array([n.p for n in dmg.nodes])
        comps = np.array([dmg.comp_of(n.id) for n in dmg.nodes])
        _, colour = np.unique(comps, return_inverse=True)
        ax.scatter(X[:, 0], X[:, 1], X[:, 2], s=8, c=colour, cmap="tab20")
        if dmg.edges:
            E = np.array(list(dmg.edges))
            A, B = X[E[:, 0]], X[E[:, 1]]
            D = B - A
            ax.quiver(
                A[:, 0],
                A[:, 1],
                A[:, 2],
                D[:, 0],
                D[:, 1],
                D[:, 2],
                color="0.35",
                linewidth=0.4,
                arrow_length_ratio=0.25,
            )
        if path is not None and len(path.nodes) > 1:
            Q = X[path.nodes]
            ax.plot(Q[:, 0], Q[:, 1], Q[:, 2], "r-", linewidth=2.0, label=f"path (finger {path.principal})")
            S = np.array(path.secondary)
            ax.plot(S[:, 0], S[:, 1], S[:, 2], "m--", linewidth=1.5, label="secondary finger")
            ax.legend(loc="upper left")
    lo, hi = dmg.cloud.lo, dmg.cloud.hi
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    s = dmg.stats()
    ax.set_title(title or f"DMG: {s['nodes']} nodes, {s['edges']} edges, {s['components']} components")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
