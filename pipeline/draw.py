"""Overlays drawn into images (pure functions: arrays in, new arrays out).

Colours are RGB tuples; positions are ``(x, y)`` pixels in this project's convention.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.geometry import apply_homography
from pipeline.kinematics import elbow_position, forward_kinematics

_SHIFT = 4  # sub-pixel bits for cv2 drawing


def _pt(p) -> tuple[int, int]:
    return int(round(p[0] * (1 << _SHIFT))), int(round(p[1] * (1 << _SHIFT)))


def draw_arm(image: np.ndarray, H_px_from_sheet: np.ndarray, q, L1: float, L2: float, *, label: str = "") -> np.ndarray:
    """The two-link arm at joint angles ``q`` drawn over a photograph of the sheet.

    The arm lives in the sheet's plane (base at the sheet origin); its joints are mapped to
    pixels with ``H_px_from_sheet``.
    """
    out = np.ascontiguousarray(image.copy())
    joints = np.vstack([[0.0, 0.0], elbow_position(q, L1), forward_kinematics(q, L1, L2)])
    px = apply_homography(H_px_from_sheet, joints)
    for a, b, color in ((px[0], px[1], (255, 140, 0)), (px[1], px[2], (255, 200, 0))):
        cv2.line(out, _pt(a), _pt(b), color, 6, cv2.LINE_AA, _SHIFT)
    for p in px:
        cv2.circle(out, _pt(p), 9 << _SHIFT, (40, 40, 40), -1, cv2.LINE_AA, _SHIFT)
    cv2.drawMarker(out, (int(round(px[2][0])), int(round(px[2][1]))), (0, 0, 0), cv2.MARKER_CROSS, 24, 2)
    if label:
        org = (int(px[2][0]) + 14, int(px[2][1]) - 14)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 4, cv2.LINE_AA)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.7, (20, 20, 20), 2, cv2.LINE_AA)
    return out


def draw_labelled_points(image: np.ndarray, pts: np.ndarray, labels: list[str], *, color=(255, 255, 0)) -> np.ndarray:
    """Circles at ``pts`` with a text label beside each, outlined so that it reads on any background."""
    out = np.ascontiguousarray(image.copy())
    for p, text in zip(np.asarray(pts, float), labels):
        cv2.circle(out, _pt(p), 7 << _SHIFT, color, 2, cv2.LINE_AA, _SHIFT)
        org = (int(p[0]) + 10, int(p[1]) - 10)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
    return out


def caption(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with ``text`` written along its top edge on a dark band."""
    out = np.ascontiguousarray(image.copy())
    cv2.rectangle(out, (0, 0), (out.shape[1], 34), (30, 30, 30), -1)
    cv2.putText(out, text, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.65, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def draw_axes(image: np.ndarray, origin, x_end, y_end, *, labels=("X", "Y")) -> np.ndarray:
    """A world frame drawn on the floor: arrows from ``origin`` to ``x_end`` and ``y_end``."""
    out = np.ascontiguousarray(image.copy())
    for end, color, text in ((x_end, (255, 40, 40), labels[0]), (y_end, (40, 220, 40), labels[1])):
        cv2.arrowedLine(out, _pt(origin), _pt(end), color, 3, cv2.LINE_AA, _SHIFT, 0.08)
        org = (int(end[0]) + 6, int(end[1]) - 6)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.8, color, 2, cv2.LINE_AA)
    cv2.circle(out, _pt(origin), 6 << _SHIFT, (255, 255, 255), -1, cv2.LINE_AA, _SHIFT)
    return out
