"""How well a homography lays one photograph of a plane onto another: the other photograph's
exposure matched to the first's on the plane they share (:func:`fit_exposure`), and the
difference that is left (:func:`alignment_difference`), which tells a homography that maps the
plane from one that does not (a pairs file with its columns swapped).

Convention
----------
Images ``(rows, cols, channels)`` uint8 (RGB); ``H_ref_from_view`` maps ``view`` pixels to
``reference`` pixels, ``x_ref ~ H @ x_view``; points ``(x, y)`` = (column, row).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.common.camera import pixel_scaling, working_size
from pipeline.vision.warp import Canvas, shrink_to_width, warp_to_canvas, zero_outside

__all__ = ["ExposureMatch", "alignment_difference", "fit_exposure"]


@dataclass(frozen=True)
class ExposureMatch:
    """Per channel, the affine map ``gain * v + offset`` that takes one view's 8-bit values onto
    another's on the floor they share (:func:`fit_exposure`), and the share of the sampled
    floor pixels it fits (the rest: objects, their ghosts, highlights)."""

    gain: tuple[float, ...]
    offset: tuple[float, ...]
    agreement: float
    samples: int
    #: the share of the sampled pixels clipped (0 or 255 in a channel) in one view and not the
    #: other: there the map cannot say what the clipped view would have shown
    clipped: float = 0.0

    @classmethod
    def identity(cls, channels: int, clipped: float = 0.0) -> ExposureMatch:
        return cls((1.0,) * channels, (0.0,) * channels, 1.0, 0, clipped)

    def apply(self, image: np.ndarray) -> np.ndarray:
        """``image`` (uint8, ``(rows, cols[, channels])``) mapped, rounded and clipped to 0-255."""
        v = np.arange(256, dtype=np.float64)
        luts = [np.clip(np.round(g * v + b), 0, 255).astype(np.uint8) for g, b in zip(self.gain, self.offset)]
        if image.ndim == 2:
            return cv2.LUT(image, luts[0])
        return cv2.merge([cv2.LUT(plane, lut) for plane, lut in zip(cv2.split(image), luts)])

    @property
    def ratio(self) -> float:
        """How many times as bright the reference is as the matched view (the mean gain)."""
        return float(np.mean(self.gain))


def fit_exposure(
    view: np.ndarray, reference: np.ndarray, overlap: np.ndarray, *, max_samples: int = 20_000, iterations: int = 5
) -> ExposureMatch:
    """The per-channel affine map that takes ``view`` onto ``reference`` (both uint8, one shape,
    ``view`` already warped into ``reference``'s frame) where they overlap.

    Two photographs of one floor differ by more than its objects: a camera's automatic exposure
    and white balance change between shots, by 10-30 % for a phone, and so does every floor
    pixel of the difference. A floor pixel is the same surface in both views, so its values
    are related by each channel's gain and black level. The map is fitted by least squares on
    up to ``max_samples`` pixels spread over the overlap (away from its edge, where the warp
    blends in the outside, and not clipped at 0 or 255 in either view: the share clipped in one
    view and not the other is kept as ``clipped``), then refitted
    ``iterations`` times on the pixels within 3 robust standard deviations (1.4826 x the
    median absolute residual, at least 2 levels) in every channel: objects, their ghosts and
    highlights are not the same surface and are left out. The start is robust too: each
    channel's gain is the ratio of the two views' interquartile ranges, its offset the one
    that maps the medians. (An exposure is a gain on linear intensity, which on 8-bit values
    is close to a gain as well; the offset takes up a black level and some of a tone curve.
    The mosaic's :func:`~pipeline.vision.mosaic.overlap_gain` has no objects to leave out, and
    takes one mean.)
    """
    channels = 1 if view.ndim == 2 else view.shape[2]
    inner = cv2.erode(overlap.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    idx = np.flatnonzero(inner)
    if len(idx) > max_samples:
        idx = idx[np.linspace(0, len(idx) - 1, max_samples).astype(np.int64)]
    x = view.reshape(-1, channels)[idx].astype(np.float64)
    y = reference.reshape(-1, channels)[idx].astype(np.float64)
    clip_x = np.any((x <= 0) | (x >= 255), axis=1)
    clip_y = np.any((y <= 0) | (y >= 255), axis=1)
    clipped = float((clip_x ^ clip_y).mean()) if len(idx) else 0.0
    keep = ~clip_x & ~clip_y
    x, y = x[keep], y[keep]
    if len(x) < 100:
        return ExposureMatch.identity(channels, clipped)
    q = np.percentile(x, [25, 50, 75], axis=0), np.percentile(y, [25, 50, 75], axis=0)
    gain = np.where(q[0][2] - q[0][0] > 1.0, (q[1][2] - q[1][0]) / np.maximum(q[0][2] - q[0][0], 1.0), 1.0)
    offset = q[1][1] - gain * q[0][1]
    inliers = np.ones(len(x), bool)
    for _ in range(iterations):
        r = y - (gain * x + offset)
        sigma = np.maximum(1.4826 * np.median(np.abs(r[inliers]), axis=0), 2.0)
        within = np.all(np.abs(r) < 3.0 * sigma, axis=1)
        if within.sum() < 100:  # too few to refit on: keep the last map and its pixels
            break
        inliers = within
        xi, yi = x[inliers], y[inliers]
        mx, my = xi.mean(axis=0), yi.mean(axis=0)
        var = ((xi - mx) ** 2).mean(axis=0)
        cov = ((xi - mx) * (yi - my)).mean(axis=0)
        gain = np.where(var > 1e-6, cov / np.maximum(var, 1e-6), 1.0)
        offset = my - gain * mx
    r = y - (gain * x + offset)
    sigma = np.maximum(1.4826 * np.median(np.abs(r[inliers]), axis=0), 2.0)
    agreement = float(np.all(np.abs(r) < 3.0 * sigma, axis=1).mean())
    return ExposureMatch(tuple(float(g) for g in gain), tuple(float(b) for b in offset), agreement, len(x), clipped)


def alignment_difference(reference: np.ndarray, view: np.ndarray, H_ref_from_view: np.ndarray, *, max_width: int = 320) -> float:
    """The median, over the part of ``reference`` that ``view`` warped by ``H_ref_from_view``
    covers, of the largest channel's ``|reference - warped view|`` after the warped view's
    exposure is matched to the reference's (:func:`fit_exposure`), in 8-bit levels: a few
    (noise, resampling, and the objects off the plane, fewer than half the pixels) where the
    homography lays one photograph's plane on the other's, many where it does not. ``inf``
    where the views do not overlap. Both are shrunk to at most ``max_width`` wide first, and
    the exposure is fitted on 5 000 of their pixels: a median needs no more (on the default
    world's three clicked pairs it is the same at 320 wide as at 640), and a 12 MP pair costs
    no more than a small one."""
    sizes = []
    for image in (reference, view):
        h, w = image.shape[:2]
        ws, hs = working_size(w, h, max_width)
        sizes.append((pixel_scaling(ws / w, hs / h), shrink_to_width(image, max_width)))
    (S_ref, reference), (S_view, view) = sizes
    H_ref_from_view = S_ref @ H_ref_from_view @ np.linalg.inv(S_view)
    warped, overlap = warp_to_canvas(view, H_ref_from_view, Canvas(width=reference.shape[1], height=reference.shape[0]))
    if overlap.sum() < 100:
        return float("inf")
    matched = zero_outside(fit_exposure(warped, reference, overlap, max_samples=5_000).apply(warped), overlap)
    diff = cv2.absdiff(matched, reference)
    largest = diff.max(axis=2) if diff.ndim == 3 else diff
    return float(np.median(largest[overlap]))
