"""The arm's step scenarios (seed 001, part 7): inverse kinematics of a target, the PD gains
(the seed's untuned ones or designed per joint), the nonlinear closed-loop simulation, and the
step measures per Cartesian axis.

Lengths are in the dynamics' unit (``p.cm_per_unit`` cm each) inside the simulation and in cm
in and out of this module; angles in radians unless a name ends in ``_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.arm.kinematics import forward_kinematics, inverse_kinematics
from pipeline.arm.pd_control import (
    closed_loop_system,
    design_joint,
    joint_inertias,
    pd_controller,
    simulate,
    step_measures,
)

__all__ = ["ScenarioSettings", "measure", "path_inertias", "run_scenario", "scenario_list"]


@dataclass(frozen=True)
class ScenarioSettings:
    """How every scenario is run (the control stage fills it from its config section)."""

    start_q_deg: tuple[float, float]
    elbow: str
    rim_tol_cm: float
    overshoot_pct: float
    settling_time_s: float
    gravity_compensation: bool
    current_limit_A: float | None
    untuned_Kp: tuple[float, float]
    untuned_Kd: tuple[float, float]
    duration_s: float
    dt_s: float
    speed_limit_rad_s: float


def path_inertias(p, q0, qf, n: int = 21) -> np.ndarray:
    """Largest effective inertia of each joint along the joint-space path q0 -> qf."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.max([joint_inertias(p, q) for q in q0 + s * (qf - q0)], axis=0)


def scenario_list(seed_target_cm, worksheet: dict, names: list[str]):
    """(name, target_cm or None, reason, designed?) for every scenario, in order: the seed's
    move untuned and designed, then each worksheet target (from the worksheet's metrics)."""
    out = [("seed_untuned", seed_target_cm, "ok", False), ("seed_designed", seed_target_cm, "ok", True)]
    for name in names:
        t = worksheet.get("targets", {}).get(name)
        if t is None or "sheet_cm" not in t:
            out.append((f"target_{name}", None, (t or {}).get("reason", "not detected on the worksheet"), True))
        else:
            out.append((f"target_{name}", tuple(t["sheet_cm"]), "ok", True))
    return out


def run_scenario(p, s: ScenarioSettings, target_cm, designed: bool):
    """Simulate the move from ``s.start_q_deg`` to ``target_cm``; ``(result, "ok")`` or
    ``(None, reason)`` where the target is out of reach."""
    unit = 1.0 / p.cm_per_unit
    xd, yd = target_cm[0] * unit, target_cm[1] * unit
    sol = inverse_kinematics(xd, yd, p.L1, p.L2, elbow=s.elbow, rim_tol=s.rim_tol_cm * unit)
    if not sol:
        return None, sol.reason
    q0 = np.radians(s.start_q_deg)
    if designed:
        J = path_inertias(p, q0, sol.q)
        designs = [design_joint(Jj, p, overshoot_pct=s.overshoot_pct, settling_time_s=s.settling_time_s) for Jj in J]
        Kp, Kd = [d.Kp for d in designs], [d.Kd for d in designs]
        ctrl = pd_controller(p, Kp, Kd, gravity_compensation=s.gravity_compensation, current_limit=s.current_limit_A)
        linear = [d.as_dict() for d in designs]
    else:
        Kp, Kd = list(s.untuned_Kp), list(s.untuned_Kd)
        ctrl = pd_controller(p, Kp, Kd, gravity_compensation=False)
        linear = None
    sim = simulate(closed_loop_system(p, ctrl), q0, sol.q, duration_s=s.duration_s, dt_s=s.dt_s, speed_limit=s.speed_limit_rad_s)
    return {
        "q_ref": sol.q,
        "q0": q0,
        "sim": sim,
        "gains": {"Kp": Kp, "Kd": Kd},
        "linear_design": linear,
        "gravity_compensation": bool(designed and s.gravity_compensation),
    }, "ok"


def measure(p, res, target_cm) -> dict:
    """Overshoot, 2 % settling time, steady-state error (cm) and peak torque per axis."""
    sim = res["sim"]
    xy_cm = forward_kinematics(sim.q, p.L1, p.L2) * p.cm_per_unit
    start_cm = forward_kinematics(res["q0"], p.L1, p.L2) * p.cm_per_unit
    axes = {}
    for k, axis in enumerate(("x", "y")):
        m = step_measures(sim.t, xy_cm[:, k], start_cm[k], target_cm[k])
        axes[axis] = {
            "overshoot_pct": m["overshoot_pct"],
            "settling_time_s": m["settling_time_s"],
            "steady_state_error_cm": m["final_error"],
            "peak_torque": float(np.max(np.abs(sim.tau[:, k]))),
        }
    return axes
