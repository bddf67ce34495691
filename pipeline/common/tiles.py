"""The floor's tile lattice seen by cameras, shared by the renderer's simulated clicks and the
overhead stage's scoring (seed 000 §2.3.1). Tile corner ``(i, j)`` lies at
``(i * tile_size_m, j * tile_size_m, 0)`` in the floor frame."""

from __future__ import annotations

import numpy as np

from pipeline.common.camera import PinholeCamera, project_points

__all__ = ["visible_tile_corners"]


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

