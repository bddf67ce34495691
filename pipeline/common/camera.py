"""Pinhole cameras: intrinsics, poses, projection and plane-induced homographies.

Convention
----------
OpenCV's: a world point ``X`` goes to camera coordinates ``X_c = R @ X + t`` (``R``, ``t`` are
``T_cam_from_world``), the camera looks along ``+z_c`` with ``x_c`` right and ``y_c`` down, and
pixels are ``x ~ K @ X_c`` with ``(x, y)`` = (column, row), origin at the centre of the top-left
pixel. Distances are in metres. See Hartley & Zisserman §6.1 and Corke, *Robotics, Vision and
Control*, ch. 13.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.common.projective import normalize_homography


#: pixel sizes in the config (limits, windows, tolerances) are stated for an image this wide
#: (the seed's Floor-E camera) and scaled with the width of a larger one: a corner found to
#: 0.3 px in a 640-px view is found to about 1.8 px in the same view taken at 3840 px
REFERENCE_WIDTH_PX = 640


def px_scale(width: float) -> float:
    """The factor applied to the config's pixel sizes for an image ``width`` pixels wide (1 for
    images up to :data:`REFERENCE_WIDTH_PX`; the sizes never shrink)."""
    return max(1.0, width / REFERENCE_WIDTH_PX)


def working_size(width: int, height: int, max_width: int, min_width: int = 1) -> tuple[int, int]:
    """``(w, h)`` of a ``width x height`` image shrunk to at most ``max_width`` wide, or enlarged
    to at least ``min_width`` wide, its aspect kept (its own size when it is within both)."""
    if width > max_width:
        return max_width, max(1, int(round(height * max_width / width)))
    if width < min_width:
        return min_width, max(1, int(round(height * min_width / width)))
    return width, height


def pixel_scaling(sx: float, sy: float) -> np.ndarray:
    """The homography from an image's pixels to those of a copy resized by ``(sx, sy)``, pixel
    centres at integers: ``x' = sx (x + 0.5) - 0.5``, ``y' = sy (y + 0.5) - 0.5``."""
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def intrinsics(fx: float, fy: float, cx: float, cy: float, skew: float = 0.0) -> np.ndarray:
    """The 3 x 3 camera matrix ``K``."""
    return np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Pose ``(R, t)`` (camera from world) of a camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that should appear upward in the image.
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    return R, -R @ eye


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera with lens distortion in OpenCV's model.

    Attributes
    ----------
    K : (3, 3) array
    R : (3, 3) array
        Rotation camera-from-world.
    t : (3,) array
        Translation camera-from-world, metres.
    width, height : int
        Image size in pixels.
    dist : (5,) array
        ``(k1, k2, p1, p2, k3)``; zeros for an ideal lens.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    dist: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, dtype=np.float64))
        object.__setattr__(self, "R", np.asarray(self.R, dtype=np.float64))
        object.__setattr__(self, "t", np.asarray(self.t, dtype=np.float64).reshape(3))
        dist = np.zeros(5) if self.dist is None else np.asarray(self.dist, dtype=np.float64).reshape(5)
        object.__setattr__(self, "dist", dist)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    def projection_matrix(self) -> np.ndarray:
        """``M = K [R | t]`` (3 x 4)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def to_dict(self) -> dict:
        return {
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "width": self.width,
            "height": self.height,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "PinholeCamera":
        return cls(K=d["K"], R=d["R"], t=d["t"], width=int(d["width"]), height=int(d["height"]), dist=d["dist"])


def _radial(r2: np.ndarray, k1: float, k2: float, k3: float) -> np.ndarray:
    """The radial factor ``1 + k1 r^2 + k2 r^4 + k3 r^6``; the last term, a power of each point
    and the slowest, only where ``k3`` is not zero. Adding zero leaves the sum as it is wherever
    ``r^6`` is finite (``|x|`` below about 1e51 in normalised units: any point of an image)."""
    radial = 1 + k1 * r2 + k2 * r2**2
    return radial + k3 * r2**3 if k3 else radial


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's radial-tangential model to normalised image points ``(N, 2)``."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = _radial(r2, k1, k2, k3)
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([xd, yd])


def undistort_normalized(xy_d: np.ndarray, dist: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Invert :func:`distort_normalized` by fixed-point iteration (as OpenCV's
    ``undistortPoints`` does): ``x <- (x_d - tangential(x)) / radial(x)``, at most
    ``iterations`` times; it stops early once no point moves by more than 1e-15 (normalised
    units), so the result equals the full iteration's to about that (a few points differ by
    one unit in the last place on Floor-E's lens; the rendered images are the same bytes)."""
    k1, k2, p1, p2, k3 = dist
    xd, yd = xy_d[:, 0], xy_d[:, 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = _radial(r2, k1, k2, k3)
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x_new = (xd - dx) / radial
        y_new = (yd - dy) / radial
        # fmax ignores NaN (points behind the camera): they do not keep the others iterating
        moved = max(np.fmax.reduce(np.abs(x_new - x), initial=0.0), np.fmax.reduce(np.abs(y_new - y), initial=0.0))
        x, y = x_new, y_new
        if moved <= 1e-15:
            break
    return np.column_stack([x, y])


def _in_normalized(camera: "PinholeCamera", xy: np.ndarray, lens) -> np.ndarray:
    """Pixels ``xy`` (N, 2) taken to normalised image points, through ``lens(points, dist)``
    and back to pixels (``xy`` itself for a camera without distortion)."""
    if not np.any(camera.dist):
        return np.asarray(xy, dtype=np.float64)
    K = camera.K
    n = np.column_stack([xy, np.ones(len(xy))]) @ np.linalg.inv(K).T
    m = lens(n[:, :2], camera.dist)
    return np.column_stack([m, np.ones(len(m))]) @ K.T[:, :2]


def undistort_pixels(camera: "PinholeCamera", xy: np.ndarray) -> np.ndarray:
    """Ideal (undistorted) pixel positions of observed pixels ``xy`` (N, 2)."""
    return _in_normalized(camera, xy, undistort_normalized)


def distort_pixels(camera: "PinholeCamera", xy: np.ndarray) -> np.ndarray:
    """Observed pixel positions of ideal (undistorted) ones ``xy`` (N, 2): the inverse of
    :func:`undistort_pixels` where the lens model is invertible."""
    return _in_normalized(camera, xy, distort_normalized)


#: an observed pixel, undistorted and distorted again, lands this close to itself (px) where
#: the lens model inverts; where it folds back within the image, the inversion does not converge
LENS_ROUND_TRIP_TOL_PX = 1e-6


def lens_round_trip_px(camera: "PinholeCamera", xy: np.ndarray | None = None) -> float:
    """The largest distance (px) between observed pixels ``xy`` (by default the image's border
    every 4 px and a 16 x 12 grid inside) and their undistorted positions distorted again: at
    most :data:`LENS_ROUND_TRIP_TOL_PX` where the lens model can be inverted over them, far more
    where it folds back (a strong barrel at a wide field of view), and NaN where it diverges."""
    if xy is None:
        w, h = camera.width, camera.height
        xs, ys = np.arange(0, w, 4.0), np.arange(0, h, 4.0)
        gx, gy = np.meshgrid(np.linspace(0, w - 1, 16), np.linspace(0, h - 1, 12))
        xy = np.vstack([
            np.column_stack([xs, np.zeros_like(xs)]), np.column_stack([xs, np.full_like(xs, h - 1)]),
            np.column_stack([np.zeros_like(ys), ys]), np.column_stack([np.full_like(ys, w - 1), ys]),
            np.column_stack([gx.ravel(), gy.ravel()]),
        ])  # fmt: skip
    return round_trip_px(camera, xy, undistort_pixels(camera, xy))


def round_trip_px(camera: "PinholeCamera", observed: np.ndarray, ideal: np.ndarray) -> float:
    """The largest distance (px) between ``observed`` pixels and their undistorted positions
    ``ideal`` distorted again; NaN where any is NaN (the inversion diverged)."""
    with np.errstate(all="ignore"):
        err = np.linalg.norm(distort_pixels(camera, ideal) - observed, axis=1)
    return float(np.nan if np.isnan(err).any() else err.max(initial=0.0))


def project_points(camera: PinholeCamera, X) -> np.ndarray:
    """Project world points ``(N, 3)`` to pixels ``(N, 2)``; points behind the camera give NaN."""
    X = np.asarray(X, dtype=np.float64).reshape(-1, 3)
    Xc = X @ camera.R.T + camera.t
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = Xc[:, :2] / Xc[:, 2:3]
    xy[Xc[:, 2] <= 0] = np.nan
    if np.any(camera.dist):
        xy = distort_normalized(xy, camera.dist)
    K = camera.K
    return np.column_stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]])


def homography_image_from_plane(camera: PinholeCamera) -> np.ndarray:
    """``H`` with ``x_img ~ H @ (X, Y, 1)`` for points ``(X, Y, 0)`` of the world plane ``z = 0``.

    Notes
    -----
    ``x ~ K [r1 r2 r3 t] (X, Y, 0, 1)^T = K [r1 r2 t] (X, Y, 1)^T`` (H&Z §8.1.1). Exact only for
    an undistorted camera.
    """
    return normalize_homography(camera.K @ np.column_stack([camera.R[:, 0], camera.R[:, 1], camera.t]))


def homography_between_views(cam_a: PinholeCamera, cam_b: PinholeCamera) -> np.ndarray:
    """``H_b_from_a`` induced by the world plane ``z = 0``: ``x_b ~ H @ x_a``."""
    return normalize_homography(homography_image_from_plane(cam_b) @ np.linalg.inv(homography_image_from_plane(cam_a)))


def pixel_rays(camera: PinholeCamera, xy: np.ndarray) -> np.ndarray:
    """World-frame unit directions of the rays through pixels ``xy`` (N, 2) (ideal lens).

    For a distorted camera the caller passes undistorted pixel positions.
    """
    Kinv = np.linalg.inv(camera.K)
    d_cam = np.column_stack([xy, np.ones(len(xy))]) @ Kinv.T
    d_world = d_cam @ camera.R  # R^T d for each row
    return d_world / np.linalg.norm(d_world, axis=1, keepdims=True)
