"""The two-link arm drawn over the worksheet photograph (seed 001's figures 7, 9, 11)."""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.arm.kinematics import elbow_position, forward_kinematics
from pipeline.common.draw import SHIFT, to_fixed
from pipeline.common.projective import apply_homography

__all__ = ["draw_arm"]


def draw_arm(image: np.ndarray, H_px_from_sheet: np.ndarray, q, L1: float, L2: float, *, label: str = "") -> np.ndarray:
    """The two-link arm at joint angles ``q`` drawn over a photograph of the sheet.

    The arm lives in the sheet's plane (base at the sheet origin); its joints are mapped to
    pixels with ``H_px_from_sheet``.
    """
    out = np.ascontiguousarray(image.copy())
    joints = np.vstack([[0.0, 0.0], elbow_position(q, L1), forward_kinematics(q, L1, L2)])
    px = apply_homography(H_px_from_sheet, joints)
    for a, b, color in ((px[0], px[1], (255, 140, 0)), (px[1], px[2], (255, 200, 0))):
        cv2.line(out, to_fixed(a), to_fixed(b), color, 6, cv2.LINE_AA, SHIFT)
    for p in px:
        cv2.circle(out, to_fixed(p), 9 << SHIFT, (40, 40, 40), -1, cv2.LINE_AA, SHIFT)
    cv2.drawMarker(out, (int(round(px[2][0])), int(round(px[2][1]))), (0, 0, 0), cv2.MARKER_CROSS, 24, 2)
    if label:
        org = (int(px[2][0]) + 14, int(px[2][1]) - 14)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 4, cv2.LINE_AA)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.7, (20, 20, 20), 2, cv2.LINE_AA)
    return out

