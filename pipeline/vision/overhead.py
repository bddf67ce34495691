"""The overhead (top-down) view of a tiled floor (seed 000 §2.3.1).

The floor's tiles are squares of known size, so clicked tile corners with their tile indices
``(i, j)`` give world points ``(i s, j s)`` on the floor and with them the homography
``H_world_from_img``. A top view is that homography followed by a metric raster: ``px_per_m``
pixels per metre, world ``X`` to the right and world ``Y`` up the image (a map seen from above,
not mirrored).

Convention
----------
Image points ``(x, y)`` = (column, row); world points ``(X, Y)`` in metres on the floor plane;
``x_top ~ H_top_from_img @ x_img``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.common.camera import PinholeCamera
from pipeline.common.projective import apply_homography, rms
from pipeline.common.tiles import visible_tile_corners
from pipeline.errors import DegenerateGeometryError
from pipeline.vision.geometry import HomographyEstimate, estimate_homography
from pipeline.vision.scoring import tile_squareness
from pipeline.vision.warp import Canvas, canvas_for


@dataclass(frozen=True)
class TopView:
    """A metric top-view raster of the floor."""

    H_world_from_img: np.ndarray
    A_top_from_world: np.ndarray
    canvas: Canvas
    fit: HomographyEstimate

    @property
    def H_top_from_img(self) -> np.ndarray:
        return self.A_top_from_world @ self.H_world_from_img


def top_from_world(x_min: float, y_max: float, px_per_m: float) -> np.ndarray:
    """Similarity from floor metres to top-view pixels: ``X`` right, ``Y`` up the image, with
    world ``(x_min, y_max)`` at pixel ``(0, 0)``."""
    return np.array([[px_per_m, 0.0, -px_per_m * x_min], [0.0, -px_per_m, px_per_m * y_max], [0.0, 0.0, 1.0]])


def fit_top_view(
    img_pts: np.ndarray,
    tile_ij: np.ndarray,
    *,
    tile_size_m: float,
    px_per_m: float,
    margin_m: float,
    max_pixels: int,
    refine: bool = True,
) -> TopView:
    """Fit ``H_world_from_img`` to clicked tile corners and frame their floor area.

    Parameters
    ----------
    img_pts : (N, 2) array
        Clicked tile corners in the image.
    tile_ij : (N, 2) array
        Their integer tile-corner indices; corner ``(i, j)`` is world ``(i s, j s)``.
    tile_size_m, px_per_m, margin_m : float
        Tile side ``s``, top-view resolution, floor margin around the clicked corners.
    max_pixels : int
        Canvas size guard.

    Raises
    ------
    DegenerateGeometryError
        When the corners do not determine a homography.
    CanvasTooLargeError
        When the framed area at ``px_per_m`` exceeds ``max_pixels``.
    """
    world = np.asarray(tile_ij, dtype=np.float64) * tile_size_m
    fit = estimate_homography(img_pts, world, refine=refine)
    if not fit:
        raise DegenerateGeometryError(fit.reason)
    lo = world.min(axis=0) - margin_m
    hi = world.max(axis=0) + margin_m
    A = top_from_world(lo[0], hi[1], px_per_m)
    corners_top = np.array([[0.0, 0.0], [(hi[0] - lo[0]) * px_per_m, (hi[1] - lo[1]) * px_per_m]])
    canvas = canvas_for(corners_top, max_pixels=max_pixels)
    return TopView(H_world_from_img=fit.H, A_top_from_world=A, canvas=canvas, fit=fit)


def score_top_view(view, xy: np.ndarray, ij: np.ndarray, tile_size_m: float, px_per_m: float, truth: dict | None, view_name: str) -> dict:
    """Tile squareness of a top view, over the true tile corners visible in ``view_name``
    where the scene's truth exists, else over the clicked corners ``xy`` (indices ``ij``); and,
    with truth, the RMS distance (m) of the rectified true corners from their ideal places."""
    if truth is not None:
        cam = PinholeCamera.from_dict(truth["views"][view_name])
        t_ij, (t_xy,) = visible_tile_corners([cam], tile_size_m, 0.0, 15)
        source = "truth"
    else:
        t_ij, t_xy, source = ij, xy, "clicked"
    rect = apply_homography(view.H_top_from_img, t_xy)
    sq, n_tiles = tile_squareness({(int(i), int(j)): p for (i, j), p in zip(t_ij, rect)})
    out = {"tile_squareness_error": sq, "tile_squareness_tiles": n_tiles, "tile_squareness_source": source}
    if truth is not None:
        ideal = apply_homography(view.A_top_from_world, t_ij * tile_size_m)
        out["top_view_corner_error_m"] = rms(np.linalg.norm(rect - ideal, axis=1)) / px_per_m
    return out
