"""Coloured shapes on a printed worksheet and the pixel -> sheet homography (seed 001).

The seed's ``getColor`` segments a colour by its chromaticity after undoing the sRGB curve: a
pixel is "red" when ``R / (R + G + B) > thr`` in linear RGB; here after the light's colour is
taken out by the paper's white (:func:`paper_white`). Connected regions are labelled,
their centroids taken, and each is classified as a circle or a rectangle by how much of its
smallest enclosing rectangle it fills: pi/4 = 0.785 for a disc, and for the ellipse a disc
becomes in any view (area ratios survive an affine map), nearly 1 for a rectangle turned or
not (0.92-0.98 on the rendered sheet, down to a third of its size); a rectangle seen obliquely
and turned is a parallelogram and fills less (0.87 turned 45 degrees and foreshortened to 0.8). Circularity ``4 pi A / P^2`` rests on a
perimeter, which a small region's pixels measure poorly: a rectangle read 0.82-0.88 and a disc
0.98-1.02, too close to part them at every size.

The nine blue reference circles are matched to the reference list by geometry, not by label
numbers: both sets are split into three rows along the sheet's ``y`` direction and ordered along
``x`` within each row, using the photograph's orientation (where the sheet's ``+x`` and ``+y``
point in the image) from config.

Convention
----------
Pixels ``(u, v)`` = (column, row) from the centre of the top-left pixel; sheet coordinates
``(x, y)`` in centimetres from the ruler's origin; ``x_sheet ~ H_sheet_from_px @ x_px``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skimage.measure import label, regionprops

from pipeline.common.colour import srgb_to_linear
from pipeline.common.projective import apply_homography
from pipeline.errors import DegenerateGeometryError
from pipeline.vision.geometry import HomographyEstimate, estimate_homography

CHANNEL = {"red": 0, "green": 1, "blue": 2}


def chromaticity(image: np.ndarray, white: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel linear-RGB chromaticity ``c / (R + G + B)``, ``(rows, cols, 3)``; with
    ``white`` (linear RGB, :func:`paper_white`), of the colour with each channel divided by
    the white's first, so that the white itself has chromaticity 1/3 in each channel."""
    lin = srgb_to_linear(np.asarray(image, dtype=np.float64) / 255.0)
    if white is not None:
        lin = lin / np.asarray(white, dtype=np.float64)
    total = lin.sum(axis=2, keepdims=True)
    return np.divide(lin, total, out=np.full_like(lin, 1.0 / 3.0), where=total > 1e-9)


def color_mask(image: np.ndarray, color: str, threshold: float, white: np.ndarray | None = None) -> np.ndarray:
    """The seed's ``getColor(im, clr, thr)``: pixels whose ``color`` chromaticity exceeds
    ``threshold`` (relative to ``white`` where given, :func:`chromaticity`)."""
    if color not in CHANNEL:
        raise ValueError(f"color: expected one of {sorted(CHANNEL)}, got {color!r}")
    return chromaticity(image, white)[..., CHANNEL[color]] > threshold


def paper_white(image: np.ndarray, bright_share: float = 0.25) -> np.ndarray:
    """The colour of the sheet's paper in linear RGB, scaled to a mean of 1: the median of each
    channel over the brightest ``bright_share`` of the pixels (by linear luminance).

    The seed's thresholds assume white paper looks white. Under a warm lamp or a webcam's
    white balance it does not: the paper's red chromaticity rises toward the red threshold,
    and a red shape's falls toward the paper's. The paper is the brightest large surface of a
    worksheet photograph and the shapes are saturated, so darker; dividing each channel by the
    paper's (a von Kries adaptation, as a camera's own white balance does) makes the paper
    neutral and gives the thresholds their meaning under any light. On a neutral paper the
    white is ``(1, 1, 1)`` and nothing changes."""
    lin = srgb_to_linear(np.asarray(image, dtype=np.float64) / 255.0).reshape(-1, 3)
    luminance = lin @ np.array([0.2126, 0.7152, 0.0722])
    bright = lin[luminance >= np.quantile(luminance, 1.0 - bright_share)]
    white = np.median(bright, axis=0)
    if not np.all(white > 1e-6):
        return np.ones(3)
    return white / white.mean()


@dataclass(frozen=True)
class Shape:
    """A detected shape: its colour, kind, pixel centroid ``(u, v)``, area, circularity and the
    share of its smallest enclosing rectangle it fills (which decides its kind)."""

    color: str
    kind: str
    uv: tuple[float, float]
    area_px: int
    circularity: float
    fill: float = 1.0


def ellipse_overlap(region: np.ndarray) -> float:
    """How well a region (a boolean image, its holes filled first: glare, threshold specks) is
    an ellipse: the intersection over union of it and the ellipse of its second moments (a
    disc or any ellipse, sampled: 0.97-1.0, with a ragged edge 0.93; a triangle 0.66; two
    circles touching into one region 0.79)."""
    import cv2
    from scipy import ndimage

    filled = ndimage.binary_fill_holes(region)
    props = regionprops(filled.astype(np.uint8))[0]
    pad = int(np.ceil(props.axis_major_length)) + 2
    canvas = np.zeros((filled.shape[0] + 2 * pad, filled.shape[1] + 2 * pad), np.uint8)
    cy, cx = props.centroid
    q = 16  # cv2.ellipse's 4 fractional bits
    # skimage's orientation is the angle between the row axis and the major axis
    angle = 90.0 - np.degrees(props.orientation)
    cv2.ellipse(canvas, (int(round((cx + pad) * q)), int(round((cy + pad) * q))),
                (int(round(props.axis_major_length / 2 * q)), int(round(props.axis_minor_length / 2 * q))),
                angle, 0, 360, 1, -1, lineType=cv2.LINE_8, shift=4)  # fmt: skip
    mine = np.zeros_like(canvas, dtype=bool)
    mine[pad : pad + filled.shape[0], pad : pad + filled.shape[1]] = filled
    ellipse = canvas.astype(bool)
    return float((mine & ellipse).sum() / max(1, (mine | ellipse).sum()))


def find_shapes(
    mask: np.ndarray, color: str, *, min_area_px: int, rectangle_fill_min: float, circle_ellipse_min: float = 0.85
) -> list[Shape]:
    """Connected regions of ``mask`` larger than ``min_area_px``: a rectangle where the region
    fills at least ``rectangle_fill_min`` of its smallest enclosing rectangle (OpenCV's
    ``minAreaRect`` of its pixels, each pixel a unit square); else a circle where it overlaps the
    ellipse of its moments by at least ``circle_ellipse_min`` (:func:`ellipse_overlap`: a circle
    in any view is an ellipse); else ``other`` (a triangle, two circles touching), which no
    target is taken for.

    Regions touching the image border are skipped (their shape and centroid are cut off).
    """
    import cv2

    lab = label(mask, connectivity=2)
    h, w = mask.shape
    shapes = []
    for reg in regionprops(lab):
        if reg.area < min_area_px:
            continue
        r0, c0, r1, c1 = reg.bbox
        if r0 == 0 or c0 == 0 or r1 == h or c1 == w:
            continue
        perim = reg.perimeter_crofton
        circ = float(4 * np.pi * reg.area / perim**2) if perim > 0 else 0.0
        _, (rw, rh), _ = cv2.minAreaRect(reg.coords[:, ::-1].astype(np.float32))
        fill = float(reg.area / ((rw + 1.0) * (rh + 1.0)))  # the pixel centres' rectangle, grown by half a pixel each side
        if fill >= rectangle_fill_min:
            kind = "rectangle"
        else:
            kind = "circle" if ellipse_overlap(reg.image) >= circle_ellipse_min else "other"
        cy, cx = reg.centroid
        shapes.append(Shape(color=color, kind=kind, uv=(float(cx), float(cy)), area_px=int(reg.area), circularity=circ, fill=fill))
    return shapes


def _rows(points: np.ndarray, along: np.ndarray, across: np.ndarray, n_rows: int) -> list[np.ndarray]:
    """Indices of ``points`` in ``n_rows`` rows (sorted along ``across``), each sorted along ``along``."""
    order = np.argsort(points @ across, kind="stable")
    size = len(points) // n_rows
    rows = []
    for r in range(n_rows):
        idx = order[r * size : (r + 1) * size]
        rows.append(idx[np.argsort(points[idx] @ along, kind="stable")])
    return rows


def order_reference_circles(
    circles_px: np.ndarray,
    reference_cm: np.ndarray,
    *,
    x_dir_px: tuple[float, float],
    y_dir_px: tuple[float, float],
    n_rows: int = 3,
) -> np.ndarray:
    """Put detected circle centres in the order of ``reference_cm``.

    Parameters
    ----------
    circles_px : (9, 2) array
        Detected centres, any order.
    reference_cm : (9, 2) array
        Ruler positions on the sheet, in the reference list's order.
    x_dir_px, y_dir_px : (2,) tuples
        Rough image directions of the sheet's ``+x`` and ``+y`` axes (the photograph's
        orientation; the seed's webcam sees ``+x`` to the right and ``+y`` up, ``(1, 0)`` and
        ``(0, -1)``).

    Returns
    -------
    (9, 2) array
        ``circles_px`` re-ordered so that row ``k`` corresponds to ``reference_cm[k]``.
    """
    if len(circles_px) != len(reference_cm):
        raise ValueError(f"{len(circles_px)} circles detected but {len(reference_cm)} references given")
    if len(circles_px) % n_rows:
        raise ValueError(f"{len(circles_px)} references cannot form {n_rows} equal rows")
    ref_rows = _rows(reference_cm, np.array([1.0, 0.0]), np.array([0.0, 1.0]), n_rows)
    img_rows = _rows(circles_px, np.asarray(x_dir_px, float), np.asarray(y_dir_px, float), n_rows)
    ordered = np.empty_like(circles_px)
    for r_idx, i_idx in zip(ref_rows, img_rows):
        ordered[r_idx] = circles_px[i_idx]
    return ordered


def fit_sheet_homography(
    circles_px: np.ndarray, reference_cm: np.ndarray, *, max_residual_cm: float
) -> HomographyEstimate:
    """``H_sheet_from_px`` from the ordered reference circles (normalised DLT).

    Raises
    ------
    DegenerateGeometryError
        When the fit fails or a residual exceeds ``max_residual_cm`` (the circles were ordered
        wrongly or one of them is not a reference circle).
    """
    est = estimate_homography(circles_px, reference_cm)
    if not est:
        raise DegenerateGeometryError(f"reference circles: {est.reason}")
    worst = float(np.max(est.residuals_px))
    if worst > max_residual_cm:
        k = int(np.argmax(est.residuals_px))
        raise DegenerateGeometryError(
            f"reference circle {k + 1} at {reference_cm[k].tolist()} cm is {worst:.2f} cm off the fitted homography "
            f"(limit worksheet.max_reference_residual_cm = {max_residual_cm:g}); check the orientation "
            "(worksheet.x_dir_px, worksheet.y_dir_px) and the reference list"
        )
    return est


def sheet_positions(H_sheet_from_px: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sheet coordinates (cm) of pixel positions ``(N, 2)``."""
    return apply_homography(H_sheet_from_px, uv)


@dataclass(frozen=True)
class TargetMatch:
    """The detected shape chosen for a target, or why none was."""

    shape: Shape | None
    sheet_cm: np.ndarray | None
    reason: str

    def __bool__(self) -> bool:
        return self.shape is not None


def select_target(
    shapes: list[Shape], sheet_cm: np.ndarray, *, color: str, kind: str, ruler_cm, max_offset_cm: float
) -> TargetMatch:
    """The shape of ``color`` and ``kind`` nearest to ``ruler_cm`` (within ``max_offset_cm``)."""
    idx = [k for k, s in enumerate(shapes) if s.color == color and s.kind == kind]
    if not idx:
        return TargetMatch(None, None, f"no {color} {kind} detected")
    d = np.linalg.norm(sheet_cm[idx] - np.asarray(ruler_cm, float), axis=1)
    best = int(np.argmin(d))
    if d[best] > max_offset_cm:
        return TargetMatch(
            None,
            None,
            f"nearest {color} {kind} is {d[best]:.2f} cm from {tuple(ruler_cm)}, beyond {max_offset_cm:g} cm",
        )
    k = idx[best]
    return TargetMatch(shapes[k], sheet_cm[k], "ok")


def detect_shapes(
    image: np.ndarray, thresholds: dict[str, float], *, min_area_px: int, rectangle_fill_min: float,
    circle_ellipse_min: float = 0.85, white: np.ndarray | None = None,
) -> list[Shape]:
    """Every red, green and blue shape of the photograph (the seed's ``getColor`` per colour,
    relative to the paper's ``white`` where given, then :func:`find_shapes`), in the order red,
    green, blue."""
    shapes = []
    for color in CHANNEL:
        mask = color_mask(image, color, thresholds[color], white)
        shapes += find_shapes(
            mask, color, min_area_px=min_area_px, rectangle_fill_min=rectangle_fill_min, circle_ellipse_min=circle_ellipse_min
        )
    return shapes


def fit_reference_circles(
    shapes: list[Shape], refs_cm: np.ndarray, *, x_dir_px, y_dir_px, max_residual_cm: float, source: str, hint: str = ""
) -> tuple[np.ndarray, HomographyEstimate]:
    """The blue reference circles in the order of ``refs_cm`` and ``H_sheet_from_px`` fitted to
    them. Raises naming ``source`` when the count is not that of ``refs_cm`` (``hint``: the
    settings to tune)."""
    from pipeline.errors import InputFileError

    blue = np.array([s.uv for s in shapes if s.color == "blue" and s.kind == "circle"]).reshape(-1, 2)
    if len(blue) != len(refs_cm):
        cut = (
            "; is part of the sheet outside the photograph? A shape cut by its edge is not counted"
            if len(blue) < len(refs_cm)
            else ""
        )
        raise InputFileError(
            f"{source}: found {len(blue)} blue circles; expected exactly {len(refs_cm)} reference circles{cut}{hint}"
        )
    ordered = order_reference_circles(blue, refs_cm, x_dir_px=x_dir_px, y_dir_px=y_dir_px)
    try:
        return ordered, fit_sheet_homography(ordered, refs_cm, max_residual_cm=max_residual_cm)
    except DegenerateGeometryError as err:
        fits = _fitting_orientations(blue, refs_cm, max_residual_cm)
        if not fits:
            raise
        named = " or ".join(f"worksheet.x_dir_px: {list(x)}, worksheet.y_dir_px: {list(y)}" for x, y in fits)
        raise DegenerateGeometryError(
            f"{source}: {err}. The circles do fit with {named} (the photograph turned or mirrored from the "
            "orientation given): set that, if it is how the photograph was taken"
        ) from None


#: the orientations a photograph of the sheet is tried in when the one given does not fit: the
#: sheet's +x and +y along the image's axes, turned by quarter turns and mirrored
_AXES = ((1, 0), (0, 1), (-1, 0), (0, -1))
ORIENTATIONS = [(x, y) for x in _AXES for y in _AXES if x[0] * y[0] + x[1] * y[1] == 0]


def _fitting_orientations(blue: np.ndarray, refs_cm: np.ndarray, max_residual_cm: float) -> list:
    """The :data:`ORIENTATIONS` in which the circles order and fit within ``max_residual_cm``."""
    fits = []
    for x, y in ORIENTATIONS:
        try:
            fit_sheet_homography(order_reference_circles(blue, refs_cm, x_dir_px=x, y_dir_px=y), refs_cm, max_residual_cm=max_residual_cm)
        except (DegenerateGeometryError, ValueError):
            continue
        fits.append((x, y))
    return fits
