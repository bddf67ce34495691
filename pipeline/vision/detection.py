"""Objects that stick out of the floor, found by differencing homography-warped views
(seed 000 §3).

Points on the floor map exactly from one view to the other by the floor's homography; points
above it do not (seed §2.1.1). So the difference of a view and the other view warped into it is
small on the floor and large where an object stands, both where the object is seen and where
the other view's image of it lands (its "ghost"). Both touch the object's footprint, so the
lowest image point of a blob (nearest the camera, for a camera looking down and forward) is
near a point where the object meets the floor: a better ground position than the blob's
centroid, which the seed itself notes is not where the object stands.

Near its base, though, both views see the object itself, so the difference vanishes there and
the blob stops a few rows short of the base (more for a uniformly coloured object), and one
object's lit and shaded sides can come out as two blobs while two objects that touch in the
image share one. :func:`colour_parts` splits each blob by the hues of the view's object-coloured
pixels in it and grows each hue into its object's region; :func:`merge_parts` joins the parts
of one hue that touch; :func:`object_entries` makes one entry per object, its contact the lowest
point of its region. (:func:`colour_contacts` is the earlier per-blob growing, kept for
comparison.)

Convention
----------
Images ``(rows, cols, 3)`` uint8 RGB; ``H`` maps ``img1`` pixels to ``img2`` pixels,
``x2 ~ H @ x1``; points ``(x, y)`` = (column, row).
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from skimage.measure import label, regionprops
from skimage.morphology import disk, remove_small_objects

from pipeline.common.camera import REFERENCE_WIDTH_PX, pixel_scaling, px_scale, working_size
from pipeline.common.projective import apply_homography, rms
from pipeline.errors import DegenerateGeometryError, InputFileError
from pipeline.vision.alignment import ExposureMatch, SharpnessMatch, fit_exposure, fit_sharpness, refuse_blur
from pipeline.vision.warp import Canvas, resize_to, shrink_to_width, warp_to_canvas, zero_outside


def warp_into(image: np.ndarray, H: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
    """``image`` warped by ``H`` onto the frame of an image of ``shape``, with its valid mask."""
    return warp_to_canvas(image, H, Canvas(width=shape[1], height=shape[0]))


def detect_non_planar_objects(img1: np.ndarray, img2: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The seed's ``detectNonPlanarObjects(img1, img2, H)``: ``|H(img1) - img2|`` where the
    warped ``img1`` overlaps ``img2``, zero elsewhere, in ``img2``'s frame.

    Returns
    -------
    diff : (rows, cols, 3) uint8
    overlap : (rows, cols) bool

    Raises
    ------
    DegenerateGeometryError
        When the warped image does not overlap ``img2`` at all.
    """
    if img1.ndim != img2.ndim or img1.shape[2:] != img2.shape[2:]:
        raise ValueError(f"img1 and img2 must have the same channels, got shapes {img1.shape} and {img2.shape}")
    warped, overlap = warp_into(img1, H, img2.shape)
    if not overlap.any():
        raise DegenerateGeometryError("the two views do not overlap under H (zero overlapping pixels)")
    return zero_outside(cv2.absdiff(warped, img2), overlap), overlap


def tolerant_difference(img: np.ndarray, warped: np.ndarray, overlap: np.ndarray, radius: int) -> np.ndarray:
    """Per-pixel difference that forgives a misalignment of up to ``radius`` pixels:
    ``min over |dx|, |dy| <= radius of max over channels |img(x) - warped(x + d)|``.

    A homography fitted to a dozen clicks is off by a pixel or two; on a tiled floor that leaves
    bright lines along every grout edge in the plain difference. Objects displace by tens of
    pixels, so a tolerance of one or two pixels removes the lines and keeps the objects. Both
    images are uint8 of one shape (``ValueError`` otherwise).
    """
    if img.dtype != np.uint8 or warped.dtype != np.uint8 or img.shape != warped.shape:
        raise ValueError(f"expected two uint8 images of one shape, got {img.dtype} {img.shape} and {warped.dtype} {warped.shape}")
    h, w = img.shape[:2]
    padded = cv2.copyMakeBorder(warped, radius, radius, radius, radius, cv2.BORDER_REPLICATE)
    # one plane per channel, so that each step is OpenCV's saturating uint8 arithmetic (exact
    # for |a - b|) on contiguous rows
    planes = cv2.split(img) if img.ndim == 3 else [img]
    padded_planes = cv2.split(padded) if img.ndim == 3 else [padded]
    best = np.full((h, w), 255, np.uint8)
    d, dc = np.empty((h, w), np.uint8), np.empty((h, w), np.uint8)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            rows, cols = slice(radius + dy, radius + dy + h), slice(radius + dx, radius + dx + w)
            cv2.absdiff(planes[0], padded_planes[0][rows, cols], dst=d)
            for a, b in zip(planes[1:], padded_planes[1:]):
                cv2.max(d, cv2.absdiff(a, b[rows, cols], dst=dc), dst=d)
            cv2.min(best, d, dst=best)
    return zero_outside(best, overlap)


def clean_difference(
    diff: np.ndarray,
    overlap: np.ndarray,
    *,
    threshold: float,
    median_ksize: int,
    open_radius: int,
    close_radius: int,
    min_area_px: int,
    border_px: int,
) -> np.ndarray:
    """Difference image -> binary object mask (seed §3.2).

    Grey level (``rgb2gray``'s weights), median filter against noise, threshold, morphological
    opening (removes the thin residue of grout lines and resampling), closing (joins an
    object's pieces), hole filling, and removal of regions under ``min_area_px``. Pixels within
    ``border_px`` of the edge of the overlap are cleared: interpolation there mixes in the
    black outside.
    """
    gray = cv2.cvtColor(diff, cv2.COLOR_RGB2GRAY) if diff.ndim == 3 else diff
    if median_ksize > 1:
        gray = cv2.medianBlur(gray, median_ksize)
    binary = gray > threshold
    if border_px > 0:
        inner = cv2.erode(overlap.astype(np.uint8), np.ones((2 * border_px + 1,) * 2, np.uint8)).astype(bool)
        binary &= inner
    if open_radius > 0:
        binary = cv2.morphologyEx(binary.astype(np.uint8), cv2.MORPH_OPEN, disk(open_radius).astype(np.uint8)).astype(
            bool
        )
    if close_radius > 0:
        binary = cv2.morphologyEx(binary.astype(np.uint8), cv2.MORPH_CLOSE, disk(close_radius).astype(np.uint8)).astype(
            bool
        )
    binary = ndimage.binary_fill_holes(binary)
    return remove_small_objects(binary, max_size=min_area_px - 1) if min_area_px > 1 else binary


@dataclass(frozen=True)
class Blob:
    """One labelled region of the binary image."""

    label: int
    area_px: int
    centroid: tuple[float, float]
    contact: tuple[float, float]
    bbox: tuple[int, int, int, int]  # min_row, min_col, max_row, max_col (exclusive)


def contact_point(coords: np.ndarray, band_px: int) -> tuple[float, float]:
    """Lowest point of a region: mean column of its pixels within ``band_px`` rows of its
    bottom row, at that bottom row. ``coords`` are ``(row, col)`` pixels."""
    bottom = coords[:, 0].max()
    near = coords[coords[:, 0] >= bottom - band_px]
    return float(near[:, 1].mean()), float(bottom)


def channel_max(image: np.ndarray) -> np.ndarray:
    """The largest channel of each pixel of a ``(rows, cols, channels)`` image (``image.max(
    axis=2)``, which NumPy computes some 20 times slower than a pairwise maximum of planes)."""
    out = image[..., 0].copy()
    for c in range(1, image.shape[2]):
        np.maximum(out, image[..., c], out=out)
    return out


def label_pixels(labels: np.ndarray, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(rows, cols)`` of the pixels of labels ``1 .. count`` in ``labels``, each in row-major
    order (as ``np.nonzero(labels == k)``), from one pass over the image and then each label's
    bounding box only: on a 12 MP photograph a whole-image comparison per object costs more
    than the objects."""
    slices = ndimage.find_objects(np.asarray(labels), max_label=count)
    out = []
    for k, sl in enumerate(slices, start=1):
        if sl is None:
            out.append((np.zeros(0, np.intp), np.zeros(0, np.intp)))
            continue
        r, c = np.nonzero(labels[sl] == k)
        out.append((r + sl[0].start, c + sl[1].start))
    return out


def find_blobs(binary: np.ndarray, *, contact_band_px: int) -> tuple[np.ndarray, list[Blob]]:
    """Label the binary image (8-connectivity; MATLAB's ``bwlabel``) and measure each region."""
    lab = label(binary, connectivity=2)
    blobs = []
    for reg in regionprops(lab):
        cy, cx = reg.centroid
        blobs.append(
            Blob(
                label=int(reg.label),
                area_px=int(reg.area),
                centroid=(float(cx), float(cy)),
                contact=contact_point(reg.coords, contact_band_px),
                bbox=tuple(int(v) for v in reg.bbox),
            )
        )
    return lab, blobs


def chroma(image: np.ndarray) -> np.ndarray:
    """CIELAB ``(a*, b*)`` per pixel of an 8-bit RGB image (OpenCV's 8-bit Lab, re-centred)."""
    return cv2.cvtColor(image, cv2.COLOR_RGB2LAB)[..., 1:].astype(np.float64) - 128.0


def floor_chroma(ab: np.ndarray, floor: np.ndarray) -> tuple[np.ndarray, float]:
    """The floor's median chroma over the pixels ``floor`` of a :func:`chroma` image ``ab``,
    and the robust spread (1.4826 x the median distance from it) of the floor's own chroma."""
    samples = ab[floor]
    if len(samples) == 0:
        raise DegenerateGeometryError("no floor pixels left to model the floor's colour")
    centre = np.median(samples, axis=0)
    spread = 1.4826 * float(np.median(np.linalg.norm(samples - centre, axis=1)))
    return centre, spread


def colour_contacts(
    image: np.ndarray,
    lab: np.ndarray,
    blobs: list[Blob],
    overlap: np.ndarray,
    *,
    tol: float,
    band_px: int,
    max_extend_px: int,
    min_seed_px: int = 20,
) -> list[tuple[float, float]]:
    """Ground-contact points ``(x, y)`` of ``blobs`` grown by object-coloured pixels.

    A pixel of ``image`` is object-coloured when its chroma is farther than
    ``max(tol, 4 spread)`` from the floor's (:func:`floor_chroma` over the pixels of
    ``overlap`` at least 7 px from every blob): chroma, not brightness, so that shadows on the
    floor stay floor. Each blob takes the object-coloured connected regions it overlaps by at
    least ``min_seed_px`` pixels, within its own columns (widened by ``max_extend_px``) and down
    to ``max_extend_px`` rows below its bottom; the contact is the lowest point of the blob and
    those regions (:func:`contact_point`). A blob that overlaps no object-coloured region keeps
    its own lowest point.
    """
    ab = chroma(image)
    near_blobs = cv2.dilate((lab > 0).astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
    centre, spread = floor_chroma(ab, overlap & ~near_blobs)
    coloured = (np.linalg.norm(ab - centre, axis=2) > max(tol, 4.0 * spread)).astype(np.uint8)
    coloured = cv2.morphologyEx(coloured, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    contacts = []
    for b in blobs:
        r0, c0, r1, c1 = b.bbox
        win = (slice(r0, min(lab.shape[0], r1 + max_extend_px)), slice(max(0, c0 - max_extend_px), c1 + max_extend_px))
        region = lab[win] == b.label
        comps = label(coloured[win], connectivity=2)
        ids, counts = np.unique(comps[region & (comps > 0)], return_counts=True)
        grown = region | np.isin(comps, ids[counts >= min_seed_px])
        rows, cols = np.nonzero(grown)
        x, y = contact_point(np.column_stack([rows + win[0].start, cols + win[1].start]), band_px)
        contacts.append((x, y))
    return contacts


def object_colour_mask(
    image: np.ndarray, lab: np.ndarray, overlap: np.ndarray, tol: float, smooth_px: float = 0.0, noisy_spread: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The :func:`chroma` of ``image`` and its object-coloured pixels: chroma farther than
    ``max(tol, 4 spread)`` from the floor's (:func:`floor_chroma` over the pixels of ``overlap``
    at least 7 px from every blob of ``lab``), opened by a 3 x 3 square against single pixels.
    Chroma, not brightness, so that shadows on the floor stay floor.

    A sensor's noise is strongest in chroma: at 8 levels of noise per channel (a webcam in
    dim light) one of the default world's objects kept only part of its region and its contact
    lay 52 cm off, and at 12 one object was lost (the floor's spread rises, and a noisy
    pixel's hue strays from its object's). So where the floor's chroma spreads by more than
    ``noisy_spread`` the chroma is smoothed by a Gaussian of ``smooth_px`` (each channel), and
    the floor measured again: JPEG's usual 4:2:0 sampling keeps chroma at half the resolution
    anyway. The floor of a clean photograph spreads by 1.5-3.3 units (the default world, ten
    generated ones), with noise of 4 levels by 5.4, of 8 by 10. (Smoothed always, clean views
    lost a little: three of ten generated worlds had a solid split into two or three entries.)"""
    ab = chroma(image)
    near_blobs = cv2.dilate((lab > 0).astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
    floor = overlap & ~near_blobs
    centre, spread = floor_chroma(ab, floor)
    if smooth_px > 0 and spread > noisy_spread:
        ab = cv2.GaussianBlur(ab, (0, 0), smooth_px)
        centre, spread = floor_chroma(ab, floor)
    coloured = (np.linalg.norm(ab - centre, axis=2) > max(tol, 4.0 * spread)).astype(np.uint8)
    return ab, cv2.morphologyEx(coloured, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)


def hue_deg(ab: np.ndarray) -> np.ndarray:
    """CIELAB hue angle ``atan2(b*, a*)`` in degrees, ``[0, 360)``. Shading scales a surface's
    ``(a*, b*)`` roughly along a ray from grey, so one object's lit and shaded faces keep their
    hue while their chroma differs by a factor of two or more."""
    return np.degrees(np.arctan2(ab[..., 1], ab[..., 0])) % 360.0


def hue_distance(h1, h2) -> np.ndarray:
    """Circular distance between hue angles (degrees), in ``[0, 180]``."""
    d = np.abs(np.asarray(h1, float) - np.asarray(h2, float)) % 360.0
    return np.minimum(d, 360.0 - d)


def hue_peaks(hues: np.ndarray, *, tol_deg: float, min_px: int) -> list[float]:
    """The distinct colours among ``hues`` (degrees): greedily the fullest 5-degree bin, the
    circular mean of the hues within ``tol_deg`` of it (a peak, if at least ``min_px`` of
    them), those hues removed; until no bin holds ``min_px``. A bin within ``2 tol_deg`` of a
    peak found is that peak's tail (a surface's hue spreads, and JPEG's chroma subsampling
    mixes neighbouring colours along their border), not a colour of its own: its hues are
    removed without a peak."""
    left = np.asarray(hues, float)
    peaks: list[float] = []
    while len(left) >= min_px:
        counts = np.bincount((left // 5).astype(int) % 72, minlength=72)
        centre = 5.0 * np.argmax(counts) + 2.5
        near = hue_distance(left, centre) <= tol_deg
        if near.sum() < min_px:
            break
        rad = np.radians(left[near])
        mean = float(np.degrees(np.arctan2(np.sin(rad).mean(), np.cos(rad).mean())) % 360.0)
        if all(hue_distance(mean, p) > 2 * tol_deg for p in peaks):
            peaks.append(mean)
        left = left[~near]
    return peaks


@dataclass(frozen=True)
class ColourPart:
    """One colour of one blob: ``hue`` (degrees) of the view's object-coloured pixels there
    (``None``: the blob has no object colour, and ``region`` is the blob itself), and
    ``region``, the object it belongs to: the connected object-coloured pixels of that hue
    around those pixels (boolean image)."""

    blob: int
    hue: float | None
    region: np.ndarray


def colour_parts(
    lab: np.ndarray,
    blobs: list[Blob],
    ab: np.ndarray,
    coloured: np.ndarray,
    coloured_other: np.ndarray,
    *,
    min_seed_px: int,
    hue_tol_deg: float,
    min_chroma: float,
    max_extend_px: int,
    views: tuple[np.ndarray, np.ndarray] | None = None,
    shadow_texture_ncc: float = 1.0,
    residual_levels: float = 15.0,
    min_area_px: int = 150,
    gain_median_px: int = 31,
) -> tuple[list[ColourPart], list[int], list[int]]:
    """Split the blobs by colour, and grow each colour into its object's region.

    A blob's seed pixels are the view's object-coloured pixels in it with a chroma of at least
    ``min_chroma`` (below it the hue is noise); their :func:`hue_peaks` are the objects the
    blob touches (two objects that touch in the image make one blob). Each colour's region is
    the connected object-coloured pixels within ``hue_tol_deg`` of its hue that hold at least
    ``min_seed_px`` of its seed, inside the blob's box widened by ``max_extend_px``: the parts
    of the object the difference misses (where both views see the object itself) come back,
    and the ghost (floor in this view) stays out.

    A blob without object colour is a ghost when the other view, warped in (``coloured_other``),
    shows object colour on it (it is only that view's misplaced image of an object) and is
    dropped. It may be the floor under another light (a shadow, or light that changed between
    the two shots, darkens or brightens the floor and leaves its grout and mottle where they
    were; what stands out of the floor is seen displaced): ``views`` are the two views' grey
    (the other warped in by the floor's homography), and where their texture
    (:func:`floor_texture`) correlates over the blob at least ``shadow_texture_ncc``, the light's
    change is taken out (:func:`under_other_light`, over ``gain_median_px``) and what differs by more than
    ``residual_levels`` still is an object where it covers ``min_area_px`` (an object under
    the shadow, a shadow that merged with it) and its own region; otherwise the blob is
    dropped. Otherwise it is an object of the floor's own colour and is its own region.
    Returns the parts and the indices of the ghost blobs and of the floor's blobs.
    """
    hue = hue_deg(ab)
    strong = coloured & (np.linalg.norm(ab, axis=2) >= min_chroma)
    parts, ghosts, lit = [], [], []
    for bi, b in enumerate(blobs):
        r0, c0, r1, c1 = b.bbox
        e = max_extend_px
        win = (slice(max(0, r0 - e), min(lab.shape[0], r1 + e)), slice(max(0, c0 - e), min(lab.shape[1], c1 + e)))
        blob = lab[win] == b.label
        seed = blob & strong[win]
        peaks = hue_peaks(hue[win][seed], tol_deg=hue_tol_deg, min_px=min_seed_px)
        if not peaks:
            if (blob & coloured_other[win]).sum() >= min_seed_px:
                ghosts.append(bi)
            else:
                own = blob
                if views is not None:
                    own = under_other_light(
                        views[0][win], views[1][win], blob, shadow_texture_ncc, residual_levels, min_area_px, gain_median_px
                    )
                if own is None:
                    lit.append(bi)
                    continue
                region = np.zeros(lab.shape, bool)
                region[win] = own
                parts.append(ColourPart(bi, None, region))
            continue
        for h in peaks:
            similar = strong[win] & (hue_distance(hue[win], h) <= hue_tol_deg)
            comps = label(similar, connectivity=2)
            ids, counts = np.unique(comps[seed & similar & (comps > 0)], return_counts=True)
            region = np.zeros(lab.shape, bool)
            region[win] = ndimage.binary_fill_holes(np.isin(comps, ids[counts >= min_seed_px]))
            if region.any():
                parts.append(ColourPart(bi, h, region))
    return parts, ghosts, lit


#: the light's change over a blob is the median of the views' ratio over this many pixels
#: (at 640 wide, grown with the working width): larger than a small object, which it leaves
#: out, and a median keeps a shadow's edge where it is
GAIN_MEDIAN_PX = 31


def under_other_light(view, other, blob, min_ncc: float, residual_levels: float, min_area_px: int, median_px: int = GAIN_MEDIAN_PX):
    """What of the colourless ``blob`` is not the floor under another light: ``blob`` itself
    where ``view``'s and ``other``'s texture (grey, the other warped in) correlate over it less
    than ``min_ncc``; else the pixels that still differ by more than ``residual_levels`` once
    ``other`` is multiplied by the change of light (the views' ratio, median-filtered over
    ``median_px``, odd), opened, where they cover ``min_area_px``; else ``None`` (all floor)."""
    if texture_correlation(floor_texture(view), floor_texture(other), blob) < min_ncc:
        return blob
    ratio = np.clip((view + 1.0) / (other + 1.0), 0.0, 3.99)
    gain = cv2.medianBlur((ratio * 64).astype(np.uint8), median_px).astype(np.float32) / 64
    left = blob & (np.abs(view - gain * other) > residual_levels)
    left = cv2.morphologyEx(left.astype(np.uint8), cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))) > 0
    return left if left.sum() >= min_area_px else None


def grey_float(image: np.ndarray) -> np.ndarray:
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    return grey.astype(np.float32)


def floor_texture(grey: np.ndarray) -> np.ndarray:
    """``grey`` band-passed (a difference of Gaussians of 1 and 3 px): the floor's grout and
    mottle, without its shading, which a shadow or a change of light changes."""
    grey = grey.astype(np.float32)
    return cv2.GaussianBlur(grey, (0, 0), 1.0) - cv2.GaussianBlur(grey, (0, 0), 3.0)


def texture_correlation(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """The normalised correlation of ``a`` and ``b`` over ``mask`` (0 where either is flat): 1
    where one is the other times a gain, near 0 where they show different things."""
    x = a[mask].astype(np.float64)
    y = b[mask].astype(np.float64)
    x -= x.mean()
    y -= y.mean()
    den = float(np.sqrt((x * x).sum() * (y * y).sum()))
    return float((x * y).sum() / den) if den > 0 else 0.0


def merge_parts(parts: list[ColourPart], *, merge_hue_deg: float, merge_gap_px: int) -> list[list[int]]:
    """Colour parts that are one object, as groups of part indices.

    Two parts are one object when both have a hue, their hues are within ``merge_hue_deg`` and
    their regions touch (come within ``merge_gap_px``); the groups are the connected components
    of that relation (union-find), ordered by their first part.
    """
    n = len(parts)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    kernel = np.ones((2 * merge_gap_px + 1,) * 2, np.uint8)
    grown = [cv2.dilate(p.region.astype(np.uint8), kernel).astype(bool) for p in parts]
    for i in range(n):
        for j in range(i + 1, n):
            if parts[i].hue is None or parts[j].hue is None:
                continue
            if hue_distance(parts[i].hue, parts[j].hue) <= merge_hue_deg and np.any(grown[i] & parts[j].region):
                parent[find(j)] = find(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=min)


def stats_matrix(blobs: list[Blob], H_world_from_img: np.ndarray) -> np.ndarray:
    """The seed's ``stats``: 4 x N, one column per blob: image centroid ``x, y`` and its world
    ``X, Y``. An empty ``(4, 0)`` array when there are no blobs."""
    if not blobs:
        return np.zeros((4, 0))
    c = np.array([b.centroid for b in blobs])
    return np.vstack([c.T, apply_homography(H_world_from_img, c).T])


def distance_to_footprint(point: np.ndarray, kind: str, footprint) -> float:
    """Distance (metres) from a floor point to an object's footprint, 0 inside it."""
    x, y = point
    if kind == "cylinder":
        cx, cy, r = footprint
        return max(0.0, float(np.hypot(x - cx, y - cy) - r))
    x0, x1, y0, y1 = footprint
    dx = max(x0 - x, 0.0, x - x1)
    dy = max(y0 - y, 0.0, y - y1)
    return float(np.hypot(dx, dy))


def footprint_center(kind: str, footprint) -> np.ndarray:
    if kind == "cylinder":
        return np.array(footprint[:2], float)
    x0, x1, y0, y1 = footprint
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2])


def check_exposure(match: ExposureMatch, max_ratio: float, max_clipped: float) -> None:
    """Refuse an exposure match that says the difference cannot work: more than
    ``max_clipped`` of the common floor clipped in one view and not the other (an
    over-exposed photograph: what it would have shown there is lost, and the difference reads
    it as objects), or a channel's gain beyond ``max_ratio`` either way (one view that much
    brighter or darker than the other: the light changed, or the camera's exposure did)."""
    if match.clipped > max_clipped:
        raise InputFileError(
            f"{100 * match.clipped:.0f}% of the floor floor6.jpg and floor7.jpg share is clipped (black or white) in one of "
            f"them and not in the other, beyond objects.max_clipped_fraction {100 * max_clipped:g}%: one photograph "
            "is over- (or under-) exposed, and the difference cannot tell its lost floor from objects; take both "
            "with the exposure locked, or the brighter one darker"
        )
    factors = [max(g, 1.0 / g) if g > 0 else np.inf for g in match.gain]
    c = int(np.argmax(factors))
    if factors[c] > max_ratio:
        channel = ("red", "green", "blue")[c] if len(factors) == 3 else f"channel {c}"
        brighter, darker = ("floor6.jpg", "floor7.jpg") if match.gain[c] >= 1.0 else ("floor7.jpg", "floor6.jpg")
        gains = ", ".join(f"{g:.2f}" for g in match.gain)
        raise InputFileError(
            f"{brighter} is {factors[c]:.2f} times as bright as {darker} in the {channel} channel on the floor they share "
            f"(floor7's values times {gains} per channel give floor6's), beyond objects.max_exposure_ratio {max_ratio:g}: "
            "the light or the camera's exposure changed between the two photographs; take them with the exposure locked "
            "and the same light"
        )


def require_overlap(overlap: np.ndarray, min_fraction: float) -> None:
    frac = float(overlap.mean())
    if frac < min_fraction:
        raise DegenerateGeometryError(
            f"the views overlap on {100 * frac:.2f}% of the image under the floor homography; at least "
            f"{100 * min_fraction:g}% is needed (objects.min_overlap_fraction)"
        )


@dataclass(frozen=True)
class ObjectDetection:
    """What :func:`detect_objects` finds in floor6 (the reference view)."""

    warp_6_to_7: np.ndarray
    warp_7_to_6: np.ndarray
    diff: np.ndarray
    overlap: np.ndarray
    binary: np.ndarray
    #: the label image of the objects (object ``k`` is ``k + 1``), one region per object
    labels: np.ndarray
    #: one entry per object (blobs of one object merged), with its region's measures
    blobs: list
    #: the seed's 4 x N ``stats``: centroid pixel ``(x, y)`` over its world position (m)
    stats: np.ndarray
    contacts: np.ndarray
    contacts_world: np.ndarray
    #: the blobs of the cleaned difference before merging, and their label image
    raw_blobs: list = dataclasses.field(default_factory=list)
    raw_labels: np.ndarray | None = None
    #: per object, the indices of the raw blobs it takes its colour parts from
    groups: list = dataclasses.field(default_factory=list)
    #: raw blobs dropped as ghosts (only the other view's misplaced image of an object)
    ghosts: list = dataclasses.field(default_factory=list)
    #: raw blobs dropped as the floor under another light (a shadow, or light that changed
    #: between the views: no object colour, the floor's texture where the other view has it)
    lit: list = dataclasses.field(default_factory=list)
    #: working pixels per input pixel of ``raw_blobs`` and ``raw_labels`` (:func:`detect_objects`)
    work_scale: float = 1.0
    #: the map that matched floor7's exposure to floor6's (``warp_7_to_6`` and ``diff`` are after
    #: it); ``None`` where it was not asked for
    exposure: ExposureMatch | None = None
    #: the blur that matched the sharper view's sharpness to the other's, in working pixels
    #: (``diff`` is after it, ``warp_7_to_6`` before); ``None`` where it was not asked for
    sharpness: SharpnessMatch | None = None


def object_entries(
    lab: np.ndarray,
    blobs: list[Blob],
    parts: list[ColourPart],
    groups: list[list[int]],
    *,
    contact_band_px: int,
    contact_method: str,
) -> tuple[np.ndarray, list[Blob], list[list[int]]]:
    """One :class:`Blob` record per group of colour parts: its region is the union of the parts'
    regions (:func:`colour_parts`), its centroid that region's, its contact the lowest point of
    the region (``colour``) or of its blobs themselves (``blob_bottom``). Returns the
    objects' label image (object ``k`` is ``k + 1``; where regions overlap the earlier keeps
    the pixel), the records and the groups kept (a group left without pixels is dropped)."""
    out = np.zeros(lab.shape, np.int32)
    entries, kept = [], []
    for group in groups:
        region = np.logical_or.reduce([parts[i].region for i in group]) & (out == 0)
        if not region.any():  # every pixel already taken by an earlier object
            continue
        k = len(entries)
        out[region] = k + 1
        rows, cols = np.nonzero(region)
        if contact_method == "blob_bottom":
            own = np.argwhere(np.isin(lab, [blobs[parts[i].blob].label for i in group]))
        else:
            own = np.column_stack([rows, cols])
        entries.append(
            Blob(
                label=k + 1,
                area_px=len(rows),
                centroid=(float(cols.mean()), float(rows.mean())),
                contact=contact_point(own, contact_band_px),
                bbox=(int(rows.min()), int(cols.min()), int(rows.max()) + 1, int(cols.max()) + 1),
            )
        )
        kept.append(group)
    return out, entries, kept


#: the pixel sizes of :func:`detect_objects` that are lengths, and those that are areas: both
#: stated for a 640-pixel-wide image and grown with the working image
LENGTH_SETTINGS = ("align_tolerance_px", "open_radius", "close_radius", "border_px", "contact_band_px",
                   "contact_max_extend_px", "merge_gap_px")  # fmt: skip
AREA_SETTINGS = ("min_area_px", "min_seed_px")
#: lengths that are not whole pixels
FLOAT_LENGTH_SETTINGS = ("max_blur_px", "chroma_smooth_px")


def grown_settings(settings: dict, grow: float) -> dict:
    """``settings`` of :func:`detect_objects` for a working image ``grow`` times as wide as the
    640 pixels they are stated for: lengths times ``grow``, areas times ``grow ** 2``, the
    median aperture kept odd; the rest (thresholds, colours, angles) unchanged."""
    out = dict(settings)
    for key in LENGTH_SETTINGS:
        out[key] = int(round(settings[key] * grow))
    for key in AREA_SETTINGS:
        out[key] = int(round(settings[key] * grow**2))
    for key in FLOAT_LENGTH_SETTINGS:
        out[key] = settings[key] * grow
    out["median_ksize"] = 2 * int(round((settings["median_ksize"] - 1) / 2 * grow)) + 1
    return out


def _pixel_map(size: int, work: int) -> np.ndarray:
    """For each of ``size`` input pixels along an axis, the nearest of the ``work`` working
    pixels (pixel centres at integers: input ``x`` is working ``(x + 0.5) work / size - 0.5``)."""
    return np.clip(np.floor((np.arange(size) + 0.5) * work / size).astype(np.intp), 0, work - 1)


def _to_input(region: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """A working-resolution image ``region`` at the input resolution (nearest pixel)."""
    return region[rows[:, None], cols[None, :]]


def detect_objects(
    img6: np.ndarray,
    img7: np.ndarray,
    H_7_from_6: np.ndarray,
    H_world_from_6: np.ndarray,
    *,
    max_width_px: int,
    **settings,
) -> ObjectDetection:
    """Seed 000 §3 end to end (:func:`detect_objects_at`), on views shrunk (area averaging) to
    at most ``max_width_px`` wide or enlarged (bilinear) to at least the 640 pixels the pixel
    sizes of ``settings`` are stated for (:data:`~pipeline.common.camera.REFERENCE_WIDTH_PX`),
    those sizes grown with the working width (:func:`grown_settings`). Larger photographs cost
    the clean-up, the blobs and the colour growing no more than one of ``max_width_px``, and an
    object covers the same number of working pixels whatever the camera's resolution, so one
    set of sizes serves all: in a view 480 px wide, kept at its size, the 150 px of
    ``min_area_px`` would be a blob a third larger on the floor than at 640, and a small
    object's blobs were dropped.

    Everything returned is in the input views' pixels: the warps and the difference are
    computed at full size, the masks and labels are brought back by nearest pixel, and each
    object's centroid and contact are measured again on its region there (the contact band
    over the rows the working band covers); only ``raw_blobs`` and ``raw_labels``, which are
    counted, stay in working pixels (``work_scale`` working pixels per input pixel)."""
    if img6.shape != img7.shape:
        raise ValueError(f"img6 and img7 must have one size, got shapes {img6.shape} and {img7.shape}")
    defaults = {k: v.default for k, v in inspect.signature(detect_objects_at).parameters.items()
                if v.kind is v.KEYWORD_ONLY and v.default is not v.empty}  # fmt: skip
    settings = {**defaults, **settings}
    h, w = img6.shape[:2]
    ww, hw = working_size(w, h, max_width_px, min_width=REFERENCE_WIDTH_PX)
    grown = grown_settings(settings, px_scale(ww))
    if ww == w:
        return detect_objects_at(img6, img7, H_7_from_6, H_world_from_6, **grown)
    sx, sy = ww / w, hw / h
    S = pixel_scaling(sx, sy)  # input pixel -> working pixel
    S_inv = np.linalg.inv(S)
    work6, work7 = (resize_to(im, (ww, hw)) for im in (img6, img7))
    work = detect_objects_at(work6, work7, S @ H_7_from_6 @ S_inv, H_world_from_6 @ S_inv, **grown)
    rows, cols = _pixel_map(h, hw), _pixel_map(w, ww)
    labels = _to_input(work.labels, rows, cols)
    # the rows the working band covers (the bottom row and grown["contact_band_px"] above it)
    band = max(0, int(round((grown["contact_band_px"] + 1) / sy)) - 1)
    raw = _to_input(work.raw_labels, rows, cols) if settings["contact_method"] == "blob_bottom" else None
    blobs = []
    for k, (b, (r, c)) in enumerate(zip(work.blobs, label_pixels(labels, len(work.blobs)))):
        if len(r) == 0:  # a region thinner than an input pixel, in views enlarged: its nearest pixel stands for it
            x, y = apply_homography(S_inv, np.array([b.centroid]))[0]
            r, c = np.array([min(max(int(round(y)), 0), h - 1)]), np.array([min(max(int(round(x)), 0), w - 1)])
            if labels[r[0], c[0]] == 0:
                labels[r, c] = b.label
        if raw is None:
            own = np.column_stack([r, c])
        else:
            own = np.argwhere(np.isin(raw, [work.raw_blobs[i].label for i in work.groups[k]]))
            if len(own) == 0:
                own = np.column_stack([r, c])
        blobs.append(Blob(label=b.label, area_px=len(r), centroid=(float(c.mean()), float(r.mean())),
                          contact=contact_point(own, band), bbox=(int(r.min()), int(c.min()), int(r.max()) + 1, int(c.max()) + 1)))  # fmt: skip
    H67 = np.linalg.inv(H_7_from_6)
    warp_6_to_7, _ = warp_into(img6, H_7_from_6, img7.shape)
    warp_7_to_6, overlap = warp_into(img7, H67, img6.shape)
    if work.exposure is not None:  # the working views' map, which is one of 8-bit values
        warp_7_to_6 = zero_outside(work.exposure.apply(warp_7_to_6), overlap)
    sharp6, sharp7 = (img6, warp_7_to_6) if work.sharpness is None else work.sharpness.apply(img6, warp_7_to_6, overlap, scale=1 / sx)
    diff = zero_outside(cv2.absdiff(sharp7, sharp6), overlap)  # detect_non_planar_objects(img7, img6, H67), without a second warp
    contacts = np.array([b.contact for b in blobs]).reshape(-1, 2)
    return ObjectDetection(
        warp_6_to_7, warp_7_to_6, diff, overlap, _to_input(work.binary, rows, cols), labels, blobs,
        stats_matrix(blobs, H_world_from_6), contacts,
        apply_homography(H_world_from_6, contacts) if len(blobs) else np.zeros((0, 2)),
        raw_blobs=work.raw_blobs, raw_labels=work.raw_labels, groups=work.groups, ghosts=work.ghosts, lit=work.lit, work_scale=sx,
        exposure=work.exposure, sharpness=work.sharpness,
    )  # fmt: skip


def detect_objects_at(
    img6: np.ndarray,
    img7: np.ndarray,
    H_7_from_6: np.ndarray,
    H_world_from_6: np.ndarray,
    *,
    align_tolerance_px: int,
    threshold: float,
    median_ksize: int,
    open_radius: int,
    close_radius: int,
    min_area_px: int,
    border_px: int,
    contact_band_px: int,
    contact_method: str,
    contact_colour_tol: float,
    contact_max_extend_px: int,
    min_overlap_fraction: float,
    match_exposure: bool = True,
    max_exposure_ratio: float = 2.0,
    max_clipped_fraction: float = 0.2,
    min_seed_px: int = 20,
    min_chroma: float = 15.0,
    hue_tol_deg: float = 15.0,
    merge_hue_deg: float = 15.0,
    merge_gap_px: int = 3,
    match_sharpness: bool = True,
    max_blur_px: float = 4.0,
    chroma_smooth_px: float = 1.0,
    chroma_noisy_spread: float = 4.5,
    shadow_texture_ncc: float = 0.85,
) -> ObjectDetection:
    """Seed 000 §3 end to end at the views' own resolution, every pixel size as given: warp each
    view into the other by the floor homography, the difference in floor6's frame, its
    clean-up, the blobs, the blobs of one object merged into one entry, each object's centroid
    and ground-contact point, and both in the world frame (``H_world_from_6``, metres). With
    ``match_exposure``, floor7 warped into floor6 has its exposure matched to floor6's first
    (:func:`fit_exposure`, refused by :func:`check_exposure` beyond ``max_exposure_ratio``
    or ``max_clipped_fraction``). With ``match_sharpness``, the sharper of floor6 and floor7
    warped is blurred to the other's sharpness for the difference (:func:`fit_sharpness`,
    refused by :func:`~pipeline.vision.alignment.refuse_blur` beyond ``max_blur_px``); the colours are the views'
    own.

    The parameters are those of :func:`tolerant_difference`, :func:`clean_difference`,
    :func:`find_blobs`, :func:`object_colour_mask` (``contact_colour_tol``,
    ``chroma_smooth_px``, ``chroma_noisy_spread``),
    :func:`colour_parts` (``min_seed_px``, ``min_chroma``, ``hue_tol_deg``,
    ``contact_max_extend_px``, ``shadow_texture_ncc``, on the two views as the difference
    takes them) and :func:`merge_parts`; ``contact_method`` is ``colour`` (the lowest point of the object's
    colour region) or ``blob_bottom`` (of its blobs).
    """
    H67 = np.linalg.inv(H_7_from_6)
    warp_6_to_7, _ = warp_into(img6, H_7_from_6, img7.shape)
    exposure = None
    if match_exposure:  # the seed's difference, of floor7 warped and its exposure matched
        warp_7_to_6, overlap = warp_into(img7, H67, img6.shape)
        require_overlap(overlap, min_overlap_fraction)
        exposure = fit_exposure(warp_7_to_6, img6, overlap)
        check_exposure(exposure, max_exposure_ratio, max_clipped_fraction)
        warp_7_to_6 = zero_outside(exposure.apply(warp_7_to_6), overlap)
        diff = zero_outside(cv2.absdiff(warp_7_to_6, img6), overlap)
    else:
        diff, overlap = detect_non_planar_objects(img7, img6, H67)
        require_overlap(overlap, min_overlap_fraction)
        warp_7_to_6, _ = warp_into(img7, H67, img6.shape)
    sharpness, sharp6, sharp7 = None, img6, warp_7_to_6
    if match_sharpness:
        sharpness = fit_sharpness(img6, warp_7_to_6, overlap, max_sigma_px=1.5 * max_blur_px, cap=threshold)
        refuse_blur(sharpness, max_blur_px, px_scale(img6.shape[1]), names=("floor6.jpg", "floor7.jpg"), key="objects.max_blur_px",
                    why=f"the floor's difference {sharpness.before:.1f} -> {sharpness.after:.1f} levels; a blur that wide takes "
                        "small objects out of the difference")  # fmt: skip
        sharp6, sharp7 = sharpness.apply(img6, warp_7_to_6, overlap)
        diff = zero_outside(cv2.absdiff(sharp7, sharp6), overlap)
    cleaned_input = tolerant_difference(sharp6, sharp7, overlap, align_tolerance_px) if align_tolerance_px else diff
    binary = clean_difference(
        cleaned_input, overlap, threshold=threshold, median_ksize=median_ksize, open_radius=open_radius,
        close_radius=close_radius, min_area_px=min_area_px, border_px=border_px,
    )  # fmt: skip
    raw_lab, raw = find_blobs(binary, contact_band_px=contact_band_px)
    if raw:
        ab, coloured = object_colour_mask(img6, raw_lab, overlap, contact_colour_tol, chroma_smooth_px, chroma_noisy_spread)
        _, coloured_other = object_colour_mask(warp_7_to_6, raw_lab, overlap, contact_colour_tol, chroma_smooth_px, chroma_noisy_spread)
        parts, ghosts, lit = colour_parts(
            raw_lab, raw, ab, coloured, coloured_other & overlap, min_seed_px=min_seed_px, hue_tol_deg=hue_tol_deg,
            min_chroma=min_chroma, max_extend_px=contact_max_extend_px,
            views=(grey_float(sharp6), grey_float(sharp7)), shadow_texture_ncc=shadow_texture_ncc,
            residual_levels=threshold / 2, min_area_px=min_area_px,
            gain_median_px=int(GAIN_MEDIAN_PX * px_scale(img6.shape[1])) | 1,  # odd
        )  # fmt: skip
        groups = merge_parts(parts, merge_hue_deg=merge_hue_deg, merge_gap_px=merge_gap_px)
        lab, objects, groups = object_entries(
            raw_lab, raw, parts, groups, contact_band_px=contact_band_px, contact_method=contact_method
        )
        groups = [sorted({parts[i].blob for i in g}) for g in groups]
    else:
        lab, objects, groups, ghosts, lit = raw_lab, [], [], [], []
    stats = stats_matrix(objects, H_world_from_6)
    contacts = np.array([b.contact for b in objects]).reshape(-1, 2)
    contacts_world = apply_homography(H_world_from_6, contacts) if len(objects) else np.zeros((0, 2))
    return ObjectDetection(
        warp_6_to_7, warp_7_to_6, diff, overlap, binary, lab, objects, stats, contacts, contacts_world,
        raw_blobs=raw, raw_labels=raw_lab, groups=groups, ghosts=ghosts, lit=lit, exposure=exposure, sharpness=sharpness,
    )  # fmt: skip


def score_objects(blobs, lab, H_world, truth: dict, masks: dict) -> dict:
    """Match blobs to the true objects by their overlap with the objects' floor6 masks."""
    objs = truth["objects"]
    solid = [o for o in objs if o["solid"]]
    overlaps = np.zeros((len(blobs), len(objs)), dtype=np.int64)
    for bi, b in enumerate(blobs):
        region = lab == b.label
        for oi, o in enumerate(objs):
            overlaps[bi, oi] = int(np.count_nonzero(region & masks[f"floor6/{o['name']}"]))
    owner = [int(np.argmax(row)) if row.max() > 0 else -1 for row in overlaps]
    per_object = {}
    for oi, o in enumerate(objs):
        mine = [bi for bi, own in enumerate(owner) if own == oi]
        entry = {"solid": o["solid"], "detected": bool(mine), "n_entries": len(mine)}
        if mine:
            best = max(mine, key=lambda bi: blobs[bi].area_px)
            region = np.isin(lab, [blobs[bi].label for bi in mine])
            mask = masks[f"floor6/{o['name']}"]
            entry["mask_iou"] = float(np.count_nonzero(region & mask) / np.count_nonzero(region | mask))
            b = blobs[best]
            cw = apply_homography(H_world, [b.centroid])[0]
            kw = apply_homography(H_world, [b.contact])[0]
            fp = o["footprint_world_m"]
            entry["centroid_world_error_m"] = float(np.linalg.norm(cw - footprint_center(o["kind"], fp)))
            entry["contact_world_error_m"] = distance_to_footprint(kw, o["kind"], fp)
        per_object[o["name"]] = entry
    false_blobs = sum(1 for own in owner if own == -1)
    on_solid = sum(1 for own in owner if own >= 0 and objs[own]["solid"])
    flat = [o["name"] for o in objs if not o["solid"]]
    return {
        "objects": per_object,
        "precision": on_solid / len(blobs) if blobs else float("nan"),
        "recall": sum(per_object[o["name"]]["detected"] for o in solid) / len(solid),
        "false_blobs": false_blobs,
        "flat_object_reported": any(per_object[n]["detected"] for n in flat),
    }


def floor_roll_deg(H_world_from_img: np.ndarray, floor_xy: np.ndarray, shape) -> float | None:
    """How far a view of the floor is turned from upright, in degrees in (-180, 180]: the angle
    from the image's +y (down) to the direction in which the floor comes nearer the camera,
    which is away from the floor's horizon (the image of the floor's line at infinity, the
    line ``H[2] . (x, y, 1) = 0`` of ``H`` mapping image to floor). 0 for a camera held
    upright, looking down and forward or level; positive turned towards +x (the floor nearest
    the camera on the image's right).

    ``floor_xy`` (``(N, 2)``): image points known to be on the floor (the fit's own points),
    which tell the floor's side of the horizon (the image's centre may lie beyond it, in a
    level view). ``None`` where the horizon lies more than 5 image diagonals from them: a view
    within a few degrees of straight down (5 diagonals is 7 degrees at a 640-px focal length
    for 640 x 480), where no side of the image is much nearer the camera and the horizon's
    direction is poorly determined.

    The lowest image point of an object is where it meets the floor only for a roll near 0."""
    h = np.asarray(H_world_from_img, dtype=np.float64)[2]
    grad = float(np.hypot(h[0], h[1]))
    w = np.asarray(floor_xy, dtype=np.float64) @ h[:2] + h[2]
    w_mid = float(np.median(w))
    if grad == 0.0 or w_mid == 0.0 or abs(w_mid) / grad > 5.0 * float(np.hypot(*shape[:2])):
        return None
    down = np.sign(w_mid) * h[:2] / grad  # |w| grows away from the horizon, towards the camera
    return float(np.degrees(np.arctan2(down[0], down[1])))


def score_floor_homography(H: np.ndarray, H_true: np.ndarray, shape, step: int = 16) -> float:
    """RMS transfer distance (px) of ``H`` from the true floor homography over a ``step``-pixel
    grid of the source image."""
    grid = np.array([[x, y] for x in range(0, shape[1], step) for y in range(0, shape[0], step)], float)
    return rms(np.linalg.norm(apply_homography(H, grid) - apply_homography(H_true, grid), axis=1))


def measured_displacement(img: np.ndarray, warped: np.ndarray, overlap: np.ndarray, *, max_width_px: int) -> np.ndarray:
    """Per pixel of ``img``, how far (px) its content lies in ``warped`` (the other view warped
    into ``img``'s frame by the floor homography): the magnitude of Farneback's dense optical
    flow (OpenCV; 5 pyramid levels, 21-px windows, so displacements of tens of pixels are
    followed), computed on the views shrunk to at most ``max_width_px`` wide and given in
    ``img``'s pixels. Zero on the floor under a good homography, the residual parallax on
    objects; 0 outside ``overlap``. Without a scene's truth this is the parallax the figure
    shows."""
    g1 = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    g2 = cv2.cvtColor(warped, cv2.COLOR_RGB2GRAY) if warped.ndim == 3 else warped
    h, w = g1.shape
    g1, g2 = (shrink_to_width(g, max_width_px) for g in (g1, g2))
    ww = g1.shape[1]
    flow = cv2.calcOpticalFlowFarneback(g1, g2, None, 0.5, 5, 21, 3, 7, 1.5, 0)
    mag = np.linalg.norm(flow, axis=2)
    if ww < w:
        mag = cv2.resize(mag * (w / ww), (w, h), interpolation=cv2.INTER_LINEAR)
    return zero_outside(mag, overlap)
