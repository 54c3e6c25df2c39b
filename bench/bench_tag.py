"""Render time, detection + pose time per corner refinement, and tag / grasp errors over random poses.

The YuMi at sim.HOLD_ARMS holds the gelatin box across its 30 mm (tag 36h11:0, 30 mm, on its top
face, 1.3 m from the Kinect colour camera); N random moves of the box in the grip (+-5 mm in H's
x-z, +-5 deg about the grasp line), each rendered with image noise (2 grey levels) and optional blur.

    nice .venv/bin/python bench/bench_tag.py --poses 20 [--blur 1.0]
"""

import argparse
import time

import numpy as np

import yumi_description as yd
from dmg_executor.rgb import color_camera, place_tag, render_rgb, world_T_color
from dmg_executor.sim import HOLD_ARMS
from dmg_executor.tag import Tag, anchor, detect_tags, grasp_from_corners, grasp_from_tag
from dmg_executor.world import grasp_in_object_frame, planar_motion
from dmg_perception.shapes import pose, ycb_shape

ap = argparse.ArgumentParser()
ap.add_argument("--poses", type=int, default=20)
ap.add_argument("--blur", type=float, default=0.0)
ap.add_argument("--noise", type=float, default=2.0)
ap.add_argument("--size", type=float, default=0.03)
ap.add_argument("--seed", type=int, default=0)
args = ap.parse_args()

W, SIZE = 0.030, args.size
H_T_MESH = pose((0.0, 0.0, 0.030), np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))
model, cmodel, _ = yd.load_models()
data = model.createData()
q = yd.configuration(model, right=HOLD_ARMS["right"], left=HOLD_ARMS["left"], finger=W / 2)
world_T_H, world_T_cam = yd.frame_pose(model, data, q, "gripper_r_tcp"), world_T_color(model, data, q)
cam_T_world = np.linalg.inv(world_T_cam)
shapes = yd.link_shapes(model, cmodel, q, skip_links=yd.CAMERA_LINKS)
mesh = ycb_shape("gelatin_box").mesh()
toward = np.linalg.solve(world_T_H @ H_T_MESH, np.r_[world_T_cam[:3, 3], 1.0])[:3]
tag = Tag(0, SIZE, place_tag(mesh, toward, SIZE))
rng = np.random.default_rng(args.seed)


def render(H_T_mesh, camera, seed):
    objs = [(mesh, world_T_H @ H_T_mesh, tag)]
    g = np.random.default_rng(seed)
    return render_rgb(camera, cam_T_world, shapes, objs, rng=g, noise=args.noise, blur=args.blur)


for scale in (1.0, 0.5):
    camera = color_camera(scale=scale)
    render(H_T_MESH, camera, 0)  # warm-up (scene caches)
    t = [time.perf_counter()]
    for k in range(5):
        render(H_T_MESH, camera, k)
        t.append(time.perf_counter())
    print(
        f"render {camera.width}x{camera.height}: {1000 * np.median(np.diff(t)):.0f} ms per frame (median of 5)"
    )

camera = color_camera()
refines = ("subpix", "apriltag", "edges", "photometric")
anchors = {
    r: anchor(
        detect_tags(render(H_T_MESH, camera, 0), camera, size=SIZE, refine=r)[0].camera_T_tag,
        world_T_cam,
        world_T_H,
    )
    for r in refines
}
rows = {r: [] for r in refines}
for k in range(args.poses):
    vx, vz = rng.uniform(-0.005, 0.005, 2)
    H_T_mesh = planar_motion(vx, vz, np.radians(rng.uniform(-5, 5))) @ H_T_MESH
    image = render(H_T_mesh, camera, 100 + k)
    true = cam_T_world @ world_T_H @ H_T_mesh @ tag.mesh_T_tag
    truth = grasp_in_object_frame(H_T_MESH, H_T_mesh, W)
    for r in refines:
        t0 = time.perf_counter()
        dets = detect_tags(image, camera, size=SIZE, refine=r)
        dt = time.perf_counter() - t0
        if not dets:
            rows[r].append([dt] + [np.nan] * 8)
            continue
        T = dets[0].camera_T_tag
        dR = T[:3, :3].T @ true[:3, :3]
        row = [
            dt,
            1000 * np.linalg.norm(T[:3, 3] - true[:3, 3]),
            np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))),
        ]
        for planar in (False, True, "fit"):
            if planar == "fit":  # the grip's freedoms fitted to the corners (TagGrasp's default)
                G = grasp_from_corners(dets[0], camera, world_T_cam, world_T_H, anchors[r], W)[0]
            else:
                G = grasp_from_tag(T, world_T_cam, world_T_H, anchors[r], W, planar)
            row += [
                1000 * max(np.linalg.norm(G.g1 - truth.g1), np.linalg.norm(G.g2 - truth.g2)),
                np.degrees(2 * np.arccos(min(1.0, abs(float(G.q_wxyz @ truth.q_wxyz))))),
            ]
        rows[r].append(row)

print(
    f"{args.poses} poses, tag {1000 * SIZE:.0f} mm at 1.3 m, noise {args.noise} grey levels, blur {args.blur} px"
)
print(
    "refine     detect+pose ms p50   found   tag pos mm p50/max   tag ang deg p50/max   "
    "grasp 6-DoF mm / deg p50 (max)   grasp planar mm / deg p50 (max)   grasp planar fit mm / deg p50 (max)"
)
for r in refines:
    a = np.array(rows[r], float)
    ok = np.isfinite(a[:, 1])
    b = a[ok]
    print(
        f"{r:9s}  {1000 * np.median(a[:, 0]):8.1f}            {ok.sum():2d}/{len(a)}   "
        f"{np.median(b[:, 1]):6.2f} / {b[:, 1].max():6.2f}      {np.median(b[:, 2]):5.2f} / {b[:, 2].max():5.2f}       "
        f"{np.median(b[:, 3]):.2f} ({b[:, 3].max():.2f}) / {np.median(b[:, 4]):.2f} ({b[:, 4].max():.2f})     "
        f"{np.median(b[:, 5]):.2f} ({b[:, 5].max():.2f}) / {np.median(b[:, 6]):.2f} ({b[:, 6].max():.2f})     "
        f"{np.median(b[:, 7]):.2f} ({b[:, 7].max():.2f}) / {np.median(b[:, 8]):.2f} ({b[:, 8].max():.2f})"
    )
