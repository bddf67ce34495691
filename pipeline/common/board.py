"""The checkerboard's geometry, shared by the renderer and the calibration (seed 000 §4).

Convention: the board frame has ``X`` along the first inner-corner row, ``Y`` along the
columns, ``Z = 0`` on the board; inner corners are numbered row-major along ``X``, corner 1
(index 0) at the origin.
"""

from __future__ import annotations

import numpy as np

__all__ = ["board_points"]


def board_points(inner: tuple[int, int], square: float) -> np.ndarray:
    """Inner corners ``(nx * ny, 3)`` in the board frame, row-major along ``X``."""
    nx, ny = inner
    j, i = np.mgrid[0:ny, 0:nx]
    return np.column_stack([i.ravel() * square, j.ravel() * square, np.zeros(nx * ny)]).astype(np.float64)

