"""draw_graph(): the DMG on the object as a PNG, the way a user would look at it.

Two views: a 3-D one of the whole object, and a side view along the grasp line zoomed on the graph.
The completed object in two colours (seen points, f >= f_certain, and reconstructed ones), the nodes
coloured by component, the edges as arrows, the chosen path highlighted (principal finger solid,
the other dashed), the initial and desired grasps as the gripper's two finger pads, and the plan's
push points with their push directions as arrows.
"""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from dmg_planner.dmg import OnlineDMG
from dmg_planner.grasp import Grasp
from dmg_planner.search import Path


def _pads(G: Grasp, width: float, depth: float) -> list[np.ndarray]:
    """The two finger pads of grasp G as closed outlines (5, 3): in the pad plane (normal: the grasp
    line), `width` across the fingers (x of the gripper) and `depth` along its approach (z)."""
    R = G.R
    x, z = R[:, 0], R[:, 2]
    out = []
    for g in (G.g1, G.g2):
        corners = [g + a * width / 2 * x + b * depth * z for a, b in ((-1, 0), (1, 0), (1, -1), (-1, -1))]
        out.append(np.array([*corners, corners[0]]))
    return out


def draw_graph(
    dmg: OnlineDMG,
    out: str | FilePath,
    path: Path | None = None,
    title: str = "",
    motions=None,
    grasps: tuple[Grasp, Grasp] | None = None,
) -> None:
    """Write the picture (module docstring) to `out`.

    Args:
        dmg: the graph and its cloud.
        path: the path found (highlighted), or None.
        motions: the plan's motions (their push points and directions drawn), or None.
        grasps: (Gi, Gd) drawn as finger pads, or None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cloud = dmg.cloud
    step = max(1, len(cloud) // 4000)
    P, f = cloud.points[::step], cloud.f[::step]
    seen = f >= dmg.params.f_certain
    X = np.array([n.p for n in dmg.nodes]) if dmg.nodes else np.zeros((0, 3))
    fig = plt.figure(figsize=(13, 6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    # the side view looks along the initial grasp line (y of the gripper): its x-z plane
    R = grasps[0].R if grasps is not None else np.eye(3)

    def side(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        A = np.atleast_2d(A) @ R
        return A[:, 0], A[:, 2]

    for mask, colour, label in ((seen, "0.55", "seen (f >= f_certain)"), (~seen, "#9ecae1", "reconstructed")):
        if mask.any():
            ax3.scatter(*P[mask].T, s=0.5, c=colour, alpha=0.35)
            ax2.scatter(*side(P[mask]), s=0.6, c=colour, alpha=0.45, label=label)
    if len(X):
        comps = np.array([dmg.comp_of(n.id) for n in dmg.nodes])
        _, colour = np.unique(comps, return_inverse=True)
        ax3.scatter(*X.T, s=8, c=colour, cmap="tab20")
        ax2.scatter(*side(X), s=10, c=colour, cmap="tab20", zorder=3)
        if dmg.edges:
            E = np.array(list(dmg.edges))
            A, D = X[E[:, 0]], X[E[:, 1]] - X[E[:, 0]]
            ax3.quiver(*A.T, *D.T, color="0.35", linewidth=0.4, arrow_length_ratio=0.25)
            (ax_, az_), (dx, dz) = side(A), side(A + D)
            ax2.quiver(
                ax_, az_, dx - ax_, dz - az_, angles="xy", scale_units="xy", scale=1, color="0.4", width=0.002
            )
        if path is not None and len(path.nodes) > 1:
            Q, S = X[path.nodes], np.array(path.secondary)
            ax3.plot(*Q.T, "r-", linewidth=2.0)
            ax3.plot(*S.T, "m--", linewidth=1.5)
            ax2.plot(
                *side(Q), "r-", linewidth=2.2, label=f"path (principal finger {path.principal})", zorder=4
            )
            ax2.plot(*side(S), "m--", linewidth=1.6, label="the other finger", zorder=4)
    if grasps is not None:
        g = dmg.gripper
        for G, colour, label in (
            (grasps[0], "tab:green", "initial grasp"),
            (grasps[1], "tab:orange", "desired grasp"),
        ):
            for k, pad in enumerate(_pads(G, g.finger_width, g.finger_length)):
                ax3.plot(*pad.T, color=colour, linewidth=1.5)
                ax2.plot(*side(pad), color=colour, linewidth=1.8, label=label if k == 0 else None, zorder=5)
    pushes = [
        m for m in motions or [] if getattr(m, "push_point", None) is not None and m.type == "translation"
    ]
    if pushes:
        C = np.array([m.push_point for m in pushes])
        D = np.array([m.push_direction for m in pushes]) * 0.02
        ax3.quiver(*C.T, *D.T, color="k", linewidth=1.5, arrow_length_ratio=0.3)
        (cx, cz), (ex, ez) = side(C), side(C + D)
        ax2.quiver(cx, cz, ex - cx, ez - cz, angles="xy", scale_units="xy", scale=1, color="k", width=0.005,
                   label="push points, push directions (2 cm)", zorder=6)  # fmt: skip
    lo, hi = cloud.lo, cloud.hi
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax3.set_xlim(c[0] - r, c[0] + r)
    ax3.set_ylim(c[1] - r, c[1] + r)
    ax3.set_zlim(c[2] - r, c[2] + r)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    focus = [X]  # the graph, the grasps' pads and the push points in view
    if grasps is not None:
        focus += [
            pad for G in grasps for pad in _pads(G, dmg.gripper.finger_width, dmg.gripper.finger_length)
        ]
    if pushes:
        focus.append(np.array([m.push_point for m in pushes]))
    F = np.concatenate([a for a in focus if len(a)]) if any(len(a) for a in focus) else P
    fx, fz = side(F)
    m = 0.01 + 0.05 * max(np.ptp(fx), np.ptp(fz))
    ax2.set_xlim(fx.min() - m, fx.max() + m)
    ax2.set_ylim(fz.min() - m, fz.max() + m)
    ax2.set_aspect("equal")
    ax2.set_xlabel("x of the initial grasp [m]")
    ax2.set_ylabel("z of the initial grasp (approach) [m]")
    ax2.set_title("along the grasp line, zoomed on the graph")
    ax2.legend(loc="best", fontsize=7, markerscale=6)
    s = dmg.stats()
    fig.suptitle(title or f"DMG: {s['nodes']} nodes, {s['edges']} edges, {s['components']} components")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
