"""Rendering over a backdrop beside rendering the whole scene, on the default world's views
that add a board to a scene another view already shows: the eight held boards over the bare
floor (render_checks) and check_ext's board lying among floor6's objects (render_floore).

Run from the repository root:  python benchmarks/render_reuse.py   (about 1 minute)

For each view: the share of pixels cast again, the time of :func:`render_over` and of
:func:`render_radiance` on the whole scene, run one after the other, and the largest difference
of their radiance (linear units; 0 or a few units in the last place: the lens is inverted in
other batches). The backdrop's own render is counted once per camera, as the stages pay it.
Both sides refine edges on the floor's grid (``SensorModel.edge_supersample``); the stages
refine the board's pixels on its finer grid (``board_edge_supersample``), which this script
does not time.
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.render import raycast  # noqa: E402
from pipeline.render.board import (  # noqa: E402
    SEED_BOARD,
    board_plane,
    held_pose_in_camera,
    pose_to_world,
)
from pipeline.render.floore import cluttered_scene, floor_scene  # noqa: E402
from pipeline.render.world import make_world  # noqa: E402
from pipeline.stages.render_scene import RenderConfig  # noqa: E402


def main() -> None:
    cfg = RenderConfig()
    world = make_world("reference", 0, cfg.image_width, cfg.image_height, cfg.focal_px, cfg.distortion)
    cam = world.camera("floor6", cfg.image_width, cfg.image_height, cfg.focal_px, cfg.distortion)
    sensor = raycast.SensorModel(supersample=cfg.supersample)
    kw = dict(edge_supersample=sensor.edge_supersample, edge_threshold=sensor.edge_threshold)
    raycast._ideal_samples(cam, sensor.supersample)  # the lens, inverted once for every view below

    cases = []
    for k, pose in enumerate(world.held_poses, start=1):
        R, t = held_pose_in_camera(SEED_BOARD, pose)
        cases.append((f"check{k}", "floor", board_plane(SEED_BOARD, *pose_to_world(R, t, cam.R, cam.t))))
    cases.append(("check_ext", "floor6", board_plane(SEED_BOARD, world.ext_rotation(), world.ext_origin())))
    bases = {"floor": floor_scene(0.31, 0, world), "floor6": cluttered_scene(0.31, 0, world)}

    print(f"# render_over beside render_radiance, {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
          f"{cfg.image_width} x {cfg.image_height}, {cfg.supersample}x{cfg.supersample} samples")  # fmt: skip
    backdrops, backdrop_s = {}, {}
    for name, scene in bases.items():
        t0 = time.perf_counter()
        backdrops[name] = raycast.render_backdrop(scene, cam, sensor.supersample, **kw)
        backdrop_s[name] = time.perf_counter() - t0
    print()
    print("| view | backdrop | pixels cast again | render_over (s) | whole scene (s) | ratio | max radiance difference |")
    print("|---|---|---:|---:|---:|---:|---:|")
    total_over, total_whole = backdrop_s["floor"], 0.0  # floor6's backdrop is floor6.jpg's own render
    for name, base, board in cases:
        bd = backdrops[base]
        share = raycast.changed_pixels(bd.scene, cam, (board,), sensor.supersample).mean()
        t0 = time.perf_counter()
        rad, lab = raycast.render_over(bd, (board,))
        t_over = time.perf_counter() - t0
        whole = raycast.Scene(bd.scene.primitives + (board,), bd.scene.light, bd.scene.ambient)
        t0 = time.perf_counter()
        rad_all, lab_all = raycast.render_radiance(whole, cam, sensor.supersample, **kw)
        t_whole = time.perf_counter() - t0
        assert np.array_equal(lab, lab_all), name
        total_over += t_over
        total_whole += t_whole
        print(f"| {name} | {base} | {share:.0%} | {t_over:.2f} | {t_whole:.2f} | {t_over / t_whole:.2f} | "
              f"{np.abs(rad - rad_all).max():.1e} |")  # fmt: skip
    print(f"| all nine, with the bare floor's backdrop | | | {total_over:.2f} | {total_whole:.2f} | {total_over / total_whole:.2f} | |")
    print()
    print(f"Backdrops: the bare floor {backdrop_s['floor']:.2f} s (rendered only for the held views), floor6 "
          f"{backdrop_s['floor6']:.2f} s (render_floore renders it anyway, for floor6.jpg).")  # fmt: skip


if __name__ == "__main__":
    main()
