"""The robot's maps of the objects (seed 000 §3.3): ``worldmap.jpg`` (floor6 with one label per
object, placed clear of the objects and of each other, with leader lines), the top-down map of
the floor in world metres, and the residual-parallax figure of §2.1.1.

Pure functions: arrays and plain values in, RGB uint8 images out.

Convention
----------
Image points ``(x, y)`` = (column, row), origin at the centre of the top-left pixel; world
points ``(X, Y)`` in metres on the floor; ``H_world_from_img`` maps floor6 pixels to the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.common.draw import SHIFT, to_fixed
from pipeline.common.projective import apply_homography

FONT = cv2.FONT_HERSHEY_SIMPLEX
CENTROID_RGB = (255, 255, 0)
CONTACT_RGB = (0, 255, 255)


@dataclass(frozen=True)
class Label:
    """A placed label: its anchor (the object's point), its box ``(x0, y0, x1, y1)`` in pixels and
    its lines of text."""

    anchor: tuple[float, float]
    box: tuple[int, int, int, int]
    lines: tuple[str, ...]


def text_box_size(lines, scale: float, thickness: int, pad: int) -> tuple[int, int, int]:
    """Width, height and line height (px) of a block of ``lines`` in OpenCV's Hershey font."""
    sizes = [cv2.getTextSize(s, FONT, scale, thickness) for s in lines]
    line_h = max(h + b for (_, h), b in sizes) + 4
    return max(w for (w, _), _ in sizes) + 2 * pad, line_h * len(lines) + 2 * pad, line_h


def _overlap(a, b) -> int:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return max(w, 0) * max(h, 0)


def place_labels(
    anchors: np.ndarray,
    sizes: list[tuple[int, int]],
    occupied: np.ndarray,
    *,
    avoid: np.ndarray | None = None,
    radii=(30, 50, 75, 105, 140, 180, 230),
    n_angles: int = 24,
    margin: int = 4,
) -> list[tuple[int, int, int, int]]:
    """Boxes for labels of ``sizes`` (w, h) near ``anchors`` (N, 2), away from each other and from
    the ``occupied`` pixels (the objects), inside the image.

    Greedy, one label at a time from the top of the image down: every candidate on rings of
    ``radii`` around the anchor is scored by the occupied pixels under it (weighted heavily) and
    its distance; candidates that overlap a placed label (with ``margin``), cover an anchor or
    one of the ``avoid`` points (M, 2), or leave the image are refused. A label that finds no free place takes the least bad candidate.
    """
    h_img, w_img = occupied.shape
    integral = cv2.integral(occupied.astype(np.uint8))

    def covered(b):
        x0, y0, x1, y1 = (int(np.clip(v, 0, lim)) for v, lim in zip(b, (w_img, h_img, w_img, h_img)))
        return int(integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0])

    placed: list[tuple[int, int, int, int]] = []
    order = np.argsort(np.asarray(anchors, float).reshape(-1, 2)[:, 1], kind="stable")
    boxes: dict[int, tuple[int, int, int, int]] = {}
    angles = np.linspace(0, 2 * np.pi, n_angles, endpoint=False)
    points = np.vstack([np.asarray(anchors, float).reshape(-1, 2), np.asarray(avoid if avoid is not None else [], float).reshape(-1, 2)])
    for k in order:
        ax, ay = anchors[k]
        w, h = sizes[k]
        best, best_cost = None, np.inf
        for r in radii:
            for a in angles:
                cx, cy = ax + r * np.cos(a), ay + r * np.sin(a)
                b = (int(cx - w / 2), int(cy - h / 2), int(cx - w / 2) + w, int(cy - h / 2) + h)
                inside = b[0] >= 0 and b[1] >= 0 and b[2] <= w_img and b[3] <= h_img
                grown = (b[0] - margin, b[1] - margin, b[2] + margin, b[3] + margin)
                clash = sum(_overlap(grown, p) for p in placed)
                # a box must not sit on another's anchor either
                on_anchor = any(b[0] - margin <= x <= b[2] + margin and b[1] - margin <= y <= b[3] + margin for x, y in points)
                cost = r + 50.0 * covered(b) / max(w * h, 1) * 100 + (1e6 if not inside else 0) + 1e5 * clash + 1e4 * on_anchor
                if cost < best_cost:
                    best, best_cost = b, cost
        boxes[int(k)] = best
        placed.append(best)
    return [boxes[k] for k in range(len(sizes))]


def _box_edge_point(box, p) -> tuple[float, float]:
    """The point of ``box``'s outline nearest to ``p``."""
    return float(np.clip(p[0], box[0], box[2])), float(np.clip(p[1], box[1], box[3]))


def draw_world_map(
    image: np.ndarray,
    centroids: np.ndarray,
    contacts: np.ndarray,
    centroids_world: np.ndarray,
    contacts_world: np.ndarray,
    masks: np.ndarray,
    *,
    scale: float = 0.45,
    min_width_px: int = 640,
) -> np.ndarray:
    """floor6 with, per object ``k``: its outline, its centroid (yellow circle), its ground
    contact (cyan cross) and one label ``k``, the world positions of both, placed clear of the
    objects and of the other labels, with a leader line to the centroid.

    ``masks`` is the ``(rows, cols)`` label image of the objects (``k + 1`` for object ``k``).
    An image narrower than ``min_width_px`` is drawn enlarged by a whole factor, so that the
    labels stay readable beside the objects; on a wider one the labels, marks and lines grow
    with the width (a 12-megapixel photograph's would otherwise be a few pixels of 3840).
    """
    f = max(1, int(np.ceil(min_width_px / image.shape[1])))
    if f > 1:
        image = cv2.resize(image, None, fx=f, fy=f, interpolation=cv2.INTER_LINEAR)
        masks = cv2.resize(masks.astype(np.int32), None, fx=f, fy=f, interpolation=cv2.INTER_NEAREST)
        # pixel centres: x_big = f x + (f - 1) / 2
        centroids, contacts = (f * np.asarray(p, float).reshape(-1, 2) + (f - 1) / 2 for p in (centroids, contacts))
    out = np.ascontiguousarray(image.copy())
    g = max(1.0, out.shape[1] / min_width_px)  # the drawing's scale

    def px(v) -> int:
        return max(1, int(round(v * g)))

    n = len(centroids)
    for k in range(n):
        cnts, _ = cv2.findContours((masks == k + 1).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, cnts, -1, (255, 255, 255), px(1), cv2.LINE_AA)
    texts = [
        (f"object {k + 1}", f"c ({centroids_world[k, 0]:.2f}, {centroids_world[k, 1]:.2f}) m",
         f"g ({contacts_world[k, 0]:.2f}, {contacts_world[k, 1]:.2f}) m")
        for k in range(n)
    ]  # fmt: skip
    scale, thickness, pad = scale * g, px(1), px(4)
    dims = [text_box_size(t, scale, thickness, pad) for t in texts]
    occupied = cv2.dilate((masks > 0).astype(np.uint8), np.ones((px(9), px(9)), np.uint8))
    radii = tuple(px(r) for r in (30, 50, 75, 105, 140, 180, 230))
    boxes = place_labels(centroids, [(w, h) for w, h, _ in dims], occupied, avoid=contacts, radii=radii, margin=px(4))
    for k in range(n):
        box, (_, _, line_h) = boxes[k], dims[k]
        end = _box_edge_point(box, centroids[k])
        cv2.line(out, to_fixed(centroids[k]), to_fixed(end), (0, 0, 0), px(3), cv2.LINE_AA, SHIFT)
        cv2.line(out, to_fixed(centroids[k]), to_fixed(end), (255, 255, 255), px(1), cv2.LINE_AA, SHIFT)
        sub = out[box[1] : box[3], box[0] : box[2]]
        out[box[1] : box[3], box[0] : box[2]] = (0.35 * sub).astype(np.uint8)  # a dark backing
        cv2.rectangle(out, box[:2], (box[2] - 1, box[3] - 1), (255, 255, 255), px(1))
        for j, (line, color) in enumerate(zip(texts[k], ((255, 255, 255), CENTROID_RGB, CONTACT_RGB))):
            org = (box[0] + pad, box[1] + pad + (j + 1) * line_h - px(5))
            cv2.putText(out, line, org, FONT, scale, color, thickness, cv2.LINE_AA)
    for k in range(n):
        cv2.circle(out, to_fixed(centroids[k]), px(6) << SHIFT, (0, 0, 0), px(3), cv2.LINE_AA, SHIFT)
        cv2.circle(out, to_fixed(centroids[k]), px(6) << SHIFT, CENTROID_RGB, px(2), cv2.LINE_AA, SHIFT)
        p = (round(contacts[k][0]), round(contacts[k][1]))
        cv2.drawMarker(out, p, (0, 0, 0), cv2.MARKER_TILTED_CROSS, px(13), px(4), cv2.LINE_AA)
        cv2.drawMarker(out, p, CONTACT_RGB, cv2.MARKER_TILTED_CROSS, px(12), px(2), cv2.LINE_AA)
    return out


def image_footprint(H_world_from_img: np.ndarray, shape, *, max_range_m: float = 2.5, n: int = 40) -> np.ndarray:
    """The floor a view sees: the image's outline mapped to the floor, ``(M, 2)`` metres, cut at
    the highest row whose points all map in front of the camera (same sign of the homogeneous
    coordinate as the bottom row) and within ``max_range_m`` of the bottom row's middle (so
    the polygon stays finite where the image shows the horizon)."""
    h, w = shape[:2]
    H = np.asarray(H_world_from_img, float)
    xs = np.linspace(-0.5, w - 0.5, n)

    def row_ok(y, ref_sign, ref_pt):
        ph = np.column_stack([xs, np.full(n, y), np.ones(n)]) @ H.T
        if np.any(np.sign(ph[:, 2]) != ref_sign) or np.any(np.abs(ph[:, 2]) < 1e-12):
            return False
        return bool(np.all(np.linalg.norm(ph[:, :2] / ph[:, 2:3] - ref_pt, axis=1) <= max_range_m))

    bottom = np.array([w / 2, h - 0.5, 1.0]) @ H.T
    sign, ref = np.sign(bottom[2]), bottom[:2] / bottom[2]
    top = h - 0.5
    for y in np.arange(h - 0.5, -0.5 - 1e-9, -2.0):
        if not row_ok(y, sign, ref):
            break
        top = y
    t = np.linspace(0, 1, n)
    x0, x1, y0, y1 = -0.5, w - 0.5, top, h - 0.5
    edge = np.vstack([
        np.column_stack([x0 + (x1 - x0) * t, np.full(n, y0)]),
        np.column_stack([np.full(n, x1), y0 + (y1 - y0) * t]),
        np.column_stack([x1 - (x1 - x0) * t, np.full(n, y1)]),
        np.column_stack([np.full(n, x0), y1 - (y1 - y0) * t]),
    ])  # fmt: skip
    return apply_homography(H, edge)


def front_edge(
    mask: np.ndarray | tuple, H_world_from_img: np.ndarray, *, max_slope: float = 1.5, span: int = 5, upsampled: float = 1.0
) -> np.ndarray:
    """The visible front edge of an object's base on the floor ``(M, 2)`` metres: the lowest
    pixel of its silhouette in each column (nearest the camera, on the floor), mapped by ``H``.

    At the silhouette's ends the lowest pixel climbs the object's vertical sides, which are
    steep in the image; columns are trimmed from each end while the envelope rises by more than
    ``max_slope`` rows per column (steeper than a floor edge in a view looking down at it),
    from any of the next ``span`` columns, so that a flat step of a jagged outline does not stop
    the trim. ``mask`` may also be given as the silhouette's pixels, ``(rows, cols)``.

    ``upsampled`` is the number of columns of ``mask`` per column of the image the silhouette
    was found in (a label map found at a working width and enlarged to the photograph's repeats
    each step of its outline that many times); ``span`` counts columns of that image."""
    span = int(np.ceil(span * upsampled))
    rows, cols = (np.asarray(v) for v in mask) if isinstance(mask, tuple) else np.nonzero(mask)
    if len(cols) == 0:
        return np.zeros((0, 2))
    order = np.argsort(cols)
    cols, rows = cols[order], rows[order]
    uc, start = np.unique(cols, return_index=True)
    bottom = np.maximum.reduceat(rows, start).astype(float)
    lo, hi = 0, len(uc) - 1

    def climbs(a: int, step: int) -> bool:
        """Column ``a`` lies above the steepest floor edge from some column within ``span``."""
        for j in range(1, span + 1):
            b = a + step * j
            if not lo <= b <= hi:
                break
            if bottom[b] - bottom[a] > max_slope * abs(uc[b] - uc[a]):
                return True
        return False

    while hi - lo > 1 and climbs(lo, 1):
        lo += 1
    while hi - lo > 1 and climbs(hi, -1):
        hi -= 1
    return apply_homography(H_world_from_img, np.column_stack([uc[lo : hi + 1], bottom[lo : hi + 1]]).astype(float))
