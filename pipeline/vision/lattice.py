"""The tile lattice of a photographed floor: the grout lines, their two vanishing points, and
the homography that maps them onto a square grid (seed 000 §2.3.1 without clicks).

A floor of square tiles is two families of equally spaced parallel lines. In the image each
family meets at a vanishing point, and the line through the two vanishing points (the floor's
horizon) is what a projective rectification must send to infinity; after it, each family's lines
are parallel and equally spaced, which numbers them. The homography is then fitted to every
grout point at once: a point of line ``i`` of the first family has world ``X = i`` tiles, one
of line ``j`` of the second ``Y = j``. The steps:

1. line segments (OpenCV's LSD, Grompone von Gioi et al. 2012) longer than a fraction of the
   image diagonal;
2. the two vanishing points by RANSAC on pairs of segments (the consensus: segments pointing
   at the point within ``vp_tol_deg``), refined by least squares on the inliers;
3. the horizon's affine rectification, the spacing of each family's lines (the longest period
   that explains their offsets, searched as the peak of their phase coherence), and their
   numbers from the gaps between consecutive lines;
4. the grout's centre line across each segment (the extremum of the grey-level profile across
   it, to a fraction of a pixel: LSD finds the grout's edges, half a grout width off its
   centre);
5. a linear fit of the lattice homography (Hartley-normalised), then the maximum-likelihood fit
   (the points' image distances to their lines, with a robust loss), the lines renumbered from
   it once.

Convention
----------
Image points ``(x, y)`` = (column, row). Lattice coordinates ``(i, j)`` in tiles, ``i`` growing
to the image's right and ``j`` away from the camera (up the image) where the floor is seen from
above, ``(0, 0)`` the visible corner nearest the bottom centre of the image; ``x_lattice ~
H_lattice_from_img @ x_img``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.common.camera import px_scale
from pipeline.common.projective import normalization_transform
from pipeline.errors import DegenerateGeometryError


class LatticeNotFoundError(DegenerateGeometryError):
    """No tile lattice could be found in the image, with the counts found and needed."""


@dataclass(frozen=True)
class LatticeSettings:
    """The search's settings: the ``correspondences.lattice`` config section
    (:class:`pipeline.stages.correspondences.TileLatticeConfig`, where each is explained and has
    its default), pixel sizes at 640 wide."""

    min_segment_frac: float
    vp_tol_deg: float
    vp_tol_px: float
    min_lines: int
    min_grout_contrast: float
    max_rms_px: float
    max_shape_error: float
    ransac_iterations: int = 2000
    #: the RANSAC's random draws (fixed: the same photograph gives the same lattice)
    seed: int = 0


@dataclass(frozen=True)
class Lattice:
    """The lattice homography (image -> tiles), the visible tile corners ``xy`` with their
    indices ``ij``, and what the fit was made of."""

    H: np.ndarray
    xy: np.ndarray
    ij: np.ndarray
    rms_px: float
    n_points: int
    n_lines: tuple[int, int]
    n_segments: tuple[int, int]
    grout: str
    #: the tiles' shape through the fitted grid: how far from square they are at the focal
    #: length that makes them most square (0 for squares), and that focal length (px)
    shape_error: float = 0.0
    focal_px: float = float("nan")


def _apply(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = np.column_stack([p, np.ones(len(p))]) @ H.T
    return q[:, :2] / q[:, 2:]


def line_segments(gray: np.ndarray, min_length: float, quant: float = 1.0) -> np.ndarray:
    """``(N, 4)`` segments ``x1, y1, x2, y2`` at least ``min_length`` pixels long (LSD; ``quant``
    bounds the gradient's quantisation error: 1 instead of LSD's 2 finds faint grout)."""
    found = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, quant=quant).detect(gray)[0]
    if found is None:
        return np.zeros((0, 4))
    s = found.reshape(-1, 4).astype(np.float64)
    return s[np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]) >= min_length]


def _lines(s: np.ndarray) -> np.ndarray:
    p = np.column_stack([s[:, :2], np.ones(len(s))])
    q = np.column_stack([s[:, 2:], np.ones(len(s))])
    line = np.cross(p, q)
    return line / np.linalg.norm(line[:, :2], axis=1, keepdims=True)


def _pointing_errors(s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far each segment of ``s`` is from pointing at each homogeneous point of ``v``
    ``(M, 3)`` (possibly at infinity): the angle (degrees) between the segment and the direction
    from its midpoint to the point, and the distance (px) of its endpoints from that line;
    both ``(M, N)``."""
    mid = 0.5 * (s[:, :2] + s[:, 2:])
    d = s[:, 2:] - s[:, :2]
    half = 0.5 * np.linalg.norm(d, axis=1)
    d /= 2 * half[:, None]
    to = v[:, None, :2] - v[:, None, 2:] * mid[None]
    to /= np.maximum(np.linalg.norm(to, axis=2, keepdims=True), 1e-300)
    cos = np.clip(np.abs(np.sum(d[None] * to, axis=2)), 0.0, 1.0)
    return np.degrees(np.arccos(cos)), half[None] * np.sqrt(1.0 - cos**2)


def points_at(s: np.ndarray, v: np.ndarray, tol_deg: float, tol_px: float) -> np.ndarray:
    """Which segments point at the (homogeneous, possibly infinite) point ``v``: within
    ``tol_deg``, or with their endpoints within ``tol_px`` of the line from their midpoint to it
    (a short segment's direction is only known to a few degrees)."""
    deg, px = _pointing_errors(s, np.asarray(v, float)[None])
    return (deg[0] <= tol_deg) | (px[0] <= tol_px)


def vanishing_point(s: np.ndarray, weight: np.ndarray, rng, tol_deg: float, tol_px: float, iterations: int):
    """``(v, inliers)``: the point most of ``s`` (by ``weight``) point at, by RANSAC on pairs
    (drawn in proportion to ``weight``, all hypotheses scored at once), refined as the
    least-squares point of the inliers' lines."""
    lines = _lines(s)
    pairs = np.array([rng.choice(len(s), 2, replace=False, p=weight / weight.sum()) for _ in range(iterations)])
    v = np.cross(lines[pairs[:, 0]], lines[pairs[:, 1]])
    v = v[np.linalg.norm(v, axis=1) > 0]
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    best = np.zeros(len(s), bool)
    for chunk in range(0, len(v), 256):  # bounded memory for many segments
        deg, px = _pointing_errors(s, v[chunk : chunk + 256])
        inl = (deg <= tol_deg) | (px <= tol_px)
        scores = inl.astype(float) @ weight
        k = int(np.argmax(scores))
        if scores[k] > weight[best].sum():
            best = inl[k]
    vp = np.linalg.svd(lines[best] * weight[best, None], full_matrices=False)[2][-1]
    return vp, points_at(s, vp, tol_deg, tol_px)


def line_period(offsets: np.ndarray, n: int = 6000) -> float:
    """The spacing of lines at ``offsets`` (one per segment): the longest period, up to half
    their span (a family has at least three lines), whose phase coherence ``|mean exp(2 pi i o /
    d)|`` is within 80 % of the best (every divisor of the true spacing is as coherent; a
    multiple of it is not). Every segment counts once: weighting by length would let the long
    segments near the camera, a few lines, decide."""
    span = float(offsets.max() - offsets.min())
    ds = np.geomspace(span / 100.0, span / 2.0, n)
    z = np.abs(np.exp(2j * np.pi * offsets[None] / ds[:, None]).mean(axis=1))
    return float(ds[z >= 0.8 * z.max()].max())


def number_lines(offsets: np.ndarray, spacing: float) -> np.ndarray:
    """Line numbers of segments at ``offsets``: segments within 0.3 spacings of the previous
    one are one line, and consecutive lines are as many numbers apart as the spacings between
    them (so a missing line leaves a gap, and a slow drift of the spacing does not add up)."""
    order = np.argsort(offsets)
    groups = [[order[0]]]
    for a in order[1:]:
        if offsets[a] - offsets[groups[-1][-1]] > 0.3 * spacing:
            groups.append([])
        groups[-1].append(a)
    k = np.zeros(len(offsets), int)
    number, previous = 0, None
    for g in groups:
        mean = float(np.mean(offsets[g]))
        if previous is not None:
            number += max(1, int(round((mean - previous) / spacing)))
        k[g] = number
        previous = mean
    return k


def _samples(s: np.ndarray, step: float):
    """Points every ``step`` px along each segment, with the segment's unit normal and index."""
    pts, nrm, idx = [], [], []
    for n, seg in enumerate(s):
        d = seg[2:] - seg[:2]
        length = float(np.linalg.norm(d))
        m = max(2, int(length / step))
        t = np.linspace(0.0, 1.0, m)[:, None]
        pts.append(seg[:2] * (1 - t) + seg[2:] * t)
        nrm.append(np.tile([-d[1] / length, d[0] / length], (m, 1)))
        idx.append(np.full(m, n))
    return np.vstack(pts), np.vstack(nrm), np.concatenate(idx)


def grout_centres(gray: np.ndarray, pts: np.ndarray, nrm: np.ndarray, radius: float, min_contrast: float):
    """The grout's centre across each point (along its normal, within ``radius``), as the
    extremum of the smoothed grey-level profile (sub-pixel by a parabola), the grout's polarity
    (``dark`` or ``light``, by the majority of the profiles) and which points have a clear one."""
    g = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 0.7)
    step = 0.25
    t = np.arange(-radius, radius + 1e-9, step)
    P = pts[:, None, :] + t[None, :, None] * nrm[:, None, :]
    prof = cv2.remap(g, P[..., 0].astype(np.float32), P[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.float64)  # fmt: skip
    dev = prof - np.median(prof, axis=1, keepdims=True)
    dark = -np.sum(dev.min(axis=1)) > np.sum(dev.max(axis=1))
    sd = -dev if dark else dev
    j = np.argmax(sd, axis=1)
    inside = (j > 0) & (j < len(t) - 1)
    j = np.clip(j, 1, len(t) - 2)
    rows = np.arange(len(j))
    a, b, c = sd[rows, j - 1], sd[rows, j], sd[rows, j + 1]
    den = a - 2 * b + c
    off = np.where(np.abs(den) > 1e-12, 0.5 * (a - c) / np.where(den == 0, 1, den), 0.0)
    centres = pts + (t[j] + np.clip(off, -0.5, 0.5) * step)[:, None] * nrm
    return centres, "dark" if dark else "light", inside & (b >= min_contrast)


def fit_lattice_linear(pts: np.ndarray, first: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``H`` (image -> tiles) with ``X = k`` on the points of the first family and ``Y = k`` on
    the others, in the least-squares algebraic sense (``h1 . p - k h3 . p = 0``), normalised."""
    T = normalization_transform(pts)
    q = np.column_stack([pts, np.ones(len(pts))]) @ T.T
    A = np.zeros((len(q), 9))
    A[first, 0:3] = q[first]
    A[~first, 3:6] = q[~first]
    A[:, 6:9] = -k[:, None] * q
    H = np.linalg.svd(A, full_matrices=False)[2][-1].reshape(3, 3) @ T
    return H / np.linalg.norm(H)


def line_distances(H: np.ndarray, pts: np.ndarray, first: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Image distance (px) of each point from its lattice line (``X = k`` or ``Y = k`` mapped
    into the image by ``H^T``)."""
    n = len(pts)
    Lw = np.where(first[:, None], np.column_stack([np.ones(n), np.zeros(n), -k]), np.column_stack([np.zeros(n), np.ones(n), -k]))
    li = Lw @ H
    return np.sum(li * np.column_stack([pts, np.ones(n)]), axis=1) / np.linalg.norm(li[:, :2], axis=1)


def fit_lattice(pts: np.ndarray, first: np.ndarray, k: np.ndarray, scale_px: float) -> np.ndarray:
    """The linear fit refined by least squares on the image distances (SciPy, soft-L1 loss of
    scale ``scale_px``, so that a stray segment does not pull the lattice)."""
    from scipy.optimize import least_squares

    H0 = fit_lattice_linear(pts, first, k)
    sol = least_squares(lambda h: line_distances(h.reshape(3, 3), pts, first, k), H0.ravel(), loss="soft_l1", f_scale=scale_px)
    H = sol.x.reshape(3, 3)
    return H / np.linalg.norm(H)


#: the eight symmetries of a square grid (signed permutations), the identity first
_SYMMETRIES = [np.array(m, float) for m in (
    [[1, 0], [0, 1]], [[-1, 0], [0, 1]], [[1, 0], [0, -1]], [[-1, 0], [0, -1]],
    [[0, 1], [1, 0]], [[0, -1], [1, 0]], [[0, 1], [-1, 0]], [[0, -1], [-1, 0]],
)]  # fmt: skip


def _jacobian(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = H @ np.array([p[0], p[1], 1.0])
    return (H[:2, :2] * q[2] - np.outer(q[:2], H[2, :2])) / q[2] ** 2


def orient(H: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """``H`` composed with the grid symmetry that makes lattice ``i`` grow to the image's right
    and ``j`` up the image at ``anchor``, and shifted so that the corner nearest it is ``(0, 0)``."""
    J = _jacobian(H, anchor)
    right, up = J @ np.array([1.0, 0.0]), J @ np.array([0.0, -1.0])
    S = max(_SYMMETRIES, key=lambda m: (m @ right)[0] / np.linalg.norm(right) + (m @ up)[1] / np.linalg.norm(up))
    G = np.eye(3)
    G[:2, :2] = S
    H2 = G @ H
    i0, j0 = np.round(_apply(H2, anchor[None])[0])
    T = np.array([[1.0, 0.0, -i0], [0.0, 1.0, -j0], [0.0, 0.0, 1.0]])
    return T @ H2


def _families(s, weight, settings: LatticeSettings, rng, px: float):
    tol_px = settings.vp_tol_px * px
    v1, in1 = vanishing_point(s, weight, rng, settings.vp_tol_deg, tol_px, settings.ransac_iterations)
    rest = np.nonzero(~in1)[0]
    if len(rest) < 2:
        raise LatticeNotFoundError(f"every line segment points at one vanishing point ({in1.sum()} segments); a tile lattice has two families of lines")
    v2, in2r = vanishing_point(s[rest], weight[rest], rng, settings.vp_tol_deg, tol_px, settings.ransac_iterations)
    in2 = np.zeros(len(s), bool)
    in2[rest[in2r]] = True
    return (v1, in1), (v2, in2)


def find_tile_lattice(image: np.ndarray, settings: LatticeSettings) -> Lattice:
    """The tile lattice of a floor photograph (see the module's description).

    Raises
    ------
    LatticeNotFoundError
        Too few grout lines in either family, no clear spacing, or a lattice that does not
        fit its own grout points, with the counts found and needed.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    h, w = gray.shape
    px = px_scale(w)
    s = line_segments(gray, settings.min_segment_frac * np.hypot(w, h))
    need = 2 * settings.min_lines
    if len(s) < need:
        raise LatticeNotFoundError(f"{len(s)} straight line segments found, at least {need} (grout lines) needed")
    rng = np.random.default_rng(settings.seed)
    length = np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1])
    (v1, in1), (v2, in2) = _families(s, length, settings, rng, px)
    horizon = np.cross(v1, v2)
    horizon /= horizon @ np.array([w / 2.0, h / 2.0, 1.0]) or 1.0
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], horizon])
    mid = 0.5 * (s[:, :2] + s[:, 2:])
    below = np.column_stack([mid, np.ones(len(s))]) @ horizon > 0  # the floor's side of its horizon
    if not below.any():
        below = ~below
    pts, first, k, families = [], [], [], []
    for n, (v, inl) in enumerate(((v1, in1), (v2, in2))):
        sel = inl & below
        d = A @ v
        d = d[:2] / (np.linalg.norm(d[:2]) or 1.0)
        offsets = _apply(A, mid[sel]) @ np.array([-d[1], d[0]])
        if sel.sum() < settings.min_lines:
            raise LatticeNotFoundError(
                f"{sel.sum()} segments in one family of grout lines, at least {settings.min_lines} lines needed "
                f"(segments found: {in1.sum()} and {in2.sum()} per vanishing point)"
            )
        numbers = number_lines(offsets, line_period(offsets))
        n_lines = len(np.unique(numbers))
        if n_lines < settings.min_lines:
            raise LatticeNotFoundError(f"{n_lines} grout lines in one family, at least {settings.min_lines} needed")
        families.append((int(sel.sum()), n_lines))
        p, nr, idx = _samples(s[sel], 3.0 * px)
        pts.append((p, nr))
        first.append(np.full(len(p), n == 0))
        k.append(numbers[idx].astype(float))
    p = np.vstack([a for a, _ in pts])
    nr = np.vstack([b for _, b in pts])
    first, k = np.concatenate(first), np.concatenate(k)
    centres, grout, clear = grout_centres(gray, p, nr, max(4.0, 6.0 * px), settings.min_grout_contrast)
    p, first, k = centres[clear], first[clear], k[clear]
    if len(p) < 8:
        raise LatticeNotFoundError(f"{len(p)} grout points with a clear centre line, at least 8 needed")
    H = fit_lattice(p, first, k, px)
    # renumber every point from the fitted lattice once, drop those between lines, refit
    lat = _apply(H, p)
    coord = np.where(first, lat[:, 0], lat[:, 1])
    k = np.round(coord)
    keep = np.abs(coord - k) < 0.15
    p, first, k = p[keep], first[keep], k[keep]
    H = fit_lattice(p, first, k, px)
    dist = line_distances(H, p, first, k)
    rms = float(np.sqrt(np.mean(dist**2)))
    if rms > settings.max_rms_px * px:
        raise LatticeNotFoundError(
            f"the tile lattice fits its {len(p)} grout points with an RMS of {rms:.2f} px, more than {settings.max_rms_px * px:.2f}; "
            "the lines found are not one grid of square tiles"
        )
    shape, focal = tile_shape_error(H, (w, h))
    if shape > settings.max_shape_error:
        raise LatticeNotFoundError(
            f"the grid's tiles are not square: {100 * shape:.0f} % off at the focal length that makes them most square "
            f"({focal:.0f} px), more than {100 * settings.max_shape_error:.0f} % (rectangular tiles, offset rows, or every "
            "other grout line missed)"
        )
    lowest = p[np.argsort(p[:, 1])[-max(1, len(p) // 10):]]
    H = orient(H, np.array([np.median(lowest[:, 0]), np.median(lowest[:, 1])]))
    lat = _apply(H, p)
    xy, ij = visible_corners(H, lat, first, (w, h))
    return Lattice(H, xy, ij, rms, len(p), (families[0][1], families[1][1]), (families[0][0], families[1][0]), grout, shape, focal)


def tile_shape_error(H: np.ndarray, size) -> tuple[float, float]:
    """``(error, focal_px)``: how far the grid's tiles are from squares when the camera has
    square pixels, its principal point at the image centre and the focal length (searched from
    0.2 to 25 image widths, the calibration's plausible range) that makes them most square; the
    error is the larger of the sides' relative difference and the cosine of their angle. A
    homography maps any grid of parallelograms onto a square grid, so only the camera can tell
    squares from rectangles: the image of the absolute conic ``diag(1/f^2, 1/f^2, 1)`` in centred
    pixels measures the two tile directions ``g1, g2`` (the columns of ``H^-1``)."""
    w, h = size
    G = np.linalg.inv(H)
    G = np.array([[1.0, 0.0, -w / 2.0], [0.0, 1.0, -h / 2.0], [0.0, 0.0, 1.0]]) @ G
    g1, g2 = G[:, 0], G[:, 1]
    f = np.geomspace(0.2 * w, 25.0 * w, 600)
    a = 1.0 / f**2

    def dot(u, v):
        return a * (u[0] * v[0] + u[1] * v[1]) + u[2] * v[2]

    l1, l2 = np.sqrt(dot(g1, g1)), np.sqrt(dot(g2, g2))
    err = np.maximum(np.abs(l1 / l2 - 1.0), np.abs(dot(g1, g2)) / (l1 * l2))
    k = int(np.argmin(err))
    return float(err[k]), float(f[k])


def visible_corners(H: np.ndarray, lat: np.ndarray, first: np.ndarray, size) -> tuple[np.ndarray, np.ndarray]:
    """The lattice corners ``(i, j)`` inside the image where both their lines were seen within
    half a tile of them (so not under an object nor off the floor), and their pixels."""
    i_line = np.round(np.where(first, lat[:, 0], lat[:, 1])).astype(int)
    along = np.where(first, lat[:, 1], lat[:, 0])
    seen = {}
    for f, line, a in zip(first, i_line, along):
        seen.setdefault((bool(f), int(line)), []).append(a)
    seen = {key: np.asarray(v) for key, v in seen.items()}
    xs = sorted(line for f, line in seen if f)
    ys = sorted(line for f, line in seen if not f)
    Hinv = np.linalg.inv(H)
    xy, ij = [], []
    for i in xs:
        for j in ys:
            if np.any(np.abs(seen[(True, i)] - j) <= 0.5) and np.any(np.abs(seen[(False, j)] - i) <= 0.5):
                q = _apply(Hinv, np.array([[i, j]], float))[0]
                if 0 <= q[0] <= size[0] - 1 and 0 <= q[1] <= size[1] - 1:
                    xy.append(q)
                    ij.append((i, j))
    return np.asarray(xy, float).reshape(-1, 2), np.asarray(ij, int).reshape(-1, 2)


def similarity_onto(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, float]:
    """``(S, rms)``: the similarity (rotation, uniform scale, translation, and a mirror where
    that fits better) taking the points ``src`` ``(N, 2)`` onto ``dst`` by least squares, and
    its RMS residual. Lattice coordinates are tiles with an arbitrary orientation and handedness;
    a board's corners on the floor give the metric frame they sit in."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    best = None
    for mirror in (1.0, -1.0):
        u, v = src[:, 0], mirror * src[:, 1]
        n = len(src)
        A = np.zeros((2 * n, 4))
        A[0::2] = np.column_stack([u, -v, np.ones(n), np.zeros(n)])
        A[1::2] = np.column_stack([v, u, np.zeros(n), np.ones(n)])
        (a, b, tx, ty), *_ = np.linalg.lstsq(A, dst.ravel(), rcond=None)
        S = np.array([[a, -b, tx], [b, a, ty], [0.0, 0.0, 1.0]]) @ np.diag([1.0, mirror, 1.0])
        res = float(np.sqrt(np.mean(np.sum((_apply(S, src) - dst) ** 2, axis=1))))
        if best is None or res < best[1]:
            best = (S, res)
    return best
