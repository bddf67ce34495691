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

from pipeline.camera import PinholeCamera, project_points
from pipeline.errors import DegenerateGeometryError
from pipeline.geometry import HomographyEstimate, estimate_homography
from pipeline.warp import Canvas, canvas_for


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


def visible_tile_corners(cameras: list[PinholeCamera], tile_size_m: float, margin_px: float, span: int = 12):
    """Tile corner indices ``(M, 2)`` and their pixels in every camera, for corners that all
    ``cameras`` see at least ``margin_px`` inside the image border."""
    ii, jj = np.meshgrid(np.arange(-span, span + 1), np.arange(-span, span + 1), indexing="ij")
    ij = np.column_stack([ii.ravel(), jj.ravel()])
    world = np.column_stack([ij * tile_size_m, np.zeros(len(ij))])
    keep = np.ones(len(ij), dtype=bool)
    pix = []
    for cam in cameras:
        xy = project_points(cam, world)
        ok = np.all(np.isfinite(xy), axis=1)
        ok &= (xy[:, 0] >= margin_px) & (xy[:, 0] <= cam.width - 1 - margin_px)
        ok &= (xy[:, 1] >= margin_px) & (xy[:, 1] <= cam.height - 1 - margin_px)
        keep &= ok
        pix.append(xy)
    return ij[keep], [p[keep] for p in pix]
