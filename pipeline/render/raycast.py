"""A small ray caster: a scene of textured primitives seen by a pinhole camera.

Each pixel is supersampled on a regular ``s x s`` grid; each sample's ray is intersected with
every primitive, the nearest hit is shaded (ambient plus one point light with hard shadows), and
the camera adds exposure, vignetting, the sRGB transfer curve and Gaussian sensor noise. The
result is deterministic for a given scene, camera and seed.

Primitives implement ``intersect(origins, dirs) -> (t, normals)`` with ``t = inf`` on a miss,
and ``albedo(points) -> (N, 3)`` linear RGB. New solids (boxes, cylinders, boards, sheets) plug in
without touching the renderer.

Convention
----------
World metres, ``z`` up; cameras as in :mod:`pipeline.camera`; images are ``(rows, cols, 3)``
uint8 **RGB**.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Protocol

import numpy as np

from pipeline.common.camera import LENS_ROUND_TRIP_TOL_PX, PinholeCamera, round_trip_px, undistort_pixels
from pipeline.common.colour import linear_to_srgb, srgb_to_linear

_EPS = 1e-7


class Primitive(Protocol):
    name: str

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances ``(N,)`` (``inf`` on a miss) and normals ``(N, 3)`` facing the rays; the
        normals may be a read-only broadcast of one row."""
        ...

    def albedo(self, points: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class TexturedPlane:
    """A plane through ``origin`` spanned by orthonormal ``u_axis``, ``v_axis``.

    ``texture(u, v) -> (..., 3)`` gives linear albedo at plane coordinates (metres along the
    axes). ``extent = (u0, u1, v0, v1)`` bounds it to a rectangle; ``None`` leaves it infinite.
    The normal is ``u_axis x v_axis``; the plane is visible from both sides.
    """

    name: str
    origin: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    v_axis: tuple[float, float, float]
    texture: Callable[[np.ndarray, np.ndarray], np.ndarray]
    extent: tuple[float, float, float, float] | None = None

    @cached_property
    def _axes(self):
        """Origin, axes and normal ``u x v`` as float arrays, computed once (read, never written)."""
        o = np.asarray(self.origin, dtype=np.float64)
        u = np.asarray(self.u_axis, dtype=np.float64)
        v = np.asarray(self.v_axis, dtype=np.float64)
        return o, u, v, np.cross(u, v)

    def plane_coords(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o, u, v, _ = self._axes
        d = points - o
        return d @ u, d @ v

    def intersect(self, origins, dirs):
        o, u, v, n = self._axes
        denom = dirs @ n
        if origins.ndim == 2 and origins.strides[0] == 0 and len(origins):
            # one origin for every ray (a camera's, broadcast): its distance to the plane once
            # (exact for an axis-aligned plane; for a tilted one within the last bit of the
            # matrix product it replaces)
            d = o - origins[0]
            num = np.full(len(origins), (d[0] * n[0] + d[1] * n[1]) + d[2] * n[2])
        else:
            num = (o - origins) @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / denom
        t = np.where((np.abs(denom) > 1e-12) & (t > _EPS), t, np.inf)
        if self.extent is not None:
            hit = origins + np.where(np.isfinite(t), t, 0.0)[:, None] * dirs
            pu, pv = self.plane_coords(hit)
            u0, u1, v0, v1 = self.extent
            inside = (pu >= u0) & (pu <= u1) & (pv >= v0) & (pv <= v1)
            t = np.where(inside, t, np.inf)
        # face the normal toward the ray (a sign of exactly 1 or -1: the same values as negating);
        # every ray from one side (a camera's, the floor's shadow rays) shares one read-only row
        if len(denom) and denom.max() <= 0:
            return t, np.broadcast_to(n, (len(denom), 3))
        if len(denom) and denom.min() > 0:
            return t, np.broadcast_to(-n, (len(denom), 3))
        sign = np.where(denom > 0, -1.0, 1.0)
        return t, sign[:, None] * n

    def albedo(self, points):
        pu, pv = self.plane_coords(points)
        return self.texture(pu, pv)

    def corners(self) -> np.ndarray | None:
        """The four corners of a bounded plane ``(4, 3)``; ``None`` for an infinite one."""
        if self.extent is None:
            return None
        o, u, v, _ = self._axes
        u0, u1, v0, v1 = self.extent
        return np.array([o + a * u + b * v for a in (u0, u1) for b in (v0, v1)])


@dataclass(frozen=True)
class PointLight:
    position: tuple[float, float, float]
    #: radiance scale: a surface facing the light at distance 1 m receives this much
    intensity: float = 3.0


@dataclass(frozen=True)
class Scene:
    primitives: tuple
    light: PointLight
    ambient: float = 0.35
    background_srgb: tuple[float, float, float] = (0.85, 0.86, 0.88)
    shadows: bool = True


@dataclass(frozen=True)
class SensorModel:
    """Camera response applied after shading."""

    exposure: float = 1.0
    #: relative fall-off at the image corner (0 = none); modelled as ``1 - v r^2``
    vignetting: float = 0.0
    #: standard deviation of additive noise, in 8-bit digital numbers
    noise_sigma: float = 1.5
    supersample: int = 3
    #: pixels whose base samples disagree by more than ``edge_threshold`` (linear radiance) are
    #: sampled again on an ``edge_supersample`` grid: edges (grout lines, object outlines) get
    #: accurate coverage without paying for it on flat areas. 0 = off.
    edge_supersample: int = 4
    edge_threshold: float = 0.02
    #: the same for the pixels a calibration board changes (its squares, its shadow), rendered
    #: over the view's backdrop: 6 x 6, because the calibration locates the board's corners to
    #: a few hundredths of a pixel. At 4 x 4 its projection differed from the true camera's by
    #: 1.25 px RMS against 0.64 px (benchmarks/README.md); the floor views' measurements did not
    #: change, and they take a quarter less time at 4 x 4.
    board_edge_supersample: int = 6


def _nearest_hit(primitives, origins, dirs, candidates=None):
    """Nearest hit per ray: distance, primitive index (-1: none) and normal. ``candidates[k]``,
    where given, is a boolean mask of the rays that may hit primitive ``k`` (the others
    certainly miss it); only those are intersected with it, which gives the same hits."""
    best_t = np.full(len(origins), np.inf)
    best_k = np.full(len(origins), -1, dtype=np.int64)
    best_n = np.zeros_like(dirs)
    for k, prim in enumerate(primitives):
        mask = None if candidates is None else candidates[k]
        if mask is None:
            t, n = prim.intersect(origins, dirs)
            closer = t < best_t
            best_t = np.where(closer, t, best_t)
            best_k = np.where(closer, k, best_k)
            best_n = np.where(closer[:, None], n, best_n)
            continue
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            continue
        # rays from one origin (a camera's) stay a broadcast of it: nothing to gather
        sub = np.broadcast_to(origins[0], (len(idx), 3)) if origins.strides[0] == 0 else origins[idx]
        t, n = prim.intersect(sub, dirs[idx])
        closer = t < best_t[idx]
        hit = idx[closer]
        best_t[hit] = t[closer]
        best_k[hit] = k
        best_n[hit] = n[closer]
    return best_t, best_k, best_n


def _corners(prim) -> np.ndarray | None:
    """A bounded primitive's bounding corners, ``None`` for an unbounded one (the floor)."""
    corners = getattr(prim, "corners", None)
    return None if corners is None else corners()


def _inside_rect(xy: np.ndarray, pts: np.ndarray, pad: float) -> np.ndarray:
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    return (xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0]) & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1])


def _inside_rects(x: np.ndarray, y: np.ndarray, rects: list) -> list:
    """For each ``(pts, pad)`` of ``rects``, :func:`_inside_rect` of the points ``(x, y)``: the
    same comparisons, made only for the points inside the rectangle bounding them all (most
    samples of a view lie outside every object's rectangle)."""
    boxes = [(pts.min(axis=0) - pad, pts.max(axis=0) + pad) for pts, pad in rects]
    if not boxes:
        return []
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    near = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
    xs, ys = x[near], y[near]
    out = []
    for blo, bhi in boxes:
        mask = np.zeros(len(x), dtype=bool)
        mask[near] = (xs >= blo[0]) & (xs <= bhi[0]) & (ys >= blo[1]) & (ys <= bhi[1])
        out.append(mask)
    return out


def _ideal_projection(camera: PinholeCamera, points: np.ndarray) -> np.ndarray | None:
    """Ideal (undistorted) pixel positions ``(N, 2)`` of world points, ``None`` when one lies
    behind the camera (or on its plane)."""
    cam = points @ camera.R.T + camera.t
    if np.any(cam[:, 2] <= 1e-6):
        return None
    return ((cam / cam[:, 2:3]) @ camera.K.T)[:, :2]


def primary_candidates(primitives, camera: PinholeCamera, ideal: np.ndarray) -> list:
    """Per primitive, the samples (ideal pixel positions ``(N, 2)``) whose rays may hit it:
    inside the image rectangle bounding its projected corners (a convex solid projects inside
    the hull of its corners' projections), with a pixel's margin. ``None``: test every ray
    (an unbounded primitive, or one reaching behind the camera)."""
    out, rects = [], []
    for prim in primitives:
        c = _corners(prim)
        px = None if c is None else _ideal_projection(camera, c)
        out.append(None if px is None else len(rects))
        if px is not None:
            rects.append((px, 1.0))
    masks = _inside_rects(ideal[:, 0], ideal[:, 1], rects)
    return [None if k is None else masks[k] for k in out]


def shadow_candidates(primitives, light_position, points: np.ndarray) -> list:
    """Per primitive, the surface ``points`` whose shadow rays may hit it. Seen from the light,
    everything on the segment from a point to the light projects (centrally, onto the floor
    plane ``z = 0``) to where the point does; so a primitive can shadow only the points whose
    projection falls in the rectangle bounding its corners' projections; an unbounded plane
    only the points on its far side from the light. ``None``: test every ray (a primitive
    reaching the light's height)."""
    L = np.asarray(light_position, dtype=np.float64)

    def to_floor(P):
        s = L[2] / (L[2] - P[:, 2])
        return L[:2] + (P[:, :2] - L[:2]) * s[:, None]

    def to_floor_xy(P):  # to_floor's values, a coordinate at a time (twice as fast)
        s = L[2] / (L[2] - P[:, 2])
        x = P[:, 0] - L[0]
        x *= s
        x += L[0]
        y = P[:, 1] - L[1]
        y *= s
        y += L[1]
        return x, y

    out, rects = [], []  # per primitive its mask, or the index of its rectangle in rects
    for prim in primitives:
        c = _corners(prim)
        if c is None and isinstance(prim, TexturedPlane):
            # an unbounded plane lies between a point and the light only where they are on
            # opposite sides of it (a ray leaving the light's side crosses it beyond the light,
            # which shadows nothing)
            o, _, _, n = prim._axes
            out.append(((points - o) @ n) * float((L - o) @ n) <= 0)
            continue
        if c is None or np.any(c[:, 2] >= L[2] - 1e-3):
            out.append(None)
            continue
        qc = to_floor(c)
        out.append(len(rects))
        rects.append((qc, 1e-6 * (1.0 + np.abs(qc).max())))
    if not rects:
        return out
    below = points[:, 2] < L[2] - 1e-6
    if below.all():  # the usual case: every point below the light, no gathering
        masks = _inside_rects(*to_floor_xy(points), rects)
    else:
        x, y = np.zeros(len(points)), np.zeros(len(points))
        x[below], y[below] = to_floor_xy(points[below])
        masks = [~below | m for m in _inside_rects(x, y, rects)]
    return [masks[m] if isinstance(m, int) else m for m in out]


def shade(scene: Scene, origins: np.ndarray, dirs: np.ndarray, candidates=None) -> tuple[np.ndarray, np.ndarray]:
    """Linear radiance ``(N, 3)`` along each ray, and the index of the primitive hit (-1 = none);
    ``candidates`` as in :func:`_nearest_hit`."""
    t, k, n = _nearest_hit(scene.primitives, origins, dirs, candidates)
    out = np.empty((len(origins), 3))
    out[:] = srgb_to_linear(scene.background_srgb)
    hit = k >= 0
    if not np.any(hit):
        return out, k
    if hit.all():  # every ray hits something (most chunks of a floor view): no copies
        hit = slice(None)
    p = origins[hit] + t[hit, None] * dirs[hit]
    nrm = n[hit]
    kh = k[hit]
    albedo = np.empty((len(p), 3))
    for idx, prim in enumerate(scene.primitives):
        sel = kh == idx
        if sel.all():  # one primitive takes every ray (the bare floor)
            albedo[:] = prim.albedo(p)
            break
        if np.any(sel):
            albedo[sel] = prim.albedo(p[sel])
    to_light = np.asarray(scene.light.position) - p
    dist = row_norms(to_light)
    ldir = to_light / dist[:, None]
    lambert = np.clip(np.einsum("ij,ij->i", nrm, ldir), 0.0, None)
    direct = scene.light.intensity * lambert / dist**2
    if scene.shadows:
        origin = p + 1e-6 * nrm
        st, _, _ = _nearest_hit(scene.primitives, origin, ldir, shadow_candidates(scene.primitives, scene.light.position, origin))
        direct = np.where(st < dist, 0.0, direct)
    out[hit] = albedo * (scene.ambient + direct)[:, None]
    return out, k


def row_norms(v: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of ``v`` ``(N, 3)``: ``np.linalg.norm(v, axis=1)``'s values (the
    same sums in the same order), without its temporaries of the whole array."""
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    return np.sqrt((x * x + y * y) + z * z)


def sample_mean_spread(rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean over each pixel's samples of ``rad`` ``(pixels, samples, 3)``, and the largest
    spread (maximum less minimum) of a channel over them. For the C-ordered arrays the renderer
    makes, the same values as ``rad.mean(axis=1)`` and ``(rad.max(axis=1) -
    rad.min(axis=1)).max(axis=1)``, which add the samples in this order (NumPy sums pairwise
    where the sample axis is the contiguous one, and its sum of zeros is +0), several times
    faster: NumPy reduces a short middle axis slowly."""
    total = rad[:, 0].copy()
    hi = rad[:, 0].copy()
    lo = rad[:, 0].copy()
    for s in range(1, rad.shape[1]):
        np.add(total, rad[:, s], out=total)
        np.maximum(hi, rad[:, s], out=hi)
        np.minimum(lo, rad[:, s], out=lo)
    total /= rad.shape[1]
    np.subtract(hi, lo, out=hi)
    return total, np.maximum(np.maximum(hi[:, 0], hi[:, 1]), hi[:, 2])


def _sample_offsets(s: int) -> np.ndarray:
    g = (np.arange(s) + 0.5) / s - 0.5
    gx, gy = np.meshgrid(g, g)
    return np.column_stack([gx.ravel(), gy.ravel()])


_IDEAL_SAMPLES: dict = {}


def _ideal_samples(camera: PinholeCamera, supersample: int) -> np.ndarray:
    """Ideal (undistorted) positions of every supersample of the image, ``(rows * cols * s^2, 2)``
    in row-major pixel order. Views of one camera share its lens, so this is computed once per
    intrinsics and lens and reused. The lens is inverted a chunk of rows at a time: the
    temporaries stay small, which is several times faster than on the whole image at once.
    A lens model that cannot be inverted over the image is refused (``ValueError``): its rays
    would depend on which samples are inverted together."""
    key = (camera.K.tobytes(), camera.dist.tobytes(), camera.width, camera.height, supersample)
    if key not in _IDEAL_SAMPLES:
        offsets = _sample_offsets(supersample)
        w, h = camera.width, camera.height
        out = np.empty((h * w * len(offsets), 2))
        rows = _chunk_rows(w, len(offsets))
        worst = 0.0
        for r0 in range(0, h, rows):
            gx, gy = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(r0, min(h, r0 + rows), dtype=np.float64))
            pix = np.column_stack([gx.ravel(), gy.ravel()])
            samples = (pix[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
            ideal = out[r0 * w * len(offsets) : r0 * w * len(offsets) + len(samples)]
            ideal[:] = undistort_pixels(camera, samples)
            if np.any(camera.dist):
                err = round_trip_px(camera, samples, ideal)
                worst = err if np.isnan(err) or err > worst else worst  # NaN stays
        if not worst <= LENS_ROUND_TRIP_TOL_PX:  # NaN included
            raise ValueError(
                f"lens distortion {tuple(float(d) for d in camera.dist)} cannot be inverted over the {w} x {h} "
                f"image: undistorted and distorted again, a sample lands {worst:.3g} px from itself (the model "
                "folds back within the image); use smaller coefficients or a narrower field of view"
            )
        _IDEAL_SAMPLES.clear()
        _IDEAL_SAMPLES[key] = out
    return _IDEAL_SAMPLES[key]


def _cast(scene: Scene, camera: PinholeCamera, ideal: np.ndarray):
    d_cam = np.column_stack([ideal, np.ones(len(ideal))]) @ np.linalg.inv(camera.K).T
    dirs = d_cam @ camera.R
    dirs /= row_norms(dirs)[:, None]
    candidates = primary_candidates(scene.primitives, camera, ideal)
    return shade(scene, np.broadcast_to(camera.center, dirs.shape), dirs, candidates)


#: samples cast at a time: few enough that a chunk's arrays stay in the processor's cache (the
#: default world's ten calibration views render in 17 s, against 24 s in chunks of 164 000)
CHUNK_SAMPLES = 40_960


def _chunk_rows(width: int, samples_per_pixel: int) -> int:
    return max(1, CHUNK_SAMPLES // (width * samples_per_pixel))


def render_radiance(
    scene: Scene,
    camera: PinholeCamera,
    supersample: int = 3,
    *,
    edge_supersample: int = 0,
    edge_threshold: float = 0.02,
):
    """Mean linear radiance per pixel ``(rows, cols, 3)`` and a primitive index per pixel
    ``(rows, cols)`` (-1 = background), by supersampled ray casting, with adaptive refinement
    of edge pixels (see :class:`SensorModel`)."""
    w, h = camera.width, camera.height
    radiance = np.empty((h * w, 3))
    labels = np.empty(h * w, dtype=np.int64)
    _render_pixels(scene, camera, np.arange(h * w), radiance, labels, supersample, edge_supersample, edge_threshold)
    return radiance.reshape(h, w, 3), labels.reshape(h, w)


def _render_pixels(scene, camera, pixels, radiance, labels, supersample, edge_supersample, edge_threshold) -> None:
    """Render the pixels ``pixels`` (row-major indices, ascending) into ``radiance`` ``(rows *
    cols, 3)`` and ``labels`` ``(rows * cols,)``, :data:`CHUNK_SAMPLES` samples at a time."""
    w = camera.width
    offsets = _sample_offsets(supersample)
    ns = len(offsets)
    chunk = _chunk_rows(w, ns) * w
    all_ideal = _ideal_samples(camera, supersample).reshape(-1, ns, 2)
    whole = len(pixels) == len(all_ideal)  # every pixel, ascending: pixels is arange
    for c0 in range(0, len(pixels), chunk):
        px = pixels[c0 : c0 + chunk]
        # a run of whole rows is sliced, not gathered: the full image costs no copies
        ideal = all_ideal[px[0] : px[-1] + 1] if whole else all_ideal[px]
        rad, k = _cast(scene, camera, ideal.reshape(-1, 2))
        rad = rad.reshape(-1, ns, 3)
        k = k.reshape(-1, ns)
        lab = k[:, ns // 2]  # one sample decides the label: the centre sample for odd supersampling
        rad, spread = sample_mean_spread(rad)
        if edge_supersample > supersample:
            edge = np.flatnonzero(spread > edge_threshold)
            if len(edge):
                hi = _sample_offsets(edge_supersample)
                pix = np.column_stack([px[edge] % w, px[edge] // w]).astype(np.float64)
                samples = (pix[:, None, :] + hi[None, :, :]).reshape(-1, 2)
                rad_hi, _ = _cast(scene, camera, undistort_pixels(camera, samples))
                rad[edge] = sample_mean_spread(rad_hi.reshape(len(edge), len(hi), 3))[0]
        radiance[px] = rad
        labels[px] = lab


@dataclass(frozen=True)
class Backdrop:
    """A rendered view of a scene's fixed part (the floor, the objects on it) that views of the
    same camera adding primitives to it reuse (the calibration board held at eight poses in front
    of one camera): :func:`render_over` casts again only the pixels an added primitive can
    change, by covering them or by shadowing what they show, and gives the image
    :func:`render_radiance` gives for the whole scene."""

    scene: Scene
    camera: PinholeCamera
    radiance: np.ndarray
    labels: np.ndarray
    supersample: int
    edge_supersample: int
    edge_threshold: float


def render_backdrop(
    scene: Scene, camera: PinholeCamera, supersample: int = 3, *, edge_supersample: int = 0, edge_threshold: float = 0.02
) -> Backdrop:
    """Render ``scene`` once, to add primitives to with :func:`render_over`."""
    radiance, labels = render_radiance(
        scene, camera, supersample, edge_supersample=edge_supersample, edge_threshold=edge_threshold
    )
    return Backdrop(scene, camera, radiance, labels, supersample, edge_supersample, edge_threshold)


def render_over(backdrop: Backdrop, added: tuple, *, edge_supersample: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`render_radiance` of the backdrop's scene with the primitives ``added`` (appended,
    so the backdrop's labels keep their indices): the backdrop's pixels, with those
    :func:`changed_pixels` finds cast again in the whole scene, their edges refined on an
    ``edge_supersample`` grid (``None``: the backdrop's, which gives the whole scene's render;
    another grid gives those pixels the whole scene's render on that grid, and the others the
    backdrop's)."""
    base, cam = backdrop.scene, backdrop.camera
    scene = Scene(base.primitives + tuple(added), base.light, base.ambient, base.background_srgb, base.shadows)
    radiance = backdrop.radiance.reshape(-1, 3).copy()
    labels = backdrop.labels.reshape(-1).copy()
    pixels = np.flatnonzero(changed_pixels(base, cam, tuple(added), backdrop.supersample))
    edge = backdrop.edge_supersample if edge_supersample is None else edge_supersample
    _render_pixels(scene, cam, pixels, radiance, labels, backdrop.supersample, edge, backdrop.edge_threshold)
    return radiance.reshape(backdrop.radiance.shape), labels.reshape(backdrop.labels.shape)


def changed_pixels(base: Scene, camera: PinholeCamera, added: tuple, supersample: int) -> np.ndarray:
    """The pixels ``(rows * cols,)`` whose radiance primitives ``added`` to ``base`` can change:
    those with a sample within a pixel of the convex hull of the projections of what can show an
    added primitive (its bounding corners: a convex solid projects inside their hull, as in
    :func:`primary_candidates`) or a point it can shadow. Seen from the light, a point on the
    segment to the light projects onto the floor plane where the point does (as in
    :func:`shadow_candidates`); so an added primitive shadows only points inside the cone from
    the light through the rectangle its corners project to, at the heights the base scene's
    primitives span: a convex slice whose eight corners' projections bound it. Every pixel is
    changed where a bound cannot be drawn (an added primitive that is unbounded or reaches up to
    the light, a base scene with an unbounded plane that is not level, a corner behind the
    camera)."""
    ideal = _ideal_samples(camera, supersample)
    everything = np.ones(camera.width * camera.height, dtype=bool)
    L = np.asarray(base.light.position, dtype=np.float64)
    heights = _height_span(base.primitives)
    rects = []
    for prim in added:
        c = _corners(prim)
        if c is None:
            return everything
        rects.append(c)
        if base.shadows:
            if heights is None or np.any(c[:, 2] >= L[2] - 1e-3) or heights[1] >= L[2] - 1e-3:
                return everything
            s = L[2] / (L[2] - c[:, 2])
            q = L[:2] + (c[:, :2] - L[:2]) * s[:, None]
            lo, hi = q.min(axis=0), q.max(axis=0)
            floor_rect = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
            rects.append(
                np.vstack([np.column_stack([L[:2] + (floor_rect - L[:2]) * (L[2] - z) / L[2], np.full(4, z)]) for z in heights])
            )
    hit = np.zeros(len(ideal), dtype=bool)
    for pts in rects:
        px = _ideal_projection(camera, pts)
        if px is None:
            return everything
        inside = _inside_rect(ideal, px, 1.0)
        idx = np.flatnonzero(inside)
        inside[idx] = _inside_hull(ideal[idx], px, 1.0)
        hit |= inside
    return hit.reshape(-1, supersample * supersample).any(axis=1)


def _inside_hull(xy: np.ndarray, pts: np.ndarray, pad: float) -> np.ndarray:
    """Whether points ``xy`` lie within ``pad`` of the convex hull of ``pts`` (each edge moved
    out by ``pad``; a hull of fewer than three corners bounds nothing here)."""
    hull = _convex_hull(pts)
    inside = np.ones(len(xy), dtype=bool)
    if len(hull) < 3:
        return inside
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        e = b - a
        inside &= e[0] * (xy[:, 1] - a[1]) - e[1] * (xy[:, 0] - a[0]) >= -pad * np.hypot(*e)
    return inside


def _convex_hull(pts: np.ndarray) -> np.ndarray:
    """Corners of the convex hull of 2-D points, counter-clockwise (x right, y up), by
    Andrew's monotone chain."""
    p = sorted(map(tuple, np.asarray(pts, dtype=np.float64)))

    def chain(points):
        out: list = []
        for q in points:
            while len(out) >= 2 and (out[-1][0] - out[-2][0]) * (q[1] - out[-2][1]) - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0]) <= 0:
                out.pop()
            out.append(q)
        return out[:-1]

    return np.array(chain(p) + chain(p[::-1]))


def _height_span(primitives) -> tuple[float, float] | None:
    """The lowest and highest ``z`` of the primitives' points (their bounding corners; an
    unbounded plane must be level); ``None`` when a primitive is neither."""
    zs = []
    for prim in primitives:
        c = _corners(prim)
        if c is not None:
            zs += [c[:, 2].min(), c[:, 2].max()]
            continue
        if not isinstance(prim, TexturedPlane):
            return None
        o, _, _, n = prim._axes
        if abs(n[2]) < 1 - 1e-12:
            return None
        zs.append(o[2])
    return (min(zs), max(zs)) if zs else None


#: pixels exposed at a time: a band's temporaries stay small and are reused, instead of each
#: whole-image temporary paying its page faults afresh (a 1.3-megapixel panorama's canvas
#: exposed 4 times faster)
EXPOSE_PIXELS = 65_536


def expose(radiance: np.ndarray, sensor: SensorModel, rng: np.random.Generator) -> np.ndarray:
    """Camera response: exposure, vignetting, sRGB curve, noise, 8-bit quantisation. Computed a
    band of rows at a time, the noise drawn band after band: the same stream, and so the same
    bytes, as drawing it for the whole image at once."""
    h, w = radiance.shape[:2]
    out = np.empty(radiance.shape, dtype=np.uint8)
    xx = np.arange(w, dtype=np.float64)[None, :]
    norm = ((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2
    rows = max(1, EXPOSE_PIXELS // max(w, 1))
    for r0 in range(0, h, rows):
        yy = np.arange(r0, min(h, r0 + rows), dtype=np.float64)[:, None]
        r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / norm
        gain = sensor.exposure * (1.0 - sensor.vignetting * r2)
        srgb = linear_to_srgb(radiance[r0 : r0 + len(yy)] * gain[..., None]) * 255.0
        if sensor.noise_sigma > 0:
            srgb += rng.normal(0.0, sensor.noise_sigma, size=srgb.shape)
        out[r0 : r0 + len(yy)] = np.clip(np.rint(srgb), 0, 255)
    return out


def render_image(scene: Scene, camera: PinholeCamera, sensor: SensorModel, rng: np.random.Generator):
    """Render one photograph: ``(rows, cols, 3)`` uint8 RGB and the per-pixel primitive labels."""
    radiance, labels = render_radiance(
        scene,
        camera,
        sensor.supersample,
        edge_supersample=sensor.edge_supersample,
        edge_threshold=sensor.edge_threshold,
    )
    return expose(radiance, sensor, rng), labels


def render_plane_by_homography(
    texture: Callable[[np.ndarray, np.ndarray], np.ndarray],
    H_plane_from_px: np.ndarray,
    width: int,
    height: int,
    *,
    supersample: int = 2,
    illumination: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    background_srgb: tuple[float, float, float] = (0.36, 0.35, 0.34),
) -> np.ndarray:
    """Linear radiance ``(rows, cols, 3)`` of a textured plane seen through a plane homography.

    For a camera looking at a single plane, the pixel -> plane map is a homography; given it
    directly (for example one measured from a photograph, which need not decompose into a
    zero-skew pinhole), each supersample's plane point is ``H_plane_from_px @ (x, y, 1)``.
    Samples that map through or beyond the plane's horizon get ``background_srgb``.
    ``texture(u, v)`` and ``illumination(u, v)`` are evaluated at plane coordinates.
    """
    offsets = _sample_offsets(supersample)
    chunk_rows = _chunk_rows(width, len(offsets))
    H = np.asarray(H_plane_from_px, dtype=np.float64)
    s0 = np.sign(H[2] @ np.array([(width - 1) / 2, (height - 1) / 2, 1.0]))
    background = srgb_to_linear(background_srgb)
    out = np.empty((height, width, 3))
    xs = np.arange(width, dtype=np.float64)
    for r0 in range(0, height, chunk_rows):
        rows = np.arange(r0, min(height, r0 + chunk_rows), dtype=np.float64)
        gx, gy = np.meshgrid(xs, rows)
        pix = np.column_stack([gx.ravel(), gy.ravel()])
        samples = (pix[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
        ph = np.column_stack([samples, np.ones(len(samples))]) @ H.T
        front = np.sign(ph[:, 2]) == s0
        w = np.where(front, ph[:, 2], 1.0)
        u, v = ph[:, 0] / w, ph[:, 1] / w
        rad = texture(u, v)
        if illumination is not None:
            rad = rad * illumination(u, v)[:, None]
        rad[~front] = background
        n = len(rows)
        out[r0 : r0 + n] = sample_mean_spread(rad.reshape(n * width, len(offsets), 3))[0].reshape(n, width, 3)
    return out


def solid_color(srgb, seed: int, channel: int, mottle: float = 0.06, scale_m: float = 0.01):
    """Albedo function of a painted solid: one colour with a faint mottle (world-point based)."""
    from pipeline.render.texture import value_noise

    base = srgb_to_linear(srgb)

    def albedo(points: np.ndarray) -> np.ndarray:
        n = value_noise(points[:, 0] + 0.37 * points[:, 2], points[:, 1] - 0.61 * points[:, 2], scale_m, seed, channel)
        return base[None, :] * (1 + mottle * (n - 0.5))[:, None]

    return albedo


@dataclass(frozen=True)
class Box:
    """An axis-aligned box standing on the floor: ``x0 <= x <= x1``, ``y0 <= y <= y1``,
    ``0 <= z <= height`` (metres)."""

    name: str
    x0: float
    x1: float
    y0: float
    y1: float
    height: float
    color_fn: Callable[[np.ndarray], np.ndarray]

    def intersect(self, origins, dirs):
        lo = np.array([self.x0, self.y0, 0.0])
        hi = np.array([self.x1, self.y1, self.height])
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / dirs
            t0 = (lo - origins) * inv
            t1 = (hi - origins) * inv
        tmin = np.minimum(t0, t1)
        tmax = np.maximum(t0, t1)
        tmin = np.where(np.isnan(tmin), -np.inf, tmin)
        tmax = np.where(np.isnan(tmax), np.inf, tmax)
        t_near = tmin.max(axis=1)
        t_far = tmax.min(axis=1)
        hit = (t_near <= t_far) & (t_near > _EPS)
        t = np.where(hit, t_near, np.inf)
        axis = np.argmax(tmin, axis=1)
        normals = np.zeros_like(dirs)
        idx = np.arange(len(dirs))
        normals[idx, axis] = -np.sign(dirs[idx, axis])
        return t, normals

    def albedo(self, points):
        return self.color_fn(points)

    def corners(self) -> np.ndarray:
        """The corners of the box ``(8, 3)``."""
        return np.array([[x, y, z] for x in (self.x0, self.x1) for y in (self.y0, self.y1) for z in (0.0, self.height)])


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder standing on the floor: centre ``(cx, cy)``, ``radius``, ``height``."""

    name: str
    cx: float
    cy: float
    radius: float
    height: float
    color_fn: Callable[[np.ndarray], np.ndarray]

    def intersect(self, origins, dirs):
        ox, oy = origins[:, 0] - self.cx, origins[:, 1] - self.cy
        dx, dy = dirs[:, 0], dirs[:, 1]
        a = dx * dx + dy * dy
        b = 2 * (ox * dx + oy * dy)
        c = ox * ox + oy * oy - self.radius**2
        disc = b * b - 4 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
            t_side = (-b - sq) / (2 * a)
        z_side = origins[:, 2] + t_side * dirs[:, 2]
        side_ok = (disc >= 0) & (a > 1e-15) & (t_side > _EPS) & (z_side >= 0) & (z_side <= self.height)
        t_side = np.where(side_ok, t_side, np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_top = (self.height - origins[:, 2]) / dirs[:, 2]
        px = ox + t_top * dx
        py = oy + t_top * dy
        top_ok = (t_top > _EPS) & (px * px + py * py <= self.radius**2) & (dirs[:, 2] < 0)
        t_top = np.where(top_ok, t_top, np.inf)
        t = np.minimum(t_side, t_top)
        normals = np.zeros_like(dirs)
        side = t_side <= t_top
        hx = ox + np.where(np.isfinite(t), t, 0) * dx
        hy = oy + np.where(np.isfinite(t), t, 0) * dy
        normals[:, 0] = np.where(side, hx / self.radius, 0.0)
        normals[:, 1] = np.where(side, hy / self.radius, 0.0)
        normals[:, 2] = np.where(side, 0.0, 1.0)
        return t, normals

    def albedo(self, points):
        return self.color_fn(points)

    def corners(self) -> np.ndarray:
        """The corners of the cylinder's bounding box ``(8, 3)``."""
        r = self.radius
        return np.array(
            [[self.cx + a * r, self.cy + b * r, z] for a in (-1, 1) for b in (-1, 1) for z in (0.0, self.height)]
        )
