"""The printed checkerboard of seed 000 §4 (5 x 7 squares of 30 mm) and its poses.

Board frame: origin at inner corner 1, ``X`` along the board's ``squares_x`` direction, ``Y``
along ``squares_y``, ``Z = X x Y``; inner corner ``(i, j)`` (``0 <= i < squares_x - 1``,
``0 <= j < squares_y - 1``) is board point ``(i s, j s, 0)`` and has number ``j (nx) + i + 1``
(OpenCV's row-major order). A red dot on the white margin beside corner 1 fixes that order on a
board whose pattern alone is symmetric under a half turn (odd square counts on both sides).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.common.board import board_points
from pipeline.common.colour import srgb_to_linear
from pipeline.render.raycast import TexturedPlane


@dataclass(frozen=True)
class BoardSpec:
    squares_x: int = 5
    squares_y: int = 7
    square_m: float = 0.030
    margin_m: float = 0.025
    marker_radius_m: float = 0.007

    @property
    def inner(self) -> tuple[int, int]:
        return self.squares_x - 1, self.squares_y - 1

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame, ``(nx * ny, 3)`` metres, in corner-number order."""
        return board_points(self.inner, self.square_m)

    def extent(self) -> tuple[float, float, float, float]:
        s, m = self.square_m, self.margin_m
        nx, ny = self.inner
        return (-s - m, nx * s + m, -s - m, ny * s + m)

    def marker_center(self) -> tuple[float, float]:
        c = -self.square_m - self.margin_m / 2
        return (c, c)


def board_texture(spec: BoardSpec):
    black = srgb_to_linear((0.06, 0.06, 0.06))
    white = srgb_to_linear((0.92, 0.92, 0.90))
    red = srgb_to_linear((0.85, 0.10, 0.08))
    s = spec.square_m
    nx, ny = spec.inner
    mx, my = spec.marker_center()

    def albedo(u, v):
        inside = (u >= -s) & (u < nx * s) & (v >= -s) & (v < ny * s)
        dark = inside & ((np.floor(u / s) + np.floor(v / s)) % 2 == 0)
        out = np.where(dark[..., None], black, white)
        dot = (u - mx) ** 2 + (v - my) ** 2 <= spec.marker_radius_m**2
        out[dot] = red
        return out

    return albedo


#: The seed's board (5 x 7 squares of 30 mm), in every calibration view.
SEED_BOARD = BoardSpec()


def board_plane(spec: BoardSpec, R_world_from_board: np.ndarray, origin_world) -> TexturedPlane:
    R = np.asarray(R_world_from_board, dtype=np.float64)
    return TexturedPlane(
        name="board",
        origin=tuple(np.asarray(origin_world, dtype=np.float64)),
        u_axis=tuple(R[:, 0]),
        v_axis=tuple(R[:, 1]),
        texture=board_texture(spec),
        extent=spec.extent(),
    )


def rotation_xyz(rx_deg: float, ry_deg: float, rz_deg: float) -> np.ndarray:
    """``Rz @ Ry @ Rx`` from angles in degrees."""
    ax, ay, az = np.radians([rx_deg, ry_deg, rz_deg])
    Rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    Ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    Rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


#: Board poses for check1..8 in the camera frame: distance of the board centre along the
#: optical axis (m), tilts about the camera's x and y axes and roll about its z axis (deg), and
#: the centre's sideways and vertical offsets (m). Tilts of 30-40 degrees and boards spread
#: towards the image corners constrain the focal length, principal point and distortion.
HELD_POSES = (
    (0.28, 0.0, 0.0, 0.0, 0.00, 0.00),
    (0.32, 40.0, 0.0, 5.0, -0.07, 0.05),
    (0.32, -40.0, 0.0, -5.0, 0.07, -0.05),
    (0.34, 0.0, 42.0, 10.0, 0.08, 0.05),
    (0.34, 0.0, -42.0, -10.0, -0.08, -0.05),
    (0.30, 28.0, 28.0, 30.0, -0.08, 0.06),
    (0.36, -28.0, 30.0, -25.0, 0.09, -0.06),
    (0.31, 25.0, -30.0, 80.0, 0.07, 0.06),
)


def held_pose_in_camera(spec: BoardSpec, pose) -> tuple[np.ndarray, np.ndarray]:
    """``(R_cam_from_board, t_cam_from_board)`` of a board held in front of the camera."""
    d, rx, ry, rz, ox, oy = pose
    R = rotation_xyz(rx, ry, rz)
    nx, ny = spec.inner
    centre_board = np.array([(nx - 1) * spec.square_m / 2, (ny - 1) * spec.square_m / 2, 0.0])
    centre_cam = np.array([ox, oy, d])
    return R, centre_cam - R @ centre_board


def pose_to_world(R_cam_from_board, t_cam_from_board, R_cam_from_world, t_cam_from_world):
    """Board pose in the world: ``(R_world_from_board, origin_world)``."""
    R_wc = R_cam_from_world.T
    return R_wc @ R_cam_from_board, R_wc @ (t_cam_from_board - t_cam_from_world)
