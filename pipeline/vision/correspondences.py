"""Validation of clicked point correspondences (seed 000 §2.3, the ``cpselect`` step).

Convention
----------
Points are ``(N, 2)`` float64 ``(x, y)`` rows, ``x`` = column, ``y`` = row, origin at the centre
of the top-left pixel. A correspondence file ``<a>_<b>.csv`` has the header ``x1,y1,x2,y2``:
``(x1, y1)`` in image ``a`` and ``(x2, y2)`` in image ``b``.

The checks are pure; ``source`` is only used to name the file in the messages.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import InputFileError
from pipeline.vision.geometry import MIN_POINTS, collinearity

PAIR_COLUMNS = ("x1", "y1", "x2", "y2")
TILE_COLUMNS = ("x", "y", "i", "j")
WORLD_COLUMNS = ("x", "y", "X", "Y")


def check_point_set(
    pts: np.ndarray,
    *,
    source: str,
    what: str,
    image_shape: tuple[int, ...] | None = None,
    collinearity_tol: float = 1e-3,
    outside_tolerance_px: float = 0.5,
    min_points: int = MIN_POINTS,
) -> None:
    """Refuse a point set that cannot support a homography fit.

    Raises
    ------
    InputFileError
        Fewer than ``min_points`` points, a repeated point, all points (nearly) collinear, or a
        point outside ``image_shape`` (by more than ``outside_tolerance_px``).
    """
    n = len(pts)
    if n < min_points:
        raise InputFileError(f"{source}: {n} {what} point(s); at least {min_points} are needed for a homography")
    uniq, counts = np.unique(pts, axis=0, return_counts=True)
    if np.any(counts > 1):
        dup = uniq[np.argmax(counts > 1)]
        rows = np.flatnonzero(np.all(pts == dup, axis=1)) + 2
        raise InputFileError(
            f"{source}: {what} point ({dup[0]:g}, {dup[1]:g}) appears more than once (lines {', '.join(map(str, rows))}); "
            "each correspondence must be a distinct point"
        )
    c = collinearity(pts)
    if c < collinearity_tol:
        raise InputFileError(
            f"{source}: all {what} points are (nearly) collinear (spread ratio {c:.2e} < {collinearity_tol:g}); "
            "choose points spread over the plane"
        )
    if image_shape is not None:
        h, w = image_shape[:2]
        tol = outside_tolerance_px
        out = (
            (pts[:, 0] < -0.5 - tol)
            | (pts[:, 0] > w - 0.5 + tol)
            | (pts[:, 1] < -0.5 - tol)
            | (pts[:, 1] > h - 0.5 + tol)
        )
        if np.any(out):
            k = int(np.argmax(out))
            turned = (pts[:, 0] >= -0.5 - tol) & (pts[:, 0] <= h - 0.5 + tol) & (pts[:, 1] >= -0.5 - tol) & (pts[:, 1] <= w - 0.5 + tol)
            hint = (
                f"; every point would fit the photograph turned a quarter turn ({h} x {w}): are each point's x and y "
                "exchanged (a matrix's row and column, as MATLAB indexes an image: x is the column), or were they "
                "clicked in a tool that ignores the photograph's EXIF orientation tag (MATLAB's imread does), while "
                "this pipeline turns it as viewers do? Click it as a viewer shows it"
                if w != h and turned.all()
                else ""
            )
            raise InputFileError(
                f"{source}: {what} point on line {k + 2} ({pts[k, 0]:g}, {pts[k, 1]:g}) lies outside the "
                f"{w} x {h} image; expected 0 <= x < {w}, 0 <= y < {h}{hint}"
            )


def split_pairs(table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 4)`` rows ``x1, y1, x2, y2`` to ``(pts1, pts2)``."""
    return table[:, 0:2].copy(), table[:, 2:4].copy()


def check_pairs(
    table: np.ndarray,
    *,
    source: str,
    shape1=None,
    shape2=None,
    collinearity_tol: float = 1e-3,
    outside_tolerance_px: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Validate a pair table and return ``(pts1, pts2)``; see :func:`check_point_set`."""
    pts1, pts2 = split_pairs(table)
    for pts, what, shape in ((pts1, "image-1", shape1), (pts2, "image-2", shape2)):
        check_point_set(
            pts,
            source=source,
            what=what,
            image_shape=shape,
            collinearity_tol=collinearity_tol,
            outside_tolerance_px=outside_tolerance_px,
        )
    return pts1, pts2
