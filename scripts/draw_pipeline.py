"""Draw docs/pipeline.png: the dmg pipeline from Kinect depth to executed in-hand pushes."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

BOXES = [
    ("Kinect depth\ncamera_info\njoint_states", "#dddddd"),
    ("dmg_perception\nself-filter, segment,\nshape prior (VAE)", "#9ecae1"),
    ("dmg_planner\nonline DMG,\nDijkstra, motions M", "#a1d99b"),
    ("dmg_executor\ndual-arm pushes,\nPinocchio IK, AprilTag", "#fdae6b"),
    ("reached grasp\nerr_p, err_o %", "#dddddd"),
]
EDGES = ["depth, joints", "Po = Pv + Pr\n(PointCloud2, f)", "PlanInHand\nservice", "ExecutePlan\naction"]


def main() -> None:
    fig, ax = plt.subplots(figsize=(13, 2.6))
    w, h, gap = 2.1, 1.3, 1.2
    for i, (text, colour) in enumerate(BOXES):
        x = i * (w + gap)
        ax.add_patch(FancyBboxPatch((x, 0), w, h, boxstyle="round,pad=0.05", fc=colour, ec="black"))
        ax.text(x + w / 2, h / 2, text, ha="center", va="center", fontsize=9)
        if i < len(EDGES):
            ax.annotate(
                "", xy=(x + w + gap, h / 2), xytext=(x + w, h / 2), arrowprops=dict(arrowstyle="->", lw=1.5)
            )
            ax.text(x + w + gap / 2, h / 2 + 0.15, EDGES[i], ha="center", va="bottom", fontsize=7)
    ax.annotate(
        "",
        xy=(2 * (w + gap) + w / 2, -0.1),
        xytext=(3 * (w + gap) + w / 2, -0.1),
        arrowprops=dict(arrowstyle="->", lw=1, ls="--", connectionstyle="arc3,rad=-0.3"),
    )
    ax.text(2.5 * (w + gap) + w / 2, -0.8, "re-plan from the measured grasp", ha="center", fontsize=7)
    ax.set_xlim(-0.2, len(BOXES) * (w + gap) - gap + 0.2)
    ax.set_ylim(-1.0, h + 0.3)
    ax.axis("off")
    out = Path(__file__).resolve().parents[1] / "docs" / "pipeline.png"
    fig.savefig(out, dpi=110, bbox_inches="tight")
    print(out)


if __name__ == "__main__":
    main()
