"""Overlays drawn into images (pure functions: arrays in, new arrays out).

Colours are RGB tuples; positions are ``(x, y)`` pixels in this project's convention.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.common.camera import px_scale

SHIFT = 4  # sub-pixel bits for cv2 drawing


def to_fixed(p) -> tuple[int, int]:
    return int(round(p[0] * (1 << SHIFT))), int(round(p[1] * (1 << SHIFT)))




def draw_labelled_points(image: np.ndarray, pts: np.ndarray, labels: list[str], *, color=(255, 255, 0)) -> np.ndarray:
    """Circles at ``pts`` with a text label beside each, outlined so that it reads on any background."""
    out = np.ascontiguousarray(image.copy())
    for p, text in zip(np.asarray(pts, float), labels):
        cv2.circle(out, to_fixed(p), 7 << SHIFT, color, 2, cv2.LINE_AA, SHIFT)
        org = (int(p[0]) + 10, int(p[1]) - 10)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
    return out


def _caption_lines(text: str, width_px: int, scale: float, thickness: int) -> list[str]:
    """``text`` broken at spaces into lines no wider than ``width_px`` (a word wider than that
    stays on a line of its own)."""
    lines: list[str] = []
    for word in text.split(" "):
        joined = f"{lines[-1]} {word}" if lines else word
        if lines and cv2.getTextSize(joined, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)[0][0] <= width_px:
            lines[-1] = joined
        else:
            lines.append(word)
    return lines


def caption(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with ``text`` written along its top edge on a dark band (sized for 640 px wide,
    and grown with a wider image so that it reads at the same size); a text wider than the
    image less its margins (10 px each side at 640 wide) is broken into lines, the band taller
    by one line each."""
    out = np.ascontiguousarray(image.copy())
    g = px_scale(out.shape[1])
    scale, thickness = 0.65 * g, max(1, round(g))
    lines = [text]
    if cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)[0][0] > out.shape[1] - round(20 * g):
        lines = _caption_lines(text, out.shape[1] - round(20 * g), scale, thickness)
    step = round(26 * g)
    cv2.rectangle(out, (0, 0), (out.shape[1], round(34 * g) + step * (len(lines) - 1)), (30, 30, 30), -1)
    for k, line in enumerate(lines):
        cv2.putText(out, line, (round(10 * g), round(24 * g) + step * k), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255),
                    thickness, cv2.LINE_AA)  # fmt: skip
    return out


def draw_axes(image: np.ndarray, origin, x_end, y_end, *, labels=("X", "Y")) -> np.ndarray:
    """A world frame drawn on the floor: arrows from ``origin`` to ``x_end`` and ``y_end``."""
    out = np.ascontiguousarray(image.copy())
    for end, color, text in ((x_end, (255, 40, 40), labels[0]), (y_end, (40, 220, 40), labels[1])):
        cv2.arrowedLine(out, to_fixed(origin), to_fixed(end), color, 3, cv2.LINE_AA, SHIFT, 0.08)
        org = (int(end[0]) + 6, int(end[1]) - 6)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.8, color, 2, cv2.LINE_AA)
    cv2.circle(out, to_fixed(origin), 6 << SHIFT, (255, 255, 255), -1, cv2.LINE_AA, SHIFT)
    return out
