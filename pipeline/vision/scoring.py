"""Scores of the stages' results against a rendered scene's truth, and measures shared by
several stages (pure functions on arrays and the truth's plain dictionaries)."""

from __future__ import annotations

import numpy as np

from pipeline.common.projective import apply_homography, rms


def grid_points(width: int, height: int, step: int) -> np.ndarray:
    """Pixel centres on a regular grid of ``step`` pixels over a ``width`` x ``height`` image."""
    xs = np.arange(0, width, step, dtype=np.float64)
    ys = np.arange(0, height, step, dtype=np.float64)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def homography_transfer_rms(H_est: np.ndarray, H_true: np.ndarray, pts: np.ndarray) -> float:
    """RMS distance between ``pts`` mapped by ``H_est`` and by ``H_true`` (pixels of the target)."""
    return rms(np.linalg.norm(apply_homography(H_est, pts) - apply_homography(H_true, pts), axis=1))


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio (dB) of two uint8 images over ``mask`` (all pixels if None).

    The squared differences are summed exactly in integers (a 12-megapixel pair in floating
    point would take over half a gigabyte)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != np.uint8 or b.dtype != np.uint8:
        raise TypeError(f"expected two 8-bit images, got {a.dtype} and {b.dtype}")
    diff = np.abs(a.astype(np.int16) - b).astype(np.uint16)
    diff2 = diff * diff  # at most 255 ** 2: fits
    channels = diff2.shape[2] if diff2.ndim == 3 else 1
    if diff2.ndim == 3:
        diff2 = diff2.sum(axis=2, dtype=np.uint32)
    if mask is not None:
        if not np.any(mask):
            return float("nan")
        diff2 = diff2[mask]
    mse = int(diff2.sum(dtype=np.uint64)) / (diff2.size * channels)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def tile_squareness(corners: dict[tuple[int, int], np.ndarray]) -> tuple[float, int]:
    """Mean relative deviation from a square of the tiles whose four corners are all given.

    For each tile ``(i, j)`` with corners ``(i, j), (i+1, j), (i+1, j+1), (i, j+1)`` in
    ``corners`` (rectified positions), the deviation is the larger of the relative spread of
    its four sides about their mean and the relative difference of its two diagonals. A perfect
    square scores 0. Returns the mean over tiles and the number of tiles scored.
    """
    errors = []
    for (i, j), p00 in corners.items():
        keys = [(i + 1, j), (i + 1, j + 1), (i, j + 1)]
        if not all(k in corners for k in keys):
            continue
        p10, p11, p01 = (corners[k] for k in keys)
        sides = np.array(
            [np.linalg.norm(p10 - p00), np.linalg.norm(p11 - p10), np.linalg.norm(p11 - p01), np.linalg.norm(p01 - p00)]
        )
        d1, d2 = np.linalg.norm(p11 - p00), np.linalg.norm(p10 - p01)
        side_err = np.max(np.abs(sides - sides.mean())) / sides.mean()
        diag_err = abs(d1 - d2) / ((d1 + d2) / 2)
        errors.append(max(side_err, diag_err))
    return (float(np.mean(errors)) if errors else float("nan")), len(errors)


def score_plane_homography(estimates: dict[str, np.ndarray], H_true: np.ndarray, shape_src, shape_dst, step: int) -> dict:
    """Transfer errors of each named estimate of a plane homography against the true one.

    Scored over a ``step``-pixel grid of the source image, restricted to the points the true
    ``H`` maps inside the destination image. Returns ``<name>_transfer_rms_px`` per estimate
    and the number of grid points, ``h_transfer_grid_points``.
    """
    grid = grid_points(shape_src[1], shape_src[0], step)
    target = apply_homography(H_true, grid)
    h, w = shape_dst[:2]
    inside = (target[:, 0] >= 0) & (target[:, 0] <= w - 1) & (target[:, 1] >= 0) & (target[:, 1] <= h - 1)
    grid = grid[inside]
    out = {f"{name}_transfer_rms_px": homography_transfer_rms(H, H_true, grid) for name, H in estimates.items()}
    out["h_transfer_grid_points"] = int(len(grid))
    return out


def score_targets(rows: list[dict], truth: dict | None) -> dict:
    """Per target of the worksheet: its status, sheet position, distance from its ruler
    position and, with the truth, from the true shape centre (cm); its angles where reached."""
    truth_pos = {s["name"]: np.asarray(s["center_cm"]) for s in truth["shapes"]} if truth else {}
    out = {}
    for r in rows:
        entry = {k: r[k] for k in ("status", "reason") if k in r}
        if "sheet_cm" in r:
            entry["sheet_cm"] = r["sheet_cm"]
            entry["ruler_offset_cm"] = float(np.linalg.norm(np.subtract(r["sheet_cm"], r["ruler_cm"])))
            if r["target"] in truth_pos:
                entry["world_error_cm"] = float(np.linalg.norm(np.subtract(r["sheet_cm"], truth_pos[r["target"]])))
        if r["status"] == "ok":
            entry.update(q_deg=r["q_deg"], fk_error_cm=r["fk_error_cm"])
        out[r["target"]] = entry
    return out
