"""Dynamics of the two-link arm with its motors (seed 001, part 7).

Point masses ``M1``, ``M2`` at the ends of links ``L1``, ``L2`` in a vertical plane (gravity
along ``-y``), driven through gears ``N`` by motors of rotor inertia ``Jm``, viscous friction
``cm`` and torque constant ``kt`` (Spong, Hutchinson & Vidyasagar, *Robot Modeling and
Control*, §7.4 and §8.2; Craig, *Introduction to Robotics*, §6.8)::

    (M(q) + N^2 Jm I) q'' = N kt i - V(q, q') - G(q) - N^2 cm q'

with::

    M11 = (M1 + M2) L1^2 + M2 L2^2 + 2 M2 L1 L2 cos q2
    M12 = M21 = M2 L2^2 + M2 L1 L2 cos q2
    M22 = M2 L2^2
    V   = (-M2 L1 L2 (2 q1' q2' + q2'^2) sin q2,  M2 L1 L2 q1'^2 sin q2)
    G   = ((M1 + M2) g L1 cos q1 + M2 g L2 cos(q1 + q2),  M2 g L2 cos(q1 + q2))

Corrections to the seed's Simulink code, which (1) evaluates ``M``, ``V`` and ``G`` at the
desired instead of the actual joint state, (2) uses the first joint's velocity in both rows of
its friction term, and (3) mixes centimetre lengths with ``g = 9.8`` m/s^2: here everything is
evaluated at the actual state, each joint has its own friction, and the ``si`` unit set keeps
metres with ``g = 9.81``. The ``seed`` unit set keeps the seed's numbers (lengths in cm with
``g = 9.8``), which reproduce the behaviour it reports.

Convention
----------
State ``x = (q1, q2, q1', q2')``, radians and radians per second; torques ``tau = N kt i`` in
the unit set's units (N m for ``si``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters in one consistent unit set (see :func:`parameters_for`)."""

    L1: float
    L2: float
    M1: float
    M2: float
    g: float
    Jm: float
    cm: float
    kt: float
    N: float
    #: how many centimetres one length unit is (100 for metres, 1 for the seed's cm)
    cm_per_unit: float

    def __post_init__(self):
        for name in ("L1", "L2", "M1", "M2", "Jm", "kt", "N"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"arm parameter {name} must be positive and finite, got {v}")
        for name in ("g", "cm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"arm parameter {name} must be non-negative and finite, got {v}")


def parameters_for(
    units: str, *, L1_cm: float, L2_cm: float, M1: float, M2: float, Jm: float, cm: float, kt: float, N: float
) -> ArmParameters:
    """The arm in unit set ``units``: ``"seed"`` (cm with the seed's ``g = 9.8``) or ``"si"``."""
    if units == "seed":
        return ArmParameters(L1=L1_cm, L2=L2_cm, M1=M1, M2=M2, g=9.8, Jm=Jm, cm=cm, kt=kt, N=N, cm_per_unit=1.0)
    if units == "si":
        return ArmParameters(
            L1=L1_cm / 100, L2=L2_cm / 100, M1=M1, M2=M2, g=9.81, Jm=Jm, cm=cm, kt=kt, N=N, cm_per_unit=100.0
        )
    raise ValueError(f"units: expected 'seed' or 'si', got {units!r}")


def mass_matrix(p: ArmParameters, q) -> np.ndarray:
    """``M(q)`` of the links alone (2 x 2)."""
    c2 = np.cos(q[1])
    m12 = p.M2 * p.L2**2 + p.M2 * p.L1 * p.L2 * c2
    m11 = (p.M1 + p.M2) * p.L1**2 + p.M2 * p.L2**2 + 2 * p.M2 * p.L1 * p.L2 * c2
    return np.array([[m11, m12], [m12, p.M2 * p.L2**2]])


def coriolis(p: ArmParameters, q, qd) -> np.ndarray:
    """Coriolis and centrifugal torques ``V(q, q')``."""
    h = p.M2 * p.L1 * p.L2 * np.sin(q[1])
    return np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])


def gravity(p: ArmParameters, q) -> np.ndarray:
    """Gravity torques ``G(q)``."""
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    return np.array([(p.M1 + p.M2) * p.g * p.L1 * c1 + p.M2 * p.g * p.L2 * c12, p.M2 * p.g * p.L2 * c12])


def reflected_inertia(p: ArmParameters) -> float:
    return p.N**2 * p.Jm


def acceleration(p: ArmParameters, q, qd, tau, *, friction: bool = True) -> np.ndarray:
    """``q''`` from the equation of motion for joint-side motor torque ``tau = N kt i``."""
    Mt = mass_matrix(p, q) + reflected_inertia(p) * np.eye(2)
    rhs = np.asarray(tau, dtype=np.float64) - coriolis(p, q, qd) - gravity(p, q)
    if friction:
        rhs = rhs - p.N**2 * p.cm * np.asarray(qd, dtype=np.float64)
    return np.linalg.solve(Mt, rhs)


def energy(p: ArmParameters, q, qd) -> float:
    """Kinetic energy of links and rotors plus potential energy (zero at ``y = 0``)."""
    qd = np.asarray(qd, dtype=np.float64)
    Mt = mass_matrix(p, q) + reflected_inertia(p) * np.eye(2)
    potential = (p.M1 + p.M2) * p.g * p.L1 * np.sin(q[0]) + p.M2 * p.g * p.L2 * np.sin(q[0] + q[1])
    return float(0.5 * qd @ Mt @ qd + potential)
