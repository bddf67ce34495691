"""Floor-E's calibration images (seed 000 §4): the checkerboard seen by the robot's fixed camera.

``check1..8`` show the board held at eight positions and tilts in front of the camera (the
floor behind it); ``check_convention`` is a frontal view with the corner numbers drawn on it.
``check_ext`` shows the board lying flat on the floor of the ``floor6`` scene, objects included,
where it defines the world frame of §4.2: it is rendered over floor6 with the floor views
(:func:`pipeline.render.floore.build_floore`); its pose is in this module's truth.
"""

from __future__ import annotations

import numpy as np

from pipeline.common.camera import PinholeCamera, project_points
from pipeline.common.draw import draw_labelled_points
from pipeline.render.board import SEED_BOARD, BoardSpec, board_plane, held_pose_in_camera, pose_to_world
from pipeline.render.floore import RenderedScene, floor_scene
from pipeline.render.raycast import SensorModel, expose, render_backdrop, render_over
from pipeline.render.world import REFERENCE, FloorWorld


def render_held_views(
    *, seed: int, camera: PinholeCamera, tile_size_m: float, sensor: SensorModel, spec: BoardSpec = SEED_BOARD,
    world: FloorWorld = REFERENCE,
) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
    """``check1..8``: the board held at the world's poses in front of the camera, the floor
    behind it; the images and each board's true pose (camera from board, metres)."""
    images, poses, _ = _held_views(seed, camera, tile_size_m, sensor, spec, world)
    return images, poses


def _held_views(seed, camera, tile_size_m, sensor, spec, world):
    """:func:`render_held_views`, and the light (before the sensor) of ``check1``, which
    ``check_convention`` shows again with another exposure's noise."""
    # one camera sees the same floor behind every board: render it once, then each board over it
    floor = render_backdrop(
        floor_scene(tile_size_m, seed, world), camera, sensor.supersample,
        edge_supersample=sensor.edge_supersample, edge_threshold=sensor.edge_threshold,
    )  # fmt: skip
    images, poses, first = {}, {}, None
    for k, pose in enumerate(world.held_poses, start=1):
        Rcb, tcb = held_pose_in_camera(spec, pose)
        Rwb, owb = pose_to_world(Rcb, tcb, camera.R, camera.t)
        radiance, _ = render_over(floor, (board_plane(spec, Rwb, owb),), edge_supersample=sensor.board_edge_supersample)
        images[f"check{k}"] = expose(radiance, sensor, np.random.default_rng([seed, 3000 + k]))
        poses[f"check{k}"] = {"R_cam_from_board": Rcb.tolist(), "t_cam_from_board_m": tcb.tolist()}
        first = radiance if first is None else first
    return images, poses, first


def build_checks(
    *, seed: int, camera: PinholeCamera, tile_size_m: float, sensor: SensorModel, spec: BoardSpec = SEED_BOARD,
    world: FloorWorld = REFERENCE,
) -> RenderedScene:
    """``check1..8`` and ``check_convention`` seen by ``camera`` (floor6's), and the truth: the
    board, the camera and every board's pose, check_ext's included."""
    out = RenderedScene()
    held, poses, radiance1 = _held_views(seed, camera, tile_size_m, sensor, spec, world)
    out.images.update(held)

    origin, Rwb = world.ext_origin(), world.ext_rotation()
    R_cb = camera.R @ Rwb
    t_cb = camera.R @ origin + camera.t
    poses["check_ext"] = {"R_cam_from_board": R_cb.tolist(), "t_cam_from_board_m": t_cb.tolist()}

    # check1's scene and camera again: the same light, another exposure
    Rcb, tcb = held_pose_in_camera(spec, world.held_poses[0])
    Rwb1, owb1 = pose_to_world(Rcb, tcb, camera.R, camera.t)
    img = expose(radiance1, sensor, np.random.default_rng([seed, 3200]))
    corners = project_points(camera, spec.object_points() @ Rwb1.T + owb1)
    out.images["check_convention"] = draw_labelled_points(
        img, corners, [str(k + 1) for k in range(len(corners))], color=(255, 60, 60)
    )

    out.truth = {
        "board": {
            "squares_x": spec.squares_x,
            "squares_y": spec.squares_y,
            "square_mm": spec.square_m * 1000,
            "inner_corners": list(spec.inner),
            "marker": "red dot on the margin beside corner 1",
        },
        "camera": camera.to_dict(),
        "poses": poses,
        "ext_board_origin_floor_m": origin.tolist(),
        "ext_board_R_floor_from_board": Rwb.tolist(),
        "ext_board_axes": f"board X, Y = floor +x, +y turned by {world.ext_yaw_deg} deg about z; board Z up",
    }
    return out
