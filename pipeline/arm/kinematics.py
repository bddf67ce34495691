"""Planar two-link arm: forward and inverse kinematics (seed 001).

Convention
----------
The base is at the origin of the sheet frame; joint angles ``q = (theta1, theta2)`` in radians,
``theta1`` from the sheet's ``+x`` axis, ``theta2`` of link 2 relative to link 1,
counter-clockwise positive. Lengths in centimetres (the seed's unit). See Spong, Hutchinson &
Vidyasagar, *Robot Modeling and Control*, §3.3 (the "elbow" manipulator), and Corke, *Robotics,
Vision and Control*, §7.2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Elbow = Literal["plus", "minus"]


def forward_kinematics(q, L1: float, L2: float) -> np.ndarray:
    """End-effector position ``(x, y)`` of joint angles ``q`` (``(2,)`` or ``(N, 2)``).

    ``x = L1 cos q1 + L2 cos(q1 + q2)``, ``y = L1 sin q1 + L2 sin(q1 + q2)``.
    """
    q = np.asarray(q, dtype=np.float64)
    q1, q2 = q[..., 0], q[..., 1]
    return np.stack([L1 * np.cos(q1) + L2 * np.cos(q1 + q2), L1 * np.sin(q1) + L2 * np.sin(q1 + q2)], axis=-1)


def elbow_position(q, L1: float) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return np.stack([L1 * np.cos(q[..., 0]), L1 * np.sin(q[..., 0])], axis=-1)


@dataclass(frozen=True)
class IKSolution:
    """Result of :func:`inverse_kinematics`; falsy when the target is refused.

    Attributes
    ----------
    q : (2,) array or None
        ``(theta1, theta2)`` in radians for the chosen elbow, ``None`` when refused.
    q_other : (2,) array or None
        The other elbow's solution.
    success : bool
    reason : str
    fk_error : float
        Distance between the forward kinematics of ``q`` and the target (same unit as the
        lengths); a check of every solution.
    """

    q: np.ndarray | None
    q_other: np.ndarray | None
    success: bool
    reason: str
    fk_error: float = float("nan")

    def __bool__(self) -> bool:
        return self.success


def reach_annulus(L1: float, L2: float) -> tuple[float, float]:
    """Inner and outer radius of the reachable workspace."""
    return abs(L1 - L2), L1 + L2


def inverse_kinematics(
    x: float, y: float, L1: float, L2: float, *, elbow: Elbow = "plus", rim_tol: float = 1e-6
) -> IKSolution:
    """Joint angles that put the end effector at ``(x, y)``.

    Parameters
    ----------
    x, y : float
        Target in the base frame.
    L1, L2 : float
        Link lengths (> 0).
    elbow : {"plus", "minus"}
        ``"plus"`` takes ``sin(theta2) >= 0``: the seed's formula
        ``s2 = (1 - c2^2)^0.5``. ``"minus"`` is the mirror solution.
    rim_tol : float
        Targets within this distance of the annulus rims (fully stretched or fully folded arm)
        are refused as elbow singularities: there the two solutions merge and the joint rates
        for a small Cartesian motion are unbounded.

    Notes
    -----
    ``c2 = (x^2 + y^2 - L1^2 - L2^2) / (2 L1 L2)``, ``s2 = ±sqrt(1 - c2^2)``,
    ``theta2 = atan2(s2, c2)``, ``theta1 = atan2(y, x) - atan2(L2 s2, L1 + L2 c2)``.
    """
    if not (L1 > 0 and L2 > 0):
        raise ValueError(f"link lengths must be positive, got L1={L1}, L2={L2}")
    if elbow not in ("plus", "minus"):
        raise ValueError(f"elbow: expected 'plus' or 'minus', got {elbow!r}")
    if not (np.isfinite(x) and np.isfinite(y)):
        raise ValueError(f"target ({x}, {y}) is not finite")
    r = float(np.hypot(x, y))
    r_in, r_out = reach_annulus(L1, L2)
    annulus = f"reachable annulus {r_in:g} <= r <= {r_out:g}"
    if r < r_in - rim_tol or r > r_out + rim_tol:
        return IKSolution(None, None, False, f"target ({x:.4g}, {y:.4g}) at r = {r:.4g} lies outside the {annulus}")
    if abs(r - r_out) <= rim_tol or abs(r - r_in) <= rim_tol:
        return IKSolution(
            None,
            None,
            False,
            f"target ({x:.4g}, {y:.4g}) at r = {r:.4g} is on the rim of the {annulus} (elbow singularity)",
        )
    c2 = (x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    s2_abs = np.sqrt(max(0.0, 1.0 - c2 * c2))
    sols = {}
    for name, s2 in (("plus", s2_abs), ("minus", -s2_abs)):
        k1 = L1 + L2 * c2
        k2 = L2 * s2
        sols[name] = np.array([np.arctan2(y, x) - np.arctan2(k2, k1), np.arctan2(s2, c2)])
    q = wrap_angle(sols[elbow])
    other = wrap_angle(sols["minus" if elbow == "plus" else "plus"])
    err = float(np.linalg.norm(forward_kinematics(q, L1, L2) - [x, y]))
    return IKSolution(q=q, q_other=other, success=True, reason="ok", fk_error=err)


def wrap_angle(q) -> np.ndarray:
    """Angles wrapped to ``(-pi, pi]``."""
    q = np.asarray(q, dtype=np.float64)
    return np.pi - np.mod(np.pi - q, 2 * np.pi)
