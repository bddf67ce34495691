"""Loading of the clicked-point tables shared by several stages (read, then validate)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import io
from pipeline.vision.correspondences import (
    PAIR_COLUMNS,
    TILE_COLUMNS,
    check_pairs,
    check_point_set,
)


def load_pairs(path: Path, shape1, shape2, cfg) -> tuple[np.ndarray, np.ndarray]:
    """``x1,y1,x2,y2`` rows of ``path``, validated against the two images' shapes
    (``cfg``: the correspondences section)."""
    return check_pairs(
        io.read_csv_table(path, PAIR_COLUMNS),
        source=str(path),
        shape1=shape1,
        shape2=shape2,
        collinearity_tol=cfg.collinearity_tol,
        outside_tolerance_px=cfg.outside_tolerance_px,
    )


def load_image_to_plane(path: Path, columns: tuple[str, ...], shape, cfg, plane: str):
    """Rows of image ``x, y`` and plane coordinates (the last two ``columns``), both validated."""
    table = io.read_csv_table(path, columns)
    check_point_set(
        table[:, :2],
        source=str(path),
        what="image",
        image_shape=shape,
        collinearity_tol=cfg.collinearity_tol,
        outside_tolerance_px=cfg.outside_tolerance_px,
    )
    check_point_set(table[:, 2:], source=str(path), what=plane, collinearity_tol=cfg.collinearity_tol)
    return table[:, :2].copy(), table[:, 2:].copy()


def load_tile_corners(path: Path, shape, cfg) -> tuple[np.ndarray, np.ndarray]:
    """``x,y,i,j`` rows of clicked tile corners: pixels ``(N, 2)`` and integer indices ``(N, 2)``."""
    xy, ij = load_image_to_plane(path, TILE_COLUMNS, shape, cfg, "tile-index")
    off = np.abs(ij - np.round(ij)) > 1e-9
    if np.any(off):
        bad = int(np.argmax(np.any(off, axis=1)))
        raise ValueError(f"{path}: line {bad + 2}: tile-corner indices i, j must be integers, got {ij[bad].tolist()}")
    return xy, np.round(ij).astype(int)
