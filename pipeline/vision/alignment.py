"""How well a homography lays one photograph of a plane onto another: the other photograph's
exposure matched to the first's on the plane they share (:func:`fit_exposure`), the sharper of
the two blurred to the other's sharpness (:func:`fit_sharpness`), and the difference that is
left (:func:`alignment_difference`), which tells a homography that maps the plane from one that
does not (a pairs file with its columns swapped).

Convention
----------
Images ``(rows, cols, channels)`` uint8 (RGB); ``H_ref_from_view`` maps ``view`` pixels to
``reference`` pixels, ``x_ref ~ H @ x_view``; points ``(x, y)`` = (column, row).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.common.camera import pixel_scaling, working_size
from pipeline.vision.warp import Canvas, shrink_to_width, warp_to_canvas, zero_outside

__all__ = ["ExposureMatch", "SharpnessMatch", "alignment", "alignment_difference", "blur_kernel", "fit_exposure", "fit_sharpness", "refuse_blur"]


@dataclass(frozen=True)
class ExposureMatch:
    """Per channel, the affine map ``gain * v + offset`` that takes one view's 8-bit values onto
    another's on the floor they share (:func:`fit_exposure`), and the share of the sampled
    floor pixels it fits (the rest: objects, their ghosts, highlights)."""

    gain: tuple[float, ...]
    offset: tuple[float, ...]
    agreement: float
    samples: int
    #: the share of the sampled pixels clipped (0 or 255 in a channel) in one view where the
    #: other is at least :data:`CLIP_MARGIN` from that clip: floor the clipped view has lost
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


#: the correlation of the two views' values on the floor below which a channel's gain and black
#: level are not told apart (a floor of one colour: its values are mostly noise, and a fitted
#: slope is not the gain): there the map is a gain alone, the ratio of the two views' means
MIN_CORRELATION = 0.9
#: a pixel clipped in one view (0 or 255) counts as lost where the other view's value is at
#: least this far (8-bit levels) from that clip: a floor just at the clip in both is not lost
CLIP_MARGIN = 8


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``(gain, offset)`` of ``y ~ gain * x + offset``, both noisy: orthogonal (total) least
    squares, which noise in ``x`` does not pull toward a flat line as ordinary least squares
    does, where the two correlate by :data:`MIN_CORRELATION` or more; else a gain alone, the
    ratio of the means (exposure multiplies), and no offset."""
    mx, my = x.mean(), y.mean()
    sxx, syy, sxy = ((x - mx) ** 2).mean(), ((y - my) ** 2).mean(), ((x - mx) * (y - my)).mean()
    if sxy > 0 and sxy >= MIN_CORRELATION * np.sqrt(sxx * syy):
        gain = (syy - sxx + np.sqrt((syy - sxx) ** 2 + 4.0 * sxy**2)) / (2.0 * sxy)
        return float(gain), float(my - gain * mx)
    return (float(my / mx), 0.0) if mx > 0 else (1.0, 0.0)


def _lost_to_clipping(x: np.ndarray, y: np.ndarray) -> float:
    """The share of the rows of ``x`` and ``y`` (pixels, one column per channel) clipped in a
    channel of one where the other is at least :data:`CLIP_MARGIN` from that clip."""
    top, bottom = 255 - CLIP_MARGIN, CLIP_MARGIN
    lost = ((x >= 255) & (y <= top)) | ((x <= 0) & (y >= bottom)) | ((y >= 255) & (x <= top)) | ((y <= 0) & (x >= bottom))
    return float(np.any(lost, axis=1).mean())


def fit_exposure(
    view: np.ndarray, reference: np.ndarray, overlap: np.ndarray, *, max_samples: int = 20_000, iterations: int = 5
) -> ExposureMatch:
    """The per-channel affine map that takes ``view`` onto ``reference`` (both uint8, one shape,
    ``view`` already warped into ``reference``'s frame) where they overlap.

    Two photographs of one floor differ by more than its objects: a camera's automatic exposure
    and white balance change between shots, by 10-30 % for a phone, and so does every floor
    pixel of the difference. A floor pixel is the same surface in both views, so its values
    are related by each channel's gain and black level. The map is fitted on up to
    ``max_samples`` pixels spread over the overlap (away from its edge, where the warp blends in
    the outside, and not clipped at 0 or 255 in either view), each channel by :func:`_line`
    (total least squares, or a gain alone on a floor of one colour), then refitted
    ``iterations`` times on the pixels within 3 robust standard deviations (1.4826 x the
    median absolute residual, at least 2 levels) in every channel: objects, their ghosts and
    highlights are not the same surface and are left out. The start is a gain alone per
    channel, the ratio of the two views' medians. (An exposure is a gain on linear intensity,
    which on 8-bit values is close to a gain as well; the offset takes up a black level and
    some of a tone curve. The mosaic's :func:`~pipeline.vision.mosaic.overlap_gain` has no
    objects to leave out, and takes one mean.)

    ``clipped`` is the share of the sampled pixels clipped (0 or 255) in a channel of one view
    where the other view is at least :data:`CLIP_MARGIN` from that clip: floor the clipped view
    has lost (a bright floor just at the clip in both does not count). It does not use the
    map, which is fitted on the pixels that survive the clipping and bends with them.
    """
    channels = 1 if view.ndim == 2 else view.shape[2]
    inner = cv2.erode(overlap.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    idx = np.flatnonzero(inner)
    if len(idx) > max_samples:
        idx = idx[np.linspace(0, len(idx) - 1, max_samples).astype(np.int64)]
    x_all = view.reshape(-1, channels)[idx].astype(np.float64)
    y_all = reference.reshape(-1, channels)[idx].astype(np.float64)
    clip_x, clip_y = (x_all <= 0) | (x_all >= 255), (y_all <= 0) | (y_all >= 255)
    keep = ~np.any(clip_x | clip_y, axis=1)
    x, y = x_all[keep], y_all[keep]
    if len(x) < 100:
        return ExposureMatch.identity(channels, _lost_to_clipping(x_all, y_all) if len(idx) else 0.0)
    med_x, med_y = np.median(x, axis=0), np.median(y, axis=0)
    gain = np.where(med_x > 0, med_y / np.maximum(med_x, 1e-9), 1.0)
    offset = np.zeros(channels)
    inliers = np.ones(len(x), bool)
    for _ in range(iterations):
        r = y - (gain * x + offset)
        sigma = np.maximum(1.4826 * np.median(np.abs(r[inliers]), axis=0), 2.0)
        within = np.all(np.abs(r) < 3.0 * sigma, axis=1)
        if within.sum() < 100:  # too few to refit on: keep the last map and its pixels
            break
        inliers = within
        fits = [_line(x[inliers, c], y[inliers, c]) for c in range(channels)]
        gain, offset = np.array([f[0] for f in fits]), np.array([f[1] for f in fits])
    r = y - (gain * x + offset)
    sigma = np.maximum(1.4826 * np.median(np.abs(r[inliers]), axis=0), 2.0)
    agreement = float(np.all(np.abs(r) < 3.0 * sigma, axis=1).mean())
    clipped = _lost_to_clipping(x_all, y_all)
    return ExposureMatch(tuple(float(g) for g in gain), tuple(float(b) for b in offset), agreement, len(x), clipped)


def blur_kernel(sigma_major: float, sigma_minor: float, angle_deg: float) -> np.ndarray:
    """A Gaussian kernel (float32, sums to 1) of standard deviation ``sigma_major`` along the
    direction ``angle_deg`` (from the x axis towards +y: image columns, rows) and
    ``sigma_minor`` across it; 3 ``sigma_major`` either side of its centre."""
    r = max(1, int(np.ceil(3.0 * sigma_major)))
    y, x = np.mgrid[-r : r + 1, -r : r + 1].astype(np.float64)
    a = np.radians(angle_deg)
    u, v = x * np.cos(a) + y * np.sin(a), -x * np.sin(a) + y * np.cos(a)
    k = np.exp(-0.5 * (u / max(sigma_major, 1e-6)) ** 2 - 0.5 * (v / max(sigma_minor, 1e-6)) ** 2)
    return (k / k.sum()).astype(np.float32)


@dataclass(frozen=True)
class SharpnessMatch:
    """The Gaussian blur that makes the sharper of two views of one floor as sharp as the other
    (:func:`fit_sharpness`): which one it blurs (``"reference"``, ``"view"``; ``None``:
    neither), the standard deviation of the round Gaussian that matches them best in the
    views' pixels (``sigma_px``: how blurred the other view is), and the floor's difference
    before and after (the mean of ``min(|grey difference|, cap)`` over the floor they share, in
    8-bit levels). Where a Gaussian longer along one direction matches them better (a shake,
    or a round blur of floor7 seen through the warp's foreshortening), it is the one applied:
    ``sigma_major_px`` along ``angle_deg``, ``sigma_minor_px`` across (``None``: the round one).
    ``at_search_end``: the round blur is the widest searched, and the view is at least that
    blurred. Directions are angles from the image's x axis (columns) towards +y (rows): 90
    degrees is down the columns."""

    blurred: str | None
    sigma_px: float
    before: float
    after: float
    sigma_major_px: float | None = None
    sigma_minor_px: float | None = None
    angle_deg: float = 0.0
    at_search_end: bool = False
    #: the floor's difference after the round blur alone (``after`` is the applied one's)
    after_round: float | None = None

    def blur(self, image: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """``image`` blurred by the match's Gaussian, its sigmas times ``scale``."""
        if self.sigma_major_px is None:
            return cv2.GaussianBlur(image, (0, 0), self.sigma_px * scale)
        return cv2.filter2D(image, -1, blur_kernel(self.sigma_major_px * scale, self.sigma_minor_px * scale, self.angle_deg))

    def apply(self, reference: np.ndarray, view: np.ndarray, overlap: np.ndarray, scale: float = 1.0):
        """``(reference, view)`` with the match's blur applied to the one it names, its sigmas
        times ``scale`` (for views ``scale`` times as wide as those it was fitted on). The
        view, warped into the reference's frame, is blurred with the reference's pixels
        outside ``overlap`` (so that its edge does not blend in black) and zero there after."""
        if self.blurred is None:
            return reference, view
        if self.blurred == "reference":
            return self.blur(reference, scale), view
        filled = np.where(overlap[..., None] if view.ndim == 3 else overlap, view, reference)
        return reference, zero_outside(self.blur(filled, scale), overlap)

    def scaled(self, factor: float) -> SharpnessMatch:
        """The match with its widths times ``factor`` (in other pixels)."""
        def times(v):
            return None if v is None else v * factor

        return dataclasses.replace(self, sigma_px=self.sigma_px * factor, sigma_major_px=times(self.sigma_major_px),
                                   sigma_minor_px=times(self.sigma_minor_px))  # fmt: skip

    def describe(self) -> str:
        """The blur in words, for the log and the refusal."""
        least = "at least " if self.at_search_end else ""
        text = f"a Gaussian of {least}{self.sigma_px:.2f} px"
        if self.sigma_major_px is not None:
            text += (f" (applied as {self.sigma_major_px:.2f} px along {self.angle_deg:.0f} degrees from the image's x axis towards +y "
                     f"and {self.sigma_minor_px:.2f} px across, which matches the floors better)")  # fmt: skip
        return text


def refuse_blur(match: SharpnessMatch, max_blur_px: float, scale: float, *, names: tuple[str, str], key: str, why: str) -> None:
    """Refuse a sharpness match whose blur is wider than ``max_blur_px`` (in the match's
    pixels, ``scale`` times those at 640 wide, in which the message states it), or at least the
    widest searched: one photograph is too blurred for what the stage measures. ``names`` are
    the reference's and the view's files, ``key`` the setting, ``why`` what such a blur costs."""
    if match.blurred is None or (match.sigma_px <= max_blur_px and not match.at_search_end):
        return
    from pipeline.errors import InputFileError

    sharp, blurred = names if match.blurred == "reference" else names[::-1]
    round_blur = dataclasses.replace(match.scaled(1 / scale), sigma_major_px=None).describe()
    raise InputFileError(
        f"{blurred} is blurred: {sharp} must be blurred by {round_blur} (at 640 wide) to match it on the floor, beyond "
        f"{key} {max_blur_px / scale:g}: {why}. Take {blurred} again, in focus and with the camera still"
    )


#: a blur is used only where it lowers the floor's difference by at least this share. Two sharp
#: photographs gain 0-4 % (seeds 0-9 of the default world at 640 x 480, from 0.5 px: the warp's
#: own resampling blur; enlarged from 320 or 400 wide, 1-2 % from 0.75 px, which gave a false
#: blob); floor7 blurred by 0.7 px gains 13-18 %, by 1 px 20-25 %, by 2 px 31-34 %. Noise
#: counts too: blurring a view also averages its noise, and two sharp views with noise of 3-10
#: levels each get a blur of about 0.75 px (gaining 12-22 %), which did not change the objects
MIN_SHARPNESS_GAIN = 0.1

#: a round blur at least this wide (px at the search's resolution) has the longer Gaussians
#: tried even where it gains less than :data:`MIN_SHARPNESS_GAIN`: wider than the warp's own
#: 0.5-0.75 px, it is a blur of the view. An 11-px shake of floor7 with noise of 6 levels gained
#: 9 % with a round 1.25 px (8 objects for 5), 20 % with the longer one
MIN_LONGER_TRIAL_PX = 1.0

#: the widths (px at the search's resolution) of the floor's edge left out of the search: the
#: blur mixes the pixels beyond it in (the view's are the reference's there)
MAX_MARGIN_PX = 16


def _grey_onto(b: np.ndarray, a: np.ndarray, mask: np.ndarray, max_samples: int = 20_000) -> np.ndarray:
    """``b`` times the ratio of the two images' medians on ``mask``, plus the median of what is
    left: what remains of an exposure change (nothing after :func:`fit_exposure`; all of it
    with the exposure match off) would otherwise count as a difference no blur takes away,
    and the widest blur searched would look best for no reason. (Medians, not a least-squares
    line: the line's slope shrinks with the very blur being measured.)"""
    idx = np.flatnonzero(mask)
    idx = idx[np.linspace(0, len(idx) - 1, min(len(idx), max_samples)).astype(np.int64)]
    x, y = b.ravel()[idx], a.ravel()[idx]
    mx = float(np.median(x))
    gain = float(np.median(y)) / mx if mx > 0 else 1.0
    offset = float(np.median(y - gain * x))
    return (gain * b + offset).astype(np.float32)


class _Floors:
    """The two grey floors of a sharpness search at one resolution and their score."""

    def __init__(self, a: np.ndarray, b: np.ndarray, inner: np.ndarray, cap: float):
        self.a, self.b, self.inner, self.cap = a, b, inner, cap
        self.a_in, self.b_in = a[inner], b[inner]

    def score(self, which: str | None, kernel=None) -> float:
        """The floor's difference with ``which`` blurred by ``kernel`` (a sigma, or a kernel)."""
        def blurred(g):
            return cv2.GaussianBlur(g, (0, 0), kernel) if np.isscalar(kernel) else cv2.filter2D(g, -1, kernel)

        x = blurred(self.a)[self.inner] if which == "reference" else self.a_in
        y = blurred(self.b)[self.inner] if which == "view" else self.b_in
        return float(np.minimum(np.abs(x - y), self.cap).mean())


def _floors(reference, view, overlap, max_sigma_px: float, cap: float) -> _Floors | None:
    grey = [cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) if im.ndim == 3 else im for im in (reference, view)]
    a, b = (g.astype(np.float32) for g in grey)
    margin = min(int(np.ceil(3.0 * max_sigma_px)) + 1, MAX_MARGIN_PX)
    inner = cv2.erode(overlap.astype(np.uint8), np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)).astype(bool)
    if inner.sum() < 100:
        return None
    b = _grey_onto(b, a, inner)
    b = np.where(overlap, b, a)  # the view's edge blurred with the reference's floor, not black
    return _Floors(a, b, inner, cap)


def fit_sharpness(
    reference: np.ndarray,
    view: np.ndarray,
    overlap: np.ndarray,
    *,
    max_sigma_px: float,
    cap: float,
    step_px: float = 0.25,
    max_width: int = 640,
) -> SharpnessMatch:
    """The Gaussian blur of one of ``reference`` and ``view`` (uint8, one shape, ``view``
    warped into ``reference``'s frame and its exposure matched) that makes their floors most
    alike where they overlap.

    A photograph out of focus or shaken is blurred: its floor's edges (the grout, the tiles'
    texture) are spread over a few pixels, and in the difference with a sharp view of the same
    floor every edge stands out as an object would (the default world's floor7 blurred by a
    Gaussian of 1.5 px gave 6 objects for 5, of 3 px 9). Blurring the sharper view by as much
    takes the edges out again. The blur is the one, of both views and of standard deviations
    ``step_px`` apart up to ``max_sigma_px``, that minimises the mean of
    ``min(|grey difference|, cap)`` over the overlap away from its edge: ``cap`` (the
    clean-up's threshold) keeps the objects and their ghosts, which no blur lays onto the
    floor, from weighing more than a floor pixel far off. A coarse search (twice the step) is
    refined by a step either side. The warp's own resampling blurs the warped view a little,
    so two sharp photographs would give the reference a small blur (about 0.5 px on the default
    world), which lowers their floor's difference by a few percent: a blur is used only where
    it lowers it by :data:`MIN_SHARPNESS_GAIN` or more (``blurred`` is ``None`` otherwise), or
    where it is the widest searched (``at_search_end``: a photograph blurred far beyond it,
    whose floor no blur in the range makes alike, is still told). The share is that of the
    better of the round and the longer Gaussian (below).

    A shake blurs along one direction, and the warp's foreshortening makes even a round blur
    of floor7 longer across the floor's depth. Where a round blur gains the share, or is at
    least :data:`MIN_LONGER_TRIAL_PX` wide, Gaussians longer along one of 12 directions (15 degrees apart; 1.25 to 3 times its width along, 0.5 px or
    half its width across) are tried as well, on views halved again, and the best is applied
    where it makes the floors more alike at the search's resolution than the round one: a
    13-px shake of floor7 (a box of 3.75 px standard deviation) was matched by a round 1.25 px
    and left a sixth object, a 20-px one nine. ``sigma_px`` stays the round blur's width,
    which the refusal of too blurred a view compares.

    Views wider than ``max_width`` are shrunk to it (area averaging) for the search, which
    blurs both alike and so leaves the blur between them as it was, in the smaller pixels;
    ``sigma_px`` and ``max_sigma_px`` are in ``reference``'s own pixels, and ``step_px`` in
    the shrunk ones. The longer Gaussians are at most ``max_sigma_px`` long. (The search costs
    0.08 s on two sharp views and 0.35 s where a blur is found, at 640 or 1280 wide.) Large
    blurs are found a little narrow: 3 px as 2.75, 4 as 3.75, 5 as 4.5 (the default world's
    floor7)."""
    h, w = reference.shape[:2]
    grow = max(1.0, w / max_width)
    if grow > 1.0:
        reference, view = (shrink_to_width(im, max_width) for im in (reference, view))
        overlap = shrink_to_width(overlap.view(np.uint8), max_width, nearest=True).astype(bool)
        max_sigma_px /= grow
    floors = _floors(reference, view, overlap, max_sigma_px, cap)
    if floors is None:
        return SharpnessMatch(None, 0.0, 0.0, 0.0)
    before = floors.score(None)
    best = (before, None, 0.0)
    coarse = 2.0 * step_px
    top = coarse * int(np.floor(max_sigma_px / coarse + 1e-9))
    if top <= 0:  # no blur of the search's step fits under max_sigma_px
        return SharpnessMatch(None, 0.0, before, before)
    for which in ("reference", "view"):
        tried = {}
        for k in range(1, int(round(top / coarse)) + 1):
            tried[k * coarse] = floors.score(which, k * coarse)
        s0 = min(tried, key=tried.get)
        for s in (s0 - step_px, s0 + step_px):
            if step_px <= s <= max_sigma_px + 1e-9:
                tried[s] = floors.score(which, s)
        s1 = min(tried, key=tried.get)
        if tried[s1] < best[0]:
            best = (tried[s1], which, s1)
    after, which, sigma = best
    if which is None:
        return SharpnessMatch(None, 0.0, before, before)
    if sigma >= top - 1e-9:
        return SharpnessMatch(which, float(sigma), before, after, at_search_end=True, after_round=after).scaled(grow)
    match = SharpnessMatch(which, float(sigma), before, after, after_round=after)
    if after <= before * (1.0 - MIN_SHARPNESS_GAIN) or sigma >= MIN_LONGER_TRIAL_PX:
        long = _longer_blur(reference, view, overlap, which, sigma, max_sigma_px, cap)
        if long is not None:
            major, minor, angle = long
            after_long = floors.score(which, blur_kernel(major, minor, angle))
            if after_long < after:
                match = SharpnessMatch(which, float(sigma), before, after_long, sigma_major_px=float(major),
                                       sigma_minor_px=float(minor), angle_deg=float(angle), after_round=after)  # fmt: skip
    if match.after > before * (1.0 - MIN_SHARPNESS_GAIN):
        return SharpnessMatch(None, 0.0, before, before)
    return match.scaled(grow)


def _longer_blur(reference, view, overlap, which: str, sigma: float, max_sigma_px: float, cap: float):
    """The Gaussian longer along one direction that best matches the floors (:func:`fit_sharpness`),
    ``(major, minor, angle_deg)`` in the given views' pixels, where it matches them better
    than the round one of ``sigma``; ``None`` otherwise. Searched on the views halved."""
    half = max(1, reference.shape[1] // 2)
    small = [shrink_to_width(im, half) for im in (reference, view)]
    ov = shrink_to_width(overlap.view(np.uint8), half, nearest=True).astype(bool)
    s = half / reference.shape[1]
    floors = _floors(small[0], small[1], ov, max_sigma_px * s, cap)
    if floors is None:
        return None
    round_score = floors.score(which, blur_kernel(sigma * s, sigma * s, 0.0))
    best = (round_score, None)
    majors = [f * sigma for f in (1.25, 1.5, 2.0, 2.5, 3.0) if f * sigma <= max_sigma_px + 1e-9]
    minors = sorted({min(0.5, sigma), 0.5 * sigma})
    for angle in range(0, 180, 15):
        for major in majors:
            for minor in minors:
                sc = floors.score(which, blur_kernel(major * s, minor * s, float(angle)))
                if sc < best[0]:
                    best = (sc, (major, minor, float(angle)))
    return best[1]


def matched_on_reference(reference: np.ndarray, view: np.ndarray, H_ref_from_view: np.ndarray, *, max_width: int,
                         max_samples: int = 20_000):  # fmt: skip
    """Both views shrunk to at most ``max_width`` wide, and ``view`` warped into
    ``reference``'s frame by ``H_ref_from_view`` with its exposure matched on their overlap
    (:func:`fit_exposure` on ``max_samples`` pixels; none where they overlap on fewer than 100):
    ``(S_ref, reference, matched, overlap)``, ``S_ref`` the scaling from the reference's pixels
    to the shrunk ones."""
    sizes = []
    for image in (reference, view):
        h, w = image.shape[:2]
        ws, hs = working_size(w, h, max_width)
        sizes.append((pixel_scaling(ws / w, hs / h), shrink_to_width(image, max_width)))
    (S_ref, reference), (S_view, view) = sizes
    H_ref_from_view = S_ref @ H_ref_from_view @ np.linalg.inv(S_view)
    warped, overlap = warp_to_canvas(view, H_ref_from_view, Canvas(width=reference.shape[1], height=reference.shape[0]))
    if overlap.sum() >= 100:
        warped = zero_outside(fit_exposure(warped, reference, overlap, max_samples=max_samples).apply(warped), overlap)
    return S_ref, reference, warped, overlap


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
    return alignment(reference, view, H_ref_from_view, max_width=max_width)[0]


def alignment(reference: np.ndarray, view: np.ndarray, H_ref_from_view: np.ndarray, *, max_width: int = 320) -> tuple[float, float, float]:
    """:func:`alignment_difference`, the share of ``reference`` the warped view covers, and the
    reference's mean brightness there (its largest channel, 8-bit levels): what the
    difference is to be read against, since a dim photograph's differences are all smaller.
    ``(inf, share, the whole reference's brightness)`` on fewer than 100 pixels."""
    _, reference, matched, overlap = matched_on_reference(reference, view, H_ref_from_view, max_width=max_width, max_samples=5_000)
    share = float(overlap.mean())
    largest_ref = reference.max(axis=2) if reference.ndim == 3 else reference
    if overlap.sum() < 100:
        return float("inf"), share, float(largest_ref.mean())
    diff = cv2.absdiff(matched, reference)
    largest = diff.max(axis=2) if diff.ndim == 3 else diff
    return float(np.median(largest[overlap])), share, float(largest_ref[overlap].mean())
